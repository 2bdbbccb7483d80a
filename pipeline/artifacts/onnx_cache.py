"""The one cache outside artifacts/<layout>/, shared by every layout and process: the networks exported for
ONNX Runtime, by content ($FORKLIFT_DISPATCH_CACHE, else $XDG_CACHE_HOME or ~/.cache, /forklift-dispatch/onnx)."""
from __future__ import annotations

import os
from pathlib import Path

from .atomic import write_bytes


class OnnxCache:
    """The exported ONNX models (core.runtime.exported's `store`), one file per content key: an export takes
    seconds, and `dispatch`, `serve`, `simulate` and `retrain` each start a process that loads the same
    promoted networks. A file that cannot be read or written is skipped: the export is then made again,
    never refused."""
    KEEP = 32                                              # the newest exports kept; older ones are removed

    def __init__(self, folder: Path | None = None):
        if folder is None:
            env = os.environ.get("FORKLIFT_DISPATCH_CACHE")
            base = Path(env) if env else Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "forklift-dispatch"
            folder = base / "onnx"
        self.folder = Path(folder)

    def path(self, key: str) -> Path:
        return self.folder / f"{key}.onnx"

    def get(self, key: str) -> bytes | None:
        try:
            return self.path(key).read_bytes()
        except OSError:
            return None

    def put(self, key: str, model: bytes) -> None:
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            write_bytes(self.path(key), model, shared=True)
            kept = sorted(self.folder.glob("*.onnx"), key=lambda p: p.stat().st_mtime, reverse=True)
            for old in kept[self.KEEP:]:                   # every retrained or swapped model adds one
                old.unlink(missing_ok=True)
        except OSError:
            pass                                           # a read-only or full cache only costs the next export
