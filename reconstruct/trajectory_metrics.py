"""Trajectory errors (Sturm et al. 2012, the TUM RGB-D benchmark's ATE and RPE) and the rigid fits
they rest on.

Poses are (N, 4, 4) camera-to-world, metres; angles are in degrees.
"""
from __future__ import annotations

import math

import numpy as np


def rigid_transforms(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(T, 4, 4) least-squares rigid transforms taking the points ``a`` onto ``b`` ((T, N, 3) each;
    Kabsch, reflections excluded)."""
    ca, cb = a.mean(1, keepdims=True), b.mean(1, keepdims=True)
    u, _, vt = np.linalg.svd(np.swapaxes(a - ca, 1, 2) @ (b - cb))
    d = np.sign(np.linalg.det(np.swapaxes(vt, 1, 2) @ np.swapaxes(u, 1, 2)))
    fix = np.ones(u.shape[:1] + (3,))
    fix[:, 2] = d
    r = np.swapaxes(vt, 1, 2) @ (fix[:, :, None] * np.swapaxes(u, 1, 2))
    out = np.tile(np.eye(4), (len(a), 1, 1))
    out[:, :3, :3] = r
    out[:, :3, 3] = cb[:, 0] - np.einsum("tij,tj->ti", r, ca[:, 0])
    return out


def rotation_angle_deg(rotation: np.ndarray) -> float:
    """The angle of the (3, 3) ``rotation`` about its axis, degrees in [0, 180]."""
    return math.degrees(math.acos(float(np.clip((np.trace(rotation) - 1) / 2, -1.0, 1.0))))


def align_rigid(estimate: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """The (4, 4) rigid transform that best maps the (N, 3) ``estimate`` points onto ``reference``
    in the least-squares sense (Horn / Umeyama without scale)."""
    return rigid_transforms(np.asarray(estimate, np.float64)[None], np.asarray(reference, np.float64)[None])[0]


def trajectory_errors(estimate: np.ndarray, reference: np.ndarray, delta: int = 1) -> dict:
    """Absolute trajectory error (RMSE of the camera positions after the rigid alignment that
    minimises it, metres) and relative pose error over ``delta`` frames (RMSE of the translation,
    metres, and mean rotation, degrees) of (N, 4, 4) camera-to-world ``estimate`` against
    ``reference`` (the same frames)."""
    est, ref = np.asarray(estimate, np.float64), np.asarray(reference, np.float64)
    m = align_rigid(est[:, :3, 3], ref[:, :3, 3])
    residual = (est[:, :3, 3] @ m[:3, :3].T + m[:3, 3]) - ref[:, :3, 3]
    ate = np.linalg.norm(residual, axis=1)
    trans, rot = [], []
    for i in range(len(est) - delta):
        e = np.linalg.inv(est[i]) @ est[i + delta]
        r = np.linalg.inv(ref[i]) @ ref[i + delta]
        err = np.linalg.inv(r) @ e
        trans.append(np.linalg.norm(err[:3, 3]))
        rot.append(rotation_angle_deg(err[:3, :3]))
    return {"ate_rmse_m": float(np.sqrt(np.mean(ate ** 2))), "ate_max_m": float(ate.max()),
            "rpe_rmse_m": float(np.sqrt(np.mean(np.square(trans)))) if trans else 0.0,
            "rpe_mean_deg": float(np.mean(rot)) if rot else 0.0, "frames": int(len(est))}
