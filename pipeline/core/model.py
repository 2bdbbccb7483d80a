"""The highway networks: the paper's architecture, and a fast default that keeps its highway layers.

A highway layer (Srivastava et al., 2015): y = H(x) * T(x) + x * (1 - T(x)), H a ReLU conv, T a
sigmoid conv whose bias starts negative so each layer first carries its input through.

Presets
- `paper`: five highway modules, each five 3x3x64 highway conv layers and a 3x3x64 stride-2 conv that
  halves the spatial size; a 3x3x128 conv; two fully connected layers of 2048; one score per task
  slot; trained with the hinge loss max(0, 1 - y_hat * y) at batch size 10. The input is padded to
  32 x 32 as in the prototype measurement of DESIGN.md.
- `fast` (default): the same highway layers, dilated 1-2-4-8 twice so the trunk sees the whole
  floor, with row and column coordinate channels added to the input. On a small floor they run at
  full resolution (the paper's stride-2 3x3 convs, which skip cells, stalled training on one-pixel
  inputs). With `stride` s > 1 (train.stride auto picks it for a larger floor) they run on s x s
  blocks: an s x s conv of stride s sees every cell of a block, and a transposed conv hands each
  cell its share back, added to the cell's own stem features. Each slot is scored by one small MLP shared by
  all slots, from: the trunk's features at the slot's pick cell, their sum over the slot's aisle
  region (from segment; a sum, so one more destination moves it by O(1)), their mean over the
  floor, the features at the vehicle's cell, a learned slot embedding (lets exact ties follow the
  slot order), and with `aisle_counts` log1p of the destination and pending marks in the slot's aisle
  (off by default; outside the norms, so "4 destinations" stays unlike "3"); each group of trunk features gets its own LayerNorm (`norm: group`), since the aisle
  sums grow with the aisle's area and would drown the rest under one norm on a large floor
  (`joint`). A fully connected layer from the vehicle channel to the scores adds a learned
  correction per (vehicle cell, slot): the MLP gets distances roughly right, this fixes the near-ties
  it gets wrong. Softmax over the pending slots only; trained on the oracle's whole order of the
  pending slots (`ranked_ce`) or on its choice alone (`masked_ce`).

- `floor`: cost flat in the number of slots and at most linear in the floor's area, for large
  floors (`FloorNet`). The highway trunk convolves the floor itself (the obstacle and free channels,
  the same in every state of a layout, and the coordinates) once per batch, on s x s blocks; the
  state's marks are single cells, so they enter where they are: the trunk's features at the
  vehicle's cell and at each pending slot's pick cell, and the other vehicles' destinations counted
  per aisle from the destination marks at the pick cells. Only the pending slots are scored, by one
  MLP over the pair (vehicle, slot): its features, their product, the coordinates and their
  difference, the slot's aisle count and how far it is above the least count among the pending
  slots' aisles, and the slot's index (exact ties go to the lowest index). No layer has a weight
  per slot or per cell. With `distance_head` (train.distance_aux > 0), one more linear layer on the
  scorer's second hidden layer predicts each pending slot's path distance from the vehicle, a
  training signal only: the scores and the decision do not read it. With `path_distance`, the pair also
  reads the path distance from the vehicle to the slot (core.pathfeat), from the layout's own table.

The paper net starts from He init (`he_init`): under PyTorch's default init its nine plain ReLU
layers leave the scores independent of the input. It standardises each input pixel over the
training states (`PaperNet.fit_input`): the static obstacle and floor channels then vanish and the
one-pixel marks reach unit spread (docs/experiments.md: why it is needed). The fast net's layers sit
behind highway carries or a LayerNorm and keep PyTorch's default.

The losses named here (the hinge, `masked_ce`, `ranked_ce`, the distance head's) are in core.losses.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import get_args

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from ..config import Norm, Preset, Train
from .attrhead import AttributeHead, slot_features
from .pathfeat import PATH_TERMS, PathTerms


NORMS = get_args(Norm)
# The transform gates' initial bias by preset: the paper's -2 (its Figure 3's highway layers follow
# Srivastava et al., who start the gates at -1 to -3 so that a layer first carries its input), and the
# fast and floor presets' -1 (the fast preset's promoted models were trained with it).
GATE_BIAS = {"fast": -1.0, "floor": -1.0, "paper": -2.0}
_TRAIN = Train()    # the settings' defaults, the one source of the knobs a layout can set


@dataclass(frozen=True)
class ModelConfig:
    preset: Preset = "fast"                       # "fast", "floor" or "paper" (learn.model_config resolves "auto")
    channels: int = _TRAIN.channels               # fast: trunk width (the settings' train.channels)
    dilations: tuple[int, ...] = tuple(_TRAIN.dilations)   # fast: one highway layer per entry
    head: int = _TRAIN.head         # fast and floor: hidden units of the per-slot scorer
    slot_embedding: int = 8         # fast: learned features per slot (lets ties follow the slot order)
    gate_bias: float = GATE_BIAS["fast"]   # initial bias of every transform gate T (negative: carry first)
    vehicle_fc: bool = True         # fast: a fully connected path from the vehicle's cell to every slot's score
    norm: Norm = _TRAIN.norm        # fast: scorer LayerNorm, "group" (one per feature group) or "joint" (one)
    # fast: the trunk runs on blocks of stride x stride cells (1: every cell). Not train.stride's default:
    # its 0 means "auto", which learn.trunk_stride resolves to a stride >= 1 for a floor.
    stride: int = 1
    # fast: the scorer also gets log1p of the input's destination and pending marks summed over the slot's
    # aisle, outside any LayerNorm (a LayerNorm over channels is blind to its input's scale: docs/results-history.md,
    # "Coverage"). Added after models were saved: to_dict leaves it out while off, so their files and
    # run fingerprints stay as they were.
    aisle_counts: bool = False
    # floor: a head on the scorer's second hidden layer that predicts each pending slot's path distance from
    # the vehicle (train.distance_aux > 0; training only). Left out of to_dict while off, as aisle_counts.
    distance_head: bool = False
    # floor: the coordinates the stem and the scorer read. "frame": -1 to 1 across the frame (one floor's
    # own scale: a wider floor squeezes the same metres into other values); "cells": cells from the
    # frame's centre over COORD_CELLS, the same scale on every floor (pretraining on many floors).
    coords: str = "frame"
    # floor: how the trunk runs on blocks of stride x stride cells. "conv": an s x s conv down and its
    # transpose up (weights tied to s); "pool": an s x s mean down and a copy up, each with a 1 x 1 conv,
    # so one set of weights serves every stride (the floor alone enters the trunk, never a one-cell mark).
    blocks: str = "conv"
    # fast and floor: the attribute head (core.attrhead): the input carries each pending task's features after
    # the five channels, and the head adds a score per task from them. Left out of to_dict while off.
    attributes: bool = False
    # floor: the pair vector also reads the path from the vehicle to each pending slot (core.pathfeat, from the
    # layout's table). Left out of to_dict while off.
    path_distance: bool = False

    def to_dict(self) -> dict:
        d = asdict(self)
        for key, default in (("aisle_counts", False), ("distance_head", False), ("coords", "frame"),
                             ("blocks", "conv"), ("attributes", False), ("path_distance", False)):
            if d[key] == default:          # added after models were saved: their files and fingerprints stay
                del d[key]
        return d


# coords "cells": a coordinate of 1 is this many cells from the frame's centre
COORD_CELLS = 64.0
COORDS = ("frame", "cells")
BLOCKS = ("conv", "pool")


class HighwayConv(nn.Module):
    """y = H(x) * T(x) + x * (1 - T(x)) with 3x3 convolutions; shape-preserving."""

    def __init__(self, channels: int, dilation: int = 1, gate_bias: float = -2.0):
        super().__init__()
        # H and T as one convolution with 2C outputs (H's channels first): one call instead of two.
        self.ht = nn.Conv2d(channels, 2 * channels, 3, padding=dilation, dilation=dilation)
        nn.init.constant_(self.ht.bias[channels:], gate_bias)
        self.channels, self.gate_bias = channels, gate_bias

    def forward(self, x):                                  # (B, C, H, W)
        h, t = self.ht(x).split(self.channels, 1)
        return torch.lerp(x, F.relu(h), torch.sigmoid(t))  # x + T * (H - x): one op instead of four


def he_init(net: nn.Module) -> None:
    """He (Kaiming) normal weights and zero biases for every conv and linear layer; gate biases kept.

    PyTorch's default init (Kaiming-uniform with a = sqrt(5): weight variance 1/(3 fan_in)) shrinks each
    ReLU layer's output variance, so through the paper net's nine plain layers the scores hardly depend
    on the input at the start. He init keeps the variance through ReLUs (docs/experiments.md).
    """
    for m in net.modules():
        if isinstance(m, (nn.Conv2d, nn.Linear)):
            nn.init.kaiming_normal_(m.weight, nonlinearity="relu")
            if m.bias is not None:
                nn.init.zeros_(m.bias)
    for m in net.modules():
        if isinstance(m, HighwayConv):
            nn.init.constant_(m.ht.bias[m.channels:], m.gate_bias)


class PaperNet(nn.Module):
    """The paper's network (Figure 3), scoring every task slot."""

    def __init__(self, n_slots: int, in_shape: tuple[int, int, int] = (5, 22, 10), size: int = 32,
                 gate_bias: float = -2.0):
        super().__init__()
        self.size = size
        in_channels = in_shape[0]
        # Per-pixel standardisation of the input, fitted on the training states (`fit_input`); identity until then.
        self.register_buffer("in_mean", torch.zeros(in_shape))
        self.register_buffer("in_scale", torch.ones(in_shape))
        layers: list[nn.Module] = [nn.Conv2d(in_channels, 64, 3, padding=1), nn.ReLU()]  # lift to 64 channels
        for _ in range(5):
            layers += [HighwayConv(64, 1, gate_bias) for _ in range(5)]
            layers += [nn.Conv2d(64, 64, 3, stride=2, padding=1), nn.ReLU()]
        layers += [nn.Conv2d(64, 128, 3, padding=1), nn.ReLU()]
        self.features = nn.Sequential(*layers)
        side = size
        for _ in range(5):
            side = (side + 1) // 2
        self.classifier = nn.Sequential(nn.Flatten(), nn.Linear(128 * side * side, 2048), nn.ReLU(),
                                        nn.Linear(2048, 2048), nn.ReLU(), nn.Linear(2048, n_slots))
        he_init(self)

    @torch.no_grad()
    def fit_input(self, x: torch.Tensor, floor: float = 0.01) -> None:
        """Standardise each input pixel to zero mean and unit spread over the states x (N, 5, h, w).

        The static channels (obstacles, free floor) are the same in every state and carry most of the
        activations at the start; they become 0, and the one-pixel marks of the vehicle, the tasks and
        the destinations are scaled up by 1/std (docs/experiments.md: the measurements behind it).
        """
        x = x.float()
        self.in_mean.copy_(x.mean(0))
        self.in_scale.copy_(1.0 / x.std(0).clamp_min(floor))

    def forward(self, x, pending_mask=None):               # x (B, 5, h, w) -> (B, S)
        x = (x - self.in_mean) * self.in_scale
        h, w = x.shape[-2:]
        if h > self.size or w > self.size:
            x = F.interpolate(x, size=(self.size, self.size), mode="nearest")
        else:                                               # pad to size x size, keeping one-pixel marks
            top, left = (self.size - h) // 2, (self.size - w) // 2
            x = F.pad(x, (left, self.size - w - left, top, self.size - h - top))
        return self.classifier(self.features(x))


