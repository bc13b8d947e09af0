"""Where a completion may add surface: the rules that keep it from inventing what the scan contradicts.

The network completes every unobserved voxel; a person completing a real scan wants only the
surfaces that the scan implies. :func:`restrain` marks, on the finest grid, the voxels where
completed surface may stand (:attr:`complete.types.CompletionResult.allowed`); meshing
(:func:`complete.meshing.extract_completion_mesh`) drops the completed faces elsewhere. Observed surface
is never touched, and observed free space holds no completed surface already (the signed
extraction follows the fused TSDF there). The rules (:class:`RestraintConfig`):

* **below the floor**: nothing more than ``floor_margin`` voxels below the scan's floor, the lowest
  large upward-facing observed surface (:func:`floor_level`): no scanner sees the underside of a
  floor slab;
* **behind observed surface**: nothing within ``behind_voxels`` behind a surface the scan
  observed, along the grid's six axis directions (the grid is gravity-aligned with its walls
  facing the x and z axes): the back faces of walls and floor slabs, which no camera inside the
  room sees; and nothing at any depth behind an observed wall (a vertical surface observed over
  ``wall_height`` in its column), up to the next observed free space: the floor that a network
  carries on through a wall;
* **confidence**: nothing where the prediction is unsure of its surface
  (:func:`surface_confidence` below ``min_confidence``, by cells, closed: :func:`sure_cells`). A deterministic TDF head that cannot
  decide hedges between surface and empty: its TDF stays between 1 and 2 voxels where a sharp
  prediction reaches 0, and the next coarser level disagrees.

Grid axes: x, y, z with y up (the pipeline's gravity-aligned frame); voxel units.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from reconstruct.runtime.errors import InputError, SettingError
from reconstruct.types import VoxelGrid


@dataclass(frozen=True)
class RestraintConfig:
    """Where completed surface may stand (see the module docstring)."""

    min_confidence: float = 0.72
    """Completed surface is kept where :func:`surface_confidence` is at least this (0: everywhere;
    how the default is chosen: ``benchmarks/restraint.py``)."""
    below_floor: bool = True
    """No completed surface below the scan's floor (:func:`floor_level`)."""
    floor_margin: float = 1.0
    """Voxels below the floor's surface voxel that completed surface may still reach."""
    behind_voxels: int = 4
    """Depth of the band behind observed surfaces where no completed surface stands, voxels (0: none)."""
    wall_height: float = 0.8
    """Behind an observed *wall*, no completed surface at any depth (up to the next observed free
    space): a vertical observed surface that faces the room over at least this height, metres, in
    its column (0: no such rule)."""

    def __post_init__(self):
        if not 0.0 <= self.min_confidence <= 1.0:
            raise SettingError(f"{{}} must be in [0, 1], got {self.min_confidence}", "min_confidence")
        if self.behind_voxels < 0 or self.floor_margin < 0 or self.wall_height < 0:
            raise InputError(f"behind_voxels, floor_margin and wall_height must be at least 0, got "
                             f"{self.behind_voxels}, {self.floor_margin} and {self.wall_height}")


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
    """(X, Y, Z) float32 in [0, 1] on the finest grid: how sharply the prediction places a surface
    there, ``1 - TDF / 1.5`` clipped to [0, 1], the smaller of two readings: the finest level's
    sharpest voxel in the voxel's 2x2x2 cell (one voxel of each of the 8 voxel groups, so that a
    group that hedges does not punch a lattice of holes into a surface the others place) and the
    next coarser level's voxel, which is that cell (each in its own voxels). It is constant over
    each cell."""
    tdf = np.asarray(result.tdf, np.float32)
    shape = tdf.shape
    cells = tuple((n + 1) // 2 for n in shape)
    padded = np.full(tuple(2 * c for c in cells), np.float32(3.0))
    padded[: shape[0], : shape[1], : shape[2]] = tdf
    sharpest = padded.reshape(cells[0], 2, cells[1], 2, cells[2], 2).min(axis=(1, 3, 5))
    cell = np.clip(1.0 - sharpest / SHARP_VOXELS, 0.0, 1.0)
    if len(result.levels) >= 2:
        coarse = np.asarray(result.levels[1].tdf, np.float32)
        reading = np.full(cells, np.float32(3.0))
        common = tuple(slice(0, min(a, b)) for a, b in zip(cells, coarse.shape))
        reading[common] = coarse[common]
        cell = np.minimum(cell, np.clip(1.0 - reading / SHARP_VOXELS, 0.0, 1.0))
    return cell.repeat(2, 0).repeat(2, 1).repeat(2, 2)[: shape[0], : shape[1], : shape[2]]


def behind_walls(grid: VoxelGrid, height_m: float) -> np.ndarray:
    """(X, Y, Z) bool voxels behind an observed wall, at any depth up to the next observed free voxel,
    along the grid's horizontal axes (x and z). A wall voxel is an observed surface voxel that
    observed free space faces along the axis, in a column (x, z) that holds at least ``height_m`` of
    such voxels facing the same way."""
    surface, free = observed_surface_free(grid)
    tall = max(1, int(round(height_m / grid.voxel_size)))
    behind = np.zeros(grid.shape, bool)
    for axis in (0, 2):
        for sign in (1, -1):
            front = _shifted(free, axis, sign, 1) | _shifted(free, axis, sign, 2)
            facing = surface & front
            wall = facing & (facing.sum(axis=1, keepdims=True) >= tall)
            # along the axis in the direction ``sign``: behind the last wall voxel with no free voxel since
            flip = (lambda a: np.flip(a, axis)) if sign < 0 else (lambda a: a)
            index = np.arange(grid.shape[axis]).reshape([-1 if a == axis else 1 for a in range(3)])
            last_wall = np.maximum.accumulate(np.where(flip(wall), index, -1), axis=axis)
            last_free = np.maximum.accumulate(np.where(flip(free), index, -1), axis=axis)
            behind |= flip((last_wall > last_free) & (last_wall >= 0) & (last_wall < index))
    return behind


def sure_cells(confidence: np.ndarray, threshold: float) -> np.ndarray:
    """(X, Y, Z) bool: the 2x2x2 cells whose confidence reaches ``threshold``, closed (a 3x3x3
    dilation, then erosion, of the cells): a confidence that wavers about the threshold from cell
    to cell along a surface would otherwise keep every other cell of it, a lattice of holes."""
    from scipy import ndimage

    shape = confidence.shape
    cells = np.asarray(confidence[::2, ::2, ::2]) >= threshold
    closed = ndimage.binary_closing(np.pad(cells, 1), structure=np.ones((3, 3, 3), bool))[1:-1, 1:-1, 1:-1]
    return closed.repeat(2, 0).repeat(2, 1).repeat(2, 2)[: shape[0], : shape[1], : shape[2]]


def restrain(result, config: RestraintConfig):
    """``result`` (a :class:`~complete.types.CompletionResult`) with ``allowed`` set by ``config``'s
    rules on its grid (combined with any ``allowed`` it had), ``unsure`` (the voxels that the
    confidence rule alone bars; None without it) and ``confidence`` (its own, or
    :func:`surface_confidence`)."""
    grid = result.grid
    allowed = np.ones(grid.shape, bool) if result.allowed is None else result.allowed.copy()
    if config.below_floor:
        floor = floor_level(grid)
        if floor is not None:
            allowed[:, : max(0, int(np.ceil(floor - config.floor_margin)))] = False
    if config.behind_voxels:
        allowed &= ~behind_observed(grid, config.behind_voxels)
    if config.wall_height:
        allowed &= ~behind_walls(grid, config.wall_height)
    confidence = surface_confidence(result) if result.confidence is None else result.confidence
    unsure = None
    if config.min_confidence > 0:
        sure = sure_cells(confidence, config.min_confidence)
        unsure = allowed & ~sure
        allowed &= sure
    return replace(result, allowed=allowed, confidence=confidence, unsure=unsure)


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
