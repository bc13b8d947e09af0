"""Virtual scanning: camera placement and the depth sensor model."""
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
