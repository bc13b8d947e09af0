"""7-Scenes / 3DMatch / tsdf-fusion: ``frame-XXXXXX.{color.png|color.jpg,depth.png,pose.txt}``,
optional ``camera-intrinsics.txt``; depth in mm, 0 and 65535 invalid."""
from __future__ import annotations

import logging
import re
from pathlib import Path

from reconstruct.readers.frames import FrameRecord
from reconstruct.readers.image_header import image_size
from reconstruct.readers.registry import Layout, Listing, register
from reconstruct.readers.sequence_files import IMAGE_SUFFIXES, intrinsics_from_tuple, read_pose_file
from reconstruct.readers.text_files import load_intrinsics
from reconstruct.runtime.errors import InputError

log = logging.getLogger("reconstruct.readers")  # one logger for every reader module

#: 7-Scenes publishes these for its Kinect depth camera.
SEVEN_SCENES_DEFAULT = (585.0, 585.0, 320.0, 240.0)

_SEVEN_SCENES = re.compile(r"^frame-(\d+)\.depth\.png$")


def detect(root: Path) -> bool:
    return any(_SEVEN_SCENES.match(p.name) for p in root.glob("frame-*.depth.png"))


def load(root: Path, need_poses: bool = True) -> Listing:
    depths = sorted(p for p in root.glob("frame-*.depth.png") if _SEVEN_SCENES.match(p.name))
    records = []
    for depth_path in depths:
        stem = depth_path.name[: -len(".depth.png")]
        color = next((root / f"{stem}.color{s}" for s in IMAGE_SUFFIXES
                      if (root / f"{stem}.color{s}").is_file()), None)
        if color is None:
            raise InputError(f"{root}: {depth_path.name} has no {stem}.color.png or .jpg")
        records.append(FrameRecord(color, depth_path, read_pose_file(root / f"{stem}.pose.txt", need_poses)))
    width, height = image_size(depths[0])
    k_path = root / "camera-intrinsics.txt"
    if k_path.is_file():
        intrinsics = load_intrinsics(k_path, width, height)
    else:
        log.warning("%s: no camera-intrinsics.txt; using the 7-Scenes default %s", root, SEVEN_SCENES_DEFAULT)
        intrinsics = intrinsics_from_tuple(SEVEN_SCENES_DEFAULT, width, height,
                                           f"{root}: no camera-intrinsics.txt, and the 7-Scenes default")
    return Listing(records, intrinsics, {"depth_scale": 1000.0, "invalid_depth": (0, 65535)})


LAYOUT = register(Layout("7scenes", "frame-XXXXXX.depth.png + .color.png|jpg [+ .pose.txt]", detect, load,
                         rank=20))
