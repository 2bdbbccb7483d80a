"""Writing a file whole or not at all: to a temporary name beside it, then renamed over it, so that a reader
never sees half of one (a killed run, a full disk). JSON read back as None when it is missing or torn."""
from __future__ import annotations

import json
import os
from contextlib import contextmanager
from pathlib import Path


def _tmp(path: Path, shared: bool = False) -> Path:
    # A folder that several processes write to at once (the ONNX cache) needs a name per process.
    return path.with_name(path.name + (f".{os.getpid()}.tmp" if shared else ".tmp"))


@contextmanager
def atomic(path: Path, shared: bool = False):
    """Write to PATH.tmp, then rename it over PATH; on any failure (a full disk) the .tmp is removed and
    PATH is left as it was. `shared`: other processes may write PATH at the same time (the last rename wins;
    they write the same bytes)."""
    tmp = _tmp(Path(path), shared)
    try:
        yield tmp
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_bytes(path: Path, data: bytes, shared: bool = False) -> None:
    with atomic(path, shared) as tmp:
        tmp.write_bytes(data)


def write_text(path: Path, text: str) -> None:
    write_bytes(path, text.encode())


def write_json(path: Path, obj, **kw) -> None:
    write_text(path, json.dumps(obj, indent=2, **kw) + "\n")


def read_json(path: Path) -> dict | None:
    """The JSON object in `path`, or None when it is missing or unreadable."""
    try:
        return json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError):
        return None


def save_torch(obj, path: Path) -> None:
    import torch
    with atomic(path) as tmp:
        torch.save(obj, tmp)
