"""Shared helpers: synthetic layouts written from numpy arrays, the paper layout drawn into tmp_path,
one ingested copy of it per test session, one tiny layout taken through `make layout` per session,
and two runners for the command line: `cli` in this process (every test but one), `run_cli` in a
fresh interpreter (the end-to-end smoke test in test_cli.py). Promotions in this process make no ONNX
exports ahead but in the tests marked `exports_ahead` (EXPORTS_AHEAD below).

Nothing here writes into the repository: every artifact goes under pytest's tmp_path.
"""
from __future__ import annotations

import contextlib
import io
import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
PAPER_LAYOUT = REPO / "layouts" / "paper_two_aisle"
# CI clones the repository with shared/ beside it (.ci/run), as the development checkout has it.
SHARED_MAPS = REPO.parent / "shared" / "maps"

FREE, WALL, UNKNOWN = 254, 0, 205      # map_saver's gray levels


def paper_tasks() -> list[dict]:
    """paper_two_aisle's 64 slots as tasks.yaml lists them (metres in the map frame), from synth's preset."""
    from pipeline import synth
    from pipeline.synth import geometry
    return [{"id": tid, "aisle": aisle, "x": round(x, 3), "y": round(y, 3)}
            for tid, aisle, x, y in geometry.plan(synth.PRESETS["paper_two_aisle"]).slots]


def write_pgm(path: Path, img: np.ndarray, comment: str | None = None) -> Path:
    """A binary P5 PGM of an (H, W) uint8 array, row 0 at the top, optionally with a '#' comment line."""
    img = np.asarray(img, np.uint8)
    h, w = img.shape
    header = "P5\n" + (f"# {comment}\n" if comment else "") + f"{w} {h}\n255\n"
    path.write_bytes(header.encode() + img.tobytes())
    return path


def map_yaml_text(image: str = "map.pgm", resolution: float = 0.05, origin=(0.0, 0.0, 0.0),
                  occupied_thresh: float = 0.65, free_thresh: float = 0.25, mode: str | None = "trinary",
                  negate: int = 0) -> str:
    lines = [f"image: {image}"] + ([f"mode: {mode}"] if mode is not None else []) + [
        f"resolution: {resolution}", f"origin: [{origin[0]}, {origin[1]}, {origin[2]}]",
        f"negate: {negate}", f"occupied_thresh: {occupied_thresh}", f"free_thresh: {free_thresh}"]
    return "\n".join(lines) + "\n"


def tasks_yaml_text(tasks: list[dict], docks: list[dict] | None = None) -> str:
    lines = ["tasks:"] + [f"  - {{id: {t['id']}, aisle: {t['aisle']}, x: {t['x']}, y: {t['y']}}}" for t in tasks]
    if docks:
        lines += ["docks:"] + [f"  - {{id: {d['id']}, x: {d['x']}, y: {d['y']}}}" for d in docks]
    return "\n".join(lines) + "\n"


def write_layout(folder: Path, img: np.ndarray, tasks: list[dict], layout_yaml: str | None = None,
                 **map_keys) -> Path:
    """A layout folder (map.pgm + map.yaml + tasks.yaml [+ layout.yaml]) from an (H, W) gray array."""
    folder.mkdir(parents=True, exist_ok=True)
    write_pgm(folder / "map.pgm", img, comment="written by tests/conftest.py")
    (folder / "map.yaml").write_text(map_yaml_text(**map_keys))
    (folder / "tasks.yaml").write_text(tasks_yaml_text(tasks))
    if layout_yaml is not None:
        (folder / "layout.yaml").write_text(layout_yaml)
    return folder


def draw_paper_layout(folder: Path, training: bool = False) -> Path:
    """layouts/paper_two_aisle, drawn afresh into `folder` as `python -m pipeline synth FOLDER --preset
    paper_two_aisle` draws it (so tests can break it). Without `training`, its layout.yaml leaves out the
    layout's `train:` line, so that a test can add its own (small) training settings: a YAML mapping takes
    a key once."""
    from pipeline import synth
    synth.write(folder, synth.PRESETS["paper_two_aisle"], force=True)
    if not training:
        path = folder / "layout.yaml"
        path.write_text("".join(line for line in path.read_text().splitlines(True) if not line.startswith("train:")))
    return folder


