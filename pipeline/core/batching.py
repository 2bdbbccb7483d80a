"""Labelled states a batch at a time: `Batchable` holds a set's states and oracle labels and renders only
the batch asked for (images or single-cell marks), `batchable` labels drawn states, and `batches` is one
epoch's batch order (the training loop's, core.learn.train_scenario).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from .attrhead import reads_attributes
from .attributes import PLAIN
from .grid import Layout
from .marks import slot_values, state_marks, static_of
from .oracle import aisle_counts, oracle_ranking
from .policy import Requests
from .states import Frame, States, render, render_features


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
    # (N, P, F) float32 beside `pending`: each task's attribute features (core.attributes.Hierarchy.features),
    # for a network that reads them; None: states without attributes (every task core.attributes.PLAIN)
    features: torch.Tensor | None = None

    def __len__(self) -> int:
        return len(self.y)

    def images(self, idx, features: bool = False) -> torch.Tensor:
        """(B, 5, h, w) uint8 rendered states `idx` (a tensor of indices or a slice), on the mask's device; with
        `features`, (B, 5 + F, h, w) float32 with the tasks' attribute features after the five channels."""
        v, p, d = (a[idx].cpu().numpy() for a in (self.vehicle, self.pending, self.dest))
        x = torch.from_numpy(render(self.frame, v, p, d)).to(self.mask.device)
        if not features:
            return x
        extra = torch.from_numpy(render_features(self.frame, p, self.task_features(idx).cpu().numpy()))
        return torch.cat([x.float(), extra.to(x.device)], 1)

    def task_features(self, idx) -> torch.Tensor:
        """(B, P, F) the attribute features of the states `idx` (PLAIN for every task without them)."""
        if self.features is not None:
            return self.features[idx]
        p = self.pending[idx]
        return torch.tensor(PLAIN, dtype=torch.float32).expand(*p.shape, len(PLAIN))

    def slot_features(self, idx) -> torch.Tensor:
        """(B, S, F) the attribute features at every slot of the states `idx` (0 at slots not pending)."""
        dev = self.mask.device
        return slot_values(self.pending[idx].to(dev), self.task_features(idx).to(dev), self.mask.shape[1])

    def marks(self, idx) -> tuple:
        """What a network that reads single-cell marks takes from the rendered states `idx` (model.FloorNet's
        score_marks): the floor's static channels, the vehicle's crop cell, the pending mask, the
        destination marks at the pick cells; the same values as reading them off images(idx) (core.marks)."""
        dev = self.mask.device
        return (static_of(self.frame, dev),
                *state_marks(self.frame, self.vehicle[idx].cpu().numpy(), self.pending[idx].to(dev),
                             self.dest[idx].to(dev)))

    def scores(self, net, idx) -> torch.Tensor:
        """(B, S) the network's scores of the states `idx`: from their marks where the network reads only
        those (no B x 5 x h x w images), else from the rendered images."""
        reads = reads_attributes(net)
        if hasattr(net, "score_marks"):
            return net.score_marks(*self.marks(idx), features=self.slot_features(idx) if reads else None)
        return net(self.images(idx, reads).float())

    def scores_distances(self, net, idx) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(scores (B, S), the distance head's predictions (B, P) and their targets (B, P), both at the
        `pending` slots of the states `idx`): for a FloorNet with the distance head and data with `dist`."""
        scores, pred = net.score_marks(*self.marks(idx), distances=True,
                                       features=self.slot_features(idx) if reads_attributes(net) else None)
        return scores, pred.gather(1, self.pending[idx].to(pred.device)), self.dist[idx]

    @property
    def x(self) -> torch.Tensor:
        """Every state rendered: for small sets only."""
        return self.images(slice(None))

    def subset(self, idx) -> "Batchable":
        """The states `idx` (indices, repeats allowed, or a slice)."""
        return Batchable(self.frame, self.vehicle[idx], self.pending[idx], self.dest[idx],
                         self.mask[idx], self.y[idx], self.order[idx],
                         None if self.dist is None else self.dist[idx], None if self.ties is None else self.ties[idx],
                         None if self.features is None else self.features[idx])

    def to(self, device) -> "Batchable":
        return Batchable(self.frame, self.vehicle, self.pending, self.dest,
                         self.mask.to(device), self.y.to(device), self.order.to(device),
                         None if self.dist is None else self.dist.to(device),
                         None if self.ties is None else self.ties.to(device),
                         None if self.features is None else self.features.to(device))


def batchable(frame: Frame, states: States, grid: Layout, dist_scale: float | None = None,
              attributes: tuple | None = None) -> Batchable:
    """The states with their oracle labels; with `dist_scale` (metres), also their distance targets (Batchable.dist):
    only the (N, P) entries of the distance table that the states' vehicles and pending slots read. With
    `attributes`, (core.attributes.Hierarchy, the states' core.attributes.Attributes): their features, and
    labels by the extended rule's whole order (Hierarchy.ranking) instead of the paper's."""
    dist = None
    if dist_scale:
        dist = torch.from_numpy(grid.dist[states.pending, states.vehicle[:, None]] / np.float32(dist_scale))
    mask = torch.zeros(len(states), len(grid.task_ids), dtype=torch.bool)
    mask[torch.arange(len(states))[:, None], torch.from_numpy(states.pending)] = True
    n_aisles = len(grid.aisle_names)
    features = None
    if attributes is None:
        order, ties = oracle_ranking(grid.dist, grid.task_aisle, n_aisles, states.vehicle, states.pending, states.dest)
    else:
        rule, attrs = attributes
        req = Requests(states.vehicle, states.pending, np.full(len(states), states.pending.shape[1]),
                       aisle_counts(grid.task_aisle, states.dest, n_aisles), [], attrs)
        order, ties = rule.ranking(req)
        features = torch.from_numpy(rule.features(req))
    return Batchable(frame, torch.from_numpy(states.vehicle), torch.from_numpy(states.pending),
                     torch.from_numpy(states.dest), mask, torch.from_numpy(order[:, 0].astype(np.int64)),
                     torch.from_numpy(order.astype(np.int64)), dist, torch.from_numpy(ties), features)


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
