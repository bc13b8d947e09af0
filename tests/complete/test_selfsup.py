"""Self-supervised pairs from an RGB-D sequence (complete.selfsup): the input is part of the frames
fused, the target all of them, on the same voxels; what the target never observed is unknown."""
import json

import numpy as np
import pytest

from complete.selfsup.pairs import PairConfig, fuse_sequence, fuse_subset, make_pairs, subset, target_tdf
from reconstruct.distance import mesh_tdf
from reconstruct.fusion import FusionConfig, TSDFFusion
from reconstruct.synthetic import demo_room
from viz.mesh import zero_crossing


@pytest.fixture(scope="module")
def sequence(scan_frames):
    """The 48 rendered frames of the demo room, fused whole (its floor is y = 0: no alignment)."""
    return fuse_sequence(scan_frames, np.eye(4), FusionConfig(voxel_size=0.094))


def test_subsets_are_seeded_runs_of_the_trajectory():
    config = PairConfig(keep=0.35, segments=3, seed=4)
    a = subset(100, config, 0)
    assert np.array_equal(a, subset(100, config, 0)) and not np.array_equal(a, subset(100, config, 1))
    assert len(a) == 35 and len(np.unique(a)) == 35 and a.min() >= 0 and a.max() < 100
    assert np.count_nonzero(np.diff(a) > 1) <= 2  # three runs at most
    scattered = subset(100, PairConfig(segments=0, seed=4), 0)
    assert len(scattered) == 35 and np.count_nonzero(np.diff(scattered) > 1) > 5


def test_the_target_is_the_whole_sequence_fused_and_the_input_part_of_it(sequence, scan_frames):
    config = PairConfig(pairs=2, keep=0.3)
    pairs = list(make_pairs(sequence, config))
    assert [p[0] for p in pairs] == [0, 1]
    alone = TSDFFusion(sequence.fusion_config, np.eye(4), carve=True)
    for frame in scan_frames:
        alone.integrate(frame)
    whole = alone.export(bounds=alone.export_bounds())
    for _, frames, arrays, meta in pairs:
        assert len(frames) == round(0.3 * len(scan_frames)) and meta["labels"] is False
        again = fuse_subset(sequence, frames)
        for level, (grid, full) in enumerate(zip(again.levels, whole.levels)):
            known, target_known = arrays[f"l{level}_known"], arrays[f"l{level}_target_known"]
            assert known.shape == target_known.shape == full.shape  # one lattice
            np.testing.assert_array_equal(target_known, full.known)
            tdf = arrays[f"l{level}_target_tdf"].astype(np.float32)
            expected = mesh_tdf(*zero_crossing(full.tsdf, full.known & (full.weight > 0)), full.shape)
            np.testing.assert_allclose(tdf[full.known], expected[full.known], atol=2e-3)  # float16
            assert np.all(tdf[~full.known] == 3)
            np.testing.assert_array_equal(known, grid.known)
            assert (known & ~target_known).mean() < 0.002  # what part of the frames saw, all of them saw
            assert target_known.sum() > known.sum()  # and more
            assert not arrays[f"l{level}_target_labels"].any()
        gained = (arrays["l0_target_tdf"] < 1) & ~arrays["l0_known"]
        assert gained.sum() > 0.1 * (arrays["l0_target_tdf"] < 1).sum()
        assert len(arrays["l0_crops"]) == meta["crops"][0] > 0 and np.all(arrays["l0_crops"] % 2 == 0)


def test_the_target_is_the_distance_to_the_room_not_along_the_rays(sequence):
    """Against the demo room's exact distances, near its surfaces: the target TDF is the distance
    to the fused surface, where the fused |TSDF| (along the camera rays) reads too far."""
    vertices, faces, _, _ = demo_room().arrays()
    full = sequence.target.levels[0]
    exact = mesh_tdf(full.world_to_voxel(vertices), faces, full.shape)
    target, known = target_tdf(full)
    near = known & (exact < 2.5)
    along_rays = np.minimum(np.abs(full.tsdf), 3)
    # medians: where the fused surface has a hole, the nearest fused surface is farther than the room's
    error, error_rays = np.median(np.abs(target - exact)[near]), np.median(np.abs(along_rays - exact)[near])
    assert error < 0.35 and error < 0.5 * error_rays, (error, error_rays)


