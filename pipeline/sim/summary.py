"""The figures of one shift, from its trace (fleet.Trace): today's (pallets, waits, TISA, traffic), and with
orders and batteries (orders.py) the late tasks by priority class, the wait of high-priority tasks, the vehicles
stranded and the time spent charging. A figure of a feature that is off is None (a table shows n/a).

Today's: pallets per hour (dropped at a dock); wait from a task's arrival to a vehicle reaching its slot (the
start of the pick; `wait_mean_all_s` also counts tasks never reached, until the end of the shift); TISA in the
loop: at each dispatch, 1 + the other vehicles' destinations in the chosen task's aisle (the paper's
definition, what the policy sees; `aisle_vehicles_at_dispatch` counts the other vehicles physically in that
aisle instead); pending tasks at each dispatch (1.0: no choice was ever made, and every policy is the same).

Late. A task with a due time is judged when a vehicle reached its slot (the pick started) or its due time passed
within the shift; it is late when the pick started after its due time or never did. Minutes late: from the due
time to the start of the pick, or to the end of the shift for a task never reached (a lower bound, as
`wait_mean_all_s` is). `late_mean_min` is the mean over the late tasks (None when none is late).
Charging: vehicle-seconds on a charger (plugged in, until full or the end of the shift), and their share of the
fleet's time (vehicles x shift seconds); `charger_wait_s` the time spent waiting at a full charger,
`to_charger_s` driving to one.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..config import Simulate

# The phases of a vehicle (fleet.py drives them; Trace.end_phase records them).
IDLE, TO_PICK, PICKING, TO_DOCK, DROPPING, TO_CHARGER, CHARGING, STRANDED = range(8)
PHASES = ("idle", "to_pick", "picking", "to_dock", "dropping", "to_charger", "charging", "stranded")
SERVICES = (PICKING, DROPPING, CHARGING)     # phases that end at `until`


@dataclass
class Trace:
    """What happened, for the summary and the tests. Task arrays are by task in order of appearance."""
    task_slot: list = field(default_factory=list)       # slot index
    arrived: list = field(default_factory=list)         # s
    assigned: list = field(default_factory=list)        # s (nan: never)
    reached: list = field(default_factory=list)         # s, vehicle at the slot, pick starts (nan: never)
    picked: list = field(default_factory=list)          # s, pallet on the forks (nan: never)
    dropped: list = field(default_factory=list)         # s, pallet at a dock (nan: never)
    vehicle: list = field(default_factory=list)         # vehicle index (-1: none)
    tisa: list = field(default_factory=list)            # per dispatch
    aisle_vehicles: list = field(default_factory=list)  # per dispatch: others physically in the chosen aisle
    choices: list = field(default_factory=list)         # per dispatch: pending tasks the vehicle chose among
    lost_arrivals: int = 0                              # arrivals that found no free slot
    distance_m: float = 0.0
    traffic_lost_s: float = 0.0                         # vehicle-seconds beyond free flow
    blocked_s: float = 0.0                              # vehicle-seconds waiting to enter a held aisle cell
    busy_s: float = 0.0                                 # vehicle-seconds not idle
    sharing_s: float = 0.0                              # seconds during which two vehicles held one aisle cell
    sidesteps: int = 0
    mouth_waits: list = field(default_factory=list)     # aisle_exclusive: s waited at the mouth, per entry
    aisle_entries: list = field(default_factory=list)   # aisle_exclusive: (s, zone, vehicle) per entry, in order
    end_phase: list = field(default_factory=list)       # phase of each vehicle at the end
    priority: list = field(default_factory=list)        # per task: class (orders.py; 0 without orders)
    due: list = field(default_factory=list)             # per task: s, its due time (inf: none)
    dock: list = field(default_factory=list)            # per task: its dock's index in tasks.yaml (-1: nearest)
    charges: list = field(default_factory=list)         # per charge: vehicle, charger, decided, arrived, plugged, done
    stranded: list = field(default_factory=list)        # per vehicle: s it ran out (nan: never); batteries only
    battery_end: list = field(default_factory=list)     # per vehicle: state of charge at the end; batteries only
    reassigned: list = field(default_factory=list)      # planner: (s, task, from vehicle, to vehicle or -1)



def r(x, nd=4):
    return None if x is None or not math.isfinite(x) else round(float(x), nd)


def summarise(tr, cfg: Simulate) -> dict:
    """The figures of one shift (plain Python numbers; the same trace gives the same dict)."""
    picked, dropped = np.isfinite(tr.picked), np.isfinite(tr.dropped)
    assigned, reached = np.isfinite(tr.assigned), np.isfinite(tr.reached)
    wait = np.array(tr.reached)[reached] - np.array(tr.arrived)[reached]       # s, arrival -> vehicle at the slot
    end = cfg.hours * 3600.0
    pending_age = end - np.array(tr.arrived)[~assigned] if (~assigned).any() else np.zeros(0)
    # The same, with tasks no vehicle reached counted until the end of the shift (a lower bound on their wait):
    # without them a rule that leaves far tasks waiting looks better than it is.
    wait_all = np.where(reached, np.array(tr.reached), end) - np.array(tr.arrived) if tr.arrived else np.zeros(0)
    return {
        "pallets_per_hour": r(dropped.sum() / cfg.hours),
        "wait_mean_s": r(wait.mean()) if len(wait) else None,
        "wait_p95_s": r(np.percentile(wait, 95)) if len(wait) else None,
        "wait_mean_all_s": r(wait_all.mean()) if len(wait_all) else None,
        "tisa_mean": r(np.mean(tr.tisa)) if tr.tisa else None,
        "aisle_vehicles_at_dispatch": r(np.mean(tr.aisle_vehicles)) if tr.aisle_vehicles else None,
        "traffic_lost_s": r(tr.traffic_lost_s, 2),
        "blocked_s": r(tr.blocked_s, 2),
        "distance_m": r(tr.distance_m, 2),
        "dispatches": len(tr.tisa),
        "pending_at_dispatch": r(np.mean(tr.choices)) if tr.choices else None,   # 1.0: nothing to choose
        "dispatches_with_a_choice": int((np.array(tr.choices) > 1).sum()),
        "utilisation": r(tr.busy_s / (end * cfg.vehicles)),
        "tasks": {"appeared": len(tr.task_slot), "picked": int(picked.sum()), "dropped": int(dropped.sum()),
                  "pending_at_end": int((~assigned).sum()), "assigned_not_picked": int((assigned & ~picked).sum()),
                  "carried_at_end": int((picked & ~dropped).sum()), "lost_no_free_slot": tr.lost_arrivals},
        "oldest_pending_s": r(pending_age.max(), 2) if len(pending_age) else 0.0,
        "aisle_cell_sharing_s": r(tr.sharing_s, 2),
        "sidesteps": tr.sidesteps,
        "traffic_share": r(tr.traffic_lost_s / (end * cfg.vehicles), 6),     # of the fleet's vehicle-seconds
        "mouth_wait_mean_s": r(np.mean(tr.mouth_waits), 2) if tr.mouth_waits else None,
        "mouth_wait_p95_s": r(np.percentile(tr.mouth_waits, 95), 2) if tr.mouth_waits else None,
        "pallets_by_hour": np.bincount((np.array(tr.dropped)[dropped] // 3600).astype(int),
                                       minlength=math.ceil(cfg.hours)).tolist(),
    }


def order_figures(tr, cfg: Simulate) -> dict:
    """Late tasks (all, by priority class) and the wait of high-priority tasks (class >= 1)."""
    end = cfg.hours * 3600.0
    arrived, reached = np.array(tr.arrived, float), np.array(tr.reached, float)
    due, prio = np.array(tr.due, float), np.array(tr.priority, np.int64)
    has_due = np.isfinite(due)
    judged = has_due & (np.isfinite(reached) | (due <= end))
    late = judged & ~(reached <= due)                               # nan (never reached): late
    minutes = (np.where(np.isfinite(reached), reached, end) - np.where(has_due, due, 0.0)) / 60.0

    def of(rows: np.ndarray) -> dict:
        seen = rows & np.isfinite(reached)
        return {"tasks": int(rows.sum()), "due": int((rows & judged).sum()), "late": int((rows & late).sum()),
                "late_share": r((rows & late).sum() / (rows & judged).sum()) if (rows & judged).any() else None,
                "late_mean_min": r(minutes[rows & late].mean()) if (rows & late).any() else None,
                "wait_mean_s": r((reached - arrived)[seen].mean()) if seen.any() else None}
    every, high = of(np.ones(len(due), bool)), of(prio >= 1)
    return {"late_share": every["late_share"], "late_mean_min": every["late_mean_min"],
            "late_share_high": high["late_share"], "wait_mean_high_s": high["wait_mean_s"],
            "by_priority": {str(c): of(prio == c) for c in np.unique(prio).tolist()}}


def battery_figures(tr, cfg: Simulate) -> dict:
    """Vehicles stranded, the tasks they held, charges and the time spent on them; None without batteries."""
    if not cfg.battery:
        return {k: None for k in ("stranded", "stranded_tasks", "charges", "charging_s", "charging_share",
                                  "charger_wait_s", "to_charger_s", "battery_end_mean")}
    end = cfg.hours * 3600.0
    stranded = np.isfinite(tr.stranded)
    charges = np.array(tr.charges, float).reshape(-1, 6)           # vehicle, charger, decided, arrived, plugged, done
    until = [np.where(np.isfinite(charges[:, k]), charges[:, k], end) for k in (3, 4, 5)]

    def spent(start: int, stop: np.ndarray) -> float:
        have = np.isfinite(charges[:, start])
        return float((stop - charges[:, start])[have].sum())
    held = [k for k, v in enumerate(tr.vehicle) if v >= 0 and stranded[v] and not np.isfinite(tr.dropped[k])]
    charging = spent(4, until[2])
    return {"stranded": int(stranded.sum()), "stranded_tasks": len(held), "charges": len(charges),
            "charging_s": r(charging, 2), "charging_share": r(charging / (end * cfg.vehicles), 6),
            "charger_wait_s": r(spent(3, until[1]), 2), "to_charger_s": r(spent(2, until[0]), 2),
            "battery_end_mean": r(np.mean(tr.battery_end))}
