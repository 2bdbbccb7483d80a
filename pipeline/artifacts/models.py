"""A model file: the weights and what it takes to rebuild the network around them (its ModelConfig)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .atomic import save_torch


def save_model(net, cfg, path: Path, extra: dict) -> None:
    """Weights and what is needed to rebuild the network; loadable with torch.load(weights_only=True)."""
    weights = {k: v.cpu() for k, v in net.state_dict().items()}       # loadable on a machine without a GPU
    save_torch({"model": weights, "model_config": cfg.to_dict(), **extra}, path)


def load_model(path: Path, grid, regions: np.ndarray, frame):
    """(network in eval mode, its ModelConfig, the saved dict) from a model file."""
    import torch

    from ..core.learn import build_net
    from ..core.model import ModelConfig
    state = torch.load(path, weights_only=True, map_location="cpu")
    raw = dict(state["model_config"])
    raw["dilations"] = tuple(raw["dilations"])
    if "group_norm" in raw:                       # models saved with the earlier boolean `group_norm`
        raw["norm"] = "group" if raw.pop("group_norm") else "joint"
    cfg = ModelConfig(**raw)
    net = build_net(grid, regions, frame, cfg)
    net.load_state_dict(state["model"])
    net.eval()
    return net, cfg, state
