"""sc-reconstruct end to end; its handling of bad input is in tests/reconstruct/test_bad_inputs.py."""
import json

import numpy as np
import pytest

from complete.cli.reconstruct import main
from tests.reconstruct.layouts import write_scan

# The issue gives the HoloLens room as about 9.3 x 2.7 x 10.2 m; a few noisy voxels at the scan's
# far edges move a bounding box by a few decimetres.
HOLOLENS_ROOM_M = np.array([9.3, 2.7, 10.2])
ROOM_TOLERANCE_M = 0.5


def test_hololens_end_to_end(hololens_dir, out_dir, capsys):
    import trimesh

    out = out_dir / "room.ply"
    code = main(["--rgbd", str(hololens_dir), "--out", str(out), "--no-complete",
                 "--save-grids", str(out_dir / "grids")])
    assert code == 0
    summary = capsys.readouterr().err.strip().splitlines()[-1]
    assert "187 frames" in summary and "vertices" in summary and "fuse" in summary
    assert "known" in summary and "export" in summary  # --save-grids exported the dense grids
    assert json.loads((out_dir / "room.ply.json").read_text())["config"]["grids"] is True
    mesh = trimesh.load(out, process=False)
    extent = mesh.bounds[1] - mesh.bounds[0]
    np.testing.assert_allclose(extent, HOLOLENS_ROOM_M, atol=ROOM_TOLERANCE_M)
    assert mesh.visual.vertex_colors[:, :3].std() > 10  # fused colour, not a flat default
    for level, voxel in enumerate([0.047, 0.094, 0.188]):
        data = np.load(out_dir / "grids" / f"level{level}.npz")
        assert data["voxel_size"] == pytest.approx(voxel)
        assert data["input_tsdf"].shape == data["known"].shape
        assert np.abs(data["input_tsdf"]).max() <= 3.0
        np.testing.assert_allclose(data["world_from_grid"][:3, 3], data["origin"])
        # Gravity alignment: the grid's y axis is the world's up (HoloLens world is roughly y-up).
        assert data["world_from_grid"][1, 1] / voxel > 0.99


def test_demo_completes_with_the_shipped_weights_by_default(out_dir, monkeypatch, caplog):
    """What a user gets from ``sc-reconstruct --demo``: the package's own weights complete the
    scan, so the mesh is labelled, marks what it completed, and has more surface than the same
    run with --no-complete."""
    from tests.conftest import PACKAGE_WEIGHTS
    from viz.export import read_mesh

    monkeypatch.setattr("complete.network.shipped.SHIPPED", PACKAGE_WEIGHTS)  # undo tests/conftest.py
    out, fused_out = out_dir / "demo.ply", out_dir / "fused.ply"
    assert main(["--demo", "--out", str(out)]) == 0
    assert not [r for r in caplog.records if r.levelname == "WARNING"]
    assert main(["--demo", "--out", str(fused_out), "--no-complete"]) == 0
    assert sorted(p.name for p in out_dir.iterdir()) == ["demo.ply", "demo.ply.json", "fused.ply", "fused.ply.json"]
    record = json.loads((out_dir / "demo.ply.json").read_text())
    stats, fused = record["stats"], json.loads((out_dir / "fused.ply.json").read_text())["stats"]
    assert record["config"]["completion"]["weights"] is None  # the default run: the shipped weights
    assert stats["completed"] is True and fused["completed"] is False
    assert stats["completion"]["weights"] == str(PACKAGE_WEIGHTS)
    assert sorted(stats["completion"]["seconds_per_level"]) == ["level0", "level1", "level2"]
    assert 0 < stats["completed_area_m2"] < stats["area_m2"]
    assert stats["completed_area_m2"] + stats["observed_area_m2"] == pytest.approx(stats["area_m2"], abs=1e-3)
    assert stats["faces"] > fused["faces"] and stats["area_m2"] > fused["area_m2"]
    mesh = read_mesh(out)
    assert len(mesh.faces) == stats["faces"] and mesh.labels is not None and mesh.observed is not None
    assert (~mesh.observed).any() and mesh.observed.any()
    assert len(set(np.unique(mesh.labels)) - {0}) > 1  # labelled with several classes, not one


