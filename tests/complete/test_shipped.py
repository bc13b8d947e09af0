"""The weights that ship in the package (complete/network/weights/cpu/): they load, complete a scan better
than the scan itself, and sc-reconstruct completes with them by default."""
import json

import numpy as np
import pytest

from complete.evaluation.metrics import input_tdf, tdf_l1
from tests.conftest import PACKAGE_WEIGHTS

pytestmark = pytest.mark.skipif(not (PACKAGE_WEIGHTS / "level0.safetensors").is_file(),
                                reason=f"no weights ship in this checkout ({PACKAGE_WEIGHTS} is empty)")


@pytest.fixture(scope="module")
def model():
    from complete.network.hierarchy import ScanComplete

    return ScanComplete.load(PACKAGE_WEIGHTS)


def test_the_shipped_weights_are_the_cpu_preset_of_every_level(model):
    from complete.network.level import preset

    assert model.levels == 3 and model.first == 0
    for lv, net in enumerate(model.nets):
        assert net.config == preset("cpu", lv)
    files = list(PACKAGE_WEIGHTS.iterdir())
    assert sum(f.stat().st_size for f in files) <= 25 * 2 ** 20


def test_the_shipped_weights_complete_a_synthetic_scan(model, small_pair):
    """A procedural room the weights never saw (seed 7 of the test fixtures): the right sizes and
    labels, more surface than the scan, and a TDF closer to the complete scene's than the scan's
    (the weights learned the complete scan's target, which leaves out what no camera sees; the
    paper's target, here, holds those faces too)."""
    result = model.complete(small_pair.grids)
    grid = small_pair.grids.finest
    assert result.tdf.shape == result.labels.shape == grid.shape
    assert result.labels.max() < 12 and result.tdf.min() >= 0 and result.tdf.max() <= 3
    assert [lv.tdf.shape for lv in result.levels] == [g.shape for g in small_pair.grids.levels]
    surface_in = int((grid.known & (np.abs(grid.tsdf) < 1)).sum())
    assert int((result.tdf < 1).sum()) > surface_in
    target = small_pair.targets[0].tdf
    ours = tdf_l1(result.tdf, target, grid.known)
    scan = tdf_l1(input_tdf(grid.tsdf, grid.known), target, grid.known)
    assert ours["entire"] < 0.9 * scan["entire"] and ours["unknown"] < scan["unknown"]


def test_sc_reconstruct_completes_the_hololens_scan_by_default(hololens_dir, out_dir, monkeypatch):
    """The default run (no --weights) on every third frame of the HoloLens room: a PLY with label
    and observed, and more surface than the same run with --no-complete."""
    from complete.cli.reconstruct import main

    monkeypatch.setattr("complete.network.shipped.SHIPPED", PACKAGE_WEIGHTS)
    args = ["--rgbd", str(hololens_dir), "--stride", "3"]
    assert main(args + ["--out", str(out_dir / "completed.ply")]) == 0
    assert main(args + ["--out", str(out_dir / "fused.ply"), "--no-complete"]) == 0
    from viz.export import read_mesh

    mesh = read_mesh(out_dir / "completed.ply")
    assert mesh.labels is not None and mesh.observed is not None and (~mesh.observed).any()
    completed = json.loads((out_dir / "completed.ply.json").read_text())["stats"]
    fused = json.loads((out_dir / "fused.ply.json").read_text())["stats"]
    assert completed["completion"]["weights"] == str(PACKAGE_WEIGHTS)
    assert completed["area_m2"] > fused["area_m2"] and completed["completed_area_m2"] > 0


