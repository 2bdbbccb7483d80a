"""Two phases of the load test (`bench --serve`, load.serve_load) that follow its steady load and bursts:

- a promotion under load: single states at a steady rate while a new model (the promoted weights with a
  small perturbation, so new bytes and new exports, and nearly the same decisions) is promoted into the
  server's artifacts as gate promotes (`promote_exported`: the ONNX exports made ahead, then the renames);
  the seconds from the promotion's last rename to the first answer of the new model, the failures, and the answers from the old model among requests sent
  after the new model's first answer (the goal: none);
- full batches: a few batches of `n` states one after the other, their wall time at the client and the
  service's own (its Server-Timing header).
"""
from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np

from ...artifacts import paths
from ...artifacts.policy import promote_exported
from ...artifacts.promotion import read_card


def server_ms(response) -> float | None:
    """The service's own milliseconds from `Server-Timing: app;dur=<ms>` (serve/app.py, ServerTiming)."""
    for part in response.headers.get("server-timing", "").split(","):
        name, _, dur = part.strip().partition(";dur=")
        if name == "app" and dur:
            return float(dur)
    return None


def perturbed_model(promoted: Path, out: Path, seed: int = 0) -> dict[str, Path]:
    """Copies of the promoted model files with every float weight moved by about 1e-4 of its scale. Each file
    draws the same noise (the generator seeded anew), so that the scenarios of a shared model (train.share)
    keep one set of weights between them, as a training writes them: one export each, not one per scenario."""
    import torch
    card, models = read_card(promoted), {}
    out.mkdir(parents=True, exist_ok=True)
    for name in card["scenarios"]:
        gen = torch.Generator().manual_seed(seed)
        saved = torch.load(paths.scenario_model(promoted, name), weights_only=False)
        saved["model"] = {k: v + 1e-4 * v.abs().mean() * torch.randn(v.shape, generator=gen)
                          if v.is_floating_point() else v for k, v in saved["model"].items()}
        models[name] = paths.scenario_model(out, name)
        torch.save(saved, models[name])
    return models


def promotion_under_load(url: str, art: Path, states: list[dict], rate: float = 100.0, after: float = 8.0,
                         at: float = 4.0, clients: int = 4) -> dict:
    """Single states at `rate` requests/s from `clients` threads until `after` seconds past the promotion;
    `at` seconds in, the perturbed model is promoted into `art` (the server's artifacts folder of the
    layout; promote_exported makes its ONNX exports first, which takes seconds, so the load runs on meanwhile)."""
    import httpx
    old = read_card(paths.promoted_dir(art))
    models = perturbed_model(paths.promoted_dir(art), art.parent / "perturbed")
    records, lock, promoted_at = [], threading.Lock(), {}
    t0 = time.perf_counter() + 0.1
    period = clients / rate

    def client_loop(k):
        with httpx.Client(timeout=30) as client:
            j = 0
            while "t" not in promoted_at or time.perf_counter() < promoted_at["t"] + after:
                due = t0 + k / rate + j * period
                time.sleep(max(0.0, due - time.perf_counter()))
                sent = time.perf_counter()
                try:
                    r = client.post(url + "/v1/dispatch", json=states[(k + j * clients) % len(states)])
                    sha = r.json().get("model_sha256") if r.status_code == 200 else None
                except httpx.HTTPError:
                    sha = None
                with lock:
                    records.append((sent, time.perf_counter(), sha))
                j += 1

    def promoter():
        time.sleep(max(0.0, t0 + at - time.perf_counter()))
        begun = time.perf_counter()
        try:
            promote_exported(art, models, {k: v for k, v in old.items() if k != "weights"})
        finally:                                       # the clients stop `after` s from here, promoted or not
            promoted_at["t"], promoted_at["promote_s"] = time.perf_counter(), time.perf_counter() - begun
    threads = [threading.Thread(target=client_loop, args=(k,)) for k in range(clients)]
    threads.append(threading.Thread(target=promoter))
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    new = set(read_card(paths.promoted_dir(art))["weights"].values())
    first_new = min((done for _, done, sha in records if sha in new), default=None)
    late_old = sum(1 for sent, _, sha in records if first_new is not None and sent > first_new and sha not in new)
    return {"requests": len(records), "failed": sum(sha is None for *_, sha in records),
            "promote_s": round(promoted_at["promote_s"], 2),
            "to_first_new_s": None if first_new is None else round(first_new - promoted_at["t"], 3),
            "old_after_new": late_old, "card": str(paths.promoted_card(art))}


def full_batches(url: str, states: list[dict], n: int = 4096, repeats: int = 3) -> dict:
    """`repeats` batches of `n` states one after the other: client and server seconds, best and median."""
    import httpx
    body = (states * (n // len(states) + 1))[:n]
    wall, server = [], []
    with httpx.Client(timeout=120) as client:
        for _ in range(repeats):
            t = time.perf_counter()
            r = client.post(url + "/v1/dispatch", json=body)
            wall.append(time.perf_counter() - t)
            if r.status_code != 200 or len(r.json()) != n:
                raise RuntimeError(f"a {n}-state batch got {r.status_code}: {r.text[:200]}")
            server.append(server_ms(r) / 1000)
    return {"n": n, "repeats": repeats, "best_s": round(min(wall), 3), "median_s": round(float(np.median(wall)), 3),
            "server_best_s": round(min(server), 3), "server_median_s": round(float(np.median(server)), 3)}
