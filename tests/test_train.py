"""Training, resuming, evaluation, gating and promotion on a tiny paper_two_aisle run."""
import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from pipeline import artifacts
from pipeline.core import batching, draws, learn, metrics
from pipeline.core import states as core_states
from pipeline.stages import gate, ingest, scenarios, segment, train
from pipeline.config import load_settings

from conftest import PAPER_LAYOUT, draw_paper_layout, files_under


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """paper_two_aisle with one small scenario, ingested, segmented and sampled."""
    base = tmp_path_factory.mktemp("tiny")
    layout = base / "tiny_two_aisle"
    draw_paper_layout(layout)
    with open(layout / "layout.yaml", "a") as f:
        f.write("scenarios:\n  - {name: s1, vehicles: 4, pending: 3, train: 6400, test: 500}\n"
                "train: {epochs: 2, holdout: 500, batch_size: 32, lr: 0.003, channels: 8, dilations: [1, 2], "
                "threads: 1}\n"   # one thread: two spin-wait on a loaded machine
                "gate: {eval_states: 2000, min_accuracy: {s1: 0.5}, tisa_margin: 0.3}\n")
    return layout, prepare(layout, base / "artifacts")


def prepare(layout, art):
    """Ingest, segment and sample a layout: what training reads."""
    ingest.run(layout, art)
    segment.run(layout, art)
    scenarios.run(layout, art)
    return art


@pytest.mark.slow
def test_loss_falls_in_the_first_epoch_and_a_killed_run_resumes(tiny, capsys):
    layout, art = tiny
    out = art / layout.name
    grid = artifacts.load_layout(out / "layout.npz")
    settings = load_settings(layout)
    frame = core_states.frame_of(grid)
    regions = artifacts.load_regions(out)
    data = batching.batchable(frame, artifacts.load_states(out / "scenarios/s1-train.npz"), grid)
    hold = batching.batchable(frame, core_states.draw(grid, settings.scenarios[0], 500, 0, "eval", 1), grid)
    ckpt = artifacts.Checkpoint(out / "resume-test.pt")
    losses = []

    class Killed(Exception):
        pass

    def kill_after_first(epoch, history):
        raise Killed

    torch.manual_seed(0)
    net = learn.build_net(grid, regions, frame, learn.model_config(settings.train, frame.shape, len(grid.task_ids)))
    with pytest.raises(Killed):
        learn.train_scenario(net, data, hold, settings.train, "fast", ckpt, "fp", 2, on_epoch=kill_after_first,
                             on_batch=lambda step, loss, acc: losses.append(loss), progress=False)
    # Loss averaged over the epoch so far, logged every 50 batches: it starts at chance, ln 3 for 3 pending,
    # and must already be falling within the first epoch.
    assert len(losses) >= 3 and losses[0] < np.log(3) + 0.05
    assert losses[-1] < losses[0] - 0.1
    first = torch.load(ckpt.path, weights_only=True)
    assert first["epoch"] == 0 and len(first["history"]["loss"]) == 1
    net2 = learn.build_net(grid, regions, frame, learn.model_config(settings.train, frame.shape, len(grid.task_ids)))
    history = learn.train_scenario(net2, data, hold, settings.train, "fast", ckpt, "fp", 2, progress=True)
    assert "resuming" in capsys.readouterr().out
    assert history["epoch"] == [1, 2]
    assert history["holdout_acc"][-1] > 0.5                      # chance is 1/3 with 3 pending


