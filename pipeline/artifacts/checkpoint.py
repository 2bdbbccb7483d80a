"""A training run's checkpoint file: the loop saves after every epoch and loads to resume."""
from __future__ import annotations

from pathlib import Path

from .atomic import save_torch


class Checkpoint:
    """A training run's checkpoint file: the loop saves after every epoch and loads to resume."""

    def __init__(self, path: Path):
        self.path = Path(path)

    def load(self) -> dict | None:
        import torch
        if not self.path.exists():
            return None
        return torch.load(self.path, weights_only=True, map_location="cpu")   # the RNG state must stay on the CPU

    def save(self, state: dict) -> None:
        save_torch(state, self.path)

    def __str__(self) -> str:
        return str(self.path)