class FastNet(nn.Module):
    """Full-resolution dilated highway trunk with a per-slot scorer (see the module docstring)."""

    def __init__(self, pick: np.ndarray, slot_region: np.ndarray, region_masks: np.ndarray,
                 cfg: ModelConfig, in_channels: int = 5):
        super().__init__()
        c = cfg.channels
        self.register_buffer("pick", torch.as_tensor(pick, dtype=torch.long))            # (S,) crop flat index
        self.register_buffer("slot_region", torch.as_tensor(slot_region, dtype=torch.long))  # (S,)
        masks = torch.as_tensor(region_masks, dtype=torch.float32)                        # (R, h*w)
        self.register_buffer("region_avg", masks)   # sums, not means: one destination moves it by O(1)
        self.stem = nn.Conv2d(in_channels + 2, c, 3, padding=1)           # + row and column coordinates
        self.trunk = nn.Sequential(*[HighwayConv(c, d, cfg.gate_bias) for d in cfg.dilations])
        # stride s > 1: a conv with an s x s kernel and stride s mixes each block's stem features down to C
        # (all s^2 cells, so a one-cell mark survives); the trunk runs on the blocks (1/s^2 of its cost),
        # and a transposed conv gives each cell of a block its own share back, added to its stem features.
        self.stride = cfg.stride
        if cfg.stride < 1:
            raise ValueError(f"model stride {cfg.stride}; expected 1 or more")
        if cfg.stride > 1:
            self.down = nn.Conv2d(c, c, cfg.stride, stride=cfg.stride)
            self.up = nn.ConvTranspose2d(c, c, cfg.stride, stride=cfg.stride)
        self.slot_embedding = nn.Parameter(torch.zeros(len(pick), cfg.slot_embedding))    # (S, E)
        self.aisle_counts = cfg.aisle_counts
        n_in = 4 * c + cfg.slot_embedding + (2 if cfg.aisle_counts else 0)
        # Aisle sums grow with the aisle's area: one LayerNorm over everything would let them drown
        # the per-cell features on a large floor, so each group of C features is normalised alone.
        if cfg.norm not in NORMS:
            raise ValueError(f"model norm {cfg.norm!r}; expected one of {', '.join(NORMS)}")
        self.norms = nn.ModuleList([nn.LayerNorm(c) for _ in range(4)]) if cfg.norm == "group" else None
        self.score = nn.Sequential(nn.LayerNorm(n_in) if cfg.norm == "joint" else nn.Identity(),
                                   nn.Linear(n_in, cfg.head), nn.ReLU(),
                                   nn.Linear(cfg.head, cfg.head), nn.ReLU(), nn.Linear(cfg.head, 1))
        # (h*w, S), zero at the start: where the vehicle stands -> a learned correction to each slot's score.
        self.vehicle_fc = nn.Parameter(torch.zeros(len(region_masks[0]), len(pick))) if cfg.vehicle_fc else None
        self.attribute_head = AttributeHead() if cfg.attributes else None

    def features(self, x):                                  # (B, 7, h, w) -> (B, C, h, w)
        f = F.relu(self.stem(x))
        s = self.stride
        if s == 1:
            return self.trunk(f)
        h, w = f.shape[-2:]
        coarse = F.relu(self.down(F.pad(f, (0, -w % s, 0, -h % s))))   # (B, C, h/s, w/s), padded up
        return f + self.up(self.trunk(coarse))[:, :, :h, :w]

    def aisle_marks(self, x):                              # x (B, 5 or 7, h, w) -> (B, S, 2)
        """Per slot, the pending tasks and the other vehicles' destinations marked in its aisle (the input's
        channels 1 and 2 summed over the slot's region): the counts the rule compares, as plain numbers."""
        marks = torch.einsum("bkn,rn->bkr", x[:, 1:3].flatten(2), self.region_avg)   # (B, 2, R)
        return marks[:, :, self.slot_region].transpose(1, 2)

    def forward(self, x, pending_mask=None):               # x (B, 5, h, w), with attributes (B, 5 + F, h, w) -> (B, S)
        # a state rendered without the feature channels is a state without attributes: every task PLAIN, to which
        # the head adds the same score (the decision and the softmax are as without it)
        feats = slot_features(x, self.pick) if self.attribute_head is not None and x.shape[1] > 5 else None
        x = x[:, :5]
        b, _, h, w = x.shape
        ys = torch.linspace(-1, 1, h, device=x.device).view(1, 1, h, 1).expand(b, 1, h, w)
        xs = torch.linspace(-1, 1, w, device=x.device).view(1, 1, 1, w).expand(b, 1, h, w)
        x = torch.cat([x, ys, xs], 1)                        # (B, 7, h, w)
        f = self.features(x).flatten(2)                      # (B, C, h*w)
        at_slot = f[:, :, self.pick]                        # (B, C, S)
        region = torch.einsum("bcn,rn->bcr", f, self.region_avg)[:, :, self.slot_region]  # (B, C, S)
        glob = f.mean(2, keepdim=True).expand_as(at_slot)   # (B, C, S)
        # The trunk's features where the vehicle stands: with the coordinates, where it is and in which aisle.
        # The vehicle channel marks one cell (render): its index, to gather rather than multiply by a one-hot map.
        vehicle = x[:, 0].flatten(1).argmax(1)                                            # (B,)
        at_vehicle = f[torch.arange(b, device=x.device), :, vehicle].unsqueeze(2).expand_as(at_slot)      # (B, C, S)
        emb = self.slot_embedding.t().unsqueeze(0).expand(b, -1, -1)                       # (B, E, S)
        groups = [g.transpose(1, 2) for g in (at_slot, region, glob, at_vehicle, emb)]     # each (B, S, .)
        if self.norms is not None:
            groups[:4] = [norm(g) for norm, g in zip(self.norms, groups[:4])]
        if self.aisle_counts:
            groups.append(torch.log1p(self.aisle_marks(x)))
        s = self.score(torch.cat(groups, 2)).squeeze(-1)   # (B, S)
        if self.vehicle_fc is not None:
            s = s + self.vehicle_fc[vehicle]                                              # (B, S)
        if feats is not None:
            s = s + self.attribute_head(feats)
        if pending_mask is not None:
            s = s.masked_fill(~pending_mask, -1e4)
        return s


