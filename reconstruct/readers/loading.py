"""Format detection and :func:`load_frames`, the readers' entry point."""
from __future__ import annotations

import logging
from pathlib import Path

from reconstruct.fusion import FusionConfig
from reconstruct.readers.depth_units import check_depth_units
from reconstruct.readers.frames import DecodeOptions, FrameSequence
from reconstruct.readers.image_header import image_size
from reconstruct.readers.layouts import LAYOUTS
from reconstruct.runtime.errors import InputError
from reconstruct.types import Intrinsics

log = logging.getLogger("reconstruct.readers")  # one logger for every reader module

#: The ``format=`` names: ``auto``, then every layout in detection order.
FORMATS = ("auto",) + tuple(LAYOUTS)


def detect_format(path: Path) -> str:
    """Name of the layout that ``path`` holds; raises :class:`InputError` listing what was looked for."""
    for layout in LAYOUTS.values():
        if layout.detect(path):
            return layout.name
    wanted = "; ".join(f"{layout.name}: {layout.looks_for}" for layout in LAYOUTS.values())
    raise InputError(f"{path}: unknown RGB-D layout. Looked for {wanted}")


def load_frames(path, format: str = "auto", stride: int = 1, max_frames: int | None = None,
                depth_scale: float | None = None, max_depth: float | None = None,
                workers: int | None = None, poses: str = "file") -> FrameSequence:
    """Open an RGB-D sequence; returns a lazy :class:`FrameSequence`.

    Args:
        path: the sequence's folder.
        format: one of :data:`FORMATS`; ``auto`` detects it.
        stride: keep every ``stride``-th frame.
        max_frames: keep at most this many frames (after ``stride``).
        depth_scale: raw depth units per metre; the layout's default (1000, or 5000 for TUM) if None.
        max_depth: depth beyond this many metres is treated as invalid.
        workers: threads that decode each batch of frames while iterating (0: decode in the
            calling thread; None: one per core, up to 8).
        poses: 'file': every frame needs the layout's pose (a missing pose file raises, naming
            ``--poses estimate``); 'estimate': the poses will be estimated from the frames
            (:mod:`reconstruct.tracking`), so pose files may be missing (:attr:`FrameSequence.has_poses`).
    """
    root = Path(path)
    if not root.is_dir():
        raise InputError(f"{root}: no such folder (expected an RGB-D sequence folder)")
    if stride < 1:
        raise InputError(f"stride must be >= 1, got {stride}")
    if max_frames is not None and max_frames < 1:
        raise InputError(f"max_frames must be >= 1, got {max_frames}")
    if depth_scale is not None and not depth_scale > 0:
        raise InputError(f"depth_scale must be positive, got {depth_scale}")
    if poses not in ("file", "estimate"):
        raise InputError(f"poses must be 'file' or 'estimate', got {poses!r}")
    if format == "auto":
        format = detect_format(root)
    elif format not in LAYOUTS:
        raise InputError(f"unknown format {format!r}; expected one of {', '.join(FORMATS)}")
    elif not LAYOUTS[format].detect(root):
        raise InputError(f"{root}: does not look like the {format} layout (expected "
                         f"{LAYOUTS[format].looks_for})")
    listing = LAYOUTS[format].load(root, poses == "file")
    records, intrinsics = listing.records[::stride][:max_frames], listing.intrinsics
    options = dict(listing.decode, **({"depth_scale": depth_scale} if depth_scale is not None else {}))
    log.info("%s: %s layout, %d frames, %dx%d", root, format, len(records), intrinsics.width, intrinsics.height)
    decode = DecodeOptions(intrinsics, max_depth=max_depth, **options)
    if records:
        _check_depth_size(records[0].depth_path, intrinsics)
        check_depth_units(records, decode, root, given=depth_scale is not None, max_depth=FusionConfig.max_depth)
    return FrameSequence(records, decode, format=format, root=root, workers=workers)


def _check_depth_size(path: Path, intrinsics: Intrinsics) -> None:
    """The first depth image is as large as the intrinsics say (before anything is decoded)."""
    width, height = image_size(path)
    if (width, height) != (intrinsics.width, intrinsics.height):
        raise InputError(f"{path}: depth is {width}x{height} but the sequence's intrinsics are for "
                         f"{intrinsics.width}x{intrinsics.height}")
