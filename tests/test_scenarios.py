"""Stage 3, scenarios: seeded states are reproducible to the byte, valid, labelled, and rendered as the
network's five channels; the stage and its command line write what they say."""
from __future__ import annotations

import hashlib
import shutil

import numpy as np
import pytest

from conftest import files_under
from pipeline.stages import scenarios
from pipeline.audit import read_log
from pipeline.config import Scenario
from pipeline.core.grid import AREA
from pipeline.core.oracle import aisle_counts, oracle_choice, oracle_order, std_choice
from pipeline.core.states import (CHANNELS, draw, frame_of, relocate_destinations, render, sample_states, split_rng,
                                to_rgb)

SMALL = {"scenarios": [{"name": "s1", "vehicles": 4, "pending": 3, "train": 300, "test": 200},
                       {"name": "s2", "vehicles": 4, "pending": 5, "train": 300, "test": 200}]}


def artifacts_with_layout(paper, root):
    """A fresh artifacts root holding only the session's ingested layout.npz."""
    layout, artifacts = paper
    out = root / layout.name
    out.mkdir(parents=True)
    shutil.copy(artifacts / layout.name / "layout.npz", out / "layout.npz")
    return root


def run_stage(paper, root, **overrides):
    layout, _ = paper
    art = artifacts_with_layout(paper, root)
    hashes = scenarios.run(layout, art, {**SMALL, **overrides})
    return art / layout.name / "scenarios", hashes


def test_same_seed_same_bytes_and_hashes(paper, tmp_path):
    a, hashes_a = run_stage(paper, tmp_path / "a", seed=7)
    b, hashes_b = run_stage(paper, tmp_path / "b", seed=7)
    assert sorted(hashes_a) == ["s1-test.npz", "s1-train.npz", "s2-test.npz", "s2-train.npz"]
    assert hashes_a == hashes_b
    for name, sha in hashes_a.items():
        assert (a / name).read_bytes() == (b / name).read_bytes()
        assert hashlib.sha256((a / name).read_bytes()).hexdigest() == sha
    # The log of the run records the same hashes.
    layout, _ = paper
    (log_name,) = [n for n in files_under(tmp_path / "a" / layout.name) if n.startswith("logs/scenarios-")]
    log = read_log(tmp_path / "a" / layout.name / log_name)
    assert {m["metrics"]["sha256"] for m in log["messages"]["/dataset"]} == set(hashes_a.values())
    assert log["messages"]["/metrics"][-1]["metrics"]["datasets"] == hashes_a


def test_different_seed_different_states(paper, tmp_path):
    a, hashes_a = run_stage(paper, tmp_path / "a", seed=7)
    b, hashes_b = run_stage(paper, tmp_path / "b", seed=8)
    for name in hashes_a:
        assert hashes_a[name] != hashes_b[name]
        with np.load(a / name) as za, np.load(b / name) as zb:
            assert not np.array_equal(za["pending"], zb["pending"])


def test_splits_and_scenarios_are_independent_streams(paper_grid):
    sc = Scenario("s1", 4, 3, 0, 0)
    train, test = draw(paper_grid, sc, 100, 0, "train"), draw(paper_grid, sc, 100, 0, "test")
    assert not np.array_equal(train.pending, test.pending)
    again = draw(paper_grid, sc, 100, 0, "train")
    assert all(np.array_equal(x, y) for x, y in zip(train.arrays().values(), again.arrays().values()))
    other = draw(paper_grid, Scenario("s9", 4, 3, 0, 0), 100, 0, "train")
    assert not np.array_equal(train.vehicle, other.vehicle)


