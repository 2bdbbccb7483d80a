"""The highway networks: the paper's architecture, and a fast default that keeps its highway layers.

A highway layer (Srivastava et al., 2015): y = H(x) * T(x) + x * (1 - T(x)), H a ReLU conv, T a
sigmoid conv whose bias starts negative so each layer first carries its input through.

Presets
- `paper`: five highway modules, each five 3x3x64 highway conv layers and a 3x3x64 stride-2 conv that
  halves the spatial size; a 3x3x128 conv; two fully connected layers of 2048; one score per task
  slot; trained with the hinge loss max(0, 1 - y_hat * y) at batch size 10. The input is padded to
  32 x 32 as in the prototype measurement of DESIGN.md.
- `fast` (default): the same highway layers at full resolution (no spatial reduction, which stalls
  training on one-pixel inputs), dilated 1-2-4-8 twice so the trunk sees the whole floor, with row
  and column coordinate channels added to the input. Each slot is scored by one small MLP shared by
  all slots, from: the trunk's features at the slot's pick cell, their sum over the slot's aisle
  region (from segment; a sum, so one more destination moves it by O(1)), their mean over the
  floor, the features at the vehicle's cell, a learned slot embedding (lets exact ties follow the
  slot order). Softmax over the pending slots
  only (masked cross-entropy).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn


@dataclass(frozen=True)
class ModelConfig:
    preset: str = "fast"            # "fast" or "paper"
    channels: int = 32              # fast: trunk width
    dilations: tuple[int, ...] = (1, 2, 4, 8, 1, 2, 4, 8)   # fast: one highway layer per entry
    head: int = 64                  # fast: hidden units of the per-slot scorer
    slot_embedding: int = 8         # fast: learned features per slot (lets ties follow the slot order)
    gate_bias: float = -1.0         # initial bias of every transform gate T (negative: carry first)

    def to_dict(self) -> dict:
        return asdict(self)


class HighwayConv(nn.Module):
    """y = H(x) * T(x) + x * (1 - T(x)) with 3x3 convolutions; shape-preserving."""

    def __init__(self, channels: int, dilation: int = 1, gate_bias: float = -2.0):
        super().__init__()
        self.h = nn.Conv2d(channels, channels, 3, padding=dilation, dilation=dilation)
        self.t = nn.Conv2d(channels, channels, 3, padding=dilation, dilation=dilation)
        nn.init.constant_(self.t.bias, gate_bias)

    def forward(self, x):                                  # (B, C, H, W)
        t = torch.sigmoid(self.t(x))
        return F.relu(self.h(x)) * t + x * (1 - t)


class PaperNet(nn.Module):
    """The paper's network (Figure 3), scoring every task slot."""

    def __init__(self, n_slots: int, in_channels: int = 5, size: int = 32, gate_bias: float = -2.0):
        super().__init__()
        self.size = size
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

    def forward(self, x, pending_mask=None):               # x (B, 5, h, w) -> (B, S)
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
        self.slot_embedding = nn.Parameter(torch.zeros(len(pick), cfg.slot_embedding))    # (S, E)
        n_in = 4 * c + cfg.slot_embedding
        self.score = nn.Sequential(nn.LayerNorm(n_in),                       # region sums are large
                                   nn.Linear(n_in, cfg.head), nn.ReLU(),
                                   nn.Linear(cfg.head, cfg.head), nn.ReLU(), nn.Linear(cfg.head, 1))

    def forward(self, x, pending_mask=None):               # x (B, 5, h, w) -> (B, S)
        b, _, h, w = x.shape
        ys = torch.linspace(-1, 1, h).view(1, 1, h, 1).expand(b, 1, h, w)
        xs = torch.linspace(-1, 1, w).view(1, 1, 1, w).expand(b, 1, h, w)
        x = torch.cat([x, ys, xs], 1)                        # (B, 7, h, w)
        f = self.trunk(F.relu(self.stem(x))).flatten(2)     # (B, C, h*w)
        at_slot = f[:, :, self.pick]                        # (B, C, S)
        region = torch.einsum("bcn,rn->bcr", f, self.region_avg)[:, :, self.slot_region]  # (B, C, S)
        glob = f.mean(2, keepdim=True).expand_as(at_slot)   # (B, C, S)
        # The trunk's features where the vehicle stands: with the coordinates, where it is and in which aisle.
        at_vehicle = torch.einsum("bcn,bn->bc", f, x[:, 0].flatten(1)).unsqueeze(2).expand_as(at_slot)  # (B, C, S)
        emb = self.slot_embedding.t().unsqueeze(0).expand(len(x), -1, -1)                  # (B, E, S)
        s = self.score(torch.cat([at_slot, region, glob, at_vehicle, emb], 1).transpose(1, 2)).squeeze(-1)  # (B, S)
        if pending_mask is not None:
            s = s.masked_fill(~pending_mask, -1e4)
        return s


def build(cfg: ModelConfig, frame, slot_region: np.ndarray, region_masks: np.ndarray) -> nn.Module:
    n_slots = len(frame.pick)
    if cfg.preset == "paper":
        return PaperNet(n_slots, gate_bias=cfg.gate_bias)
    if cfg.preset == "fast":
        return FastNet(frame.pick, slot_region, region_masks, cfg)
    raise ValueError(f"model preset {cfg.preset!r}; expected 'fast' or 'paper'")


def n_params(net: nn.Module) -> int:
    return sum(p.numel() for p in net.parameters())


def hinge_loss(scores, target, n_slots):
    """The paper's loss: mean over slots of max(0, 1 - y_hat * y), y = +1 for the oracle's slot, -1 elsewhere."""
    y = -torch.ones_like(scores)
    y[torch.arange(len(target)), target] = 1.0
    return F.relu(1 - scores * y).mean()


def masked_ce(scores, target, pending_mask):
    """Cross-entropy of the softmax over the pending slots only."""
    return F.cross_entropy(scores.masked_fill(~pending_mask, -1e4), target)


def region_inputs(seg_regions: np.ndarray, frame, task_aisle: np.ndarray):
    """(slot_region (S,), region_masks (A, h*w)) over the crop, from the segment stage's regions."""
    crop = seg_regions[frame.rows, frame.cols].ravel()
    n_aisles = int(task_aisle.max()) + 1
    masks = np.stack([crop == a for a in range(n_aisles)]).astype(np.float32)
    return task_aisle.astype(np.int64), masks


if __name__ == "__main__":  # parameter counts
    from types import SimpleNamespace
    fr = SimpleNamespace(pick=np.arange(64))
    print("paper:", n_params(build(ModelConfig(preset="paper"), fr, np.zeros(64, int), np.ones((2, 220)))))
    print("fast:", n_params(build(ModelConfig(), fr, np.zeros(64, int), np.ones((2, 220)))))
