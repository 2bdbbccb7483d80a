"""Settings: the values that reach recorded artifacts stay as they were, and the generated reference
cannot drift from the fields."""
from __future__ import annotations

from dataclasses import replace

import hashlib
import json
from pathlib import Path

import pytest

from pipeline.config import LayoutError, Settings, load_settings
from pipeline.core.learn import fingerprint, model_config, seed_text

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "layouts" / "paper_two_aisle"


def digest(d: dict) -> str:
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def paper_with_default_training():
    """paper_two_aisle's settings with the default `train` section: the run these pins were recorded on
    (the layout's own layout.yaml sets the mixes since 8a7bf6e, and the joint norm since 71fd893;
    tests/test_learn.py pins that run)."""
    from pipeline.config import Train
    s = load_settings(PAPER)
    assert s.train == replace(Train(), fresh=True, fleet_mix=[2, 3, 4, 5, 6, 7, 8], mix_per="batch", norm="joint",
                              attributes=True)                  # the attribute head since 2dad9cf
    return replace(s, train=Train())


def test_training_fingerprint_is_unchanged():
    """The training stage seeds and resumes by this fingerprint, which json-dumps settings.train and the
    Scenario with default=str: their str() is part of it. Values recorded before the pydantic move."""
    s = paper_with_default_training()
    assert str(s.scenarios[1]) == "Scenario(name='s2', vehicles=4, pending=5, train=32000, test=50000)"
    assert fingerprint("x", seed_text(s.train, "fast"), model_config(s.train, (10, 22), 64).to_dict(), s.scenarios[1], None) == "97bfc6bac179f082"
    assert fingerprint("x", seed_text(s.train, "fast"), model_config(replace(s.train, preset="fast"), (74, 44), 91).to_dict(),
                       s.scenarios[0], None) == "895a930b4226ac0b"   # the fast preset on Nav2's floor (auto: floor)


def without_later_settings(d: dict) -> dict:
    """to_dict() as it was when these digests were recorded: without train.fresh (at its default), and with
    the preset then the default ("fast"; "auto" takes it on these floors)."""
    assert d["train"].pop("fresh") is False and d["train"].pop("floor_batch_size") == 256
    assert d["train"].pop("floor_epochs") == 60 and d["train"].pop("pending_mix") == [3, 5, 10, 20, 40, 70]
    assert d["train"].pop("fleet_mix") == [] and d["train"].pop("rank_depth") == 0
    assert d["train"].pop("mix_per") == "epoch"
    assert d["train"].pop("adapt_states") == 8000 and d["train"].pop("aisle_counts") is False
    assert d["train"].pop("distance_aux") == 3.0 and d["train"].pop("head") == 64
    assert d["train"].pop("ties") == "slot" and d["train"].pop("threads_from_load") is True
    assert d["train"].pop("attributes") is False                # the attribute head, added after them
    assert d["train"].pop("path_distance") is False             # the floor preset's path input, after them too
    assert d["train"].pop("zero_shot_bar") == 0.995             # a pretrained start kept as it is, later still
    assert (d["train"].pop("pretrained"), d["train"].pop("pretrained_epochs"), d["train"].pop("pretrained_states")) \
        == ("auto", 15, 32000)
    assert d["train"]["preset"] == "auto"
    d["train"]["preset"] = "fast"
    assert d.pop("retrain")["select"] == "confidence"          # the retrain section, added after them
    assert d.pop("coverage")["states"] == 2000 and d.pop("validate") == {"states": 5000}   # the command line's
    assert d.pop("serve")["port"] == 8000                      # knobs, sections of their own since then
    assert d.pop("propose")["slot_pitch"] == 1.2               # the propose helper's section, added after them
    assert d.pop("pretrain")["floors"] == 24                   # pretrain's section, added after them
    assert d.pop("rule")["at_risk_s"] == 120.0 and d.pop("battery")["reserve"] == 0.1   # the attributes' sections
    assert d.pop("mix")["states"] == 5000
    later = {"priority_share": 0.0, "urgent_share": 0.0, "due_window_s": [300.0, 900.0], "dock_shares": {},
             "battery": False, "battery_start": [0.5, 1.0], "charge_to": 1.0, "vehicles_per_charger": 1,
             "charge_resume": None}
    assert {k: d["simulate"].pop(k) for k in later} == later    # the simulator's orders and batteries, off
    fleet = {"fleet_batch": False, "fleet_reassign": False, "fleet_hysteresis_s": 30.0, "fleet_aisle_s": 1000.0,
             "fleet_park": False, "fleet_lookahead_s": 0.0}
    assert {k: d["simulate"].pop(k) for k in fleet} == fleet    # the fleet planner (issue 38), off
    return d


def test_to_dict_is_unchanged():
    """settings.to_dict() goes into model cards and stamps: same keys, same values (plus later settings)."""
    assert digest(without_later_settings(paper_with_default_training().to_dict())) == "0675257519287c96"
    assert digest(without_later_settings(Settings().to_dict())) == "d136556f5387b5cc"


