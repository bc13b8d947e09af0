"""Pipeline stages, the pluggable completion stage, and saved results."""
import gc
import json
import weakref

import numpy as np
import pytest

from complete.config import CompletionConfig
from complete.pipeline import Pipeline, PipelineConfig
from complete.types import CompletionResult
from reconstruct.fusion import FusionConfig, TSDFFusion
from reconstruct.runtime.errors import InputError
from reconstruct.synthetic import demo_frames


@pytest.fixture(scope="module")
def result():
    config = PipelineConfig(fusion=FusionConfig(voxel_size=0.06), progress=False)
    return Pipeline(config).run(demo_frames(48, 120, 90))


def test_result_holds_mesh_grids_and_stage_times(result):
    assert {"survey", "fuse", "mesh"} <= set(result.timings)
    assert all(t >= 0 for t in result.timings.values())
    assert result.frames == 48
    assert [g.voxel_size for g in result.grids.levels] == pytest.approx([0.06, 0.12, 0.24])
    assert "export" in result.timings  # the grids were exported when first read
    assert len(result.mesh.faces) > 1000
    assert result.completion is None
    assert result.fused_voxels == np.count_nonzero(result.grids.finest.weight) > 10000
    assert "48 frames" in result.summary() and "known" in result.summary()
    assert result.has_grids


def test_a_mesh_only_run_exports_no_grids():
    """The mesh comes from the sparse blocks; the same surface as marching cubes on the dense grid."""
    from viz.mesh import extract_mesh

    config = PipelineConfig(fusion=FusionConfig(voxel_size=0.08), progress=False)
    result = Pipeline(config).run(demo_frames(16, 120, 90))
    assert not result.grids_exported and "export" not in result.timings
    summary = result.summary()
    assert f"{result.fused_voxels} voxels fused" in summary and "known" not in summary
    assert "grid_shape" not in result.stats()
    dense = extract_mesh(result.grids.finest, config.mesh)
    assert result.grids_exported and "grid_shape" in result.stats()
    assert len(dense.faces) == len(result.mesh.faces) > 500
    np.testing.assert_allclose(dense.bounds, result.mesh.bounds, atol=1e-4)


def test_a_run_without_grids_fuses_the_finest_level_alone_into_the_same_mesh(tmp_path):
    frames = demo_frames(16, 120, 90)
    meshes = {}
    for grids in (True, False):
        config = PipelineConfig(fusion=FusionConfig(voxel_size=0.08), progress=False, grids=grids)
        run = Pipeline(config).run(frames)
        meshes[grids] = run.mesh
    np.testing.assert_array_equal(meshes[True].vertices, meshes[False].vertices)
    np.testing.assert_array_equal(meshes[True].faces, meshes[False].faces)
    np.testing.assert_array_equal(meshes[True].colors, meshes[False].colors)
    assert run.fused_voxels > 1000 and "voxels fused" in run.summary()
    with pytest.raises(InputError, match="grids=False"):
        run.grids
    assert not run.has_grids
    run.save(tmp_path / "run")  # the mesh, config and stats; no grids to save
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == ["mesh.ply", "run.json"]
    with pytest.raises(InputError, match="grids must be True"):
        Pipeline(config, completer=RecordingCompleter()).run(frames)


def test_mesh_is_in_the_input_world_frame(result):
    lo, hi = result.mesh.bounds
    np.testing.assert_allclose(lo, [0.0, 0.0, 0.0], atol=0.1)
    np.testing.assert_allclose(hi, [4.0, 2.6, 3.6], atol=0.1)


def test_save_writes_mesh_grids_and_config(result, tmp_path):
    result.save(tmp_path / "run")
    names = sorted(p.name for p in (tmp_path / "run").iterdir())
    assert names == ["level0.npz", "level1.npz", "level2.npz", "mesh.ply", "run.json"]
    saved = json.loads((tmp_path / "run" / "run.json").read_text())
    assert saved["config"]["fusion"]["voxel_size"] == 0.06
    assert saved["stats"]["frames"] == 48


class RecordingCompleter:
    """A test double: fills the TDF from the input and labels everything as wall."""

    def __init__(self):
        self.calls = []

    def complete(self, grids):
        self.calls.append(grids)
        grid = grids.finest
        tdf = np.abs(np.where(grid.known, grid.tsdf, 3.0)).astype(np.float32)
        return CompletionResult(tdf, np.full(grid.shape, 10, np.uint8), grid)


