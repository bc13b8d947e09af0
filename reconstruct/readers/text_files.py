"""Small text files of numbers (camera matrices, poses) and text files in general, read so that
every failure is an :class:`InputError` naming the file."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from reconstruct.runtime.errors import InputError
from reconstruct.types import Intrinsics

#: A camera matrix or single pose file is a few hundred bytes; anything over this is not one.
MAX_MATRIX_FILE_BYTES = 64 * 1024


def load_numbers(path: Path, what: str, max_bytes: int | None = None) -> np.ndarray:
    """A text file of whitespace-separated numbers as a 2-D float64 array (one row per line);
    ``max_bytes`` bounds the file's size."""
    if not path.is_file():
        raise InputError(f"{path}: {what} file is missing")
    if max_bytes is not None and path.stat().st_size > max_bytes:
        raise InputError(f"{path}: a {what} file of {path.stat().st_size} bytes; expected a few numbers "
                         f"(at most {max_bytes} bytes)")
    import warnings

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # numpy's "input contained no data"
            return np.loadtxt(path, dtype=np.float64, ndmin=2, comments="#")
    except (ValueError, OverflowError) as err:  # UnicodeDecodeError is a ValueError
        raise InputError(f"{path}: {what} must be whitespace-separated numbers ({first_line(err)})") from None


def first_line(err: Exception) -> str:
    """An exception's message on one line (numpy's span several)."""
    lines = str(err).strip().splitlines()
    return lines[0] if lines else type(err).__name__


def read_text(path: Path, what: str) -> str:
    """A text file's content; missing or undecodable files are InputErrors naming it."""
    if not path.is_file():
        raise InputError(f"{path}: {what} file is missing")
    try:
        return path.read_text()
    except UnicodeDecodeError as err:
        raise InputError(f"{path}: {what} must be a text file, got undecodable bytes at offset "
                         f"{err.start}") from None
    except OSError as err:
        raise InputError(f"{path}: cannot read the {what} file ({err.strerror or err})") from None


def load_matrix(path: Path, shape: tuple[int, ...], what: str) -> np.ndarray:
    """A matrix of ``shape`` from a small text file, whatever its line breaks."""
    values = load_numbers(path, what, MAX_MATRIX_FILE_BYTES)
    if values.size != int(np.prod(shape)):
        raise InputError(f"{path}: {what} must hold {'x'.join(map(str, shape))} numbers, "
                         f"got {values.size} (shape {values.shape})")
    return values.reshape(shape)


def load_intrinsics(path: Path, width: int, height: int) -> Intrinsics:
    """The intrinsics of a 3x3 (or 4x4) camera matrix file, for images of ``width`` x ``height``."""
    k = load_numbers(path, "intrinsics", MAX_MATRIX_FILE_BYTES)
    if k.shape not in ((3, 3), (4, 4)):
        raise InputError(f"{path}: expected a 3x3 (or 4x4) camera matrix, got shape {k.shape}")
    return Intrinsics.from_matrix(k, width, height, source=str(path))
