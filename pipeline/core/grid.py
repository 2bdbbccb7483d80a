"""The planning grid: a layout folder's map and tasks become drivable cells, snapped tasks and path distances.

The planning grid has `cell_size` cells laid from the map origin (lower-left). A cell is drivable
when the pixel under its centre is free after inflating occupied and unknown pixels by the vehicle
radius, and no occupied or unknown pixel lies inside it (so a wall thinner than a cell never
leaks). The operating area is the drivable region (4-connected) holding the pick cells. Path
distances from every pick cell to every operating-area cell are computed once here (build_layout), by
core.distances: its move graph (4-moves, and diagonals without corner cutting) and compact DistTable.
"""
from __future__ import annotations

import dataclasses
import hashlib
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from ..config import LayoutError, Settings, read_yaml
from .distances import DistTable, path_table
from .mapio import OccupancyMap, is_number, load_map

# Cell codes of Layout.cells
BLOCKED, DRIVABLE, AREA = 0, 1, 2   # AREA: drivable and part of the operating area


@dataclass(frozen=True)
class Tasks:
    ids: list[str]
    aisles: list[str]                  # aisle id of each task
    xy: np.ndarray                     # (S, 2) metres, map frame
    dock_ids: list[str]
    dock_xy: np.ndarray                # (D, 2) metres, map frame
    charger_ids: list[str] = dataclasses.field(default_factory=list)
    charger_xy: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2)))   # (C, 2) metres


def layout_digest(grid: "Layout") -> str:
    """SHA-256 of what a layout is, independent of how layout.npz stores it: the cells, the slots (ids,
    aisles, places, pick cells), the docks and the frame. The path table is left out: it follows from them;
    so are the chargers, which no network reads (the rule's feasibility check does).
    Equal digests mean a model trained on one fits the other as it is (make layout's adapt check)."""
    h = hashlib.sha256()
    for part in (grid.cells.astype(np.uint8), np.asarray(grid.origin, np.float64), np.float64(grid.cell_size),
                 np.asarray(grid.task_aisle, np.int64), np.round(np.asarray(grid.task_xy, np.float64), 6),
                 np.asarray(grid.pick, np.int64), np.round(np.asarray(grid.dock_xy, np.float64).reshape(-1), 6)):
        h.update(np.ascontiguousarray(part).tobytes())
    h.update("\0".join([*grid.task_ids, "|", *grid.aisle_names, "|", *grid.dock_ids]).encode())
    h.update(str(tuple(grid.cells.shape)).encode())
    return h.hexdigest()


