"""What a floor network reads of states (model.FloorNet.score_marks), built from the states themselves rather
than read off rendered images: the floor's static channels, the vehicle's cell, the pending slots, the other
vehicles' destinations and, for a network that reads attributes, each pending task's features at its slot.

Training's batches (core.batching) and dispatch's decisions (core.policy) both take this path, so a decision
scores a state exactly as evaluation scored it, and neither renders B x (5 + F) x h x w values it would only
read back at a few cells (on a 226 x 235 floor, 14 channels are 740,000 values a state).
"""
from __future__ import annotations

import numpy as np
import torch

from .states import Frame


def static_of(frame: Frame, device=None) -> torch.Tensor:
    """(1, 2, h, w) float32: the floor's obstacle and free channels, the same in every state of a layout."""
    return torch.from_numpy(frame.base).to(device, torch.float32).unsqueeze(0)


def state_marks(frame: Frame, vehicle: np.ndarray, pending: torch.Tensor, dest: torch.Tensor) -> tuple:
    """((B,) the vehicle's cell in the crop, (B, S) bool the pending slots, (B, S) float32 1.0 at the
    destinations' slots) of B states: `vehicle` (B,) flat cells of the planning grid, `pending` (B, P) and
    `dest` (B, D) int64 slot indices on one device (D may be 0; repeated indices mark a slot once)."""
    b, s, dev = len(vehicle), len(frame.pick), pending.device
    cells = torch.from_numpy(frame.crop_of_cell[np.asarray(vehicle)]).to(dev)
    mask = torch.zeros(b, s, dtype=torch.bool, device=dev).scatter_(1, pending, True)
    marks = torch.zeros(b, s, device=dev).scatter_(1, dest, 1.0)
    return cells, mask, marks


def slot_values(pending: torch.Tensor, values: torch.Tensor, n_slots: int) -> torch.Tensor:
    """(B, S, F) each pending task's values (B, P, F) at its slot, 0 at the slots not pending (a slot pending
    twice, as padding repeats one, holds the last of its rows)."""
    out = torch.zeros(len(pending), n_slots, values.shape[2], dtype=values.dtype, device=values.device)
    return out.scatter_(1, pending.unsqueeze(2).expand(-1, -1, values.shape[2]), values)
