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

from dataclasses import dataclass

import numpy as np

from complete.data.format import TRUNCATION
from semantics.labels import SURFACE_VOXELS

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
    return l1_means(l1_sums(pred, target, known))


def l1_sums(pred: np.ndarray, target: np.ndarray, known: np.ndarray) -> dict[str, tuple[float, int]]:
    """Per region (sum of |pred - target|, voxel count), to pool several volumes into one mean."""
    p = np.clip(pred.astype(np.float32), 0, TRUNCATION)
    t = np.clip(target.astype(np.float32), 0, TRUNCATION)
    err = np.abs(p - t)
    return {name: (float(err[m].sum(dtype=np.float64)), int(m.sum())) for name, m in region_masks(p, t, known).items()}


def l1_means(sums: dict[str, tuple[float, int]]) -> dict[str, float]:
    """Per region, the mean of (sum, count) sums; NaN for a region without voxels."""
    return {name: (total / count if count else float("nan")) for name, (total, count) in sums.items()}


class L1Pool:
    """TDF L1 pooled over several volumes, the only way the toolkit pools it: per region, the sums
    of |pred - target| and the voxel counts are added up, then divided (so a large scene weighs
    more than a small one)."""

    def __init__(self):
        self.sums: dict[str, tuple[float, int]] = {name: (0.0, 0) for name in REGIONS}

    def add(self, pred: np.ndarray, target: np.ndarray, known: np.ndarray) -> dict[str, tuple[float, int]]:
        """Pool one volume; returns its own sums (:func:`l1_sums`)."""
        sums = l1_sums(pred, target, known)
        for name, (total, count) in sums.items():
            t, c = self.sums[name]
            self.sums[name] = (t + total, c + count)
        return sums

    def means(self) -> dict[str, float]:
        """Per region, the pooled mean (NaN where no volume had voxels)."""
        return l1_means(self.sums)

    def counts(self) -> dict[str, int]:
        """Per region, the voxels pooled."""
        return {name: count for name, (_, count) in self.sums.items()}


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


