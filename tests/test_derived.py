"""artifacts.derived, the one in-memory ingest + segment (validate, pretrain's floors, ensure_derived, paper_gpu):
the grid and regions it builds are the ones the ingest and segment stages write, and a layout whose aisles are
not found as annotated is refused in the segment stage's words."""
import shutil
from pathlib import Path

import numpy as np
import pytest

from pipeline.artifacts import load_regions, save_layout
from pipeline.artifacts.derived import grid_and_regions
from pipeline.artifacts.promotion import PROMOTED, read_card
from pipeline.audit import sha256_file
from pipeline.config import LayoutError, load_settings
from pipeline.stages import segment
from pipeline.stages.pretrain import grid_of

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO / "layouts" / "paper_two_aisle"


def test_the_grid_and_regions_built_in_memory_are_what_ingest_and_segment_write(tmp_path):
    grid, regions = grid_and_regions(PAPER, load_settings(PAPER))
    out = tmp_path / PAPER.name
    out.mkdir()
    save_layout(grid, out / "layout.npz")
    # the layout.npz that ingest wrote for the committed model, byte for byte
    assert sha256_file(out / "layout.npz") == read_card(REPO / "artifacts" / PAPER.name / PROMOTED)["layout_npz_sha256"]
    segment.run(PAPER, tmp_path)                          # the stage, from that layout.npz
    stored = load_regions(out)
    assert stored.dtype == regions.dtype and np.array_equal(stored, regions)


def test_a_layout_whose_aisles_are_not_found_as_annotated_is_refused_in_segments_words(tmp_path):
    layout = tmp_path / "swapped"
    shutil.copytree(PAPER, layout)
    tasks = (layout / "tasks.yaml").read_text()
    (layout / "tasks.yaml").write_text(tasks.replace("{id: T001, aisle: A1,", "{id: T001, aisle: A2,"))
    expected = (f"{layout / 'tasks.yaml'}: segmentation does not match the annotation (1 problems): task T001: "
                f"pick cell (19, 2) lies in A1; expected aisle A2")
    with pytest.raises(LayoutError) as refused:
        grid_and_regions(layout, load_settings(layout))
    assert str(refused.value).startswith(expected)
    with pytest.raises(LayoutError) as by_pretrain:          # pretraining's floors say the same
        grid_of(layout)
    assert str(by_pretrain.value) == str(refused.value)
