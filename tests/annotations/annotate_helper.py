"""Place pallet slots along hand-measured rack faces and write tasks.yaml.

The rack rectangles below were measured by hand from the map images in
../shared/maps beside the repository (black outline / solid rack pixels, world metres, map frame).
This script only reads those maps (to check that every slot really lies on a
rack pixel) and prints or writes YAML.

    python tests/annotations/annotate_helper.py                 # print both
    python tests/annotations/annotate_helper.py --write         # (re)write tasks.yaml files
    python tests/annotations/annotate_helper.py nav2_warehouse  # one map
"""
import os
import sys

import cv2
import numpy as np
import yaml

MAPS_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "..", "shared", "maps")   # ../shared beside the repo
HERE = os.path.dirname(os.path.abspath(__file__))

# rack: (x_min, x_max, y_min, y_max) in metres.
# face: (aisle, rack, side, lo, hi, pitch, skip) -- side is the rack edge that
#       faces the aisle (+x/-x/+y/-y); slots sit every `pitch` m from lo to hi
#       along it (ends kept >= 1.1 m from the rack ends so no slot snaps around
#       the corner), except inside the `skip` intervals (protrusions on the face).
MAPS = {
    "isaac_iw_hub_warehouse": {
        "yaml": "isaac_iw_hub_warehouse/iw_hub_warehouse_navigation.yaml",
        "inset": 0.325,  # racks are only 1.05 m deep here
        "racks": {  # solid core of each rack row (small bumps/legs ignored)
            "west": (-9.775, -8.725, -3.775, 12.425),
            "middle": (-0.775, 0.275, -3.775, 12.425),
            "east": (8.225, 9.275, -3.775, 12.425),
        },
        "faces": [
            ("A1", "west", "+x", -2.7, 11.3, 1.0, []),
            ("A1", "middle", "-x", -2.7, 11.3, 1.0, []),
            ("A2", "middle", "+x", -2.7, 11.3, 1.0, []),
            ("A2", "east", "-x", -2.7, 11.3, 1.0, []),
        ],
        "docks": [(-4.75, -10.0), (4.25, -10.0)],
    },
    "nav2_warehouse": {
        "yaml": "nav2_warehouse/warehouse.yaml",
        "inset": 0.35,
        "racks": {  # outer edge of the black outline
            "R1": (-9.97, -7.93, -21.94, -3.97),
            "R2": (-2.98, -0.94, -21.97, -3.97),
            "R3": (5.03, 7.13, -21.94, -3.94),
            "H1": (-10.27, 7.79, 17.09, 19.19),
            "H2": (-5.53, 12.53, 8.03, 10.13),
        },
        "faces": [
            # R1's east face has I-beam pillars (y -15.2..-14.7, -7.8..-7.2) and leg
            # ticks (y -21.8, -17.4, -13.0, -8.6, -4.1) close to it: keep slots >= 0.45 m away
            ("A1", "R1", "+x", -20.16, -5.17, 1.1,
             [(-17.85, -16.95), (-15.67, -14.23), (-13.45, -12.55), (-9.05, -6.76)]),
            ("A1", "R2", "-x", -20.74, -5.17, 1.1, []),
            ("A2", "R2", "+x", -20.74, -5.17, 1.1, []),
            ("A2", "R3", "-x", -20.74, -5.17, 1.1, []),
            ("A3", "H1", "-y", -4.3, 6.6, 1.1, []),  # only where H1 and H2 overlap
            ("A3", "H2", "+y", -4.3, 6.6, 1.1, []),
            ("A4", "R1", "-x", -20.74, -5.17, 1.1, []),  # west wall | R1
        ],
        "docks": [(-12.5, 0.5), (11.5, 0.5)],
    },
}


def load_nonfree(yaml_path):
    """Occupied-or-unknown mask (ROS map_server trinary rules) and map meta."""
    meta = yaml.safe_load(open(yaml_path))
    img = cv2.imread(os.path.join(os.path.dirname(yaml_path), meta["image"]), cv2.IMREAD_UNCHANGED)
    if img.ndim == 3:
        img = img[:, :, :3].mean(axis=2)
    p = img / 255.0 if meta.get("negate", 0) else (255.0 - img) / 255.0
    return p >= meta["free_thresh"], meta


def slots(spec):
    out = []
    for aisle, rack, side, lo, hi, pitch, skip in spec["faces"]:
        x0, x1, y0, y1 = spec["racks"][rack]
        d = spec["inset"]
        for k in range(int((hi - lo) / pitch + 1e-6) + 1):
            t = lo + k * pitch
            if any(a <= t <= b for a, b in skip):
                continue
            x, y = {"+x": (x1 - d, t), "-x": (x0 + d, t), "+y": (t, y1 - d), "-y": (t, y0 + d)}[side]
            out.append((aisle, round(float(x), 2), round(float(y), 2)))
    return out


def tasks_yaml(name):
    spec = MAPS[name]
    nonfree, meta = load_nonfree(os.path.join(MAPS_DIR, spec["yaml"]))
    h, res, (ox, oy) = nonfree.shape[0], meta["resolution"], meta["origin"][:2]
    lines = ["tasks:"]
    for i, (aisle, x, y) in enumerate(slots(spec), 1):
        r, c = h - 1 - int(np.floor((y - oy) / res)), int(np.floor((x - ox) / res))
        assert nonfree[r, c], f"{name} T{i:03d} ({x}, {y}) is not on a rack pixel"
        lines.append(f"  - {{id: T{i:03d}, aisle: {aisle}, x: {x:.2f}, y: {y:.2f}}}")
    lines.append("docks:")
    for i, (x, y) in enumerate(spec["docks"], 1):
        r, c = h - 1 - int(np.floor((y - oy) / res)), int(np.floor((x - ox) / res))
        assert not nonfree[r, c], f"{name} D{i} is not on free floor"
        lines.append(f"  - {{id: D{i}, x: {x:.2f}, y: {y:.2f}}}")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    write = "--write" in sys.argv
    names = [a for a in sys.argv[1:] if a != "--write"] or list(MAPS)
    for name in names:
        text = tasks_yaml(name)
        if write:
            with open(os.path.join(HERE, name, "tasks.yaml"), "w") as f:
                f.write(text)
            print(f"wrote {name}/tasks.yaml ({text.count('id: T')} slots)")
        else:
            print(f"# {name}\n{text}")
