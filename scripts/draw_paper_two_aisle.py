"""Draw layouts/paper_two_aisle: the paper's Figure 1 as a map_server PGM + YAML, with tasks.yaml.

Two aisles of 3.6 m between three rack rows (outer racks 1.2 m deep, the middle one double-sided,
2.4 m), 16 pallet slots of 1.2 m on each rack face that borders an aisle (64 slots), cross-aisles of
3.6 m at both ends, a 0.2 m wall, and 1 m of unknown space outside it, as a SLAM tool saves a map.
Run: python scripts/draw_paper_two_aisle.py [OUT_DIR]
"""
import sys
from pathlib import Path

import numpy as np

RES = 0.05                                   # metres per pixel
FREE, WALL, UNKNOWN = 254, 0, 205            # map_saver's gray levels
BORDER, WALL_T = 1.0, 0.2                    # metres of unknown outside the wall, wall thickness
AISLE, CROSS, PITCH, SLOTS = 3.6, 3.6, 1.2, 16
RACKS = [(0.0, 1.2), (4.8, 7.2), (10.8, 12.0)]   # x extent of the three rack rows, metres
WIDTH, HEIGHT = 12.0, CROSS + SLOTS * PITCH + CROSS  # interior, metres


def px(metres: float) -> int:
    return int(round(metres / RES))


def draw() -> np.ndarray:
    pad = BORDER + WALL_T
    w, h = px(WIDTH + 2 * pad), px(HEIGHT + 2 * pad)
    img = np.full((h, w), UNKNOWN, np.uint8)

    def fill(x0, y0, x1, y1, value):         # metres in the interior frame; row 0 is the top
        img[h - px(y1 + pad):h - px(y0 + pad), px(x0 + pad):px(x1 + pad)] = value

    fill(-WALL_T, -WALL_T, WIDTH + WALL_T, HEIGHT + WALL_T, WALL)
    fill(0, 0, WIDTH, HEIGHT, FREE)
    for x0, x1 in RACKS:
        fill(x0, CROSS, x1, CROSS + SLOTS * PITCH, WALL)
    return img


def tasks() -> list[dict]:
    # Slot centres 0.3 m inside the rack face, so each snaps to its own aisle, not the cross-aisle.
    faces = [("A1", 0.9), ("A1", 5.1), ("A2", 6.9), ("A2", 11.1)]
    out = []
    for aisle, x in faces:
        for k in range(SLOTS):
            out.append({"id": f"T{len(out) + 1:03d}", "aisle": aisle, "x": x,
                        "y": round(CROSS + (k + 0.5) * PITCH, 3)})
    return out


def main(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    img = draw()
    h, w = img.shape
    with open(out / "map.pgm", "wb") as f:
        f.write(f"P5\n# CREATOR: scripts/draw_paper_two_aisle.py {RES:.3f} m/pix\n{w} {h}\n255\n".encode())
        f.write(img.tobytes())
    origin = -(BORDER + WALL_T)
    (out / "map.yaml").write_text(
        f"image: map.pgm\nmode: trinary\nresolution: {RES}\norigin: [{origin}, {origin}, 0.0]\n"
        "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.25\n")
    lines = ["# Pallet slots of the paper's two-aisle warehouse (Figure 1), metres in the map frame.",
             "tasks:"]
    lines += [f"  - {{id: {t['id']}, aisle: {t['aisle']}, x: {t['x']}, y: {t['y']}}}" for t in tasks()]
    lines += ["docks:", f"  - {{id: D1, x: {WIDTH / 2}, y: {CROSS / 2}}}"]
    (out / "tasks.yaml").write_text("\n".join(lines) + "\n")
    (out / "layout.yaml").write_text(
        "# One planning cell per pallet slot keeps the network input small (10 x 22 cells).\n"
        "cell_size: 1.2\nvehicle_radius: 0.4\nreach: 1.3\nmax_aisle_width: 9.0\n")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parents[1] / "layouts/paper_two_aisle")
