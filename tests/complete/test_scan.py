"""Virtual scanning: camera placement and the depth sensor model."""
from dataclasses import replace

import numpy as np
import pytest

from complete.synth.scan import ScanConfig, SensorConfig, apply_sensor, camera_pose, scan_scene
from complete.synth.scene import PRESETS, generate_scene


def test_camera_pose_conventions():
    pose = camera_pose((1.0, 1.5, 2.0), yaw=0.0, pitch=np.radians(-30))
    forward, down = pose[:3, 2], pose[:3, 1]
    np.testing.assert_allclose(forward, [0, -0.5, np.sqrt(3) / 2], atol=1e-12)
    assert down[1] < 0  # image y points down in the world
    np.testing.assert_allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-12)
    assert np.linalg.det(pose[:3, :3]) == pytest.approx(1.0)


@pytest.fixture(scope="module")
def two_room_scan():
    scene = generate_scene(4, PRESETS["two-room"])
    return scene, scan_scene(scene, ScanConfig(sensor=SensorConfig(width=160, height=120)))


def test_one_camera_per_region_inside_rooms(two_room_scan):
    scene, scan = two_room_scan
    config = scan.config
    positions = scan.poses[:, :3, 3]
    views = np.unique(positions.round(6), axis=0)
    cells = np.floor((views[:, [0, 2]] - scene.bounds[0][[0, 2]]) / config.region_size).astype(int)
    assert len(np.unique(cells, axis=0)) == len(views), "two cameras in one region"
    assert len(scan) == len(views) * config.frames_per_view
    assert scene.inside_room(views[:, [0, 2]]).all()
    assert not scene.on_furniture(views[:, [0, 2]]).any()
    lo, hi = config.height_range
    assert np.all((views[:, 1] >= lo) & (views[:, 1] <= hi))


def test_camera_angles_follow_the_handheld_distribution(two_room_scan):
    _, scan = two_room_scan
    forward = scan.poses[:, :3, 2]
    pitch = np.degrees(np.arcsin(forward[:, 1]))
    lo, hi = scan.config.pitch_range_deg
    assert np.all((pitch >= lo - 1e-6) & (pitch <= hi + 1e-6))
    right = scan.poses[:, :3, 0]
    roll = np.degrees(np.arcsin(right[:, 1]))
    assert np.abs(roll).max() < 5 * scan.config.roll_sd_deg


def test_frames_are_a_pure_function_of_the_seed(two_room_scan):
    scene, scan = two_room_scan
    again = scan_scene(scene, scan.config)
    np.testing.assert_array_equal(scan.poses, again.poses)
    a, b = scan[2], again[2]
    np.testing.assert_array_equal(a.depth, b.depth)
    np.testing.assert_array_equal(a.color, b.color)


NOISE_IMAGE = (100, 200)
#: The sample sd of n normal values has a relative standard error of 1 / sqrt(2 n): 0.5% for
#: the 20,000 pixels of NOISE_IMAGE (less the 0.2% dropped); three of those.
NOISE_RTOL = 3 / np.sqrt(2 * np.prod(NOISE_IMAGE))
DEPTH_STEP_M = 1e-3  # the sensor reports whole millimetres


@pytest.mark.parametrize("z", [1.0, 3.0])
def test_depth_noise_grows_with_depth(z):
    sensor = SensorConfig(disparity_step=0)
    depth = np.full(NOISE_IMAGE, z, np.float32)
    measured = apply_sensor(depth, np.ones_like(depth), sensor, np.random.default_rng(0))
    valid = measured > 0
    model_sd = sensor.noise_base + sensor.noise_quadratic * (z - 0.4) ** 2
    # Rounding to millimetres adds the variance of a uniform step (Sheppard's correction): +1.2% at 1 m.
    expected = np.sqrt(model_sd ** 2 + DEPTH_STEP_M ** 2 / 12)
    assert measured[valid].std() == pytest.approx(expected, rel=NOISE_RTOL)
    # Unbiased: the noise is zero-mean and z is a whole millimetre, so rounding adds no bias either.
    assert abs(measured[valid].mean() - z) < 3 * expected / np.sqrt(valid.sum())


