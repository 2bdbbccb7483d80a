"""Hostile input (issue 13): generated map.yaml, images, tasks.yaml, layout.yaml, dispatch JSONL and HTTP
bodies, valid and broken. The only outcomes allowed: success, or a clean refusal. For a file that is a
LayoutError on one line naming the file (through main(): exit 2, one `error: ` line on stderr, no
traceback, nothing half-written); for HTTP a 4xx whose JSON body names a field, the service still
answering a good request afterwards. A write that fails (read-only folder, full disk) is refused the same way.

The number of generated cases per input format is printed at the end of the module's run.
"""
from __future__ import annotations

import errno
import itertools
import json
import math
import os
import shutil
import stat
import zipfile
from collections import Counter
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from conftest import PAPER_LAYOUT, REPO, artifacts_under
from pipeline.config import LayoutError, Settings, load_settings
from pipeline.core.grid import Tasks, build_layout, parse_tasks
from pipeline.core.mapio import MapMeta, decode_image, parse_map_yaml
from pipeline.core.policy import Requests
from pipeline.serve.dispatch import parse_requests

CASES: Counter = Counter()          # input format -> hostile cases generated in this module's run
FORMATS = ("map.yaml", "image", "tasks.yaml", "layout.yaml", "dispatch.jsonl", "http", "ingest (main)")
SETTINGS = dict(deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow,
                                       HealthCheck.data_too_large, HealthCheck.filter_too_much])
FRESH = itertools.count()           # a new folder per generated case (tmp_path is shared by a test's examples)


@pytest.fixture(scope="module", autouse=True)
def case_counts(request):
    """Print the hostile cases generated per input format once the module's tests are done."""
    yield CASES
    summary = "hostile cases: " + ", ".join(f"{name} {CASES[name]}" for name in FORMATS)
    capture = request.config.pluginmanager.getplugin("capturemanager")
    with capture.global_and_fixture_disabled():     # what capsys.disabled() does, for a module-scoped fixture
        print("\n" + summary)


def fresh(tmp_path: Path) -> Path:
    folder = tmp_path / f"case{next(FRESH)}"
    folder.mkdir()
    return folder


def assert_clean(exc: LayoutError, path: Path) -> None:
    """A refusal is one line that names the file."""
    message = str(exc)
    assert "\n" not in message and "\r" not in message, message
    assert str(path) in message, message


def read_or_refused(tmp_path: Path, fmt: str, name: str, data: bytes, read):
    """data written as a fresh file `name`, then read(path): what it read, or None when it refused
    cleanly (one line naming the file). Counts the case under fmt."""
    CASES[fmt] += 1
    path = fresh(tmp_path) / name
    path.write_bytes(data)
    try:
        return read(path)
    except LayoutError as exc:
        assert_clean(exc, path)
        return None


# ---------------------------------------------------------------- value strategies

HUGE = 10 ** 400                    # an integer no float holds: float(HUGE) raises OverflowError

scalars = st.one_of(
    st.none(), st.booleans(), st.integers(), st.sampled_from([0, -1, HUGE, -HUGE, 2 ** 63]),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=12),
    st.sampled_from(["", "0.05", "nan", "fine", "map.pgm", "../map.pgm", "a" * 300, "x\x00y"]))
hostile_values = st.recursive(scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(st.one_of(st.text(max_size=6), st.integers()), inner, max_size=4)),
    max_leaves=8)
yaml_keys = st.one_of(st.text(max_size=8), st.integers(), st.booleans(), st.none())
random_yaml_trees = st.recursive(scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(yaml_keys, inner, max_size=4)), max_leaves=10)


def dump(tree) -> str:
    return yaml.safe_dump(tree, allow_unicode=True, sort_keys=False)


def file_texts(trees) -> st.SearchStrategy[bytes]:
    """A file's bytes: a dumped tree (mostly), or random text, or random bytes (often not UTF-8)."""
    return st.one_of(trees.map(lambda t: dump(t).encode()).filter(lambda b: True),
                     st.text(max_size=80).map(str.encode), st.binary(max_size=80))


# ---------------------------------------------------------------- map.yaml

MAP_DOC = {"image": "map.pgm", "mode": "trinary", "resolution": 0.05, "origin": [-1.2, -1.2, 0.0],
           "negate": 0, "occupied_thresh": 0.65, "free_thresh": 0.25}


