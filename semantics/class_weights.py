"""Class weights of the semantic loss (Dai et al. 2018, Sec. 5: structural classes to objects 1:10)."""
from __future__ import annotations

import numpy as np

from semantics.labels import CLASS_ID, NUM_CLASSES, PANES, STRUCTURAL


def class_weights(structural: float = 1.0, objects: float = 10.0, empty: float = 1.0,
                  panes: float | None = None) -> np.ndarray:
    """(12,) float32 cross-entropy weights by class id: ``empty`` for empty space, ``structural``
    for walls, floor and ceiling, ``objects`` for the other 8 classes (furniture, objects, ...).
    ``panes``, when given, is the weight of window and tv (:data:`semantics.labels.PANES`) instead
    of ``objects``: a pane is a flat part of a wall that geometry tells apart from the wall poorly,
    and at ``objects`` times the wall's weight the network labels every doubtful stretch of wall
    a pane."""
    w = np.full(NUM_CLASSES, objects, np.float32)
    w[list(STRUCTURAL)] = structural
    if panes is not None:
        w[list(PANES)] = panes
    w[CLASS_ID["empty"]] = empty
    return w