def paper_map_with_pocket() -> np.ndarray:
    """paper_two_aisle's map with a closed room (walls 0.2 m) drawn in its bottom cross-aisle,
    x 7.6..11.8, y 0.4..3.4 m: drivable inside, but not reachable from the rest of the floor."""
    from pipeline import synth
    from pipeline.synth import draw, geometry
    spec = synth.PRESETS["paper_two_aisle"]
    img = draw.draw(spec)
    h, pad = img.shape[0], spec.unknown_border + spec.wall

    def px(metres: float) -> int:
        return geometry.px(metres, spec.resolution)

    def fill(x0, y0, x1, y1, value):
        img[h - px(y1 + pad):h - px(y0 + pad), px(x0 + pad):px(x1 + pad)] = value
    fill(7.6, 0.4, 11.8, 3.4, WALL)
    fill(7.8, 0.6, 11.6, 3.2, FREE)
    return img


def paper_floor(**train):
    """(settings, grid, frame, regions, train settings) of the paper floor (22 x 10 cells, 64 slots), ingested and
    segmented in memory, with a tiny floor-preset network's train settings (`train` overrides them)."""
    from dataclasses import replace

    from pipeline.config import load_settings
    from pipeline.core.grid import build_layout
    from pipeline.core.segmentation import segment
    from pipeline.core.states import frame_of
    s = load_settings(REPO / "layouts" / "paper_two_aisle")
    grid, _ = build_layout(REPO / "layouts" / "paper_two_aisle", s)
    frame = frame_of(grid)
    tiny = dict(preset="floor", channels=8, dilations=[1, 2], distance_aux=0.0, attributes=False)
    return s, grid, frame, segment(grid, s.max_aisle_width).regions, replace(s.train, **{**tiny, **train})


