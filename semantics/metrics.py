"""Semantic metrics (Dai et al. 2018, Table 3): per-class accuracy and IoU over the 11 classes.

Everything is computed from a confusion matrix (rows: target class, columns: predicted), so
volumes can be pooled by adding their matrices. Empty (class 0) is not one of the 11 classes:
its row and column are kept in the matrix but left out of the per-class figures and averages.
A class absent from the target has no accuracy (NaN) and is left out of the averages.
"""
from __future__ import annotations

import numpy as np

from .labels import CLASSES, NUM_CLASSES


def confusion(pred: np.ndarray, target: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """(12, 12) int64 counts of (target class, predicted class) over the voxels in ``mask``."""
    p, t = np.asarray(pred), np.asarray(target)
    if p.shape != t.shape:
        raise ValueError(f"prediction {p.shape} and target {t.shape} must have one shape")
    if mask is not None:
        p, t = p[mask], t[mask]
    idx = t.astype(np.int64).ravel() * NUM_CLASSES + p.astype(np.int64).ravel()
    return np.bincount(idx, minlength=NUM_CLASSES ** 2).reshape(NUM_CLASSES, NUM_CLASSES)


def per_class(conf: np.ndarray) -> dict[str, dict[str, float]]:
    """Accuracy (recall: correct / target voxels) and IoU of each of the 11 classes."""
    conf = np.asarray(conf, np.float64)
    out = {}
    for c in range(1, NUM_CLASSES):
        target = conf[c].sum()
        union = target + conf[:, c].sum() - conf[c, c]
        out[CLASSES[c]] = {"accuracy": conf[c, c] / target if target else float("nan"),
                           "iou": conf[c, c] / union if target else float("nan")}
    return out


def summary(conf: np.ndarray) -> dict:
    """Per-class figures and their class averages (over the classes present in the target)."""
    classes = per_class(conf)
    acc = [v["accuracy"] for v in classes.values() if not np.isnan(v["accuracy"])]
    iou = [v["iou"] for v in classes.values() if not np.isnan(v["iou"])]
    return {"classes": classes, "class_avg_accuracy": float(np.mean(acc)) if acc else float("nan"),
            "class_avg_iou": float(np.mean(iou)) if iou else float("nan"),
            "voxels": int(np.asarray(conf)[1:].sum())}
