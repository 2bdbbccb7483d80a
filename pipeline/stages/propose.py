"""Before the stages: a tasks.yaml proposed from the map alone, for a person to confirm (`python -m pipeline propose`).

Reads:  <layout>/map.yaml and its image, <layout>/layout.yaml (optional: the propose section, vehicle_radius)
Writes: <layout>/tasks.proposed.yaml (never tasks.yaml: a tasks.yaml there is the user's), or with
        `--write OUT` a new layout folder OUT/{map.yaml (the image by absolute path), tasks.yaml, layout.yaml
        (the layout's own, plus the keys a proposal needs that it does not set: layout_keys)}; and
        artifacts/<layout>/propose/{preview.png, report.md},
        artifacts/<layout>/logs/propose-*.mcap. Every file atomically; on a refusal, no file but the log.

The reading of the map is core/racks.py's (racks, faces, aisles, slots, what it was unsure of). The layout
folder is an input everywhere else; tasks.proposed.yaml is the one file written beside it, because a
proposal belongs next to the map it was read from, under a name no stage reads.
"""
from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np

from ..artifacts import paths
from ..artifacts.atomic import write_text
from ..artifacts.begin import begin
from ..artifacts.lock import layout_lock
from ..artifacts.figures import save_png
from ..config import LayoutError, read_yaml
from ..core.mapio import OccupancyMap, load_map
from ..core.racks import Proposal, propose
from ..core.segmentation import AISLE_COLOURS

PROPOSED = "tasks.proposed.yaml"


def num(v: float) -> str:
    """A coordinate as tasks.yaml holds it: millimetres."""
    return f"{round(v, 3) + 0.0}"


def tasks_text(p: Proposal, source: Path) -> str:
    lines = [f"# Proposed by `python -m pipeline propose` from {source}: {len(p.slots)} slots in {len(p.aisles)} "
             f"aisles along {len(p.faces)} rack faces.", "# Check it against the building (the preview and report "
             "are in artifacts/<layout>/propose/), then use it as tasks.yaml.", "tasks:"]
    lines += [f"  - {{id: {tid}, aisle: {a}, x: {num(x)}, y: {num(y)}}}" for tid, a, x, y in p.slots]
    lines += ["# docks (optional, drop-off points for the simulator), metres in the map frame:",
              "# docks:", "#   - {id: D1, x: 0.0, y: 0.0}"]
    return "\n".join(lines) + "\n"


def report_text(p: Proposal, name: str, settings) -> str:
    cfg = settings.propose
    lines = [f"# Proposed tasks for {name}", "",
             f"{len(p.racks)} rack rows, {len(p.faces)} faces onto {len(p.aisles)} aisles, {len(p.slots)} slots "
             f"(pitch {cfg.slot_pitch} m, standoff {cfg.standoff} m; rack rows at {p.angle:.2f} degrees in the map "
             f"frame).", "", "## Options", "", "| option | value | |", "|---|---|---|"]
    lines += [f"| --{k} | {v} | {how} |" for k, (v, how) in p.inferred.items()]
    lines += ["", "Every inferred value can be given instead (the option, or the propose section of layout.yaml).",
              "", "| aisle | faces | slots | narrowest (m) | centre (x, y) |", "|---|---|---|---|---|"]
    lines += [f"| {a.name} | {a.faces} | {a.slots} | {a.width:.2f} | {a.centre[0]:.2f}, {a.centre[1]:.2f} |"
              for a in p.aisles]
    lines += ["", "## Left out (gray in the preview)", ""] + (
        [f"- {what}, at x {c[:, 0].min():.2f}..{c[:, 0].max():.2f}, y {c[:, 1].min():.2f}..{c[:, 1].max():.2f}"
         for what, c in p.left_out] or ["- nothing"])
    lines += ["", "## Unsure of", ""] + ([f"- {w}" for w in notes_of(p)] or ["- nothing"])
    return "\n".join(lines) + "\n"


def pitch_note(p: Proposal) -> str | None:
    """The pitch the uprights suggest, as the report and the console say it; None when no upright row was seen."""
    pitch, regular = p.pitch_hint
    if pitch is None:
        return None
    given = float(p.inferred.get("pitch", ("0", ""))[0])
    if regular:
        return f"the uprights stand {pitch} m apart: a bay of {pitch} m (the pitch given is {given} m)"
    return f"pitch unsure: the uprights' spacing is irregular (median {pitch} m; the pitch given is {given} m)"


