"""Draw layouts/paper_two_aisle: the paper's Figure 1 as a map_server PGM + YAML, with tasks.yaml.

Two aisles of 3.6 m between three rack rows (outer racks 1.2 m deep, the middle one double-sided,
2.4 m), 16 pallet slots of 1.2 m on each rack face that borders an aisle (64 slots), cross-aisles of
3.6 m at both ends, a 0.2 m wall, and 1 m of unknown space outside it, as a SLAM tool saves a map.
It is one call of the generator: `python -m pipeline synth OUT --preset paper_two_aisle` writes the
same bytes (a promoted model is committed against their SHA-256; tests/test_synth.py checks them).
Run: python scripts/draw_paper_two_aisle.py [OUT_DIR]
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from pipeline import synth  # noqa: E402
from pipeline.synth import draw as image, geometry  # noqa: E402

SPEC = synth.PRESETS["paper_two_aisle"]
RES = SPEC.resolution                        # metres per pixel
BORDER, WALL_T = SPEC.unknown_border, SPEC.wall   # metres of unknown outside the wall, wall thickness


def px(metres: float) -> int:
    return geometry.px(metres, RES)


def draw() -> np.ndarray:
    """(H, W) uint8 image, row 0 at the top; the floor's lower-left corner is BORDER + WALL_T in."""
    return image.draw(SPEC)


def tasks() -> list[dict]:
    """The 64 slots, metres in the map frame (here the floor frame: the origin is -(BORDER + WALL_T))."""
    return [{"id": tid, "aisle": aisle, "x": round(x, 3), "y": round(y, 3)}
            for tid, aisle, x, y in geometry.plan(SPEC).slots]


def main(out: Path) -> None:
    synth.write(out, SPEC, force=True)


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parents[1] / "layouts/paper_two_aisle")
