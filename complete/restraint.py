"""Where a completion may add surface: the rules that keep it from inventing what the scan contradicts.

The network completes every unobserved voxel; a person completing a real scan wants only the
surfaces that the scan implies. :func:`restrain` marks, on the finest grid, the voxels where
completed surface may stand (:attr:`complete.types.CompletionResult.allowed`); meshing
(:func:`viz.mesh.extract_completion_mesh`) drops the completed faces elsewhere. Observed surface
is never touched, and observed free space holds no completed surface already (the signed
extraction follows the fused TSDF there). The rules (:class:`RestraintConfig`):

* **below the floor**: nothing more than ``floor_margin`` voxels below the scan's floor, the lowest
  large upward-facing observed surface (:func:`floor_level`): no scanner sees the underside of a
  floor slab;
* **behind observed surface**: nothing in the unobserved voxels within ``behind_voxels`` behind
  a surface the scan observed, along the grid's six axis directions (the grid is gravity-aligned
  with its walls facing the x and z axes): the back faces of walls and floor slabs, which no camera
  inside the room sees;
* **confidence**: nothing where the prediction is unsure of its surface
  (:func:`surface_confidence` below ``min_confidence``). A deterministic TDF head that cannot
  decide hedges between surface and empty: its TDF stays between 1 and 2 voxels where a sharp
  prediction reaches 0, and the next coarser level disagrees. On the HoloLens room, completed
  vertices whose voxel's predicted TDF is below 0.25 voxels lie within 5 cm of the whole scan's
  mesh three times as often as those above 1.5.

Grid axes: x, y, z with y up (the pipeline's gravity-aligned frame); voxel units.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from reconstruct.runtime.errors import InputError
from reconstruct.types import VoxelGrid


@dataclass(frozen=True)
class RestraintConfig:
    """Where completed surface may stand (see the module docstring)."""

    min_confidence: float = 0.0
    """Completed surface is kept where :func:`surface_confidence` is at least this (0: everywhere;
    ``docs/results/restraint.md`` shows the choice)."""
    below_floor: bool = True
    """No completed surface below the scan's floor (:func:`floor_level`)."""
    floor_margin: float = 1.0
    """Voxels below the floor's surface voxel that completed surface may still reach."""
    behind_voxels: int = 4
    """Depth of the band behind observed surfaces where no completed surface stands, voxels (0: none)."""

    def __post_init__(self):
        if not 0.0 <= self.min_confidence <= 1.0:
            raise InputError(f"min_confidence must be in [0, 1], got {self.min_confidence}")
        if self.behind_voxels < 0 or self.floor_margin < 0:
            raise InputError(f"behind_voxels and floor_margin must be at least 0, got {self.behind_voxels} "
                             f"and {self.floor_margin}")


def observed_surface_free(grid: VoxelGrid) -> tuple[np.ndarray, np.ndarray]:
    """(X, Y, Z) bool voxels the scan observed near a surface (``|tsdf| < 1``) and observed free
    (``tsdf >= 1``)."""
    known = grid.known
    return known & (np.abs(grid.tsdf) < 1.0), known & (grid.tsdf >= 1.0)


def floor_level(grid: VoxelGrid, share: float = 0.3) -> int | None:
    """The y index of the scan's floor: the lowest level whose upward-facing observed surface voxels
    (observed near the surface, observed free two voxels above) number at least ``share`` of the
    most any level has; None when the scan observed no such surface."""
    surface, free = observed_surface_free(grid)
    if grid.shape[1] < 3:
        return None
    up = np.zeros(grid.shape, bool)
    up[:, :-2] = surface[:, :-2] & free[:, 2:]
    counts = up.sum(axis=(0, 2))
    if counts.max() == 0:
        return None
    return int(np.flatnonzero(counts >= share * counts.max())[0])


def behind_observed(grid: VoxelGrid, depth: int) -> np.ndarray:
    """(X, Y, Z) bool voxels within ``depth`` voxels behind an observed surface voxel that observed
    free space faces, along any of the six axis directions, up to the next observed free voxel."""
    surface, free = observed_surface_free(grid)
    behind = np.zeros(grid.shape, bool)
    not_free = ~free
    for axis in range(3):
        for sign in (1, -1):
            # a surface voxel faces -sign along axis when the voxel before it (or the one before that) is free
            front = _shifted(free, axis, sign, 1) | _shifted(free, axis, sign, 2)
            facing = surface & front
            reach = facing
            for _ in range(depth):
                reach = _shifted(reach, axis, sign, 1) & not_free
                behind |= reach
    return behind


#: A level's prediction is sure of a surface at a voxel to the degree its TDF there is below this, voxels.
SHARP_VOXELS = 1.5


def surface_confidence(result) -> np.ndarray:
    """(X, Y, Z) float32 in [0, 1] on the finest grid: how sharply both the finest level and the next
    coarser one place a surface there, ``1 - TDF / 1.5`` (each in its own voxels, clipped to [0, 1];
    the coarser level's voxel holds 2x2x2 of the finest), the smaller of the two."""
    fine = np.clip(1.0 - np.asarray(result.tdf, np.float32) / SHARP_VOXELS, 0.0, 1.0)
    if len(result.levels) < 2:
        return fine
    coarse = np.clip(1.0 - np.asarray(result.levels[1].tdf, np.float32) / SHARP_VOXELS, 0.0, 1.0)
    index = [np.minimum(np.arange(n) // 2, m - 1) for n, m in zip(fine.shape, coarse.shape)]
    return np.minimum(fine, coarse[np.ix_(*index)])


def restrain(result, config: RestraintConfig):
    """``result`` (a :class:`~complete.types.CompletionResult`) with ``allowed`` set by ``config``'s
    rules on its grid (combined with any ``allowed`` it had) and ``confidence`` (its own, or
    :func:`surface_confidence`)."""
    grid = result.grid
    allowed = np.ones(grid.shape, bool) if result.allowed is None else result.allowed.copy()
    if config.below_floor:
        floor = floor_level(grid)
        if floor is not None:
            allowed[:, : max(0, int(np.ceil(floor - config.floor_margin)))] = False
    if config.behind_voxels:
        allowed &= ~behind_observed(grid, config.behind_voxels)
    confidence = surface_confidence(result) if result.confidence is None else result.confidence
    if config.min_confidence > 0:
        allowed &= confidence >= config.min_confidence
    return replace(result, allowed=allowed, confidence=confidence)


def _shifted(mask: np.ndarray, axis: int, sign: int, n: int) -> np.ndarray:
    """``mask`` moved ``n`` voxels along ``sign`` * ``axis`` (voxel i of the result is voxel i - sign n of
    ``mask``); False where it moves in from outside."""
    out = np.zeros_like(mask)
    src = [slice(None)] * 3
    dst = [slice(None)] * 3
    if sign > 0:
        src[axis], dst[axis] = slice(None, -n), slice(n, None)
    else:
        src[axis], dst[axis] = slice(n, None), slice(None, -n)
    out[tuple(dst)] = mask[tuple(src)]
    return out