def test_the_shipped_weights_improve_the_hololens_room(hololens_dir):
    """What a user needs from completion, on a real scan: half the HoloLens room's frames (every
    other frame of the first half), completed with the shipped weights and the default options,
    against the fusion of all 187 frames. The completed mesh's F-score at 5 cm is above the fused
    mesh's, at most 2% of its completed surface lies in space the whole scan saw through, and the
    completed surface is whole: at most 0.6 small holes (boundary loops of up to 12 edges) per m^2,
    where meshing the hedged floor literally leaves 1.2, in a lattice that follows the voxel groups."""
    from complete.evaluation.completed import completed_faces, completed_surface_scores, hole_scores
    from complete.evaluation.metrics import distance_sums
    from complete.evaluation.scoring import surface_samples
    from complete.config import CompletionConfig
    from complete.pipeline import Pipeline, PipelineConfig
    from reconstruct.distance import surface_distance
    from reconstruct.readers import load_frames

    frames = load_frames(hololens_dir)
    half = [frames[i] for i in range(0, len(frames) // 2, 2)]
    whole = Pipeline(PipelineConfig(completion=None)).run(frames)
    fused = Pipeline(PipelineConfig(completion=None)).run(half)
    ours = Pipeline(PipelineConfig(completion=CompletionConfig(weights=str(PACKAGE_WEIGHTS)))).run(half)
    ref = whole.mesh
    lo, hi = ref.bounds
    bounds = np.stack([lo - 0.05, hi + 0.05])
    ref_points = surface_samples(ref.vertices, ref.faces, bounds, 1000.0, seed=1)

    def fscore(mesh) -> float:
        points = surface_samples(mesh.vertices, mesh.faces, bounds, 1000.0, seed=0)
        return distance_sums(surface_distance(ref.vertices, ref.faces, points),
                             surface_distance(mesh.vertices, mesh.faces, ref_points), 0.05).metrics()["fscore"]

    assert fscore(ours.mesh) > fscore(fused.mesh)
    completed = completed_faces(ours.mesh)
    assert len(completed)
    samples = surface_samples(ours.mesh.vertices, completed, bounds, 1000.0, seed=3)
    scores = completed_surface_scores(samples, ref.vertices, ref.faces, whole.grids.finest,
                                      whole.grids.aligned_from_world)
    assert scores["seen_free"] <= 0.02
    assert hole_scores(ours.mesh.vertices, completed)["small_holes_per_m2"] <= 0.6


@pytest.mark.xfail(strict=True, reason="issue 38: the shipped weights recover 58% of the demo's missed floor at 89% own accuracy "
                                       "(docs/results/recall.md); this test holds the bar once they recover 80%")
def test_the_demo_floor_in_view_that_the_fused_mesh_misses_is_completed():
    """The demo room (exact geometry) completed with the shipped weights and the default options:
    of its floor in view (nothing within 1 m above it) that the fused mesh misses, at least 80% lies
    within 5 cm of the completed mesh, and at least 90% of the completed surface within 5 cm of the room."""
    from complete.config import CompletionConfig
    from complete.evaluation.completed import completed_faces
    from complete.evaluation.scoring import surface_samples
    from complete.pipeline import Pipeline, PipelineConfig
    from reconstruct.distance import surface_distance
    from reconstruct.synthetic import demo_frames, demo_room, floor_in_view

    frames = demo_frames()
    fused = Pipeline(PipelineConfig(completion=None, grids=False)).run(frames).mesh
    ours = Pipeline(PipelineConfig(completion=CompletionConfig(weights=str(PACKAGE_WEIGHTS)))).run(frames).mesh
    room = demo_room()
    vertices, triangles, _, _ = room.arrays()
    in_view = floor_in_view(room)
    missed = in_view[surface_distance(fused.vertices, fused.faces, in_view) >= 0.05]
    assert 0.3 * len(in_view) < len(missed) < 0.7 * len(in_view)  # the scan leaves half the floor in view a hole
    recovered = surface_distance(ours.vertices, ours.faces, missed) < 0.05
    completed = completed_faces(ours)
    samples = surface_samples(ours.vertices, completed, np.stack([ours.bounds[0] - 1, ours.bounds[1] + 1]), 1000.0,
                              seed=3)
    own_accuracy = (surface_distance(vertices, triangles, samples) < 0.05).mean()
    assert recovered.mean() >= 0.8 and own_accuracy >= 0.9, (recovered.mean(), own_accuracy)
