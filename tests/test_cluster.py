"""The fan-out (pipeline/cluster): results in the order given, one task's error not the others', and `layouts`
over tiny layouts giving the same table in process and on a local Ray."""
from __future__ import annotations

import json
import re

import pytest

from pipeline import synth
from pipeline.cluster import Done, fan_out


def square_or_refuse(x: int) -> int:
    if x == 3:
        raise ValueError("three is refused\nsecond line")
    return x * x


def test_in_process_results_keep_their_order_and_an_error_stays_its_own():
    done = fan_out(square_or_refuse, [(1,), (3,), (4,)], ["a", "b", "c"], ray="off", progress=False)
    assert [d.name for d in done] == ["a", "b", "c"]
    assert [d.value for d in done] == [1, None, 16]
    assert done[1].error == "ValueError: three is refused" and done[0].error is None
    assert all(isinstance(d, Done) and d.seconds >= 0 for d in done)


def tiny_layout(root, name: str, seed: int):
    """A tiny synthetic floor with a tiny training (one thread: the same weights in any process)."""
    layout = root / name
    synth.write(layout, synth.PRESETS["tiny"])
    (layout / "layout.yaml").write_text((layout / "layout.yaml").read_text() + (
        f"seed: {seed}\n"
        "scenarios:\n  - {name: s1, vehicles: 4, pending: 3, train: 1600, test: 200}\n"
        "train: {preset: floor, pretrained: 'off', floor_batch_size: 32, pending_mix: [3, 5], fleet_mix: [2, 4], "
        "floor_epochs: 2, holdout: 100, threads: 1, threads_from_load: false}\n"
        "gate: {eval_states: 500, min_accuracy: {s1: 0.5}}\n"))
    return layout


def rows(stdout: str) -> dict[str, tuple[str, str]]:
    """layout -> (result, accuracy) of the printed table (the time column left out)."""
    out = {}
    for line in stdout.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if len(cells) == 4 and cells[0] not in ("layout", "---"):
            out[cells[0]] = (cells[1], cells[3])
    return out


@pytest.mark.slow
def test_layouts_in_process_and_on_ray_give_the_same_table_and_a_bad_folder_its_own_row(cli, tmp_path):
    pytest.importorskip("ray")
    a, b = tiny_layout(tmp_path, "tiny_a", 1), tiny_layout(tmp_path, "tiny_b", 2)
    missing = tmp_path / "no_such_layout"
    off = cli("--artifacts", tmp_path / "off", "layouts", a, b, missing, "--ray", "off")
    on = cli("--artifacts", tmp_path / "on", "layouts", a, b, missing, "--ray", "auto")
    assert off.returncode == on.returncode == 1, off.stderr + on.stderr        # the missing folder
    got_off, got_on = rows(off.stdout), rows(on.stdout)
    assert set(got_off) == {"tiny_a", "tiny_b", "no_such_layout"}
    assert got_off == got_on, (off.stdout, on.stdout)                        # bit-identical accuracies
    assert got_off["no_such_layout"][0].startswith("refused: LayoutError") and "not found" in got_off["no_such_layout"][0]
    assert all(re.fullmatch(r"s1 0\.\d{4}", got_off[k][1]) and got_off[k][0] == "promoted" for k in ("tiny_a", "tiny_b"))
    gate = json.loads((tmp_path / "on" / "tiny_b" / "gate.json").read_text())
    assert gate["promoted"] and (tmp_path / "on" / "tiny_b" / "layout.log").read_text().count("[train]") == 1