def test_bad_pair_settings_are_refused():
    from reconstruct.runtime.errors import InputError

    with pytest.raises(InputError, match="keep must be in"):
        PairConfig(keep=1.0)
    with pytest.raises(InputError, match="pairs >= 1"):
        PairConfig(pairs=0)


def test_sc_datagen_makes_a_resumable_folder_of_pairs(tmp_path, scan_frames, capsys):
    """``sc-datagen --rgbd``: one shard per pair, indexed by a manifest that training reads; a
    rerun makes only what is missing; other settings on the same folder are refused."""
    from complete.cli.datagen import main
    from complete.data.datasets import SceneDataset
    from tests.reconstruct.layouts import write_scan

    scan = write_scan(tmp_path, scan_frames[::2])
    out = tmp_path / "pairs"
    args = ["--rgbd", str(scan), "--out-dir", str(out), "--pairs", "2", "--keep", "0.4"]
    assert main(args) == 0
    assert "2 pairs of 1 sequence(s)" in capsys.readouterr().err
    data = SceneDataset(out)
    assert data.shards == ["scene-000000.npz", "scene-000001.npz"]
    volumes = data.volumes(1, 0)
    assert volumes["l0_target_known"].sum() > volumes["l0_known"].sum() > 0
    first = (out / "scene-000000.npz").stat().st_mtime_ns
    (out / "scene-000001.npz").unlink()
    assert main(args) == 0
    assert (out / "scene-000000.npz").stat().st_mtime_ns == first and (out / "scene-000001.npz").exists()
    assert main(args[:-1] + ["0.5"]) == 2
    assert "other sequences or settings" in capsys.readouterr().err


@pytest.fixture(scope="module")
def pairs_folder(tmp_path_factory, scan_frames):
    """Two pairs of the demo room's frames, as sc-datagen --rgbd writes them."""
    from complete.cli.datagen import main
    from tests.reconstruct.layouts import write_scan

    root = tmp_path_factory.mktemp("pairs")
    scan = write_scan(root, scan_frames[::2])
    assert main(["--rgbd", str(scan), "--out-dir", str(root / "pairs"), "--pairs", "2"]) == 0
    return root / "pairs"


def test_the_loss_of_a_pair_ignores_what_the_scan_never_observed_and_its_labels(pairs_folder):
    """A pair's crop: changing its target where the full scan observed nothing, or its labels
    anywhere, leaves the loss as it was; without the mask and the flag it changes. The surface the
    input lacks weighs ``geo_weight`` times the rest."""
    import torch

    from complete.data.datasets import RandomCrops
    from complete.network.level import LevelNet, preset
    from complete.training.loop import load_scenes
    from complete.training.loss import level_loss
    from semantics.class_weights import class_weights

    scenes, _ = load_scenes(pairs_folder, 2)
    sample = RandomCrops(scenes, 2, (16, 16, 16), 4, seed=1, object_bias=0, coarsest=True)[0]
    assert not bool(sample["labeled"]) and not sample["target_known"].all()
    torch.manual_seed(0)
    net = LevelNet(preset("tiny", 2))
    batch = {k: v[None] for k, v in sample.items()}
    with torch.no_grad():
        out = net(batch["input"], None, torch.zeros((1, 13) + tuple(batch["input"].shape[2:])))
    weights = torch.from_numpy(class_weights())
    known, labeled = batch["target_known"], batch["labeled"]
    tdf, labels = batch["target_tdf"].clone(), batch["target_labels"].clone()
    base, parts = level_loss(net, out, tdf, labels, weights, 1.0, known, labeled)
    assert parts["sem"] == 0
    tdf[0, 0][~known[0]] = 0.0
    labels[0][:] = 5
    moved, _ = level_loss(net, out, tdf, labels, weights, 1.0, known, labeled)
    assert float(moved) == pytest.approx(float(base), rel=1e-6)
    assert float(level_loss(net, out, tdf, labels, weights, 1.0, known)[0]) != pytest.approx(float(base), rel=1e-3)
    assert float(level_loss(net, out, tdf, labels, weights, 1.0, None, labeled)[0]) != pytest.approx(
        float(base), rel=1e-3)
    tdf = batch["target_tdf"]
    gained = (tdf[:, 0] < 1) & (batch["input"][:, 1] < 0.5) & known
    assert gained.any()
    heavier, _ = level_loss(net, out, tdf, labels, weights, 1.0, known, labeled, 1 + 2.0 * gained.float())
    assert float(heavier) > float(base)