@pytest.mark.parametrize("vehicles, pending", [(4, 3), (4, 5), (1, 2), (6, 8)])
def test_states_are_valid(paper_grid, vehicles, pending):
    n = 3000
    sc = Scenario("v", vehicles, pending, 0, 0)
    s = draw(paper_grid, sc, n, 3, "train")
    assert s.vehicle.shape == (n,) and s.pending.shape == (n, pending) and s.dest.shape == (n, vehicles - 1)
    assert (paper_grid.cells.ravel()[s.vehicle] == AREA).all()
    slots = np.concatenate([s.pending, s.dest], axis=1)
    assert ((slots >= 0) & (slots < 64)).all()
    srt = np.sort(slots, axis=1)
    assert (np.diff(srt, axis=1) > 0).all()                         # all distinct in each state
    assert (np.diff(s.pending, axis=1) > 0).all()                   # pending ascending, as documented
    assert np.array_equal(s.oracle, oracle_choice(paper_grid.dist, paper_grid.task_aisle, 2, s.vehicle,
                                                  s.pending, s.dest))
    assert np.array_equal(s.std, std_choice(paper_grid.dist, s.vehicle, s.pending))
    # Uniform: every operating-area cell and every slot shows up over 3000 states.
    assert len(np.unique(s.vehicle)) == len(paper_grid.area_cells)
    assert len(np.unique(slots)) == 64


def test_sampling_in_chunks_gives_distinct_slots_per_state(paper_grid):
    vehicle, pending, dest = sample_states(paper_grid, Scenario("s", 4, 5, 0, 0), 1000,
                                           split_rng(0, Scenario("s"), "train"), chunk=64)
    slots = np.sort(np.concatenate([pending, dest], axis=1), axis=1)
    assert (np.diff(slots, axis=1) > 0).all() and len(vehicle) == 1000


def test_render(paper_grid):
    g = paper_grid
    frame = frame_of(g)
    # The operating area's bounding box: rows 1..22, columns 1..10 of the 24 x 12 grid.
    assert frame.shape == (22, 10) and (frame.rows, frame.cols) == (slice(1, 23), slice(1, 11))
    s = draw(g, Scenario("r", 4, 5, 0, 0), 50, 1, "train")
    x = render(frame, s.vehicle, s.pending, s.dest)
    assert x.shape == (50, len(CHANNELS), 22, 10) and x.dtype == np.uint8
    assert set(np.unique(x).tolist()) == {0, 1}
    v, p, d, obstacles, free = (x[:, CHANNELS.index(c)] for c in CHANNELS)
    assert (v.sum(axis=(1, 2)) == 1).all()
    assert (p.sum(axis=(1, 2)) == 5).all() and (d.sum(axis=(1, 2)) == 3).all()
    assert ((obstacles + free) == 1).all()
    assert np.array_equal(free[0], (g.cells == AREA)[1:23, 1:11])
    for i in range(50):
        r, c = divmod(int(s.vehicle[i]), 12)
        assert v[i, r - 1, c - 1] == 1
        for slot in s.pending[i]:
            r, c = divmod(int(g.pick[slot]), 12)
            assert p[i, r - 1, c - 1] == 1
        for slot in s.dest[i]:
            r, c = divmod(int(g.pick[slot]), 12)
            assert d[i, r - 1, c - 1] == 1
    # Vehicle, pending and destinations lie on free cells only.
    assert not (x[:, :3] & obstacles[:, None]).any()
    rgb = to_rgb(x[0])
    assert rgb.shape == (22, 10, 3) and tuple(rgb[np.nonzero(v[0])][0]) == (40, 90, 230)


def test_render_without_other_vehicles(paper_grid):
    s = draw(paper_grid, Scenario("solo", 1, 3, 0, 0), 5, 0, "train")
    x = render(frame_of(paper_grid), s.vehicle, s.pending, s.dest)
    assert x[:, 2].sum() == 0 and (x[:, 1].sum(axis=(1, 2)) == 3).all()


def test_stage_files_and_samples(paper, tmp_path):
    out, _ = run_stage(paper, tmp_path / "a", seed=0)
    for sc, p in (("s1", 3), ("s2", 5)):
        for split, n in (("train", 300), ("test", 200)):
            with np.load(out / f"{sc}-{split}.npz") as z:
                assert sorted(z.files) == ["dest", "oracle", "pending", "std", "vehicle"]
                assert z["pending"].shape == (n, p) and z["dest"].shape == (n, 3)
        png = (out / f"{sc}-samples.png").read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 1000