def test_demo_with_an_empty_weights_folder_warns_once_and_reconstructs_only(tmp_path, out_dir, monkeypatch,
                                                                            capsys, caplog):
    """An installation whose weights folder is empty (a supported case: the run says so and
    fuses): one warning that names the folder and --weights, and a mesh-only run."""
    import trimesh

    empty = tmp_path / "weights" / "cpu"
    empty.mkdir(parents=True)
    monkeypatch.setattr("complete.network.shipped.SHIPPED", empty)
    out = out_dir / "demo.obj"
    assert main(["--demo", "--out", str(out)]) == 0
    warnings = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert len(warnings) == 1 and "no ScanComplete weights ship" in warnings[0]
    assert str(empty) in warnings[0] and "--weights" in warnings[0]
    err = capsys.readouterr().err
    summary = err.strip().splitlines()[-1]
    assert "voxels fused" in summary and "export" not in summary  # a mesh-only run: no dense grids
    # ... and it fused the finest level alone (no --save-grids).
    record = json.loads((out_dir / "demo.obj.json").read_text())
    assert record["config"]["grids"] is False and record["stats"]["completed"] is False
    mesh = trimesh.load(out, process=False, force="mesh")
    np.testing.assert_allclose(mesh.bounds[1] - mesh.bounds[0], [4.0, 2.6, 3.6], atol=0.1)


def _without_seconds(record: dict) -> dict:
    return {**record, "stats": {k: v for k, v in record["stats"].items() if k != "seconds"}}


@pytest.mark.parametrize("save_grids", [True, False])
def test_the_cli_writes_what_pipeline_result_save_writes(out_dir, monkeypatch, save_grids):
    """One save path: for the same run, the CLI's mesh, grids and JSON are those of
    PipelineResult.save, apart from the seconds per stage."""
    import io

    from complete.pipeline import Pipeline

    results = []
    run = Pipeline.run
    monkeypatch.setattr(Pipeline, "run", lambda self, frames, **kw: results.append(run(self, frames, **kw)) or results[-1])
    out = out_dir / "mesh.ply"
    grids = ["--save-grids", str(out_dir)] if save_grids else []
    assert main(["--demo", "--stride", "2", "--voxel-size", "0.1", "--out", str(out), *grids]) == 0
    written = {p.name: p.read_bytes() for p in out_dir.iterdir()}
    levels = [f"level{i}.npz" for i in range(3)] if save_grids else []
    assert sorted(written) == levels + ["mesh.ply", "mesh.ply.json"]
    results[0].save(out_dir)  # the same folder and mesh name, so the same paths in the JSON
    assert sorted(p.name for p in out_dir.iterdir()) == sorted(written) + ["run.json"]
    assert out.read_bytes() == written["mesh.ply"]
    for name in levels:
        saved, cli = np.load(out_dir / name), np.load(io.BytesIO(written[name]))
        assert saved.files == cli.files
        for array in saved.files:
            np.testing.assert_array_equal(saved[array], cli[array], err_msg=f"{name}: {array}")
    saved = json.loads((out_dir / "run.json").read_text())
    assert _without_seconds(saved) == _without_seconds(json.loads(written["mesh.ply.json"]))
    assert saved["config"]["grids"] is save_grids and saved["stats"]["faces"] > 1000


