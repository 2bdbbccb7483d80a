"""`make validate` (stages/validate.run) on the tiny promoted model of the session's `onboarded` run:
valid as promoted; refused, naming the input, once the layout changed; refused, naming the file and
both checksums, once the weights changed. And the one test that reads the committed artifacts/:
the paper_two_aisle model a checkout ships with verifies against its card and still decides well."""
from __future__ import annotations

import pytest

from conftest import PAPER_LAYOUT, REPO
from pipeline.artifacts import layout_fingerprint, load_layout, load_model, load_regions
from pipeline.artifacts.promotion import card_layout_dir, read_card, verify_weights
from pipeline.core.metrics import evaluate_model
from pipeline.core.states import draw, frame_of
from pipeline.config import load_settings
from pipeline.stages import validate

STATES = 200          # fresh states per scenario: the tiny layout's gate.eval_states


@pytest.mark.slow                      # `onboarded` trains the tiny model
def test_a_promoted_model_is_valid(onboarded_copy, capsys):
    assert validate.run(onboarded_copy / "artifacts", STATES) == 0
    printed = capsys.readouterr().out
    assert f"validate {onboarded_copy / 'artifacts/tiny/promoted'}: weights checksum ok" in printed
    assert f"on {STATES} fresh states: ok" in printed
    assert printed.splitlines()[-1] == "validate: 1 promoted layout(s), all valid"


@pytest.mark.slow                      # `onboarded` trains the tiny model
def test_a_changed_layout_input_is_named(onboarded_copy, capsys):
    tasks = onboarded_copy / "layouts/tiny/tasks.yaml"
    tasks.write_text(tasks.read_text() + "# edited after the model was promoted\n")
    assert validate.run(onboarded_copy / "artifacts", STATES) == 1
    printed = capsys.readouterr().out
    (line,) = [x for x in printed.splitlines() if x.startswith("error: ")]
    assert "differs from the one the model was trained on (tasks.yaml changed)" in line
    assert printed.splitlines()[-1] == "validate: 1 promoted layout(s), 1 problems"


@pytest.mark.slow                      # `onboarded` trains the tiny model
def test_tampered_weights_are_refused_before_they_load(onboarded_copy, capsys):
    weights = onboarded_copy / "artifacts/tiny/promoted/model-s1.pt"
    weights.write_bytes(weights.read_bytes() + b"x")
    assert validate.run(onboarded_copy / "artifacts", STATES) == 1
    (line,) = [x for x in capsys.readouterr().out.splitlines() if x.startswith("error: ")]
    assert line.startswith(f"error: {weights}: SHA-256 is ") and "; the model card expects " in line


def test_no_promoted_model_is_an_error_through_the_cli(tmp_path, cli):
    result = cli("--artifacts", tmp_path / "empty", "validate", "--states", 10)
    assert result.returncode == 2 and result.stdout == ""
    assert result.stderr.splitlines() == [f"error: {tmp_path / 'empty'}: no promoted models (expected "
                                          f"{tmp_path / 'empty'}/<layout>/promoted/card.json)"]


COMMITTED = REPO / "artifacts" / "paper_two_aisle" / "promoted"


def test_the_committed_promoted_model_verifies_and_decides(paper):
    """About the committed artifacts/ folder itself: its weights match the card, the card's layout is the
    committed layout as it is now, and the networks load on that layout's grid (ingested afresh into
    tmp_path by the `paper` fixture) and agree with the oracle on fresh states."""
    if not (COMMITTED / "card.json").exists():
        pytest.fail(f"{COMMITTED}: the committed promoted model is missing")
    card = read_card(COMMITTED)
    verify_weights(COMMITTED, card)
    assert card_layout_dir(COMMITTED, card).resolve() == PAPER_LAYOUT.resolve()
    assert card["layout_inputs"] == layout_fingerprint(PAPER_LAYOUT)
    layout, art = paper
    out = art / layout.name
    grid, regions = load_layout(out / "layout.npz"), load_regions(out)
    frame = frame_of(grid)
    settings = load_settings(PAPER_LAYOUT)
    for sc in settings.scenarios:
        net, _, _ = load_model(COMMITTED / f"model-{sc.name}.pt", grid, regions, frame)
        m = evaluate_model(net, grid, frame, draw(grid, sc, 500, settings.seed, "eval", 9), settings.seed)
        assert m["accuracy_pending"] >= settings.gate.min_accuracy[sc.name], (sc.name, m["accuracy_pending"])


@pytest.mark.slow                      # `onboarded` trains the tiny model
def test_the_pretrained_model_is_checked_against_its_card(onboarded_copy, capsys):
    """ARTIFACTS/pretrained/, which make layout starts floor layouts from: the committed one verifies; a
    changed byte is named, by validate and by train before it loads the file."""
    import shutil

    from pipeline.artifacts.promotion import verify_pretrained
    from pipeline.config import LayoutError
    pretrained = onboarded_copy / "artifacts" / "pretrained"
    shutil.copytree(REPO / "artifacts" / "pretrained", pretrained)
    assert validate.run(onboarded_copy / "artifacts", STATES) == 0
    assert f"validate {pretrained}: pretrained model checksum ok" in capsys.readouterr().out
    (pretrained / "model.pt").write_bytes((pretrained / "model.pt").read_bytes() + b"x")
    assert validate.run(onboarded_copy / "artifacts", STATES) == 1
    (line,) = [x for x in capsys.readouterr().out.splitlines() if x.startswith("error: ")]
    assert line.startswith(f"error: {pretrained / 'model.pt'}: SHA-256 ") and "differs from its card's" in line
    with pytest.raises(LayoutError, match="differs from its card's model_sha256"):
        verify_pretrained(pretrained)
