"""Golden-image comparison (after pytest-pyvista): the fraction of pixels that differ, not a sum.

Goldens are small PNGs in ``tests/viz/goldens``; ``pytest --update-goldens`` rewrites them. On a
mismatch the actual, expected and diff images go to ``test-artifacts/goldens`` (CI keeps it).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.conftest import ARTIFACTS

GOLDENS = Path(__file__).resolve().parent / "goldens"
#: A pixel differs when one of its channels differs by more than this many 8-bit levels:
#: interpolated colours round by a level or two differently between Mesa versions and GPUs.
PIXEL_THRESHOLD = 16
#: At most this fraction of pixels may differ: rasterisers (llvmpipe versions, GPU drivers) give
#: pixels whose centres lie on a shared edge or a silhouette to different triangles. 1% of a
#: 160x120 golden is 192 pixels, about one image-wide edge.
MAX_DIFFERING_FRACTION = 0.01


def differing(actual: np.ndarray, expected: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels whose largest channel difference exceeds :data:`PIXEL_THRESHOLD`."""
    return np.abs(actual.astype(np.int16) - expected.astype(np.int16)).max(axis=2) > PIXEL_THRESHOLD


def diff_image(actual: np.ndarray, expected: np.ndarray) -> np.ndarray:
    """The expected image faded to grey, with differing pixels in red."""
    grey = (expected.mean(axis=2, keepdims=True) * 0.3 + 170).astype(np.uint8).repeat(3, axis=2)
    grey[differing(actual, expected)] = (255, 0, 0)
    return grey


def check_golden(image: np.ndarray, name: str, update: bool) -> None:
    from PIL import Image

    path = GOLDENS / f"{name}.png"
    if update:
        GOLDENS.mkdir(exist_ok=True)
        Image.fromarray(image).save(path, optimize=True)
        return
    if not path.is_file():
        pytest.fail(f"golden image {path} is missing; create it with pytest --update-goldens")
    expected = np.asarray(Image.open(path).convert("RGB"))
    if expected.shape != image.shape:
        fraction = 1.0
    else:
        fraction = float(differing(image, expected).mean())
    if fraction <= MAX_DIFFERING_FRACTION:
        return
    out = ARTIFACTS / "goldens"
    out.mkdir(parents=True, exist_ok=True)
    Image.fromarray(image).save(out / f"{name}-actual.png")
    Image.fromarray(expected).save(out / f"{name}-expected.png")
    if expected.shape == image.shape:
        Image.fromarray(diff_image(image, expected)).save(out / f"{name}-diff.png")
    pytest.fail(f"{name}: {fraction:.2%} of pixels differ by more than {PIXEL_THRESHOLD} levels "
                f"(allowed {MAX_DIFFERING_FRACTION:.0%}; shapes {image.shape} vs {expected.shape}); "
                f"actual, expected and diff images are in {out}. If the change is intended, "
                f"run pytest --update-goldens")
