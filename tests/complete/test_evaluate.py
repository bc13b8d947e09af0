"""sc-predict and sc-eval: the metrics against hand-computed cases, both commands end to end on a
two-scene split, and their answers to bad input."""
import json
import math
import shutil

import numpy as np
import pytest

from complete.cli.evaluate import main as eval_main
from complete.cli.predict import main as predict_main
from complete.data.format import FORMAT_VERSION, key
from complete.data.splits import grid_bounds, level_grid
from complete.evaluation.methods import METHODS, Method, MethodOptions, Prediction, completion_mesh
from complete.evaluation.metrics import MeshSums, distance_sums, input_tdf, l1_sums, point_sums, sample_surface
from complete.evaluation.predictions import PREDICTION_FORMAT, produce
from complete.evaluation.scoring import complete_mesh, scene_config
from reconstruct.distance import surface_distance

#: The input method's mesh is the fused surface: within a quarter voxel of the scene's own on average
#: (sensor noise and fusion); a frame off by half a voxel would put it twice as far.
INPUT_MESH_ACCURACY = 0.25  # voxels
#: The oracle's mesh is the pipeline's default (signed) surface of the target TDF: the fused TSDF
#: where the input saw the surface and the target TDF signed by free space elsewhere, within a
#: fraction of a voxel of the surface (the TDF's level set at 1 voxel would be one voxel off).
ORACLE_MESH_ACCURACY = 0.5  # voxels


# -- hand-computed cases -----------------------------------------------------------------------------
def _hand_split(root):
    """Two tiny scenes written as a format-2 dataset folder, and a prediction folder for them.

    Scene A (4 voxels): target [0.5, 3, 3, 3], prediction [1, 1, 3, 3], known [T, T, F, F], input
    TSDF [0.5, -3, -3, -3]. Scene B (2 voxels): target [0, 3], prediction [1, 3], known [F, T],
    input TSDF [-3, 2]."""
    data, pred = root / "data", root / "pred"
    data.mkdir()
    pred.mkdir()
    col = lambda values, dtype=np.float16: np.array(values, dtype).reshape(-1, 1, 1)  # noqa: E731
    scenes = {
        "scene-000000.npz": dict(target=[0.5, 3, 3, 3], pred=[1, 1, 3, 3], known=[1, 1, 0, 0], tsdf=[0.5, -3, -3, -3]),
        "scene-000001.npz": dict(target=[0, 3], pred=[1, 3], known=[0, 1], tsdf=[-3, 2]),
    }
    for i, (name, s) in enumerate(scenes.items()):
        np.savez(data / name, **{key(0, "input_tsdf"): col(s["tsdf"]), key(0, "known"): col(s["known"], bool),
                                 key(0, "target_tdf"): col(s["target"]),
                                 key(0, "target_labels"): col([10 if t < 3 else 0 for t in s["target"]], np.uint8),
                                 key(0, "origin"): np.zeros(3), key(0, "voxel_size"): np.float64(0.05)})
        np.savez(pred / name, tdf=col(s["pred"]), labels=col([10 if p < 1.5 else 0 for p in s["pred"]], np.uint8))
    manifest = {"format_version": FORMAT_VERSION, "split": "test", "seed": 9, "counts": {"crops": [0]},
                "shards": [{"file": name, "seed": i} for i, name in enumerate(scenes)], "config": {}}
    (data / "manifest.json").write_text(json.dumps(manifest))
    record = {"format_version": PREDICTION_FORMAT, "method": "hand", "data_seed": 9, "split": "test",
              "mesh": False, "scenes": {name: {"seconds": 1.0} for name in scenes}}
    (pred / "prediction.json").write_text(json.dumps(record))
    return data, pred


