"""What the layouts share about a sequence folder's files: image lists, colour paired with depth,
pose files and their counts, and default intrinsics."""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from reconstruct.readers.text_files import load_matrix
from reconstruct.runtime.errors import InputError, SettingError
from reconstruct.types import Intrinsics, check_pose

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
#: The PrimeSense / Kinect default that TUM, Redwood and Open3D fall back to.
KINECT_DEFAULT = (525.0, 525.0, 319.5, 239.5)
#: What a missing pose file says, after naming it.
NO_POSES = ("pose file is missing, so the frames have no camera poses; pass {} estimate to estimate them "
            "from the frames")


def natural_key(path: Path):
    """Sort key that orders ``frame-2`` before ``frame-10``."""
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", path.name)]


def list_images(folder: Path) -> list[Path]:
    """The folder's PNG and JPEG files, in natural order."""
    return sorted((p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES), key=natural_key)


def pair_by_stem(colors: list[Path], depths: list[Path], root: Path) -> list[tuple[Path, Path]]:
    """(colour, depth) per depth image, paired by file name without suffix."""
    by_stem = {p.stem: p for p in colors}
    missing = [d.name for d in depths if d.stem not in by_stem]
    if missing or len(colors) != len(depths):
        raise InputError(f"{root}: {len(colors)} color and {len(depths)} depth images do not pair up by "
                         f"file name" + (f" (no color for {missing[:3]})" if missing else ""))
    return [(by_stem[d.stem], d) for d in depths]


def require(files: list[Path], folder: Path, what: str) -> list[Path]:
    """``files``, unless there are none."""
    if not files:
        raise InputError(f"{folder}: holds no {what} (expected {', '.join(IMAGE_SUFFIXES)} files)")
    return files


def no_poses(path: Path) -> SettingError:
    """The error for a missing pose file ``path``."""
    return SettingError(f"{path}: {NO_POSES}", "poses")


def read_pose_file(path: Path, need_poses: bool) -> np.ndarray | None:
    """A 4x4 camera-to-world from its own file; None for a missing one unless poses are needed."""
    if not path.is_file() and not need_poses:
        return None
    if not path.is_file():
        raise no_poses(path)
    return check_pose(load_matrix(path, (4, 4), "pose"), str(path))


def check_pose_count(poses, n_frames: int, source: Path):
    """``source`` holds one pose per frame."""
    if len(poses) != n_frames:
        raise InputError(f"{source}: has {len(poses)} poses but there are {n_frames} frames; "
                         f"expected one pose per frame")


def intrinsics_from_tuple(values, width, height, source: str) -> Intrinsics:
    """Intrinsics from ``(fx, fy, cx, cy)`` (a layout's default); ``source`` names them in errors."""
    fx, fy, cx, cy = values
    try:
        return Intrinsics(fx, fy, cx, cy, width, height)
    except InputError as err:
        raise InputError(f"{source}: {err}") from None
