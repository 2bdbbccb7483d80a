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

import numpy as np

from ..artifacts import CARD
from ..artifacts.policy import load_policy
from ..audit import AuditLog
from ..config import LayoutError
from ..core.policy import ModelPolicy, Requests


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
        st = (Path(promoted) / CARD).stat()
    except OSError:
        return None
    return (st.st_ino, st.st_mtime_ns, st.st_size)


def warm(policy: ModelPolicy, grid) -> None:
    """One decision per network on a state of its own pending count, so that the first request does not
    pay for exporting the one-state ONNX Runtime copy (ModelPolicy.net, core.runtime)."""
    n_aisles = len(grid.aisle_names)
    for p in policy.nets:
        k = min(p, len(grid.task_ids))
        req = Requests(np.array([grid.pick[0]]), np.arange(k)[None, :], np.array([k]),
                       np.zeros((1, n_aisles), np.int64), [[]])
        policy.decide(grid, req)


def load(art: Path, grid, promoted: Path) -> Loaded:
    """The promoted model, checked (load_policy: card, SHA-256 of the weights, task slots) and warmed."""
    import json
    stamp = card_stamp(promoted)          # before reading: a promotion during the load is seen next check
    if stamp is None:
        raise LayoutError(f"{Path(promoted) / CARD}: not found; expected a promoted model (make layout)")
    raw = (Path(promoted) / CARD).read_bytes()
    policy = load_policy(art, grid, promoted)
    warm(policy, grid)
    return Loaded(policy, json.loads(raw), hashlib.sha256(raw).hexdigest(), stamp, time.time())


class ModelWatch:
    """The current model, reloaded when card.json changes (checked at most every `check_seconds`).
    A request takes `get()` once and decides with that object to the end, so a swap never changes a
    request in flight. A card whose model fails to load keeps the old model; `error` says why."""

    def __init__(self, art: Path, grid, promoted: Path, check_seconds: float = 1.0):
        self.art, self.grid, self.promoted, self.check_seconds = Path(art), grid, Path(promoted), check_seconds
        self.current = load(self.art, grid, self.promoted)    # a bad model at start is an error, not a service
        self.error: str | None = None
        self.reloads = 0
        self._failed: tuple | None = None                     # the stamp whose load failed: not retried
        self._checked = time.monotonic()
        self._lock = threading.Lock()

    def get(self) -> Loaded:
        if time.monotonic() - self._checked >= self.check_seconds:
            self.refresh()
        return self.current

    def refresh(self) -> None:
        if not self._lock.acquire(blocking=False):           # another request is loading: answer with the old
            return
        try:
            self._checked = time.monotonic()
            stamp = card_stamp(self.promoted)
            if stamp is None or stamp == self.current.stamp or stamp == self._failed:
                return
            try:
                new = load(self.art, self.grid, self.promoted)
            except (LayoutError, OSError, ValueError, KeyError, RuntimeError) as exc:
                self._failed, self.error = stamp, f"kept the model loaded at {time.ctime(self.current.loaded_at)}: {exc}"
                return
            self.current, self.error, self._failed = new, None, None    # one assignment: the swap
            self.reloads += 1
        finally:
            self._lock.release()


class DecisionLog:
    """/decisions messages into LOG_DIR/serve-*.mcap, a new file every `every` decisions or `seconds` s."""

    def __init__(self, logs_dir: Path, config: dict, every: int = 10_000, seconds: float = 3600.0):
        if every < 1 or seconds <= 0:
            raise LayoutError(f"decision log rotation is every {every} decisions or {seconds} s; expected >= 1 and > 0")
        self.logs_dir, self.config, self.every, self.seconds = Path(logs_dir), config, every, seconds
        self.written = 0                 # decisions logged, all files together
        self.files: list[Path] = []      # every file opened, oldest first
        self._log: AuditLog | None = None
        self._count, self._opened = 0, 0.0
        self._lock = threading.Lock()

    @property
    def path(self) -> Path | None:
        return self._log.path if self._log is not None else None

    # Messages written per hold of the lock: a 4,096-state batch does not keep a single request's
    # decisions waiting for the whole batch's (about 0.1 ms per message).
    SLICE = 64

    def write(self, messages: list[dict]) -> None:
        for start in range(0, len(messages), self.SLICE):
            self._write(messages[start:start + self.SLICE])

    def _write(self, messages: list[dict]) -> None:
        with self._lock:
            for m in messages:
                self._rotate_if_due()
                if self._log is None:
                    self._log = AuditLog(self.logs_dir, "serve", {**self.config, "part": len(self.files)})
                    self.files.append(self._log.path)
                    self._count, self._opened = 0, time.monotonic()
                self._log.log("/decisions", m, "pipeline.Decision")
                self._count += 1
                self.written += 1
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
