"""TUM RGB-D: ``rgb.txt``, ``depth.txt``, ``groundtruth.txt``; depth / 5000 = metres."""
from __future__ import annotations

import logging
from pathlib import Path

from reconstruct.readers.frames import FrameRecord
from reconstruct.readers.image_header import image_size
from reconstruct.readers.registry import Layout, Listing, register
from reconstruct.readers.sequence_files import KINECT_DEFAULT, intrinsics_from_tuple, no_poses
from reconstruct.readers.text_files import load_intrinsics
from reconstruct.readers.tum_association import TUM_MAX_GAP_S, associate_tum, explain_unpaired, read_tum_list
from reconstruct.runtime.errors import InputError
from reconstruct.types import Intrinsics, check_pose

log = logging.getLogger("reconstruct.readers")  # one logger for every reader module

#: Calibrated TUM cameras, picked by the sequence name (TUM RGB-D "File Formats" page).
TUM_CAMERAS = {
    "freiburg1": (517.3, 516.5, 318.6, 255.3),
    "freiburg2": (520.9, 521.0, 325.1, 249.7),
    "freiburg3": (535.4, 539.2, 320.1, 247.6),
}


def detect(root: Path) -> bool:
    return (root / "rgb.txt").is_file() and (root / "depth.txt").is_file()


def _tum_intrinsics(root: Path, width: int, height: int) -> Intrinsics:
    for name in ("K.txt", "intrinsics.txt", "kinect_params.txt"):
        if (root / name).is_file():
            log.info("TUM intrinsics from %s", root / name)
            return load_intrinsics(root / name, width, height)
    for key, values in TUM_CAMERAS.items():
        if key in str(root.resolve()):
            log.info("TUM intrinsics: calibrated %s camera", key)
            return intrinsics_from_tuple(values, width, height, f"{root}: the calibrated {key} intrinsics")
    log.warning("%s: no K.txt and no freiburg1/2/3 in the name; using the Kinect default %s",
                root, KINECT_DEFAULT)
    return intrinsics_from_tuple(KINECT_DEFAULT, width, height, f"{root}: the Kinect default intrinsics")


def load(root: Path, need_poses: bool = True, max_gap: float = TUM_MAX_GAP_S) -> Listing:
    rgb = read_tum_list(root / "rgb.txt")
    depth = read_tum_list(root / "depth.txt")
    lists = [(root / "rgb.txt", rgb, 1), (root / "depth.txt", depth, 1)]
    gt = None  # a sequence without groundtruth.txt, whose poses are estimated
    if (root / "groundtruth.txt").is_file():
        gt = read_tum_list(root / "groundtruth.txt")
        lists.append((root / "groundtruth.txt", gt, 7))
    elif need_poses:
        raise no_poses(root / "groundtruth.txt")
    for source, rows, width in lists:
        bad = [values for _, values in rows if len(values) < width]
        if bad:
            raise InputError(f"{source}: expected {width} value(s) after each timestamp, got {bad[0]}")
    matched = associate_tum(rgb, depth, gt, max_gap, root)
    if not matched:
        raise InputError(explain_unpaired(root, rgb, depth, gt or [], max_gap))
    dropped = len(depth) - len(matched)
    if dropped:
        log.info("TUM: %d of %d depth frames had no colour image or pose within %.3f s and were skipped",
                 dropped, len(depth), max_gap)
    source = root / "groundtruth.txt"
    records = [FrameRecord(root / c, root / d, None if p is None else check_pose(p, f"{source} at {t}"), t)
               for t, c, d, p in matched]
    width, height = image_size(records[0].depth_path)
    return Listing(records, _tum_intrinsics(root, width, height), {"depth_scale": 5000.0})


LAYOUT = register(Layout("tum", "rgb.txt + depth.txt [+ groundtruth.txt]", detect, load, rank=10))
