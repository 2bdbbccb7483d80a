"""Audit logs: one MCAP file per stage run, saying what ran, on what, and what came out.

Writes  artifacts/<layout>/logs/<stage>-<UTC timestamp>.mcap  with JSON messages whose schemas are
JSON Schemas named so that Foxglove picks the right panel (foxglove.Grid, foxglove.CompressedImage,
...; pipeline/audit/schemas/ holds every schema a log registers). A file holds
  metadata  "run" (stage, start time, code version, seed, argv), "config" (the resolved config as
            JSON), "inputs" (path -> SHA-256 of every input known at the start);
  messages  /run (the same facts, for Foxglove), /inputs (inputs found later), /metrics, /error,
            /log, whatever the stage logs (grids, images, progress curves), and /run_end last.
The file is flushed after every message, so a stage that crashes leaves a readable prefix:
read_log reads such a prefix, and `python -m pipeline inspect FILE.mcap` prints it (inspect_main);
recover (`inspect --recover IN OUT`) copies it into a finished, indexed file that Foxglove opens.
"""

import base64
import hashlib
import json
import math
import os
import shlex
import struct
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path, PurePath

import cv2
import numpy as np
import zstandard
from mcap.exceptions import EndOfFile, McapError
from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import LIBRARY_IDENTIFIER, Writer

from ..config.errors import LayoutError

SCHEMA_DIR = Path(__file__).parent / "schemas"
MAGIC = b"\x89MCAP0\r\n"  # opens and closes every MCAP file
HEAVY_SCHEMAS = {"foxglove.Grid", "foxglove.CompressedImage", "foxglove.RawImage", "foxglove.SceneUpdate"}
LOG_INFO, LOG_ERROR = 2, 4  # foxglove.LogLevel INFO, ERROR
UINT8 = 1  # foxglove.NumericType UINT8


def sha256_bytes(b: bytes) -> str:
    return hashlib.sha256(b).hexdigest()


def _plain(x):
    """x as JSON-ready Python: numpy -> int/float/list, bytes -> base64, Path -> str, NaN/inf -> None."""
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, (np.ndarray, np.generic)):
        return _plain(x.tolist())
    if isinstance(x, (bytes, bytearray, memoryview)):
        return base64.b64encode(x).decode("ascii")
    if isinstance(x, float) and not math.isfinite(x):
        return None  # JSON has no NaN or infinity; null keeps the key visible
    if isinstance(x, PurePath):
        return str(x)
    return x


def _stamp(ns: int) -> dict:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _iso(t: datetime) -> str:
    return t.strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def sha256_file(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):  # 1 MiB at a time: images can be large
            h.update(block)
    return h.hexdigest()


def _sha_or_missing(path) -> str:
    return sha256_file(path) if Path(path).is_file() else "missing"


def code_version() -> str:
    """`git describe --always --dirty` of the checkout holding pipeline/, or "unknown"."""
    try:
        done = subprocess.run(["git", "describe", "--always", "--dirty"], cwd=Path(__file__).resolve().parents[2],
                              capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):  # no git, or it hung
        return "unknown"
    return done.stdout.strip() if done.returncode == 0 and done.stdout.strip() else "unknown"


# The one spelling of a log's file name: <stage>-<UTC timestamp YYYYmmddTHHMMSSffffffZ>.mcap.
LOG_SUFFIX = ".mcap"


def log_name(stage: str, started: datetime) -> str:
    """The file name of `stage`'s log of a run started at `started` (UTC)."""
    return f"{stage}-{started:%Y%m%dT%H%M%S%fZ}{LOG_SUFFIX}"


def log_pattern(stage: str | None = None) -> str:
    """The glob pattern of `stage`'s logs in a logs folder; without a stage, of every MCAP file."""
    return f"*{LOG_SUFFIX}" if stage is None else f"{stage}-*{LOG_SUFFIX}"


