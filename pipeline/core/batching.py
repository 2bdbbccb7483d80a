"""Labelled states a batch at a time: `Batchable` holds a set's states and oracle labels and renders only
the batch asked for (images or single-cell marks), `batchable` labels drawn states, and `batches` is one
epoch's batch order (the training loop's, core.learn.train_scenario).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from .grid import Layout
from .oracle import oracle_ranking
from .states import Frame, States, render


@dataclass
class Batchable:
    """Labelled states, rendered only a batch at a time: memory grows with the states, not with the
    states x the floor's cells (a (N, 5, h, w) tensor of 32,000 states of a 60,000-cell floor is 9.6 GB)."""
    frame: Frame
    vehicle: torch.Tensor    # (N,) flat cell in the full planning grid
    pending: torch.Tensor    # (N, P) slot indices
    dest: torch.Tensor       # (N, V-1) slot indices
    mask: torch.Tensor       # (N, S) bool, True at pending slots
    y: torch.Tensor          # (N,) oracle slot
    order: torch.Tensor      # (N, P) the pending slots in the oracle's order (order[:, 0] == y)
    # (N, P) float32 path distance from the vehicle's cell to each pending slot (as `pending`), over the
    # floor's largest finite distance: the distance head's target (train.distance_aux); None without it
    dist: torch.Tensor | None = None
    # (N, P) int64 beside `order`: equal numbers mark tasks the rule ranks exactly equal (oracle.key_groups),
    # for the ranked loss with train.ties "any"; None: no ties known (each choice its own)
    ties: torch.Tensor | None = None

    def __len__(self) -> int:
        return len(self.y)

    def images(self, idx) -> torch.Tensor:
        """(B, 5, h, w) uint8 rendered states `idx` (a tensor of indices or a slice), on the mask's device."""
        v, p, d = (a[idx].cpu().numpy() for a in (self.vehicle, self.pending, self.dest))
        return torch.from_numpy(render(self.frame, v, p, d)).to(self.mask.device)

    def marks(self, idx) -> tuple:
        """What a network that reads single-cell marks takes from the rendered states `idx` (model.FloorNet's
        score_marks): the floor's static channels, the vehicle's crop cell, the pending mask, the
        destination marks at the pick cells; the same values as reading them off images(idx)."""
        dev = self.mask.device
        static = torch.from_numpy(self.frame.base).to(dev, torch.float32).unsqueeze(0)           # (1, 2, h, w)
        vehicle = torch.from_numpy(self.frame.crop_of_cell[self.vehicle[idx].cpu().numpy()]).to(dev)
        dest = torch.zeros(self.mask[idx].shape, device=dev).scatter_(1, self.dest[idx].to(dev), 1.0)
        return static, vehicle, self.mask[idx], dest

    def scores(self, net, idx) -> torch.Tensor:
        """(B, S) the network's scores of the states `idx`: from their marks where the network reads only
        those (no B x 5 x h x w images), else from the rendered images."""
        if hasattr(net, "score_marks"):
            return net.score_marks(*self.marks(idx))
        return net(self.images(idx).float())

    def scores_distances(self, net, idx) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(scores (B, S), the distance head's predictions (B, P) and their targets (B, P), both at the
        `pending` slots of the states `idx`): for a FloorNet with the distance head and data with `dist`."""
        scores, pred = net.score_marks(*self.marks(idx), distances=True)
        return scores, pred.gather(1, self.pending[idx].to(pred.device)), self.dist[idx]

    @property
    def x(self) -> torch.Tensor:
        """Every state rendered: for small sets only."""
        return self.images(slice(None))

    def subset(self, idx) -> "Batchable":
        """The states `idx` (indices, repeats allowed, or a slice)."""
        return Batchable(self.frame, self.vehicle[idx], self.pending[idx], self.dest[idx],
                         self.mask[idx], self.y[idx], self.order[idx],
                         None if self.dist is None else self.dist[idx], None if self.ties is None else self.ties[idx])

    def to(self, device) -> "Batchable":
        return Batchable(self.frame, self.vehicle, self.pending, self.dest,
                         self.mask.to(device), self.y.to(device), self.order.to(device),
                         None if self.dist is None else self.dist.to(device),
                         None if self.ties is None else self.ties.to(device))


def batchable(frame: Frame, states: States, grid: Layout, dist_scale: float | None = None) -> Batchable:
    """The states with their oracle labels; with `dist_scale` (metres), also their distance targets (Batchable.dist):
    only the (N, P) entries of the distance table that the states' vehicles and pending slots read."""
    dist = None
    if dist_scale:
        dist = torch.from_numpy(grid.dist[states.pending, states.vehicle[:, None]] / np.float32(dist_scale))
    mask = torch.zeros(len(states), len(grid.task_ids), dtype=torch.bool)
    mask[torch.arange(len(states))[:, None], torch.from_numpy(states.pending)] = True
    n_aisles = len(grid.aisle_names)
    order, ties = oracle_ranking(grid.dist, grid.task_aisle, n_aisles, states.vehicle, states.pending, states.dest)
    return Batchable(frame, torch.from_numpy(states.vehicle), torch.from_numpy(states.pending),
                     torch.from_numpy(states.dest), mask, torch.from_numpy(states.oracle.astype(np.int64)),
                     torch.from_numpy(order.astype(np.int64)), dist, torch.from_numpy(ties))


def batches(parts: list[Batchable], batch: int, steps: int, gen: torch.Generator) -> list[tuple[int, torch.Tensor]]:
    """(part, state indices) of each step of an epoch: one part is the plain shuffled order of its states
    (the batch order of a run before per-batch mixes, unchanged); several are each shuffled and cut into
    batches, and the batches of all parts are shuffled together (at most `steps` in all)."""
    if len(parts) == 1:
        order = torch.randperm(len(parts[0]), generator=gen)
        return [(0, order[i * batch:(i + 1) * batch]) for i in range(steps)]
    out = []
    for j, p in enumerate(parts):
        order = torch.randperm(len(p), generator=gen)
        out += [(j, order[i:i + batch]) for i in range(0, len(p) - batch + 1, batch)]
    return [out[i] for i in torch.randperm(len(out), generator=gen)[:steps].tolist()]