def test_adaptation_targets_hold_the_teacher_where_the_scan_saw_nothing(pairs_folder):
    """Per-scan adaptation's targets (complete.adapt.targets): where the scan observed, its fusion
    (the surface the input lacks weighted up); where it observed nothing, the unadapted network's
    TDF, weighted ``distill``; its labels everywhere, every voxel counted. Without a teacher the
    pair's own targets and mask are used as they are."""
    import torch

    from complete.adapt import targets
    from complete.data.datasets import RandomCrops
    from complete.training.loop import load_scenes

    scenes, _ = load_scenes(pairs_folder, 2)
    sample = RandomCrops(scenes, 2, (16, 16, 16), 4, seed=1, object_bias=0, coarsest=True)[0]
    batch = {k: v[None] for k, v in sample.items()}
    tdf, labels, known, labeled, weight = targets(batch, 3.0, 0.5)
    assert torch.equal(tdf, batch["target_tdf"]) and torch.equal(known, batch["target_known"]) and not labeled.any()
    observed = batch["target_known"]
    batch["teacher_tdf"] = torch.full(observed.shape, 0.25)
    batch["teacher_labels"] = torch.full(observed.shape, 7, dtype=torch.int64)
    tdf, labels, known, labeled, taught = targets(batch, 3.0, 0.5)
    assert known.all() and labeled.all() and (labels == 7).all()
    assert torch.equal(tdf[:, 0][observed], batch["target_tdf"][:, 0][observed])
    assert (tdf[:, 0][~observed] == 0.25).all() and (taught[~observed] == 0.5).all()
    assert torch.equal(taught[observed], weight[observed]) and (weight[observed] == 3.0).any()


def test_a_folder_of_pairs_names_its_crop_sizes_as_procedural_data_does(dataset, pairs_folder):
    """``sc-train --recipe scans`` reads the crop size of its training data, a folder of pairs, from
    the pairs' settings (the procedural data keep theirs elsewhere in the manifest)."""
    from complete.data.splits import crop_size, read_manifest

    pairs, procedural = read_manifest(pairs_folder), read_manifest(dataset[0] / "train")
    assert crop_size(pairs, 0) == tuple(PairConfig().crop_sizes[0])
    assert crop_size(procedural, 2) == tuple(procedural["config"]["crops"]["sizes"][2])


def test_training_mixes_pairs_with_labelled_data(dataset, pairs_folder, tmp_path):
    """A level trains on labelled procedural scenes with a real scan's pairs mixed in (no labels,
    the unseen surface weighted up), and records both."""
    from complete.training.config import TrainConfig
    from complete.training.loop import train

    cfg = TrainConfig(data=str(dataset[0]), level=2, out=str(tmp_path / "run"), steps=3, preset="tiny", batch=2,
                      val_every=3, val_crops=1, checkpoint_every=3, crop=(16, 16, 16), mix=str(pairs_folder),
                      mix_share=0.5, gain_weight=3.0, self_feed=0.5)
    final = train(cfg, progress=False)
    assert final["data"]["mix"]["scenes"] == 2 and final["train"]["gain_weight"] == 3.0
    assert np.isfinite(final["last"]["loss"])


