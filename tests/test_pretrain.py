"""pretrain: one set of weights over many floors (core/pretrain.py, stages/pretrain.py, synth/draws.py)."""
from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import pytest
import torch

from pipeline.artifacts import Checkpoint
from pipeline.audit import log_pattern
from pipeline.config import LayoutError, Pretrain, Train
from pipeline.core import model as model_mod
from pipeline.core.pretrain import SHARED, make_floor, pretrain
from pipeline import synth
from pipeline.stages import pretrain as stage
from pipeline.synth.draws import floor as drawn_floor

# floors of about 100 x 60 cells with 16-24 slots: a test's floors, not pretraining's
TINY_RANGES = {"aisles": [2, 2], "slots_per_face": [6, 6], "slot_pitch": [1.0, 1.2], "aisle_width": [1.6, 2.0],
               "rack_depth": [0.8, 0.8], "cross_aisles": [0, 0], "open_floor": [0, 0], "cell_size": [0.3, 0.3],
               "degraded": [0, 0]}
TINY_PRETRAIN = Pretrain(ranges=TINY_RANGES, irregular_share=0.0)
TRAIN = Train(channels=8, dilations=[1, 2], head=16, floor_batch_size=32, pending_mix=[3, 5], fleet_mix=[2, 4],
              threads_from_load=False)


def test_a_seed_draws_the_same_floor_and_unknown_ranges_are_refused():
    assert drawn_floor(Pretrain().ranges, 3) == drawn_floor(Pretrain().ranges, 3)
    assert drawn_floor(Pretrain().ranges, 3) != drawn_floor(Pretrain().ranges, 4)
    with pytest.raises(LayoutError, match=r"\['aisle_count'\] are not synth fields"):
        drawn_floor({"aisle_count": [1, 2]}, 0)
    with pytest.raises(LayoutError, match=r"pretrain.irregular: \['turns'\] are not synth fields"):
        drawn_floor(Pretrain().ranges, 0, {"turns": [0, 3]}, 0.0)


def test_the_irregular_share_of_floors_takes_the_irregular_ranges():
    p = Pretrain()
    drawn = [drawn_floor(p.ranges, seed, p.irregular, p.irregular_share) for seed in range(40)]
    irregular = [w for w in drawn if w.rotate or w.clutter or w.empty_faces or w.aisle_width > 4.0]
    assert 10 <= len(irregular) <= 30                          # about half of 40
    assert all(w.aisle_width <= 4.0 and not (w.rotate or w.clutter or w.empty_faces) for w in drawn
               if w not in irregular)
    assert drawn_floor(p.ranges, 3, p.irregular, 0.0) == drawn_floor(p.ranges, 3)


def test_pooled_blocks_and_cell_coordinates_fit_every_floor_with_one_state_dict():
    cfg = model_mod.ModelConfig(preset="floor", channels=8, dilations=(1, 2), head=16, coords="cells", blocks="pool")
    nets = [model_mod.FloorNet(torch.arange(4), torch.tensor([0, 0, 1, 1]), shape, dataclasses.replace(cfg, stride=s))
            for shape, s in (((10, 12), 1), ((40, 31), 3))]
    shapes = [{k: v.shape for k, v in n.state_dict().items() if k.split(".")[0] in SHARED} for n in nets]
    assert shapes[0] == shapes[1]
    # a cell's coordinates are its offset from the frame's centre in cells, whatever the frame's size
    step = [float(n.cell_xy[1, 1] - n.cell_xy[0, 1]) for n in nets]
    assert step[0] == step[1] == pytest.approx(1 / model_mod.COORD_CELLS)
    assert "coords" not in dataclasses.replace(cfg, coords="frame", blocks="conv").to_dict()   # old files unchanged


def floors(tmp_path, n: int, heldout: int):
    cfg = stage.network_config(TRAIN)
    torch.manual_seed(0)
    made = []
    for k in range(n + heldout):
        _, grid, regions, seed = stage.floor_at(tmp_path, "f", k, 100 + k, TINY_PRETRAIN)
        made.append(make_floor(f"f{k}", grid, regions, cfg, TRAIN, seed, made[0].net if made else None))
    return made[:n], made[n:]