@st.composite
def map_docs(draw):
    """map.yaml's valid document with each key kept, dropped or given a hostile value, plus unknown keys."""
    doc = {}
    for key, good in MAP_DOC.items():
        choice = draw(st.sampled_from(["keep", "keep", "drop", "hostile"]))
        if choice == "keep":
            doc[key] = good
        elif choice == "hostile":
            doc[key] = draw(st.one_of(hostile_values, st.lists(scalars, min_size=3, max_size=3)))
    doc.update(draw(st.dictionaries(st.text(max_size=6), scalars, max_size=2)))
    return doc


map_yaml_files = st.one_of(map_docs().map(lambda d: dump(d).encode()), file_texts(random_yaml_trees))


@settings(max_examples=150, **SETTINGS)
@given(data=map_yaml_files)
@example(data=b"image: map.pgm\nresolution: 1" + b"0" * 400 + b"\norigin: [0, 0, 0]\n"
              b"occupied_thresh: 0.65\nfree_thresh: 0.25\n")
@example(data=b"image: map.pgm\nresolution: 0.05\norigin: [1" + b"0" * 400 + b", 0, 0]\n"
              b"occupied_thresh: 0.65\nfree_thresh: 0.25\n")
@example(data=b"image: map.pgm\nresolution: 0.05\norigin: [.nan, 0, 0]\noccupied_thresh: 0.65\nfree_thresh: 0.25\n")
def test_map_yaml_is_read_or_refused(tmp_path, data):
    meta = read_or_refused(tmp_path, "map.yaml", "map.yaml", data, parse_map_yaml)
    if meta is None:
        return
    assert isinstance(meta, MapMeta)
    assert meta.resolution > 0 and 0 <= meta.free_thresh <= meta.occupied_thresh <= 1
    assert all(math.isfinite(v) for v in meta.origin), meta.origin
    assert meta.mode in ("trinary", "scale", "raw")


# ---------------------------------------------------------------- images

def png_bytes(img: np.ndarray) -> bytes:
    return cv2.imencode(".png", img)[1].tobytes()


tiny_gray = st.tuples(st.integers(1, 6), st.integers(1, 6), st.integers(0, 2 ** 32 - 1)).map(
    lambda t: np.random.default_rng(t[2]).integers(0, 256, (t[0], t[1]), dtype=np.uint8))


@st.composite
def pnm_headers(draw):
    """A PNM header with claimed sizes from empty to huge, then some (often too few) pixel bytes."""
    magic = draw(st.sampled_from([b"P5", b"P6", b"P2", b"P3"]))
    w, h = draw(st.integers(0, 2 ** 20)), draw(st.integers(0, 2 ** 20))
    maxval = draw(st.sampled_from([0, 1, 255, 256, 65535, 65536]))
    comment = draw(st.sampled_from([b"", b"# hostile\n"]))
    header = magic + b"\n" + comment + b"%d %d\n%d\n" % (w, h, maxval)
    return header[:draw(st.integers(0, len(header)))] if draw(st.booleans()) else header + draw(st.binary(max_size=64))


@st.composite
def damaged_pngs(draw):
    """A valid tiny PNG: intact, cut short, with bytes flipped, or with its IHDR claiming another size."""
    data = bytearray(png_bytes(draw(tiny_gray)))
    how = draw(st.sampled_from(["intact", "cut", "flip", "claim"]))
    if how == "cut":
        return bytes(data[:draw(st.integers(0, len(data) - 1))])
    if how == "flip":
        for _ in range(draw(st.integers(1, 4))):
            i = draw(st.integers(0, len(data) - 1))
            data[i] ^= draw(st.integers(1, 255))
    if how == "claim":
        data[16:24] = draw(st.sampled_from([0, 1, 7, 2 ** 16, 2 ** 31 - 1])).to_bytes(4, "big") + \
            draw(st.sampled_from([0, 1, 5, 2 ** 16, 2 ** 31 - 1])).to_bytes(4, "big")
    return bytes(data)


def pgm_of(img: np.ndarray, cut: int | None) -> bytes:
    h, w = img.shape
    data = b"P5\n%d %d\n255\n" % (w, h) + img.tobytes()
    return data if cut is None else data[:cut]


images = st.one_of(
    st.binary(max_size=100), pnm_headers(), damaged_pngs(),
    st.tuples(tiny_gray, st.none() | st.integers(0, 60)).map(lambda t: pgm_of(*t)),
    st.binary(max_size=60).map(lambda b: b"\x89PNG\r\n\x1a\n" + b))