def run_cli(*args, cwd: Path = REPO, timeout: float = 120) -> subprocess.CompletedProcess:
    """`python -m pipeline ARGS...` in a fresh interpreter, as a user runs it (about a second to start:
    only the smoke test pays it; everything else runs `main` in-process through the `cli` fixture)."""
    return subprocess.run([sys.executable, "-m", "pipeline", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=timeout)


def files_under(root: Path) -> dict[str, bytes]:
    """relative path -> bytes of every file under root (a snapshot to compare later)."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(Path(root).rglob("*")) if p.is_file()}


def artifacts_under(out: Path) -> dict[str, bytes]:
    """files_under(out) of a layout's artifacts folder but the layout lock's own files (.lock, and lock.json
    naming the run that holds it: written by every stage that takes the lock), which are no stage's output."""
    from pipeline.artifacts import paths
    return {k: v for k, v in files_under(out).items() if k not in (paths.LOCK, paths.LOCK_HOLDER)}


def grid_dijkstra(area: np.ndarray, cell_size: float, source: int) -> np.ndarray:
    """(H*W,) path metres from flat cell `source` over `area` (H, W bool), written independently of
    pipeline.ingest: 4-moves of one cell, diagonals of sqrt(2) only when both side cells are in the
    area (no corner cutting); inf where unreachable."""
    import heapq
    h, w = area.shape
    dist = np.full(h * w, np.inf)
    dist[source] = 0.0
    heap = [(0.0, source)]
    while heap:
        d, flat = heapq.heappop(heap)
        if d > dist[flat]:
            continue
        r, c = divmod(flat, w)
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                rr, cc = r + dr, c + dc
                if (dr, dc) == (0, 0) or not (0 <= rr < h and 0 <= cc < w) or not area[rr, cc]:
                    continue
                if dr and dc and not (area[r, cc] and area[rr, c]):
                    continue
                nd = d + cell_size * (2 ** 0.5 if dr and dc else 1.0)
                if nd < dist[rr * w + cc]:
                    dist[rr * w + cc] = nd
                    heapq.heappush(heap, (nd, rr * w + cc))
    return dist


@dataclass
class Ran:
    """What one command-line run gave: main's return code and what it printed."""
    returncode: int
    stdout: str
    stderr: str


@pytest.fixture
def cli(capfd, tmp_path, monkeypatch):
    """`python -m pipeline ARGS...` in this process: `pipeline.__main__.main(ARGS)` with its return code
    (argparse's exit status for a usage error) and its stdout and stderr, read at the file descriptors
    as a subprocess's would be. Runs in tmp_path, so a relative default (`--artifacts artifacts`) never
    lands in the repository. An exception other than the ones main turns into 'error: ...' is not caught:
    it fails the test with its traceback, which is what 'no Traceback on stderr' rules out."""
    from pipeline.__main__ import main
    monkeypatch.chdir(tmp_path)

    def run(*args) -> Ran:
        capfd.readouterr()                           # drop what the test printed before
        try:
            code = main([str(a) for a in args])
        except SystemExit as exc:                    # argparse: --help, usage errors
            code = exc.code
        out, err = capfd.readouterr()
        return Ran(code, out, err)
    return run


if os.environ.get("PYTEST_XDIST_WORKER"):
    # `make test` runs one pytest-xdist worker per core: each worker's torch keeps to one thread, whatever
    # train.threads asks for, so that the workers do not spin-wait on each other's cores.
    import torch
    _set_num_threads = torch.set_num_threads
    torch.set_num_threads = lambda n: _set_num_threads(1)
    _set_num_threads(1)


@pytest.fixture(scope="session", autouse=True)
def onnx_cache(tmp_path_factory):
    """The exported networks' cache (artifacts.OnnxCache) in this run's temporary folder, shared by the
    xdist workers and by the processes the tests start; never the user's ~/.cache."""
    base = tmp_path_factory.getbasetemp()
    folder = (base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base) / "onnx-cache"
    before = os.environ.get("FORKLIFT_DISPATCH_CACHE")
    os.environ["FORKLIFT_DISPATCH_CACHE"] = str(folder)
    yield folder / "onnx"
    if before is None:
        os.environ.pop("FORKLIFT_DISPATCH_CACHE", None)
    else:
        os.environ["FORKLIFT_DISPATCH_CACHE"] = before


@pytest.fixture(autouse=True)
def no_leaks_between_tests():
    """In-process runs share the interpreter: each test leaves the working directory and torch's thread
    count (train sets it from train.threads) as it found them."""
    cwd = os.getcwd()
    threads = sys.modules["torch"].get_num_threads() if "torch" in sys.modules else None
    yield
    os.chdir(cwd)
    if threads is not None:
        sys.modules["torch"].set_num_threads(threads)


@pytest.fixture(scope="session")
def paper(tmp_path_factory):
    """(layout_dir, artifacts_root) of paper_two_aisle drawn by its script, ingested and segmented once."""
    from pipeline.stages import ingest, segment
    root = tmp_path_factory.mktemp("paper")
    layout = draw_paper_layout(root / "paper_two_aisle")
    artifacts = root / "artifacts"
    ingest.run(layout, artifacts)
    segment.run(layout, artifacts)
    return layout, artifacts


@pytest.fixture(scope="session")
def paper_plan(paper):
    """paper_two_aisle as the simulator sees it (sim.run.load_plan over the `paper` fixture's artifacts)."""
    from pipeline.config import load_settings
    from pipeline.sim.run import load_plan
    layout, artifacts = paper
    return load_plan(artifacts / layout.name, load_settings(layout), "tasks.yaml")


@pytest.fixture(scope="session")
def paper_grid(paper):
    from pipeline.artifacts import load_layout
    layout, artifacts = paper
    return load_layout(artifacts / layout.name / "layout.npz")


def skip_without_shared() -> None:
    if not SHARED_MAPS.is_dir():
        pytest.skip(f"{SHARED_MAPS} not found: CI clones the repository with ../shared beside it "
                    f"(the public test maps); nothing to check them against here")


def pytest_collection_modifyitems(config, items):
    """A test that takes `shared_maps` carries the `needs_shared` marker (so `-m "not needs_shared"` works);
    on an xdist worker of `--dist loadgroup`, a test's xdist_group is put in its node id (group_by_node_id)."""
    for item in items:
        if "shared_maps" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.needs_shared)
    if getattr(config.option, "loadgroup", False):
        group_by_node_id(items)