def mesh_area(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Surface area of a triangle mesh, in the square of its units."""
    tri = np.asarray(vertices, np.float64)[np.asarray(faces, np.int64)]
    return float(0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum())


#: Observed free space, for :func:`observed_free_share`: voxels the input saw at least this many
#: voxels in front of a surface (TSDF, voxels).
FREE_VOXELS = 1.5


def observed_free_share(points: np.ndarray, grid) -> float:
    """Share of (N, 3) world points (samples of an output surface, metres) whose nearest voxel of
    ``grid`` (a :class:`reconstruct.types.VoxelGrid`, the input) the input observed as free space:
    ``known`` with TSDF >= :data:`FREE_VOXELS`. Points outside the grid count as not free; NaN
    for no points."""
    if len(points) == 0:
        return float("nan")
    m = grid.grid_from_world
    ijk = np.rint(np.asarray(points, np.float64) @ m[:3, :3].T + m[:3, 3]).astype(np.int64)
    inside = np.all((ijk >= 0) & (ijk < np.array(grid.shape)), axis=1)
    i, j, k = ijk[inside].T
    free = np.zeros(len(ijk), bool)
    free[inside] = grid.known[i, j, k] & (grid.tsdf[i, j, k] >= FREE_VOXELS)
    return float(free.mean())


def inside_box(points: np.ndarray, bounds) -> np.ndarray:
    """(N, 3) points -> (N,) bool: within the box ``bounds`` ((2, 3) min and max corner)."""
    lo, hi = np.asarray(bounds, np.float64)
    return np.all((points >= lo) & (points <= hi), axis=1)


@dataclass(frozen=True)
class MeshSums:
    """What the mesh metrics are means of, summed so that scenes pool by adding (``a + b``): the
    points sampled on the output (``pred``) and reference (``ref``) meshes, the sums of their
    distances to the other mesh, metres, and how many lie within ``threshold`` of it.

    An empty output has no accuracy and no completeness distance, but its reference points count
    towards recall (none is within the threshold); ``empty`` counts such outputs."""

    threshold: float  #: metres
    pred_points: int = 0
    ref_points: int = 0
    to_ref: float = 0.0  #: sum over output points of the distance to the reference, metres
    to_pred: float = 0.0  #: sum over reference points (of non-empty outputs) of the distance to the output
    ref_measured: int = 0  #: reference points of non-empty outputs (those ``to_pred`` sums over)
    precise: int = 0  #: output points within ``threshold`` of the reference
    recalled: int = 0  #: reference points within ``threshold`` of the output
    empty: int = 0  #: outputs without a point

    def __add__(self, other: "MeshSums") -> "MeshSums":
        if other.threshold != self.threshold:
            raise ValueError(f"cannot pool mesh sums at {self.threshold} m and {other.threshold} m")
        return MeshSums(self.threshold, *(getattr(self, f) + getattr(other, f) for f in
                                          ("pred_points", "ref_points", "to_ref", "to_pred", "ref_measured",
                                           "precise", "recalled", "empty")))

    def metrics(self) -> dict[str, float]:
        """**accuracy** (mean distance of output points to the reference), **completeness**
        (reference points to the output), the **Chamfer** distance (their mean), metres, and
        precision, recall and **F-score** at ``threshold`` (Knapitsch et al. 2017)."""
        nan = float("nan")
        accuracy = self.to_ref / self.pred_points if self.pred_points else nan
        completeness = self.to_pred / self.ref_measured if self.ref_measured else nan
        precision = self.precise / self.pred_points if self.pred_points else 0.0
        recall = self.recalled / self.ref_points if self.ref_points else 0.0
        f = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
        return {"accuracy": accuracy, "completeness": completeness, "chamfer": 0.5 * (accuracy + completeness),
                "precision": precision, "recall": recall, "fscore": f, "threshold": self.threshold}


def distance_sums(to_ref: np.ndarray, to_pred: np.ndarray, threshold: float = 0.05) -> MeshSums:
    """:class:`MeshSums` of the distances (metres) of the points sampled on a non-empty output mesh
    to the reference mesh (``to_ref``) and of those sampled on the reference to the output
    (``to_pred``). (An empty output is ``MeshSums(threshold, ref_points=M, empty=1)``.)"""
    to_ref, to_pred = np.asarray(to_ref, np.float64).ravel(), np.asarray(to_pred, np.float64).ravel()
    return MeshSums(threshold, len(to_ref), len(to_pred), float(to_ref.sum()), float(to_pred.sum()), len(to_pred),
                    int((to_ref < threshold).sum()), int((to_pred < threshold).sum()))


def point_sums(pred: np.ndarray, ref: np.ndarray, threshold: float = 0.05) -> MeshSums:
    """:class:`MeshSums` of (N, 3) points sampled on an output mesh against (M, 3) points sampled on
    the reference mesh (both metres, same frame), each point's distance to the other surface read
    as the distance to the nearest sample of it (which adds about half the samples' spacing)."""
    from scipy.spatial import cKDTree

    pred, ref = np.asarray(pred, np.float64).reshape(-1, 3), np.asarray(ref, np.float64).reshape(-1, 3)
    if len(ref) == 0:  # nothing to compare with
        return MeshSums(threshold)
    if len(pred) == 0:
        return MeshSums(threshold, ref_points=len(ref), empty=1)
    # Unbalanced trees without shrunk nodes build faster and answer the many queries far from the
    # other surface (missing geometry) faster on samples of planar scenes.
    tree = {"balanced_tree": False, "compact_nodes": False}
    to_ref = cKDTree(ref, **tree).query(pred, workers=-1)[0]
    to_pred = cKDTree(pred, **tree).query(ref, workers=-1)[0]
    return distance_sums(to_ref, to_pred, threshold)


def mesh_metrics(pred_vertices, pred_faces, ref_vertices, ref_faces, threshold: float = 0.05,
                 samples: int = 200_000, seed: int = 0) -> dict[str, float]:
    """Distances between an output mesh and the complete (reference) mesh, metres, from
    ``samples`` points drawn on each (see :meth:`MeshSums.metrics`)."""
    p = sample_surface(pred_vertices, pred_faces, samples, seed)
    r = sample_surface(ref_vertices, ref_faces, samples, seed + 1)
    if len(p) == 0 or len(r) == 0:
        nan = float("nan")
        return {"accuracy": nan, "completeness": nan, "chamfer": nan, "precision": 0.0, "recall": 0.0,
                "fscore": 0.0, "threshold": threshold}
    return point_sums(p, r, threshold).metrics()
