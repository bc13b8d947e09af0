"""Class weights of the semantic loss (Dai et al. 2018, Sec. 5: structural classes to objects 1:10)."""
from __future__ import annotations

import numpy as np

from semantics.labels import CLASS_ID, NUM_CLASSES, STRUCTURAL


def class_weights(structural: float = 1.0, objects: float = 10.0, empty: float = 1.0,
                  window: float | None = None) -> np.ndarray:
    """(12,) float32 cross-entropy weights by class id: ``empty`` for empty space, ``structural``
    for walls, floor and ceiling, ``objects`` for the other 8 classes (furniture, objects, ...).
    ``window``, when given, is the window class's own weight instead of ``objects``: a pane is a
    part of a wall that geometry tells apart from the wall poorly, and at ``objects`` times the
    wall's weight the network labels every ambiguous stretch of wall window."""
    w = np.full(NUM_CLASSES, objects, np.float32)
    w[list(STRUCTURAL)] = structural
    if window is not None:
        w[CLASS_ID["window"]] = window
    w[CLASS_ID["empty"]] = empty
    return w