def test_model_config_defaults_are_the_settings_defaults():
    from pipeline.config import Train
    from pipeline.core.model import GATE_BIAS, NORMS, ModelConfig
    cfg, train = ModelConfig(), Train()
    assert (cfg.channels, list(cfg.dilations), cfg.norm) == (train.channels, train.dilations, train.norm)
    assert train.preset == "auto" and cfg.preset == "fast"        # a model is always one concrete preset
    assert cfg.gate_bias == GATE_BIAS["fast"] == -1.0 and cfg.stride == 1 and NORMS == ("group", "joint")


# ---------------------------------------------------------------- layout.yaml and the command line, merged

def layout_with(tmp_path: Path, text: str) -> Path:
    (tmp_path / "layout.yaml").write_text(text)
    return tmp_path


BAD = {   # layout.yaml: the one line it gives
    "train: {lr: fast}\n": "'train.lr' is 'fast'; expected a positive number",
    "train: {epochs: 2}\ngate: {}\ntrain: {lr: 0.1}\n": "not valid YAML (found the key 'train' twice; expected each key once at line 3",
    "train: {norm: batch}\n": "'train.norm' is 'batch'; expected one of ['group', 'joint']",
    "train: {stride: 2.0}\n": "'train.stride' is 2.0; expected one of [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16]",
    "train: {augment: 1}\n": "'train.augment' is 1; expected true or false",
    "train: {epoch: 3}\n": "unknown key 'train.epoch'; expected one of ['adapt_states', 'aisle_counts', 'attributes', 'augment', ",
    "train: [1]\n": "'train' is [1]; expected a mapping",
    "scenarios: [{vehicles: 4}, {pending: 0}]\n": "'scenarios[1].pending' is 0; expected a positive integer",
    "scenarios: [{vehicles: 4, others: 3}]\n": "unknown key 'scenarios[0].others'; expected one of ['name', 'pending'",
    "scenarios: []\n": "'scenarios' is []; expected a non-empty list of mappings",
    "simulate: {sweep_rates: [30, -1]}\n": "'simulate.sweep_rates' is [30, -1]; expected a non-empty list of positive numbers",
    "simulate: {default_dock: middle}\n": "'simulate.default_dock' is 'middle'; expected one of ['lower-left', ",
    "gate: {min_accuracy: {s1: 1.5}}\n": "'gate.min_accuracy' is {'s1': 1.5}; expected a mapping of names to numbers in [0, 1]",
    "seed: -1\n": "'seed' is -1; expected a non-negative integer",
}


def test_bad_settings_name_file_key_found_and_expected(tmp_path):
    for text, message in BAD.items():
        with pytest.raises(LayoutError) as exc:
            load_settings(layout_with(tmp_path, text))
        assert str(exc.value).startswith(f"{tmp_path / 'layout.yaml'}: {message}"), (text, str(exc.value))
        assert "\n" not in str(exc.value)
    with pytest.raises(LayoutError, match=r"^command line: 'simulate.hours' is -1.0; expected a positive number$"):
        load_settings(layout_with(tmp_path, "seed: 3\n"), {"simulate": {"hours": -1.0}})


def test_overrides_merge_into_layout_yaml(tmp_path):
    layout = layout_with(tmp_path, "train: {epochs: 2}\nsimulate: {vehicles: 6, traffic_rule: none}\n"
                                   "scenarios: [{vehicles: 3, pending: 2}, {name: big, vehicles: 5, pending: 4}]\n")
    s = load_settings(layout, {"simulate": {"hours": 1}, "seed": 4})
    assert (s.simulate.vehicles, s.simulate.traffic_rule, s.simulate.hours, s.seed) == (6, "none", 1.0, 4)
    assert s.train.epochs == 2 and s.train.lr == 3e-3
    assert [sc.name for sc in s.scenarios] == ["s1", "big"] and s.scenarios[0].train == 32000
    assert [sc.name for sc in load_settings(layout, {"scenarios": [{"vehicles": 2}]}).scenarios] == ["s1"]


# ---------------------------------------------------------------- the generated reference

def test_committed_reference_is_generated_from_the_fields():
    from pipeline.core.reference import reference_markdown
    text = reference_markdown()
    assert (ROOT / "docs" / "configuration.md").read_text() == text, "run `python -m pipeline config-doc`"
    for key in ("`train.stride`", "`scenarios[i].pending`", "`simulate.traffic_rule`", "`gate.promoted_z`", "`seed`"):
        assert key in text
    assert "| `train.norm` | one of ['group', 'joint'] | `\"group\"` |" in text


def test_config_doc_check(tmp_path):
    from pipeline.__main__ import main
    out = tmp_path / "configuration.md"
    assert main(["config-doc", "--check", "--out", str(out)]) == 1          # missing
    assert main(["config-doc", "--out", str(out)]) == 0
    assert main(["config-doc", "--check", "--out", str(out)]) == 0
    out.write_text(out.read_text() + "edited\n")
    assert main(["config-doc", "--check", "--out", str(out)]) == 1
