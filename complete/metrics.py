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
    return {name: total / count if count else float("nan")
            for name, (total, count) in l1_sums(pred, target, known).items()}


def l1_sums(pred: np.ndarray, target: np.ndarray, known: np.ndarray) -> dict[str, tuple[float, int]]:
    """Per region (sum of |pred - target|, voxel count), to pool several volumes into one mean."""
    p = np.clip(pred.astype(np.float32), 0, TRUNCATION)
    t = np.clip(target.astype(np.float32), 0, TRUNCATION)
    err = np.abs(p - t)
    return {name: (float(err[m].sum(dtype=np.float64)), int(m.sum())) for name, m in region_masks(p, t, known).items()}


# -- meshes ----------------------------------------------------------------------------------------
def sample_surface(vertices: np.ndarray, faces: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    """(n, 3) points drawn uniformly by area from a triangle mesh (vertices (V, 3), faces (F, 3))."""
    v = np.asarray(vertices, np.float64)
    tri = v[np.asarray(faces, np.int64)]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    if len(tri) == 0 or area.sum() <= 0:
        return np.zeros((0, 3))
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(tri), n, p=area / area.sum())
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    a, b, c = 1 - s, s * (1 - r2), s * r2
    t = tri[pick]
    return a[:, None] * t[:, 0] + b[:, None] * t[:, 1] + c[:, None] * t[:, 2]


def mesh_metrics(pred_vertices, pred_faces, ref_vertices, ref_faces, threshold: float = 0.05,
                 samples: int = 200_000, seed: int = 0) -> dict[str, float]:
    """Distances between an output mesh and the complete (reference) mesh, metres, from
    ``samples`` points drawn on each: **accuracy** (mean distance of output points to the
    reference) and **completeness** (reference points to the output), their mean, the
    **Chamfer** distance, and precision, recall and **F-score** at ``threshold`` (the share of
    points within it; Knapitsch et al. 2017)."""
    from scipy.spatial import cKDTree

    p = sample_surface(pred_vertices, pred_faces, samples, seed)
    r = sample_surface(ref_vertices, ref_faces, samples, seed + 1)
    if len(p) == 0 or len(r) == 0:
        nan = float("nan")
        return {"accuracy": nan, "completeness": nan, "chamfer": nan, "precision": 0.0, "recall": 0.0,
                "fscore": 0.0, "threshold": threshold}
    to_ref = cKDTree(r).query(p)[0]
    to_pred = cKDTree(p).query(r)[0]
    precision, recall = float((to_ref < threshold).mean()), float((to_pred < threshold).mean())
    f = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
    return {"accuracy": float(to_ref.mean()), "completeness": float(to_pred.mean()),
            "chamfer": float(0.5 * (to_ref.mean() + to_pred.mean())), "precision": precision,
            "recall": recall, "fscore": f, "threshold": threshold}
