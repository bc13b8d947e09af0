"""sc-datagen: shards, manifest, resume, the torch datasets, the CLI and the preview."""
import json
import shutil

import numpy as np
import pytest
import torch

from complete.cli.datagen import main
from complete.data.format import FORMAT_VERSION, encode_grid, encode_scan, key
from complete.data.splits import read_meta, shard_name
from complete.synth.datagen import generate, scene_seed
from reconstruct.runtime.errors import InputError
from semantics.labels import CLASSES
from tests.complete.conftest import small_config

TSDF_ATOL = 3 * 2 ** -10  # shards keep the TSDF as float16 (11-bit mantissa) on [-3, 3]


@pytest.fixture(scope="module")
def test_split(dataset):
    return dataset[0] / "test", dataset[1]["test"]


@pytest.fixture(scope="module")
def train_split(dataset):
    return dataset[0] / "train", dataset[1]["train"]


def test_fusing_the_scan_through_reconstruct_gives_the_shard(test_split):
    """No second fusion path: the same scene, scanned and fused with reconstruct's TSDFFusion,
    reproduces the stored input grids."""
    from complete.synth.pairs import grid_bounds
    from complete.synth.scan import scan_scene
    from complete.synth.scene import generate_scene
    from reconstruct.fusion import TSDFFusion

    out, manifest = test_split
    config = small_config()
    seed = manifest["shards"][0]["seed"]
    assert seed == scene_seed(5, "test", 0)
    scene = generate_scene(seed, config.scene)
    fusion = TSDFFusion(config.fusion)
    for frame in scan_scene(scene, config.scan):
        fusion.integrate(frame)
    grids = fusion.export(bounds=grid_bounds(scene, config.padding))
    with np.load(out / shard_name(0)) as shard:
        for level, grid in enumerate(grids.levels):
            np.testing.assert_array_equal(shard[f"l{level}_known"], grid.known)
            np.testing.assert_allclose(shard[f"l{level}_input_tsdf"].astype(np.float32), grid.tsdf, atol=TSDF_ATOL)
            np.testing.assert_allclose(shard[f"l{level}_origin"], grid.origin)
            assert float(shard[f"l{level}_voxel_size"]) == pytest.approx(grid.voxel_size)
            # the network's input, encoded by the one format module from either side
            from_shard = encode_scan(shard[key(level, "input_tsdf")], shard[key(level, "known")])
            np.testing.assert_allclose(encode_grid(grid), from_shard, atol=TSDF_ATOL / 3)


def test_manifest_records_version_config_counts_and_classes(train_split):
    out, manifest = train_split
    on_disk = json.loads((out / "manifest.json").read_text())
    assert on_disk == json.loads(json.dumps(manifest))
    assert manifest["code_version"].startswith("0.")
    assert manifest["config"]["fusion"]["voxel_size"] == pytest.approx(0.047)
    assert manifest["counts"]["scenes"] == 2
    assert manifest["format_version"] == FORMAT_VERSION
    crops = manifest["counts"]["crops"]
    assert crops == [sum(s["crops"][lv] for s in manifest["shards"]) for lv in range(3)]
    for lv in range(3):  # class histograms count every voxel of the whole-scene volumes
        histogram = manifest["class_histogram"][f"level{lv}"]
        assert list(histogram) == list(CLASSES)
        assert sum(histogram.values()) == sum(np.prod(s["grid_shapes"][lv]) for s in manifest["shards"])


def test_resume_skips_finished_scenes(train_split, tmp_path):
    out = tmp_path / "copy"
    shutil.copytree(train_split[0], out)
    before = {p.name: p.stat().st_mtime_ns for p in out.glob("scene-*.npz")}
    more = generate(out, 3, base_seed=3, split="train", config=small_config())
    after = {p.name: p.stat().st_mtime_ns for p in out.glob("scene-*.npz")}
    assert more["counts"]["scenes"] == 3
    assert all(after[name] == t for name, t in before.items()), "finished shards were rewritten"
    assert read_meta(out / shard_name(2))["seed"] == scene_seed(3, "train", 2)


