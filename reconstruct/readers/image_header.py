"""Image sizes from the file header alone, checked before any pixel is decoded."""
from __future__ import annotations

from pathlib import Path

from reconstruct.runtime.errors import InputError
from reconstruct.types import MAX_IMAGE_PIXELS, MAX_IMAGE_SIDE

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def image_size(path: Path) -> tuple[int, int]:
    """(width, height) from the image header only, checked against :data:`MAX_IMAGE_SIDE` and
    :data:`MAX_IMAGE_PIXELS` (a larger one is a corrupt file or a decompression bomb).

    A PNG's size is read from its first 24 bytes, so every image can be checked before it is
    decoded; other formats go through Pillow.
    """
    try:
        with open(path, "rb") as f:
            head = f.read(24)
    except FileNotFoundError:
        raise InputError(f"{path}: image file is missing") from None
    except OSError as err:
        raise InputError(f"{path}: cannot read image ({err.strerror or err})") from None
    if head[:8] == _PNG_SIGNATURE and head[12:16] == b"IHDR":
        width, height = int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
    else:
        width, height = _pillow_size(path)
    if not (0 < width <= MAX_IMAGE_SIDE and 0 < height <= MAX_IMAGE_SIDE and width * height <= MAX_IMAGE_PIXELS):
        raise InputError(f"{path}: the image header says {width}x{height} pixels; expected 1 to "
                         f"{MAX_IMAGE_SIDE} a side and at most {MAX_IMAGE_PIXELS // 10**6} MP (a corrupt "
                         f"file?)")
    return width, height


def _pillow_size(path: Path) -> tuple[int, int]:
    import warnings

    from PIL import Image

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)  # checked by image_size
            with Image.open(path) as img:
                return img.size
    except Image.DecompressionBombError as err:
        raise InputError(f"{path}: the image header says more than {MAX_IMAGE_PIXELS // 10**6} MP ({err}); "
                         f"a corrupt file?") from None
    except Exception as err:  # Pillow's format plugins raise many types for corrupt headers
        raise InputError(f"{path}: cannot read image header, the file is not an image or is corrupt "
                         f"({type(err).__name__}: {err})") from None
