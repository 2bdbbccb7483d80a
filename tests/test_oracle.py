"""The hierarchical oracle, STD and TISA: hand-built states with known answers, a property test of the
vectorised rules against the plain one with a real path search per call, and the paper's TISA figures
on paper_two_aisle, with tolerances from the sample's standard error."""
from __future__ import annotations

from math import comb

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import grid_dijkstra
from pipeline.config import Scenario
from pipeline.core.grid import AREA
from pipeline.core.oracle import (aisle_counts, naive_oracle, oracle_choice, oracle_order, oracle_ranking, std_choice,
                                  ties_oracle, tisa)
from pipeline.core.states import draw

# A toy table: 6 slots over 3 aisles, 4 cells. dist[slot, cell] in metres.
TOY_AISLE = np.array([0, 0, 1, 1, 2, 2])
TOY_DIST = np.array([[1.0, 9.0, 5.0, 3.0],
                     [2.0, 8.0, 5.0, 3.0],
                     [9.0, 1.0, 5.0, 3.0],
                     [8.0, 2.0, 5.0, 3.0],
                     [7.0, 7.0, 5.0, 3.0000004],   # float32 3.0000005: equal to 3.0 at the micrometre
                     [6.0, 6.0, 5.0, 3.0]], np.float32)


def one(vehicle, pending, dest):
    v, p = np.array([vehicle]), np.array([pending])
    d = np.array([dest], dtype=np.int64).reshape(1, -1)
    return (int(oracle_choice(TOY_DIST, TOY_AISLE, 3, v, p, d)[0]), int(std_choice(TOY_DIST, v, p)[0]),
            int(tisa(TOY_AISLE, 3, oracle_choice(TOY_DIST, TOY_AISLE, 3, v, p, d), d)[0]))


def test_traffic_beats_distance():
    # Slot 0 (aisle 0) is 1 m away, slot 2 (aisle 1) 9 m; one other vehicle is headed for aisle 0.
    oracle, std, t = one(vehicle=0, pending=[0, 2], dest=[1])
    assert (oracle, std, t) == (2, 0, 1)


def test_distance_decides_among_equally_busy_aisles():
    # Aisles 1 and 2 carry one destination each, aisle 0 two: among slots 3 (8 m) and 5 (6 m), 5.
    oracle, std, t = one(vehicle=0, pending=[0, 3, 5], dest=[1, 0, 2, 4])
    assert (oracle, std, t) == (5, 0, 2)
    # With no destinations at all the oracle is STD.
    assert one(vehicle=1, pending=[0, 3, 5], dest=[])[:2] == (3, 3)


def test_ties_go_to_the_task_listed_first():
    # From cell 2 every slot is 5 m away: the smallest slot index wins, whatever the pending order.
    assert one(vehicle=2, pending=[5, 3, 1], dest=[])[:2] == (1, 1)
    assert one(vehicle=2, pending=[5, 3], dest=[])[:2] == (3, 3)
    # Cell 3: slot 4 is 3.0000005 m (float32), slot 5 3.0 m: equal at the micrometre, so slot 4.
    assert one(vehicle=3, pending=[5, 4], dest=[])[:2] == (4, 4)
    # Equal traffic and distance across aisles: still the first listed.
    assert one(vehicle=2, pending=[4, 2], dest=[0])[:2] == (2, 2)
    # Two micrometres are not a tie.
    dist = np.array([[3.000002], [3.0]], np.float32)
    assert std_choice(dist, np.array([0]), np.array([[0, 1]])).tolist() == [1]


def test_tie_groups_mark_the_tasks_the_rule_ranks_equal():
    # Cell 2: every slot is 5 m away. With slot 1's aisle 0 busy, slots 3 and 5 tie first, then slot 1.
    v, pending, dest = np.array([2, 0]), np.array([[5, 3, 1], [0, 3, 5]]), np.array([[0], [4]])
    order = oracle_order(TOY_DIST, TOY_AISLE, 3, v, pending, dest)
    assert order.tolist() == [[3, 5, 1], [0, 3, 5]]
    ranked, groups = oracle_ranking(TOY_DIST, TOY_AISLE, 3, v, pending, dest)
    assert np.array_equal(ranked, order)
    assert groups.tolist() == [[0, 0, 1], [0, 1, 2]]          # cell 0: 1, 8 and 6 m (slot 5's aisle busy)
    # A tied task is as good as the oracle's; a farther one, or one in a busier aisle, is not.
    assert ties_oracle(TOY_DIST, TOY_AISLE, 3, v, dest, np.array([5, 3]), order[:, 0]).tolist() == [True, False]
    assert ties_oracle(TOY_DIST, TOY_AISLE, 3, v[:1], dest[:1], np.array([1]), order[:1, 0]).tolist() == [False]


def test_tisa_and_aisle_counts():
    dest = np.array([[0, 1, 2], [4, 5, 3]])
    assert aisle_counts(TOY_AISLE, dest, 3).tolist() == [[2, 1, 0], [0, 1, 2]]
    assert tisa(TOY_AISLE, 3, np.array([1, 1]), dest).tolist() == [3, 1]
    assert tisa(TOY_AISLE, 3, np.array([5, 5]), dest).tolist() == [1, 3]