def notes_of(p: Proposal) -> list[str]:
    """The warnings, and the pitch suggestion when the uprights' spacing is irregular or differs from the pitch."""
    note, (pitch, regular) = pitch_note(p), p.pitch_hint
    given = float(p.inferred.get("pitch", ("0", ""))[0])
    odd = note is not None and (not regular or abs(pitch - given) > 0.1 * given)
    return p.warnings + ([note] if odd else [])


def preview_png(omap: OccupancyMap, p: Proposal, name: str, path: Path) -> np.ndarray:
    """The map with racks (outlines), faces (thick), slots (dots in their aisle's colour) and aisle ids."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    h, w = omap.shape
    res, (ox, oy) = omap.meta.resolution, omap.meta.origin[:2]
    gray = np.where(omap.data == 0, 1.0, np.where(omap.data < 0, 0.75, 0.0))
    scale = 10.0 / max(h, w)
    fig, ax = plt.subplots(figsize=(max(4.0, w * scale + 1.5), max(4.0, h * scale + 1.0)), dpi=120)
    ax.imshow(gray, cmap="gray", vmin=0, vmax=1, extent=(ox, ox + w * res, oy, oy + h * res), interpolation="nearest")
    for _, corners in p.left_out:                  # read and left out: gray, dashed
        c = np.vstack([corners, corners[:1]])
        ax.fill(c[:, 0], c[:, 1], color="0.5", alpha=0.3, lw=0)
        ax.plot(c[:, 0], c[:, 1], color="0.4", lw=0.8, ls="--")
    for r in p.racks:
        c = np.vstack([r.corners, r.corners[:1]])
        ax.plot(c[:, 0], c[:, 1], color="tab:orange", lw=0.8)
    colour = {a.name: AISLE_COLOURS[i % len(AISLE_COLOURS)] / 255.0 for i, a in enumerate(p.aisles)}
    for f in p.faces:
        ax.plot(f.ends[:, 0], f.ends[:, 1], color=colour[f.aisle], lw=2.0)
    if p.slots:
        xy = np.array([(x, y) for _, _, x, y in p.slots])
        ax.scatter(xy[:, 0], xy[:, 1], s=6, c=[colour[a] for _, a, _, _ in p.slots], edgecolors="black", linewidths=0.3)
    for a in p.aisles:
        ax.text(*a.centre, a.name, fontsize=8, weight="bold", ha="center", va="center",
                bbox={"facecolor": "white", "alpha": 0.7, "lw": 0, "pad": 1})
    ax.set_title(f"{name}: {len(p.racks)} racks, {len(p.aisles)} aisles, {len(p.slots)} slots proposed"
                 f"{f', {len(p.warnings)} notes' if p.warnings else ''}", fontsize=9)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    return save_png(fig, path)


def layout_keys(settings, overrides: dict | None, own: dict) -> list[str]:
    """layout.yaml lines for the keys a proposed layout needs and the layout's own layout.yaml does not set, so
    that `make layout` runs on the written folder with no hand edit: `cell_size: auto` (the default 0.6 m
    may put two slots of a short pitch on one cell; auto takes the largest that keeps them apart), the
    aisle width the proposal allowed when it is wider than segment's, and the propose options given, so
    that a later `propose` of the folder reads the map as this one did."""
    lines = []
    if "cell_size" not in own:
        lines += ["# the largest planning cell that keeps every proposed slot on its own cell", "cell_size: auto"]
    widest = settings.propose.max_aisle_width
    if "max_aisle_width" not in own and widest > settings.max_aisle_width:
        lines += ["# the widest corridor the proposal read as an aisle", f"max_aisle_width: {widest}"]
    given = (overrides or {}).get("propose")
    if given and "propose" not in own:
        import yaml
        lines += ["# the options the proposal was made with",
                  "propose: " + yaml.safe_dump(given, default_flow_style=True, sort_keys=True).strip()]
    return lines


def layout_text(layout_dir: Path, settings, overrides: dict | None) -> str | None:
    """OUT/layout.yaml: the layout's own text (its comments kept), then layout_keys; None when both are empty."""
    src = layout_dir / "layout.yaml"
    text = src.read_text() if src.is_file() else ""
    own = (read_yaml(src, "layout settings") or {}) if text else {}
    extra = layout_keys(settings, overrides, own if isinstance(own, dict) else {})
    if extra:
        text = (text.rstrip("\n") + "\n" if text.strip() else "") + \
            "# Added by `python -m pipeline propose --write`:\n" + "\n".join(extra) + "\n"
    return text or None


