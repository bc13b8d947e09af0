"""The label decision rule: a per-class logit bias, fitted on a validation split (sc-calibrate)."""
import json
import shutil

import numpy as np
import pytest
import torch

from complete.cli.calibrate import main
from complete.network.checkpoints import load_level, set_decode
from complete.network.hierarchy import LevelRunner
from complete.network.numerics import Numerics
from complete.training.calibrate import decode, fit_label_bias


def test_the_fitted_bias_undoes_a_known_skew():
    """Logits that score every wall voxel 1.5 below furniture: the unbiased argmax calls
    the walls furniture, and the fitted bias (wall up, or furniture down, by about 1.5) recovers them."""
    rng = np.random.default_rng(0)
    n = 4000
    target = rng.choice([5, 10], n)  # furniture, wall
    logits = rng.normal(0, 0.3, (n, 12)).astype(np.float32)
    logits[np.arange(n), target] += 3.0
    logits[target == 10, 5] += 4.5  # walls look like furniture to this head
    tdf = np.zeros(n, np.float32)  # all on the surface: the best non-empty class wins
    bias, before, after = fit_label_bias(logits, tdf, target)
    assert before == pytest.approx(0.5, abs=0.05)  # walls all wrong, furniture all right
    assert after > 0.95 and bias[0] == 0
    assert 1.0 < bias[10] - bias[5] < 8.0
    np.testing.assert_array_equal(decode(logits, tdf, np.zeros(12, np.float32)) == target, logits.argmax(1) == target)


def test_the_rule_does_not_trade_a_frequent_class_for_a_rare_one():
    """Walls (90% of the voxels), most of them as window-like to the head as the windows: calling
    those windows gains the class average (every window for 80% of the walls) and loses the
    overall accuracy (0.9 -> 0.28). The class average alone makes that trade; the blended
    objective keeps the walls."""
    rng = np.random.default_rng(1)
    target = np.array([10] * 9000 + [11] * 1000)  # wall, window
    lean = rng.normal(0, 0.05, len(target))  # wall logit minus window logit
    lean[:1800] = 2.0  # the walls the head is sure of
    logits = rng.normal(0, 0.1, (len(target), 12)).astype(np.float32)
    logits[:, 11] = 3.0
    logits[:, 10] = 3.0 + lean
    tdf = np.zeros(len(target), np.float32)
    walls = target == 10
    cavg, _, _ = fit_label_bias(logits, tdf, target, accuracy_weight=0.0)
    blended, _, _ = fit_label_bias(logits, tdf, target)
    pred_cavg, pred = decode(logits, tdf, cavg), decode(logits, tdf, blended)
    assert np.mean(pred_cavg[walls] == 10) < 0.5 and np.mean(pred_cavg[~walls] == 11) > 0.9
    assert np.mean(pred[walls] == 10) > 0.7 and np.mean(pred == target) > np.mean(pred_cavg == target) + 0.3


def reference_fit(logits, tdf, target, grid, rounds):
    """The ascent written the slow way: every bias tried decodes every voxel again."""
    from complete.training.calibrate import objective

    bias = np.zeros(12, np.float32)
    best = objective(decode(logits, tdf, bias), target)
    for _ in range(rounds):
        improved = False
        for c in range(1, 12):
            keep = bias[c]
            for b in grid:
                bias[c] = b
                acc = objective(decode(logits, tdf, bias), target)
                if acc > best + 1e-9:
                    best, keep, improved = acc, b, True
            bias[c] = keep
        if not improved:
            break
    return bias, best


def test_the_fast_ascent_decodes_exactly_as_inference_does():
    """Logits on a coarse lattice, so that biased logits tie often; TDFs on the surface, off it
    and truncated: the fitted bias and accuracy are those of decoding every voxel for every bias."""
    rng = np.random.default_rng(3)
    n = 3000
    target = rng.integers(0, 12, n)
    logits = np.round(rng.normal(0, 1.0, (n, 12)) * 4) / 4
    logits[np.arange(n), target] += 0.75
    logits = logits.astype(np.float32)
    tdf = rng.choice([0.5, 2.0, 3.0], n).astype(np.float32)
    grid = tuple(np.round(np.linspace(-2.0, 2.0, 17), 3))
    bias, _, after = fit_label_bias(logits, tdf, target, grid=grid, rounds=2)
    ref_bias, ref_after = reference_fit(logits, tdf, target, grid, rounds=2)
    np.testing.assert_array_equal(bias, ref_bias)
    assert after == ref_after and np.any(bias != 0)


