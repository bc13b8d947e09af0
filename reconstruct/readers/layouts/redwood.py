"""Open3D / Redwood: ``color/``, ``image/`` or ``rgb/``, ``depth/``, a trajectory ``.log``, a
PinholeCameraIntrinsic ``.json`` or a ``K.txt``; depth in mm.

Without a ``.log`` it also reads a plain folder of colour and depth images whose poses are to be
estimated. It ranks last: its detector (``depth/`` beside a colour folder) also accepts a ScanNet
export.
"""
from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np

from reconstruct.readers.frames import FrameRecord
from reconstruct.readers.image_header import image_size
from reconstruct.readers.registry import Layout, Listing, register
from reconstruct.readers.sequence_files import (KINECT_DEFAULT, check_pose_count, intrinsics_from_tuple, list_images,
                                                require)
from reconstruct.readers.text_files import first_line, load_intrinsics, read_text
from reconstruct.runtime.errors import InputError, SettingError
from reconstruct.types import Intrinsics, check_pose

log = logging.getLogger("reconstruct.readers")  # one logger for every reader module


def read_trajectory_log(path: Path) -> list[np.ndarray]:
    """Camera-to-world poses from an Open3D / Redwood ``.log`` (a header line, then 4 rows, per frame)."""
    lines = [line.split() for line in read_text(path, "trajectory").splitlines() if line.strip()]
    if len(lines) % 5:
        raise InputError(f"{path}: a trajectory .log holds 5 lines per frame (a header and a 4x4 matrix), "
                         f"got {len(lines)} lines")
    poses = []
    for i in range(0, len(lines), 5):
        rows = lines[i + 1: i + 5]
        try:
            matrix = np.array([[float(v) for v in row] for row in rows])
        except ValueError:  # also rows of different lengths
            raise InputError(f"{path}:{i + 2}: expected 4 rows of 4 numbers") from None
        if matrix.shape != (4, 4):
            raise InputError(f"{path}:{i + 2}: expected 4 rows of 4 numbers, got shape {matrix.shape}")
        poses.append(check_pose(matrix, f"{path} frame {i // 5}"))
    return poses


def read_pinhole_json(path: Path, width: int, height: int) -> Intrinsics | None:
    """The intrinsics of an Open3D PinholeCameraIntrinsic ``.json`` (``intrinsic_matrix``: 9 numbers,
    column-major; ``width``, ``height``, else the depth images'); None for JSON of another kind."""
    try:
        data = json.loads(read_text(path, "JSON"))
    except (json.JSONDecodeError, RecursionError) as err:
        raise InputError(f"{path}: is not valid JSON ({first_line(err)})") from None
    if not isinstance(data, dict) or "intrinsic_matrix" not in data:
        return None
    try:
        values = np.asarray(data["intrinsic_matrix"], dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        values = np.zeros(0)
    if values.size != 9 or values.ndim != 1:
        raise InputError(f"{path}: intrinsic_matrix must be a list of 9 numbers (3x3, column-major), "
                         f"got {str(data['intrinsic_matrix'])[:80]}")
    return Intrinsics.from_matrix(values.reshape(3, 3).T, data.get("width", width), data.get("height", height),
                                  source=str(path))


def _color_dir(root: Path) -> Path | None:
    return next((root / d for d in ("color", "image", "rgb") if (root / d).is_dir()), None)


def detect(root: Path) -> bool:
    return (root / "depth").is_dir() and _color_dir(root) is not None


def load(root: Path, need_poses: bool = True) -> Listing:
    logs = sorted(root.glob("*.log"))
    depths = require(list_images(root / "depth"), root / "depth", "depth images")
    colors = list_images(_color_dir(root))
    if len(colors) != len(depths):
        raise InputError(f"{root}: {len(colors)} color and {len(depths)} depth images; expected as many of each")
    if logs:
        log_path = next((p for p in logs if "traj" in p.name.lower()), logs[0])
        poses = read_trajectory_log(log_path)
        check_pose_count(poses, len(depths), log_path)
    elif need_poses:
        raise SettingError(f"{root}: has no trajectory .log, so the frames have no camera poses; pass {{}} "
                           f"estimate to estimate them from the frames", "poses")
    else:
        poses = [None] * len(depths)
    width, height = image_size(depths[0])
    intrinsics = None
    for json_path in sorted(root.glob("*.json")):
        intrinsics = read_pinhole_json(json_path, width, height)
        if intrinsics is not None:
            break
    k_path = next((root / n for n in ("K.txt", "intrinsics.txt") if (root / n).is_file()), None)
    if intrinsics is None and k_path is not None:
        intrinsics = load_intrinsics(k_path, width, height)
    if intrinsics is None:
        log.warning("%s: no PinholeCameraIntrinsic .json; using the PrimeSense default %s", root, KINECT_DEFAULT)
        intrinsics = intrinsics_from_tuple(KINECT_DEFAULT, width, height, f"{root}: the PrimeSense default")
    records = [FrameRecord(c, d, p) for c, d, p in zip(colors, depths, poses)]
    return Listing(records, intrinsics, {"depth_scale": 1000.0})


LAYOUT = register(Layout("redwood", "color/|image/|rgb/ depth/ [*.log] [*.json|K.txt]", detect, load, rank=50))
