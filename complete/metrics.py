"""Completion metrics in voxel units (Dai et al. 2018, Sec. 6, Table 1).

TDF L1 is the mean absolute difference of two truncated unsigned distance fields (voxels, both
truncated at 3) over four regions of the volume:

* **entire**: every voxel;
* **predicted surface**: voxels where the prediction is below :data:`SURFACE_VOXELS`;
* **target surface**: voxels where the target is below :data:`SURFACE_VOXELS`;
* **unknown**: voxels the input scan did not observe (``known`` False).

:data:`SURFACE_VOXELS` = 1.5 voxels is the official code's surface threshold.
"""
from __future__ import annotations

import numpy as np

from .format import TRUNCATION
from .net import SURFACE_VOXELS

REGIONS = ("entire", "predicted_surface", "target_surface", "unknown")


def input_tdf(tsdf: np.ndarray, known: np.ndarray) -> np.ndarray:
    """The uncompleted input read as a TDF: |TSDF| where observed, truncated (3) elsewhere."""
    return np.where(known, np.minimum(np.abs(tsdf.astype(np.float32)), TRUNCATION), np.float32(TRUNCATION))


def region_masks(pred: np.ndarray, target: np.ndarray, known: np.ndarray) -> dict[str, np.ndarray]:
    """The four L1 regions as boolean masks."""
    return {"entire": np.ones(target.shape, bool), "predicted_surface": pred < SURFACE_VOXELS,
            "target_surface": target < SURFACE_VOXELS, "unknown": ~known}


def tdf_l1(pred: np.ndarray, target: np.ndarray, known: np.ndarray) -> dict[str, float]:
    """Mean |pred - target| (voxels, both clipped to [0, 3]) per region; NaN for an empty region."""
    p = np.clip(pred.astype(np.float32), 0, TRUNCATION)
    t = np.clip(target.astype(np.float32), 0, TRUNCATION)
    err = np.abs(p - t)
    return {name: float(err[m].mean()) if m.any() else float("nan")
            for name, m in region_masks(p, t, known).items()}


def l1_sums(pred: np.ndarray, target: np.ndarray, known: np.ndarray) -> dict[str, tuple[float, int]]:
    """Per region (sum of |pred - target|, voxel count), to pool several volumes into one mean."""
    p = np.clip(pred.astype(np.float32), 0, TRUNCATION)
    t = np.clip(target.astype(np.float32), 0, TRUNCATION)
    err = np.abs(p - t)
    return {name: (float(err[m].sum(dtype=np.float64)), int(m.sum())) for name, m in region_masks(p, t, known).items()}
