"""The paper preset pinned to the paper's settings, built through the path the train stage uses
(load_settings -> core.learn.model_config -> build_net -> train_scenario): gate bias -2 in every
highway layer, 6,699,520 parameters for 64 slots on paper_two_aisle, batches of 10, the hinge over
all slots at train.paper_lr, 32,000 training and 50,000 test states; and a checkpoint that any
torch from 2.11 on reads back with weights_only=True, its batch-order generator on the CPU."""
import io
from pathlib import Path

import pytest
import torch

from pipeline.config import load_settings
from pipeline.core import batching, learn
from pipeline.core.grid import build_layout
from pipeline.core.losses import hinge_loss
from pipeline.core.metrics import evaluate_model
from pipeline.core.model import GATE_BIAS, HighwayConv, PaperNet, n_params
from pipeline.core.segmentation import segment
from pipeline.core.states import draw, frame_of

LAYOUT = Path(__file__).resolve().parents[1] / "layouts" / "paper_two_aisle"


@pytest.fixture(scope="module")
def preset():
    """(settings, grid, regions, frame, cfg) of the paper preset on paper_two_aisle, as the train stage builds them."""
    settings = load_settings(LAYOUT, {"train": {"preset": "paper"}})
    grid, _ = build_layout(LAYOUT, settings)
    seg = segment(grid, settings.max_aisle_width)
    assert seg.ok, seg.problems
    frame = frame_of(grid)
    return settings, grid, seg.regions, frame, learn.model_config(settings.train, frame.shape, len(grid.task_ids))


class Memory:
    """A checkpoint held in memory: nothing to resume, every saved state kept."""

    def __init__(self):
        self.saved = []

    def load(self):
        return None

    def save(self, state):
        self.saved.append(state)


def test_the_paper_preset_is_the_papers_network_with_gate_bias_minus_two(preset):
    settings, grid, regions, frame, cfg = preset
    assert cfg.preset == "paper" and cfg.gate_bias == GATE_BIAS["paper"] == -2.0
    net = learn.build_net(grid, regions, frame, cfg)
    assert isinstance(net, PaperNet)
    highway = [m for m in net.modules() if isinstance(m, HighwayConv)]
    assert len(highway) == 25
    for m in highway:                                        # the transform gate T: the conv's second 64 outputs
        assert torch.equal(m.ht.bias[m.channels:], torch.full((64,), -2.0))
    assert len(grid.task_ids) == 64 and n_params(net) == 6_699_520


def test_the_paper_preset_keeps_the_papers_data_sizes_and_hinge(preset):
    settings = preset[0]
    assert [(s.name, s.vehicles, s.pending, s.train, s.test) for s in settings.scenarios] == [
        ("s1", 4, 3, 32000, 50000), ("s2", 4, 5, 32000, 50000)]
    assert settings.train.paper_hinge == "all" and settings.gate.eval_states == 50000


@pytest.mark.slow
def test_the_loop_trains_the_paper_preset_at_batch_10_on_the_all_slot_hinge(preset, monkeypatch):
    settings, grid, regions, frame, cfg = preset
    sc = settings.scenarios[0]
    data = batching.batchable(frame, draw(grid, sc, 30, 0, "train"), grid)
    hold = batching.batchable(frame, draw(grid, sc, 4, 0, "eval", 1), grid)
    torch.manual_seed(0)
    net = learn.build_net(grid, regions, frame, cfg)
    sizes = []
    net.register_forward_pre_hook(lambda m, args: sizes.append(len(args[0])) if m.training else None)
    seen, real = [], learn.loss_fn

    def spy(preset_name, train, scores, y, mask, order, ties=None):
        loss = real(preset_name, train, scores, y, mask, order, ties)
        seen.append((preset_name, scores.shape[1], loss.item(), hinge_loss(scores, y, 64).item()))
        return loss
    monkeypatch.setattr(learn, "loss_fn", spy)
    ckpt = Memory()
    learn.train_scenario(net, data, hold, settings.train, cfg.preset, ckpt, "fp", 1, progress=False)
    assert sizes == [10, 10, 10]                             # the paper's batch size, whatever train.batch_size says
    assert [(p, s) for p, s, _, _ in seen] == [("paper", 64)] * 3
    assert all(loss == pytest.approx(all_slots) for _, _, loss, all_slots in seen)   # the hinge over all 64 slots
    state = ckpt.saved[-1]
    assert state["optimizer"]["param_groups"][0]["max_lr"] == settings.train.paper_lr == 3e-4
    # What torch 2.11 and 2.13 both read: tensors, numbers, strings, no pickled callables.
    buf = io.BytesIO()
    torch.save(state, buf)
    buf.seek(0)
    back = torch.load(buf, weights_only=True)
    assert back["generator"].device.type == "cpu"
    torch.Generator().set_state(back["generator"])          # randperm's generator is a CPU one
    assert not any(callable(v) for v in back["schedule"].values())


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA GPU here")
def test_the_loop_and_the_evaluation_run_on_cuda(preset):
    settings, grid, regions, frame, cfg = preset
    sc = settings.scenarios[0]
    data = batching.batchable(frame, draw(grid, sc, 20, 0, "train"), grid)
    hold = batching.batchable(frame, draw(grid, sc, 4, 0, "eval", 1), grid)
    net = learn.build_net(grid, regions, frame, cfg).to("cuda")
    ckpt = Memory()
    learn.train_scenario(net, data, hold, settings.train, cfg.preset, ckpt, "fp", 1, progress=False)
    m = evaluate_model(net, grid, frame, draw(grid, sc, 16, 0, "eval", 0), 0)
    assert 0 <= m["accuracy_all_slots"] <= 1 and ckpt.saved[-1]["generator"].device.type == "cpu"