@pytest.mark.slow
def test_every_floor_steps_the_same_weights_and_a_killed_run_resumes_to_the_same_weights(tmp_path):
    train, held = floors(tmp_path, 2, 1)
    assert all(getattr(f.net, p) is getattr(train[0].net, p) for f in train + held for p in ("stem", "trunk", "score"))
    full = pretrain(train, held, TRAIN, 3, 64, 50, Checkpoint(tmp_path / "full.pt"), "fp", progress=False)
    want = {k: v.clone() for k, v in train[0].net.state_dict().items()}
    assert len(full["epoch"]) == 3 and set(full["heldout"][-1]) == {"f2"}
    assert 0.0 <= full["heldout"][-1]["f2"]["s1"] <= 1.0

    train, held = floors(tmp_path, 2, 1)                   # the same floors, fresh weights: the run killed after epoch 2
    ckpt = Checkpoint(tmp_path / "killed.pt")

    def kill(epoch, history):
        if epoch == 2:
            raise KeyboardInterrupt
    with pytest.raises(KeyboardInterrupt):
        pretrain(train, held, TRAIN, 3, 64, 50, ckpt, "fp", progress=False, on_epoch=kill)
    train, held = floors(tmp_path, 2, 1)
    again = pretrain(train, held, TRAIN, 3, 64, 50, ckpt, "fp", progress=False)
    assert again["epoch"] == [1, 2, 3] and again["loss"] == pytest.approx(full["loss"])
    got = train[0].net.state_dict()
    assert all(torch.equal(got[k], want[k]) for k in want)


def pretrain_folder(tmp_path):
    """A pretrain OUT folder whose layout.yaml asks for a tiny network on tiny floors."""
    out = tmp_path / "pre"
    out.mkdir()
    (out / "layout.yaml").write_text(
        "train: {channels: 8, dilations: [1, 2], head: 16, floor_batch_size: 32, pending_mix: [3, 5], fleet_mix: [2, 4]}\n"
        f"pretrain: {{ranges: {json.dumps(TINY_RANGES)}, irregular_share: 0}}\n")
    return out


def tiny_pretrain(tmp_path_factory, *more: str) -> Path:
    """A pretrain run of two tiny floors for one epoch (and the default pretrain.head_epochs of the head alone)."""
    import contextlib
    import io

    from pipeline.__main__ import main
    out = pretrain_folder(tmp_path_factory.mktemp("pretrained"))
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["pretrain", str(out), "--floors", "2", "--heldout", "0", "--epochs", "1", "--states", "64",
                     *more]) == 0
    return out


@pytest.fixture(scope="module")
def tiny_pretrained(tmp_path_factory):
    """A tiny pretrain run with its attribute head, once for the module: the start the layout tests below fine-tune
    from or keep (they read it, never write it)."""
    return tiny_pretrain(tmp_path_factory)


@pytest.fixture(scope="module")
def tiny_pretrained_plain(tmp_path_factory):
    """The same without the attribute head (pretrain.head_epochs 0, as every pretrained model before it)."""
    return tiny_pretrain(tmp_path_factory, "--head-epochs", "0")


def tiny_floor_layout(tmp_path, train: str):
    """synth's tiny floor with one small scenario and `train` (a flow mapping's inside), as the layout tests use it;
    returns (the folder, its layout.yaml's text with a %s at the end of `train` for a test to fill in)."""
    layout = tmp_path / "tiny"
    synth.write(layout, synth.PRESETS["tiny"])
    text = (layout / "layout.yaml").read_text() + (
        "scenarios:\n  - {name: s1, vehicles: 4, pending: 3, train: 1600, test: 100}\n"
        "train: {floor_batch_size: 32, pending_mix: [3, 5], fleet_mix: [2, 4], holdout: 100, threads: 1, " + train + "%s}\n")
    (layout / "layout.yaml").write_text(text % "")
    return layout, text