@settings(max_examples=150, **SETTINGS)
@given(data=images)
@example(data=b"")
@example(data=b"P5\n4000000 4000000\n255\n")
def test_image_is_decoded_or_refused(tmp_path, data):
    img = read_or_refused(tmp_path, "image", "map.pgm", data, lambda p: decode_image(p, max_pixels=1_000_000))
    if img is None:
        return
    assert img.dtype == np.uint8 and img.ndim in (2, 3) and img.size > 0
    assert img.shape[0] * img.shape[1] <= 1_000_000


# ---------------------------------------------------------------- tasks.yaml

coordinates = st.one_of(st.floats(-50, 50), st.integers(-50, 50), hostile_values)


@st.composite
def task_docs(draw):
    """tasks.yaml-like documents: ids from a small pool (duplicates happen), missing or odd keys,
    non-numeric coordinates, optional docks, sometimes an unknown top-level key."""
    def entry(aisle: bool):
        t = {}
        if draw(st.integers(0, 9)):
            t["id"] = draw(st.one_of(st.sampled_from(["T1", "T2", "T3", "T4", 1, 2]), scalars))
        if aisle and draw(st.integers(0, 9)):
            t["aisle"] = draw(st.one_of(st.sampled_from(["A1", "A2"]), scalars))
        for key in ("x", "y"):
            if draw(st.integers(0, 9)):
                t[key] = draw(coordinates)
        if not draw(st.integers(0, 9)):
            t[draw(st.one_of(st.text(max_size=5), st.integers()))] = draw(scalars)
        return t
    doc = {"tasks": draw(st.one_of(st.lists(st.builds(lambda: None).map(lambda _: entry(True)), max_size=6),
                                   hostile_values))}
    if draw(st.booleans()):
        doc["docks"] = draw(st.one_of(st.lists(st.builds(lambda: None).map(lambda _: entry(False)), max_size=2),
                                      hostile_values))
    if not draw(st.integers(0, 5)):
        doc[draw(yaml_keys)] = draw(scalars)
    return doc


tasks_files = st.one_of(task_docs().map(lambda d: dump(d).encode()), file_texts(random_yaml_trees))


@settings(max_examples=150, **SETTINGS)
@given(data=tasks_files)
@example(data=b"tasks: [{id: T1, aisle: A1, x: 1, y: 2}]\n1: one\nzz: two\n")
@example(data=b"tasks: [{id: T1, aisle: A1, x: 1, y: 2, 3: c, w: d}]\n")
@example(data=b"tasks: [{id: T1, aisle: A1, x: 1" + b"0" * 400 + b", y: 2}]\n")
def test_tasks_yaml_is_read_or_refused(tmp_path, data):
    tasks = read_or_refused(tmp_path, "tasks.yaml", "tasks.yaml", data, parse_tasks)
    if tasks is None:
        return
    assert isinstance(tasks, Tasks)
    assert len(set(tasks.ids)) == len(tasks.ids) > 0 and len(tasks.aisles) == len(tasks.ids)
    assert tasks.xy.shape == (len(tasks.ids), 2) and np.isfinite(tasks.xy).all()


# ---------------------------------------------------------------- layout.yaml

SETTING_PATHS = [("cell_size",), ("vehicle_radius",), ("reach",), ("max_image_pixels",), ("seed",),
                 ("scenarios",), ("scenarios", 0), ("scenarios", 0, "pending"), ("scenarios", 0, "name"),
                 ("train",), ("train", "stride"), ("train", "dilations"), ("train", "preset"),
                 ("gate", "min_accuracy"), ("gate", "min_accuracy", "s1"), ("simulate", "traffic_rule"),
                 ("simulate", "sweep_rates"), ("cellsize",), ("train", "epoch")]
GOOD_SETTINGS = {"cell_size": 1.2, "reach": 1.3, "scenarios": [{"name": "s1", "vehicles": 4, "pending": 3}],
                 "train": {"epochs": 2}, "gate": {"min_accuracy": {"s1": 0.9}}, "simulate": {}}


def set_at(tree, path: tuple, value) -> None:
    """tree[path[0]][path[1]]... = value, as far as the tree (maybe already made hostile) allows."""
    node = tree
    for depth, part in enumerate(path, 1):
        fits = isinstance(node, dict) or (isinstance(node, list) and isinstance(part, int) and part < len(node))
        if not fits:
            return
        if depth == len(path):
            node[part] = value
        else:
            node = node.setdefault(part, {}) if isinstance(node, dict) else node[part]


