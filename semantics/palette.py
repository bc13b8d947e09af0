"""One fixed display colour per class, used by every image and mesh the toolkit colours by label.

The hues are matplotlib's ``tab10`` and ``tab20`` colours, chosen so that neighbours in a room
(floor and wall, table and chair, tv and window) are easy to tell apart, and none is close to
the white background of rendered images. Large structural classes get muted colours so that
furniture stands out.
"""
from __future__ import annotations

import numpy as np

from semantics.labels import CLASSES, NUM_CLASSES

#: (NUM_CLASSES, 3) uint8 RGB by class id (``semantics.CLASSES``).
PALETTE = np.array([
    (127, 127, 127),  # empty: mid grey, for surface whose nearest labelled voxel is empty
    (255, 127, 14),   # bed: orange
    (152, 223, 138),  # ceiling: light green
    (214, 39, 40),    # chair: red
    (196, 156, 148),  # floor: light brown
    (148, 103, 189),  # furniture: purple
    (188, 189, 34),   # objects: olive
    (227, 119, 194),  # sofa: pink
    (44, 160, 44),    # table: green
    (31, 119, 180),   # tv: blue
    (199, 199, 199),  # wall: light grey
    (23, 190, 207),   # window: cyan
], dtype=np.uint8)
PALETTE.setflags(write=False)
assert len(PALETTE) == NUM_CLASSES == len(CLASSES)


def colorize(labels: np.ndarray) -> np.ndarray:
    """(...) integer class ids to (..., 3) uint8 RGB; raises ValueError for ids outside the label set."""
    labels = np.asarray(labels)
    if labels.size and (labels.min() < 0 or labels.max() >= NUM_CLASSES):
        raise ValueError(f"class ids must be in [0, {NUM_CLASSES - 1}], got values in "
                         f"[{labels.min()}, {labels.max()}]")
    return PALETTE[labels.astype(np.intp)]
