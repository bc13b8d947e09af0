"""The semantic palette: one fixed, distinct colour per class."""
import numpy as np
import pytest

from semantics.labels import CLASSES, NUM_CLASSES
from semantics.palette import PALETTE, colorize

#: RGB distance below which two classes' colours would be hard to tell apart once shaded.
MIN_COLOUR_DISTANCE = 40.0


def test_one_colour_per_class_and_empty():
    assert PALETTE.shape == (NUM_CLASSES, 3) == (12, 3) and PALETTE.dtype == np.uint8
    assert len(CLASSES) == 12 and CLASSES[0] == "empty"
    assert len({tuple(c) for c in PALETTE}) == NUM_CLASSES


def test_colours_are_far_apart_and_from_the_white_background():
    rgb = PALETTE.astype(float)
    distance = np.linalg.norm(rgb[:, None] - rgb[None], axis=2)
    assert distance[~np.eye(NUM_CLASSES, dtype=bool)].min() >= MIN_COLOUR_DISTANCE
    assert np.linalg.norm(rgb - 255, axis=1).min() >= MIN_COLOUR_DISTANCE


def test_palette_is_fixed():
    with pytest.raises(ValueError):
        PALETTE[0] = 0


def test_colorize_maps_ids_and_rejects_others():
    labels = np.array([[0, 10], [2, 11]], np.uint8)
    np.testing.assert_array_equal(colorize(labels), PALETTE[labels])
    with pytest.raises(ValueError, match=r"\[0, 11\]"):
        colorize(np.array([12]))