@st.composite
def settings_docs(draw):
    """A valid layout.yaml tree with one to three keys (known, nested or unknown) set to hostile values."""
    tree = json.loads(json.dumps(GOOD_SETTINGS))
    for path in draw(st.lists(st.sampled_from(SETTING_PATHS), min_size=1, max_size=3)):
        set_at(tree, path, draw(hostile_values))
    return tree


layout_files = st.one_of(settings_docs().map(lambda d: dump(d).encode()), file_texts(random_yaml_trees))


@settings(max_examples=150, **SETTINGS)
@given(data=layout_files)
@example(data=b"\xff\xfe cell_size: 1\n")
def test_layout_yaml_is_read_or_refused(tmp_path, data):
    loaded = read_or_refused(tmp_path, "layout.yaml", "layout.yaml", data, lambda p: load_settings(p.parent))
    if loaded is not None:
        # accepted: every value the file sets is the value the settings hold, and the rest are the defaults
        doc = yaml.safe_load(data) or {}
        held, defaults = plain(loaded.to_dict()), plain(Settings().to_dict())
        for path, value in leaves(doc):
            assert at(held, path) == plain(value), (path, value, at(held, path))
        assert {k: v for k, v in held.items() if k not in doc} == {k: v for k, v in defaults.items() if k not in doc}


def plain(tree):
    """JSON's view of a tree (tuples as lists), to compare a file's values with the settings'."""
    return json.loads(json.dumps(tree, default=str))


def leaves(tree, path=()):
    """(path, value) of every scalar or list a mapping sets, nested mappings followed, and the mappings of a
    list of them (the scenarios: each sets some keys, the rest are defaults)."""
    if isinstance(tree, dict) and (not path or tree):
        for k, v in tree.items():
            yield from leaves(v, path + (k,))
    elif isinstance(tree, list) and tree and all(isinstance(x, dict) for x in tree):
        yield path + ("len",), len(tree)
        for i, x in enumerate(tree):
            yield from leaves(x, path + (i,))
    else:
        yield path, tree


def at(tree, path):
    for part in path:
        tree = len(tree) if part == "len" and isinstance(tree, list) else tree[part]
    return tree


# ---------------------------------------------------------------- dispatch JSONL

GOOD_STATE = {"vehicle": {"x": 3.0, "y": 10.0}, "pending": ["T001", "T040", "T060"], "destinations": ["T002"]}
json_values = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(), st.floats(allow_nan=True), st.text(max_size=8)),
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=8), inner, max_size=4)),
    max_leaves=8)


@st.composite
def near_states(draw):
    """The good state with one or two fields dropped or made hostile (unknown ids, repeats, far positions)."""
    state = json.loads(json.dumps(GOOD_STATE))
    for _ in range(draw(st.integers(1, 2))):
        where = draw(st.sampled_from(["vehicle", "x", "y", "pending", "destinations", "extra"]))
        value = draw(st.one_of(json_values, st.sampled_from(
            [[], ["T001", "T001"], ["T999"], [1], 1e300, -1e300, HUGE, "3.0", 1000.0, float("nan")])))
        if where in ("x", "y"):
            set_at(state, ("vehicle", where), value)
        elif draw(st.integers(0, 4)):
            state[where] = value
        else:
            state.pop(where, None)
    return state


def json_line(value) -> str:
    return json.dumps(value)            # NaN and Infinity as Python writes them (json.loads reads them back)


state_lines = st.one_of(near_states().map(json_line), json_values.map(json_line), st.just(json_line(GOOD_STATE)),
                        st.text(max_size=20).filter(lambda s: "\n" not in s and "\r" not in s))
jsonl_files = st.one_of(st.lists(state_lines, max_size=5).map(lambda ls: "\n".join(ls).encode()),
                        st.binary(max_size=40))


@pytest.fixture(scope="module")
def grid():
    """paper_two_aisle's planning grid, built in memory from the committed layout folder."""
    return build_layout(PAPER_LAYOUT, load_settings(PAPER_LAYOUT))[0], load_settings(PAPER_LAYOUT).reach


