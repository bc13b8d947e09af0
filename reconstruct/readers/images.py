"""Depth and colour pixels from PNG and JPEG files.

Images are decoded by Open3D, the faster of the two decoders; Pillow runs only to explain a
failure, since Open3D returns an empty image without saying why.
"""
from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from reconstruct.frame_warnings import FrameWarnings, note
from reconstruct.readers.image_header import image_size
from reconstruct.runtime.errors import InputError

log = logging.getLogger("reconstruct.readers")  # one logger for every reader module


def _read_o3d(path: Path):
    import open3d as o3d

    image_size(path)  # the header first: a corrupt or huge one must not be decoded
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        image = o3d.t.io.read_image(str(path))
    if image.is_empty():
        _explain_unreadable(path)
    return image.as_tensor().numpy()


def _explain_unreadable(path: Path):
    from PIL import Image

    try:
        with Image.open(path) as img:
            img.load()
    except Exception as err:  # Pillow's decoders raise many types for corrupt files
        raise InputError(f"{path}: cannot decode image, the file is corrupt or truncated "
                         f"({type(err).__name__}: {err})") from None
    raise InputError(f"{path}: cannot decode image (expected an 8-bit or 16-bit PNG, or a JPEG)")


def read_depth_png(path: Path, depth_scale: float = 1000.0) -> np.ndarray:
    """(H, W) uint16 raw depth from a 16-bit single-channel PNG (``depth_scale`` raw units per
    metre, for the message about 8-bit depth)."""
    array = _read_o3d(path)
    if array.dtype == np.uint8:
        raise InputError(f"{path}: depth is an 8-bit image ({array.shape[2]} channel(s)), which holds at most "
                         f"255 raw units ({255 / depth_scale:.3g} m at {depth_scale:g} per metre): probably a "
                         f"visualisation; expected the sensor's 16-bit single-channel depth PNG")
    if array.dtype != np.uint16 or array.shape[2] != 1:
        raise InputError(f"{path}: depth must be a 16-bit single-channel PNG, got {array.dtype} "
                         f"with {array.shape[2]} channel(s)")
    return array[:, :, 0]


def read_color(path: Path, warnings: FrameWarnings | None = None) -> np.ndarray:
    """(H, W, 3) uint8 RGB from a PNG or JPEG. Grey is replicated; an alpha channel is dropped and
    16-bit colour is rounded to 8 bits, each noted in ``warnings`` (one line per kind)."""
    array = _read_o3d(path)
    if array.dtype == np.uint16:
        note(warnings, log, "colour is 16-bit; converted to 8 bits", str(path))
        array = np.rint(array / np.float32(257)).astype(np.uint8)  # 65535 -> 255
    if array.dtype != np.uint8:
        raise InputError(f"{path}: color must be an 8- or 16-bit image, got {array.dtype}")
    channels = array.shape[2]
    if channels in (2, 4):  # grey or RGB, with alpha
        note(warnings, log, "colour has an alpha channel; dropped (transparency is not fused)", str(path))
        array = array[:, :, : channels - 1]
        channels -= 1
    if channels == 1:
        return np.repeat(array, 3, axis=2)
    if channels != 3:
        raise InputError(f"{path}: color must have 1 to 4 channels, got {channels}")
    return np.ascontiguousarray(array)


def resize_color(color: np.ndarray, width: int, height: int) -> np.ndarray:
    """(height, width, 3) uint8: ``color`` resampled bilinearly."""
    from PIL import Image

    return np.asarray(Image.fromarray(color).resize((width, height), Image.BILINEAR))