def test_l1_pools_the_four_regions_over_scenes_by_summing(tmp_path):
    from complete.evaluation.scoring import evaluate

    data, pred = _hand_split(tmp_path)
    report = evaluate(pred, data)
    # errors: A [0.5, 2, 0, 0], B [1, 0]; regions: predicted surface A {0, 1} B {0}; target surface
    # A {0} B {0}; unknown A {2, 3} B {0}
    l1 = report["l1"]["prediction"]
    assert l1["entire"] == pytest.approx(3.5 / 6)  # not the mean of the scenes' means (0.5625)
    assert l1["predicted_surface"] == pytest.approx(3.5 / 3)
    assert l1["target_surface"] == pytest.approx(1.5 / 2)
    assert l1["unknown"] == pytest.approx(1 / 3)
    assert report["l1"]["voxels"] == {"entire": 6, "predicted_surface": 3, "target_surface": 2, "unknown": 3}
    # the input as a TDF: A [0.5, 3, 3, 3] (exact), B [3, 2] (errors 3, 1); its surface: A {0}
    base = report["l1"]["input"]
    assert base["entire"] == pytest.approx(4 / 6)
    assert base["predicted_surface"] == pytest.approx(0.0)
    assert base["target_surface"] == pytest.approx(3 / 2)
    assert base["unknown"] == pytest.approx(3 / 3)
    per_scene = report["per_scene"]["scene-000000.npz"]["l1"]
    assert per_scene["entire"] == pytest.approx(2.5 / 4) and per_scene["predicted_surface"] == pytest.approx(2.5 / 2)
    # semantics: vis = target surface and known = A {0} (wall -> wall); int = A {0}, B {0}, both wall -> wall
    assert report["semantics"]["vis"]["voxels"] == 1 and report["semantics"]["int"]["voxels"] == 2
    assert report["semantics"]["int"]["classes"]["wall"]["accuracy"] == pytest.approx(1.0)
    assert report["mesh"] is None


def square(z: float, size: float = 1.0):
    v = np.array([[0, 0, z], [size, 0, z], [size, size, z], [0, size, z]], np.float64)
    return v, np.array([[0, 1, 2], [0, 2, 3]])


def _exact_sums(a, fa, b, fb, threshold):
    pa, pb = sample_surface(a, fa, 20_000, 0), sample_surface(b, fb, 20_000, 1)
    return distance_sums(surface_distance(b, fb, pa), surface_distance(a, fa, pb), threshold)


def _sampled_sums(a, fa, b, fb, threshold):
    return point_sums(sample_surface(a, fa, 20_000, 0), sample_surface(b, fb, 20_000, 1), threshold)


@pytest.mark.parametrize("distances", [_exact_sums, _sampled_sums], ids=["exact", "samples"])
@pytest.mark.parametrize("offset, fscore", [(0.03, 1.0), (0.08, 0.0)])
def test_two_parallel_squares_at_a_known_offset(distances, offset, fscore):
    a, fa = square(0.0)
    b, fb = square(offset)  # every point's foot on the other square lies inside it: all distances are the offset
    m = distances(a, fa, b, fb, 0.05).metrics()
    assert m["fscore"] == pytest.approx(fscore) and m["precision"] == m["recall"] == pytest.approx(fscore)
    tol = 1e-6 if distances is _exact_sums else 2e-3  # samples: the nearest sample lies beside the foot
    assert m["chamfer"] == pytest.approx(offset, abs=tol)
    assert m["accuracy"] == pytest.approx(offset, abs=tol) and m["completeness"] == pytest.approx(offset, abs=tol)


def test_mesh_sums_pool_by_adding_and_an_empty_output_counts_in_recall_only():
    one = distance_sums([0.01, 0.1], [0.02, 0.02, 0.2])
    two = distance_sums([0.03], [0.04])
    m = (one + two).metrics()
    assert m["accuracy"] == pytest.approx(0.14 / 3) and m["completeness"] == pytest.approx(0.28 / 4)
    assert m["precision"] == pytest.approx(2 / 3) and m["recall"] == pytest.approx(3 / 4)
    empty = MeshSums(0.05, ref_points=4, empty=1)
    m = (one + two + empty).metrics()
    assert m["recall"] == pytest.approx(3 / 8) and m["completeness"] == pytest.approx(0.28 / 4)
    assert m["precision"] == pytest.approx(2 / 3)
    assert (one + two + empty).empty == 1