def test_existing_out_needs_force(tmp_path, scan_frames, out_dir, capsys):
    root = write_scan(tmp_path, scan_frames)
    out = out_dir / "m.ply"
    out.write_text("keep me")
    code = main(["--rgbd", str(root), "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "already exists; pass --force" in err[0]
    assert out.read_text() == "keep me"
    assert main(["--rgbd", str(root), "--out", str(out), "--force", "--no-complete"]) == 0
    assert out.read_bytes().startswith(b"ply")


def test_demo_snapshot_and_numbers(offscreen, out_dir, capsys):
    import json

    import trimesh
    from PIL import Image

    from viz.cli import main as render_main
    from viz.snapshot import FONT_SIZE, GAP

    out, snapshot = out_dir / "demo.ply", out_dir / "demo.png"
    assert main(["--demo", "--out", str(out), "--snapshot", str(snapshot)]) == 0
    summary = capsys.readouterr().err.strip().splitlines()[-1]
    assert "faces, box 4.0" in summary and "snapshot" in summary and str(snapshot) in summary
    assert sorted(p.name for p in out_dir.iterdir()) == ["demo.ply", "demo.ply.json", "demo.png"]
    # Without completion, the fused input alone: one 640x480 panel under its title.
    image = np.asarray(Image.open(snapshot).convert("RGB"))
    assert image.shape == (480 + FONT_SIZE + 3 * GAP, 640 + 2 * GAP, 3)
    assert (image != 255).any(axis=2).mean() > 0.1  # walls and what the scan saw of the floor
    meta = json.loads((out_dir / "demo.ply.json").read_text())
    mesh = trimesh.load(out, process=False)
    assert meta["stats"]["vertices"] == len(mesh.vertices) and meta["stats"]["faces"] == len(mesh.faces)
    np.testing.assert_allclose(meta["stats"]["extent"], [4.0, 2.6, 3.6], atol=0.1)
    assert meta["snapshot"] == str(snapshot) and np.asarray(meta["aligned_from_world"]).shape == (4, 4)
    # sc-render reads the mesh's frame from that JSON.
    assert render_main([str(out), "--out", str(out_dir / "top.png"), "--view", "top", "--size", "160x120"]) == 0
    assert "(demo.ply.json)" in capsys.readouterr().err


@pytest.mark.parametrize("name, existing, match", [("s.jpg", None, "must be a .png"),
                                                   ("no/s.png", None, "does not exist"),
                                                   ("s.png", "s.png", "already exists; pass --force"),
                                                   ("s.png", "m.ply.json", "already exists; pass --force")])
def test_bad_snapshot_fails_before_fusion(tmp_path, scan_frames, out_dir, capsys, name, existing, match):
    root = write_scan(tmp_path, scan_frames)
    if existing:
        (out_dir / existing).write_text("keep me")
    code = main(["--rgbd", str(root), "--out", str(out_dir / "m.ply"), "--snapshot", str(out_dir / name)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and match in err[0], err
    assert sorted(p.name for p in out_dir.iterdir()) == ([existing] if existing else [])


def test_weights_complete_the_demo_scan(random_weights, out_dir, caplog):
    out = out_dir / "done.ply"
    demo = ["--demo", "--stride", "2", "--voxel-size", "0.1", "--out", str(out)]
    assert main([*demo, "--weights", str(random_weights)]) == 0
    record = json.loads((out_dir / "done.ply.json").read_text())
    assert record["stats"]["completed"] is True and record["config"]["grids"] is True
    assert record["stats"]["completion"]["weights"] == str(random_weights)
    assert "complete" in record["stats"]["seconds"]
    assert not [r for r in caplog.records if r.levelname == "WARNING"]  # --weights: no word of shipped ones
    assert {"label", "observed"} <= set(_ply_properties(out))
    # --no-complete wins over --weights
    assert main([*demo, "--weights", str(random_weights), "--no-complete", "--force"]) == 0
    assert json.loads((out_dir / "done.ply.json").read_text())["stats"]["completed"] is False


def _damage(weights, damage: str, scratch) -> None:
    """Spoil a copy of a weights folder in one of the ways a user meets."""
    import shutil

    from complete.network.checkpoints import save_level
    from complete.network.level import LevelNet, preset

    if damage == "missing":
        shutil.rmtree(weights)
    elif damage == "truncated":
        path = weights / "level0.safetensors"
        path.write_bytes(path.read_bytes()[:64])
    elif damage == "no level 0":
        (weights / "level0.safetensors").unlink()
        (weights / "level0.json").unlink()
    elif damage == "another architecture":  # the cpu preset's parameters beside the tiny preset's config
        save_level(LevelNet(preset("cpu", 0)), scratch)
        shutil.copy(scratch / "level0.safetensors", weights / "level0.safetensors")
    elif damage == "another version":  # weights written by a future release
        meta = weights / "level2.json"
        doc = json.loads(meta.read_text())
        doc["arch_version"] += 1
        meta.write_text(json.dumps(doc))


DAMAGES = ["missing", "truncated", "no level 0", "another architecture", "another version"]


@pytest.mark.parametrize("damage", DAMAGES)
def test_bad_weights_exit_2_before_fusion(random_weights, tmp_path, out_dir, capsys, damage):
    import shutil

    weights = tmp_path / "w"
    shutil.copytree(random_weights, weights)
    _damage(weights, damage, tmp_path / "scratch")
    out = out_dir / "bad.ply"
    assert main(["--demo", "--out", str(out), "--weights", str(weights)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and str(weights) in err
    assert not out.exists() and list(out_dir.iterdir()) == []


@pytest.mark.parametrize("damage", ["truncated", "another version"])
def test_damaged_shipped_weights_exit_2_before_fusion(random_weights, tmp_path, out_dir, capsys, monkeypatch, damage):
    """A broken installation is refused like bad --weights, not silently run without completion."""
    import shutil

    weights = tmp_path / "models" / "cpu"
    shutil.copytree(random_weights, weights)
    _damage(weights, damage, tmp_path / "scratch")
    monkeypatch.setattr("complete.network.shipped.SHIPPED", weights)
    assert main(["--demo", "--out", str(out_dir / "bad.ply")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and str(weights) in err and list(out_dir.iterdir()) == []


def _ply_properties(path) -> list[str]:
    import trimesh

    return list(trimesh.load(path, process=False).metadata["_ply_raw"]["vertex"]["data"].dtype.names)


def test_the_package_weights_folder_completes_by_default(random_package_weights, tmp_path, scan_frames, out_dir, caplog):
    """No --weights: the weights in the package's folder (random ones stand in for the shipped
    weights here; test_demo_completes_with_the_shipped_weights_by_default runs the real ones)
    complete the scan; the PLY carries label and observed, --save-grids the prediction, the JSON
    the completion's numbers."""
    from semantics.labels import CLASSES, NUM_CLASSES
    from viz.export import read_mesh

    root = write_scan(tmp_path, scan_frames)
    out, grids = out_dir / "room.ply", out_dir / "grids"
    assert main(["--rgbd", str(root), "--out", str(out), "--voxel-size", "0.1", "--save-grids", str(grids)]) == 0
    assert not [r for r in caplog.records if r.levelname == "WARNING"]
    assert {"label", "observed"} <= set(_ply_properties(out))
    mesh = read_mesh(out)
    assert len(mesh.faces) > 0 and mesh.labels.max() < NUM_CLASSES and mesh.observed.dtype == bool
    record = json.loads((out_dir / "room.ply.json").read_text())
    stats = record["stats"]
    assert stats["completed"] is True and record["config"]["completion"] is not None and record["config"]["grids"] is True
    assert stats["completion"]["weights"] == str(random_package_weights) and stats["completion"]["surface"] == "signed"
    assert sorted(stats["completion"]["seconds_per_level"]) == ["level0", "level1", "level2"]
    assert stats["completed_area_m2"] + stats["observed_area_m2"] == pytest.approx(stats["area_m2"], abs=1e-3)
    assert sum(stats["label_area_m2"].values()) == pytest.approx(stats["area_m2"], abs=1e-2)
    for level in range(3):
        data = np.load(grids / f"level{level}.npz")
        assert data["tdf"].shape == data["labels"].shape == data["known"].shape
        assert 0 <= data["tdf"].min() and data["tdf"].max() <= 3 and data["labels"].max() < NUM_CLASSES
        assert tuple(data["classes"]) == CLASSES


def test_no_complete_writes_none_of_the_completion(random_package_weights, tmp_path, scan_frames, out_dir):
    root = write_scan(tmp_path, scan_frames)
    out = out_dir / "room.ply"
    assert main(["--rgbd", str(root), "--out", str(out), "--voxel-size", "0.1", "--no-complete",
                 "--save-grids", str(out_dir / "grids")]) == 0
    assert not {"label", "observed"} & set(_ply_properties(out))
    record = json.loads((out_dir / "room.ply.json").read_text())
    assert record["stats"]["completed"] is False and "completion" not in record["stats"]
    assert "completed_area_m2" not in record["stats"] and record["config"]["completion"] is None
    assert "tdf" not in np.load(out_dir / "grids" / "level0.npz").files


def test_semantic_colour_and_the_signed_surface(random_package_weights, tmp_path, scan_frames, out_dir):
    from semantics.palette import PALETTE
    from viz.export import read_mesh

    root = write_scan(tmp_path, scan_frames)
    out = out_dir / "room.ply"
    assert main(["--rgbd", str(root), "--out", str(out), "--voxel-size", "0.1", "--color", "semantic",
                 "--surface", "signed"]) == 0
    mesh = read_mesh(out)
    np.testing.assert_array_equal(mesh.colors, PALETTE[mesh.labels])
    record = json.loads((out_dir / "room.ply.json").read_text())
    assert record["config"]["mesh"]["color"] == "semantic" and record["stats"]["completion"]["surface"] == "signed"


@pytest.mark.parametrize("args", [["--no-complete"], []])  # [], as no weights ship (tests/conftest.py)
def test_semantic_colour_without_a_completion_exits_2_before_fusion(tmp_path, scan_frames, out_dir, capsys, args):
    root = write_scan(tmp_path, scan_frames)
    assert main(["--rgbd", str(root), "--out", str(out_dir / "m.ply"), "--color", "semantic", *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "semantic" in err[0] and "does not complete" in err[0], err
    assert list(out_dir.iterdir()) == []


def test_a_completed_snapshot_has_three_panels(offscreen, random_package_weights, tmp_path, scan_frames, out_dir):
    from PIL import Image

    from viz.snapshot import GAP

    root = write_scan(tmp_path, scan_frames)
    snapshot = out_dir / "s.png"
    assert main(["--rgbd", str(root), "--out", str(out_dir / "m.ply"), "--voxel-size", "0.1",
                 "--snapshot", str(snapshot), "--snapshot-view", "top"]) == 0
    assert np.asarray(Image.open(snapshot)).shape[1] == 3 * 640 + 4 * GAP


def test_an_option_that_would_do_nothing_is_refused(out_dir, capsys):
    """--adapt adapts the network that completes: with --no-complete it is refused, not ignored."""
    assert main(["--demo", "--out", str(out_dir / "m.ply"), "--no-complete", "--adapt", "5"]) == 2
    assert "--adapt fine-tunes the network that completes the scan; it does nothing with --no-complete" in \
        capsys.readouterr().err
    assert not list(out_dir.iterdir())
