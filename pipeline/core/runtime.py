"""A single state's forward pass through ONNX Runtime: the network exported once, in memory.

Why: at batch 1 the eager network spends most of a decision dispatching its few dozen small ops from
Python, one at a time; ONNX Runtime runs the same graph from C++ with its own fused CPU kernels
(`make bench`'s decide rows time both, and docs/experiments.md#decision-time says what was tried).
The export is torch's own, `torch.onnx.export(dynamo=True)` (torch.export underneath); nothing here
writes a file: a caller may pass a `store` (artifacts.OnnxCache) that keeps exports between processes.
Batches stay on the eager network, whose per-op cost is spread over the batch, except where a caller asks
for `for_batches` (the service: a graph with a free batch axis, run from several threads at once).

The floor preset is not exported: the number of slots it scores follows the state's pending count
(a data-dependent shape), and it keeps its floor's features between calls anyway.
"""
from __future__ import annotations

import contextlib
import hashlib
import logging
import warnings

import numpy as np
import torch
from torch import nn

# Scores of the exported graph against the eager network's on the example state: float32 sums in
# another order, so equal to a few units in the last place of scores of order 1e2.
RTOL, ATOL = 1e-4, 1e-4
# The export takes seconds and the session milliseconds, so the exported models are kept for the
# process, keyed by content (`fingerprint`): the service's model swap, the simulator's seeds and the
# tests load the same networks again and again.
_EXPORTED: dict[str, bytes] = {}


class OnnxNet:
    """Callable as the network on states of one shape: (1, 5, h, w) float32 -> (1, S) scores."""

    def __init__(self, model: bytes, threads: int):
        import onnxruntime as ort
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads        # as torch's own setting (bench: 1, one core per decision)
        opts.inter_op_num_threads = 1              # one graph, run in order: no parallel branches to feed
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        self.session = ort.InferenceSession(model, opts, providers=["CPUExecutionProvider"])
        self.input = self.session.get_inputs()[0].name

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        x = np.ascontiguousarray(x.numpy(), dtype=np.float32)
        return torch.from_numpy(self.session.run(None, {self.input: x})[0])


def fingerprint(net: nn.Module, example: torch.Tensor) -> str:
    """SHA-256 of what the exported graph depends on: the modules as printed (their kinds, kernel sizes,
    dilations, strides), every parameter and buffer, and the input's shape and dtype."""
    h = hashlib.sha256(f"{type(net).__qualname__}\n{net}\n{tuple(example.shape)} {example.dtype}".encode())
    for name, t in net.state_dict().items():
        h.update(f"{name} {tuple(t.shape)} {t.dtype}".encode())
        h.update(t.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def store_key(net_fingerprint: str) -> str:
    """The key of an export in a store kept between processes: the network's fingerprint and the versions
    of what made the export (another torch or onnxscript may export another graph)."""
    import onnxscript
    return hashlib.sha256(f"{net_fingerprint} torch {torch.__version__} onnxscript "
                          f"{onnxscript.__version__}".encode()).hexdigest()


# The batch axis of `for_batches`' graph: its example has 2 states (torch.export specialises a size of 1).
BATCH = torch.export.Dim("batch", min=1, max=1 << 16)


def export_key(net: nn.Module, example: torch.Tensor, batch_axis: bool) -> str:
    """The process's key of an export: the fingerprint, and whether the graph has the batch axis."""
    return fingerprint(net, example) + (" batch axis" if batch_axis else "")


@contextlib.contextmanager
def quiet_exporter():
    """The exporter's notices off for the export: that torchvision is not installed (its operators are not
    ours) and torch's own deprecation warnings, a dozen lines in a user's log for every promotion."""
    logger = logging.getLogger("torch.onnx")
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)
            yield
    finally:
        logger.setLevel(level)


def exported(net: nn.Module, example: torch.Tensor, store=None, batch_axis: bool = False) -> bytes:
    """The ONNX model (serialised) of `net` in eval mode for inputs of `example`'s shape, or of any number of
    states with `batch_axis` (then `example` holds 2 states). `store`, when given, has get(key) -> bytes |
    None and put(key, bytes) (artifacts.OnnxCache): an export it holds is taken from it, a new one is put in it."""
    net.eval()
    key = export_key(net, example, batch_axis)
    if key not in _EXPORTED:
        kept = store.get(store_key(key)) if store is not None else None
        if kept is None:
            with quiet_exporter():
                program = torch.onnx.export(net, (example,), dynamo=True, verbose=False, external_data=False,
                                            dynamic_shapes=({0: BATCH},) if batch_axis else None)
            kept = program.model_proto.SerializeToString()
            if store is not None:
                store.put(store_key(key), kept)
        _EXPORTED[key] = kept
    return _EXPORTED[key]


def for_one(net: nn.Module, example: torch.Tensor, store=None) -> OnnxNet | nn.Module:
    """`net` as an ONNX Runtime session for single states of `example`'s shape (1, 5, h, w); `net` itself
    for the floor preset (see the module docstring) or when the session's scores on `example` differ
    from the network's beyond RTOL / ATOL (an exporter fault must not change a decision). A stored
    export that ONNX Runtime cannot load (a damaged file) is exported again and stored anew."""
    return _checked(net, example, store, False)


def for_batches(net: nn.Module, example: torch.Tensor, store=None) -> OnnxNet | nn.Module:
    """As `for_one`, for any number of states of `example`'s shape (2, 5, h, w) at once; one thread per
    session run, so that several threads can run passes side by side."""
    return _checked(net, example, store, True)


def _checked(net: nn.Module, example: torch.Tensor, store, batch_axis: bool) -> OnnxNet | nn.Module:
    if hasattr(net, "score_marks"):                # FloorNet
        return net
    threads = 1 if batch_axis else torch.get_num_threads()
    try:
        fast = OnnxNet(exported(net, example, store, batch_axis), threads)
    except Exception:                              # onnxruntime's own errors: a store's damaged file
        if store is None:
            raise
        key = export_key(net, example, batch_axis)
        _EXPORTED.pop(key, None)
        fresh = exported(net, example, None, batch_axis)
        store.put(store_key(key), fresh)
        fast = OnnxNet(fresh, threads)
    with torch.inference_mode():
        same = torch.allclose(fast(example), net(example), rtol=RTOL, atol=ATOL)
    return fast if same else net
