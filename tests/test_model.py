"""The highway networks: the paper's architecture exactly, the fast preset's shapes, one optimisation step."""
import numpy as np
import pytest
import torch

from pipeline.core.losses import hinge_loss, masked_ce, pending_hinge, ranked_ce
from pipeline.core.model import NORMS, FastNet, HighwayConv, ModelConfig, PaperNet, n_params
from pipeline.core.runtime import OnnxNet, for_one


def conv(cin, cout, k=3):
    return cin * cout * k * k + cout


def test_paper_net_has_the_papers_layers_and_parameter_count():
    net = PaperNet(n_slots=64)
    highway = [m for m in net.modules() if isinstance(m, HighwayConv)]
    assert len(highway) == 25                                    # five modules of five highway layers
    # H and T are one conv with 2 x 64 outputs: two 3x3x64 convolutions
    assert all(m.ht.out_channels == 2 * 64 and m.ht.kernel_size == (3, 3) for m in highway)
    strided = [m for m in net.modules() if isinstance(m, torch.nn.Conv2d) and m.stride == (2, 2)]
    assert len(strided) == 5 and all(m.out_channels == 64 for m in strided)
    fcs = [m for m in net.modules() if isinstance(m, torch.nn.Linear)]
    assert [m.out_features for m in fcs] == [2048, 2048, 64]
    # stem 5->64, 25 highway layers (H and T), 5 reductions, the 3x3x128 conv, 2048, 2048, 64 outputs
    expected = (conv(5, 64) + 25 * 2 * conv(64, 64) + 5 * conv(64, 64) + conv(64, 128)
                + (128 * 1 * 1 * 2048 + 2048) + (2048 * 2048 + 2048) + (2048 * 64 + 64))
    assert n_params(net) == expected
    print(f"paper preset: {n_params(net):,} parameters")


@pytest.mark.slow                      # the full paper network on CPU
def test_paper_net_one_optimisation_step_lowers_the_hinge_loss():
    torch.manual_seed(0)
    net = PaperNet(n_slots=64)
    x = (torch.rand(10, 5, 22, 10) > 0.9).float()                # batch size 10, as in the paper
    y = torch.randint(0, 64, (10,))
    assert net(x).shape == (10, 64)
    opt = torch.optim.SGD(net.parameters(), lr=0.01)
    before = hinge_loss(net(x), y, 64)
    opt.zero_grad()
    before.backward()
    opt.step()
    after = hinge_loss(net(x), y, 64)
    assert after.item() < before.item()


def test_paper_net_scores_depend_on_the_input_at_the_start():
    # PyTorch's default init left the spread of the scores over inputs at ~1e-7 (training sat at chance).
    torch.manual_seed(0)
    net = PaperNet(n_slots=64)
    x = (torch.rand(16, 5, 22, 10) < 0.05).float()
    with torch.no_grad():
        spread = net(x).std(0).mean().item()
    assert spread > 1e-4
    gates = torch.cat([m.ht.bias[m.channels:] for m in net.modules() if isinstance(m, HighwayConv)])
    assert torch.all(gates == -2.0)                              # the gate biases survive the init


@pytest.mark.slow                      # the full paper network on CPU
def test_paper_net_input_standardisation_removes_the_static_channels():
    # The obstacle and free channels are the same in every state: fitted, they contribute nothing, and
    # the one-pixel marks are scaled to unit spread (without this the net sat at chance).
    torch.manual_seed(0)
    net = PaperNet(n_slots=64, in_shape=(5, 22, 10))
    n = 64
    x = torch.zeros(n, 5, 22, 10)
    x[:, 3, :, :2] = 1.0                                         # a static wall
    x[:, 4, :, 2:] = 1.0                                         # static free floor
    x[:, 0].view(n, -1)[torch.arange(n), torch.randint(0, 220, (n,))] = 1.0   # the vehicle
    with torch.no_grad():
        before = net(x).std(0).mean().item()
    net.fit_input(x)
    z = (x - net.in_mean) * net.in_scale
    assert torch.all(z[:, 3:] == 0)                              # static channels vanish
    varying = x[:, 0].std(0) > 0
    assert torch.allclose(z[:, 0].std(0)[varying], torch.ones(int(varying.sum())), atol=1e-4)
    with torch.no_grad():
        after = net(x).std(0).mean().item()
    assert after > 3 * before                                    # the scores now follow the marks
    state = net.state_dict()                                     # saved with the weights
    assert "in_mean" in state and "in_scale" in state