def test_a_run_adapts_to_its_own_scan(random_weights, scan_frames):
    """``CompletionConfig.adapt``: the finest level is fine-tuned on pairs of the scan's own frames
    for the steps asked for (the time budget, ample here, does not end it), its weights checked on
    held-out pairs every ``check_every`` of the steps and after the last, and the completion uses
    the weights chosen; the model given is left as it was. (How long a time budget takes is
    measured by benchmarks/adapt.py.)"""
    import torch

    from complete.adapt import AdaptConfig
    from complete.config import CompletionConfig
    from complete.network.hierarchy import ScanComplete
    from complete.pipeline import Pipeline, PipelineConfig

    model = ScanComplete.load(random_weights)
    before = {k: v.clone() for k, v in model.nets[0].state_dict().items()}
    adapt = AdaptConfig(seconds=3600.0, steps=4, check_every=0.5, pairs=PairConfig(pairs=1))
    pipeline = Pipeline(PipelineConfig(completion=CompletionConfig(adapt=adapt), progress=False), completer=model)
    result = pipeline.run(scan_frames[::2])
    assert result.completion is not None and "adapt" in result.timings
    report = pipeline.adaptation
    assert report["steps"] == 4 and report["pairs"] == 1 and report["seconds_training"] > 0
    assert [c["step"] for c in report["checks"]] == [0, 2, 4]  # the unadapted weights first
    assert report["chosen_step"] in (0, 2, 4)  # which one: test_adaptation_returns_the_weights_that_score_best...
    assert all(torch.equal(v, model.nets[0].state_dict()[k]) for k, v in before.items())


def test_adaptation_stops_after_its_steps_whatever_the_machine(random_weights, sequence):
    """``AdaptConfig.steps`` bounds the work by a count: the same steps, checks and losses each run."""
    from complete.adapt import AdaptConfig, adapt
    from complete.network.hierarchy import ScanComplete

    config = AdaptConfig(seconds=3600.0, steps=3, validate=0, pairs=PairConfig(pairs=1))
    reports = [adapt(ScanComplete.load(random_weights), sequence, config)[1] for _ in range(2)]
    assert [r.steps for r in reports] == [3, 3] and reports[0].losses == reports[1].losses
    assert reports[0].chosen_step is None and not reports[0].checks


@pytest.mark.parametrize("scores, chosen", [((0.5, 0.4, 0.3, 0.2, 0.1, 0.0), 0), ((0.5, 0.51, 0.3, 0.2, 0.1, 0.0), 0),
                                            ((0.5, 0.9, 0.1, 0.0, 0.0, 0.0), 1)],
                         ids=["training only hurts", "a gain within the noise", "the first check is best"])
def test_adaptation_returns_the_weights_that_score_best_on_held_out_pairs(random_weights, sequence, monkeypatch,
                                                                         scores, chosen):
    """The checks' scores pick the weights returned: the unadapted ones (left untouched) unless a
    check beats them by ``AdaptConfig.min_gain``, else those of the best check."""
    import torch

    from complete.adapt import AdaptConfig, Validation, adapt
    from complete.network.hierarchy import ScanComplete

    model = ScanComplete.load(random_weights)
    calls = iter(scores)
    monkeypatch.setattr(Validation, "score", lambda self, m: next(calls))
    config = AdaptConfig(seconds=3600.0, steps=len(scores) - 1, check_every=0.01, pairs=PairConfig(pairs=1))
    adapted, report = adapt(model, sequence, config)
    assert [c["fscore"] for c in report.checks] == list(scores)  # a check after every step
    assert [c["step"] for c in report.checks] == list(range(len(scores)))
    assert report.chosen_step == chosen
    same = all(torch.equal(a.float(), b.float()) for a, b in zip(adapted.nets[0].state_dict().values(),
                                                                  model.nets[0].state_dict().values()))
    assert same == (chosen == 0)


