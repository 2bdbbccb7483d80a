"""A 4,096-state batch beside single requests (`python -m pipeline.tools.bench.batch`): the service in this
process (FastAPI's TestClient, no sockets), the batch's wall time, and the latency of single requests sent
from another thread while the batch runs; the same run with the old settings (one forward pass for the
whole batch, the decision log locked for the whole batch) for a baseline on the same machine.
"""
from __future__ import annotations

import shutil
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from ...artifacts import paths
from ...config import load_settings
from ...core.grid import build_layout
from .common import PAPER, ROOT
from .load import contract_states


def measure(client, batch: list[dict], single: dict, repeats: int = 3) -> dict:
    """Batch wall time (best of `repeats`) and single-request latencies (ms) beside the batches."""
    walls, lat, stop = [], [], threading.Event()

    def singles():
        while not stop.is_set():
            t0 = time.perf_counter()
            client.post("/v1/dispatch", json=single)
            lat.append(1000 * (time.perf_counter() - t0))
            time.sleep(0.01)
    thread = threading.Thread(target=singles)
    thread.start()
    for _ in range(repeats):
        t0 = time.perf_counter()
        assert client.post("/v1/dispatch", json=batch).status_code == 200
        walls.append(time.perf_counter() - t0)
    stop.set()
    thread.join()
    return {"batch_s": round(min(walls), 3), "single_p50_ms": round(float(np.percentile(lat, 50)), 2),
            "single_max_ms": round(max(lat), 2), "singles": len(lat)}


def main(n: int = 4096) -> dict:
    import torch
    from fastapi.testclient import TestClient

    from ...serve.app import create_app
    torch.set_num_threads(1)                      # as `python -m pipeline serve` runs
    root = Path(tempfile.mkdtemp())
    try:
        layout = shutil.copytree(PAPER, root / "layouts" / PAPER.name)
        shutil.copytree(paths.promoted_dir(ROOT / "artifacts" / PAPER.name),
                        paths.promoted_dir(root / "artifacts" / PAPER.name))
        settings = load_settings(layout)
        states = contract_states(build_layout(layout, settings)[0], settings, n + 1)
        out = {}
        with TestClient(create_app(layout, root / "artifacts", log_dir=paths.logs_dir(root))) as client:
            client.post("/v1/dispatch", json=states[:8])
            model = client.app.state.watch.get().policy
            threads = model.batch_threads
            for name, batch_threads in (("eager network, one thread", 0),
                                        (f"batch graph, {threads} threads", threads)):
                model.batch_threads = batch_threads
                out[name] = measure(client, states[:n], states[n])
                print(f"{name}: {out[name]}", flush=True)
        return out
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