@pytest.mark.slow
def test_the_command_writes_the_model_its_card_and_reuses_its_floors(cli, tmp_path):
    out = pretrain_folder(tmp_path)
    r = cli("pretrain", out, "--floors", "2", "--heldout", "1", "--epochs", "1", "--states", "64")
    assert r.returncode == 0, r.stderr
    card = json.loads((out / "card.json").read_text())
    assert [f["name"] for f in card["floors"]] == ["train-000", "train-001"]
    assert card["heldout_floors"][0]["name"] == "heldout-000" and set(card["heldout"]["heldout-000"]) == {"s1", "s2"}
    saved = torch.load(out / "model.pt", weights_only=True)
    assert saved["model_config"]["coords"] == "cells" and not any(k.startswith("pick") for k in saved["model"])
    assert "| heldout-000 |" in (out / "report.md").read_text() and list((out / "logs").glob(log_pattern("pretrain")))
    # then the attribute head alone (pretrain.head_epochs): in the model, and scored by class on the held-out floor
    assert saved["model_config"]["attributes"] and any(k.startswith("attribute_head.mlp.") for k in saved["model"])
    head = card["attribute_head"]
    assert head["epochs"] == 3 and set(head["by_class"]["heldout-000"]) == {"any", "at_risk", "mixed_priority", "low_battery"}
    assert set(head["heldout"]["heldout-000"]) == {"s1", "s2"} and "The attribute head, 3 epochs" in (out / "report.md").read_text()
    before = (out / "floors" / "train-000" / "map.pgm").read_bytes()
    r = cli("pretrain", out, "--floors", "2", "--heldout", "1", "--epochs", "2", "--states", "64")
    assert r.returncode == 0, r.stderr
    assert "kept as it is" not in r.stdout                           # other floor epochs: the floors train again
    assert (out / "floors" / "train-000" / "map.pgm").read_bytes() == before
    # a rerun that changes the head alone keeps the floor network as it is, and trains the head again
    first = torch.load(out / "model.pt", weights_only=True)["model"]
    r = cli("pretrain", out, "--floors", "2", "--heldout", "1", "--epochs", "2", "--states", "64", "--head-epochs", "1")
    assert r.returncode == 0, r.stderr
    assert "has this run's floors and settings: kept as it is" in r.stdout
    again = torch.load(out / "model.pt", weights_only=True)["model"]
    floor = [k for k in first if not k.startswith("attribute_head.")]
    assert floor and all(torch.equal(first[k], again[k]) for k in floor)
    assert not torch.equal(first["attribute_head.mlp.0.weight"], again["attribute_head.mlp.0.weight"])
    assert json.loads((out / "card.json").read_text())["attribute_head"]["epochs"] == 1


@pytest.mark.slow
def test_a_layout_fine_tunes_from_the_pretrained_model_and_records_it(cli, tmp_path, tiny_pretrained):
    out = tiny_pretrained
    layout, text = tiny_floor_layout(tmp_path, "fine_tune_epochs: 1, adapt_states: 256")
    art = tmp_path / "art"
    for stage_name in ("ingest", "segment", "scenarios"):
        assert cli("--artifacts", art, stage_name, layout).returncode == 0
    r = cli("--artifacts", art, "train", layout, "--init-from", out)
    assert r.returncode == 0, r.stderr
    assert "zero-shot held-out accuracy" in r.stdout and f"adapting from {out / 'model.pt'}" in r.stdout
    saved = torch.load(art / "tiny" / "train" / "s1" / "model.pt", weights_only=True)
    assert saved["model_config"]["coords"] == "cells" and saved["model_config"]["blocks"] == "pool"
    assert saved["started_from"]["sha256"] == json.loads((out / "card.json").read_text())["model_sha256"]
    assert not any(k.startswith("attribute_head.") for k in saved["model"])       # a plain layout takes no head
    # A network that reads attributes, from the same start: the start's head comes with it and trains after the
    # floor, so its zero-shot figure is the floor's on states without attributes, the plain run's own; its own
    # figure against the extended rule is said before it trains.
    plain = saved["started_from"]["zero_shot_holdout_acc"]
    (layout / "layout.yaml").write_text(text % ", attributes: true, pretrained_epochs: 1, pretrained_states: 256")
    r = cli("--artifacts", art, "train", layout, "--init-from", out)
    assert r.returncode == 0, r.stderr
    assert f"zero-shot held-out accuracy {plain:.4f} (100 states without attributes, before any step)" in r.stdout
    assert "the pretrained attribute head decides" in r.stdout and "the network has learned this floor" in r.stdout
    reading = torch.load(art / "tiny" / "train" / "s1" / "model.pt", weights_only=True)
    assert reading["model_config"]["attributes"] and reading["started_from"]["zero_shot_holdout_acc"] == plain


