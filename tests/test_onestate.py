"""core.onestate: one state's path, feasibility, charge and features are the batch methods' row, bit for bit."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings as hyp_settings, strategies as st

from pipeline.config import Settings
from pipeline.core.attributes import Attributes, Hierarchy
from pipeline.core.onestate import OneState
from pipeline.core.policy import Requests

CHARGERS = {"C1": (0.6, 1.8), "C2": (11.4, 19.8)}     # paper_two_aisle's lower-left and upper-right corners


@pytest.fixture(scope="module")
def grid(paper_grid):
    return dataclasses.replace(paper_grid, charger_ids=list(CHARGERS), charger_xy=np.array(list(CHARGERS.values())),
                               dock_ids=["D1", "D2"], dock_xy=np.array([(6.0, 1.8), (0.6, 10.2)]))


def states(grid, n, p, seed, low):
    """n single states of up to p pending tasks (short ones padded with their first), attributes drawn wide:
    due times from past due to far off, classes -5 to 5, named docks, batteries from `low`."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        k = int(rng.integers(1, p + 1))
        slots = rng.choice(len(grid.task_ids), k, replace=False)
        pending = np.concatenate([slots, np.repeat(slots[:1], p - k)])[None]
        pick = lambda a: np.concatenate([a, np.repeat(a[:1], p - k)])[None]
        attrs = Attributes(pick(rng.integers(-5, 6, k) * (rng.random(k) < 0.5)),
                           pick(np.where(rng.random(k) < 0.6, rng.uniform(-30, 400, k), np.inf)),
                           pick(np.where(rng.random(k) < 0.5, rng.integers(0, 2, k), -1)),
                           np.where(rng.random(1) < 0.8, rng.uniform(low, low + 0.3, 1), np.nan))
        counts = rng.integers(0, 3, (1, len(grid.aisle_names)))
        vehicle = rng.choice(grid.area_cells, 1)
        out.append(Requests(vehicle, pending, np.array([k]), counts, [[]], attrs))
    return out


def same_as_the_batch(rule, req):
    one = OneState(rule)
    path = one.path_m(req)
    assert np.array_equal(np.array([path]), rule.path_m(req))
    feasible = rule.feasible(req)
    assert one.feasible(req, path) == feasible[0].tolist()
    charge, features = one.assess(req)
    assert charge == rule.charge(req, feasible)[0]
    assert features.dtype == np.float32 and np.array_equal(features, rule.features(req))
    return charge


@hyp_settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**31), p=st.integers(1, 6), low=st.floats(0.0, 0.6), deadline=st.booleans(),
       at_risk=st.sampled_from([0.0, 60.0, 300.0]))
def test_one_state_is_the_batch_row(grid, seed, p, low, deadline, at_risk):
    cfg = Settings()
    order = ("deadline", "priority", "traffic", "path") if deadline else cfg.rule.order
    # a battery that drains 100 times faster: on this small floor, errands then cost about as much as the
    # batteries drawn hold, and feasibility differs task by task
    battery = dataclasses.replace(cfg.battery, drain_per_m_empty=0.005, drain_per_m_loaded=0.008, drain_per_lift=0.02)
    rule = Hierarchy(grid, dataclasses.replace(cfg, battery=battery, rule=dataclasses.replace(
        cfg.rule, order=order, at_risk_s=at_risk)))
    for req in states(grid, 10, p, seed, low):
        same_as_the_batch(rule, req)


def test_a_vehicle_that_can_take_nothing_is_sent_to_the_charger_the_batch_sends_it_to(grid):
    rule = Hierarchy(grid)
    charges = [same_as_the_batch(rule, req) for req in states(grid, 40, 4, 7, 0.0)]
    assert any(c >= 0 for c in charges) and any(c < 0 for c in charges)


@pytest.mark.parametrize("head", [True, False], ids=["reading", "within_the_upper_levels"])
def test_a_model_decides_a_state_alone_as_in_a_batch(grid, paper, head):
    """The committed paper_two_aisle model, which reads the attributes, and the same without its attribute head
    (deciding within what the rule's upper levels leave): each state decided alone (the numbers of core.onestate)
    and all of them as one batch (the batch methods) give the same answers."""
    from conftest import REPO
    from pipeline.artifacts.policy import load_policy
    layout, artifacts = paper
    model = load_policy(artifacts / layout.name, grid, REPO / "artifacts" / "paper_two_aisle" / "promoted")
    model.export_one = False                          # the eager network both ways
    if not head:
        for net in model.nets.values():
            net.attribute_head = None
    rule = Hierarchy(grid)
    reqs = states(grid, 150, 5, 11, 0.0)
    alone = [model.decide(grid, r, rule) for r in reqs]
    batch = Requests(np.concatenate([r.vehicle for r in reqs]), np.concatenate([r.pending for r in reqs]),
                     np.concatenate([r.n_pending for r in reqs]), np.concatenate([r.counts for r in reqs]),
                     [[] for _ in reqs], Attributes(*(np.concatenate([getattr(r.attrs, f) for r in reqs]) for f in
                                                     ("priority", "due_s", "dock", "battery"))))
    chosen, confidence = model.decide(grid, batch, rule)
    assert [int(c[0]) for c, _ in alone] == chosen.tolist()
    assert np.allclose([float(c[0]) for _, c in alone], confidence, atol=1e-6)
    assert (chosen < 0).any() and (chosen >= 0).any()          # charge decisions and tasks both


@hyp_settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**31), p=st.integers(1, 6), low=st.floats(0.0, 0.6),
       order=st.permutations(["due", "priority", "traffic", "path"]), at_risk=st.sampled_from([0.0, 60.0, 300.0]),
       deadline=st.booleans())
def test_the_candidates_of_one_state_are_the_batch_row(grid, seed, p, low, order, at_risk, deadline):
    cfg = Settings()
    order = [("deadline" if deadline and lv == "due" else lv) for lv in order]
    battery = dataclasses.replace(cfg.battery, drain_per_m_empty=0.005, drain_per_m_loaded=0.008, drain_per_lift=0.02)
    rule = Hierarchy(grid, dataclasses.replace(cfg, battery=battery, rule=dataclasses.replace(
        cfg.rule, order=tuple(order), at_risk_s=at_risk)))
    one = OneState(rule)
    for req in states(grid, 10, p, seed, low):
        keep, charge = rule.candidates(req)
        assert one.candidates(req) == (keep[0].tolist(), charge[0])