def test_a_label_bias_in_the_json_changes_what_inference_decodes(random_weights, tmp_path):
    weights = tmp_path / "w"
    shutil.copytree(random_weights, weights)
    net, _ = load_level(weights, 2)
    scan = np.random.default_rng(1).uniform(-1, 1, (2, 12, 8, 10)).astype(np.float32)
    scan[1] = 1
    runner = LevelRunner(net, "cpu", Numerics("fp32"), max_memory=None)
    unbiased = runner.run(scan, None)
    tdf, plain = unbiased.tdf, unbiased.labels
    bias = [0.0] * 12
    bias[7] = 50.0  # sofa wins everywhere a class is decoded
    set_decode(weights, 2, {"label_bias": bias})
    biased_net, doc = load_level(weights, 2)
    assert doc["decode"]["label_bias"][7] == 50.0
    biased = LevelRunner(biased_net, "cpu", Numerics("fp32"), max_memory=None).run(scan, None, logits=True)
    tdf2, labels, logits = biased.tdf, biased.labels, biased.logits
    np.testing.assert_array_equal(tdf, tdf2)  # the geometry is not touched: later groups read unbiased labels
    solid = tdf < 2.999
    assert solid.any() and (labels[solid] == 7).all() and (labels[~solid] == 0).all()
    assert not (plain[solid] == 7).all()
    assert logits.shape == (12,) + scan.shape[1:] and logits.dtype == np.float16
    assert torch.equal(torch.from_numpy(logits.argmax(0).astype(np.int64))[solid], torch.full((int(solid.sum()),), 7))


def test_a_bad_label_bias_fails_in_one_line(random_weights, tmp_path):
    from reconstruct.runtime.errors import CheckpointError

    weights = tmp_path / "w"
    shutil.copytree(random_weights, weights)
    set_decode(weights, 0, {"label_bias": [1.0, 2.0]})
    with pytest.raises(CheckpointError, match="label_bias must be 12 numbers"):
        load_level(weights, 0)


#: The JSON rounds the accuracies to 4 decimals (5e-5), and the fit decodes the float16 logits that
#: ``collect`` reads back where inference decodes float32 ones, so a voxel within float16's rounding
#: of a tie may decode differently (8e-5 on the fixture's validation scene).
RECORDED_ACCURACY_ATOL = 1e-3


def _vis_class_average(weights, split) -> tuple[float, int]:
    """The class-average accuracy of the labels that ``weights``, loaded as inference loads them
    (their JSON's ``decode`` included), decode on the vis voxels of every scene of ``split``, and
    the number of those voxels."""
    from complete.data.format import encode_levels, key
    from complete.network.hierarchy import ScanComplete
    from complete.training.calibrate import class_average
    from semantics.metrics import semantic_masks

    model = ScanComplete.load(weights)
    pred, target = [], []
    for shard in split.shards:
        arrays = split.load(shard)
        finest = model.complete_levels(encode_levels(arrays, range(model.levels)))[0]
        target_tdf = arrays[key(0, "target_tdf")].astype(np.float32)
        vis = semantic_masks(finest.tdf, target_tdf, arrays[key(0, "known")])["vis"]
        pred.append(finest.labels[vis])
        target.append(arrays[key(0, "target_labels")][vis])
    pred, target = np.concatenate(pred), np.concatenate(target)
    return class_average(pred, target), len(target)


def test_sc_calibrate_writes_a_bias_that_inference_decodes_to_the_recorded_accuracy(dataset, random_weights,
                                                                                     tmp_path, capsys):
    """The bias written into level0.json, loaded and applied by inference itself (LevelRunner, not
    the fit's fast decoding), scores the class-average accuracy that the JSON records on the
    validation split's vis voxels; the weights without it score the recorded "before"."""
    from complete.data.splits import read_split
    from complete.training.calibrate import MAX_VOXELS_PER_SCENE

    weights = tmp_path / "w"
    shutil.copytree(random_weights, weights)
    root, _ = dataset
    assert main(["--weights", str(weights), "--split-dir", str(root / "val")]) == 0
    assert "sc-calibrate: class-average accuracy" in capsys.readouterr().err
    doc = json.loads((weights / "level0.json").read_text())
    bias, fit = np.asarray(doc["decode"]["label_bias"]), doc["decode"]["fit"]
    assert bias.shape == (12,) and bias[0] == 0 and np.any(bias != 0) and fit["split"] == "val"
    split = read_split(root / "val")
    after, voxels = _vis_class_average(weights, split)
    before, _ = _vis_class_average(random_weights, split)
    assert voxels <= MAX_VOXELS_PER_SCENE * len(split.shards)  # so the fit saw every vis voxel, as here
    assert fit["voxels"] == voxels and fit["scenes"] == len(split.shards)
    assert fit["class_avg_accuracy_after"] == pytest.approx(after, abs=RECORDED_ACCURACY_ATOL)
    assert fit["class_avg_accuracy_before"] == pytest.approx(before, abs=RECORDED_ACCURACY_ATOL)
    assert after != before  # the bias changes what inference decodes


def test_sc_calibrate_refuses_the_test_split(dataset, random_weights, tmp_path, capsys):
    weights = tmp_path / "w"
    shutil.copytree(random_weights, weights)
    before = (weights / "level0.json").read_text()
    root, _ = dataset
    assert main(["--weights", str(weights), "--split-dir", str(root / "test")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "test split" in err[0]
    assert (weights / "level0.json").read_text() == before