@pytest.mark.slow
def test_a_checkpoint_that_other_training_code_wrote_is_not_resumed(tiny, tmp_path, capsys):
    # The fingerprint seeds the batch order, so it leaves the code out; the checkpoint keeps the code's
    # hash beside it, and a run of other code starts over instead of continuing another run.
    layout, art = tiny
    out = art / layout.name
    grid, settings = artifacts.load_layout(out / "layout.npz"), load_settings(layout)
    frame = core_states.frame_of(grid)
    states = artifacts.load_states(out / "scenarios/s1-train.npz")
    data = batching.batchable(frame, core_states.States(*(a[:64] for a in states.arrays().values())), grid)
    cfg = replace(settings.train, holdout=32)
    ckpt = artifacts.Checkpoint(tmp_path / "checkpoint.pt")

    def run(code):
        net = learn.build_net(grid, artifacts.load_regions(out), frame,
                              learn.model_config(cfg, frame.shape, len(grid.task_ids)))
        capsys.readouterr()
        learn.train_scenario(net, data, data, cfg, "fast", ckpt, "fp", 1, progress=True, code=code)
        return capsys.readouterr().out
    assert "resuming" not in run("code a")
    assert "resuming" in run("code a")                                   # the same code: its finished run
    assert "resuming" not in run("code b")                               # other code: trained again
    assert torch.load(ckpt.path, weights_only=True)["code"] == "code b"


# The gate test's own layout: the tiny one with conftest's smallest training that still clears these bars.
GATED_YAML = ("scenarios:\n  - {name: s1, vehicles: 4, pending: 3, train: 1600, test: 200}\n"
              "train: {epochs: 2, channels: 8, dilations: [1, 2], holdout: 100, batch_size: 32, lr: 0.01, threads: 1}\n"
              "gate: {eval_states: 500, min_accuracy: {s1: 0.5}, tisa_margin: 0.3}\n")


@pytest.mark.slow
def test_train_gate_promote_and_dispatch_with_the_model(tiny, tmp_path, cli):
    layout = Path(shutil.copytree(tiny[0], tmp_path / tiny[0].name))
    (layout / "layout.yaml").write_text((layout / "layout.yaml").read_text().split("scenarios:")[0] + GATED_YAML)
    art = prepare(layout, tmp_path / "artifacts")
    out = art / layout.name
    from pipeline.stages import evaluate
    train.run(layout, art, progress=False)
    evaluated = evaluate.run(layout, art, progress=False)["s1"]
    decision = gate.run(layout, art, progress=False)
    assert decision["promoted"], decision
    # The gate took evaluate's metrics (same weights, same states) instead of measuring them again.
    assert decision["scenarios"]["s1"]["metrics"] == evaluated
    # With metrics that claim other weights it measures again, and gets evaluate's figures.
    eval_json = out / "eval/s1.json"
    eval_json.write_text(json.dumps(dict(evaluated, model_sha256="0" * 64, accuracy_pending=0.0)))
    assert (gate.run(layout, art, progress=False)["scenarios"]["s1"]["metrics"]["accuracy_pending"]
            == evaluated["accuracy_pending"])
    card = json.loads((out / "promoted/card.json").read_text())
    assert card["layout"] == layout.name and "model-s1.pt" in card["weights"]
    from pipeline.artifacts import layout_fingerprint
    assert card["layout_inputs"] == layout_fingerprint(layout)
    # The same weights gated again leave the promoted folder as it is: no new card, no promoted.prev.
    before = (out / "promoted/card.json").read_bytes()
    again = gate.run(layout, art, progress=False)
    assert not again["promoted"] and again["same_as_promoted"]
    assert (out / "promoted/card.json").read_bytes() == before and not (out / "promoted.prev").exists()
    # Other weights (nudged by 1e-6: as good, not the same) are promoted, and the first model is kept
    # as promoted.prev.
    import torch
    saved = torch.load(out / "train/s1/model.pt", weights_only=True)
    first = next(k for k, v in saved["model"].items() if v.is_floating_point())
    saved["model"][first] = saved["model"][first] + 1e-6
    torch.save(saved, out / "train/s1/model.pt")
    assert gate.run(layout, art, progress=False)["promoted"]
    assert json.loads((out / "promoted.prev/card.json").read_bytes()) == json.loads(before)

    states = tmp_path / "states.jsonl"
    states.write_text("\n".join(json.dumps(s) for s in [
        {"vehicle": {"x": 3.0, "y": 5.0}, "pending": ["T001", "T040", "T020"], "destinations": ["T002", "T003"]},
        {"vehicle": {"x": 8.0, "y": 20.0}, "pending": ["T050", "T010"], "destinations": []},
    ]) + "\n")
    run = cli("--artifacts", art, "dispatch", "--layout", layout, "--policy", "model", "--states", states)
    assert run.returncode == 0, run.stderr
    lines = [json.loads(line) for line in run.stdout.splitlines()]
    assert [r["task"] in p for r, p in zip(lines, (["T001", "T040", "T020"], ["T050", "T010"]))] == [True, True]

    # Tampered weights are refused before they are loaded.
    weights = out / "promoted/model-s1.pt"
    weights.write_bytes(weights.read_bytes() + b"x")
    run = cli("--artifacts", art, "dispatch", "--layout", layout, "--policy", "model", "--states", states)
    assert run.returncode == 2 and "SHA-256" in run.stderr and "Traceback" not in run.stderr


