"""The label set: the 11 SUNCG classes used by ScanComplete (Dai et al. 2018, Sec. 4), plus empty."""
from __future__ import annotations

#: Class names by id; id 0 is empty space.
CLASSES = ("empty", "bed", "ceiling", "chair", "floor", "furniture", "objects", "sofa", "table", "tv",
           "wall", "window")
CLASS_ID = {name: i for i, name in enumerate(CLASSES)}
NUM_CLASSES = len(CLASSES)
#: Walls, floor and ceiling: crops holding only these are mostly dropped when sampling training data.
STRUCTURAL = frozenset({CLASS_ID["wall"], CLASS_ID["floor"], CLASS_ID["ceiling"]})
