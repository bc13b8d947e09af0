"""Semantic metrics (Dai et al. 2018, Table 3): per-class accuracy and IoU over the 11 classes.

Everything is computed from a confusion matrix (rows: target class, columns: predicted), so
volumes can be pooled by adding their matrices. Empty (class 0) is not one of the 11 classes:
its row and column are kept in the matrix but left out of the per-class figures and averages.
A class absent from the target has no accuracy (NaN) and is left out of the averages.

Table 3 scores the labels of a completion on two voxel sets, **vis** (target surface the input
scan observed) and **int** (surface in both prediction and target): :func:`semantic_masks`
defines them, :func:`semantic_confusions` counts both at once.
"""
from __future__ import annotations

import numpy as np

from semantics.labels import CLASSES, NUM_CLASSES, SURFACE_VOXELS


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


# -- the two voxel sets of Table 3 ------------------------------------------------------------------
#: The voxel sets that semantic labels are evaluated on (see :func:`semantic_confusions`).
SEMANTIC_SETS = ("vis", "int")


def semantic_masks(pred_tdf: np.ndarray, target_tdf: np.ndarray, known: np.ndarray) -> dict[str, np.ndarray]:
    """The voxel sets of Dai et al. 2018, Table 3, as (X, Y, Z) bool masks (TDFs in voxels):

    * **vis**, the voxels visible in the input: target surface (target TDF < 1.5 voxels) that the
      partial scan observed (``known``: the fusion saw the voxel as free space or near a surface).
    * **int**, the intersection of predicted and target surface: voxels whose TDF is below
      1.5 voxels in both the prediction and the target, so that methods that complete different
      geometry have their labels compared where both they and the ground truth put surface.

    The paper scores labels on the voxels visible in the input partial scan (vis) and on the
    intersection of predicted and ground-truth geometry (int), without spelling the voxel sets
    out, and the official code has no evaluation script (its training summary scores every voxel
    with a non-empty target label), so these two definitions are ours. Neither set holds target
    voxels of class empty: the target is labelled wherever its TDF is below 3.
    """
    pred_tdf, target_tdf, known = np.asarray(pred_tdf), np.asarray(target_tdf), np.asarray(known, bool)
    if not pred_tdf.shape == target_tdf.shape == known.shape:
        raise ValueError(f"pred_tdf {pred_tdf.shape}, target_tdf {target_tdf.shape} and known {known.shape} "
                         f"must have one shape")
    target_surface = target_tdf < SURFACE_VOXELS
    return {"vis": target_surface & known, "int": target_surface & (pred_tdf < SURFACE_VOXELS)}


def semantic_confusions(pred_labels: np.ndarray, pred_tdf: np.ndarray, target_labels: np.ndarray,
                        target_tdf: np.ndarray, known: np.ndarray) -> dict[str, np.ndarray]:
    """(12, 12) int64 confusion matrices (rows target, columns predicted) on the **vis** and **int**
    voxel sets of :func:`semantic_masks`; add the matrices of several volumes to pool them, then
    read them with :func:`summary`."""
    return {name: confusion(pred_labels, target_labels, mask)
            for name, mask in semantic_masks(pred_tdf, target_tdf, known).items()}