def test_gate_refuses_a_model_below_its_bars():
    from pipeline.config import Settings
    m = {"accuracy_pending": 0.90, "tisa_model": 2.1, "tisa_oracle": 1.92, "tisa_std": 2.48, "chosen_is_pending": True,
         "states": 50000}
    result = {c["check"]: c["ok"] for c in metrics.checks(m, "s1", Settings())}
    assert result == {"accuracy": False, "tisa_vs_oracle": False, "tisa_vs_std": True, "always_pending": True}
    better = dict(m, accuracy_pending=0.99, tisa_model=1.93)
    incumbent = dict(better, accuracy_pending=0.995)
    result = {c["check"]: c["ok"] for c in metrics.checks(better, "s1", Settings(), incumbent)}
    assert result["accuracy"] and result["tisa_vs_oracle"] and not result["accuracy_vs_promoted"]


def test_gate_allows_a_drop_within_the_noise_of_the_paired_comparison():
    from pipeline.config import Settings
    incumbent = {"accuracy_pending": 0.9976, "tisa_model": 1.795, "tisa_oracle": 1.795, "tisa_std": 2.49,
                 "chosen_is_pending": True, "states": 50000}
    # 120 and 125 errors of 50,000: at most 245 states tell them apart, SE <= sqrt(245) / 50,000 = 0.031%
    assert abs(metrics.paired_se(dict(incumbent, accuracy_pending=0.9975), incumbent) - 245 ** 0.5 / 50000) < 1e-12
    five_fewer = dict(incumbent, accuracy_pending=0.9975)
    ok = {c["check"]: c["ok"] for c in metrics.checks(five_fewer, "s2", Settings(), incumbent)}
    assert ok["accuracy_vs_promoted"]
    strict = Settings(gate=replace(Settings().gate, promoted_z=0.0))
    assert not {c["check"]: c["ok"] for c in metrics.checks(five_fewer, "s2", strict, incumbent)}["accuracy_vs_promoted"]
    far_fewer = dict(incumbent, accuracy_pending=0.9960)           # 200 errors against 120: 80 > 2 x sqrt(320)
    assert not {c["check"]: c["ok"] for c in metrics.checks(far_fewer, "s2", Settings(), incumbent)}["accuracy_vs_promoted"]


