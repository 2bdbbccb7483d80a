"""One run per layout: artifacts/<layout>/.lock, held (flock) by the run processing the layout, and
lock.json beside it naming that run. Every stage that writes a layout's artifacts takes it (ingest, segment,
scenarios, train, evaluate, gate, retrain, coverage, simulate, propose), and make layout around them; so do
promote --rollback, the repair of a half-done promotion, and the rebuild of a fresh clone's layout.npz and
segment.npz (policy.ensure_derived, only when one is missing)."""
from __future__ import annotations

import os
import time
from contextlib import contextmanager
from pathlib import Path

from ..config.errors import LayoutError
from . import paths
from .atomic import read_json, write_json


@contextmanager
def layout_lock(out: Path, what: str):
    """Hold artifacts/<layout>/.lock for the duration, or stop at once, naming the lock and the process
    that holds it. The lock is an OS file lock (filelock), so a process that dies drops it and the next
    run takes it over. Re-entrant within a process (make layout holds it while its gate runs)."""
    from filelock import FileLock, Timeout
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    lock = FileLock(paths.lock_file(out), timeout=0, is_singleton=True, thread_local=False)
    try:
        lock.acquire()
    except Timeout:
        holder = read_json(paths.lock_holder(out)) or {}
        raise LayoutError(f"{paths.lock_file(out)}: layout {out.name} is being processed by process "
                          f"{holder.get('pid', '?')} ({holder.get('what', '?')}, since {holder.get('since', '?')}); "
                          f"expected one run per layout at a time: wait for it, or stop that process") from None
    try:
        if lock.lock_counter == 1:
            write_json(paths.lock_holder(out), {"pid": os.getpid(), "what": what,
                                                "since": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())})
        yield
    finally:
        lock.release()