def group_by_node_id(items) -> None:
    """The `@group` suffix of the node id, by which `--dist loadgroup` sends a group's tests to one worker.
    pytest-xdist 3.8.0 writes it into `item._nodeid`, which pytest 9.2 no longer reads (its node ids are
    structured, `item._id`): without this, every xdist_group mark is silently ignored and a group's
    expensive module fixture (test_cluster's Ray cluster) is built on both workers
    (pytest-dev/pytest-xdist#1386; this is the change its open pull request #1388 makes)."""
    for item in items:
        names = sorted({str(m.args[0] if m.args else m.kwargs.get("name", "default"))
                        for m in item.iter_markers("xdist_group")})
        suffix = "@" + "_".join(names)
        node_id = getattr(item, "_id", None)
        if names and node_id is not None and hasattr(node_id, "parse") and not item.nodeid.endswith(suffix):
            item._id = node_id.parse(item.nodeid + suffix)


# The tiers are honest by construction: a test not marked slow may not build an optimiser, in its body or in
# any fixture it sets up (a session fixture that trains is built inside the first test that asks for it).
# So `make test-fast` never trains a network, and a test that starts to gets told to carry the marker.
TRAINING = {"allowed": True, "test": ""}


def _guarded(init):
    def __init__(self, *args, **kw):
        if not TRAINING["allowed"]:
            raise RuntimeError(f"{TRAINING['test']} builds a torch optimiser (it trains a network) but is not marked "
                               f"slow: mark it @pytest.mark.slow, so that `make test-fast` stays free of training")
        init(self, *args, **kw)
    return __init__


def pytest_configure(config):
    import torch

    from pipeline.artifacts import policy
    torch.optim.Optimizer.__init__ = _guarded(torch.optim.Optimizer.__init__)
    torch.onnx.export = _one_registry(torch.onnx.export)
    policy.export_ahead = _when_marked(policy.export_ahead)


# ---------------------------------------------------------------- promotions without the exports made ahead

# gate and retrain promote through artifacts.policy.promote_exported, which first puts the promoted networks'
# ONNX Runtime copies (the one-state and the batch graph: 3 to 12 s of CPU each for the tests' tiny networks,
# the most of a tiny layout's promotion) into the export cache, so that a service swapping the model in finds
# them there. Only the tests marked `exports_ahead` read them; every other test's promotions in this process
# leave them out, and a test that decides with the promoted model exports what it runs, as a service does with a
# model promoted without them (the promotion, its card and its files are the same either way).
EXPORTS_AHEAD = {"on": True}


def _when_marked(export_ahead):
    import functools

    @functools.wraps(export_ahead)
    def export_ahead_when_marked(*args, **kw):
        if EXPORTS_AHEAD["on"]:
            return export_ahead(*args, **kw)
    return export_ahead_when_marked


# ---------------------------------------------------------------- one ONNX registry per test process

def _one_registry(export):
    """torch.onnx.export, building the exporter's table of ONNX functions once per process instead of at every
    export. torch 2.13 builds it anew each time (ONNXRegistry.from_torchlib reads the source of ~500 onnxscript
    functions: about a third of a small network's export, seconds a promotion), and the tests export dozens of
    networks in each worker. The table depends on the opset alone and an export only reads it, so the exported
    bytes are the same; the product's exports are left as they are. Installed at the first export, so that a
    run that exports nothing never imports the exporter; where torch's internals differ, exports run as they are."""
    import functools

    @functools.wraps(export)
    def export_with_one_registry(*args, **kw):
        if kw.get("custom_translation_table") is not None:   # registered into the registry: one of its own
            return _unshared(export, *args, **kw)
        _share_the_registry()
        return export(*args, **kw)
    return export_with_one_registry


_REGISTRY = {"built": None, "tables": {}}