def test_scenarios_cli_with_small_sizes(paper, tmp_path, cli):
    layout, _ = paper
    art = artifacts_with_layout(paper, tmp_path / "art")
    result = cli("--artifacts", art, "scenarios", layout, "--train", 40, "--test", 30, "--seed", 5)
    assert result.returncode == 0, result.stderr
    out = art / layout.name / "scenarios"
    for sc in ("s1", "s2"):
        with np.load(out / f"{sc}-train.npz") as z:
            assert len(z["vehicle"]) == 40
        with np.load(out / f"{sc}-test.npz") as z:
            assert len(z["vehicle"]) == 30
    assert "s1 (V=4, P=3) train: 40 states" in result.stdout
    # One scenario from --vehicles/--pending, named after them.
    result = cli("--artifacts", art, "scenarios", layout, "--vehicles", 3, "--pending", 4,
                     "--train", 20, "--test", 10)
    assert result.returncode == 0, result.stderr
    with np.load(out / "v3p4-train.npz") as z:
        assert z["pending"].shape == (20, 4) and z["dest"].shape == (20, 2)


def test_scenarios_cli_refuses_too_many_slots(paper, tmp_path, cli):
    layout, _ = paper
    art = artifacts_with_layout(paper, tmp_path / "art")
    result = cli("--artifacts", art, "scenarios", layout, "--vehicles", 40, "--pending", 30,
                     "--train", 5, "--test", 5)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    (line,) = result.stderr.splitlines()
    assert line.startswith(f"error: {layout / 'tasks.yaml'}: 64 task slots; expected at least 69")
    assert not (art / layout.name / "scenarios").exists()


@pytest.mark.parametrize("vehicles, pending", [(4, 3), (4, 5), (9, 20)])
def test_relocated_destinations_keep_the_rules_choice_and_order(paper_grid, vehicles, pending):
    s = draw(paper_grid, Scenario("r", vehicles, pending, 0, 0), 2000, 5, "train")
    rng = np.random.default_rng(1)
    dest = relocate_destinations(paper_grid.task_aisle, s.pending, s.dest, rng)
    assert dest.shape == s.dest.shape
    slots = np.sort(np.concatenate([s.pending, dest], axis=1), axis=1)
    assert (np.diff(slots, axis=1) > 0).all()                       # distinct, and off the pending slots
    assert np.array_equal(aisle_counts(paper_grid.task_aisle, dest, 2), aisle_counts(paper_grid.task_aisle, s.dest, 2))
    assert (dest != s.dest).any(axis=1).mean() > 0.5                # most states do change
    before = oracle_order(paper_grid.dist, paper_grid.task_aisle, 2, s.vehicle, s.pending, s.dest)
    after = oracle_order(paper_grid.dist, paper_grid.task_aisle, 2, s.vehicle, s.pending, dest)
    assert np.array_equal(before, after)


def test_relocated_destinations_fill_a_full_aisle_exactly():
    task_aisle = np.array([0, 0, 0, 1, 1, 1, 1])
    pending = np.array([[0, 3]])
    dest = np.array([[1, 2, 6]])                                     # aisle 0 has no free slot left
    for seed in range(20):
        d = relocate_destinations(task_aisle, pending, dest, np.random.default_rng(seed))
        assert sorted(d[0][:2]) == [1, 2] and d[0][2] in (4, 5, 6)


def test_the_draw_does_not_depend_on_its_chunks(paper_grid):
    """sample_states draws its keys in chunks of states (bounded memory on floors of many slots): any chunk
    size gives the same states."""
    sc = Scenario("s", 4, 5, 0, 0)
    whole = sample_states(paper_grid, sc, 1000, np.random.default_rng(5))
    for chunk in (7, 1000):
        part = sample_states(paper_grid, sc, 1000, np.random.default_rng(5), chunk=chunk)
        assert all(np.array_equal(a, b) for a, b in zip(whole, part))
