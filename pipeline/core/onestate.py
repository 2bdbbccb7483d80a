"""The hierarchy's path metres, feasibility, charge decision and features of one state, in Python numbers.

A dispatcher decides one state at a time, and a state has a few pending tasks: on five of them each numpy call
costs more than its arithmetic, and core.attributes.Hierarchy's features take some forty of them. This is the
same arithmetic on Python floats, in the same order, so that every value is the one the batch methods give,
bit for bit (tests/test_onestate.py checks it over drawn states); the batch methods stay the definition and
what training, scenarios and every batch use.
"""
from __future__ import annotations

import math
from functools import cached_property

import numpy as np

from .attributes import DUE_SCALE_S, FEATURES, LATEST, Hierarchy


class OneState:
    """Hierarchy.path_m, feasible, charge, features and candidates for a state of one vehicle (Requests of
    length 1)."""

    def __init__(self, rule: Hierarchy):
        self.rule = rule
        self.speed = rule.settings.simulate.speed_empty
        self.at_risk, self.deadline = rule.rule.at_risk_s, "deadline" in rule.rule.order
        self.upper = rule.upper_levels

    @cached_property
    def legs(self) -> tuple[list, list, list, list]:
        """Hierarchy.legs as Python lists (read an item at a time)."""
        return tuple(np.asarray(x).tolist() for x in self.rule.legs)

    def path_m(self, req) -> list[float]:
        """Path metres from the vehicle to each pending pick cell (Hierarchy.path_m's row)."""
        return self.rule.grid.dist.metres_to(req.pending[0].tolist(), int(req.vehicle[0]))

    def feasible(self, req, path: list[float]) -> list[bool]:
        """Hierarchy.feasible's row: the vehicle can do each task and still reach a charger above the reserve."""
        a, b = req.attrs, self.rule.battery
        battery = float(a.battery[0])
        if math.isnan(battery):
            return [True] * len(path)
        to_nearest, nearest_home, home, pick_dock = self.legs
        out = []
        for s, d, m in zip(req.pending[0].tolist(), a.dock[0].tolist(), path):
            loaded, back = (pick_dock[s][d], home[d]) if d >= 0 else (to_nearest[s], nearest_home[s])
            need = b.drain_per_m_empty * (m + back) + b.drain_per_m_loaded * loaded + 2 * b.drain_per_lift
            out.append(battery - need >= b.reserve)
        return out

    def assess(self, req) -> tuple[int, np.ndarray]:
        """(the charger the vehicle goes to or -1, (1, P, F) float32 features): what Hierarchy.charge and
        features give for this state."""
        path = self.path_m(req)
        open_ = self.feasible(req, path)
        return self.charger(req, open_), self.features(req, open_, path)

    def charger(self, req, open_: list[bool]) -> int:
        """Hierarchy.charge's: the charger nearest a vehicle with a battery that can take none of its tasks, else -1."""
        if any(open_) or math.isnan(float(req.attrs.battery[0])):
            return -1
        return int(self.rule.charge(req, np.zeros((1, len(open_)), bool))[0])

    def candidates(self, req) -> tuple[list[bool], int]:
        """Hierarchy.candidates' row: (which pending tasks the levels of rule.order above traffic and path leave,
        the charger the vehicle goes to or -1)."""
        path = self.path_m(req)
        open_ = self.feasible(req, path)
        keep = [True] * len(path)
        for key in [[0 if o else LATEST for o in open_], *(self.level_key(req, lv, path) for lv in self.upper)]:
            least = min(k for k, kept in zip(key, keep) if kept)
            keep = [kept and k == least for k, kept in zip(key, keep)]
        return keep, self.charger(req, open_)

    def level_key(self, req, level: str, path: list[float]) -> list[int]:
        """Hierarchy.level_keys' row for the levels above traffic and path (smaller is better)."""
        a = req.attrs
        if level == "priority":
            return [-q for q in a.priority[0].tolist()]
        due = a.due_s[0].tolist()
        if level == "due":
            due = [d if math.isfinite(d) and d - m / self.speed < self.at_risk else math.inf for d, m in zip(due, path)]
        elif level != "deadline":
            return self.rule.level_keys(req, level)[0].tolist()       # names a level it does not know: its error
        return [round(d * 1e3) if math.isfinite(d) else LATEST for d in due]

    def features(self, req, open_: list[bool], path: list[float]) -> np.ndarray:
        """Hierarchy.features' row, (1, P, F) float32."""
        a = req.attrs
        due_s, prio = a.due_s[0].tolist(), a.priority[0].tolist()
        timed = [o and math.isfinite(d) for o, d in zip(open_, due_s)]
        p = len(path)
        risky, first, earliest, due_f, slack_f = [False] * p, [False] * p, [False] * p, [2.0] * p, [4.0] * p
        if any(timed):
            due = [d if t else math.inf for d, t in zip(due_s, timed)]
            slack = [d - m / self.speed for d, m in zip(due, path)]
            risky = [t and s < self.at_risk for t, s in zip(timed, slack)]
            least = min([d for d, r in zip(due, risky) if r], default=math.inf)
            first = [r and d == least for r, d in zip(risky, due)]
            if not self.deadline:                 # as Hierarchy.features: a due time not at risk reads as none
                timed, earliest = risky, first
            else:
                least = min([d for d, t in zip(due, timed) if t], default=math.inf)
                earliest = [t and d == least for t, d in zip(timed, due)]
            scale = max(self.at_risk, 1.0)
            due_f = [min(max(d / DUE_SCALE_S, -1), 2) if t else 2.0 for d, t in zip(due_s, timed)]
            slack_f = [min(max(s / scale, -2), 4) if t else 4.0 for s, t in zip(slack, timed)]
        top = max([q for q, o in zip(prio, open_) if o], default=None)
        battery = float(a.battery[0])
        battery = 1.0 if math.isnan(battery) else battery
        rows = [(o, r, f, e, o and q == top, min(max(q, -3), 3) / 3, d, s, battery)
                for o, r, f, e, q, d, s in zip(open_, risky, first, earliest, prio, due_f, slack_f)]
        return np.array(rows, np.float32).reshape(1, p, len(FEATURES))