# -- the complete mesh -------------------------------------------------------------------------------
def test_the_regenerated_scene_is_the_shards_complete_mesh(split):
    config = scene_config(split.manifest)
    for shard in split.shards:
        arrays = split.load(shard, levels=1)
        vertices, faces = complete_mesh(shard["seed"], config, arrays, shard["file"])
        # the target TDF is the distance to this mesh: at the voxel nearest any of its points it is
        # at most half a voxel's diagonal
        points = sample_surface(vertices, faces, 5000, seed=3)
        ijk = np.rint((points - arrays[key(0, "origin")]) / arrays[key(0, "voxel_size")]).astype(int)
        tdf = arrays[key(0, "target_tdf")][tuple(ijk.T)].astype(np.float32)
        assert tdf.max() <= math.sqrt(3) / 2 + 0.01
        lo, hi = grid_bounds(arrays)
        assert np.all(vertices >= lo) and np.all(vertices <= hi)  # the grid covers the scene


def test_another_seed_is_not_the_shards_scene(split):
    from reconstruct.runtime.errors import InputError

    shard = split.shards[0]
    arrays = split.load(shard, levels=1)
    with pytest.raises(InputError, match="does not match the shard's target"):
        complete_mesh(shard["seed"] + 1, scene_config(split.manifest), arrays, shard["file"])


# -- end to end --------------------------------------------------------------------------------------
def _run(main, argv, capsys):
    code = main([str(a) for a in argv])
    return code, capsys.readouterr().err.strip().splitlines()


@pytest.fixture(scope="module")
def input_prediction(split, tmp_path_factory):
    out = tmp_path_factory.mktemp("pred") / "input"
    assert predict_main(["--split-dir", str(split.root), "--out-dir", str(out), "--method", "input"]) == 0
    return out


def test_the_input_method_end_to_end(split, input_prediction, tmp_path, capsys):
    pred = input_prediction
    names = [s["file"] for s in split.shards]
    assert sorted(p.name for p in pred.iterdir()) == sorted(
        ["prediction.json"] + names + [n.replace(".npz", ".ply") for n in names])
    record = json.loads((pred / "prediction.json").read_text())
    assert record["method"] == "input" and record["data_seed"] == 3 and record["split"] == "train"
    assert record["weights"] is None and set(record["scenes"]) == set(names)
    with np.load(pred / names[0]) as p:
        assert p["tdf"].dtype == np.float16 and p["labels"].dtype == np.uint8 and not p["labels"].any()

    code, err = _run(eval_main, ["--pred", pred, "--split-dir", split.root, "--report", tmp_path / "r"], capsys)
    assert code == 0 and len(err) == 1 and err[0].startswith("sc-eval: input on 2 scenes"), err
    report = json.loads((tmp_path / "r.json").read_text())
    assert {"method", "commit", "data", "data_seed", "split", "scenes", "l1", "semantics", "mesh",
            "per_scene"} <= set(report)
    assert set(report["l1"]["prediction"]) == {"entire", "predicted_surface", "target_surface", "unknown"}
    assert set(report["semantics"]) == {"vis", "int"}
    assert {"classes", "class_avg_accuracy", "class_avg_iou", "voxels", "confusion"} <= set(report["semantics"]["vis"])
    # the input method's L1 is the uncompleted input's, computed directly from the shards
    sums = {}
    for shard in split.shards:
        a = split.load(shard, levels=1)
        tdf = input_tdf(a[key(0, "input_tsdf")], a[key(0, "known")])
        for r, (t, c) in l1_sums(tdf, a[key(0, "target_tdf")], a[key(0, "known")]).items():
            sums[r] = (sums.get(r, (0, 0))[0] + t, sums.get(r, (0, 0))[1] + c)
    for r, (t, c) in sums.items():
        assert report["l1"]["prediction"][r] == pytest.approx(t / c, rel=1e-6)
        assert report["l1"]["input"][r] == pytest.approx(t / c, rel=1e-6)
    # the fused input lies on the complete mesh: the mesh frame is the shards'
    voxel = report["voxel_size_m"]
    mesh = report["mesh"]
    assert mesh["accuracy"] < INPUT_MESH_ACCURACY * voxel and mesh["precision"] > 0.9
    assert mesh["recall"] < 0.5 and mesh["empty"] == 0  # a partial scan: much of the scene is missing
    md = (tmp_path / "r.md").read_text()
    for row in ("| input (uncompleted scan) |", "| input (vis) |", "| input (int) |", "## Mesh",
                "| scene-000000.npz |", "| scene-000001.npz |", "F-score @ 5 cm", "1.5 voxels", "small holes per m^2"):
        assert row in md, row
    assert "seed 3" in md
    assert record["commit"] is None or record["commit"] in md


