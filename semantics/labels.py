"""The label set: the 11 SUNCG classes used by ScanComplete (Dai et al. 2018, Sec. 4), plus empty."""
from __future__ import annotations

#: Class names by id; id 0 is empty space.
CLASSES = ("empty", "bed", "ceiling", "chair", "floor", "furniture", "objects", "sofa", "table", "tv",
           "wall", "window")
CLASS_ID = {name: i for i, name in enumerate(CLASSES)}
NUM_CLASSES = len(CLASSES)
#: Walls, floor and ceiling: crops holding only these are mostly dropped when sampling training data.
STRUCTURAL = frozenset({CLASS_ID["wall"], CLASS_ID["floor"], CLASS_ID["ceiling"]})
#: Windows and screens: flat panes set in or hung on walls, which geometry tells apart from the wall poorly.
PANES = frozenset({CLASS_ID["window"], CLASS_ID["tv"]})

#: A voxel is surface where its TDF (voxels) is below this, and empty (class 0) elsewhere: the
#: official ScanComplete code's threshold, shared by the network's label decoding, the TDF L1
#: regions and the semantic voxel sets.
SURFACE_VOXELS = 1.5
