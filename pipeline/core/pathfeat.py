"""The floor preset's path-distance input (ModelConfig.path_distance): what the rule's second key, the path from
the deciding vehicle to each pending slot, looks like to the scorer.

The rule keeps the aisles with the fewest other vehicles heading to them, then takes the nearest task by path
(core.oracle). FloorNet's pair vector already carries the first key (the slot's aisle count, its excess over
the least, and whether it is the least); with path_distance it also carries three terms of the second:
- the path in metres over PATH_METRES, a fixed scale, so that a distance reads the same on every floor;
- its excess over the least path among the pending slots the aisle term leaves (those in an aisle of the
  fewest destinations), over PATH_METRES;
- 1 where it is that least (exact ties: every tied slot, and the slot order decides, as the rule's does).

The table is the layout's own (core.distances.DistTable, computed by ingest), kept as buffers of this floor's
network that are not persistent: a model file or a pretrained state dict never carries it (it is the floor's,
as the pick cells are), and the network built for any floor reads that floor's table. The codes are shared
with the layout's table, not copied. A decision adds about a dozen small tensor operations to the scorer's.
"""
from __future__ import annotations

import numpy as np
import torch
from torch import nn

PATH_METRES = 32.0      # a path of this many metres reads 1.0
PATH_TERMS = 3          # the terms PathTerms adds to each pair


def crop_table(dist, crop_of_cell: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """(codes (S, A), the table's column of each crop cell (h*w,), -1 off the area, unit) of a DistTable over a
    frame's crop (states.Frame.crop_of_cell: its (H*W,) crop index, -1 outside; crop order is the grid's)."""
    cells = np.flatnonzero(crop_of_cell >= 0)                 # (h*w,) full-grid flat cells in crop order
    return dist.codes, dist.cols[cells], dist.unit


class PathTerms(nn.Module):
    """(vehicle (B,) crop cells, slots (B, k), valid (B, k), near (B, k)) -> (B, k, PATH_TERMS) float32: the terms
    of the module docstring. `near`: the slots the aisle term leaves; `valid`: the pending ones."""

    def __init__(self, table: tuple | None):
        super().__init__()
        if table is None:
            raise ValueError("model path_distance: no path table given; expected the layout's (learn.build_net)")
        codes, cols, unit = table
        # uint16 codes, multiples of `unit` metres (distances.UNREACHED for no path), or float32 metres with unit
        # 0.0 (a layout.npz of before the compact table); torch indexes and converts uint16 as they are
        self.unit = float(unit) or 1.0
        self.register_buffer("codes", torch.from_numpy(np.ascontiguousarray(codes)), persistent=False)   # (S, A)
        self.register_buffer("cols", torch.as_tensor(cols, dtype=torch.long), persistent=False)          # (h*w,)

    def metres(self, vehicle: torch.Tensor, slots: torch.Tensor, scale: float = 1.0) -> torch.Tensor:
        """(B, k) float32 path metres (times `scale`) from each vehicle's crop cell (on the area: a column >= 0) to its
        slots. In float32 throughout: within a last bit of DistTable's metres, which it rounds from float64, so
        that equal codes stay equal and unequal ones (a unit, >= a millimetre, apart) keep the oracle's order."""
        return self.codes[slots, self.cols[vehicle].unsqueeze(1)].float() * (self.unit * scale)

    def forward(self, vehicle, slots, valid, near):
        # few operations: a decision runs this once per state, and each small operation costs about the same
        d = self.metres(vehicle, slots, 1.0 / PATH_METRES)       # (B, k); 1/32 a power of two: order and ties kept
        keep = valid & near
        # the least of the kept; a batch row with no pending slot (no kept one) gets a finite stand-in
        least = torch.where(keep, d, float("inf")).amin(1, keepdim=True).clamp_max(1e6)    # (B, 1)
        return torch.stack([d, d - least, (d == least).logical_and_(keep).float()], 2)
