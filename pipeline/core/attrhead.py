"""The attribute head of the fast and floor presets (ModelConfig.attributes): what a network adds to each
pending task's score from what the order and the vehicle carry.

A network that reads attributes takes its input with the five channels of core.states.render and, after them,
one channel per feature of core.attributes.FEATURES (render_features: each pending task's features at its
pick cell). The trunk never sees them; the head reads them at the pick cells and adds a score per task to the
network's own. Its last layer starts at zero, so a network that gains the head decides as it did before the
first step: a promoted model fine-tunes into one that reads attributes (stages/train.py).

Why a sum: the rule's upper levels are a lexicographic order over flags that the features carry (open, the
earliest at risk, the highest class), and among the tasks they leave the paper's rule decides, which the rest
of the network has learned; a score per task from the flags, large against the spread of the network's own
scores, puts the levels above it.
"""
from __future__ import annotations

import sys

import numpy as np
import torch
from torch import nn

from .attributes import FEATURES

N_FEATURES = len(FEATURES)
BASE_CHANNELS = 5         # core.states.CHANNELS: the rendered state without attributes
HEAD_STATES = 1024        # training states whose scores set the scale of a head added to a trained network


class AttributeHead(nn.Module):
    """(B, S, F) features of the scored tasks -> (B, S) scores added to the network's."""

    def __init__(self, hidden: int = 32):
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(N_FEATURES, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
                                 nn.Linear(hidden, 1))
        nn.init.zeros_(self.mlp[-1].weight)          # no effect at the start: the network decides as before
        nn.init.zeros_(self.mlp[-1].bias)
        # The scores' unit: the levels above the paper's must outweigh the spread of the network's own scores,
        # which a trained network puts in the hundreds; an optimiser's steps are about the same size whatever
        # the gradient, so the head's output is scaled to that spread (calibrate) rather than grown to it.
        self.register_buffer("scale", torch.ones(()))

        self._numpy = None            # (the last layer's version, weights, scale) in numpy, for inference
        self._last = [self.mlp[-1]]   # the last layer, in a list (not a submodule twice): its version is looked up a call

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        if self.training or torch.is_grad_enabled() or features.device.type != "cpu" or _exporting():
            return self.mlp(features).squeeze(-1) * self.scale
        return torch.from_numpy(self.infer(features.numpy()))

    def infer(self, features: np.ndarray) -> np.ndarray:
        """(..., P) float32 scores of features (..., P, F) float32, in numpy: inference on a few tasks, where three
        small products cost a fraction of torch's per-layer dispatch (the same scores as forward() to about 1e-5).
        The weights are copied once, and again after train(), load_state_dict() or a step (every optimiser's step
        bumps every weight's version; the last layer's stands for them all)."""
        last = self._last[0].weight._version
        if self._numpy is None or self._numpy[0] != last:
            layers = [m for m in self.mlp if isinstance(m, nn.Linear)]
            scale = float(self.scale)                   # folded into the last layer
            self._numpy = (last, [(m.weight.detach().numpy().T.copy(), m.bias.detach().numpy().copy())
                                  for m in layers[:-1]], layers[-1].weight.detach().numpy()[0] * np.float32(scale),
                           np.float32(float(layers[-1].bias.detach()) * scale))
        _, hidden, w_out, b_out = self._numpy
        y = features
        # (..., P, F) through np.dot as it is, in place after each product: few numpy calls, each of which costs
        # more than its arithmetic on a few tasks
        for w, b in hidden:
            y = np.dot(y, w)
            y += b
            np.maximum(y, 0, out=y)
        return np.dot(y, w_out) + b_out

    def train(self, mode: bool = True):
        self._numpy = None
        return super().train(mode)

    def sharing(self, other: "AttributeHead") -> "AttributeHead":
        """This head with `other`'s layers (the very modules) and a scale of its own: one head over several floors'
        networks, each in units of its own floor's scores (pretraining, core.pretrain.add_head)."""
        self.mlp = other.mlp
        self._last, self._numpy = [self.mlp[-1]], None
        return self

    def load_state_dict(self, *args, **kwargs):
        self._numpy = None
        return super().load_state_dict(*args, **kwargs)

    @torch.no_grad()
    def calibrate(self, scores: torch.Tensor, pending: torch.Tensor) -> float:
        """Set the scale to the median spread (largest less smallest) of the network's own scores (B, S) over
        each state's pending slots (B, P), at least 1; returns it. A network that gains the head calls it once,
        before the first step."""
        at = scores.gather(1, pending.to(scores.device))
        spread = float((at.max(1).values - at.min(1).values).median()) if len(at) else 1.0
        self.scale.fill_(max(1.0, spread))
        self._numpy = None                          # infer()'s copy folds the scale in
        return float(self.scale)


def _exporting() -> bool:
    """Whether the forward pass is being traced or exported (it must then run on torch's operators)."""
    onnx = sys.modules.get("torch.onnx")          # not imported: nothing is being exported (and importing costs 1 s)
    return torch.jit.is_tracing() or torch.compiler.is_compiling() or bool(onnx and onnx.is_in_onnx_export())


def slot_features(x: torch.Tensor, pick: torch.Tensor) -> torch.Tensor:
    """(B, S, F) the feature channels of a rendered input (B, 5 + F, h, w) at every slot's pick cell."""
    return x[:, BASE_CHANNELS:].flatten(2)[:, :, pick].transpose(1, 2)


def reads_attributes(net) -> bool:
    """Whether `net` takes the feature channels (a fast or floor network built with ModelConfig.attributes)."""
    return getattr(net, "attribute_head", None) is not None


def train_head_alone(net, scores: torch.Tensor, pending: torch.Tensor) -> float:
    """Leave only the attribute head of `net` to train, its scale calibrated on the network's own scores (B, S) of
    some training states with their pending slots (B, P); returns the scale. For a trained network that gains the
    head: the rest of it already decides the paper's rule, and kept as it is, it decides every state without
    attributes as before (the head adds the same score to every task of such a state)."""
    only_the_head_trains(net)
    return net.attribute_head.calibrate(scores, pending)


def only_the_head_trains(net, head: bool = True) -> None:
    """Leave only the attribute head of `net` to train (`head` False: all of it but the head)."""
    for name, p in net.named_parameters():
        p.requires_grad_(name.startswith("attribute_head.") == head)