def test_gate_allows_a_tisa_rise_within_the_noise_of_the_paired_comparison():
    from pipeline.config import Settings
    # The incumbent equals the oracle; the candidate sends one state of 20,000 to an aisle with one more vehicle.
    incumbent = {"accuracy_pending": 0.986, "tisa_model": 1.9247, "tisa_oracle": 1.9247, "tisa_std": 2.48,
                 "chosen_is_pending": True, "states": 20000}
    one_more = dict(incumbent, accuracy_pending=0.990, tisa_model=1.92475, vehicles=4)
    assert abs(metrics.paired_tisa_se(one_more, incumbent, 4) - 3 ** 0.5 / 20000) < 1e-12   # (V-1)(1 + 0) = 3
    assert metrics.paired_tisa_se(incumbent, incumbent, 4) == 0.0                         # both at the oracle: strict
    ok = {c["check"]: c["ok"] for c in metrics.checks(one_more, "s1", Settings(), incumbent)}
    assert ok["tisa_vs_promoted"]
    strict = Settings(gate=replace(Settings().gate, promoted_z=0.0))
    assert not {c["check"]: c["ok"] for c in metrics.checks(one_more, "s1", strict, incumbent)}["tisa_vs_promoted"]
    many_more = dict(one_more, tisa_model=1.9247 + 40 / 20000)   # 40 excess against 2 x sqrt(3 x 40) = 22
    assert not {c["check"]: c["ok"] for c in metrics.checks(many_more, "s1", Settings(), incumbent)}["tisa_vs_promoted"]


def test_augmented_epochs_move_only_the_destinations(tiny):
    layout, art = tiny
    out = art / layout.name
    grid = artifacts.load_layout(out / "layout.npz")
    frame = core_states.frame_of(grid)
    states = artifacts.load_states(out / "scenarios/s1-train.npz")
    base = batching.batchable(frame, states, grid)
    original = base.x
    augment = draws.augmenter(grid, frame, states, 0, "s1")
    assert torch.equal(augment(0), augment(0))                    # seeded per epoch: a resumed run sees the same
    first, second = (replace(base, dest=augment(epoch)).x for epoch in (0, 1))   # rendered as the loop renders them
    for x in (first, second):
        assert torch.equal(x[:, [0, 1, 3, 4]], original[:, [0, 1, 3, 4]])   # vehicle, pending, static channels
        assert torch.equal(x[:, 2].sum((1, 2)), original[:, 2].sum((1, 2)))  # as many destinations
    assert not torch.equal(first[:, 2], original[:, 2]) and not torch.equal(first[:, 2], second[:, 2])


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the refusal on a machine without a GPU")
def test_training_on_cuda_without_a_gpu_is_refused_clearly(tiny, tmp_path, cli):
    layout, art = tiny
    bad = tmp_path / layout.name
    shutil.copytree(layout, bad)
    text = (bad / "layout.yaml").read_text().replace("train: {epochs: 2,", "train: {device: cuda, epochs: 2,")
    assert "device: cuda" in text
    (bad / "layout.yaml").write_text(text)
    run = cli("--artifacts", art, "train", bad)
    assert run.returncode == 2, run.stderr
    assert "'train.device' is 'cuda'" in run.stderr and "Traceback" not in run.stderr


def test_per_batch_mixes_with_fewer_states_a_pair_than_a_batch_are_refused_before_training(tiny, tmp_path, cli):
    # 6 pending counts x 2 fleets = 12 pairs share the 6,400 states: 533 a pair, less than a 1,024 batch
    layout, art = tiny
    bad = tmp_path / layout.name
    shutil.copytree(layout, bad)
    text = (bad / "layout.yaml").read_text().replace(
        "train: {epochs: 2,", "train: {preset: floor, fleet_mix: [2, 3], mix_per: batch, floor_batch_size: 1024, epochs: 2,")
    (bad / "layout.yaml").write_text(text)
    trained = art / layout.name / "train"
    before = files_under(trained) if trained.exists() else {}
    run = cli("--artifacts", art, "train", bad)
    assert run.returncode == 2, run.stderr
    assert "Traceback" not in run.stderr
    assert (files_under(trained) if trained.exists() else {}) == before          # nothing written
    assert "train.mix_per 'batch'" in run.stderr and "6,400 fresh states among 12" in run.stderr, run.stderr
    assert "533 each" in run.stderr and "at least 12,288 states" in run.stderr, run.stderr