def test_completion_is_a_pluggable_stage():
    completer = RecordingCompleter()
    config = PipelineConfig(fusion=FusionConfig(voxel_size=0.08), progress=False)
    result = Pipeline(config, completer=completer).run(demo_frames(16, 120, 90))
    assert len(completer.calls) == 1 and completer.calls[0] is result.grids
    assert "complete" in result.timings
    assert result.completion is not None
    assert result.mesh.labels is not None and set(np.unique(result.mesh.labels)) == {10}


@pytest.fixture
def fusions(monkeypatch):
    """Weak references to every TSDFFusion the pipeline makes (the survey's and the run's)."""
    made = []

    class Recorded(TSDFFusion):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            made.append(weakref.ref(self))

    monkeypatch.setattr("complete.pipeline.TSDFFusion", Recorded)
    return made


def _alive(refs) -> int:
    gc.collect()
    return sum(ref() is not None for ref in refs)


def test_the_result_lets_go_of_the_fusion_once_the_grids_are_exported(fusions):
    config = PipelineConfig(fusion=FusionConfig(voxel_size=0.1), progress=False)
    result = Pipeline(config).run(demo_frames(16, 80, 60))
    assert len(fusions) == 2 and _alive(fusions) == 1  # the survey's is gone; the run's exports the grids
    grids = result.grids
    assert _alive(fusions) == 0
    assert result.grids is grids and result.has_grids and result.export is None


@pytest.mark.parametrize("grids, completer", [(False, None), (True, RecordingCompleter)])
def test_a_run_that_exports_nothing_later_holds_no_fusion(fusions, grids, completer):
    """grids=False: nothing to export; with a completer: exported during the run."""
    config = PipelineConfig(fusion=FusionConfig(voxel_size=0.1), progress=False, grids=grids)
    result = Pipeline(config, completer=completer() if completer else None).run(demo_frames(16, 80, 60))
    assert len(fusions) == 2 and _alive(fusions) == 0
    assert result.has_grids == grids and len(result.mesh.faces) > 0


def test_one_shot_iterables_are_accepted():
    frames = demo_frames(48, 80, 60)
    config = PipelineConfig(fusion=FusionConfig(voxel_size=0.1), progress=False)
    result = Pipeline(config).run(iter([frames[i] for i in range(len(frames))]))
    assert result.frames == 48


def test_no_frames_is_an_input_error():
    with pytest.raises(InputError, match="no frames"):
        Pipeline(PipelineConfig(progress=False)).run([])


def test_mesh_in_the_aligned_frame_has_its_floor_at_zero():
    from reconstruct.synthetic import RenderedSequence, demo_intrinsics, demo_poses, demo_room
    from tests.reconstruct.test_types import _rotation

    tilt = np.eye(4)
    tilt[:3, :3] = _rotation((1, 0, 1), 30.0)
    tilt[:3, 3] = (1.0, 2.0, 3.0)
    frames = RenderedSequence(demo_room().transformed(tilt), demo_intrinsics(120, 90),
                              [tilt @ p for p in demo_poses(48)])
    config = PipelineConfig(fusion=FusionConfig(voxel_size=0.08), mesh_frame="aligned", progress=False)
    lo, hi = Pipeline(config).run(frames).mesh.bounds
    assert lo[1] == pytest.approx(0.0, abs=0.1) and hi[1] == pytest.approx(2.6, abs=0.1)


def test_a_completed_run_snapshots_three_panels_and_writes_labels(offscreen, tmp_path):
    from semantics.labels import CLASS_ID
    from semantics.palette import PALETTE
    from viz.export import read_mesh
    from viz.render import RenderConfig
    from viz.snapshot import GAP, pipeline_snapshot

    class FloorAndWalls(RecordingCompleter):
        def complete(self, grids):
            done = super().complete(grids)
            grid = done.grid
            ijk = np.stack(np.meshgrid(*[np.arange(n) for n in grid.shape], indexing="ij"), -1).reshape(-1, 3)
            height = grid.voxel_to_world(ijk)[:, 1].reshape(grid.shape)  # the demo's world is y-up
            labels = np.where(height < 0.2, CLASS_ID["floor"], CLASS_ID["wall"]).astype(np.uint8)
            return CompletionResult(done.tdf, labels, done.grid)

    config = PipelineConfig(fusion=FusionConfig(voxel_size=0.08), progress=False)
    result = Pipeline(config, completer=FloorAndWalls()).run(demo_frames(16, 120, 90))
    unshaded = RenderConfig(size=(160, 120), view="top", ambient=1.0, diffuse=0.0, antialias=False)
    figure = pipeline_snapshot(result, unshaded)
    assert figure.shape[1] == 3 * 160 + 4 * GAP
    semantic = figure[:, 2 * (160 + GAP) + GAP:][:, :160]
    for name in ("floor", "wall"):
        assert np.all(semantic == PALETTE[CLASS_ID[name]], axis=2).sum() > 100, name
    result.save(tmp_path / "run")
    labels = read_mesh(tmp_path / "run" / "mesh.ply").labels
    assert set(np.unique(labels)) == {CLASS_ID["floor"], CLASS_ID["wall"]}
    assert json.loads((tmp_path / "run" / "run.json").read_text())["stats"]["label_histogram"]["floor"] > 0