class FloorNet(nn.Module):
    """The `floor` preset (see the module docstring): scores (B, S), -1e4 at every slot not pending."""

    def __init__(self, pick: np.ndarray, slot_region: np.ndarray, shape: tuple[int, int], cfg: ModelConfig,
                 path: tuple | None = None):
        super().__init__()
        c, (h, w) = cfg.channels, shape
        self.register_buffer("pick", torch.as_tensor(pick, dtype=torch.long))               # (S,) crop flat index
        self.register_buffer("slot_aisle", torch.as_tensor(slot_region, dtype=torch.long))  # (S,)
        self.n_aisles = int(slot_region.max()) + 1
        if cfg.coords not in COORDS or cfg.blocks not in BLOCKS:
            raise ValueError(f"model coords {cfg.coords!r}, blocks {cfg.blocks!r}; expected one of {COORDS}, {BLOCKS}")
        if cfg.coords == "cells":
            rows = ((torch.arange(h) - (h - 1) / 2) / COORD_CELLS).view(h, 1).expand(h, w)
            cols = ((torch.arange(w) - (w - 1) / 2) / COORD_CELLS).view(1, w).expand(h, w)
        else:
            rows = torch.linspace(-1, 1, h).view(h, 1).expand(h, w)
            cols = torch.linspace(-1, 1, w).view(1, w).expand(h, w)
        self.register_buffer("cell_xy", torch.stack([rows, cols], -1).reshape(h * w, 2).clone())   # (h*w, 2)
        self.register_buffer("slot_rank", torch.arange(len(pick), dtype=torch.float32) / max(1, len(pick) - 1))
        self.stem = nn.Conv2d(2 + 2, c, 3, padding=1)          # obstacles, free + row and column coordinates
        self.trunk = nn.Sequential(*[HighwayConv(c, d, cfg.gate_bias) for d in cfg.dilations])
        if cfg.stride < 1:
            raise ValueError(f"model stride {cfg.stride}; expected 1 or more")
        self.stride, self.pool = cfg.stride, cfg.blocks == "pool"
        if self.pool:                                          # present at any stride: one state dict for all floors
            self.down, self.up = nn.Conv2d(c, c, 1), nn.Conv2d(c, c, 1)
        elif cfg.stride > 1:
            self.down = nn.Conv2d(c, c, cfg.stride, stride=cfg.stride)
            self.up = nn.ConvTranspose2d(c, c, cfg.stride, stride=cfg.stride)
        self.norms = nn.ModuleList([nn.LayerNorm(c) for _ in range(3)])   # vehicle, slot, their product
        n_in = 3 * c + 2 + 2 + 4 + 3 + 1 + (PATH_TERMS if cfg.path_distance else 0)
        self.path = PathTerms(path) if cfg.path_distance else None   # this floor's table (`path`), no weights
        self.score = nn.Sequential(nn.Linear(n_in, cfg.head), nn.ReLU(), nn.Linear(cfg.head, cfg.head), nn.ReLU(),
                                   nn.Linear(cfg.head, 1))
        # The distance head reads the same hidden units as the score's last layer, so that learning the
        # distance shapes the features the ranking uses; forward() never calls it (nor does an ONNX export).
        self.distance = nn.Linear(cfg.head, 1) if cfg.distance_head else None
        self.attribute_head = AttributeHead() if cfg.attributes else None
        self._floor = None                                     # (static channels, features) in inference

    def train(self, mode: bool = True):
        self._floor = None                                     # the weights may change from here on
        return super().train(mode)

    def load_state_dict(self, *args, **kwargs):
        self._floor = None
        return super().load_state_dict(*args, **kwargs)

    def floor_features(self, static: torch.Tensor) -> torch.Tensor:
        """(1, 2, h, w) obstacle and free channels -> (C, h*w) features of every cell. At inference the
        result is kept and reused while the floor is the same (it is the same in every state of a layout)."""
        keep = not self.training and not torch.is_grad_enabled()
        if keep and self._floor is not None and torch.equal(self._floor[0], static):
            return self._floor[1]
        _, _, h, w = static.shape
        xy = self.cell_xy.t().reshape(1, 2, h, w).to(static.dtype)
        f = F.relu(self.stem(torch.cat([static, xy], 1)))    # (1, C, h, w)
        s = self.stride
        if s == 1:
            f = self.trunk(f)
        elif self.pool:
            coarse = F.relu(self.down(F.avg_pool2d(F.pad(f, (0, -w % s, 0, -h % s)), s)))   # (1, C, h/s, w/s)
            f = f + self.up(self.trunk(coarse).repeat_interleave(s, 2).repeat_interleave(s, 3))[:, :, :h, :w]
        else:
            coarse = F.relu(self.down(F.pad(f, (0, -w % s, 0, -h % s))))   # (1, C, h/s, w/s), padded up
            f = f + self.up(self.trunk(coarse))[:, :, :h, :w]
        f = f.flatten(2)[0]                                    # (C, h*w)
        if keep:
            self._floor = (static.clone(), f)
        return f

    def forward(self, x, pending_mask=None):               # x (B, 5, h, w) -> (B, S)
        flat = x.flatten(2)                                    # (B, 5, h*w)
        return self.score_marks(x[:1, 3:5], flat[:, 0].argmax(1),   # the vehicle's one marked cell
                                flat[:, 1][:, self.pick] > 0, flat[:, 2][:, self.pick], features=
                                slot_features(x, self.pick) if self.attribute_head is not None and x.shape[1] > 5
                                else None)

    def score_marks(self, static, vehicle, pending, dest, distances: bool = False, features=None):
        """The forward pass from what it reads off the rendered state: the floor's static channels
        (1, 2, h, w), the vehicle's cell (B,) in the crop, the pending slots (B, S) bool and the
        destination marks at the pick cells (B, S). Training calls it directly (the same numbers as
        forward() on the rendered states, without rendering B x 5 x h x w values a batch). `features` (B, S, F):
        the slots' attribute features (a net with the attribute head). With `distances` (a net with the distance head), (scores, predicted distances (B, S), 0 off the
        pending slots) instead of the scores alone."""
        b = len(vehicle)
        feats = self.floor_features(static)                    # (C, h*w): the floor, the same for every state
        counts = torch.zeros(b, self.n_aisles, device=dest.device, dtype=dest.dtype).index_add_(
            1, self.slot_aisle, dest)                          # (B, A) destinations per aisle
        k = max(1, int(pending.sum(1).max()))
        idx = pending.to(dest.dtype).topk(k, dim=1).indices    # (B, k) the pending slots first
        valid = pending.gather(1, idx)                         # (B, k)
        cnt = counts.gather(1, self.slot_aisle[idx])           # (B, k)
        least = cnt.masked_fill(~valid, float("inf")).min(1, keepdim=True).values
        cell = self.pick[idx]                                  # (B, k) pick cells
        fv = feats[:, vehicle].t().unsqueeze(1).expand(b, k, -1)   # (B, k, C)
        fs = feats[:, cell].permute(1, 2, 0)                   # (B, k, C)
        cv = self.cell_xy[vehicle].unsqueeze(1).expand(b, k, 2)
        cs = self.cell_xy[cell]                                # (B, k, 2)
        pair = torch.cat([self.norms[0](fv), self.norms[1](fs), self.norms[2](fv * fs), cv, cs, cs - cv,
                          (cs - cv).abs(), cnt.unsqueeze(2), (cnt - least).unsqueeze(2),
                          (cnt == least).to(dest.dtype).unsqueeze(2), self.slot_rank[idx].unsqueeze(2)], 2)
        if self.path is not None:                              # path_distance: the rule's second key
            pair = torch.cat([pair, self.path(vehicle, idx, valid, cnt == least).to(pair.dtype)], 2)
        if distances:                                          # the same layers, the hidden units kept
            hidden = self.score[:-1](pair)                     # (B, k, head): what the score and distance read
            raw = self.score[-1](hidden)
        else:
            raw = self.score(pair)                             # (B, k, 1)
        s = raw.squeeze(2)
        if self.attribute_head is not None and features is not None:
            s = s + self.attribute_head(features.gather(1, idx.unsqueeze(2).expand(-1, -1, features.shape[2])))
        s = s.masked_fill(~valid, -1e4)                        # (B, k)
        scores = torch.full((b, len(self.pick)), -1e4, device=dest.device, dtype=s.dtype).scatter(1, idx, s)
        if not distances:
            return scores
        d = self.distance(hidden).squeeze(2).masked_fill(~valid, 0.0)     # (B, k) distance / the floor's largest
        return scores, torch.zeros_like(scores).scatter(1, idx, d)