def test_disparity_quantisation_coarsens_with_depth():
    sensor = SensorConfig(noise_base=0, noise_quadratic=0)
    depth = np.linspace(1.0, 4.0, 4000, dtype=np.float32)[None]
    measured = apply_sensor(depth, np.ones_like(depth), sensor, np.random.default_rng(0))
    near, far = np.unique(measured[(depth > 1) & (depth < 1.2)]), np.unique(measured[depth > 3.8])
    step = lambda values: np.diff(values[values > 0]).mean()  # noqa: E731
    assert step(far) > 5 * step(near)


def test_grazing_angles_range_and_invalid_pixels_drop_out():
    sensor = SensorConfig()
    depth = np.array([[2.0, 2.0, 2.0, 5.0, 0.0, 0.2]], np.float32)
    cos = np.cos(np.radians([[0.0, 89.0, 60.0, 0.0, 0.0, 0.0]])).astype(np.float32)
    out = apply_sensor(np.repeat(depth, 2000, 0), np.repeat(cos, 2000, 0), sensor, np.random.default_rng(1))
    kept = (out > 0).mean(axis=0)
    assert kept[0] > 0.99 and kept[2] > 0.99  # frontal and 60 degrees: kept
    assert kept[1] == 0  # 89 degrees: past grazing_end_deg
    assert kept[3] == 0 and kept[4] == 0 and kept[5] == 0  # beyond range, no return, too close


# -- the handheld scan: a walk, tracking drift, and a sensor that fails where real ones do -------------
#: A share estimated from N Bernoulli samples is within 4 standard errors of its probability.
def _share_tolerance(p: float, n: int) -> float:
    return 4 * np.sqrt(p * (1 - p) / n)


def _step_image(near: float = 1.0, far: float = 3.0, shape=(200, 100)) -> np.ndarray:
    """Depth of a near plane (left half) in front of a far one (right half), metres."""
    depth = np.full(shape, far, np.float32)
    depth[:, : shape[1] // 2] = near
    return depth


def test_the_default_sensor_ignores_what_only_the_handheld_one_uses():
    depth, cos = _step_image(), np.ones((200, 100), np.float32)
    plain = apply_sensor(depth, cos, SensorConfig(), np.random.default_rng(3))
    told = apply_sensor(depth, cos, SensorConfig(), np.random.default_rng(3), luminance=np.zeros_like(depth),
                        transparent=np.ones(depth.shape, bool))
    np.testing.assert_array_equal(plain, told)


def test_depth_edges_are_the_near_side_of_a_jump():
    from complete.synth.scan import depth_edges

    edge, behind = depth_edges(_step_image().astype(np.float64), 0.03)
    assert edge[:, 49].all() and not edge[:, :49].any() and not edge[:, 50:].any()
    np.testing.assert_allclose(behind[:, 49], 3.0)


def test_edge_pixels_drop_out_or_fly_between_the_surfaces():
    depth, cos = _step_image(), np.ones((200, 100), np.float32)
    exact = SensorConfig(noise_base=0, noise_quadratic=0, disparity_step=0, dropout=0, edge_jump=0.03)
    dropped = apply_sensor(depth, cos, replace(exact, edge_dropout=1.0), np.random.default_rng(0))
    assert (dropped[:, 49] == 0).all() and (dropped[:, :49] == 1).all() and (dropped[:, 50:] == 3).all()
    flown = apply_sensor(depth, cos, replace(exact, flying_pixels=1.0), np.random.default_rng(0))
    edge = flown[:, 49]
    assert ((edge > 1) & (edge < 3)).mean() > 0.95  # between the near surface and the one behind
    assert (flown[:, :49] == 1).all() and (flown[:, 50:] == 3).all()


@pytest.mark.parametrize("what", ["dark", "transparent"])
def test_dark_and_transparent_surfaces_return_less_often(what):
    n = 20_000
    depth, cos = np.full((1, n), 2.0, np.float32), np.ones((1, n), np.float32)
    sensor = SensorConfig(dropout=0, dark_luminance=0.2, dark_dropout=0.6, transparent_dropout=0.8)
    if what == "dark":
        kwargs, expected = {"luminance": np.full((1, n), 0.05, np.float32)}, 0.6 * (1 - 0.05 / 0.2)
    else:
        kwargs, expected = {"transparent": np.ones((1, n), bool)}, 0.8
    lost = float((apply_sensor(depth, cos, sensor, np.random.default_rng(5), **kwargs) == 0).mean())
    assert lost == pytest.approx(expected, abs=_share_tolerance(expected, n))
    bright = apply_sensor(depth, cos, sensor, np.random.default_rng(5), luminance=np.ones((1, n), np.float32))
    assert (bright > 0).all()


def test_tracking_drift_moves_the_fused_poses_not_the_rendered_views(two_room_scan):
    from complete.synth.scan import VirtualScan

    scene, scan = two_room_scan
    config = replace(scan.config, pose_noise_m=0.01, pose_noise_deg=0.1)
    drifting = VirtualScan(scene, scan.pose_list, config, scan.seed, raycaster=scan.raycaster)
    again = VirtualScan(scene, scan.pose_list, config, scan.seed, raycaster=scan.raycaster)
    offsets = np.array([np.linalg.norm(a[:3, 3] - b[:3, 3]) for a, b in zip(drifting.tracked, scan.pose_list)])
    assert offsets[0] > 0 and offsets[-1] > offsets[0]  # a random walk: it grows along the scan
    np.testing.assert_array_equal(np.stack(drifting.tracked), np.stack(again.tracked))
    for pose in drifting.tracked:
        np.testing.assert_allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-9)
    frame = drifting[3]
    np.testing.assert_array_equal(frame.pose, drifting.tracked[3])
    np.testing.assert_array_equal(frame.depth, scan[3].depth)  # rendered from the true pose
    assert all(np.array_equal(a, b) for a, b in zip(scan.tracked, scan.pose_list))  # no drift by default