def test_hinge_loss_is_the_papers_formula():
    scores = torch.tensor([[0.5, -2.0, 1.5]])
    # y = (+1, -1, -1): max(0, 1 - 0.5) + max(0, 1 - 2) + max(0, 1 + 1.5), averaged over 3 slots
    assert torch.isclose(hinge_loss(scores, torch.tensor([0]), 3), torch.tensor((0.5 + 0.0 + 2.5) / 3))


def test_highway_layer_is_the_formula():
    torch.manual_seed(0)
    layer = HighwayConv(4, dilation=2)
    x = torch.randn(2, 4, 7, 6)
    h = torch.nn.functional.conv2d(x, layer.ht.weight[:4], layer.ht.bias[:4], padding=2, dilation=2)
    t = torch.sigmoid(torch.nn.functional.conv2d(x, layer.ht.weight[4:], layer.ht.bias[4:], padding=2, dilation=2))
    assert torch.allclose(layer(x), torch.relu(h) * t + x * (1 - t), atol=1e-6)


def test_ranked_loss_is_the_cross_entropy_of_each_next_choice():
    scores = torch.tensor([[2.0, 0.5, -1.0, 3.0]])
    mask = torch.tensor([[True, True, True, False]])
    order = torch.tensor([[1, 0, 2]])
    first = torch.log_softmax(torch.tensor([2.0, 0.5, -1.0]), 0)[1]
    second = torch.log_softmax(torch.tensor([2.0, -1.0]), 0)[0]
    assert torch.isclose(ranked_ce(scores, order, mask), -(first + second) / 2)
    two = torch.tensor([[True, True, False, False]])             # two pending: only the choice counts
    assert torch.isclose(ranked_ce(scores, torch.tensor([[1, 0]]), two), masked_ce(scores, torch.tensor([1]), two))
    assert torch.isclose(ranked_ce(scores, order, mask, depth=1), -first)          # train.rank_depth: the first choice
    assert torch.isclose(ranked_ce(scores, order, mask, depth=5), -(first + second) / 2)   # deeper than P - 1: all


def test_ranked_loss_with_ties_takes_any_tied_task():
    """train.ties "any": a term's target is every pending slot tied with the next choice; untied, the plain loss."""
    scores = torch.tensor([[2.0, 0.5, -1.0, 3.0]])
    mask = torch.tensor([[True, True, True, False]])
    order = torch.tensor([[1, 0, 2]])
    assert torch.isclose(ranked_ce(scores, order, mask, ties=torch.tensor([[0, 1, 2]])), ranked_ce(scores, order, mask))
    tied = torch.tensor([[0, 0, 1]])                               # slots 1 and 0 tie first
    p = torch.softmax(torch.tensor([2.0, 0.5, -1.0]), 0)
    second = torch.log_softmax(torch.tensor([2.0, -1.0]), 0)[0]    # slot 0 among 0 and 2: it stays tied with itself
    assert torch.isclose(ranked_ce(scores, order, mask, ties=tied), -(torch.log(p[0] + p[1]) + second) / 2)
    # Swapping the scores of the two tied slots leaves the first term as it is.
    swapped = torch.tensor([[0.5, 2.0, -1.0, 3.0]])
    assert torch.isclose(ranked_ce(swapped, order, mask, ties=tied, depth=1), ranked_ce(scores, order, mask, ties=tied, depth=1))
    assert not torch.isclose(ranked_ce(swapped, order, mask, depth=1), ranked_ce(scores, order, mask, depth=1))


def test_highway_layer_carries_its_input_when_the_gate_is_closed():
    layer = HighwayConv(8, dilation=2, gate_bias=-30.0)
    x = torch.randn(2, 8, 6, 5)
    assert torch.allclose(layer(x), x, atol=1e-6)


def test_fast_net_scores_every_slot_and_masks_the_others():
    s, h, w = 6, 4, 5
    pick = np.arange(s) * 3
    masks = np.zeros((2, h * w), np.float32)
    masks[0, :10], masks[1, 10:] = 1, 1
    net = FastNet(pick, np.array([0, 0, 0, 1, 1, 1]), masks, ModelConfig(channels=8, dilations=(1, 2), head=16))
    x = torch.zeros(3, 5, h, w)
    mask = torch.zeros(3, s, dtype=torch.bool)
    mask[:, :2] = True
    scores = net(x, mask)
    assert scores.shape == (3, s)
    assert (scores[:, 2:] <= -1e4 + 1).all() and (scores[:, :2] > -1e3).all()
    loss = masked_ce(net(x), torch.tensor([0, 1, 0]), mask)
    loss.backward()
    assert all(p.grad is not None for p in net.parameters())


