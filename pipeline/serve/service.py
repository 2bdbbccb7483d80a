"""What the HTTP service holds between requests, apart from HTTP: the current model, swapped when a new one
is promoted, and the decision log, rotated into complete MCAP files.

Reads:  artifacts/<layout>/promoted/{card.json, model-*.pt} (again whenever card.json changes)
Writes: LOG_DIR/serve-<UTC timestamp>.mcap, one file per `every` decisions or `seconds` seconds, each a
        complete audit log (metadata, /run, /decisions, /run_end) once it is rotated or the service stops.
"""
from __future__ import annotations

import hashlib
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from ..artifacts import paths
from ..artifacts.policy import load_policy
from ..audit import AuditLog, code_version
from ..config import LayoutError
from ..core.policy import ModelPolicy
from ..core.threads import cores


@dataclass(frozen=True)
class Loaded:
    """One promoted model as the service answers with it; replaced whole, never changed."""
    policy: ModelPolicy
    card: dict
    card_sha256: str
    stamp: tuple            # (inode, mtime ns, size) of card.json when it was read
    loaded_at: float        # time.time()


def card_stamp(promoted: Path) -> tuple | None:
    """What changes when card.json is rewritten or its folder swapped in (gate.promote renames folders)."""
    try:
        st = paths.card_json(promoted).stat()
    except OSError:
        return None
    return (st.st_ino, st.st_mtime_ns, st.st_size)


def load(art: Path, grid, promoted: Path) -> Loaded:
    """The promoted model, checked (load_policy: card, SHA-256 of the weights, task slots) and warmed
    (its ONNX Runtime copies made, or read from the store that promote() filled ahead)."""
    import json
    stamp = card_stamp(promoted)          # before reading: ModelWatch drops a load a promotion overtook
    if stamp is None:
        raise LayoutError(f"{paths.card_json(promoted)}: not found; expected a promoted model (make layout)")
    raw = paths.card_json(promoted).read_bytes()
    policy = load_policy(art, grid, promoted)
    policy.batch_threads = len(cores())      # a batch's passes side by side, on the cores this process may use
    policy.warm(grid)
    return Loaded(policy, json.loads(raw), hashlib.sha256(raw).hexdigest(), stamp, time.time())


class ModelWatch:
    """The current model, and a thread of its own that looks for a newly promoted one every `check_seconds`
    and loads it (checks, exports, warms) off the request path; the swap is one assignment once the new
    model is ready. A request takes `get()` once and decides with that object to the end, so a swap never
    changes a request in flight. A load that a later promotion overtook is dropped, never swapped in: the
    watch loads the newer one next. A card whose model fails to load keeps the old model; `error` says why."""

    def __init__(self, art: Path, grid, promoted: Path, check_seconds: float = 1.0):
        self.art, self.grid, self.promoted, self.check_seconds = Path(art), grid, Path(promoted), check_seconds
        self.current = load(self.art, grid, self.promoted)    # a bad model at start is an error, not a service
        self.error: str | None = None
        self.reloads = 0
        self.dropped = 0                                      # loads overtaken by a later promotion
        self._failed: tuple | None = None                     # the stamp whose load failed: not retried
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def get(self) -> Loaded:
        return self.current

    def start(self) -> None:
        """Watch for promotions in a daemon thread until `stop()`."""
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._watch, name="serve-model-watch", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=30)
            self._thread = None

    def _watch(self) -> None:
        while not self._stop.wait(max(self.check_seconds, 0.05)):
            self.refresh()

    def refresh(self) -> bool:
        """Load and swap in the promoted model if card.json changed since the current one was read;
        True when a new model was swapped in. Called by the watch thread (and by tests)."""
        while True:
            stamp = card_stamp(self.promoted)
            if stamp is None or stamp == self.current.stamp or stamp == self._failed:
                return False
            try:
                new = load(self.art, self.grid, self.promoted)
            except (LayoutError, OSError, ValueError, KeyError, RuntimeError) as exc:
                if card_stamp(self.promoted) != stamp:            # overtaken while failing: try the newer one
                    continue
                self._failed, self.error = stamp, f"kept the model loaded at {time.ctime(self.current.loaded_at)}: {exc}"
                return False
            if new.stamp != card_stamp(self.promoted):            # promoted again during the load
                self.dropped += 1
                continue
            self.current, self.error, self._failed = new, None, None    # one assignment: the swap
            self.reloads += 1
            return True


class DecisionLog:
    """/decisions (and /assignments) messages into LOG_DIR/serve-*.mcap, a new file every `every` decisions or `seconds` s."""

    def __init__(self, logs_dir: Path, config: dict, every: int = 10_000, seconds: float = 3600.0):
        if every < 1 or seconds <= 0:
            raise LayoutError(f"decision log rotation is every {every} decisions or {seconds} s; expected >= 1 and > 0")
        self.logs_dir, self.config, self.every, self.seconds = Path(logs_dir), config, every, seconds
        self.written = 0                 # decisions logged, all files together
        self.files: list[Path] = []      # every file opened, oldest first
        self._log: AuditLog | None = None
        self._count, self._opened = 0, 0.0
        self._lock = threading.Lock()
        self._version = code_version()   # once: a rotation inside a request would otherwise wait for git

    @property
    def path(self) -> Path | None:
        return self._log.path if self._log is not None else None

    # Messages written per hold of the lock (and per MCAP chunk): a 4,096-state batch does not keep a single
    # request's decisions waiting for the whole batch's.
    SLICE = 64

    def write(self, messages: list[dict], topic: str = "/decisions", schema: str = "pipeline.Decision") -> None:
        """`messages` on `topic` (POST /v1/assign's on /assignments, pipeline.Assignment); each counts towards
        the rotation as a decision does."""
        for start in range(0, len(messages), self.SLICE):
            self._write(messages[start:start + self.SLICE], topic, schema)

    def _write(self, messages: list[dict], topic: str, schema: str) -> None:
        with self._lock:
            done = 0
            while done < len(messages):
                self._rotate_if_due()
                if self._log is None:
                    self._log = AuditLog(self.logs_dir, "serve", {**self.config, "part": len(self.files)},
                                         version=self._version)
                    self.files.append(self._log.path)
                    self._count, self._opened = 0, time.monotonic()
                part = messages[done:done + self.every - self._count]        # up to the next rotation
                self._log.log_many(topic, part, schema, plain=True)
                self._count += len(part)
                self.written += len(part)
                done += len(part)
            self._rotate_if_due()

    def tick(self) -> None:
        """Close the open file if it is due (a quiet service still rotates); called by a timer."""
        with self._lock:
            self._rotate_if_due()

    def _rotate_if_due(self) -> None:
        if self._log is not None and (self._count >= self.every or time.monotonic() - self._opened >= self.seconds):
            self._log.metrics({"decisions": self._count})
            self._log.close("ok")
            self._log = None

    def close(self) -> None:
        with self._lock:
            if self._log is not None:
                self._log.metrics({"decisions": self._count})
                self._log.close("ok")
                self._log = None