@pytest.fixture(scope="module")
def walk(two_room_scan):
    from complete.synth.scan import SCANS

    scene, _ = two_room_scan
    config = replace(SCANS["handheld"], sensor=SensorConfig(width=160, height=120))
    return scene, config, scan_scene(scene, config)


def test_a_walk_goes_along_the_walls_at_eye_height(walk):
    scene, config, scan = walk
    w = config.walk
    positions = scan.poses[:, :3, 3]
    assert 10 <= len(positions) <= w.max_frames
    assert scene.inside_room(positions[:, [0, 2]]).all()
    assert (positions[:, 1] >= w.height_range[0] - 0.021).all() and (positions[:, 1] <= w.height_range[1] + 0.021).all()
    assert np.ptp(positions[:, 1]) <= 0.041  # one height per walk, and a 2 cm gait bob
    steps = np.linalg.norm(np.diff(positions[:, [0, 2]], axis=0), axis=1)
    assert np.median(steps) == pytest.approx(w.step, rel=0.2)  # a frame every step along the loop
    assert (scan.raycaster.nearest_surface(positions.astype(np.float32))[0] >= config.clearance).all()
    again = scan_scene(scene, config)
    np.testing.assert_array_equal(scan.poses, again.poses)


def test_an_unknown_trajectory_is_refused():
    from reconstruct.runtime.errors import InputError

    with pytest.raises(InputError, match="unknown trajectory 'orbit'"):
        ScanConfig(trajectory="orbit")


def test_the_projector_shadow_falls_beside_a_near_object_on_the_far_side():
    from complete.synth.scan import projector_shadow

    near_left = _step_image()  # the near plane left, the far one right: the projector is to the left
    shadow = projector_shadow(near_left.astype(np.float64), 580.0 * 0.075)
    width = 580.0 * 0.075 * (1 / 1.0 - 1 / 3.0)  # the disparity difference, pixels
    cols = np.flatnonzero(shadow[0])
    assert cols[0] == 50 and len(cols) == pytest.approx(width, abs=1.5) and (shadow == shadow[0]).all()
    assert not projector_shadow(near_left[:, ::-1].astype(np.float64), 580.0 * 0.075).any()  # far side left: lit


def test_absorbing_objects_lose_their_returns_and_walls_do_not(two_room_scan):
    from complete.synth.scan import VirtualScan
    from semantics.labels import STRUCTURAL

    scene, scan = two_room_scan
    config = replace(scan.config, sensor=replace(scan.config.sensor, absorbing_share=1.0, absorbing_dropout=1.0))
    dark = VirtualScan(scene, scan.pose_list, config, scan.seed, raycaster=scan.raycaster)
    buffers = scan.raycaster.cast(dark.intrinsics, scan.pose_list[0])
    objects = (buffers.triangle >= 0) & ~np.isin(scene.labels[np.maximum(buffers.triangle, 0)], list(STRUCTURAL))
    depth = dark[0].depth
    assert objects.any() and (depth[objects] == 0).all()
    assert (depth[~objects & (scan[0].depth > 0)] > 0).mean() > 0.95  # walls, floor, ceiling still return