@pytest.mark.parametrize("norm", NORMS)
def test_fast_net_norm_choices_build_and_train(norm):
    torch.manual_seed(0)
    pick = np.array([3, 5, 7, 20, 22, 24])
    masks = np.zeros((2, 30), np.float32)
    masks[0, :15], masks[1, 15:] = 1, 1
    net = FastNet(pick, np.array([0, 0, 0, 1, 1, 1]), masks,
                  ModelConfig(channels=8, dilations=(1, 2), head=16, norm=norm))
    x = (torch.rand(4, 5, 5, 6) > 0.8).float()
    loss = masked_ce(net(x), torch.tensor([0, 1, 0, 2]), torch.ones(4, 6, dtype=torch.bool))
    loss.backward()
    assert all(p.grad is not None for p in net.parameters())      # every norm's parameters are used
    n_norms = sum(isinstance(m, torch.nn.LayerNorm) for m in net.modules())
    assert n_norms == {"group": 4, "joint": 1}[norm]


def test_fast_net_refuses_an_unknown_norm():
    with pytest.raises(ValueError, match="norm 'batch'"):
        FastNet(np.array([0]), np.array([0]), np.ones((1, 4), np.float32), ModelConfig(norm="batch"))


def test_pending_hinge_is_the_hinge_over_the_pending_slots():
    scores = torch.tensor([[0.5, -2.0, 1.5, 9.0]])
    order = torch.tensor([[2, 0]])                                # oracle's choice slot 2, then slot 0; 1, 3 not pending
    # y = +1 at slot 2, -1 at slot 0: (max(0, 1 - 1.5) + max(0, 1 + 0.5)) / 2
    assert torch.isclose(pending_hinge(scores, order), torch.tensor((0.0 + 1.5) / 2))


@pytest.mark.parametrize("shape", [(5, 6), (7, 9)])            # even and odd sides: the blocks are padded up
def test_strided_fast_net_keeps_every_cell_of_a_block_apart(shape):
    # The trunk runs on 2 x 2 blocks, but the scores still depend on which cell of a block the vehicle is in.
    torch.manual_seed(0)
    h, w = shape
    pick = np.array([0, w - 1, h * w - 1])
    masks = np.ones((1, h * w), np.float32)
    net = FastNet(pick, np.zeros(3, np.int64), masks,
                  ModelConfig(channels=8, dilations=(1, 2), head=16, stride=2, vehicle_fc=False)).eval()
    x = torch.zeros(4, 5, h, w)
    for i, (r, c) in enumerate([(0, 0), (0, 1), (1, 0), (1, 1)]):  # the four cells of the first block
        x[i, 0, r, c] = 1
    with torch.no_grad():
        scores = net(x)
    assert scores.shape == (4, 3)
    assert len({tuple(s.round(decimals=5).tolist()) for s in scores}) == 4
    loss = masked_ce(net(x), torch.tensor([0, 1, 2, 0]), torch.ones(4, 3, dtype=torch.bool))
    loss.backward()
    assert all(p.grad is not None for p in net.parameters())


def test_fast_net_refuses_a_stride_below_one():
    with pytest.raises(ValueError, match="stride 0"):
        FastNet(np.array([0]), np.array([0]), np.ones((1, 4), np.float32), ModelConfig(stride=0))


