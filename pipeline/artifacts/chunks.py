"""An evaluation's finished chunks, so that a killed evaluate or gate resumes from them."""
from __future__ import annotations

import hashlib
import json
import shutil
import zipfile
from pathlib import Path

import numpy as np

from . import paths
from .npz import save_npz
from .provenance import provenance


class EvalChunks:
    """The finished chunks of one evaluation (core.metrics.evaluate_model), so that a killed evaluate or
    gate resumes from them: eval/chunks/<scenario>-<key>/<i>.npz holding that chunk's decisions (chosen,
    chosen_all), each written atomically. The key is a SHA-256 over everything that decides them (the
    model's weights, layout.npz, segment.npz, the seed, the number of states, the scenario, the device and
    the evaluation code), so a changed model, layout, setting or code never reuses another run's chunks."""

    def __init__(self, out: Path, scenario, model: Path, settings, device="cpu"):
        from ..audit import sha256_file
        parts = {**provenance(out, model, settings), "segment_npz_sha256": sha256_file(paths.segment_npz(out)),
                 "states": settings.gate.eval_states, "scenario": str(scenario), "device": str(device)}
        key = hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()[:16]
        self.scenario = scenario.name
        self.dir = paths.eval_chunks(out) / f"{scenario.name}-{key}"

    def done(self) -> int:
        """How many chunks earlier runs finished."""
        return len(list(self.dir.glob("*.npz"))) if self.dir.is_dir() else 0

    def resuming(self) -> str | None:
        """The sentence a resumed run logs (None: nothing to resume from)."""
        done = self.done()
        return f"resuming {self.scenario} from {done} chunks already evaluated in {self.dir}" if done else None

    def get(self, i: int):
        try:
            with np.load(self.dir / f"{i}.npz", allow_pickle=False) as z:
                return z["chosen"], z["chosen_all"]
        except (OSError, ValueError, KeyError, zipfile.BadZipFile):     # not there, or not whole: measure it again
            return None

    def put(self, i: int, chosen: np.ndarray, chosen_all: np.ndarray) -> None:
        self.dir.mkdir(parents=True, exist_ok=True)
        save_npz(self.dir / f"{i}.npz", {"chosen": chosen, "chosen_all": chosen_all})

    def clear(self) -> None:
        """Once the results are written: the chunks are in them."""
        shutil.rmtree(self.dir, ignore_errors=True)

    def __str__(self) -> str:
        return str(self.dir)


def resumed_chunks(out: Path, scenario, model: Path, settings, device, log, say=None) -> EvalChunks:
    """The chunks of one evaluation of `model` (evaluate's and gate's), and the run's word on what it resumes
    from: on the audit log's /log, and through say(sentence) when given (a printed line)."""
    chunks = EvalChunks(out, scenario, model, settings, device)
    if (said := chunks.resuming()) is not None:
        log.info(said)
        if say is not None:
            say(said)
    return chunks