@settings(max_examples=200, **SETTINGS)
@given(data=jsonl_files)
@example(data=b'{"vehicle": {"x": 1' + b"0" * 400 + b', "y": 10.0}, "pending": ["T001"]}\n')
@example(data=b'{"vehicle": {"x": NaN, "y": 10.0}, "pending": ["T001"]}\n')
@example(data=b"\xff\xfe\n")
@example(data=b"[" * 3000)                     # json.loads: RecursionError
def test_dispatch_lines_are_read_or_refused(tmp_path, grid, data):
    layout, reach = grid
    req = read_or_refused(tmp_path, "dispatch.jsonl", "states.jsonl", data,
                          lambda p: parse_requests(p, layout, reach))
    if req is None:
        return
    assert isinstance(req, Requests) and (req.vehicle >= 0).all()


# ---------------------------------------------------------------- HTTP: POST /v1/dispatch

@pytest.fixture(scope="module")
def client(tmp_path_factory):
    """The service on a fresh copy of paper_two_aisle and its committed promoted model."""
    from fastapi.testclient import TestClient

    from pipeline.serve.app import create_app
    root = tmp_path_factory.mktemp("hostile_serve")
    layout = Path(shutil.copytree(PAPER_LAYOUT, root / "layouts" / PAPER_LAYOUT.name))
    shutil.copytree(REPO / "artifacts" / PAPER_LAYOUT.name / "promoted", root / "artifacts" / layout.name / "promoted")
    with TestClient(create_app(layout, root / "artifacts", log_dir=root / "logs"),
                    raise_server_exceptions=False) as c:
        yield c


http_bodies = st.one_of(
    near_states().map(json_line), json_values.map(json_line),
    st.lists(st.one_of(near_states(), json_values), max_size=4).map(json_line),
    st.text(max_size=30), st.binary(max_size=30))


@settings(max_examples=120, **SETTINGS)
@given(body=http_bodies)
@example(body=json_line([GOOD_STATE, {**GOOD_STATE, "pending": "T001"}]))
@example(body='{"vehicle": {"x": 1' + "0" * 400 + ', "y": 10.0}, "pending": ["T001"]}')
@example(body="[" * 3000)                      # FastAPI: 400 "error parsing the body"
def test_http_body_is_answered_or_refused(client, body):
    CASES["http"] += 1
    data = body if isinstance(body, bytes) else body.encode()
    r = client.post("/v1/dispatch", content=data, headers={"content-type": "application/json"})
    assert r.status_code in (200, 400, 422), (r.status_code, r.text)
    answer = r.json()
    if r.status_code != 200:
        assert answer["detail"] and all(d["field"].startswith("body") and d["message"] for d in answer["detail"]), answer
    else:
        assert "task" in answer or all("task" in a for a in answer), answer
    good = client.post("/v1/dispatch", json=GOOD_STATE)
    assert good.status_code == 200 and good.json()["task"] in GOOD_STATE["pending"]


GOOD_ASSIGN = {"vehicles": [{"id": "F1", "x": 3.0, "y": 10.0}, {"id": "F2", "x": 9.0, "y": 20.0, "task": "T040"}],
               "pending": ["T001", "T060"], "destinations": ["T002"]}


@st.composite
def near_assignments(draw):
    """The good fleet request with one or two fields dropped or made hostile, at the top or in a vehicle."""
    body = json.loads(json.dumps(GOOD_ASSIGN))
    for _ in range(draw(st.integers(1, 2))):
        value = draw(st.one_of(json_values, st.sampled_from(
            [[], ["T001", "T001"], ["T999"], [1], 1e300, HUGE, "3.0", 1000.0, float("nan"), -1.0, {"id": "T001"},
             True, {"T001": 3.0}, {"T001": -1.0}, {"T999": 1.0}, {"T001": 1e308}])))
        where = draw(st.sampled_from(["vehicles", "pending", "destinations", "extra", "park", "demand", "id", "x",
                                      "task", "held_s", "battery"]))
        vehicles = body.get("vehicles")
        inside = isinstance(vehicles, list) and len(vehicles) == 2 and all(isinstance(v, dict) for v in vehicles)
        top = where in ("vehicles", "pending", "destinations", "extra", "park", "demand") or not inside
        target = body if top else vehicles[draw(st.integers(0, 1))]
        if draw(st.integers(0, 4)):
            target[where] = value
        else:
            target.pop(where, None)
    return body