def test_fast_net_aisle_counts_are_the_rules_counts_and_off_by_default(paper_grid):
    # The option's inputs are the counts the oracle compares (destinations per aisle), read off the image;
    # off, the model's config dict has no such key, so earlier files and run fingerprints are unchanged.
    from pipeline.core.metrics import coverage_states
    from pipeline.core.oracle import aisle_counts
    from pipeline.core.states import frame_of, render
    frame, ta = frame_of(paper_grid), paper_grid.task_aisle
    masks = np.zeros((2, frame.shape[0] * frame.shape[1]), np.float32)
    for a in range(2):
        masks[a, frame.pick[ta == a]] = 1                             # each aisle's pick cells
    cfg = ModelConfig(channels=8, dilations=(1,), head=16, aisle_counts=True)
    net = FastNet(frame.pick, ta, masks, cfg)
    s = coverage_states(paper_grid, 8, 5, 64, 0)
    x = torch.as_tensor(render(frame, s.vehicle, s.pending, s.dest)).float()
    got = net.aisle_marks(x).numpy()                                  # (N, S, 2)
    assert np.array_equal(got[:, :, 1], aisle_counts(ta, s.dest, 2)[:, ta])
    assert np.array_equal(got[:, :, 0], aisle_counts(ta, s.pending, 2)[:, ta])
    assert net.score[1].in_features == FastNet(frame.pick, ta, masks, ModelConfig(channels=8, dilations=(1,), head=16)
                                               ).score[1].in_features + 2
    assert "aisle_counts" not in ModelConfig().to_dict() and ModelConfig(**cfg.to_dict()) == cfg


@pytest.mark.parametrize("stride,aisle_counts", [(1, False), (2, False), (1, True)])
def test_the_onnx_runtime_copy_decides_other_states_as_the_network_does(stride, aisle_counts):
    # Exported on one state, it must not have baked that state in: other vehicles, tasks and destinations
    # get the same best pending slot as from the eager network, and scores within the export's tolerance.
    torch.manual_seed(0)
    h, w = 7, 9
    pick = np.array([1, 5, 30, 40, 55, 60])
    masks = np.zeros((2, h * w), np.float32)
    masks[0, :30], masks[1, 30:] = 1, 1
    net = FastNet(pick, np.array([0, 0, 0, 1, 1, 1]), masks,
                  ModelConfig(channels=8, dilations=(1, 2), head=16, stride=stride, aisle_counts=aisle_counts)).eval()
    with torch.no_grad():
        for p in (net.slot_embedding, net.vehicle_fc):
            p.normal_()                                            # not their zero start: every path counts
    rng = np.random.default_rng(0)

    def state():
        x = torch.zeros(1, 5, h, w)
        x.view(1, 5, -1)[0, 0, rng.integers(h * w)] = 1
        pending = rng.choice(6, 3, replace=False)
        x.view(1, 5, -1)[0, 1, pick[pending]] = 1
        x.view(1, 5, -1)[0, 2, pick[rng.choice(6, 2, replace=False)]] = 1
        x[0, 4] = 1
        return x, torch.from_numpy(pending)

    fast = for_one(net, state()[0])
    assert isinstance(fast, OnnxNet)                                # it did export
    for _ in range(20):
        x, pending = state()
        with torch.inference_mode():
            want = net(x)
        got = fast(x)
        assert got.shape == want.shape
        assert torch.allclose(got, want, rtol=1e-4, atol=1e-4)
        assert pending[got[0, pending].argmax()] == pending[want[0, pending].argmax()]


def test_the_export_cache_key_follows_the_weights_the_layers_and_the_shape():
    from pipeline.core.runtime import fingerprint
    pick, masks = np.array([1, 5, 30]), np.ones((1, 63), np.float32)

    def net(dilations=(1, 2), seed=0):
        torch.manual_seed(seed)
        return FastNet(pick, np.zeros(3, int), masks, ModelConfig(channels=4, dilations=dilations, head=8)).eval()
    x = torch.zeros(1, 5, 7, 9)
    key = fingerprint(net(), x)
    assert fingerprint(net(), x) == key                                   # the same network built again
    assert fingerprint(net(seed=1), x) != key                             # other weights
    assert fingerprint(net(dilations=(1, 4)), x) != key                   # same weights' shapes, other dilation
    assert fingerprint(net(), torch.zeros(1, 5, 7, 10)) != key            # another input shape
    changed = net()
    with torch.no_grad():
        changed.vehicle_fc[0, 0] += 1
    assert fingerprint(changed, x) != key


