"""The complete scan's targets: the surfaces visible from the rooms' free space, and what it knows.

One hand-built room with exact geometry: a 2 x 2 m room, walls 0.2 m thick, a 0.2 m floor slab
under it and a ceiling slab over it at 2.4 m, and a cabinet pressed against the wall at x = 0."""
import numpy as np
import pytest

from complete.synth.geometry import box
from complete.synth.scan import make_raycaster
from complete.synth.scene import _SceneBuilder
from complete.synth.shell import Room
from complete.synth.pairs import complete_scan_targets
from complete.synth.visibility import (VisibilityConfig, free_space_viewpoints, inside_solid, sphere_directions,
                                       visible_triangles)
from reconstruct.types import GridHierarchy, VoxelGrid
from semantics.labels import CLASS_ID

WALL, SLAB, HEIGHT = 0.2, 0.2, 2.4
#: The grid's voxels, metres: a 0.1 m grid puts voxel centres at odd multiples of 5 cm, so no
#: centre lies on a face.
VOXEL = 0.1
#: Distances to the nearest triangle are exact (Open3D's closest-point queries in float32).
TDF_ATOL = 1e-4


@pytest.fixture(scope="module")
def room():
    b = _SceneBuilder()
    t = WALL / 2
    b.add([box((-t, -SLAB, -t), (2 + t, 0, 2 + t))], CLASS_ID["floor"], (0.5, 0.5, 0.5))
    b.add([box((-t, HEIGHT, -t), (2 + t, HEIGHT + SLAB, 2 + t))], CLASS_ID["ceiling"], (0.9, 0.9, 0.9))
    b.add([box((-t, 0, -t), (t, HEIGHT, 2 + t)), box((2 - t, 0, -t), (2 + t, HEIGHT, 2 + t)),
           box((t, 0, -t), (2 - t, HEIGHT, t)), box((t, 0, 2 - t), (2 - t, HEIGHT, 2 + t))],
          CLASS_ID["wall"], (0.8, 0.8, 0.8))
    b.add([box((t, 0, 0.8), (t + 0.5, 1.0, 1.2))], CLASS_ID["furniture"], (0.4, 0.3, 0.2), footprint=(t, 0.8, t + 0.5, 1.2))
    scene = b.build(0, [Room((0.0, 0.0), (2.0, 2.0), "bedroom")], HEIGHT)
    raycaster = make_raycaster(scene, threads=1)
    viewpoints = free_space_viewpoints(scene, raycaster, VisibilityConfig(spacing=0.3))
    return scene, raycaster, viewpoints, visible_triangles(scene, raycaster, viewpoints)


def _faces(scene, normal, at, axis):
    """Triangles whose normal is ``normal`` and whose vertices all lie at coordinate ``at`` on ``axis``."""
    v = scene.vertices[scene.triangles]
    n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return np.flatnonzero(np.all(np.isclose(n, normal, atol=1e-6), axis=1) & np.all(np.isclose(v[:, :, axis], at), axis=1))


def test_directions_cover_the_sphere_evenly():
    d = sphere_directions(4096)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1, atol=1e-6)
    np.testing.assert_allclose(d.mean(axis=0), 0, atol=2e-3)  # no direction favoured
    assert (d[:, 1] > 0).mean() == pytest.approx(0.5, abs=1e-3)


def test_a_point_is_inside_a_solid_only_within_a_closed_primitive(room):
    scene, raycaster, viewpoints, _ = room
    points = np.array([[1.0, 1.2, 1.0],    # the room's middle
                       [0.3, 0.5, 1.0],    # inside the cabinet
                       [0.0, 1.2, 1.0],    # inside the wall at x = 0
                       [1.0, -0.1, 1.0],   # inside the floor slab
                       [1.0, -0.5, 1.0]],  # under the apartment
                      np.float32)
    assert inside_solid(raycaster, points).tolist() == [False, True, True, True, False]
    assert len(viewpoints) > 0 and not inside_solid(raycaster, viewpoints).any()
    assert scene.inside_room(viewpoints[:, [0, 2]]).all()