class AuditLog:
    """Context manager. Opens logs_dir/log_name(stage, now)."""

    def __init__(self, logs_dir: Path, stage: str, config: dict, inputs: dict[str, Path] | None = None,
                 seed: int | None = None, version: str | None = None):
        """`version`: the code_version() to record, when the caller has it (it runs git)."""
        started = datetime.now(timezone.utc)
        self.started_ns = time.time_ns()   # the timeline's origin for messages placed at a simulated time
        self.stage = stage
        self.path = Path(logs_dir) / log_name(stage, started)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "xb")  # "x": two runs never write one file
        self._writer = Writer(self._file)  # chunked + indexed, so Foxglove can seek in it
        self._schemas: dict[str, int] = {}  # schema name -> schema id
        self._channels: dict[str, tuple[int, str]] = {}  # topic -> (channel id, schema name)
        self._t0 = time.monotonic()
        self._closed = False
        self._writer.start(profile="", library=f"forklift-dispatch pipeline.audit; {LIBRARY_IDENTIFIER}")
        run = {"stage": stage, "started": _iso(started), "started_ns": str(self.started_ns), "code_version": version or code_version(),
               "seed": "" if seed is None else str(seed), "argv": shlex.join(sys.argv)}
        config_json = json.dumps(config, sort_keys=True, default=str)
        hashes = {str(p): _sha_or_missing(p) for p in (inputs or {}).values()}
        self._writer.add_metadata("run", run)
        self._writer.add_metadata("config", {"json": config_json})
        self._writer.add_metadata("inputs", hashes)
        self.log("/run", {**run, "argv": sys.argv, "config": json.loads(config_json), "inputs": hashes}, "pipeline.Run")

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc is None:
            self.close("ok")
        elif not self._closed:
            self.error(str(exc), kind=exc_type.__name__)
            self.close("error")
        return False  # never swallow the exception

    def add_input(self, name_or_path, path: Path) -> None:
        """Hash an input found after the start (metadata "inputs" is written once, so a message)."""
        self.log("/inputs", {"name": str(name_or_path), "path": str(path), "sha256": _sha_or_missing(path)},
                 "pipeline.Inputs")

    def log(self, topic: str, message: dict, schema: str, log_time_ns: int | None = None) -> None:
        """One JSON message; `log_time_ns` places it on the timeline (default: now), e.g. at a simulated time."""
        self._add(topic, message, schema, log_time_ns)
        self._writer.flush()  # ends the chunk and flushes the file: a crash leaves every message so far

    def log_many(self, topic: str, messages: list[dict], schema: str, plain: bool = False) -> None:
        """Messages of one topic, logged now, in one chunk: one flush for all of them (a flush per message
        was most of the time a 4,096-decision batch spent logging). `plain`: the messages are JSON-ready
        already (dicts, lists, str, int, bool, None, finite floats), so the conversion is skipped."""
        for m in messages:
            self._add(topic, m, schema, None, plain)
        self._writer.flush()

    def _add(self, topic: str, message: dict, schema: str, log_time_ns: int | None, plain: bool = False) -> None:
        if self._closed:
            raise ValueError(f"{self.path}: log({topic!r}) after close()")
        if topic not in self._channels:
            if schema not in self._schemas:
                file = SCHEMA_DIR / f"{schema}.json"
                if not file.is_file():
                    raise ValueError(f"topic {topic}: unknown schema {schema!r}, expected a file {file}")
                self._schemas[schema] = self._writer.register_schema(schema, "jsonschema", file.read_bytes())
            self._channels[topic] = (self._writer.register_channel(topic, "json", self._schemas[schema]), schema)
        channel_id, registered = self._channels[topic]
        if schema != registered:
            raise ValueError(f"topic {topic}: got schema {schema}, but the topic was registered as {registered}")
        data = json.dumps(message if plain else _plain(message), default=str, allow_nan=False).encode()
        now = time.time_ns() if log_time_ns is None else int(log_time_ns)
        self._writer.add_message(channel_id, log_time=now, data=data, publish_time=now)

    def grid(self, topic: str, values: np.ndarray, resolution: float, origin_xy: tuple[float, float],
             field: str = "value") -> None:
        """values (H, W) uint8 with row 0 the bottom row (y up); resolution in metres per cell."""
        if values.ndim != 2 or values.dtype != np.uint8:
            raise ValueError(f"grid {topic}: expected an (H, W) uint8 array, got {values.shape} {values.dtype}")
        rows, cols = values.shape
        self.log(topic, {
            "timestamp": _stamp(time.time_ns()), "frame_id": "map",
            "pose": {"position": {"x": float(origin_xy[0]), "y": float(origin_xy[1]), "z": 0.0},  # metres, map frame
                     "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
            "column_count": cols, "cell_size": {"x": float(resolution), "y": float(resolution)},
            "row_stride": cols, "cell_stride": 1,  # bytes: one uint8 per cell, rows packed
            "fields": [{"name": field, "offset": 0, "type": UINT8}],
            "data": np.ascontiguousarray(values).tobytes(),  # y-major: first `cols` bytes are the row at y = origin
        }, "foxglove.Grid")

    def image(self, topic: str, rgb: np.ndarray) -> None:
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise ValueError(f"image {topic}: expected an (H, W, 3) uint8 RGB array, got {rgb.shape} {rgb.dtype}")
        ok, png = cv2.imencode(".png", np.ascontiguousarray(rgb[:, :, ::-1]))  # OpenCV writes BGR
        if not ok:
            raise ValueError(f"image {topic}: OpenCV could not encode a PNG of shape {rgb.shape}")
        self.log(topic, {"timestamp": _stamp(time.time_ns()), "frame_id": "map", "data": png.tobytes(),
                         "format": "png"}, "foxglove.CompressedImage")

    def metrics(self, metrics: dict) -> None:
        self.log("/metrics", {"stage": self.stage, "metrics": metrics}, "pipeline.Metrics")

    def progress(self, topic: str, step: int, **values: float) -> None:
        self.log(topic, {"step": step, **values}, "pipeline.Progress")

    def info(self, message: str) -> None:
        """One line on /log at INFO (Foxglove's Log panel), e.g. that a run resumed from earlier work."""
        self.log("/log", {"timestamp": _stamp(time.time_ns()), "level": LOG_INFO, "message": message,
                          "name": self.stage, "file": "", "line": 0}, "foxglove.Log")

    def error(self, message: str, kind: str = "error") -> None:
        self.log("/error", {"message": message, "kind": kind}, "pipeline.Error")
        self.log("/log", {"timestamp": _stamp(time.time_ns()), "level": LOG_ERROR, "message": f"{kind}: {message}",
                          "name": self.stage, "file": "", "line": 0}, "foxglove.Log")

    def close(self, status: str = "ok") -> None:
        """Write /run_end, then the summary and footer. A second call does nothing."""
        if self._closed:
            return
        self.log("/run_end", {"status": status, "finished": _iso(datetime.now(timezone.utc)),
                              "duration_s": round(time.monotonic() - self._t0, 3)}, "pipeline.RunEnd")
        self._closed = True
        self._writer.finish()
        self._file.close()


class _Exact:
    """A file whose read(n) gives n bytes or raises EndOfFile, so a cut record is never half-parsed."""

    def __init__(self, f):
        self._f = f

    def read(self, n: int) -> bytes:
        data = self._f.read(n)
        if len(data) < n:
            raise EndOfFile()
        return data


def _scan(path: Path, on_record) -> tuple[bool, str | None]:
    """Call on_record(record) for every record of an MCAP file up to the first incomplete or corrupt one:
    (complete, why it stopped). Raises OSError when the file cannot be opened, ValueError when it is not
    an MCAP file. A KeyError from on_record means a message on a channel that was never declared."""
    with open(path, "rb") as f:
        head = f.read(len(MAGIC))
        if head != MAGIC:
            raise ValueError(f"{path}: not an MCAP file (starts with {head!r}, expected {MAGIC!r})")
        try:
            # skip_magic: the opening magic is checked above (the closing one is still read)
            for record in StreamReader(_Exact(f), skip_magic=True, validate_crcs=True).records:
                on_record(record)
            return True, None  # the reader stops only after the footer and the closing magic
        except EndOfFile:
            return False, "file ends before its footer (stage still running, crashed, or file truncated)"
        except KeyError as e:
            return False, f"message on channel {e} that was never declared"
        except (McapError, ValueError, struct.error, zstandard.ZstdError) as e:
            return False, f"corrupt record: {type(e).__name__}: {e}"


def read_log(path: Path) -> dict:
    """Everything in an audit log, up to the first incomplete or corrupt record (unfinished runs too).
    Raises OSError when the file cannot be opened, ValueError when it is not an MCAP file."""
    out = {"metadata": {}, "topics": {}, "schemas": {}, "messages": {}, "complete": False, "error": None}
    schema_names: dict[int, str] = {}  # schema id -> name
    topics: dict[int, str] = {}  # channel id -> topic

    def take(record):
        if isinstance(record, Schema):
            schema_names[record.id] = record.name
        elif isinstance(record, Channel):
            topics[record.id] = record.topic
            out["schemas"][record.topic] = schema_names.get(record.schema_id, "")
        elif isinstance(record, Metadata):
            out["metadata"][record.name] = dict(record.metadata)
        elif isinstance(record, Message):
            topic = topics[record.channel_id]
            kept = out["messages"].setdefault(topic, [])
            if out["schemas"][topic] in HEAVY_SCHEMAS:
                kept.clear()  # images and grids: only the last one, or memory grows with the run
            kept.append(json.loads(record.data))
            out["topics"][topic] = out["topics"].get(topic, 0) + 1
    out["complete"], out["error"] = _scan(Path(path), take)
    return out


def recover(src: Path, dst: Path) -> dict:
    """Copy what an unfinished (or finished) log holds before its cut into a finished, indexed MCAP file
    `dst` that any MCAP reader opens with its summary: every schema, channel, metadata record, attachment
    and message, in their order, with their ids renumbered by the writer. Written to a temporary name
    beside `dst` and renamed, so `dst` is whole or absent. Returns {"messages", "complete", "error"} of
    the source. Raises OSError when `src` cannot be opened, ValueError when it is not MCAP or `dst` exists."""
    src, dst = Path(src), Path(dst)
    if dst.exists():
        raise ValueError(f"{dst}: already exists; expected a new file name for the recovered copy")
    tmp = dst.with_name(f".{dst.name}.tmp-{os.getpid()}")
    schema_ids: dict[int, int] = {0: 0}  # source schema id -> written id (0: a channel without a schema)
    channel_ids: dict[int, int] = {}     # source channel id -> written id
    count = 0
    started = False
    try:
        with open(src, "rb") as probe:  # refuse a missing or foreign file before creating anything
            if probe.read(len(MAGIC)) != MAGIC:
                raise ValueError(f"{src}: not an MCAP file (expected it to start with {MAGIC!r})")
        with open(tmp, "xb") as f:
            writer = Writer(f)

            def copy(record):
                nonlocal count, started
                if isinstance(record, Header):
                    writer.start(profile=record.profile, library=f"{record.library}; recovered by pipeline.audit")
                    started = True
                elif not started:
                    raise McapError("the file does not open with a header record")
                elif isinstance(record, Schema):
                    schema_ids[record.id] = writer.register_schema(record.name, record.encoding, record.data)
                elif isinstance(record, Channel):
                    channel_ids[record.id] = writer.register_channel(record.topic, record.message_encoding,
                                                                     schema_ids[record.schema_id], dict(record.metadata))
                elif isinstance(record, Metadata):
                    writer.add_metadata(record.name, dict(record.metadata))
                elif isinstance(record, Attachment):
                    writer.add_attachment(record.create_time, record.log_time, record.name, record.media_type,
                                          record.data)
                elif isinstance(record, Message):
                    writer.add_message(channel_ids[record.channel_id], log_time=record.log_time, data=record.data,
                                       publish_time=record.publish_time, sequence=record.sequence)
                    count += 1
            complete, error = _scan(src, copy)
            if not started:
                raise ValueError(f"{src}: ends before its header record; nothing to recover")
            writer.finish()
            f.flush()
            os.fsync(f.fileno())  # the bytes reach the disk before the name does
        os.replace(tmp, dst)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return {"messages": count, "complete": complete, "error": error}


def decision_logs(given: list) -> list[Path]:
    """The MCAP files named, a folder giving every *.mcap under it (sorted); a missing path is an error (retrain's
    --logs)."""
    files = []
    for p in given:
        p = Path(p)
        if p.is_dir():
            found = sorted(p.rglob(log_pattern()))
            if not found:
                raise LayoutError(f"{p}: no {log_pattern()} files; expected decision logs (MCAP with a /decisions "
                                  "topic)")
            files += found
        elif p.is_file():
            files.append(p)
        else:
            raise LayoutError(f"{p}: not found; expected a decision log (.mcap) or a folder of them")
    return files