def _share_the_registry() -> None:
    if _REGISTRY["built"] is not None:
        return
    try:
        from torch.onnx._internal.exporter import _registration
        built = _registration.ONNXRegistry.from_torchlib.__func__
    except (ImportError, AttributeError):
        _REGISTRY["built"] = False
        return
    tables = _REGISTRY["tables"]

    def from_torchlib(cls, *args, **kw):
        key = (cls, args, tuple(sorted(kw.items())))
        if key not in tables:
            tables[key] = built(cls, *args, **kw)
        return tables[key]
    _REGISTRY["built"] = built
    _registration.ONNXRegistry.from_torchlib = classmethod(from_torchlib)


def _unshared(export, *args, **kw):
    """An export that registers its own functions: on a registry of its own, as torch builds it."""
    if not callable(_REGISTRY["built"]):                     # not shared (yet, or where torch differs)
        return export(*args, **kw)
    from torch.onnx._internal.exporter import _registration
    shared = _registration.ONNXRegistry.from_torchlib
    _registration.ONNXRegistry.from_torchlib = classmethod(_REGISTRY["built"])
    try:
        return export(*args, **kw)
    finally:
        _registration.ONNXRegistry.from_torchlib = shared


def pytest_runtest_setup(item):
    TRAINING.update(allowed=item.get_closest_marker("slow") is not None, test=item.nodeid)
    EXPORTS_AHEAD["on"] = item.get_closest_marker("exports_ahead") is not None
    if item.get_closest_marker("needs_shared"):
        skip_without_shared()


def pytest_runtest_teardown(item):
    TRAINING.update(allowed=True, test="")
    EXPORTS_AHEAD["on"] = True


@pytest.fixture
def shared_maps() -> Path:
    """../shared/maps, the real maps some tests read; the test is skipped, with the reason, without it."""
    skip_without_shared()
    return SHARED_MAPS


# ---------------------------------------------------------------- one tiny layout through `make layout`

# Small enough to train in seconds (about 5 s of CPU), trained enough to pass the one bar that cannot
# be set low: TISA below STD's (about 0.85 accuracy, TISA 1.9 against STD's 2.4; chance is worse than STD).
TINY_LAYOUT_YAML = """\
scenarios:
  - {name: s1, vehicles: 4, pending: 3, train: 1600, test: 100}
train: {epochs: 2, channels: 8, dilations: [1, 2], holdout: 100, batch_size: 32, lr: 0.01, threads: 1}
gate: {default_min_accuracy: 0.0, min_accuracy: {}, tisa_margin: 5.0, eval_states: 200}
"""


@pytest.fixture(scope="session")
def onboarded(tmp_path_factory):
    """A repository-like root with layouts/tiny (paper_two_aisle's map and tasks, tiny scenarios and
    training) taken through onboard.run once per test run: (root, what that first run printed, its return
    code). The card names the layout relative to the root, as `make layout` in a checkout does, so a
    copy of the root (`onboarded_copy`) is a self-contained repository that tests may change; the root
    itself is shared by every xdist worker (the first to ask trains it, under a lock), and no test writes it."""
    import json

    from filelock import FileLock

    from pipeline import onboard
    shared = tmp_path_factory.getbasetemp()
    shared = shared.parent if os.environ.get("PYTEST_XDIST_WORKER") else shared
    root, result = shared / "onboarded", shared / "onboarded.json"
    with FileLock(str(shared / "onboarded.lock")):
        if not result.is_file():
            shutil.rmtree(root, ignore_errors=True)             # a run that died half-way
            layout = draw_paper_layout(root / "layouts" / "tiny")
            (layout / "layout.yaml").write_text((layout / "layout.yaml").read_text() + TINY_LAYOUT_YAML)
            printed = io.StringIO()
            with pytest.MonkeyPatch.context() as mp, contextlib.redirect_stdout(printed):
                mp.chdir(root)
                code = onboard.run(Path("layouts/tiny"), Path("artifacts"))
            result.write_text(json.dumps({"printed": printed.getvalue(), "code": code}))
        ran = json.loads(result.read_text())
    return root, ran["printed"], ran["code"]


@pytest.fixture
def onboarded_copy(onboarded, tmp_path) -> Path:
    """A private copy of the onboarded root (layouts/tiny, artifacts/tiny) for a test to change."""
    root, _, _ = onboarded
    return Path(shutil.copytree(root, tmp_path / "repo", symlinks=True))
