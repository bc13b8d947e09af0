"""Trajectory errors and rigid fits (reconstruct.trajectory_metrics) on trajectories with known errors."""
import math

import numpy as np
import pytest

from reconstruct.synthetic import look_at, orbit
from reconstruct.trajectory_metrics import align_rigid, rigid_transforms, rotation_angle_deg, trajectory_errors


def inward(n: int):
    """Cameras on a 1.2 m circle in the demo room, looking across it and down at the furniture."""
    return orbit((2.0, 1.8), 1.2, 1.6, n, -1.0, 0.4, turns=0.5)


def test_trajectory_errors_are_those_of_the_perturbation():
    truth = np.stack(inward(10))
    moved = np.array([look_at((0, 0, 0), (1, 0, 0)) @ p for p in truth])  # the same trajectory in another frame
    assert trajectory_errors(moved, truth)["ate_rmse_m"] < 1e-9
    offset = truth.copy()
    offset[::2, 0, 3] += 0.02  # every other camera 2 cm off along x
    errors = trajectory_errors(offset, truth)
    assert 0.009 < errors["ate_rmse_m"] < 0.011 and errors["rpe_rmse_m"] == pytest.approx(0.02, abs=1e-9)
    np.testing.assert_allclose(align_rigid(truth[:, :3, 3], truth[:, :3, 3]), np.eye(4), atol=1e-9)


def test_a_rigid_fit_recovers_a_motion():
    rng = np.random.default_rng(3)
    motion = look_at((0.1, -0.05, 0.2), (1.0, 0.3, 2.0))
    a = rng.uniform(-1.5, 1.5, (50, 3)) + [0, 0, 3]
    b = a @ motion[:3, :3].T + motion[:3, 3] + rng.normal(0, 0.004, a.shape)
    np.testing.assert_allclose(rigid_transforms(a[None], b[None])[0], motion, atol=0.01)
    mirrored = a * [-1, 1, 1]  # a reflection is not a rigid motion: the fit stays a rotation
    assert np.linalg.det(rigid_transforms(a[None], mirrored[None])[0, :3, :3]) == pytest.approx(1.0)


@pytest.mark.parametrize("degrees", [0.0, 30.0, 90.0, 180.0])
def test_the_rotation_angle_is_the_turn_about_the_axis(degrees):
    c, s = math.cos(math.radians(degrees)), math.sin(math.radians(degrees))
    rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    assert rotation_angle_deg(rotation) == pytest.approx(degrees, abs=1e-6)
