"""DeepVideoMVS: ``images/``, ``depth/``, ``poses.txt`` (a flattened 4x4 camera-to-world per line),
``K.txt``; depth in mm."""
from __future__ import annotations

from pathlib import Path

from reconstruct.readers.frames import FrameRecord
from reconstruct.readers.image_header import image_size
from reconstruct.readers.registry import Layout, Listing, register
from reconstruct.readers.sequence_files import check_pose_count, list_images, no_poses, pair_by_stem, require
from reconstruct.readers.text_files import load_intrinsics, load_numbers
from reconstruct.runtime.errors import InputError
from reconstruct.types import check_pose


def detect(root: Path) -> bool:
    return (root / "images").is_dir() and (root / "depth").is_dir() and \
        ((root / "poses.txt").is_file() or (root / "K.txt").is_file())


def load(root: Path, need_poses: bool = True) -> Listing:
    depths = require(list_images(root / "depth"), root / "depth", "depth images")
    pairs = pair_by_stem(list_images(root / "images"), depths, root)
    width, height = image_size(pairs[0][1])
    intrinsics = load_intrinsics(root / "K.txt", width, height)
    if not (root / "poses.txt").is_file():
        if need_poses:
            raise no_poses(root / "poses.txt")
        return Listing([FrameRecord(c, d, None) for c, d in pairs], intrinsics, {"depth_scale": 1000.0})
    flat = load_numbers(root / "poses.txt", "poses")
    if flat.size and flat.shape[1] != 16:
        raise InputError(f"{root / 'poses.txt'}: expected 16 numbers (a flattened 4x4) per line, "
                         f"got {flat.shape[1]}")
    check_pose_count(flat, len(pairs), root / "poses.txt")
    poses = [check_pose(row.reshape(4, 4), f"{root / 'poses.txt'} line {i + 1}") for i, row in enumerate(flat)]
    records = [FrameRecord(c, d, p) for (c, d), p in zip(pairs, poses)]
    return Listing(records, intrinsics, {"depth_scale": 1000.0})


LAYOUT = register(Layout("dvmvs", "images/ depth/ K.txt [poses.txt]", detect, load, rank=40))