def tied_axes(net: nn.Module) -> dict:
    """Parameter name -> {"slot": axis, "cell": axis} for the parameters with a row per task slot or per
    frame cell (core.transfer remaps them by task id and by place when the layout changes)."""
    if isinstance(net, FastNet):
        return {"slot_embedding": {"slot": 0}, "vehicle_fc": {"cell": 0, "slot": 1}}
    if isinstance(net, PaperNet):                          # its output layer: one score per slot
        last = f"classifier.{len(net.classifier) - 1}"
        return {f"{last}.weight": {"slot": 0}, f"{last}.bias": {"slot": 0}}
    return {}                                              # FloorNet: no weight per slot or cell


def build(cfg: ModelConfig, frame, slot_region: np.ndarray, region_masks: np.ndarray, path=None) -> nn.Module:
    """`path`: the layout's path table over the frame (core.pathfeat.PathTerms), for path_distance."""
    n_slots = len(frame.pick)
    if cfg.preset == "paper":
        return PaperNet(n_slots, in_shape=(5, *frame.base.shape[1:]), gate_bias=cfg.gate_bias)  # model_config: -2
    if cfg.preset == "fast":
        return FastNet(frame.pick, slot_region, region_masks, cfg)
    if cfg.preset == "floor":
        return FloorNet(frame.pick, slot_region, frame.shape, cfg, path)
    raise ValueError(f"model preset {cfg.preset!r}; expected 'fast', 'floor' or 'paper'")


def n_params(net: nn.Module) -> int:
    return sum(p.numel() for p in net.parameters())


def region_inputs(seg_regions: np.ndarray, frame, task_aisle: np.ndarray):
    """(slot_region (S,), region_masks (A, h*w)) over the crop, from the segment stage's regions."""
    crop = seg_regions[frame.rows, frame.cols].ravel()
    n_aisles = int(task_aisle.max()) + 1
    masks = np.stack([crop == a for a in range(n_aisles)]).astype(np.float32)
    return task_aisle.astype(np.int64), masks


if __name__ == "__main__":  # parameter counts
    from types import SimpleNamespace
    fr = SimpleNamespace(pick=np.arange(64), base=np.zeros((2, 22, 10)))
    print("paper:", n_params(build(ModelConfig(preset="paper", gate_bias=GATE_BIAS["paper"]), fr, np.zeros(64, int), np.ones((2, 220)))))
    print("fast:", n_params(build(ModelConfig(), fr, np.zeros(64, int), np.ones((2, 220)))))