@settings(max_examples=80, **SETTINGS)
@given(body=st.one_of(near_assignments().map(json_line), json_values.map(json_line), st.text(max_size=30)))
@example(body=json_line({**GOOD_ASSIGN, "pending": 5, "vehicles": 3}))
def test_http_fleet_request_is_answered_or_refused(client, body):
    """POST /v1/assign: every body is answered (one assignment per vehicle) or refused naming a body field."""
    CASES["http"] += 1
    r = client.post("/v1/assign", content=body.encode("utf-8", "surrogatepass"),
                    headers={"content-type": "application/json"})
    assert r.status_code in (200, 400, 422), (r.status_code, r.text)
    answer = r.json()
    if r.status_code != 200:
        assert answer["detail"] and all(d["field"].startswith("body") and d["message"] for d in answer["detail"]), answer
    else:
        assert len(answer["assignments"]) == len(json.loads(body).get("vehicles", ())), (body, answer)
    assert client.post("/v1/assign", json=GOOD_ASSIGN).status_code == 200


# ---------------------------------------------------------------- through main(): ingest a broken layout

def assert_cli_refused_or_done(result, artifacts: Path, name: str) -> None:
    """Exit 0, or exit 2 with exactly one `error: ` line and no traceback; no *.tmp left; a refused run
    writes nothing but its log."""
    assert "Traceback" not in result.stderr
    assert not [p for p in artifacts.rglob("*") if ".tmp" in p.name], sorted(artifacts.rglob("*"))
    if result.returncode == 0:
        assert (artifacts / name / "layout.npz").is_file()
        return
    assert result.returncode == 2, (result.returncode, result.stderr)
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    produced = artifacts_under(artifacts / name) if (artifacts / name).exists() else {}
    assert all(k.startswith("logs/") for k in produced), sorted(produced)


broken_layout = st.one_of(
    st.tuples(st.just("map.yaml"), map_yaml_files), st.tuples(st.just("map.pgm"), images),
    st.tuples(st.just("tasks.yaml"), tasks_files), st.tuples(st.just("layout.yaml"), layout_files))