@pytest.mark.slow
def test_a_pretrained_start_that_clears_the_zero_shot_bar_is_kept_as_it_is(cli, tmp_path, tiny_pretrained):
    """train.zero_shot_bar (issue 36): a start at or above it on the layout's held-out states takes no training step
    (trained: false on the model, evaluate's figures and the report); with train.attributes only its head trains."""
    art, out = tmp_path / "art", tiny_pretrained
    shutil.copytree(out, art / "pretrained")
    layout, text = tiny_floor_layout(tmp_path, "preset: floor, pretrained_epochs: 1, pretrained_states: 256, zero_shot_bar: 0.0")
    start = torch.load(out / "model.pt", weights_only=True)["model"]
    r = cli("--artifacts", art, "layout", layout)
    assert r.returncode in (0, 1), r.stderr
    assert "clears train.zero_shot_bar" in r.stdout and "no training step (the gate still decides)" in r.stdout
    assert "estimated" not in r.stdout and "parameters, input (" not in r.stdout     # no fit began, none announced
    saved = torch.load(art / "tiny" / "train" / "s1" / "model.pt", weights_only=True)
    assert saved["started_from"]["trained"] is False and not (art / "tiny" / "train" / "s1" / "checkpoint.pt").exists()
    shared = [k for k in start if k in saved["model"]]
    assert shared and all(torch.equal(saved["model"][k], start[k]) for k in shared)          # its weights
    assert json.loads((art / "tiny" / "eval" / "s1.json").read_text())["started_from"]["trained"] is False
    assert "evaluate tiny s1: not trained: kept as it is," in r.stdout
    assert "not trained (`trained: false`): kept as it is," in (art / "tiny" / "report" / "index.md").read_text()

    # With train.attributes, the pretrained model's head clears the bar too (0 here): the whole model as it is
    (layout / "layout.yaml").write_text(text % ", attributes: true")
    r = cli("--artifacts", art, "layout", layout)
    assert r.returncode in (0, 1), r.stderr
    assert "and its attribute head too unless" in r.stdout and "it clears train.zero_shot_bar (0): kept as it is" in r.stdout
    assert "phase 1 of 2" not in r.stdout and "estimated" not in r.stdout
    reading = torch.load(art / "tiny" / "train" / "s1" / "model.pt", weights_only=True)
    assert reading["started_from"]["trained"] is False and reading["started_from"]["floor_fine_tuned"] is False
    kept = [k for k in start if k in reading["model"] and not k.endswith(".scale")]   # the scale: this floor's spread
    assert any(k.startswith("attribute_head.mlp.") for k in kept) and all(torch.equal(reading["model"][k], start[k])
                                                                          for k in kept)


@pytest.mark.slow
def test_a_start_without_the_head_trains_it_alone_when_its_floor_is_kept(cli, tmp_path, tiny_pretrained_plain):
    """A pretrained model without the attribute head (pretrain.head_epochs 0, every model before it) that clears the
    bar: the floor is kept and the head, added silent, alone trains."""
    art = tmp_path / "art"
    shutil.copytree(tiny_pretrained_plain, art / "pretrained")
    layout, _ = tiny_floor_layout(tmp_path, "preset: floor, pretrained_epochs: 1, pretrained_states: 256, "
                                            "zero_shot_bar: 0.0, attributes: true")
    start = torch.load(tiny_pretrained_plain / "model.pt", weights_only=True)["model"]
    r = cli("--artifacts", art, "layout", layout)
    assert r.returncode in (0, 1), r.stderr
    assert "kept as it is, only its attribute head trains" in r.stdout and "phase 1 of 2" not in r.stdout
    reading = torch.load(art / "tiny" / "train" / "s1" / "model.pt", weights_only=True)
    assert reading["started_from"]["trained"] is True and reading["started_from"]["floor_fine_tuned"] is False
    floor = [k for k in start if k in reading["model"]]
    assert floor and all(torch.equal(reading["model"][k], start[k]) for k in floor)        # the floor as it was