def _oracle(options: MethodOptions):
    """A stub completer (declared as such): it returns the shard's target, and the pipeline's mesh of it."""
    def run(arrays):
        tdf, labels = arrays[key(0, "target_tdf")].astype(np.float32), arrays[key(0, "target_labels")]
        mesh = completion_mesh(tdf, labels, level_grid(arrays)) if options.mesh else None
        return Prediction(tdf, labels, mesh, {"stub": True})
    return run


def test_a_registered_method_is_offered_and_scored(split, tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(METHODS, "oracle", Method("oracle", _oracle, "the target itself (test stub)"))
    pred = tmp_path / "oracle"
    code, err = _run(predict_main, ["--split-dir", split.root, "--out-dir", pred, "--method", "oracle"], capsys)
    assert code == 0, err
    assert json.loads((pred / "prediction.json").read_text())["scenes"]["scene-000000.npz"]["stub"] is True
    assert eval_main(["--pred", str(pred), "--split-dir", str(split.root)]) == 0
    report = json.loads((pred / "eval.json").read_text())
    assert all(v == pytest.approx(0.0) for v in report["l1"]["prediction"].values())
    for name in ("vis", "int"):
        s = report["semantics"][name]
        assert s["class_avg_accuracy"] == pytest.approx(1.0) and s["class_avg_iou"] == pytest.approx(1.0)
    # the target's signed surface lies within a fraction of a voxel of the complete mesh
    voxel = report["voxel_size_m"]
    assert report["mesh"]["accuracy"] < ORACLE_MESH_ACCURACY * voxel
    assert report["mesh"]["fscore"] > 0.85


def test_ours_completes_every_level_of_a_shard(split, random_weights):
    from complete.data.format import FILL, window

    arrays = split.load(split.shards[0])
    crop = {}  # a 32 x 32 x 32 corner of the scene (and its coarser levels), to keep the test fast
    for lv, size in enumerate((32, 16, 8)):
        start = (size // 2, 0, size // 2)
        for name in ("input_tsdf", "known", "target_tdf", "target_labels"):
            crop[key(lv, name)] = window(arrays[key(lv, name)], start, (size,) * 3, FILL[name])
        crop[key(lv, "voxel_size")] = arrays[key(lv, "voxel_size")]
        crop[key(lv, "origin")] = arrays[key(lv, "origin")] + np.array(start) * arrays[key(lv, "voxel_size")]
    run = METHODS["ours"].make(MethodOptions(random_weights))
    pred = run(crop)
    assert pred.tdf.shape == pred.labels.shape == (32, 32, 32) and pred.labels.dtype == np.uint8
    assert pred.tdf.min() >= 0 and pred.tdf.max() <= 3 and pred.labels.max() < 12
    assert len(pred.info["level_seconds"]) == 3
    lo, hi = grid_bounds(crop)
    assert len(pred.mesh.faces) > 0 and np.all(pred.mesh.vertices >= lo) and np.all(pred.mesh.vertices <= hi)


def test_a_coarser_level_is_served_and_scored_as_level_0(split, random_weights, tmp_path, capsys):
    """sc-predict --level 1 (the ablations' 9.4 cm): the split serves level 1 as level 0, the
    model runs from level 1, the predictions have level 1's shape and sc-eval scores them there."""
    from complete.data.splits import read_split

    coarse = read_split(split.root, level=1)
    arrays, full = coarse.load(coarse.shards[0]), split.load(split.shards[0])
    assert coarse.levels == split.levels - 1 and set(arrays) == {k for k in full if not k.startswith("l2_")}
    np.testing.assert_array_equal(arrays[key(0, "target_tdf")], full[key(1, "target_tdf")])
    weights = tmp_path / "w"
    weights.mkdir()
    for lv in (1, 2):
        for suffix in ("safetensors", "json"):
            shutil.copy(random_weights / f"level{lv}.{suffix}", weights)
    pred = tmp_path / "p"
    assert predict_main(["--split-dir", str(split.root), "--out-dir", str(pred), "--weights", str(weights), "--level", "1",
                          "--no-mesh"]) == 0
    record = json.loads((pred / "prediction.json").read_text())
    assert record["level"] == 1
    with np.load(pred / split.shards[0]["file"]) as data:
        assert data["tdf"].shape == full[key(1, "known")].shape
    assert eval_main(["--pred", str(pred), "--split-dir", str(split.root)]) == 0
    report = json.loads((pred / "eval.json").read_text())
    sums = [0.0, 0]
    for shard in split.shards:
        a = split.load(shard)
        t, c = l1_sums(input_tdf(a[key(1, "input_tsdf")], a[key(1, "known")]), a[key(1, "target_tdf")],
                       a[key(1, "known")])["entire"]
        sums = [sums[0] + t, sums[1] + c]
    assert report["l1"]["input"]["entire"] == pytest.approx(sums[0] / sums[1], rel=1e-6)
    assert report["voxel_size_m"] == pytest.approx(float(full[key(1, "voxel_size")]))
    assert predict_main(["--split-dir", str(split.root), "--out-dir", str(tmp_path / "q"), "--weights", str(weights)]) == 2
    assert "evaluating level 0 needs its weights" in capsys.readouterr().err


def test_ours_without_weights_asks_for_them(split, tmp_path, monkeypatch, capsys):
    import complete.network.shipped

    monkeypatch.setattr(complete.network.shipped, "SHIPPED", tmp_path / "none")
    code, err = _run(predict_main, ["--split-dir", split.root, "--out-dir", tmp_path / "p"], capsys)
    assert code == 2 and len(err) == 1 and "--weights DIR" in err[0], err
    assert not (tmp_path / "p").exists()


def test_the_package_weights_folder_is_the_default_for_ours(split, random_weights, tmp_path, monkeypatch):
    """Without --weights, "ours" is given the package's weights folder (random weights stand in
    for the shipped ones, and a spy for the network)."""
    import complete.network.shipped

    monkeypatch.setattr(complete.network.shipped, "SHIPPED", random_weights)
    seen = []
    spy = Method("ours", lambda options: seen.append(options.weights) or _oracle(options), uses_weights=True)
    monkeypatch.setitem(METHODS, "ours", spy)
    record = produce(split.root, tmp_path / "p", "ours", MethodOptions(mesh=False))
    assert seen == [random_weights] and record["weights"] == str(random_weights.resolve())


# -- bad input ---------------------------------------------------------------------------------------
def _write_manifest_version(data, version):
    path = data / "manifest.json"
    manifest = json.loads(path.read_text())
    manifest["format_version"] = version
    path.write_text(json.dumps(manifest))


def _edit_record(pred, **changes):
    path = pred / "prediction.json"
    path.write_text(json.dumps(dict(json.loads(path.read_text()), **changes)))


def _wrong_shape(pred):
    with np.load(pred / "scene-000001.npz") as p:
        tdf, labels = p["tdf"], p["labels"]
    np.savez(pred / "scene-000001.npz", tdf=tdf[:-2], labels=labels[:-2])


def _other_scene_config(data):
    path = data / "manifest.json"
    manifest = json.loads(path.read_text())
    manifest["config"]["scene"]["rooms"] = [3, 3]
    path.write_text(json.dumps(manifest))


EVAL_CASES = {
    "prediction folder missing": (lambda pred, data: shutil.rmtree(pred), "no such folder"),
    "data folder missing": (lambda pred, data: shutil.rmtree(data), "no such folder"),
    "no prediction.json": (lambda pred, data: (pred / "prediction.json").unlink(), "no prediction.json"),
    "a shard's prediction missing": (lambda pred, data: (pred / "scene-000001.npz").unlink(),
                                     "scene-000001.npz: the prediction of"),
    "a shard's mesh missing": (lambda pred, data: (pred / "scene-000000.ply").unlink(), "scene-000000.ply"),
    "a prediction of another shape": (lambda pred, data: _wrong_shape(pred), "but the shard's level-0 grid is"),
    "a corrupt prediction": (lambda pred, data: (pred / "scene-000000.npz").write_bytes(b"PK\x03\x04 nonsense"),
                             "scene-000000.npz: not a readable prediction"),
    "a data folder of another format version": (lambda pred, data: _write_manifest_version(data, 1),
                                                "dataset format 1, this code reads format 2"),
    "predictions of another split": (lambda pred, data: _edit_record(pred, data_seed=4),
                                     "predictions for data of seed 4"),
    "a prediction folder of another format": (lambda pred, data: _edit_record(pred, format_version=99),
                                              "prediction format 99"),
    "a scene generator that changed": (lambda pred, data: _other_scene_config(data),
                                       "does not match the shard's target"),
    "the report exists": (lambda pred, data: (pred / "eval.md").write_text("old"), "already exists; pass --force"),
}


@pytest.mark.parametrize("case", EVAL_CASES)
def test_sc_eval_bad_input_fails_in_one_line(case, split, input_prediction, tmp_path, capsys):
    pred, data = tmp_path / "pred", tmp_path / "data"
    shutil.copytree(input_prediction, pred)
    shutil.copytree(split.root, data)
    for stale in pred.glob("eval.*"):
        stale.unlink()
    breaks, match = EVAL_CASES[case]
    breaks(pred, data)
    before = sorted(p.name for p in pred.iterdir()) if pred.exists() else None
    code, err = _run(eval_main, ["--pred", pred, "--split-dir", data], capsys)
    assert code == 2 and len(err) == 1 and match in err[0], err
    assert err[0].startswith("sc-eval: error: ")
    after = sorted(p.name for p in pred.iterdir()) if pred.exists() else None
    assert after == before  # no report, no temporary file


PREDICT_CASES = {
    "data folder missing": (["--split-dir", "{tmp}/nothing"], "no such folder"),
    "a data folder of another format version": (["--split-dir", "{old}"], "dataset format 1"),
    "weights that are not there": (["--weights", "{tmp}/no-weights"], "expected a folder of ScanComplete weights"),
    "an output folder with files": (["--out-dir", "{full}"], "already holds files; pass --force"),
}


@pytest.mark.parametrize("case", PREDICT_CASES)
def test_sc_predict_bad_input_fails_in_one_line(case, split, tmp_path, capsys):
    old = tmp_path / "old"
    shutil.copytree(split.root, old)
    _write_manifest_version(old, 1)
    full = tmp_path / "full"
    full.mkdir()
    (full / "notes.txt").write_text("mine")
    args = {"--split-dir": str(split.root), "--out-dir": str(tmp_path / "p"), "--weights": str(tmp_path / "w")}
    extra, match = PREDICT_CASES[case]
    for flag, value in zip(extra[::2], extra[1::2]):
        args[flag] = value.format(tmp=tmp_path, old=old, full=full)
    (tmp_path / "w").mkdir()
    code, err = _run(predict_main, [x for kv in args.items() for x in kv], capsys)
    assert code == 2 and len(err) == 1 and match in err[0], err
    assert not (tmp_path / "p").exists() and sorted(p.name for p in full.iterdir()) == ["notes.txt"]


def test_an_interrupted_run_leaves_no_prediction_folder(split, tmp_path, monkeypatch):
    calls = []

    def failing(options):
        def run(arrays):
            if calls:
                raise KeyboardInterrupt
            calls.append(1)
            return _oracle(MethodOptions(mesh=False))(arrays)
        return run

    monkeypatch.setitem(METHODS, "failing", Method("failing", failing))
    with pytest.raises(KeyboardInterrupt):
        produce(split.root, tmp_path / "p", "failing", MethodOptions(mesh=False))
    assert not (tmp_path / "p").exists() and list(tmp_path.iterdir()) == []