def test_ties_on_the_real_grid(paper_grid):
    """T001 and T017 face each other across aisle A1 (x 1.8 and 4.2 at y 4.2): from the cell between
    them (x 3.0) both are 1.2 m away; the oracle and STD take T001, listed first."""
    g = paper_grid
    h, w = g.shape
    cell = int(np.flatnonzero((np.abs(g.cell_centres(np.arange(h * w)) - [3.0, 4.2]) < 1e-6).all(axis=1))[0])
    tol = g.dist.unit / 2                                     # the table keeps multiples of its unit
    assert np.isclose(g.dist[0, cell], 1.2, atol=tol) and g.dist[0, cell] == g.dist[16, cell]
    pending = np.array([[16, 0]])
    assert std_choice(g.dist, np.array([cell]), pending).tolist() == [0]
    assert oracle_choice(g.dist, g.task_aisle, 2, np.array([cell]), pending, np.array([[40]])).tolist() == [0]


# ---------------------------------------------------------------- property test

@pytest.fixture(scope="module")
def path_search(paper_grid):
    """dist_fn(cell, slot): a fresh Dijkstra from the vehicle's cell on the layout's grid, per call."""
    area = paper_grid.cells == AREA
    calls = []

    def dist_fn(cell, slot):
        calls.append(1)
        return float(grid_dijkstra(area, paper_grid.cell_size, int(cell))[paper_grid.pick[slot]])
    dist_fn.calls = calls
    return dist_fn


@st.composite
def batches(draw_, n_slots: int, n_area: int):
    p = draw_(st.integers(1, 6))
    o = draw_(st.integers(0, 5))
    n_aisles = draw_(st.integers(1, 4))
    task_aisle = np.array(draw_(st.lists(st.integers(0, n_aisles - 1), min_size=n_slots, max_size=n_slots)))
    n = draw_(st.integers(1, 6))
    states = [draw_(st.permutations(range(n_slots)).map(lambda s: s[:p + o])) for _ in range(n)]
    vehicles = draw_(st.lists(st.integers(0, n_area - 1), min_size=n, max_size=n))
    return task_aisle, n_aisles, np.array(vehicles), np.array([s[:p] for s in states]), \
        np.array([s[p:] for s in states], dtype=np.int64).reshape(n, o)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_vectorised_rules_equal_the_naive_rule(paper_grid, path_search, data):
    area = paper_grid.area_cells
    task_aisle, n_aisles, vi, pending, dest = data.draw(batches(len(paper_grid.task_ids), len(area)))
    vehicle = area[vi]
    oracle = oracle_choice(paper_grid.dist, task_aisle, n_aisles, vehicle, pending, dest)
    std = std_choice(paper_grid.dist, vehicle, pending)
    for i in range(len(vehicle)):
        assert oracle[i] == naive_oracle(path_search, task_aisle, vehicle[i], pending[i], dest[i])
        assert std[i] == naive_oracle(path_search, task_aisle, vehicle[i], pending[i], [])
    # The whole order: each next slot is the naive rule's choice among those not yet taken.
    order = oracle_order(paper_grid.dist, task_aisle, n_aisles, vehicle, pending, dest)
    for i in range(len(vehicle)):
        rest = list(pending[i])
        for slot in order[i]:
            assert slot == naive_oracle(path_search, task_aisle, vehicle[i], rest, dest[i])
            rest.remove(slot)


# ---------------------------------------------------------------- TISA on the paper's layout

def exact_oracle_tisa(slots_per_aisle: int, pending: int, others: int) -> float:
    """E[TISA] of the oracle with two aisles of equal size and uniform distinct slots: it depends only
    on how many pending tasks and destinations fall in each aisle (hypergeometric), not on the map."""
    total = expected = 0
    for d1 in range(others + 1):
        for p1 in range(pending + 1):
            d2, p2 = others - d1, pending - p1
            w = (comb(slots_per_aisle, d1 + p1) * comb(d1 + p1, d1) *
                 comb(slots_per_aisle, d2 + p2) * comb(d2 + p2, d2))
            total += w
            expected += w * (1 + min(d for d, p in ((d1, p1), (d2, p2)) if p))
    return expected / total


@pytest.mark.parametrize("pending, paper_oracle", [(3, 1.92), (5, 1.80)])
def test_tisa_matches_the_paper(paper_grid, pending, paper_oracle):
    n = 20_000
    sc = Scenario(f"tisa{pending}", vehicles=4, pending=pending, train=0, test=n)
    states = draw(paper_grid, sc, n, seed=2024, split="test")
    t_oracle = tisa(paper_grid.task_aisle, 2, states.oracle, states.dest)
    t_std = tisa(paper_grid.task_aisle, 2, states.std, states.dest)
    # Four standard errors of the mean, from the sample; the paper's figures carry two decimals (+-0.005).
    se_oracle, se_std = (4 * t.std(ddof=1) / np.sqrt(n) for t in (t_oracle, t_std))
    assert 0.005 < se_oracle < 0.03 and 0.01 < se_std < 0.04
    exact = exact_oracle_tisa(32, pending, 3)
    assert abs(exact - paper_oracle) < 0.006                      # 1.9204 and 1.7944
    assert abs(t_oracle.mean() - exact) < se_oracle
    assert abs(t_oracle.mean() - paper_oracle) < se_oracle + 0.005
    assert abs(t_std.mean() - 2.48) < se_std + 0.005
    assert t_std.mean() - t_oracle.mean() > 0.5                   # the whole point of the paper
    # The oracle never does worse than STD on a state, and both pick a pending task.
    assert (t_oracle <= t_std).all()
    assert (states.oracle[:, None] == states.pending).any(axis=1).all()
