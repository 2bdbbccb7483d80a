"""The load test of the HTTP service (`bench --serve`, serve_load; one row, serving): `python -m pipeline
serve` in a subprocess on a fresh copy of the layout and its promoted model, concurrent clients at a
target rate, then bursts of batches, full 4,096-state batches and a promotion under load (swap.py); p50/p99
latency (client-side, and the service's own from its Server-Timing header), errors, and decisions logged
against answered.
No baseline in the same run; the figures with their machine are in docs/results-history.md.
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...artifacts import paths
from ...config import Settings, load_settings
from ...core.grid import Layout, build_layout
from ...core.states import sample_states
from .common import PAPER, ROOT, SEED, Bench, show
from .swap import full_batches, promotion_under_load, server_ms


def contract_states(grid: Layout, settings: Settings, n: int, seed: int = SEED) -> list[dict]:
    """n states in DESIGN.md's dispatch contract, alternating the layout's scenarios."""
    out = []
    for i, sc in enumerate(settings.scenarios):
        v, pend, d = sample_states(grid, sc, (n + len(settings.scenarios) - 1 - i) // len(settings.scenarios),
                                   np.random.default_rng(seed + i))
        xy = grid.cell_centres(v)
        ids = grid.task_ids
        out += [{"vehicle": {"x": float(x), "y": float(y)}, "pending": [ids[s] for s in p],
                 "destinations": [ids[s] for s in dd]} for (x, y), p, dd in zip(xy, pend, d)]
    return out[:n]


def _free_port() -> int:
    import socket
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def start_server(layout: Path, promoted: Path, tmp: Path) -> tuple[subprocess.Popen, str, Path]:
    """(the server, its URL, its log folder): `python -m pipeline serve` on a free 127.0.0.1 port, started on
    copies of the layout and its promoted model in `tmp`, so that the derived artifacts are rebuilt as on a
    fresh clone and nothing outside `tmp` is written to."""
    lay, art = tmp / "layouts" / layout.name, tmp / "artifacts"
    shutil.copytree(layout, lay)
    shutil.copytree(promoted, paths.promoted_dir(art / lay.name))
    logs, port = paths.logs_dir(tmp), _free_port()
    server = subprocess.Popen([sys.executable, "-m", "pipeline", "--artifacts", str(art), "serve",
                               str(lay), "--port", str(port), "--log-dir", str(logs), "--rotate-decisions", "5000"],
                              cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    return server, f"http://127.0.0.1:{port}", logs


def wait_healthy(server: subprocess.Popen, url: str, start_timeout: float) -> float:
    """Seconds until the server answers /v1/health; a RuntimeError if it exits first or takes over
    `start_timeout` s."""
    import httpx
    t_start = time.perf_counter()
    while True:
        if server.poll() is not None:
            raise RuntimeError(f"serve exited with {server.returncode}: {server.stderr.read().strip()}")
        try:
            if httpx.get(url + "/v1/health", timeout=2).status_code == 200:
                break
        except httpx.HTTPError:
            pass
        if time.perf_counter() - t_start > start_timeout:
            raise RuntimeError(f"serve did not answer {url}/v1/health within {start_timeout} s")
        time.sleep(0.2)
    return time.perf_counter() - t_start


def stop_server(server: subprocess.Popen) -> None:
    server.send_signal(signal.SIGINT)                         # uvicorn shuts down, the log is closed
    try:
        server.wait(timeout=60)
    except subprocess.TimeoutExpired:
        server.kill()
        server.wait()


@dataclass
class Tally:
    """One phase of the load: client-side latencies (ms), failed requests and states answered, added to
    from every client thread."""
    lat: list = field(default_factory=list)
    server: list = field(default_factory=list)      # the service's own ms (Server-Timing) of each answer
    errors: int = 0
    answered: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)

    def post(self, client, url: str, body, n: int) -> None:
        """POST one state (a dict) or a batch of n (a list) to /v1/dispatch; ok when every state has its answer."""
        import httpx
        t = time.perf_counter()
        try:
            r = client.post(url + "/v1/dispatch", json=body)
            ok = r.status_code == 200 and (len(r.json()) == n if isinstance(body, list) else "task" in r.json())
            own = server_ms(r)
        except httpx.HTTPError:
            ok, own = False, None
        latency = 1000 * (time.perf_counter() - t)
        with self.lock:
            self.lat.append(latency)
            if own is not None:
                self.server.append(own)
            self.errors += 0 if ok else 1
            self.answered += n if ok else 0


def drive(target, clients: int) -> float:
    """Seconds for `clients` threads running target(k), k = 0 .. clients - 1, all to finish."""
    threads = [threading.Thread(target=target, args=(k,)) for k in range(clients)]
    t = time.perf_counter()
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    return time.perf_counter() - t


def steady_load(url: str, states: list[dict], seconds: float, rate: float, clients: int) -> tuple[Tally, float]:
    """(tally, seconds) of one state per request on a fixed schedule totalling `rate` requests/s for `seconds`,
    client k sending at k / rate + j * clients / rate; a late request goes at once, never skipped, so the
    latency includes queueing."""
    import httpx
    steady = Tally()
    t0 = time.perf_counter() + 0.1
    period = clients / rate                                   # s between one client's requests

    def steady_client(k):
        with httpx.Client(timeout=30) as client:
            j = 0
            while True:
                due = t0 + k / rate + j * period
                if due - t0 >= seconds:
                    return
                wait = due - time.perf_counter()
                if wait > 0:
                    time.sleep(wait)
                steady.post(client, url, states[(k + j * clients) % len(states)], 1)
                j += 1
    return steady, drive(steady_client, clients)


def burst_load(url: str, states: list[dict], bursts: int, batch: int, clients: int) -> tuple[Tally, float]:
    """(tally, seconds) of `bursts` batches of `batch` states, the clients sending theirs all at once."""
    import httpx
    burst = Tally()

    def burst_client(k):
        with httpx.Client(timeout=60) as client:
            for j in range(k, bursts, clients):
                lo = (j * batch) % len(states)
                burst.post(client, url, (states + states)[lo:lo + batch], batch)
    return burst, drive(burst_client, clients)


def count_logs(logs: Path) -> dict:
    """The decision logs the server wrote: files, how many were closed complete, decisions logged."""
    from ...audit import log_pattern, read_log
    logged = complete = files = 0
    for f in sorted(logs.glob(log_pattern("serve"))):
        summary = read_log(f)
        files += 1
        complete += summary["complete"]
        logged += summary["topics"].get("/decisions", 0)
    return {"logged": logged, "log_files": files, "log_files_complete": complete}


def serve_load(seconds: float = 60.0, rate: float = 200.0, clients: int = 8, bursts: int = 20, batch: int = 32,
               layout: Path = PAPER, promoted: Path | None = None, start_timeout: float = 180.0,
               full_batch: int = 4096, swap_seconds: float = 8.0, swap_rate: float = 100.0) -> dict:
    """Load test of `python -m pipeline serve`: a fresh copy of the layout and its promoted model in a
    temporary folder (so the derived artifacts are rebuilt as on a fresh clone, and nothing here is
    written to), the server in a subprocess on a free 127.0.0.1 port, `clients` threads with their own
    httpx client sending one state per request on a fixed schedule totalling `rate` requests/s for
    `seconds` (a late request goes at once, never skipped: the latency includes queueing), then `bursts`
    batches of `batch` states from all clients at once, then three batches of `full_batch` states and a
    promotion under `swap_rate` requests/s, the load running on for `swap_seconds` after it (swap.py). Then the server is stopped (SIGINT: it closes its
    log) and its decision logs are counted. Latencies are client-side, milliseconds."""
    import httpx
    promoted = Path(promoted or paths.promoted_dir(ROOT / "artifacts" / Path(layout).name))
    settings = load_settings(layout)
    grid = build_layout(Path(layout), settings)[0]
    with tempfile.TemporaryDirectory() as tmp:
        server, url, logs = start_server(Path(layout), promoted, Path(tmp))
        try:
            start_s = wait_healthy(server, url, start_timeout)
            states = contract_states(grid, settings, 1024)
            load_before = os.getloadavg()
            steady, steady_s = steady_load(url, states, seconds, rate, clients)
            burst, burst_s = burst_load(url, states, bursts, batch, clients)
            big = full_batches(url, states, full_batch)
            swap = promotion_under_load(url, Path(tmp) / "artifacts" / Path(layout).name, states,
                                        rate=swap_rate, after=swap_seconds, at=min(4.0, swap_seconds))
            health = httpx.get(url + "/v1/health", timeout=10).json()
            load_after = os.getloadavg()
        finally:
            stop_server(server)
        logged = count_logs(logs)

    def pct(lat, q):
        return round(float(np.percentile(lat, q)), 2) if lat else None
    return {"seconds": seconds, "rate": rate, "clients": clients, "server_start_s": round(start_s, 2),
            "requests": len(steady.lat), "achieved_rate": round(len(steady.lat) / steady_s, 1),
            "errors": steady.errors + burst.errors, "p50_ms": pct(steady.lat, 50), "p99_ms": pct(steady.lat, 99),
            "server_p50_ms": pct(steady.server, 50), "server_p99_ms": pct(steady.server, 99),
            "burst_batches": len(burst.lat), "batch": batch, "burst_p50_ms": pct(burst.lat, 50),
            "burst_p99_ms": pct(burst.lat, 99), "burst_states_per_s": round(burst.answered / burst_s, 1),
            "answered": steady.answered + burst.answered + big["n"] * big["repeats"] + swap["requests"] - swap["failed"],
            "served": health.get("decisions_served"), **logged, "full_batches": big, "promotion": swap,
            "load_before": [round(x, 2) for x in load_before], "load_after": [round(x, 2) for x in load_after]}


def serving(b: Bench | None = None, figures: dict | None = None, **kw) -> dict:
    """The service under load (serve_load), one row: steady-state latency, then the burst."""
    f = serve_load(**kw)
    big, swap = f["full_batches"], f["promotion"]
    show(f"serve {f['achieved_rate']:.0f} req/s, {f['clients']} clients",
         f"p50 {f['p50_ms']} ms", f"p99 {f['p99_ms']} ms, {f['errors']} errors", None,
         f"server-side p50 {f['server_p50_ms']} ms, p99 {f['server_p99_ms']} ms; burst of {f['burst_batches']} x "
         f"{f['batch']}: p50 {f['burst_p50_ms']} ms, {f['burst_states_per_s']} states/s; logged {f['logged']} / "
         f"answered {f['answered']}; load {f['load_before'][0]} -> {f['load_after'][0]}")
    show(f"serve {big['n']}-state batch", f"best {big['best_s']} s", f"median {big['median_s']} s", None,
         f"server-side best {big['server_best_s']} s, median {big['server_median_s']} s, {big['repeats']} batches")
    show("serve promotion at 100 req/s", f"new model in {swap['to_first_new_s']} s",
         f"{swap['failed']} failed", None, f"{swap['old_after_new']} answers from the old model after the new one's "
         f"first; promotion {swap['promote_s']} s (ONNX exports made ahead); {swap['requests']} requests")
    return f
