"""Gravity alignment on a scan whose world frame is tilted by a known rotation."""
import numpy as np
import pytest

from complete.pipeline import Pipeline, PipelineConfig
from reconstruct.synthetic import RenderedSequence, demo_intrinsics, demo_poses, demo_room
from tests.reconstruct.test_types import _rotation

UP_TOLERANCE_DEG = 2.0  # the bound
FLOOR_TOLERANCE_M = 0.05  # two finest voxels


def _angle(a, b):
    return np.degrees(np.arccos(np.clip(np.dot(a, b) / np.linalg.norm(a) / np.linalg.norm(b), -1, 1)))


@pytest.mark.parametrize("axis, degrees", [((1, 0, 0), 25.0), ((0.3, 0.2, 1.0), 60.0), ((0, 0, 1), 90.0)])
def test_recovers_a_known_rotation(axis, degrees):
    tilt = np.eye(4)
    tilt[:3, :3] = _rotation(axis, degrees)
    tilt[:3, 3] = (0.7, -1.2, 2.0)
    scene = demo_room().transformed(tilt)
    poses = [tilt @ p for p in demo_poses(24)]
    frames = RenderedSequence(scene, demo_intrinsics(160, 120), poses)
    alignment = Pipeline(PipelineConfig(progress=False)).survey(frames).alignment
    true_up = tilt[:3, :3] @ [0.0, 1.0, 0.0]
    assert _angle(alignment.up, true_up) < UP_TOLERANCE_DEG
    # The floor (y = 0 before the tilt) is at height 0 in the aligned frame.
    floor_point = tilt @ [2.0, 0.0, 1.8, 1.0]
    assert (alignment.aligned_from_world @ floor_point)[1] == pytest.approx(0.0, abs=FLOOR_TOLERANCE_M)
    # Walls face the aligned x and z axes: the room's x axis maps onto one of them.
    room_x = alignment.aligned_from_world[:3, :3] @ tilt[:3, :3] @ [1.0, 0.0, 0.0]
    assert min(_angle(room_x, a) for a in np.concatenate([np.eye(3), -np.eye(3)])) < UP_TOLERANCE_DEG


def test_given_gravity_is_used_as_is():
    frames = RenderedSequence(demo_room(), demo_intrinsics(160, 120), demo_poses(12))
    g = np.array([0.05, -1.0, 0.0])
    alignment = Pipeline(PipelineConfig(gravity=tuple(g), progress=False)).survey(frames).alignment
    assert alignment.method == "given"
    assert _angle(alignment.up, -g) < 1e-6


def test_the_floor_plane_fit_finds_a_tilted_plane_among_outliers_whatever_the_order():
    from reconstruct.gravity import ransac_plane

    rng = np.random.default_rng(3)
    normal = np.array([0.05, 1.0, -0.03]) / np.linalg.norm([0.05, 1.0, -0.03])
    on_plane = rng.uniform(-2, 2, (600, 3))
    on_plane -= np.outer(on_plane @ normal - 0.4, normal)  # the plane n . x = 0.4
    on_plane += rng.normal(0, 0.005, on_plane.shape)
    clutter = rng.uniform(-2, 2, (400, 3))  # 40% outliers
    points = np.concatenate([on_plane, clutter])
    found, inliers = ransac_plane(points, 0.03, 200)
    found = found if found @ normal > 0 else -found  # the sign is the caller's to choose (up)
    assert _angle(found, normal) < 0.5
    assert np.median(inliers @ found) == pytest.approx(0.4, abs=0.005)
    assert len(inliers) >= 600
    # The same set in another order gives the same plane, bit for bit.
    shuffled, shuffled_inliers = ransac_plane(points[rng.permutation(len(points))], 0.03, 200)
    assert np.array_equal(np.abs(found), np.abs(shuffled)) and np.array_equal(inliers, shuffled_inliers)


def test_the_real_scan_gets_the_same_frame_every_time(hololens_dir):
    from reconstruct.readers import load_frames

    frames = load_frames(hololens_dir)
    half = [frames[i] for i in range(0, len(frames) // 2, 2)]  # real_scan.py's input
    pipeline = Pipeline(PipelineConfig(completion=None, progress=False))
    first = pipeline.survey(half).alignment.world_from_aligned
    for _ in range(4):  # Open3D's seeded RANSAC gave another frame about one run in four
        assert np.array_equal(pipeline.survey(half).alignment.world_from_aligned, first)
