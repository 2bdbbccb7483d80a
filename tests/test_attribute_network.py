"""Networks that read attributes (core.attrhead, docs/attributes.md "The network"): the features say what the
rule's upper levels say, a network that gains the head decides as before until it trains, the policy lets such a
network decide states with attributes itself (only the charge decisions stay the rule's), its ONNX copy agrees,
and `make layout` with train.attributes fine-tunes the promoted model's head alone."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from pipeline.config import Scenario, Settings
from pipeline.core.attrhead import N_FEATURES, reads_attributes, train_head_alone
from pipeline.core.attributes import FEATURES, PLAIN, Attributes, Hierarchy, draw_attributes, with_chargers
from pipeline.core.batching import batchable
from pipeline.core.learn import build_net, model_config
from pipeline.core.oracle import aisle_counts, oracle_ranking
from pipeline.core.policy import ModelPolicy, Requests
from pipeline.core.runtime import for_one
from pipeline.core.states import draw, frame_of, render, render_features, split_rng

CHARGERS = {"C1": (0.6, 1.8), "C2": (11.4, 19.8)}


@pytest.fixture(scope="module")
def grid(paper_grid):
    return dataclasses.replace(paper_grid, charger_ids=list(CHARGERS), charger_xy=np.array(list(CHARGERS.values())))


@pytest.fixture(scope="module")
def regions(paper):
    from pipeline.artifacts.npz import load_regions
    layout, artifacts = paper
    return load_regions(artifacts / layout.name)


def drawn(grid, n, pending, seed=0, attrs=True):
    sc = Scenario("s", 4, pending, 1, 1)
    s = draw(grid, sc, n, seed, "test")
    a = draw_attributes(split_rng(seed, sc, "attributes", 1), n, pending, Settings().mix, len(grid.dock_ids)) \
        if attrs else None
    return s, Requests(s.vehicle, s.pending, np.full(n, pending), aisle_counts(grid.task_aisle, s.dest,
                                                                              len(grid.aisle_names)), s.dest.tolist(), a)


def net_of(grid, regions, preset: str, attributes: bool, seed: int = 0):
    train = dataclasses.replace(Settings().train, preset=preset, channels=8, dilations=[1, 2], attributes=attributes)
    frame = frame_of(grid)
    torch.manual_seed(seed)
    return build_net(grid, regions, frame, model_config(train, frame.shape, len(grid.task_ids))), frame


def test_the_features_flag_what_the_upper_levels_leave(grid):
    """Under the default order [due, priority, traffic, path]: the tasks the upper levels leave (candidates) are the
    earliest open task at risk when there is one, else the open tasks of the highest class; a plain state's tasks
    are all PLAIN."""
    s, req = drawn(grid, 3000, 5)
    rule = Hierarchy(grid)
    f = rule.features(req)
    assert f.shape == (3000, 5, N_FEATURES) and f.dtype == np.float32
    col = {name: f[..., i] > 0.5 for i, name in enumerate(FEATURES)}
    keep, charge = rule.candidates(req)
    risky = col["at_risk"].any(1, keepdims=True)
    expect = np.where(risky, col["earliest_at_risk"], col["open"] & col["top_priority"])
    rows = charge < 0
    assert rows.sum() > 2000 and risky.sum() > 300 and (~col["open"]).any()
    assert (keep[rows] == expect[rows]).all()
    assert (col["open"] == rule.feasible(req)).all()
    plain = dataclasses.replace(req, attrs=None)
    assert (rule.features(plain) == np.asarray(PLAIN, np.float32)).all()
    req.attrs = Attributes.plain(3000, 5)
    assert (rule.features(req) == np.asarray(PLAIN, np.float32)).all()


def test_the_extended_ranking_starts_with_the_rules_choice_and_is_the_papers_without_attributes(grid):
    s, req = drawn(grid, 2000, 6)
    rule = Hierarchy(grid)
    order, ties = rule.ranking(req)
    chosen = rule.choose(req)
    task = chosen >= 0
    assert (order[task, 0] == chosen[task]).all()
    assert (np.sort(order, 1) == np.sort(req.pending, 1)).all() and (np.diff(ties, axis=1) >= 0).all()
    req.attrs = Attributes.plain(2000, 6)
    paper_order, paper_ties = oracle_ranking(grid.dist, grid.task_aisle, len(grid.aisle_names), s.vehicle,
                                             s.pending, s.dest)
    order, ties = rule.ranking(req)
    assert (order == paper_order).all() and (ties == paper_ties).all()


def test_render_features_puts_each_tasks_features_at_its_pick_cell(grid):
    s, req = drawn(grid, 50, 4)
    frame = frame_of(grid)
    f = Hierarchy(grid).features(req)
    x = render_features(frame, req.pending, f)
    assert x.shape == (50, N_FEATURES, *frame.shape)
    flat = x.reshape(50, N_FEATURES, -1)
    for i in (0, 17, 49):
        for j in range(4):
            assert (flat[i, :, frame.pick[req.pending[i, j]]] == f[i, j]).all()
    assert np.count_nonzero(flat.any(1), axis=1).max() <= 4


@pytest.mark.parametrize("preset", ["fast", "floor"])
def test_a_network_that_gains_the_head_decides_as_before_and_its_head_alone_trains(grid, regions, preset):
    plain, frame = net_of(grid, regions, preset, False)
    grown, _ = net_of(grid, regions, preset, True, seed=1)
    missing = grown.load_state_dict(plain.state_dict(), strict=False)
    assert missing.missing_keys and all(k.startswith("attribute_head.") for k in missing.missing_keys)
    assert reads_attributes(grown) and not reads_attributes(plain)
    s, req = drawn(grid, 64, 5)
    data = batchable(frame, s, grid, None, (Hierarchy(grid), req.attrs))
    with torch.no_grad():
        before = batchable(frame, s, grid).scores(plain, slice(None))
        after = data.scores(grown, slice(None))
    assert torch.equal(before, after)
    scale = train_head_alone(grown, after, data.pending)
    assert scale >= 1.0 and float(grown.attribute_head.scale) == scale
    learning = [n for n, p in grown.named_parameters() if p.requires_grad]
    assert learning and all(n.startswith("attribute_head.") for n in learning)


def test_the_policy_lets_a_reading_network_decide_and_its_onnx_copy_agrees(grid, regions):
    """A head set by hand to prefer the lowest class: the policy's answers follow the network, not the rule, on
    the states where the classes differ; a vehicle that can finish nothing still goes to charge."""
    net, frame = net_of(grid, regions, "fast", True)
    head = net.attribute_head.mlp
    with torch.no_grad():
        for layer in head:
            if isinstance(layer, torch.nn.Linear):
                layer.weight.zero_()
                layer.bias.zero_()
        k = FEATURES.index("priority")
        head[0].weight[0, k] = -1.0            # ReLU(-priority): positive below class 0 only, so use bias
        head[0].bias[0] = 1.0                  # 1 - priority/3 > 0 for classes up to 2
        head[2].weight[0, 0] = 1.0
        head[4].weight[0, 0] = 1.0
        net.attribute_head.scale.fill_(1e4)    # far above the network's own scores
    net.eval()
    s, req = drawn(grid, 400, 5)
    policy = ModelPolicy({5: net}, frame)
    policy.export_one = False
    rule = Hierarchy(grid)
    chosen, confidence = policy.decide(grid, req, rule)
    charge = rule.charge(req, rule.feasible(req))
    assert (chosen[charge >= 0] == -1 - charge[charge >= 0]).all() and (charge >= 0).any()
    rows = np.flatnonzero(charge < 0)
    slot_class = {}
    for i in rows:
        slot_class = dict(zip(req.pending[i], req.attrs.priority[i]))
        assert slot_class[chosen[i]] == min(slot_class.values())
    mixed = [i for i in rows if len(set(req.attrs.priority[i])) > 1]
    rule_chosen = rule.choose(req)
    assert mixed and any(chosen[i] != rule_chosen[i] for i in mixed)
    x = torch.cat([torch.from_numpy(render(frame, req.vehicle[:1], req.pending[:1], s.dest[:1])).float(),
                   torch.from_numpy(render_features(frame, req.pending[:1], rule.features(req)[:1]))], 1)
    fast = for_one(net, x)
    assert fast is not net
    with torch.no_grad():
        assert torch.allclose(fast(x), net(x), rtol=1e-4, atol=1e-2)


def test_a_floor_network_scores_marks_at_dispatch_as_it_scores_the_rendered_state(grid, regions):
    """Dispatch hands a floor network the states' marks (core.marks) and runs the attribute head in numpy: the
    scores of the pending slots are those of the network's forward pass on the rendered images with torch's
    layers (grad enabled), and so are the decisions."""
    net, frame = net_of(grid, regions, "floor", True)
    with torch.no_grad():
        for layer in net.attribute_head.mlp:
            if isinstance(layer, torch.nn.Linear):
                layer.weight.normal_(0, 0.5)
    net.eval()
    s, req = drawn(grid, 300, 5)
    features = Hierarchy(grid).features(req)
    policy = ModelPolicy({5: net}, frame)
    marked = policy.scores(5, req.vehicle, req.pending, s.dest, features)
    x = torch.cat([torch.from_numpy(render(frame, req.vehicle, req.pending, s.dest)).float(),
                   torch.from_numpy(render_features(frame, req.pending, features))], 1)
    with torch.enable_grad():
        rendered = net(x).detach()
    at = torch.from_numpy(req.pending)
    assert torch.allclose(marked.gather(1, at), rendered.gather(1, at), rtol=1e-5, atol=1e-4)
    assert (marked.gather(1, at).argmax(1) == rendered.gather(1, at).argmax(1)).all()
    assert not torch.allclose(policy.scores(5, req.vehicle, req.pending, s.dest, features * 0).gather(1, at),
                              marked.gather(1, at), atol=1e-2)          # the features move the scores


@pytest.mark.slow
def test_make_layout_with_train_attributes_gives_the_promoted_model_a_head_that_alone_trains(onboarded_copy,
                                                                                           monkeypatch, capsys):
    """Turning train.attributes on in layout.yaml: `make layout` starts from the promoted model (not a scratch run),
    trains the new head alone, and promotes a model that reads attributes, decides every state without them as
    the old one did, and does better than it on states with them."""
    import json
    from pathlib import Path

    from pipeline import onboard
    from pipeline.artifacts.models import load_model
    from pipeline.artifacts.npz import load_layout, load_regions
    from pipeline.core.learn import accuracy
    layout, out = onboarded_copy / "layouts/tiny", onboarded_copy / "artifacts/tiny"
    grid, regions = load_layout(out / "layout.npz"), load_regions(out)
    frame = frame_of(grid)
    old = load_model(out / "promoted/model-s1.pt", grid, regions, frame)[0]
    text = (layout / "layout.yaml").read_text().replace("train: {epochs: 2,", "train: {attributes: true, epochs: 2,")
    assert "attributes: true" in text
    (layout / "layout.yaml").write_text(text)
    monkeypatch.chdir(onboarded_copy)
    capsys.readouterr()
    code = onboard.run(Path("layouts/tiny"), Path("artifacts"))
    printed = capsys.readouterr().out
    assert code == 0, printed
    assert "gains the attribute head" in printed and "only the head trains" in printed, printed
    new = load_model(out / "promoted/model-s1.pt", grid, regions, frame)[0]
    assert reads_attributes(new) and not reads_attributes(old)
    card = json.loads((out / "promoted/card.json").read_text())
    assert card["scenarios"]["s1"]["model_config"]["attributes"] is True
    s, req = drawn(grid, 2000, 3, seed=5)
    plain = batchable(frame, s, grid)
    with torch.no_grad():
        before = plain.scores(old, slice(None)).masked_fill(~plain.mask, float("-inf")).argmax(1)
        after = plain.scores(new, slice(None)).masked_fill(~plain.mask, float("-inf")).argmax(1)
    assert torch.equal(before, after)
    rule = Hierarchy(with_chargers(grid, Hierarchy(grid)))         # as training drew them: docks stand in
    with_attrs = batchable(frame, s, grid, None, (rule, req.attrs))
    ours, theirs = accuracy(new, with_attrs), accuracy(old, with_attrs)
    assert ours > theirs + 0.2, (ours, theirs)


def test_a_head_calibrated_again_decides_in_its_new_scale():
    """The head's inference copy folds its scale in: a calibration after a decision (a layout setting a pretrained head
    to its floor's spread) is read by the next one, not the copy of the scale before it."""
    from pipeline.core.attrhead import AttributeHead
    torch.manual_seed(0)
    head = AttributeHead().eval()
    torch.nn.init.normal_(head.mlp[-1].weight)
    features = torch.rand(2, 4, N_FEATURES)
    with torch.no_grad():
        before = head(features)                                 # the numpy copy, at scale 1
        assert head.calibrate(torch.tensor([[0.0, 10.0, 3.0]]), torch.tensor([[0, 1]])) == 10.0
        after = head(features)
    assert torch.allclose(after, before * 10, rtol=1e-4, atol=1e-5)
    head.train()
    assert torch.allclose(head(features), after, rtol=1e-4, atol=1e-5)      # as torch computes it


