"""The one home of every artifact: its path, how it is loaded and saved, and the model card.

Everything a run produces for a layout lives under artifacts/<layout folder name>/, each name spelled
once, in paths.py:
    layout.npz           planning grid, pick cells, path distances (ingest; core.distances.DistTable)
    segment.npz          aisle regions (segment)
    scenarios/<s>-{train,test}.npz   labelled states (scenarios)
    train/<s>/{checkpoint.pt, model.pt}   (train)
    eval/<s>.json        metrics with their provenance (evaluate)
    eval/chunks/<s>-<key>/<i>.npz   an unfinished evaluation's decisions, chunk by chunk (evaluate, gate)
    promoted/{model-<s>.pt, card.json}, promoted.prev/   (gate; promote --rollback swaps them)
    gate.json, stamps.json, report/, logs/, sim/, retrain/, propose/

One module a concept: paths.py (every name above), atomic.py (write to a temporary name, then rename, so a
reader never sees half a file), npz.py (the .npz codecs), models.py (a model file and the network rebuilt
from it), provenance.py (the SHA-256s metrics and cards carry), chunks.py (a resumable evaluation),
checkpoint.py, onnx_cache.py (the one cache outside artifacts/, shared by every layout), lock.py (one run
per layout), begin.py (a run's start: folder, settings, log); then the promoted folder (promotion.py), its
card (card.py), the policy as serve and sim load it (policy.py) and figures (figures.py).

The package's modules import from those files, so that the code hash of a stage (audit.codehash) covers
what it uses; the names below are re-exported for the tests and other callers of `pipeline.artifacts`.
"""
from __future__ import annotations

from .atomic import read_json, save_torch, write_bytes, write_json, write_text
from .checkpoint import Checkpoint
from .chunks import EvalChunks
from .lock import layout_lock
from .models import load_model, save_model
from .npz import NPZ_CHUNK, layout_grid, load_layout, load_regions, load_states, save_layout, save_npz, save_regions
from .onnx_cache import OnnxCache
from .paths import CARD, LOCK, LOCK_HOLDER, artifacts_of, need
from .provenance import changed_inputs, eval_code_sha256, layout_fingerprint, provenance, task_ids_sha256

__all__ = ["CARD", "Checkpoint", "EvalChunks", "LOCK", "LOCK_HOLDER", "NPZ_CHUNK", "OnnxCache", "artifacts_of",
           "changed_inputs", "eval_code_sha256", "layout_fingerprint", "layout_grid", "layout_lock", "load_layout",
           "load_model", "load_regions", "load_states", "need", "provenance", "read_json", "save_layout",
           "save_model", "save_npz", "save_regions", "save_torch", "task_ids_sha256", "write_bytes", "write_json",
           "write_text"]
