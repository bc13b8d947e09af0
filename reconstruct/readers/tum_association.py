"""TUM RGB-D's index files and their association: each depth image paired with the nearest
colour image and a pose interpolated from the motion capture."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from reconstruct.readers.text_files import read_text
from reconstruct.runtime.errors import InputError

#: TUM's association tolerance (the benchmark's ``associate.py`` default), seconds.
TUM_MAX_GAP_S = 0.02


def read_tum_list(path: Path) -> list[tuple[float, list[str]]]:
    """``(timestamp, values)`` per line of a TUM index file (``rgb.txt``, ``depth.txt``,
    ``groundtruth.txt``); comments and one uncommented header line are skipped."""
    rows = []
    for number, line in enumerate(read_text(path, "TUM index").splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.split()
        try:
            t = float(parts[0])
        except ValueError:
            if not rows:  # an uncommented header line, as some copies of the index files have
                continue
            raise InputError(f"{path}:{number}: expected 'timestamp ...', got {line[:80]!r}") from None
        if not np.isfinite(t):
            raise InputError(f"{path}:{number}: timestamp must be a finite number of seconds, got {parts[0]!r}")
        rows.append((t, parts[1:]))
    return rows


def _quat_to_matrix(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def tum_pose(values, source: str = "pose") -> np.ndarray:
    """4x4 camera-to-world from TUM's ``tx ty tz qx qy qz qw``."""
    try:
        v = np.asarray([float(value) for value in values], dtype=np.float64)
    except (TypeError, ValueError):
        v = np.zeros(0)
    if v.shape != (7,) or not np.all(np.isfinite(v)):
        raise InputError(f"{source}: expected 'tx ty tz qx qy qz qw' (7 finite numbers), got "
                         f"{' '.join(map(str, values))[:120]!r}")
    if np.linalg.norm(v[3:]) < 1e-9:
        raise InputError(f"{source}: quaternion has zero length")
    pose = np.eye(4)
    pose[:3, :3] = _quat_to_matrix(v[3:])
    pose[:3, 3] = v[:3]
    return pose


def _interpolate_pose(times: np.ndarray, poses: np.ndarray, quats: np.ndarray, t: float,
                      max_gap: float) -> np.ndarray | None:
    """Pose at ``t`` by linear / spherical interpolation of the two bracketing samples."""
    i = int(np.searchsorted(times, t))
    if i < len(times) and abs(times[i] - t) < 1e-9:
        return poses[i]
    if i == 0 or i == len(times) or times[i] - times[i - 1] > 2 * max_gap:
        return None
    a = (t - times[i - 1]) / (times[i] - times[i - 1])
    q0, q1 = quats[i - 1], quats[i]
    if np.dot(q0, q1) < 0:
        q1 = -q1
    q = (1 - a) * q0 + a * q1  # nlerp: between mocap samples this close it agrees with slerp
    pose = np.eye(4)
    pose[:3, :3] = _quat_to_matrix(q)
    pose[:3, 3] = (1 - a) * poses[i - 1][:3, 3] + a * poses[i][:3, 3]
    return pose


def _nearest(times: np.ndarray, t: float) -> int:
    i = int(np.searchsorted(times, t))
    if i == len(times) or (i > 0 and t - times[i - 1] < times[i] - t):
        i -= 1
    return i


def associate_tum(rgb, depth, groundtruth, max_gap: float = TUM_MAX_GAP_S, root: Path = Path(".")):
    """Pair each depth image with the nearest colour image and an interpolated pose.

    Returns ``[(timestamp, rgb_file, depth_file, pose)]``; frames with no colour image or
    mocap pose within ``max_gap`` seconds are dropped (the mocap often starts late or ends early).
    ``groundtruth`` None (a sequence without ``groundtruth.txt``): every pose is None.
    """
    rgb = sorted(rgb, key=lambda row: row[0])  # the nearest-neighbour search needs them in order
    rgb_times = np.array([t for t, _ in rgb])
    if groundtruth is not None:
        gt_times = np.array([t for t, _ in groundtruth])
        if len(gt_times) == 0:
            raise InputError(f"{root / 'groundtruth.txt'}: holds no poses")
        gt_poses, gt_quats = [], []
        for t, values in groundtruth:
            pose = tum_pose(values[:7], source=f"{root / 'groundtruth.txt'} at {t}")
            gt_poses.append(pose)
            q = np.array([float(v) for v in values[3:7]])
            gt_quats.append(q / np.linalg.norm(q))
        gt_poses, gt_quats = np.array(gt_poses), np.array(gt_quats)
        order = np.argsort(gt_times)
        gt_times, gt_poses, gt_quats = gt_times[order], gt_poses[order], gt_quats[order]
    frames = []
    for t, (depth_file, *_) in depth:
        if len(rgb_times) == 0:
            break
        j = _nearest(rgb_times, t)
        if abs(rgb_times[j] - t) > max_gap:
            continue
        pose = None
        if groundtruth is not None:
            pose = _interpolate_pose(gt_times, gt_poses, gt_quats, t, max_gap)
            if pose is None:
                continue
        frames.append((t, rgb[j][1][0], depth_file, pose))
    return frames


def explain_unpaired(root: Path, rgb, depth, gt, max_gap: float) -> str:
    """Why no depth image of a TUM sequence found a colour image and a pose within ``max_gap``."""
    if not depth:
        return f"{root / 'depth.txt'}: lists no depth images"
    if not rgb:
        return f"{root / 'rgb.txt'}: lists no colour images"
    depth_times = np.array([t for t, _ in depth])
    rgb_times = np.sort([t for t, _ in rgb])
    nearest = np.abs(rgb_times[[_nearest(rgb_times, t) for t in depth_times]] - depth_times).min()
    span = lambda times: f"{min(times):.3f}-{max(times):.3f} s"
    if nearest > max_gap:
        return (f"{root}: no depth image has a colour image within {max_gap:g} s (the closest pair is "
                f"{nearest:.3g} s apart; depth.txt spans {span(depth_times)}, rgb.txt {span(rgb_times)}): "
                f"the two lists are from different recordings or clocks")
    gt_times = [t for t, _ in gt]
    return (f"{root}: no depth image paired with a colour image has a groundtruth pose within {max_gap:g} s "
            f"(depth.txt spans {span(depth_times)}, groundtruth.txt {span(gt_times)})")