def test_a_pretrained_start_gains_the_head_when_train_attributes_asks(grid):
    """A layout with train.attributes takes a pretrained floor model with the head, at the floor's own stride, and one
    without it without (the pretrained model's own head, pretrain.head_epochs, is the layout's to take or leave)."""
    from pipeline.core.model import ModelConfig
    from pipeline.core.pretrain import pretrained_config
    saved = ModelConfig(preset="floor", coords="cells", blocks="pool", stride=4).to_dict()
    assert "attributes" not in saved
    frame = frame_of(grid)
    train = Settings().train
    assert pretrained_config(saved, train, frame).attributes is False
    cfg = pretrained_config(saved, dataclasses.replace(train, attributes=True), frame)
    assert cfg.attributes is True and cfg.preset == "floor" and cfg.blocks == "pool"
    with_head = {**saved, "attributes": True}
    assert pretrained_config(with_head, train, frame).attributes is False


@pytest.mark.parametrize("preset", ["fast", "floor"])
def test_a_reading_network_given_the_five_channels_alone_decides_the_state_as_one_without_attributes(
        grid, regions, preset):
    """Callers that render only the five channels (bench's baselines, an exported graph of today's shape) get the
    network's decision on a state without attributes: the scores with every task PLAIN less the one score the
    head adds to each task."""
    net, frame = net_of(grid, regions, preset, True)
    with torch.no_grad():
        net.attribute_head.mlp[-1].weight.normal_()
        net.attribute_head.mlp[-1].bias.fill_(0.3)
    net.eval()
    s, req = drawn(grid, 32, 5, attrs=False)
    x5 = torch.from_numpy(render(frame, s.vehicle, s.pending, s.dest)).float()
    x14 = torch.cat([x5, torch.from_numpy(render_features(frame, s.pending, Hierarchy(grid).features(req)))], 1)
    mask = torch.zeros(32, len(grid.task_ids), dtype=torch.bool).scatter_(1, torch.from_numpy(s.pending), True)
    with torch.no_grad():
        shift = (net(x14) - net(x5))[mask].view(32, 5)
    assert shift.abs().max() > 0.1 and torch.allclose(shift, shift[:, :1].expand(-1, 5), atol=1e-3)