def test_the_per_batch_check_names_adapt_states_when_adapting_and_passes_at_one_batch_a_pair():
    cfg = replace(load_settings(PAPER_LAYOUT).train, fleet_mix=[2, 3], mix_per="batch")    # 12 pairs
    train.check_mix_batches(PAPER_LAYOUT, cfg, "floor", 12 * 256, adapting=True)         # one batch each: fine
    with pytest.raises(train.LayoutError, match="train.adapt_states"):
        train.check_mix_batches(PAPER_LAYOUT, cfg, "floor", 12 * 256 - 1, adapting=True)   # 255 a pair
    train.check_mix_batches(PAPER_LAYOUT, cfg, "fast", 3000, adapting=True)             # 250 a pair, batches of 64
    train.check_mix_batches(PAPER_LAYOUT, replace(cfg, mix_per="epoch"), "floor", 3000, adapting=True)


def test_a_model_saved_before_the_norm_and_stride_choices_still_loads(tiny, tmp_path):
    layout, art = tiny
    out = art / layout.name
    grid = artifacts.load_layout(out / "layout.npz")
    frame = core_states.frame_of(grid)
    regions = artifacts.load_regions(out)
    settings = load_settings(layout)
    for old_flag, norm in ((True, "group"), (False, "joint")):
        cfg = replace(learn.model_config(settings.train, frame.shape, len(grid.task_ids)), norm=norm)
        net = learn.build_net(grid, regions, frame, cfg)
        raw = {k: v for k, v in cfg.to_dict().items() if k not in ("norm", "stride")}   # neither was saved then
        torch.save({"model": net.state_dict(), "model_config": {**raw, "group_norm": old_flag}}, tmp_path / "old.pt")
        loaded, loaded_cfg, _ = artifacts.load_model(tmp_path / "old.pt", grid, regions, frame)
        assert loaded_cfg.norm == norm and loaded_cfg.stride == 1