@pytest.mark.parametrize("what, normal, at, axis, seen", [
    ("the floor's top", (0, 1, 0), 0.0, 1, True),
    ("the floor slab's underside", (0, -1, 0), -SLAB, 1, False),
    ("the ceiling's underside", (0, -1, 0), HEIGHT, 1, True),
    ("the ceiling slab's top", (0, 1, 0), HEIGHT + SLAB, 1, False),
    ("the inner face of the wall at x = 2", (-1, 0, 0), 2 - WALL / 2, 0, True),
    ("the outer face of the wall at x = 2", (1, 0, 0), 2 + WALL / 2, 0, False),
    ("the cabinet's top", (0, 1, 0), 1.0, 1, True),
    ("the cabinet's front", (1, 0, 0), WALL / 2 + 0.5, 0, True),
    ("the cabinet's back, against the wall", (-1, 0, 0), WALL / 2, 0, False),
])
def test_visible_faces_are_those_a_scanner_in_the_room_can_see(room, what, normal, at, axis, seen):
    scene, _, _, visible = room
    faces = _faces(scene, np.array(normal, float), at, axis)
    if what == "the cabinet's back, against the wall":  # the wall's inner face is at the same x
        faces = faces[scene.labels[faces] == CLASS_ID["furniture"]]
    assert len(faces) > 0, what
    assert visible[faces].all() if seen else not visible[faces].any(), what


