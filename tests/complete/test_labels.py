"""The label head: the finest labels re-chosen from every level's logits (complete.network.labels)."""
import json
import shutil

import numpy as np
import pytest
import torch

from complete.cli.calibrate import main
from complete.network.labels import LabelHead, LabelHeadConfig, label_features, load_head, save_head
from complete.training.calibrate import decode
from complete.training.labels import class_weights, train_head
from reconstruct.runtime.errors import CheckpointError
from semantics.labels import NUM_CLASSES, SURFACE_VOXELS


def _log_softmax(z):
    return z - np.log(np.exp(z).sum(0))


def test_the_features_are_the_levels_log_probabilities_and_the_surface_means_around_a_voxel():
    rng = np.random.default_rng(0)
    shape = (8, 6, 10)
    finest = rng.normal(size=(NUM_CLASSES,) + shape).astype(np.float16)
    coarse = [rng.normal(size=(NUM_CLASSES, 4, 3, 5)).astype(np.float16),
              rng.normal(size=(NUM_CLASSES, 2, 1, 2)).astype(np.float16)]  # level 2 is cut short in y
    tdf = rng.uniform(0, 3, shape).astype(np.float32)
    scan = rng.uniform(-1, 1, (2,) + shape).astype(np.float32)
    idx = np.array([0, np.ravel_multi_index((3, 2, 4), shape), np.ravel_multi_index((7, 5, 9), shape)])
    f = label_features(finest, coarse, tdf, scan, idx)
    assert f.shape == (3, LabelHeadConfig().features) and f.dtype == np.float32
    lp = _log_softmax(finest.astype(np.float64))
    surface = tdf < SURFACE_VOXELS
    for row, flat in enumerate(idx):
        x, y, z = np.unravel_index(flat, shape)
        assert np.allclose(f[row, :12], lp[:, x, y, z], atol=1e-5)
        assert np.allclose(f[row, 12:24], _log_softmax(coarse[0][:, x // 2, y // 2, z // 2].astype(np.float64)), atol=1e-5)
        assert np.allclose(f[row, 24:36], _log_softmax(coarse[1][:, min(x // 4, 1), 0, min(z // 4, 1)].astype(np.float64)), atol=1e-5)
        for k, r in enumerate((1, 2)):  # the mean over the surface voxels of the cube, zero-padded past the border
            box = tuple(slice(max(a - r, 0), a + r + 1) for a in (x, y, z))
            m = surface[box]
            want = lp[(slice(None),) + box][:, m].sum(1) / m.sum() if m.any() else np.zeros(NUM_CLASSES)
            assert np.allclose(f[row, 36 + 12 * k: 48 + 12 * k], want, atol=1e-4)
        assert np.allclose(f[row, 60:], [tdf[x, y, z] / 3, scan[0, x, y, z], scan[1, x, y, z]], atol=1e-6)


def test_the_head_learns_a_rule_its_features_hold():
    """Features whose class is the argmax of a slice of them, with one class rare: the trained head
    gets nearly all right, the rare class included (the class weights)."""
    rng = np.random.default_rng(1)
    n = 20000
    f = rng.normal(size=(n, LabelHeadConfig().features)).astype(np.float32)
    y = f[:, 1:NUM_CLASSES].argmax(1).astype(np.int64) + 1  # never empty, as the visible voxels
    rare = (y == 5) & (rng.random(n) > 0.1)
    f, y = f[~rare], y[~rare]
    head, losses = train_head(f, y, epochs=6, batch=256)
    pred = head.logits(f).argmax(1)
    assert losses[-1] < 0.5 * losses[0]
    assert np.mean(pred == y) > 0.9 and np.mean(pred[y == 5] == 5) > 0.5
    w = class_weights(y)
    assert w[0] == 0 and w[5] > 2 * w[1] and w[1:].mean() == pytest.approx(1, rel=1e-5)


BIAS = [0.0] + [0.5 * (c % 3) for c in range(1, NUM_CLASSES)]


@pytest.fixture(scope="module")
def headed_weights(random_weights, tmp_path_factory):
    """The random weights with a random label head and a label bias (in the head's labels.json)."""
    from complete.network.labels import set_label_rule

    folder = tmp_path_factory.mktemp("headed")
    for p in random_weights.iterdir():
        shutil.copy(p, folder / p.name)
    torch.manual_seed(3)
    head = LabelHead()
    for p in head.parameters():
        torch.nn.init.normal_(p, std=0.3)
    save_head(head, folder, {"note": "random"})
    set_label_rule(folder, {"label_bias": BIAS})
    return folder


@pytest.fixture(scope="module")
def older_headed_weights(headed_weights, tmp_path_factory):
    """:func:`headed_weights` as code before the rule moved into labels.json wrote them: the bias in
    level0.json, next to a head without one."""
    from complete.network.checkpoints import set_decode
    from complete.network.labels import head_files, read_head_json

    folder = tmp_path_factory.mktemp("older")
    for p in headed_weights.iterdir():
        shutil.copy(p, folder / p.name)
    meta = head_files(folder)[1]
    meta.write_text(json.dumps({k: v for k, v in read_head_json(meta).items() if k != "decode"}, indent=2))
    set_decode(folder, 0, {"label_bias": BIAS})
    return folder


def test_the_label_rule_is_kept_beside_the_head(headed_weights):
    assert json.loads((headed_weights / "labels.json").read_text())["decode"]["label_bias"] == BIAS
    assert "decode" not in json.loads((headed_weights / "level0.json").read_text())


def test_weights_with_the_rule_in_level0_json_next_to_a_head_label_as_before(headed_weights, older_headed_weights,
                                                                            split):
    from complete.data.format import encode_levels
    from complete.network.hierarchy import ScanComplete
    from complete.network.labels import label_rule

    assert label_rule(older_headed_weights)[1].name == "level0.json"
    scans = encode_levels(split.load(split.shards[0]), range(3))
    new, old = (ScanComplete.load(w) for w in (headed_weights, older_headed_weights))
    assert old.labelled_by_head and old.nets[0].label_bias is None and torch.equal(old.label_bias, new.label_bias)
    ours, theirs = new.complete_levels(scans)[0], old.complete_levels(scans)[0]
    assert np.array_equal(ours.labels, theirs.labels) and np.array_equal(ours.tdf, theirs.tdf)


def test_the_head_relabels_what_the_network_labels_and_nothing_else(headed_weights, random_weights, split):
    """With a head, the TDF and the voxels labelled empty are the network's own; the other labels are
    the head's best non-empty class plus the bias, and its dense logits decode to them."""
    from complete.data.format import encode_levels
    from complete.network.hierarchy import ScanComplete

    model = ScanComplete.load(headed_weights)
    bare = ScanComplete.load(random_weights)
    assert model.labelled_by_head and model.nets[0].label_bias is None
    assert np.allclose(model.label_bias.numpy()[1:4], [0.5, 1.0, 0.0])
    arrays = split.load(split.shards[0])
    scans = encode_levels(arrays, range(3))
    headed = model.complete_levels(scans, logits=True)[0]
    own = bare.complete_levels(scans)[0]
    assert np.array_equal(headed.tdf, own.tdf)
    assert np.array_equal(headed.labels == 0, own.labels == 0) and (headed.labels > 0).any()
    assert not np.array_equal(headed.labels, own.labels)
    redecoded = decode(headed.logits.reshape(NUM_CLASSES, -1).T, headed.tdf.ravel(), model.label_bias.numpy())
    assert np.mean(redecoded.reshape(headed.tdf.shape) != headed.labels) < 1e-3  # float16 logits: near ties
    plain = model.complete_levels(scans)[0]
    assert np.array_equal(plain.labels, headed.labels) and plain.logits is None


def test_sc_calibrate_trains_a_head_and_fits_the_rule_on_its_logits(dataset, random_weights, tmp_path, capsys):
    """--head-data trains the head on the training split, then the bias on its logits: inference
    with both scores what the JSON records on the validation split."""
    from complete.data.splits import read_split
    from tests.complete.test_calibrate import RECORDED_ACCURACY_ATOL, _vis_class_average

    weights = tmp_path / "w"
    shutil.copytree(random_weights, weights)
    root, _ = dataset
    assert main(["--weights", str(weights), "--head-data", str(root / "train"), "--split-dir", str(root / "val")]) == 0
    err = capsys.readouterr().err
    assert "label head trained on" in err and "class-average accuracy" in err
    info = json.loads((weights / "labels.json").read_text())["info"]
    assert info["scenes"] == 2 and info["voxels"] > 0 and len(info["loss"]) == info["epochs"]
    fit = json.loads((weights / "labels.json").read_text())["decode"]["fit"]
    assert fit["logits"] == "label head" and "decode" not in json.loads((weights / "level0.json").read_text())
    after, _ = _vis_class_average(weights, read_split(root / "val"))
    assert fit["class_avg_accuracy_after"] == pytest.approx(after, abs=RECORDED_ACCURACY_ATOL)


def test_the_head_trains_on_training_splits_only(dataset, random_weights, tmp_path, capsys):
    weights = tmp_path / "w"
    shutil.copytree(random_weights, weights)
    root, _ = dataset
    assert main(["--weights", str(weights), "--head-data", str(root / "val"), "--split-dir", str(root / "val")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "training splits only" in err[0]
    assert not (weights / "labels.json").exists()


def test_a_broken_head_fails_in_one_line(tmp_path):
    save_head(LabelHead(), tmp_path)
    doc = json.loads((tmp_path / "labels.json").read_text())
    doc["config"]["hidden"] = 32
    (tmp_path / "labels.json").write_text(json.dumps(doc))
    with pytest.raises(CheckpointError, match=r"labels.safetensors: parameter mlp.0.weight has shape \(64, 63\)"):
        load_head(tmp_path)
    (tmp_path / "labels.json").write_text("{")
    with pytest.raises(CheckpointError, match="not a readable label head JSON"):
        load_head(tmp_path)
    assert load_head(tmp_path / "none") is None


@pytest.mark.parametrize("layout", ["labels.json", "level0.json"])
def test_a_whole_model_run_copies_the_coarser_levels_label_head(headed_weights, older_headed_weights, tmp_path,
                                                                layout):
    """``--recipe scans`` trains level 0 alone and copies the rest of the model it was conditioned
    on into its run folder: the label head too, so that the run labels as the shipped weights do.
    The head's label rule was fitted with the copied model's level 0: it stays behind, and the
    run's own rule applies (here the rule that came with level 0's files)."""
    from types import SimpleNamespace

    from complete.network.hierarchy import ScanComplete
    from complete.network.labels import label_rule
    from complete.training.loop import _copy_coarse_levels

    weights = headed_weights if layout == "labels.json" else older_headed_weights
    run = tmp_path / "run"
    run.mkdir()
    shutil.copy(weights / "level0.safetensors", run)
    shutil.copy(weights / "level0.json", run)
    _copy_coarse_levels([SimpleNamespace(out=str(run), level=0, coarse=str(weights))])
    for name in ("level1.safetensors", "level2.json", "labels.safetensors"):
        assert (run / name).read_bytes() == (weights / name).read_bytes()
    copied, theirs = (json.loads((w / "labels.json").read_text()) for w in (run, weights))
    assert copied == {k: v for k, v in theirs.items() if k != "decode"}
    rule, path = label_rule(run)
    if layout == "labels.json":  # the rule stayed behind with the level 0 it was fitted with
        assert "decode" not in rule and ScanComplete.load(run).label_bias is None
    else:  # the older layout's rule came with the copy of level0.json, as before
        assert path.name == "level0.json" and ScanComplete.load(run).label_bias.tolist() == BIAS