def test_auto_stride_keeps_the_trunk_within_its_block_budget():
    auto = load_settings(PAPER_LAYOUT).train          # stride 0: auto
    assert auto.stride == 0
    floors = {(22, 10): 1, (20, 20): 1, (49, 32): 2, (74, 44): 3, (40, 41): 3, (300, 300): learn.MAX_STRIDE}
    for floor, stride in floors.items():
        assert learn.trunk_stride(auto, floor) == stride, floor
        if stride < learn.MAX_STRIDE:                                       # the smallest one within the budget
            h, w = floor
            assert -(-h // stride) * -(-w // stride) <= learn.AUTO_TRUNK_CELLS
            assert stride == 1 or -(-h // (stride - 1)) * -(-w // (stride - 1)) > learn.AUTO_TRUNK_CELLS
    assert learn.trunk_stride(replace(auto, stride=2), (22, 10)) == 2          # a set stride is kept
    assert learn.model_config(replace(auto, preset="fast"), (74, 44), 91).stride == 3
    assert learn.model_config(auto, (74, 44), 91).preset == "floor"          # auto on Nav2's floor


@pytest.mark.slow
def test_the_paper_preset_trains_through_the_stage(tiny, tmp_path):
    # The stage's paper path: input standardisation fitted, its learning rate and hinge, saved and reloaded.
    layout, _ = tiny
    paper = tmp_path / "paper_preset"
    shutil.copytree(layout, paper)
    (paper / "layout.yaml").write_text(
        "scenarios:\n  - {name: s1, vehicles: 4, pending: 3, train: 30, test: 20}\n"
        "train: {preset: paper, epochs: 1, holdout: 20, paper_hinge: pending}\n")   # 3 batches of 10
    art = prepare(paper, tmp_path / "artifacts")
    history = train.run(paper, art, progress=False)["s1"]
    assert history["epoch"] == [1] and np.isfinite(history["loss"][0])
    out = art / paper.name
    grid = artifacts.load_layout(out / "layout.npz")
    frame = core_states.frame_of(grid)
    net, cfg, _ = artifacts.load_model(out / "train/s1/model.pt", grid, artifacts.load_regions(out), frame)
    assert cfg.preset == "paper" and net.in_mean[3:].abs().sum() > 0          # fitted on the training states
    states = artifacts.load_states(out / "scenarios/s1-train.npz")
    data = batching.batchable(frame, states, grid)
    pending, _ = learn.predict(net, data)
    assert all(int(p) in set(row.tolist()) for p, row in zip(pending, states.pending))


@pytest.mark.slow
def test_a_shared_model_is_trained_once_on_the_most_pending_tasks(tiny, tmp_path, capsys):
    layout, _ = tiny
    shared = tmp_path / "shared_model"
    shutil.copytree(layout, shared)
    (shared / "layout.yaml").write_text(
        "scenarios:\n  - {name: s1, vehicles: 4, pending: 3, train: 320, test: 50}\n"
        "  - {name: s2, vehicles: 4, pending: 5, train: 320, test: 50}\n"
        "train: {share: true, epochs: 1, holdout: 50, batch_size: 32, channels: 8, dilations: [1, 2]}\n")
    art = prepare(shared, tmp_path / "artifacts")
    results = train.run(shared, art, progress=True)
    printed = capsys.readouterr().out
    assert "train shared_model s2" in printed and "train shared_model s1" not in printed   # one training run ...
    assert set(results) == {"s1", "s2"} and results["s1"] is results["s2"]
    out = art / shared.name
    s1 = torch.load(out / "train/s1/model.pt", weights_only=True)
    s2 = torch.load(out / "train/s2/model.pt", weights_only=True)
    assert s1["trained_on"] == "s2" and s1["pending"] == 3 and "trained_on" not in s2   # ... on the 5-pending states
    assert all(torch.equal(s1["model"][k], s2["model"][k]) for k in s2["model"])
    assert not (out / "train/s1/checkpoint.pt").exists()


class RecordingLog:
    """The train stage's log, as far as its estimate lines use it: what progress() was given."""
    def __init__(self):
        self.got, self.steps = [], []

    def progress(self, topic, step, **values):
        self.got.append((topic, values))
        self.steps.append(step)


def tiny_loaded(tiny):
    """(its artifacts folder, layout, settings, frame) of the tiny layout the fixture took through scenarios."""
    layout, art = tiny
    out = art / layout.name
    grid = artifacts.load_layout(out / "layout.npz")
    return out, grid, load_settings(layout), core_states.frame_of(grid)


@pytest.mark.slow
def test_the_training_estimate_comes_once_after_the_first_timed_batches(tiny, capsys):
    """train_scenario times batches 2-11 of its first epoch and reports once what the run would take; the
    train stage prints that line (what `make layout` shows before the bulk of training) and logs it."""
    out, grid, settings, frame = tiny_loaded(tiny)
    s = artifacts.load_states(out / "scenarios/s1-train.npz")
    small = core_states.States(s.vehicle[:200], s.pending[:200], s.dest[:200], s.oracle[:200], s.std[:200])
    data = batching.batchable(frame, small, grid)
    hold = batching.batchable(frame, core_states.draw(grid, settings.scenarios[0], 50, 0, "eval", 1), grid)
    cfg = replace(settings.train, batch_size=8)
    net = learn.build_net(grid, artifacts.load_regions(out), frame, learn.model_config(cfg, frame.shape, len(grid.task_ids)))
    seen = []

    class Stop(Exception):
        pass

    def on_estimate(*args):
        seen.append(args)
        raise Stop
    with pytest.raises(Stop):
        learn.train_scenario(net, data, hold, cfg, "fast", artifacts.Checkpoint(out / "estimate-test.pt"), "fp", 3,
                             progress=False, on_estimate=on_estimate)
    (seconds, per_state, steps, batch), = seen
    assert steps == 3 * 25 and batch == 8 and seconds > 0 and per_state > 0

    log = RecordingLog()
    train.estimate(log, "tiny", "s1", 3)(150.0, 0.002, 75, 8)
    assert "train tiny s1: estimated 2.5 min for up to 3 epochs (75 batches of 8) at 2.00 ms a state" in capsys.readouterr().out
    assert log.got == [("/train/s1/estimate", {"seconds": 150.0, "ms_per_state": 2.0, "batches": 75, "batch": 8})]


@pytest.mark.slow
def test_after_one_cycle_of_the_mixes_train_says_what_is_left_at_their_rate(tiny, capsys):
    # The first estimate is timed on the scenario's own states; a pending mix's epochs cost more, so after
    # one cycle of it the loop reports the time left at those epochs' mean, once.
    out, grid, settings, frame = tiny_loaded(tiny)
    sc = settings.scenarios[0]
    data = batching.batchable(frame, core_states.draw(grid, sc, 64, 0, "train", 0), grid)
    hold = batching.batchable(frame, core_states.draw(grid, sc, 20, 0, "eval", 1), grid)
    cfg = replace(settings.train, batch_size=16, pending_mix=[2, 4], fleet_mix=[], saturation=0.0)
    net = learn.build_net(grid, artifacts.load_regions(out), frame, learn.model_config(cfg, frame.shape, len(grid.task_ids)))
    seen = []
    history = learn.train_scenario(
        net, data, hold, cfg, "fast", artifacts.Checkpoint(out / "cycle-test.pt"), "fp", 5, progress=False,
        fresh=draws.fresh_states(grid, frame, sc, 64, 0, cfg.pending_mix), target_stop=False,
        cycle=len(draws.mix_pairs(cfg.pending_mix)), on_cycle=lambda *a: seen.append(a))
    (left, done), = seen
    assert done == 3 and left == pytest.approx(np.mean(history["seconds"][1:3]) * 2)

    log = RecordingLog()
    capsys.readouterr()
    train.re_estimate(log, "tiny", "s1", 60)(1500.0, 7)
    assert ("train tiny s1: after 7 of 60 epochs (one cycle of the pending and fleet mixes), about 25.0 min left "
            "at their mean epoch time") in capsys.readouterr().out
    assert log.got == [("/train/s1/estimate", {"seconds": 1500.0})] and log.steps == [7]


def test_the_gate_says_fail_only_for_a_bar_of_the_models_own():
    """A model that clears its own bars but not the comparison with the promoted one is 'not better', with
    the decimals that show the difference; FAIL is kept for a bar of its own (issue 39's first-run line)."""
    from pipeline.config import Settings
    incumbent = {"accuracy_pending": 0.99990, "tisa_model": 1.922, "tisa_oracle": 1.922, "tisa_std": 2.483,
                 "chosen_is_pending": True, "states": 50000}
    candidate = dict(incumbent, accuracy_pending=0.99966)       # 17 errors against 5: 12 > 2 x sqrt(22) / ...
    result = metrics.checks(candidate, "s1", Settings(), incumbent)
    said = metrics.verdict(result)
    floor = 0.99990 - 2 * (22 ** 0.5) / 50000
    assert said == (f"not better than the promoted model: accuracy 0.99966 against its 0.99990 less 2 standard "
                    f"errors, {floor:.5f}; kept the promoted model")
    assert "FAIL" not in said and f"{floor:.4f}" == "0.9997"    # four decimals would show 0.9997 >= 0.9997
    below = dict(candidate, accuracy_pending=0.90)
    assert metrics.verdict(metrics.checks(below, "s1", Settings(), incumbent)).startswith("FAIL: accuracy 0.9000 (bar >= 0.94")
    assert metrics.verdict(metrics.checks(incumbent, "s1", Settings(), incumbent)) == "pass"
    assert metrics.digits_apart(0.99966, 0.999681, 0.9999) == 5 and metrics.digits_apart(1.0, 1.0) == 8