@pytest.fixture(scope="module")
def targets(room):
    scene, raycaster, _, visible = room
    levels = []
    for lv in range(2):
        vs = VOXEL * 2 ** lv
        origin = np.array([-0.45, -0.75, -0.45]) + (vs - VOXEL) / 2  # voxel centres at odd multiples of 5 cm
        shape = tuple(s // 2 ** lv for s in (30, 40, 30))  # a coarse voxel covers 2 x 2 x 2 fine ones
        levels.append(VoxelGrid(np.full(shape, -3, np.float32), np.zeros(shape, bool), vs, origin))
    grids = GridHierarchy(tuple(levels), np.eye(4))
    return grids, complete_scan_targets(scene, grids, raycaster, visible)


def _at(grid, point):
    return tuple(np.rint(grid.world_to_voxel(np.array([point]))[0]).astype(int))


def test_under_the_floor_the_target_measures_to_its_top_not_to_a_second_floor(targets):
    grids, (fine, _) = targets
    g = grids.levels[0]
    below = _at(g, (1.05, -0.15, 1.05))  # 15 cm below the floor's top, 5 cm above the slab's underside
    assert fine.tdf[below] == pytest.approx(1.5, abs=TDF_ATOL)  # 0.15 m to the visible top, in voxels
    assert fine.known[below]  # within the truncation of the visible surface
    assert fine.labels[below] == CLASS_ID["floor"]  # the nearest visible surface's class, within the truncation
    deep = _at(g, (1.05, -0.45, 1.05))  # under the apartment, farther than the truncation
    assert fine.tdf[deep] == 3 and not fine.known[deep]


def test_behind_an_outer_wall_the_target_is_unknown_not_a_back_face(targets):
    grids, (fine, _) = targets
    g = grids.levels[0]
    outside = _at(g, (2.45, 1.25, 1.05))  # 35 cm beyond the outer face of the wall at x = 2
    assert fine.tdf[outside] == 3 and not fine.known[outside]
    in_wall = _at(g, (2.05, 1.25, 1.05))  # inside that wall, 15 cm behind its inner face
    assert fine.tdf[in_wall] == pytest.approx(1.5, abs=TDF_ATOL) and fine.known[in_wall]


def test_the_rooms_free_space_is_known_and_empty(targets):
    grids, (fine, coarse) = targets
    middle = _at(grids.levels[0], (1.05, 1.25, 1.05))
    assert fine.known[middle] and fine.tdf[middle] == 3 and fine.labels[middle] == 0
    on_floor = _at(grids.levels[0], (1.45, 0.05, 1.45))
    assert fine.tdf[on_floor] == pytest.approx(0.5, abs=TDF_ATOL) and fine.labels[on_floor] == CLASS_ID["floor"]
    assert coarse.known[_at(grids.levels[1], (1.1, 1.3, 1.1))]


# -- a dataset of the complete scan's targets ----------------------------------------------------------
@pytest.fixture(scope="module")
def complete_scan_data(tmp_path_factory):
    """sc-datagen's generation with ``targets='complete-scan'``: a train split of 2 small rooms
    and a val split of 1."""
    from dataclasses import replace

    from complete.synth.datagen import generate
    from tests.complete.conftest import small_config

    root = tmp_path_factory.mktemp("complete-scan")
    config = replace(small_config(), targets="complete-scan")
    for split, n, seed in (("train", 2, 3), ("val", 1, 4)):
        generate(root / split, n, base_seed=seed, split=split, config=config)
    return root


def test_complete_scan_shards_hold_the_paper_target_beside_theirs(complete_scan_data):
    from complete.data.format import key

    with np.load(complete_scan_data / "train" / "scene-000000.npz") as shard:
        for lv in range(3):
            tdf, paper = shard[key(lv, "target_tdf")], shard[key(lv, "paper_tdf")]
            known = shard[key(lv, "target_known")]
            assert tdf.shape == paper.shape == known.shape and known.dtype == bool
            # the visible triangles are a subset of the mesh's: never nearer than the whole mesh
            assert np.all(tdf >= paper)
            assert known[tdf < 3].all()  # the visible surface's band is known
        fine_tdf, fine_paper, fine_known = (shard[key(0, n)] for n in ("target_tdf", "paper_tdf", "target_known"))
    surface = fine_paper < 1.5
    # slab undersides, outer wall faces: part of the complete mesh's surface no camera in the room sees
    assert 0.05 < np.mean(fine_tdf[surface] >= 1.5) < 0.6
    assert 0.2 < fine_known.mean() < 1.0


def test_a_loss_ignores_what_the_complete_scan_does_not_know(complete_scan_data):
    """Training crops carry the known mask, and the loss of a level does not change when the
    target changes where the mask is False (it does change without the mask)."""
    import torch

    from complete.data.datasets import CropDataset
    from complete.network.level import LevelNet, preset
    from complete.training.loss import level_loss
    from semantics.class_weights import class_weights

    ds = CropDataset(complete_scan_data / "train", 2)
    sample = ds[0]
    assert sample["target_known"].shape == sample["target_labels"].shape and not sample["target_known"].all()
    torch.manual_seed(0)
    net = LevelNet(preset("tiny", 2))
    batch = {k: v[None] for k, v in sample.items()}
    with torch.no_grad():
        out = net(batch["input"], None, None if not net.config.autoregressive else
                  torch.zeros((1, 13) + tuple(batch["input"].shape[2:])))
    weights = torch.from_numpy(class_weights())
    known = batch["target_known"]
    tdf, labels = batch["target_tdf"].clone(), batch["target_labels"].clone()
    base, _ = level_loss(net, out, tdf, labels, weights, 1.0, known)
    tdf[0, 0][~known[0]], labels[0][~known[0]] = 0.0, 5  # surface of furniture where nothing is known
    moved, _ = level_loss(net, out, tdf, labels, weights, 1.0, known)
    assert float(moved) == pytest.approx(float(base), rel=1e-6)
    assert float(level_loss(net, out, tdf, labels, weights, 1.0)[0]) != pytest.approx(float(base), rel=1e-3)
    everything = torch.ones_like(known)
    assert float(level_loss(net, out, tdf, labels, weights, 1.0, everything)[0]) == pytest.approx(
        float(level_loss(net, out, tdf, labels, weights, 1.0)[0]), rel=1e-5)


def test_a_level_trains_on_the_complete_scan_targets(complete_scan_data, tmp_path):
    from complete.training.config import TrainConfig
    from complete.training.loop import read_log, train

    cfg = TrainConfig(data=str(complete_scan_data), level=2, out=str(tmp_path / "run"), preset="tiny", steps=2,
                      batch=2, val_every=2, val_crops=1, checkpoint_every=2, crop=(16, 16, 16))
    final = train(cfg, progress=False)
    assert [int(r["step"]) for r in read_log(tmp_path / "run" / "level2" / "log.csv")] == [1, 2]
    assert np.isfinite(final["last"]["loss"])


def test_sc_eval_scores_complete_scan_data_against_either_target(complete_scan_data, tmp_path):
    """Predictions of the uncompleted input on a complete-scan split: sc-eval scores them against
    the split's own target and, with --target paper, against the paper's; the complete mesh that
    the mesh metrics regenerate still matches the shard (through its paper target)."""
    import json

    from complete.cli.evaluate import main as eval_main
    from complete.cli.predict import main as predict_main

    split, pred = complete_scan_data / "val", tmp_path / "pred"
    assert predict_main(["--split-dir", str(split), "--out-dir", str(pred), "--method", "input"]) == 0
    reports = {}
    for target in ("split", "paper"):
        prefix = tmp_path / f"eval-{target}"
        assert eval_main(["--pred", str(pred), "--split-dir", str(split), "--report", str(prefix),
                          "--target", target]) == 0
        reports[target] = json.loads(prefix.with_suffix(".json").read_text())
    assert reports["split"]["target"] == "split" and reports["paper"]["target"] == "paper"
    assert reports["split"]["data_targets"] == "complete-scan"
    ours, paper = reports["split"]["l1"]["prediction"], reports["paper"]["l1"]["prediction"]
    assert ours["entire"] != pytest.approx(paper["entire"], rel=1e-3)  # two different targets
    # the input misses the faces no camera sees: nearer to the complete scan's target than to the paper's
    assert ours["target_surface"] < paper["target_surface"]
    assert reports["split"]["mesh"]["fscore"] == pytest.approx(reports["paper"]["mesh"]["fscore"])