def test_a_bad_mesh_frame_fails_before_any_frame_is_read():
    def frames():
        raise AssertionError("a frame was read")
        yield

    with pytest.raises(InputError, match="mesh_frame must be 'world' or 'aligned'"):
        Pipeline(PipelineConfig(mesh_frame="camera", progress=False)).run(frames())


# --- completion by default ---------------------------------------------------------------------

def _no_frames():
    raise AssertionError("a frame was read")
    yield


def test_the_default_pipeline_completes_with_the_package_weights_folder(random_package_weights, caplog):
    """No weights in the config: the pipeline loads the package's weights folder (random weights
    stand in for the shipped ones; tests/complete/test_cli.py and test_shipped.py run the real ones)."""
    config = PipelineConfig(fusion=FusionConfig(voxel_size=0.1), progress=False)
    result = Pipeline(config).run(demo_frames(16, 80, 60))
    assert result.completion is not None and len(result.completion.levels) == 3
    assert result.weights == str(random_package_weights) and result.stats()["completion"]["weights"] == str(random_package_weights)
    assert result.mesh.labels is not None and result.mesh.observed is not None
    assert not [r for r in caplog.records if r.levelname == "WARNING"]


def test_without_shipped_weights_the_default_pipeline_warns_once_and_reconstructs(caplog, tmp_path):
    """tests/conftest.py hides any shipped weights: the state of a checkout before they land."""
    pipeline = Pipeline(PipelineConfig(fusion=FusionConfig(voxel_size=0.1), progress=False))
    frames = demo_frames(16, 80, 60)
    results = [pipeline.run(frames), pipeline.run(frames)]
    warnings = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert len(warnings) == 1 and "no ScanComplete weights ship with this installation" in warnings[0]
    assert all(r.completion is None and r.mesh.observed is None for r in results)
    from viz.export import read_mesh

    results[0].save(tmp_path / "run")
    assert len(read_mesh(tmp_path / "run" / "mesh.ply").faces) == len(results[0].mesh.faces) > 100


def test_complete_false_reconstructs_only_and_a_given_completer_wins(random_package_weights, caplog):
    frames = demo_frames(16, 80, 60)
    off = PipelineConfig(fusion=FusionConfig(voxel_size=0.1), progress=False, completion=None)
    assert Pipeline(off).run(frames).completion is None
    completer = RecordingCompleter()
    result = Pipeline(off, completer=completer).run(frames)
    assert len(completer.calls) == 1 and result.completion is not None and result.weights is None
    assert not caplog.records or all(r.levelname != "WARNING" for r in caplog.records)


@pytest.mark.parametrize("damage", ["missing", "truncated", "another architecture"])
def test_bad_explicit_weights_fail_in_one_line_before_any_frame_is_read(random_weights, tmp_path, damage):
    import shutil

    from complete.network.checkpoints import save_level
    from complete.network.level import LevelNet, preset
    from reconstruct.runtime.errors import CheckpointError

    weights = tmp_path / "w"
    if damage != "missing":
        shutil.copytree(random_weights, weights)
    if damage == "truncated":
        path = weights / "level1.safetensors"
        path.write_bytes(path.read_bytes()[:100])
    elif damage == "another architecture":  # the cpu preset's parameters under the tiny preset's config
        save_level(LevelNet(preset("cpu", 0)), tmp_path / "cpu")
        shutil.copy(tmp_path / "cpu" / "level0.safetensors", weights / "level0.safetensors")
    with pytest.raises(CheckpointError) as error:
        Pipeline(PipelineConfig(completion=CompletionConfig(weights=str(weights)), progress=False)).run(_no_frames())
    assert "\n" not in str(error.value) and str(weights) in str(error.value)


