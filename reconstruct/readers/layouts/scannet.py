"""ScanNet export (SensReader): ``color/``, ``depth/``, ``pose/``, ``intrinsic/intrinsic_depth.txt``;
colour resized to the depth resolution; depth in mm."""
from __future__ import annotations

from pathlib import Path

from reconstruct.readers.frames import FrameRecord
from reconstruct.readers.image_header import image_size
from reconstruct.readers.registry import Layout, Listing, register
from reconstruct.readers.sequence_files import list_images, natural_key, pair_by_stem, read_pose_file, require
from reconstruct.readers.text_files import load_intrinsics


def detect(root: Path) -> bool:
    return all((root / d).is_dir() for d in ("color", "depth", "intrinsic"))


def load(root: Path, need_poses: bool = True) -> Listing:
    depths = require(sorted((root / "depth").glob("*.png"), key=natural_key), root / "depth", "depth images")
    colors = list_images(root / "color")
    pairs = pair_by_stem(colors, depths, root)
    records = []
    for color, depth_path in pairs:
        records.append(FrameRecord(color, depth_path,
                                   read_pose_file(root / "pose" / f"{depth_path.stem}.txt", need_poses)))
    width, height = image_size(depths[0])
    intrinsics = load_intrinsics(root / "intrinsic" / "intrinsic_depth.txt", width, height)
    return Listing(records, intrinsics, {"depth_scale": 1000.0, "resize_color": True})


LAYOUT = register(Layout("scannet", "color/ depth/ intrinsic/ [pose/]", detect, load, rank=30))