def test_resume_removes_shards_half_written_by_killed_runs(train_split, tmp_path):
    out = tmp_path / "copy"
    shutil.copytree(train_split[0], out)
    dead = out / ".scene-000001.npz.partial-999999999.npz"  # no such process
    dead.write_bytes(b"half a shard")
    generate(out, 2, base_seed=3, split="train", config=small_config())
    assert not dead.exists()


def test_resume_refuses_other_settings(train_split):
    out, _ = train_split
    with pytest.raises(InputError, match="different seed"):
        generate(out, 2, base_seed=4, split="train", config=small_config())
    other = small_config()
    other.crops.spacing = 2.0
    with pytest.raises(InputError, match="different config"):
        generate(out, 2, base_seed=3, split="train", config=other)


def test_crop_dataset_reads_shards_lazily(train_split, monkeypatch):
    """Nothing is decoded up front; each shard is decoded once while its crops are read in shard
    order (with a cache of one shard), and every crop is the window of the stored volumes."""
    import complete.data.datasets as data
    from complete.data.datasets import CropDataset
    from complete.data.format import FILL, VOLUME_KEYS, encode_prediction, encode_scan, key, window

    out, manifest = train_split
    decodes = []
    real_load = data.load_shard
    monkeypatch.setattr(data, "load_shard", lambda path, keys: decodes.append(path.name) or real_load(path, keys))
    for level, shape in enumerate([(32, 64, 32), (32, 32, 32), (32, 16, 32)]):
        decodes.clear()
        ds = CropDataset(out, level, cache_shards=1)
        assert len(ds) == manifest["counts"]["crops"][level] and decodes == []
        order = ds.shard_order(torch.Generator().manual_seed(0))
        assert sorted(order) == list(range(len(ds)))
        samples = {i: ds[i] for i in order}
        shards_with_crops = {s["file"] for s in manifest["shards"] if s["crops"][level]}
        assert sorted(decodes) == sorted(shards_with_crops), "each shard decoded exactly once"
        for i, sample in samples.items():
            name, k = ds.index[i]
            with np.load(out / name) as a:
                start = a[key(level, "crops")][k]
                cut = {n: window(a[key(level, n)], start, shape, FILL[n]) for n in VOLUME_KEYS}
                np.testing.assert_array_equal(sample["input"].numpy(), encode_scan(cut["input_tsdf"], cut["known"]))
                np.testing.assert_array_equal(sample["target_tdf"][0].numpy(), cut["target_tdf"].astype(np.float32))
                np.testing.assert_array_equal(sample["target_labels"].numpy(), cut["target_labels"])
                assert ("coarse" in sample) == (level < 2)
                if level < 2:
                    half = tuple(s // 2 for s in shape)
                    coarse = encode_prediction(window(a[key(level + 1, "target_tdf")], start // 2, half, FILL["target_tdf"]),
                                               window(a[key(level + 1, "target_labels")], start // 2, half, FILL["target_labels"]))
                    np.testing.assert_array_equal(sample["coarse"].numpy(), coarse)
            assert np.all(start % 2 == 0), "crops nest in the coarser level's voxels"


def test_scene_dataset_holds_whole_volumes(test_split, train_split):
    from complete.data.datasets import SceneDataset

    for out, manifest in (test_split, train_split):
        scene = SceneDataset(out)[0]
        assert [list(level["input"].shape[1:]) for level in scene] == manifest["shards"][0]["grid_shapes"]


def test_random_crops_are_a_function_of_seed_and_index(train_split):
    from complete.data.datasets import RandomCrops, SceneDataset

    ds = SceneDataset(train_split[0])
    scenes = [ds.volumes(i, 0) for i in range(len(ds))]
    crops = RandomCrops(scenes, 0, (16, 32, 16), 50, seed=1)
    again = RandomCrops(scenes, 0, (16, 32, 16), 50, seed=1)
    other = RandomCrops(scenes, 0, (16, 32, 16), 50, seed=2)
    for i in (0, 7, 49):
        torch.testing.assert_close(crops[i]["input"], again[i]["input"])
    assert any(not torch.equal(crops[i]["input"], other[i]["input"]) for i in range(5))
    starts = [crops.start_of(i)[1] for i in range(50)]
    jitter = {int(s[1]) for s in starts}
    assert jitter <= {0, 2, 4} and len(jitter) > 1  # 0-0.1875 m at 4.7 cm, even voxels
    assert all(np.all(s % 2 == 0) for s in starts)
    assert all(float(crops[i]["target_tdf"].min()) < 1 for i in range(10)), "every crop holds surface"


def test_old_dataset_folders_are_refused(train_split, tmp_path):
    from complete.data.datasets import CropDataset

    out = tmp_path / "old"
    shutil.copytree(train_split[0], out)
    manifest = json.loads((out / "manifest.json").read_text())
    manifest["format_version"] = 1
    (out / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(InputError, match="format 1.*reads format 2.*regenerate"):
        CropDataset(out, 0)


def test_data_module_imports_without_open3d():
    """Training from shards needs numpy and torch only: every module of the data, network and
    training packages imports with Open3D hidden."""
    import subprocess
    import sys

    code = ("import sys; sys.modules['open3d'] = None\n"
            "import pkgutil, importlib, complete.data, complete.network, complete.training\n"
            "for pkg in (complete.data, complete.network, complete.training):\n"
            "    for m in pkgutil.iter_modules(pkg.__path__, pkg.__name__ + '.'):\n"
            "        importlib.import_module(m.name)\n"
            "assert 'open3d' not in [m for m in sys.modules if sys.modules[m] is not None]\n")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]


def test_cli_generates_and_reports(tmp_path, capsys):
    out = tmp_path / "data"
    assert main(["--out-dir", str(out), "--scenes", "1", "--seed", "9", "--split", "val", "--preset", "small"]) == 0
    assert "1 val scenes" in capsys.readouterr().err
    assert json.loads((out / "manifest.json").read_text())["split"] == "val"


@pytest.mark.parametrize("args, message", [
    (["--scenes", "0"], "at least 1"),
    (["--workers", "0", "--scenes", "1"], "at least 1"),
    ([], "--scenes"),
])
def test_cli_bad_input_exits_2(tmp_path, capsys, args, message):
    assert main(["--out-dir", str(tmp_path / "d")] + args) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_cli_out_must_be_a_folder(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["--out-dir", str(f), "--scenes", "1"]) == 2
    assert "is a file, and a folder goes here" in capsys.readouterr().err


def test_preview_shows_the_scene_beside_its_scan(offscreen, tmp_path):
    from PIL import Image

    out = tmp_path / "preview.png"
    assert main(["--preview", "3", "--preset", "small", "--out", str(out)]) == 0
    image = np.asarray(Image.open(out).convert("RGB"))
    assert image.shape[1] > 2 * image.shape[0]  # three panels side by side
    third = image.shape[1] // 3
    for k in range(3):  # every panel shows something besides the background
        panel = image[40:-60, k * third:(k + 1) * third]
        assert (panel.min(axis=2) < 200).mean() > 0.05
    assert main(["--preview", "3", "--preset", "small", "--out", str(out)]) == 2  # exists, no --force


def test_cli_makes_handheld_scans_with_the_complete_scans_targets(tmp_path, capsys):
    out = tmp_path / "data"
    argv = ["--out-dir", str(out), "--scenes", "1", "--seed", "9", "--split", "val", "--preset", "small",
            "--scan", "handheld", "--targets", "complete-scan"]
    assert main(argv) == 0
    config = json.loads((out / "manifest.json").read_text())["config"]
    assert config["targets"] == "complete-scan" and config["scan"]["trajectory"] == "walk"
    assert config["scan"]["sensor"]["edge_dropout"] > 0 and config["scan"]["pose_noise_m"] > 0
    with np.load(out / "scene-000000.npz") as shard:
        assert {"l0_target_known", "l0_paper_tdf", "l0_paper_labels"} <= set(shard.files)
    assert main(argv) == 0  # resumes: the scene is there
    assert main(argv[:-2]) == 2  # the paper's targets into the same folder: other settings
    assert "different config" in capsys.readouterr().err
