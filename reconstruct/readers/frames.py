"""Frame records and the lazy :class:`FrameSequence` that :func:`~reconstruct.readers.load_frames`
returns.

A :class:`FrameRecord` says where one frame's files are and holds its pose, no pixels;
:class:`DecodeOptions` say how a layout's raw images become an :class:`RGBDFrame`.
"""
from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path

import numpy as np

from reconstruct.frame_warnings import FrameWarnings
from reconstruct.readers.decoding import decode_batches, default_workers
from reconstruct.readers.images import read_color, read_depth_png, resize_color
from reconstruct.runtime.errors import InputError
from reconstruct.types import Intrinsics, RGBDFrame, check_pose


@dataclass(frozen=True)
class FrameRecord:
    """Where one frame's files are and its pose; no pixels."""

    color_path: Path
    depth_path: Path
    pose: np.ndarray | None  #: (4, 4) camera-to-world; None where the layout has no pose for it
    timestamp: float | None = None


@dataclass(frozen=True)
class DecodeOptions:
    """How a layout's raw images become an :class:`RGBDFrame`."""

    intrinsics: Intrinsics
    depth_scale: float  #: raw depth units per metre
    max_depth: float | None = None  #: metres; farther depth reads invalid
    invalid_depth: tuple[int, ...] = (0,)  #: raw values that mean "no depth"
    resize_color: bool = False  #: resample colour to the depth resolution (ScanNet)


def decode_depth(record: FrameRecord, options: DecodeOptions) -> np.ndarray:
    """(H, W) float32 metres of one frame, 0 = invalid."""
    raw = read_depth_png(record.depth_path, options.depth_scale)
    depth = raw.astype(np.float32) * np.float32(1.0 / options.depth_scale)
    for value in options.invalid_depth:
        if value:
            depth[raw == value] = 0.0
    if options.max_depth is not None:
        depth[depth > options.max_depth] = 0.0
    k = options.intrinsics
    if depth.shape != (k.height, k.width):
        raise InputError(f"{record.depth_path}: depth is {depth.shape[1]}x{depth.shape[0]} but the "
                         f"sequence's intrinsics are for {k.width}x{k.height}")
    return depth


def decode_frame(record: FrameRecord, options: DecodeOptions, warnings: FrameWarnings | None = None) -> RGBDFrame:
    """Read and check one frame's images; colour that needs converting is noted in ``warnings``."""
    depth = decode_depth(record, options)
    color = read_color(record.color_path, warnings)
    height, width = depth.shape
    if options.resize_color and color.shape[:2] != depth.shape:
        color = resize_color(color, width, height)
    if color.shape[:2] != depth.shape:
        raise InputError(f"{record.color_path}: color is {color.shape[1]}x{color.shape[0]} but its depth "
                         f"{record.depth_path.name} is {width}x{height}; they must be registered at the "
                         f"same size")
    return RGBDFrame(color, depth, options.intrinsics, _pose(record), name=str(record.depth_path),
                     timestamp=record.timestamp)


def _pose(record: FrameRecord) -> np.ndarray:
    """The record's pose; identity for a frame without one (its pose is estimated before fusion)."""
    return np.eye(4) if record.pose is None else record.pose


class FrameSequence(Sequence):
    """A lazy, re-iterable sequence of :class:`RGBDFrame`: images are decoded on access.

    Iterating decodes a batch of frames at a time on ``workers`` threads (the PNG and JPEG
    decoders release the GIL), then hands them out one by one; ``workers=0`` decodes in the
    calling thread. See :func:`~reconstruct.readers.decoding.decode_batches`.
    """

    def __init__(self, records: list[FrameRecord], options: DecodeOptions, format: str = "",
                 root: Path | None = None, workers: int | None = None, warnings: FrameWarnings | None = None):
        if not records:
            raise InputError(f"{root}: no frames found ({format} layout)")
        self.records = records
        self.options = options
        self.format = format
        self.root = root
        self.workers = default_workers() if workers is None else workers
        #: Problems of single frames met while decoding (converted colour), folded per kind.
        self.warnings = warnings if warnings is not None else FrameWarnings()

    @property
    def intrinsics(self) -> Intrinsics:
        return self.options.intrinsics

    def __len__(self) -> int:
        return len(self.records)

    def __getitem__(self, index):
        if isinstance(index, slice):
            return FrameSequence(self.records[index], self.options, self.format, self.root, self.workers,
                                 self.warnings)
        return decode_frame(self.records[index], self.options, self.warnings)

    def __iter__(self) -> Iterator[RGBDFrame]:
        decode = partial(decode_frame, options=self.options, warnings=self.warnings)
        yield from decode_batches(self.records, decode, self.workers)

    def depth_frame(self, index: int) -> RGBDFrame:
        """Frame ``index`` with its depth only (colour left black): half the decoding work."""
        record = self.records[index]
        depth = decode_depth(record, self.options)
        color = np.broadcast_to(np.zeros((1, 1, 3), np.uint8), depth.shape + (3,))
        return RGBDFrame(color, depth, self.intrinsics, _pose(record), name=str(record.depth_path),
                         timestamp=record.timestamp)

    def depth_frames(self, indices) -> Iterator[RGBDFrame]:
        """:meth:`depth_frame` of each index in turn, decoded in batches like iteration."""
        yield from decode_batches([int(i) for i in indices], self.depth_frame, self.workers)

    @property
    def poses(self) -> np.ndarray:
        """(N, 4, 4) camera-to-world poses, without decoding any image (identity for frames
        without one: see :attr:`has_poses`)."""
        return np.stack([_pose(r) for r in self.records])

    @property
    def has_poses(self) -> bool:
        """Whether every frame has a pose from the layout (``load_frames(poses='estimate')`` also
        reads sequences without)."""
        return all(r.pose is not None for r in self.records)

    def with_poses(self, index, poses) -> "FrameSequence":
        """The frames at positions ``index``, with ``poses`` (camera-to-world) instead of the
        layout's: still lazy."""
        records = [replace(self.records[int(i)], pose=check_pose(p, str(self.records[int(i)].depth_path)))
                   for i, p in zip(index, poses)]
        return FrameSequence(records, self.options, self.format, self.root, self.workers, self.warnings)

    def __repr__(self) -> str:
        return f"FrameSequence({self.format}, {len(self)} frames, {self.root})"