@settings(max_examples=25, **SETTINGS)
@given(case=broken_layout)
@example(case=("map.yaml", (PAPER_LAYOUT / "map.yaml").read_bytes().replace(b"[-1.2, -1.2, 0.0]", b"[.inf, 0, 0]")))
@example(case=("tasks.yaml", b"tasks: [{id: T1, aisle: A1, x: 1, y: 2}]\n1: one\nzz: two\n"))
@example(case=("map.pgm", b"P1"))                # OpenCV logged its own error line on stderr
@example(case=("map.pgm", b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\x00\x00\x00\x01\x01" + b"\x00" * 20 + b"IDATIEND"))
                                                  # libpng printed "libpng error: IHDR: CRC error" on stderr
def test_ingest_of_a_broken_layout_is_done_or_refused(tmp_path, cli, case):
    """One generated file replaces its good copy in paper_two_aisle, then `ingest` runs through main()."""
    CASES["ingest (main)"] += 1
    name, data = case
    root = fresh(tmp_path)
    layout = Path(shutil.copytree(PAPER_LAYOUT, root / "paper_two_aisle"))
    (layout / name).write_bytes(data)
    result = cli("--artifacts", root / "artifacts", "ingest", layout)
    assert_cli_refused_or_done(result, root / "artifacts", layout.name)


# ---------------------------------------------------------------- a folder that cannot be written

def ingested(tmp_path: Path, cli) -> tuple[Path, Path, dict[str, bytes]]:
    layout = Path(shutil.copytree(PAPER_LAYOUT, tmp_path / "paper_two_aisle"))
    artifacts = tmp_path / "artifacts"
    assert cli("--artifacts", artifacts, "ingest", layout).returncode == 0
    return layout, artifacts, artifacts_under(artifacts / layout.name)


def assert_write_refused(result, out: Path, before: dict[str, bytes]) -> None:
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    assert "expected a writable artifacts folder" in lines[0], lines[0]
    after = artifacts_under(out)
    assert {k: after.get(k) for k in before} == before            # the earlier artifacts are untouched
    assert all(k.startswith("logs/") for k in set(after) - set(before)), sorted(after)
    assert not [p for p in out.rglob("*") if ".tmp" in p.name]


def test_a_read_only_artifacts_folder_is_refused_cleanly(tmp_path, cli):
    layout, artifacts, before = ingested(tmp_path, cli)
    out = artifacts / layout.name
    out.chmod(0o555)
    try:
        if os.access(out, os.W_OK):
            pytest.skip("chmod 0o555 does not stop this user (root) writing; the simulated test covers it")
        result = cli("--artifacts", artifacts, "ingest", layout)
    finally:
        out.chmod(stat.S_IRWXU)
    assert_write_refused(result, out, before)


@pytest.mark.parametrize("error", [PermissionError(errno.EACCES, "Permission denied"),
                                   OSError(errno.ENOSPC, "No space left on device")], ids=["read-only", "disk full"])
def test_a_failing_write_is_refused_cleanly(tmp_path, cli, monkeypatch, error):
    """The atomic writer fails as a read-only folder or a full disk makes it fail, once its .tmp file is
    open (the worst moment): a clean refusal, the earlier layout.npz untouched, no .tmp left."""
    layout, artifacts, before = ingested(tmp_path, cli)

    def failing(self, *args, **kwargs):
        raise error
    with monkeypatch.context() as mp:
        mp.setattr(zipfile.ZipFile, "open", failing)      # save_npz streams each array through it
        result = cli("--artifacts", artifacts, "ingest", layout)
    assert_write_refused(result, artifacts / layout.name, before)
    assert error.strerror in result.stderr


# ---------------------------------------------------------------- HTTP: any unicode, surrogates included

any_char = st.characters(min_codepoint=0, max_codepoint=0x10FFFF, exclude_categories=())   # lone surrogates too
any_text = st.text(alphabet=any_char, max_size=12)
unicode_values = st.recursive(
    st.one_of(st.none(), st.booleans(), st.floats(allow_nan=False), any_text, st.sampled_from(["T001", "T040"])),
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(any_text, inner, max_size=3)), max_leaves=8)


@st.composite
def unicode_states(draw):
    """The good state with its ids, keys or values drawn from all of unicode."""
    state = json.loads(json.dumps(GOOD_STATE))
    for _ in range(draw(st.integers(1, 3))):
        where = draw(st.sampled_from(["pending", "destinations", "key", "x", "vehicle key"]))
        if where in ("pending", "destinations"):
            state[where] = draw(st.lists(st.one_of(any_text, st.sampled_from(["T001", "T040"])), max_size=3))
        elif where == "key":
            state[draw(any_text)] = draw(unicode_values)
        elif where == "x" and isinstance(state.get("vehicle"), dict):
            state["vehicle"]["x"] = draw(unicode_values)
        elif isinstance(state.get("vehicle"), dict):
            state["vehicle"][draw(any_text)] = draw(unicode_values)
    return state


def unicode_bytes(value, how: str) -> bytes:
    """JSON of `value` with non-ASCII escaped (\\ud800 as six characters), or as raw UTF-8 with lone
    surrogates passed through as bytes (not valid UTF-8)."""
    if how == "escaped":
        return json.dumps(value, ensure_ascii=True).encode()
    return json.dumps(value, ensure_ascii=False).encode("utf-8", "surrogatepass")


unicode_bodies = st.one_of(
    st.tuples(st.one_of(unicode_states(), st.lists(unicode_states(), min_size=1, max_size=3), unicode_values),
              st.sampled_from(["escaped", "raw"])).map(lambda t: unicode_bytes(*t)),
    any_text.map(lambda t: t.encode("utf-8", "surrogatepass")))


def refusals(client) -> int:
    return client.get("/v1/health").json()["requests_refused"]


@pytest.mark.slow
@settings(max_examples=300, **SETTINGS)
@given(data=unicode_bodies)
@example(data=b'{"vehicle": {"x": 3.0, "y": 10.0}, "pending": ["\\ud800"]}')
@example(data=b'{"vehicle": {"x": 3.0, "y": 10.0}, "pending": ["T001"], "destinations": ["\\udfff"]}')
@example(data=b'{"vehicle": {"x": 3.0, "y": 10.0}, "pending": ["T001"], "\\ud800": 1}')
@example(data='{"vehicle": {"x": 3.0, "y": 10.0}, "pending": ["\ud800"]}'.encode("utf-8", "surrogatepass"))
def test_http_unicode_body_is_answered_or_refused_once(client, data):
    """No body, whatever its characters, is answered 500; a refusal is counted once."""
    CASES["http"] += 1
    before = refusals(client)
    r = client.post("/v1/dispatch", content=data, headers={"content-type": "application/json"})
    assert r.status_code in (200, 400, 422), (r.status_code, r.text)
    assert refusals(client) - before == (r.status_code != 200)
    if r.status_code != 200:
        assert all(d["field"].startswith("body") and d["message"] for d in r.json()["detail"]), r.text
    assert client.post("/v1/dispatch", json=GOOD_STATE).status_code == 200


def test_a_huge_body_is_refused_unread_and_an_error_quotes_a_short_excerpt(client):
    """A 50 MB body: 413 from its Content-Length; a long string under the limit is quoted by its start."""
    CASES["http"] += 2
    before = refusals(client)
    huge = b'{"vehicle": {"x": "' + b"a" * 50_000_000 + b'", "y": 1}, "pending": ["T001"]}'
    r = client.post("/v1/dispatch", content=huge, headers={"content-type": "application/json"})
    assert r.status_code == 413 and len(r.content) < 500 and "serve.max_body_bytes" in r.text, r.text[:300]
    long = {"vehicle": {"x": "a" * 3_000_000, "y": 1.0}, "pending": ["T001"]}
    r = client.post("/v1/dispatch", json=long)
    assert r.status_code == 422 and len(r.content) < 500 and "(3000000 characters)" in r.text, r.text[:300]
    assert refusals(client) - before == 2


# ---------------------------------------------------------------- HTTP over a socket: uvicorn itself

@pytest.fixture(scope="module")
def server(tmp_path_factory):
    """The service under uvicorn on a free 127.0.0.1 port, a small body limit and a 0.5 s read timeout."""
    import socket
    import threading
    import time

    import uvicorn

    from pipeline.serve.app import create_app
    root = tmp_path_factory.mktemp("hostile_socket")
    layout = Path(shutil.copytree(PAPER_LAYOUT, root / "layouts" / PAPER_LAYOUT.name))
    shutil.copytree(REPO / "artifacts" / PAPER_LAYOUT.name / "promoted", root / "artifacts" / layout.name / "promoted")
    app = create_app(layout, root / "artifacts", log_dir=root / "logs", max_body_bytes=10_000, read_timeout_seconds=0.5)
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    srv = uvicorn.Server(uvicorn.Config(app, log_level="warning", access_log=False))
    thread = threading.Thread(target=srv.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    while not srv.started:
        time.sleep(0.05)
    yield sock.getsockname()[1]
    srv.should_exit = True
    thread.join(timeout=10)


def raw_exchange(port: int, data: bytes, wait: float = 5.0) -> tuple[bytes, float]:
    """Send `data` on a fresh connection; (all the server sends until it closes or `wait` s pass, seconds taken)."""
    import socket
    import time
    t0 = time.monotonic()
    with socket.create_connection(("127.0.0.1", port), timeout=wait) as s:
        s.sendall(data)
        out = b""
        try:
            while chunk := s.recv(65536):
                out += chunk
        except TimeoutError:
            pass
    return out, time.monotonic() - t0


def test_a_client_that_stops_sending_is_answered_408_and_closed(server):
    CASES["http"] += 1
    head = b"POST /v1/dispatch HTTP/1.1\r\nhost: x\r\ncontent-type: application/json\r\ncontent-length: 1000\r\n\r\n"
    out, took = raw_exchange(server, head + b'{"vehicle"')
    assert out.startswith(b"HTTP/1.1 408") and b"serve.read_timeout_seconds" in out, out[:300]
    assert took < 3, took                       # closed by the server, not by our 5 s wait


def test_a_chunked_body_over_the_limit_is_refused_413(server):
    CASES["http"] += 1
    chunk = b"a" * 4000
    body = b"".join(b"%x\r\n%s\r\n" % (len(chunk), chunk) for _ in range(4)) + b"0\r\n\r\n"
    head = b"POST /v1/dispatch HTTP/1.1\r\nhost: x\r\ncontent-type: application/json\r\ntransfer-encoding: chunked\r\n\r\n"
    out, _ = raw_exchange(server, head + body)
    assert out.startswith(b"HTTP/1.1 413") and b"serve.max_body_bytes" in out, out[:300]


def test_a_surrogate_keeps_the_keep_alive_connection(server):
    """A refusal quoting a lone surrogate is a 422 on the same connection, which then answers a good request."""
    import http.client
    CASES["http"] += 1
    conn = http.client.HTTPConnection("127.0.0.1", server, timeout=5)
    conn.request("POST", "/v1/dispatch", body=b'{"vehicle": {"x": 3.0, "y": 10.0}, "pending": ["\\ud800"]}',
                 headers={"content-type": "application/json"})
    r = conn.getresponse()
    assert r.status == 422 and b"\\\\ud800" in r.read()
    conn.request("POST", "/v1/dispatch", body=json.dumps(GOOD_STATE), headers={"content-type": "application/json"})
    r = conn.getresponse()
    assert r.status == 200 and json.loads(r.read())["task"] in GOOD_STATE["pending"]
    conn.close()