def write_layout(out: Path, layout_dir: Path, omap: OccupancyMap, tasks: str, layout: str | None) -> None:
    """A new layout folder OUT: map.yaml with the image by absolute path, tasks.yaml, layout.yaml (layout_text);
    written to a temporary folder beside OUT, then renamed. OUT must be new or empty."""
    import yaml
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise LayoutError(f"{out}: exists and is not an empty folder; expected a new folder for the proposed layout "
                          f"(--write never replaces a layout)")
    doc = read_yaml(layout_dir / "map.yaml", "a map_server YAML")
    doc["image"] = str(omap.meta.image.resolve())
    tmp = out.with_name(f".{out.name}.tmp-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        tmp.mkdir()
        write_text(tmp / "map.yaml", f"# {layout_dir / 'map.yaml'} with its image by absolute path\n"
                   + yaml.safe_dump(doc, sort_keys=False))
        write_text(tmp / "tasks.yaml", tasks)
        if layout is not None:
            write_text(tmp / "layout.yaml", layout)
        if out.is_dir():
            out.rmdir()
        tmp.rename(out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


# ---------------------------------------------------------------- stage

def run(layout_dir, artifacts_root=None, overrides: dict | None = None, write: Path | None = None) -> Proposal:
    layout_dir = Path(layout_dir)
    settings, out, log = begin("propose", layout_dir, Path(artifacts_root or "artifacts"), overrides)
    with log, layout_lock(out, "propose"):           # one run a layout folder (artifacts.lock)
        map_yaml = layout_dir / "map.yaml"
        omap = load_map(map_yaml, settings.max_image_pixels)
        log.add_input("map.yaml", map_yaml)
        log.add_input("image", omap.meta.image)
        p = propose(omap, settings.propose, str(map_yaml), vehicle_width=2 * settings.vehicle_radius)
        tasks = tasks_text(p, map_yaml)
        if write is not None:
            write_layout(Path(write), layout_dir, omap, tasks, layout_text(layout_dir, settings, overrides))
            target = Path(write) / "tasks.yaml"
        else:
            target = layout_dir / PROPOSED
            write_text(target, tasks)
        paths.propose_dir(out).mkdir(parents=True, exist_ok=True)
        rgb = preview_png(omap, p, layout_dir.resolve().name, paths.propose_preview(out))
        write_text(paths.propose_report(out), report_text(p, layout_dir.resolve().name, settings))
        log.image("/preview", rgb)
        for w in notes_of(p) + [f"left out: {what}" for what, _ in p.left_out]:
            log.info(w)
        log.metrics({"racks": len(p.racks), "faces": len(p.faces), "aisles": len(p.aisles), "slots": len(p.slots),
                     "slots_per_aisle": {a.name: a.slots for a in p.aisles}, "warnings": len(p.warnings),
                     "inferred": {k: v for k, (v, how) in p.inferred.items() if how == "inferred"},
                     "left_out": len(p.left_out), "pitch_hint": p.pitch_hint[0],
                     "angle_deg": p.angle, "written": str(target)})
        print(f"propose {layout_dir.resolve().name}: {len(p.racks)} racks, {len(p.aisles)} aisles, {len(p.slots)} "
              f"slots ({', '.join(f'{a.name}: {a.slots}' for a in p.aisles)}) -> {target}; preview and report in "
              f"{paths.propose_dir(out)}")
        print("  options: " + ", ".join(f"--{k} {v} ({how})" for k, (v, how) in p.inferred.items()))
        for what, _ in p.left_out:
            print(f"  left out: {what}")
        if pitch_note(p):
            print(f"  pitch: {pitch_note(p)}")
        for w in notes_of(p):
            print(f"  unsure: {w}")
    return p
