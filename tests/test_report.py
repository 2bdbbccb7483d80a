"""The layout report (stages/report.run) from the tiny onboarded run: index.md with the scenario's
row and gate checks, and every picture it names written beside it as a PNG."""
from __future__ import annotations

import re
import shutil

import pytest

from pipeline.stages import report

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow                      # the session's `onboarded` fixture trains the tiny model
def test_build_writes_the_index_and_every_picture_it_names(onboarded_copy):
    out = onboarded_copy / "artifacts" / "tiny"
    shutil.rmtree(out / "report")                       # built afresh, not left over from onboard's run
    index = report.run(out, "tiny")
    assert index == out / "report" / "index.md"
    text = index.read_text()
    assert text.startswith("# tiny: dispatcher report\n") and "Promoted: **yes**" in text
    assert re.search(r"^\| s1 \| 4 \| 3 \| \d\.\d{4} \| ", text, re.M)
    assert re.search(r"^- s1: accuracy \d\.\d{4} \(bar >= 0\.0\) ok; ", text, re.M)
    named = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert {"curves.png", "accuracy.png", "tisa.png", "segment.png", "samples-s1-samples.png"} <= set(named)
    for name in named:
        assert (out / "report" / name).read_bytes()[:8] == PNG, name
    assert sorted(p.name for p in (out / "report").iterdir()) == sorted(named + ["index.md"])