def test_saved_grids_hold_the_prediction_of_every_level(random_package_weights, tmp_path):
    from semantics.labels import CLASSES

    config = PipelineConfig(fusion=FusionConfig(voxel_size=0.1), progress=False)
    result = Pipeline(config).run(demo_frames(16, 80, 60))
    result.save(tmp_path / "run")
    for level, prediction in enumerate(result.completion.levels):
        data = np.load(tmp_path / "run" / f"level{level}.npz")
        assert data["tdf"].dtype == np.float16 and data["labels"].dtype == np.uint8
        assert data["tdf"].shape == data["labels"].shape == data["known"].shape
        np.testing.assert_allclose(data["tdf"], prediction.tdf, atol=2e-3)  # float16 steps near 3
        np.testing.assert_array_equal(data["labels"], prediction.labels)
        assert tuple(data["classes"]) == CLASSES


# --- the completed mesh's snapshot, against a golden -------------------------------------------

class ExactCompletion:
    """A stub completer, not a network: it returns the scene's exact target, the TDF (the distance
    from each finest voxel's centre to the scene's nearest triangle, voxels, truncated at 3) and,
    within the network's surface band, that triangle's class; so the mesh is a genuinely completed
    scene, with no network in the loop."""

    def __init__(self, scene):
        from reconstruct.synthetic import SceneRaycaster

        self.raycaster = SceneRaycaster(scene)

    def complete(self, grids):
        from semantics.labels import SURFACE_VOXELS

        grid = grids.finest
        centres = grid.voxel_to_world(np.indices(grid.shape).reshape(3, -1).T)
        distance, triangle = self.raycaster.nearest_surface(centres)
        tdf = np.minimum(distance / grid.voxel_size, 3.0).astype(np.float32)
        labels = np.where(tdf < SURFACE_VOXELS, self.raycaster.labels[triangle], 0).astype(np.uint8)
        return CompletionResult(tdf.reshape(grid.shape), labels.reshape(grid.shape), grid)


def test_the_snapshot_of_a_completed_scene_matches_its_golden(offscreen, golden):
    """The demo room scanned from 16 views on a loop looking in and down (80x60, 8 cm voxels): the
    floor behind the cameras and behind the furniture was never seen. Completed exactly, the
    snapshot shows the fused input, the whole room with the completed part tinted, and its labels."""
    from reconstruct.synthetic import RenderedSequence, demo_intrinsics, demo_room, orbit
    from semantics.labels import CLASS_ID
    from viz.render import RenderConfig
    from viz.snapshot import pipeline_snapshot

    scene = demo_room()
    frames = RenderedSequence(scene, demo_intrinsics(80, 60), orbit((2.0, 1.8), 1.2, 1.7, 16, -1.0, 0.4))
    config = PipelineConfig(fusion=FusionConfig(voxel_size=0.08), progress=False)
    result = Pipeline(config, completer=ExactCompletion(scene)).run(frames)
    stats = result.stats()
    assert 0.1 * stats["area_m2"] < stats["completed_area_m2"] < 0.6 * stats["area_m2"]
    assert stats["label_area_m2"]["floor"] > 10 and stats["label_area_m2"]["sofa"] > 1
    assert set(np.unique(result.mesh.labels)) == {CLASS_ID[c] for c in ("wall", "floor", "table", "sofa", "furniture",
                                                                         "objects", "chair")}
    figure = pipeline_snapshot(result, RenderConfig(size=(160, 120), view="top", antialias=False))
    golden(figure, "completed_demo_room_top")


def test_adaptation_without_the_network_is_refused_before_any_frame_is_read():
    """CompletionConfig.adapt fine-tunes the ScanComplete network: with another completer the run
    stops in one line before it reads a frame."""
    from complete.adapt import AdaptConfig

    config = PipelineConfig(completion=CompletionConfig(adapt=AdaptConfig(seconds=5.0)), progress=False)
    with pytest.raises(InputError, match="adaptation .* fine-tunes the ScanComplete network, but the completer is "
                                         "RecordingCompleter"):
        Pipeline(config, completer=RecordingCompleter()).run(_no_frames())


@pytest.mark.parametrize("fields, match", [({"tracking": "estimate"}, "tracking must be a TrackingConfig"),
                                           ({"completion": {"weights": "runs/cpu"}}, "completion must be a CompletionConfig"),
                                           ({"mesh_frame": "camera"}, "mesh_frame"),
                                           ({"survey_frames": 0}, "survey_frames")])
def test_a_config_checks_its_fields_when_made(fields, match):
    with pytest.raises(InputError, match=match):
        PipelineConfig(**fields)
    with pytest.raises(InputError, match="adapt must be an AdaptConfig"):
        CompletionConfig(adapt=60.0)
