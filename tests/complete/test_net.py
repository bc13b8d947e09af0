"""The level network: voxel groups, causality, sizes, the two code paths, tiling, and training."""
import itertools

import numpy as np
import pytest
import torch

from complete.network.groups import GROUPS, OFFSETS, merge_groups, split_groups
from complete.network.hierarchy import LevelRunner, ScanComplete, Tiling
from complete.network.level import LevelNet, preset
from complete.network.numerics import Numerics, choose_numerics
from complete.training.loss import encode_targets, level_loss
from semantics.class_weights import class_weights

#: fp32 sums of a few hundred products in another order (tiles, oneDNN's blocking) differ by
#: rounding only; the issue's bound for tiled against whole-scene inference.
TILED_ATOL = 1e-4


def random_net(config, seed=0, std=0.3) -> LevelNet:
    """A level network with every weight random (the zero-initialised block outputs too), so that
    every input reaches every output it may reach."""
    torch.manual_seed(seed)
    net = LevelNet(config)
    for p in net.parameters():
        torch.nn.init.normal_(p, std=std)
    return net.eval()


def random_scan(shape, seed=0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    scan = rng.uniform(-1, 1, (2,) + tuple(shape)).astype(np.float32)
    scan[1] = scan[1] > -0.3
    scan[0][scan[1] == 0] = -1
    return scan


def slow_split(x: np.ndarray) -> list[np.ndarray]:
    """Reference: group g holds voxel (2i + a, 2j + b, 2k + c), padded with 0 past odd ends."""
    out = []
    cells = [(s + 1) // 2 for s in x.shape]
    for a, b, c in OFFSETS:
        g = np.zeros(cells, x.dtype)
        for i, j, k in itertools.product(*map(range, cells)):
            v = (2 * i + a, 2 * j + b, 2 * k + c)
            if all(p < s for p, s in zip(v, x.shape)):
                g[i, j, k] = x[v]
        out.append(g)
    return out


@pytest.mark.parametrize("shape", [(4, 6, 8), (5, 3, 7), (1, 2, 3), (6, 5, 4)])
def test_split_and_merge_voxel_groups_against_the_slow_reference(shape):
    x = np.random.default_rng(1).normal(size=shape).astype(np.float32)
    groups = split_groups(torch.from_numpy(x)[None, None])
    assert groups.shape[:3] == (1, GROUPS, 1)
    for g, ref in enumerate(slow_split(x)):
        np.testing.assert_array_equal(groups[0, g, 0].numpy(), ref)
    np.testing.assert_array_equal(merge_groups(groups, shape)[0, 0].numpy(), x)


CAUSAL_CONFIGS = {
    "per-group": preset("tiny", 0),
    "shared": preset("tiny", 0, group_weights="shared"),
    "no coarse level": preset("tiny", 2),
}


def causality_violations(net: LevelNet, seed: int = 0) -> list[int]:
    """The groups g whose teacher-forced prediction changes when the earlier-group input (the
    ground truth fed to the network) changes in groups g..7 only."""
    torch.manual_seed(seed)
    size = (6, 4, 6)
    scan = torch.randn(1, 2, *size)
    coarse = torch.randn(1, 13, 3, 2, 3) if net.config.coarse else None
    prev = torch.randn(1, 13, *size)
    with torch.no_grad():
        base = net(scan, coarse, prev)
    bad = []
    for g in range(GROUPS):
        changed = split_groups(prev).clone()
        changed[:, g:] = torch.randn_like(changed[:, g:]) * 5
        with torch.no_grad():
            out = net(scan, coarse, merge_groups(changed))
        if not (torch.allclose(out.tdf[:, g], base.tdf[:, g], atol=1e-5)
                and torch.allclose(out.semantics[:, g], base.semantics[:, g], atol=1e-5)):
            bad.append(g)
    return bad


@pytest.mark.parametrize("name", CAUSAL_CONFIGS)
def test_a_group_does_not_see_itself_or_later_groups(name):
    net = random_net(CAUSAL_CONFIGS[name])
    assert causality_violations(net) == []


class LeakingNet(LevelNet):
    """A deliberately broken variant: group g also reads group g's own ground truth."""

    def prev_mask(self):
        return torch.ones(GROUPS, GROUPS).tril(0)


def test_the_causality_check_catches_a_leaking_network():
    net = random_net(CAUSAL_CONFIGS["per-group"])
    leaking = LeakingNet(net.config)
    leaking.load_state_dict(net.state_dict())
    assert causality_violations(leaking.eval()) == list(range(GROUPS))


def test_earlier_groups_change_the_prediction():
    """The autoregressive input is used at all: changing group 0 changes the later groups."""
    net = random_net(CAUSAL_CONFIGS["per-group"])
    torch.manual_seed(3)
    scan, coarse, prev = torch.randn(1, 2, 6, 4, 6), torch.randn(1, 13, 3, 2, 3), torch.randn(1, 13, 6, 4, 6)
    changed = split_groups(prev).clone()
    changed[:, 0] += 1
    with torch.no_grad():
        a, b = net(scan, coarse, prev), net(scan, coarse, merge_groups(changed))
    assert torch.allclose(a.tdf[:, 0], b.tdf[:, 0])
    assert not torch.allclose(a.tdf[:, 1:], b.tdf[:, 1:])


def test_decode_labels_follows_the_tdf():
    """Surface gets the best non-empty class, a truncated (or NaN) TDF gets empty, and elsewhere
    the most likely class; label_regions, which the calibration reads, names the same voxel sets."""
    from complete.network.level import decode_labels, label_regions

    tdf = torch.tensor([0.5, 1.0, 2.0, 2.0, 3.0, float("nan")])
    logits = torch.full((6, 12), -1.0)
    logits[:, 0] = 5.0  # empty is the most likely class everywhere
    logits[:, 4] = 1.0  # floor the best non-empty one
    logits[3, 7] = 6.0  # off the surface, sofa beats empty
    assert decode_labels(logits, tdf).tolist() == [4, 4, 0, 7, 0, 0]
    surface, empty = label_regions(tdf)
    assert surface.tolist() == [True, True, False, False, False, False]
    assert empty.tolist() == [False, False, False, False, True, True]
    surface_np, empty_np = label_regions(tdf.numpy())
    assert surface_np.tolist() == surface.tolist() and empty_np.tolist() == empty.tolist()


@pytest.mark.parametrize("name", ["per-group", "shared", "non-autoregressive", "probabilistic"])
def test_inference_group_pass_equals_the_training_pass(name):
    """The two code paths (all groups at once with a masked concatenation, and one group's pass
    on its sub-lattice) compute the same function."""
    config = {"per-group": preset("tiny", 0), "shared": preset("tiny", 0, group_weights="shared"),
              "non-autoregressive": preset("tiny", 0, autoregressive=False),
              "probabilistic": preset("tiny", 0, tdf_head="probabilistic", tdf_bins=8)}[name]
    net = random_net(config, std=0.2)
    torch.manual_seed(5)
    scan, coarse, prev = torch.randn(2, 2, 8, 6, 4), torch.randn(2, 13, 4, 3, 2), torch.randn(2, 13, 8, 6, 4)
    with torch.no_grad():
        train = net(scan, coarse, prev)
        shared = net.shared_features(scan, coarse)
        prev_f = None
        if net.prev is not None:
            prev_f = net.prev_features(split_groups(prev).flatten(0, 1)).unflatten(0, (2, GROUPS)).flatten(1, 2)
        for g in range(GROUPS):
            out = net.predict_group(shared, prev_f, g)
            torch.testing.assert_close(out.tdf, train.tdf[:, g], atol=1e-5, rtol=1e-5)
            torch.testing.assert_close(out.semantics, train.semantics[:, g], atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("name", ["per-group", "shared", "non-autoregressive"])
def test_own_predictions_are_what_inference_feeds_the_later_groups(name):
    """Self-fed training reads the network's own earlier groups exactly as inference makes them."""
    config = {"per-group": preset("tiny", 1, levels=2), "shared": preset("tiny", 1, levels=2, group_weights="shared"),
              "non-autoregressive": preset("tiny", 1, levels=2, autoregressive=False)}[name]
    net = random_net(config, std=0.2)
    scan = random_scan((8, 6, 10), 3)
    rng = np.random.default_rng(4)
    coarse = (rng.uniform(0, 3, (4, 3, 5)).astype(np.float32), rng.integers(0, 12, (4, 3, 5)).astype(np.uint8))
    result = LevelRunner(net, "cpu", Numerics("fp32"), max_memory=None).run(scan, coarse)
    tdf, labels = result.tdf, result.labels
    from complete.network.level import encode_prediction_t

    coarse_t = encode_prediction_t(torch.from_numpy(coarse[0]), torch.from_numpy(coarse[1]))[None]
    own = net.own_predictions(torch.from_numpy(scan)[None], coarse_t)
    expected = encode_prediction_t(torch.from_numpy(tdf), torch.from_numpy(labels))[None]
    assert own.shape == (1, 13, 8, 6, 10)
    torch.testing.assert_close(own, expected, atol=1e-5, rtol=1e-5)
    assert not own.requires_grad


@pytest.mark.parametrize("shape", [(9, 7, 5), (8, 6, 4), (1, 3, 2)])
def test_output_has_the_input_size(shape):
    nets = [random_net(preset("tiny", lv)) for lv in range(3)]
    model = ScanComplete(nets, numerics="fp32")
    scans, s = [], shape
    for lv in range(3):
        scans.append(random_scan(s, lv))
        s = tuple(max(1, x // 2) for x in s)
    for lv, result in enumerate(model.complete_levels(scans)):
        tdf, labels = result.tdf, result.labels
        assert tdf.shape == labels.shape == scans[lv].shape[1:]
        assert tdf.dtype == np.float32 and labels.dtype == np.uint8
        assert tdf.min() >= 0 and tdf.max() <= 3
        assert labels.max() < 12


@pytest.mark.parametrize("max_memory", [None, 1], ids=["scene-sized feature maps", "recomputed per tile"])
def test_tiled_inference_equals_whole_scene_inference(max_memory):
    nets = [random_net(preset("tiny", lv), seed=lv) for lv in range(2)]
    for net in nets:  # a level of the hierarchy: conditioned on the coarser one, per-group weights
        assert net.config.level < 2
    nets[1] = random_net(preset("tiny", 1, levels=2), seed=1)
    model = ScanComplete(nets, numerics="fp32")
    shape = (23, 12, 19)  # cells 12 x 6 x 10: 2 x 2 x 2 tiles of 7 x 4 x 6 cells
    scans = [random_scan(shape, 0), random_scan(tuple(s // 2 for s in shape), 1)]
    whole = model.complete_levels(scans)
    tilings = [Tiling((12, 6, 10), (7, 4, 6)), Tiling((6, 3, 5), (6, 3, 5))]
    assert tilings[0].count == 8 and all(n > 1 for n in np.ceil(np.array(tilings[0].shape) / tilings[0].size))
    model.max_memory = max_memory  # 1 byte: no scene-sized map fits, every tile recomputes its features
    tiled = model.complete_levels(scans, tiling=tilings)
    for w, t in zip(whole, tiled):
        assert np.abs(w.tdf - t.tdf).max() <= TILED_ATOL
        assert np.mean(w.labels != t.labels) < 1e-3  # an argmax may flip where two classes tie to rounding


def test_tiles_are_chosen_from_the_memory_budget():
    net = random_net(preset("tiny", 0))
    runner = LevelRunner(net, "cpu", Numerics("fp32"), max_memory=None)
    big = runner.tiling((400, 64, 400))
    runner.max_memory = 50 * 2 ** 20
    small = runner.tiling((400, 64, 400))
    assert small.count > 1 and small.size[0] < small.shape[0]
    window = (small.size[0] + 2 * net.halo_cells) * (small.shape[1] + 2 * net.halo_cells) * (small.size[2] + 2 * net.halo_cells)
    assert window * runner.bytes_per_cell() <= runner.max_memory * 1.05
    assert big.count <= small.count


def test_training_loss_goes_down_on_a_tiny_batch():
    torch.manual_seed(0)
    net = LevelNet(preset("tiny", 1))
    size = (8, 8, 8)
    tdf = torch.full((2, 1) + size, 3.0)
    tdf[:, :, :, 2:4] = torch.linspace(0, 1, 2)[None, None, None, :, None]  # a floor
    labels = torch.zeros((2,) + size, dtype=torch.long)
    labels[tdf[:, 0] < 3] = 4
    scan = torch.stack([tdf[:, 0] / 3, (torch.rand((2,) + size) > 0.5).float()], 1)
    coarse = torch.zeros(2, 13, 4, 4, 4)
    opt = torch.optim.Adam(net.parameters(), 3e-3)
    weights = torch.from_numpy(class_weights())
    losses = []
    for _ in range(40):
        loss, _ = level_loss(net, net(scan, coarse, encode_targets(tdf, labels)), tdf, labels, weights, 1.0)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert np.mean(losses[-5:]) < 0.5 * np.mean(losses[:5])


def test_numerics_follow_the_cpu_flags(monkeypatch):
    import complete.network.numerics as numerics

    monkeypatch.setattr(numerics, "cpu_flags", lambda: frozenset({"avx512f", "amx_bf16"}))
    assert choose_numerics("cpu").mode == "bf16"
    monkeypatch.setattr(numerics, "cpu_flags", lambda: frozenset({"avx512f"}))
    assert choose_numerics("cpu").mode == "fp32-channels-last"
    assert choose_numerics("cpu", "fp32").mode == "fp32"
