"""sc-datagen: shards, manifest, resume, the torch datasets, the CLI and the preview."""
import json
import shutil

import numpy as np
import pytest

from complete.synth.cli import main
from complete.synth.datagen import generate, read_meta, scene_seed, shard_name
from reconstruct.errors import InputError
from semantics.labels import CLASSES
from tests.complete.conftest import small_config

TSDF_ATOL = 3 * 2 ** -10  # shards keep the TSDF as float16 (11-bit mantissa) on [-3, 3]


@pytest.fixture(scope="module")
def test_split(tmp_path_factory):
    out = tmp_path_factory.mktemp("test-split")
    return out, generate(out, 1, base_seed=5, split="test", config=small_config())


@pytest.fixture(scope="module")
def train_split(tmp_path_factory):
    out = tmp_path_factory.mktemp("train-split")
    return out, generate(out, 2, base_seed=3, split="train", config=small_config())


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


def test_manifest_records_version_config_counts_and_classes(train_split):
    out, manifest = train_split
    on_disk = json.loads((out / "manifest.json").read_text())
    assert on_disk == json.loads(json.dumps(manifest))
    assert manifest["code_version"].startswith("0.")
    assert manifest["config"]["fusion"]["voxel_size"] == pytest.approx(0.047)
    assert manifest["counts"]["scenes"] == 2
    crops = manifest["counts"]["crops"]
    assert crops == [sum(s["crops"][lv] for s in manifest["shards"]) for lv in range(3)]
    sizes = [32 * 64 * 32, 32 * 32 * 32, 32 * 16 * 32]
    for lv in range(3):
        histogram = manifest["class_histogram"][f"level{lv}"]
        assert list(histogram) == list(CLASSES)
        assert sum(histogram.values()) == crops[lv] * sizes[lv]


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


def test_crop_dataset_reads_shards_lazily(train_split):
    from complete.data import CropDataset

    out, manifest = train_split
    for level, shape in enumerate([(32, 64, 32), (32, 32, 32), (32, 16, 32)]):
        ds = CropDataset(out, level, cache_shards=1)
        assert len(ds) == manifest["counts"]["crops"][level]
        sample = ds[len(ds) - 1]
        assert tuple(sample["input"].shape) == (2,) + shape
        assert sample["input"][0].min() >= -1 and sample["input"][0].max() <= 1
        assert set(np.unique(sample["input"][1].numpy())) <= {0.0, 1.0}
        assert 0 <= float(sample["target_tdf"].min()) and float(sample["target_tdf"].max()) <= 3
        assert ("coarse_tdf" in sample) == (level < 2)
        if level < 2:
            assert tuple(sample["coarse_tdf"].shape) == (1,) + tuple(s // 2 for s in shape)
        assert sorted(ds.shard_order()) == list(range(len(ds)))


def test_scene_dataset_holds_whole_volumes(test_split):
    from complete.data import CropDataset, SceneDataset

    out, manifest = test_split
    scene = SceneDataset(out)[0]
    assert [list(level["input"].shape[1:]) for level in scene] == manifest["shards"][0]["grid_shapes"]
    with pytest.raises(InputError, match="whole scenes"):
        CropDataset(out, 0)


def test_cli_generates_and_reports(tmp_path, capsys):
    out = tmp_path / "data"
    assert main(["--out", str(out), "--scenes", "1", "--seed", "9", "--split", "val", "--preset", "small"]) == 0
    assert "1 val scenes" in capsys.readouterr().err
    assert json.loads((out / "manifest.json").read_text())["split"] == "val"


@pytest.mark.parametrize("args, message", [
    (["--scenes", "0"], "at least 1"),
    (["--workers", "0", "--scenes", "1"], "at least 1"),
    ([], "--scenes"),
])
def test_cli_bad_input_exits_2(tmp_path, capsys, args, message):
    assert main(["--out", str(tmp_path / "d")] + args) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_cli_out_must_be_a_folder(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["--out", str(f), "--scenes", "1"]) == 2
    assert "must be a folder" in capsys.readouterr().err


def test_preview_shows_the_scene_beside_its_scan(tmp_path):
    from PIL import Image

    from viz.render import offscreen_error

    reason = offscreen_error()
    if reason:
        pytest.skip(f"no offscreen OpenGL context: {reason}")
    out = tmp_path / "preview.png"
    assert main(["--preview", "3", "--preset", "small", "--out", str(out)]) == 0
    image = np.asarray(Image.open(out).convert("RGB"))
    assert image.shape[1] > 2 * image.shape[0]  # three panels side by side
    third = image.shape[1] // 3
    for k in range(3):  # every panel shows something besides the background
        panel = image[40:-60, k * third:(k + 1) * third]
        assert (panel.min(axis=2) < 200).mean() > 0.05
    assert main(["--preview", "3", "--preset", "small", "--out", str(out)]) == 2  # exists, no --force