@pytest.mark.slow
def test_an_export_kept_in_the_cache_is_used_by_the_next_process_and_a_damaged_one_is_made_again(tmp_path,
                                                                                                   monkeypatch):
    import os

    from pipeline.artifacts import OnnxCache
    from pipeline.core import runtime
    torch.manual_seed(0)
    pick, masks = np.array([1, 5, 30]), np.ones((1, 63), np.float32)
    net = FastNet(pick, np.zeros(3, int), masks, ModelConfig(channels=4, dilations=(1,), head=8)).eval()
    x = torch.zeros(1, 5, 7, 9)
    x.view(1, 5, -1)[0, 0, 10] = x.view(1, 5, -1)[0, 1, pick] = 1
    store = OnnxCache(tmp_path / "cache")
    monkeypatch.setattr(runtime, "_EXPORTED", {})                   # a process that has exported nothing yet
    first = runtime.for_one(net, x, store)
    kept = store.path(runtime.store_key(runtime.fingerprint(net, x)))
    assert isinstance(first, OnnxNet) and kept.is_file() and list(store.folder.iterdir()) == [kept]
    made = kept.read_bytes()

    def no_export(*a, **k):
        raise AssertionError("exported again")
    real_export = torch.onnx.export
    monkeypatch.setattr(torch.onnx, "export", no_export)
    monkeypatch.setattr(runtime, "_EXPORTED", {})                   # the next process: from the cache
    assert torch.equal(runtime.for_one(net, x, store)(x), first(x))
    kept.write_bytes(b"not an onnx model")                          # a damaged file: exported again, stored anew
    monkeypatch.setattr(torch.onnx, "export", real_export)
    monkeypatch.setattr(runtime, "_EXPORTED", {})
    assert torch.equal(runtime.for_one(net, x, store)(x), first(x)) and kept.read_bytes() == made
    os.utime(kept, (0, 0))                                          # older than what comes next
    store.KEEP = 1                                                  # the cache keeps its newest exports only
    store.put("another", b"x")
    assert [p.name for p in store.folder.iterdir()] == ["another.onnx"]
    blocked = tmp_path / "a file"
    blocked.write_text("")
    monkeypatch.setattr(runtime, "_EXPORTED", {})                   # a cache that cannot be written: no error
    assert isinstance(runtime.for_one(net, x, OnnxCache(blocked / "cache")), OnnxNet)


def loop_ranked_ce_ties(scores, order, pending_mask, depth, ties):
    """ranked_ce's ties loss one pass per choice, as written first: the reference for the vectorised one."""
    mask, loss = pending_mask.clone(), 0.0
    rows = torch.arange(len(order))
    group = torch.full(scores.shape, -1, dtype=ties.dtype).scatter_(1, order, ties)
    for k in range(depth):
        masked = scores.masked_fill(~mask, -1e4)
        tied = mask & (group == ties[:, k:k + 1])
        loss = loss + (masked.logsumexp(1) - masked.masked_fill(~tied, -1e4).logsumexp(1)).mean()
        mask[rows, order[:, k]] = False
    return loss / depth


def test_ranked_loss_with_ties_equals_one_pass_per_choice():
    # Rows of 1-12 pending slots among 12, orders cut at 5 and padded with their last slot (retrain's),
    # tie groups of up to 3 along them.
    g = torch.Generator().manual_seed(3)
    n, s, width = 40, 12, 5
    scores = torch.randn(n, s, generator=g) * 4
    mask = torch.zeros(n, s, dtype=torch.bool)
    order = torch.empty(n, width, dtype=torch.long)
    ties = torch.empty(n, width, dtype=torch.long)
    for i in range(n):
        slots = torch.randperm(s, generator=g)[:1 + i % s]
        mask[i, slots] = True
        real = slots[:width]
        order[i] = torch.cat([real, real[-1:].repeat(width - len(real))])
        steps = (torch.rand(width - 1, generator=g) < 0.5).long()
        grp = torch.cat([torch.zeros(1, dtype=torch.long), steps.cumsum(0)])
        grp[len(real):] = grp[len(real) - 1]
        ties[i] = grp
    for depth in (1, 3, 4):
        a = ranked_ce(scores, order, mask, depth, ties)
        b = loop_ranked_ce_ties(scores, order, mask, depth, ties)
        assert torch.allclose(a, b, atol=1e-5), (depth, a, b)
    # gradients agree too, and a fully confident wrong model stays finite
    x = scores.clone().requires_grad_(True)
    ranked_ce(x, order, mask, 4, ties).backward()
    y = scores.clone().requires_grad_(True)
    loop_ranked_ce_ties(y, order, mask, 4, ties).backward()
    assert torch.allclose(x.grad, y.grad, atol=1e-6)
    far = torch.zeros(n, s).scatter_(1, order[:, -1:], 1e4)
    assert torch.isfinite(ranked_ce(far, order, mask, 4, ties))