def test_an_interrupted_adaptation_leaves_nothing(random_weights, scan_frames, tmp_path):
    """Ctrl-C during ``--adapt``: exit 130, one line, and the output folder stays empty."""
    import os
    import signal
    import subprocess
    import sys

    from tests.conftest import REPO
    from tests.reconstruct.layouts import write_scan

    scan = write_scan(tmp_path, scan_frames[::4])
    out = tmp_path / "out"
    out.mkdir()
    args = ["--rgbd", str(scan), "--out", str(out / "m.ply"), "--weights", str(random_weights), "--adapt", "120"]
    process = subprocess.Popen([sys.executable, "-m", "tests.reconstruct.interruptible", "adapt", *args], cwd=REPO,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               env={**os.environ, "PYTHONPATH": str(REPO)})
    try:
        assert process.stdout.readline().strip() == "adapt", process.communicate(timeout=60)[1]
        process.send_signal(signal.SIGINT)
        _, err = process.communicate(timeout=60)
    finally:
        process.kill()
        process.wait()
    assert process.returncode == 130, err
    assert err.strip().splitlines()[-1].startswith("sc-reconstruct: interrupted"), err
    assert list(out.iterdir()) == []


def test_sc_train_fine_tunes_weights_on_pairs_into_a_whole_model(dataset, pairs_folder, random_weights, tmp_path,
                                                                   capsys):
    """``sc-train --recipe scans``: the finest level on pairs mixed with labelled data, from the
    given weights; the run folder is a whole model that sc-reconstruct --weights loads."""
    from complete.cli.train import main
    from complete.network.hierarchy import ScanComplete

    run = tmp_path / "mine"
    assert main(["--recipe", "scans", "--data", str(pairs_folder), "--mix", str(dataset[0] / "train"), "--val-dir",
                 str(dataset[0] / "val"), "--out-dir", str(run), "--init", str(random_weights), "--coarse",
                 str(random_weights), "--preset", "tiny", "--steps", "2", "--batch", "2", "--crop", "16", "16", "16",
                 "--val-crops", "1", "--val-every", "2", "--checkpoint-every", "2"]) == 0
    capsys.readouterr()
    model = ScanComplete.load(run)
    assert model.levels == 3 and model.nets[0].label_bias is not None  # the label rule, refitted
    info = json.loads((run / "level0.json").read_text())["info"]
    assert info["data"]["mix"]["share"] == 0.5 and info["train"]["gain_weight"] == 3.0
    assert (run / "level1.safetensors").read_bytes() == (random_weights / "level1.safetensors").read_bytes()


@pytest.mark.parametrize("chosen", [None, 0, 5], ids=["unchecked", "unadapted kept", "adapted"])
def test_the_adapted_completion_keeps_the_unadapted_labels(chosen):
    """Pairs carry no labels: the adapted completion's labels are the unadapted weights' where
    those name a class, its own only where they are empty; untouched when the unadapted weights
    were kept."""
    from complete.adapt import AdaptReport, keep_labels
    from complete.types import CompletionResult, LevelPrediction
    from reconstruct.types import VoxelGrid

    grid = VoxelGrid(np.zeros((4, 3, 2), np.float32), np.ones((4, 3, 2), bool), 0.05, np.zeros(3))
    adapted = np.full(grid.shape, 3, np.uint8)
    before = np.zeros(grid.shape, np.uint8)
    before[0] = 7
    level = LevelPrediction(np.ones(grid.shape, np.float32), adapted, grid)
    completion = CompletionResult(level.tdf, adapted, grid, levels=(level,))
    out = keep_labels(completion, AdaptReport(chosen_step=chosen, labels=before))
    if chosen == 0:
        assert out is completion
    else:
        assert np.all(out.labels[0] == 7) and np.all(out.labels[1:] == 3)
        assert out.levels[0].labels is out.labels and np.all(completion.labels == 3)