@pytest.mark.slow
def test_a_network_with_the_head_trained_from_scratch_learns_the_floor_first_then_its_head_alone(tmp_path, capsys):
    """train.attributes from scratch: the network trains on states without attributes for its epochs, then the head
    alone for as many (stages/train.py fit_then_head): two epochs in the curves, the second phase announced, and the
    saved model reads attributes with its head's scale set."""
    from conftest import draw_paper_layout
    from pipeline.stages import ingest, scenarios, segment, train
    layout = draw_paper_layout(tmp_path / "scratch")
    with open(layout / "layout.yaml", "a") as f:
        f.write("scenarios:\n  - {name: s1, vehicles: 4, pending: 3, train: 640, test: 50}\n"
                "train: {attributes: true, epochs: 1, holdout: 50, batch_size: 32, channels: 8, dilations: [1, 2], "
                "threads: 1}\n")
    art = tmp_path / "artifacts"
    for stage in (ingest, segment, scenarios):
        stage.run(layout, art)
    history = train.run(layout, art, progress=True)["s1"]
    printed = capsys.readouterr().out
    assert "now its attribute head alone" in printed and len(history["epoch"]) == 2
    estimates = [line for line in printed.splitlines() if ": estimated " in line]
    assert len(estimates) == 2 and "phase 1 of 2" in estimates[0] and "up to 1 epochs more" in estimates[0] \
        and "phase 2 of 2" in estimates[1]
    saved = torch.load(art / layout.name / "train/s1/model.pt", weights_only=True)
    assert saved["model_config"]["attributes"] is True
    assert float(saved["model"]["attribute_head.scale"]) >= 1.0