@dataclass
class Layout:
    """Everything later stages need about a layout, as arrays. Saved as layout.npz."""
    name: str
    cell_size: float                   # metres
    origin: np.ndarray                 # (2,) world x, y of the grid's lower-left corner
    cells: np.ndarray                  # (H, W) uint8: BLOCKED / DRIVABLE / AREA; row 0 = top
    task_ids: list[str]
    aisle_names: list[str]             # distinct aisle ids, in order of first appearance
    task_aisle: np.ndarray             # (S,) int index into aisle_names
    task_xy: np.ndarray                # (S, 2) slot position, metres
    pick: np.ndarray                   # (S,) flat index of each task's pick cell
    dist: DistTable                    # [slot, flat cell] -> float32 path metres from pick cell; inf off the area
    dock_ids: list[str]
    dock_xy: np.ndarray                # (D, 2)
    map_shape: tuple[int, int]         # pixels of the source image
    resolution: float                  # metres per pixel of the source image
    cell_choice: dict | None = None    # cell_size auto: {"cell_size", "reason"} (ingest reports it; not saved)
    charger_ids: list[str] = dataclasses.field(default_factory=list)     # tasks.yaml's chargers
    charger_xy: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2)))   # (C, 2) metres

    @property
    def shape(self) -> tuple[int, int]:
        return self.cells.shape

    @property
    def area_cells(self) -> np.ndarray:
        """Flat indices of the operating-area cells, ascending."""
        return np.flatnonzero(self.cells.ravel() == AREA)

    def cell_centres(self, flat: np.ndarray) -> np.ndarray:
        """(N, 2) world x, y of flat cell indices."""
        h, w = self.shape
        r, c = np.divmod(np.asarray(flat), w)
        x = self.origin[0] + (c + 0.5) * self.cell_size
        y = self.origin[1] + (h - 1 - r + 0.5) * self.cell_size
        return np.stack([x, y], axis=1)

    def snap(self, xy: np.ndarray, reach: float, area_only: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Nearest drivable (operating-area) cell to each point within `reach` metres: (flat, metres); -1 where none."""
        tree, allowed = self._cells_tree(area_only)
        if tree is None:
            return np.full(len(xy), -1), np.full(len(xy), np.inf)
        d, i = tree.query(np.asarray(xy, float).reshape(-1, 2), distance_upper_bound=reach)
        found = np.isfinite(d)
        return np.where(found, allowed[np.minimum(i, len(allowed) - 1)], -1), d

    def _cells_tree(self, area_only: bool):
        """(KD-tree of the allowed cells' centres or None, their flat indices), built once per grid: a service
        snaps every request's vehicles, and building the tree of a large floor's cells costs milliseconds.
        Keyed by the grid's cells and frame, so a grid changed in place builds it again."""
        key = (area_only, float(self.cell_size), *map(float, self.origin), self.cells.shape, hash(self.cells.tobytes()))
        cache = self.__dict__.setdefault("_snap_trees", {})
        if key not in cache:
            if len(cache) >= 4:                  # a grid edited again and again keeps only the latest trees
                cache.clear()
            allowed = self.area_cells if area_only else np.flatnonzero(self.cells.ravel() != BLOCKED)
            cache[key] = (cKDTree(self.cell_centres(allowed)) if len(allowed) else None, allowed)
        return cache[key]

    def __getstate__(self):
        """Pickled without the snapping trees (a worker builds its own)."""
        return {k: v for k, v in self.__dict__.items() if k != "_snap_trees"}


# ---------------------------------------------------------------- tasks.yaml

def parse_tasks(path: Path) -> Tasks:
    if not path.is_file():
        raise LayoutError(f"{path}: tasks file not found; expected a tasks.yaml with a 'tasks' list")
    doc = read_yaml(path, "a mapping with a 'tasks' list")
    if not isinstance(doc, dict) or "tasks" not in doc:
        raise LayoutError(f"{path}: missing required key 'tasks'; expected a mapping with a 'tasks' list")
    unknown = set(doc) - {"tasks", "docks", "chargers"}
    if unknown:
        raise LayoutError(f"{path}: unknown key '{sorted(map(str, unknown))[0]}'; expected 'tasks' and optionally "
                          f"'docks' and 'chargers'")
    raw = doc["tasks"]
    if not isinstance(raw, list) or not raw:
        raise LayoutError(f"{path}: 'tasks' is {raw!r}; expected a non-empty list of {{id, aisle, x, y}}")

    def entries(items, kind: str, need_aisle: bool):
        ids, aisles, xy, seen = [], [], [], {}
        for i, t in enumerate(items):
            where = f"{kind}[{i}]"
            if not isinstance(t, dict):
                raise LayoutError(f"{path}: {where} is {t!r}; expected a mapping {{id, aisle, x, y}}")
            tid = t.get("id")
            if tid is None or str(tid).strip() == "":
                raise LayoutError(f"{path}: {where} has no 'id'; expected a unique id")
            tid = str(tid)
            name = f"{kind[:-1]} {tid}"
            if tid in seen:
                raise LayoutError(f"{path}: duplicate {kind[:-1]} id {tid} ({kind}[{seen[tid]}] and {where}); "
                                  f"expected unique ids")
            seen[tid] = i
            if need_aisle:
                aisle = t.get("aisle")
                if aisle is None or str(aisle).strip() == "":
                    raise LayoutError(f"{path}: {name} has no 'aisle'; expected the id of the aisle it faces")
                aisles.append(str(aisle))
            for key in ("x", "y"):
                v = t.get(key)
                if not is_number(v):
                    raise LayoutError(f"{path}: {name} '{key}' is {v!r}; expected a number (metres, map frame)")
            extra = set(t) - {"id", "aisle", "x", "y"} if need_aisle else set(t) - {"id", "x", "y"}
            if extra:
                raise LayoutError(f"{path}: {name} has unknown key '{sorted(map(str, extra))[0]}'; expected "
                                  f"{'id, aisle, x, y' if need_aisle else 'id, x, y'}")
            ids.append(tid)
            xy.append((float(t["x"]), float(t["y"])))
        return ids, aisles, np.array(xy, float).reshape(-1, 2)

    ids, aisles, xy = entries(raw, "tasks", True)
    docks = doc.get("docks") or []
    if not isinstance(docks, list):
        raise LayoutError(f"{path}: 'docks' is {docks!r}; expected a list of {{id, x, y}}")
    dock_ids, _, dock_xy = entries(docks, "docks", False)
    chargers = doc.get("chargers") or []
    if not isinstance(chargers, list):
        raise LayoutError(f"{path}: 'chargers' is {chargers!r}; expected a list of {{id, x, y}}")
    charger_ids, _, charger_xy = entries(chargers, "chargers", False)
    return Tasks(ids, aisles, xy, dock_ids, dock_xy, charger_ids, charger_xy)


# ---------------------------------------------------------------- planning grid

def inflate(occ: OccupancyMap, vehicle_radius: float) -> tuple[np.ndarray, np.ndarray]:
    """(free, inflated_free) pixel masks: map_server free, and free farther than the radius from anything else."""
    free = (occ.data >= 0) & (occ.data < 50)   # map_server free (0) and low scale-mode costs
    # Distance from each free pixel to the nearest blocked one, with the outside of the image blocked.
    padded = np.pad(free, 1, constant_values=False).astype(np.uint8)
    clearance = cv2.distanceTransform(padded, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[1:-1, 1:-1] * occ.meta.resolution
    return free, clearance > vehicle_radius


def planning_grid(occ: OccupancyMap, cell_size: float, vehicle_radius: float, masks=None) -> np.ndarray:
    """(H, W) bool drivable cells; row 0 = top. See the module docstring for the rule. `masks`: inflate()'s
    result for this radius, when the caller tries several cell sizes."""
    res = occ.meta.resolution
    h_px, w_px = occ.shape
    free, inflated_free = masks if masks is not None else inflate(occ, vehicle_radius)

    h, w = math.ceil(h_px * res / cell_size - 1e-9), math.ceil(w_px * res / cell_size - 1e-9)
    # Cell of every pixel, by the pixel's centre.
    pc = np.floor((np.arange(w_px) + 0.5) * res / cell_size).astype(int)
    pr = h - 1 - np.floor((h_px - np.arange(h_px) - 0.5) * res / cell_size).astype(int)
    cell_of_px = (pr[:, None] * w + pc[None, :]).ravel()
    blocked_px = np.bincount(cell_of_px, weights=(~free).ravel(), minlength=h * w).reshape(h, w)
    # Pixel under each cell's centre.
    cx = np.floor((np.arange(w) + 0.5) * cell_size / res).astype(int)
    cy = h_px - 1 - np.floor((h - np.arange(h) - 0.5) * cell_size / res).astype(int)
    inside = (cy[:, None] >= 0) & (cy[:, None] < h_px) & (cx[None, :] < w_px)
    centre_free = np.zeros((h, w), bool)
    centre_free[inside] = inflated_free[np.clip(cy, 0, h_px - 1)[:, None].repeat(w, 1)[inside],
                                        np.clip(cx, 0, w_px - 1)[None, :].repeat(h, 0)[inside]]
    return centre_free & (blocked_px == 0)


AUTO_CELL_MAX = 2.0      # metres: the coarsest cell `cell_size: auto` tries


class SharedCellError(LayoutError):
    """Two slots snap to one pick cell: the one refusal a smaller cell size fixes."""


@dataclass
class GridAt:
    """The planning grid at one cell size, checked: drivable cells, each slot's pick cell, the operating area."""
    cell_size: float
    drivable: np.ndarray               # (H, W) bool
    pick: np.ndarray                   # (S,) flat pick cell of each slot
    area: np.ndarray                   # (H, W) bool operating area


def grid_at(occ: OccupancyMap, tasks: Tasks, tasks_path: Path, cs: float, settings: Settings, masks=None) -> GridAt:
    """The grid at cell size `cs`, or the LayoutError that refuses it (SharedCellError: two slots, one cell)."""
    res, (h_px, w_px) = occ.meta.resolution, occ.shape
    drivable = planning_grid(occ, cs, settings.vehicle_radius, masks)
    h, w = drivable.shape
    probe = Layout(name="", cell_size=cs, origin=np.array(occ.meta.origin[:2], float),
                   cells=drivable.astype(np.uint8) * DRIVABLE, task_ids=tasks.ids, aisle_names=[],
                   task_aisle=np.zeros(0, int), task_xy=tasks.xy, pick=np.zeros(0, int),
                   dist=DistTable.empty(h * w), dock_ids=tasks.dock_ids, dock_xy=tasks.dock_xy,
                   map_shape=(h_px, w_px), resolution=res)
    pick, gap = probe.snap(tasks.xy, settings.reach, area_only=False)
    if (pick < 0).any():
        i = int(np.flatnonzero(pick < 0)[0])
        raise LayoutError(f"{tasks_path}: task {tasks.ids[i]} has no drivable cell within reach "
                          f"{settings.reach} m of ({tasks.xy[i, 0]:.2f}, {tasks.xy[i, 1]:.2f}); expected one "
                          f"(raise 'reach' or lower 'vehicle_radius'/'cell_size' in layout.yaml)")
    _, first = np.unique(pick, return_index=True)
    if len(first) < len(pick):
        dup = int(np.setdiff1d(np.arange(len(pick)), first)[0])
        other = int(np.flatnonzero(pick == pick[dup])[0])
        raise SharedCellError(f"{tasks_path}: tasks {tasks.ids[other]} and {tasks.ids[dup]} snap to the same "
                              f"pick cell at cell_size {cs:g} m; expected distinct cells (lower 'cell_size' in "
                              f"layout.yaml)")

    # Operating area: the 4-connected drivable region holding most pick cells.
    labels, _ = ndimage.label(drivable)
    pick_label = labels.ravel()[pick]
    area_label = np.bincount(pick_label).argmax()
    stray = np.flatnonzero(pick_label != area_label)
    if len(stray):
        i = int(stray[0])
        names = ", ".join(tasks.ids[j] for j in stray[:5])
        raise LayoutError(f"{tasks_path}: task {tasks.ids[i]} is not reachable from the rest of the operating "
                          f"area (its pick cell lies in a separate drivable region; unreachable: {names}"
                          f"{' ...' if len(stray) > 5 else ''}); expected every pick cell in one connected area")
    return GridAt(cs, drivable, pick, labels == area_label)


def narrow_aisle(g: GridAt, tasks: Tasks) -> str | None:
    """Why the grid is narrower than two drivable cells at some annotated aisle, or None: every pick cell
    must lie on, or one move off, a 2 x 2 block of operating-area cells (a one-cell corridor has none; one
    move off: a slot may snap into a one-cell pocket beside its aisle, where a SLAM map's rack has a gap)."""
    a = g.area
    block = a[:-1, :-1] & a[1:, :-1] & a[:-1, 1:] & a[1:, 1:]           # (H-1, W-1) top-left of a 2 x 2 block
    wide = np.zeros_like(a)
    for dr in (0, 1):
        for dc in (0, 1):
            wide[dr:dr + block.shape[0], dc:dc + block.shape[1]] |= block
    near = ndimage.binary_dilation(wide, structure=np.ones((3, 3), bool))
    narrow = np.flatnonzero(~near.ravel()[g.pick])
    if not len(narrow):
        return None
    i = int(narrow[0])
    return f"aisle {tasks.aisles[i]} is one drivable cell wide at task {tasks.ids[i]}"


def choose_cell_size(occ: OccupancyMap, tasks: Tasks, tasks_path: Path, settings: Settings, masks=None
                     ) -> tuple[GridAt, str]:
    """`cell_size: auto`: the largest multiple of the map resolution, from AUTO_CELL_MAX down, whose grid keeps
    every slot on its own cell, every aisle two drivable cells wide, and passes ingest's other checks;
    returns that grid and the reason (what refused the next larger size)."""
    res = occ.meta.resolution
    masks = masks if masks is not None else inflate(occ, settings.vehicle_radius)
    refused = None
    for k in range(max(1, int(math.floor(AUTO_CELL_MAX / res + 1e-9))), 0, -1):
        cs = round(k * res, 6)
        try:
            g = grid_at(occ, tasks, tasks_path, cs, settings, masks)
            why = narrow_aisle(g, tasks)
        except LayoutError as exc:
            why = str(exc).removeprefix(f"{tasks_path}: ")
        if why is None:
            reason = (f"the largest multiple of the map's {res:g} m pixels up to {AUTO_CELL_MAX:g} m with every slot "
                      f"on its own cell and every aisle at least two drivable cells wide"
                      + (f"; {refused[0]:g} m: {refused[1]}" if refused else ""))
            return g, reason
        refused = (cs, why)
    raise LayoutError(f"{tasks_path}: cell_size auto: no cell size from {AUTO_CELL_MAX:g} m down to the map's "
                      f"{res:g} m pixels keeps every slot on its own cell and every aisle two cells wide (at "
                      f"{refused[0]:g} m: {refused[1]}); expected slots and aisles the map can resolve")


def build_layout(layout_dir: Path, settings: Settings, progress: bool = False) -> tuple[Layout, list[Path]]:
    """Read and check a layout folder; returns the Layout and the input files it read (`progress`: a bar
    with an ETA over the distance table's rows). With `cell_size: auto`, Layout.cell_choice says why."""
    yaml_path = layout_dir / "map.yaml"
    occ = load_map(yaml_path, settings.max_image_pixels)
    tasks_path = layout_dir / "tasks.yaml"
    tasks = parse_tasks(tasks_path)
    inputs = [yaml_path, occ.meta.image, tasks_path] + ([layout_dir / "layout.yaml"]
                                                        if (layout_dir / "layout.yaml").exists() else [])
    need = max(s.pending + s.others for s in settings.scenarios)
    if len(tasks.ids) < need:
        raise LayoutError(f"{tasks_path}: {len(tasks.ids)} task slots; expected at least {need}, the distinct "
                          f"slots one state needs (pending + other vehicles' destinations)")

    res, (h_px, w_px) = occ.meta.resolution, occ.shape
    ox, oy = occ.meta.origin[:2]
    lo, hi = np.array([ox, oy]), np.array([ox + w_px * res, oy + h_px * res])
    off = ~np.all((tasks.xy >= lo) & (tasks.xy < hi), axis=1)
    if off.any():
        i = int(np.flatnonzero(off)[0])
        raise LayoutError(f"{tasks_path}: task {tasks.ids[i]} at ({tasks.xy[i, 0]:.2f}, {tasks.xy[i, 1]:.2f}) "
                          f"is off the map; expected x in [{lo[0]:.2f}, {hi[0]:.2f}), y in [{lo[1]:.2f}, {hi[1]:.2f})")

    masks = inflate(occ, settings.vehicle_radius)
    choice = None
    if settings.cell_size == "auto":
        g, reason = choose_cell_size(occ, tasks, tasks_path, settings, masks)
        choice = {"cell_size": g.cell_size, "reason": reason}
    else:
        try:
            g = grid_at(occ, tasks, tasks_path, settings.cell_size, settings, masks)
        except SharedCellError as exc:
            try:
                works = f"cell_size: {choose_cell_size(occ, tasks, tasks_path, settings, masks)[0].cell_size:g} would work"
            except LayoutError:
                works = "no cell size down to the map's pixels would"
            raise LayoutError(f"{str(exc).removesuffix(')')}; {works}, or set cell_size: auto)") from None
    cs = g.cell_size
    h, w = g.drivable.shape
    grid = Layout(name=layout_dir.resolve().name, cell_size=cs, origin=lo.copy(),
                  cells=g.drivable.astype(np.uint8) * DRIVABLE, task_ids=tasks.ids, aisle_names=[],
                  task_aisle=np.zeros(0, int), task_xy=tasks.xy, pick=g.pick, dist=DistTable.empty(h * w),
                  dock_ids=tasks.dock_ids, dock_xy=tasks.dock_xy, map_shape=(h_px, w_px), resolution=res,
                  cell_choice=choice, charger_ids=tasks.charger_ids, charger_xy=tasks.charger_xy)
    grid.cells[g.area] = AREA
    grid.dist = path_table(g.area, cs, g.pick, progress)
    grid.aisle_names = list(dict.fromkeys(tasks.aisles))
    grid.task_aisle = np.array([grid.aisle_names.index(a) for a in tasks.aisles])
    return grid, inputs


def cell_aisles(grid: Layout, regions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """((N,) aisle index of each flat cell, -1 off the aisles and off the operating area; the operating-area cells
    outside the aisles, where vehicles start and wait: every operating-area cell when the aisles cover it all).
    `regions`: segment's (H, W) aisle index or -1."""
    area = (grid.cells == AREA).ravel()
    aisle = np.where(area & (regions.ravel() >= 0), regions.ravel(), -1).astype(np.int64)
    outside = np.flatnonzero(area & (aisle < 0))
    return aisle, outside if len(outside) else grid.area_cells


def grid_codes(grid: Layout) -> np.ndarray:
    """(H, W) uint8 for foxglove.Grid, row 0 at the bottom: 100 blocked, 50 drivable elsewhere, 0 area."""
    codes = np.choose(grid.cells, [100, 50, 0]).astype(np.uint8)
    return np.ascontiguousarray(codes[::-1])


