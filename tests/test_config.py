"""Settings: the values that reach recorded artifacts stay as they were, and the generated reference
cannot drift from the fields."""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

from pipeline.config import Settings, load_settings
from pipeline.core.learn import fingerprint, model_config

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "layouts" / "paper_two_aisle"


def digest(d: dict) -> str:
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def test_training_fingerprint_is_unchanged():
    """The training stage seeds and resumes by this fingerprint, which json-dumps settings.train and the
    Scenario with default=str: their str() is part of it. Values recorded before the pydantic move."""
    s = load_settings(PAPER)
    assert str(s.scenarios[1]) == "Scenario(name='s2', vehicles=4, pending=5, train=32000, test=50000)"
    assert fingerprint("x", s.train, model_config(s.train, (10, 22)).to_dict(), s.scenarios[1], None) == "97bfc6bac179f082"
    assert fingerprint("x", s.train, model_config(s.train, (74, 44)).to_dict(), s.scenarios[0], None) == "895a930b4226ac0b"


def test_to_dict_is_unchanged():
    """settings.to_dict() goes into model cards and stamps: same keys, same values."""
    assert digest(load_settings(PAPER).to_dict()) == "0675257519287c96"
    assert digest(Settings().to_dict()) == "d136556f5387b5cc"