@pytest.mark.slow
def test_make_layout_starts_a_floor_layout_from_artifacts_pretrained_unless_turned_off(cli, tmp_path, tiny_pretrained):
    art, out = tmp_path / "art", tiny_pretrained
    shutil.copytree(out, art / "pretrained")                   # where `make pretrain` writes by default
    layout, text = tiny_floor_layout(tmp_path, "preset: floor, floor_epochs: 1, pretrained_epochs: 1, pretrained_states: 256")
    r = cli("--artifacts", art, "layout", layout)
    assert r.returncode in (0, 1), r.stderr
    assert f"starting from the pretrained floor model in {art / 'pretrained'}" in r.stdout
    assert "zero-shot held-out accuracy" in r.stdout
    saved = torch.load(art / "tiny" / "train" / "s1" / "model.pt", weights_only=True)
    assert saved["started_from"]["sha256"] == json.loads((out / "card.json").read_text())["model_sha256"]
    zero_shot = saved["started_from"]["zero_shot_holdout_acc"]
    assert 0.0 <= zero_shot <= 1.0 and "zero-shot held-out accuracy here was" in r.stdout     # evaluate says it
    assert json.loads((art / "tiny" / "eval" / "s1.json").read_text())["started_from"]["zero_shot_holdout_acc"] == zero_shot
    assert f"zero-shot held-out accuracy {zero_shot:.4f} before any step" in (art / "tiny" / "report" / "index.md").read_text()

    (layout / "layout.yaml").write_text(text % ", pretrained: 'off'")
    r = cli("--artifacts", art, "layout", layout)
    assert r.returncode in (0, 1), r.stderr
    assert "pretrained floor model" not in r.stdout and "zero-shot" not in r.stdout
    assert "started_from" not in torch.load(art / "tiny" / "train" / "s1" / "model.pt", weights_only=True)


@pytest.mark.slow
def test_auto_on_a_small_floor_starts_from_the_pretrained_floor_model(cli, tmp_path, tiny_pretrained):
    """Issue 36: `preset: auto` on a floor the fast preset would serve takes the floor preset from ARTIFACTS/pretrained/
    when it has nothing else to start from; without that folder, with train.pretrained off, with a start model given
    with the preset named or where the layout's promoted model is a fast one, the fast preset as before (and a large
    floor is the floor preset's anyway)."""
    from pipeline.core.learn import FAST_MAX_CELL_SLOTS
    from pipeline.artifacts.start import auto_preset
    art = tmp_path / "art"
    out, auto = art / "tiny", Train()
    small, large = ((20, 30), 1), ((1, FAST_MAX_CELL_SLOTS + 1), 1)   # (h, w) cells, slots
    assert auto_preset(auto, out, None, *small) is auto                       # no pretrained folder (yet)
    shutil.copytree(tiny_pretrained, art / "pretrained")
    assert auto_preset(auto, out, None, *small) == dataclasses.replace(auto, preset="floor")
    for kept in (dataclasses.replace(auto, pretrained="off"), dataclasses.replace(auto, preset="fast")):
        assert auto_preset(kept, out, None, *small) is kept
    assert auto_preset(auto, out, tiny_pretrained, *small) is auto and auto_preset(auto, out, None, *large) is auto
    card = out / "promoted" / "card.json"                                   # a layout promoted with the fast preset keeps it
    card.parent.mkdir(parents=True)
    card.write_text(json.dumps({"scenarios": {"s1": {"model_config": {"preset": "fast"}}}}))
    assert auto_preset(auto, out, None, *small) is auto
    card.write_text(json.dumps({"scenarios": {"s1": {"model_config": {"preset": "floor"}}}}))
    assert auto_preset(auto, out, None, *small).preset == "floor"
    card.unlink()

    layout, _ = tiny_floor_layout(tmp_path, "zero_shot_bar: 0.0")          # synth tiny: the fast preset's size
    for stage_name in ("ingest", "segment", "scenarios", "train"):
        r = cli("--artifacts", art, stage_name, layout)
        assert r.returncode == 0, r.stderr
    assert f"starting from the pretrained floor model in {art / 'pretrained'}" in r.stdout
    saved = torch.load(out / "train" / "s1" / "model.pt", weights_only=True)
    assert saved["model_config"]["preset"] == "floor" and saved["started_from"]["trained"] is False
