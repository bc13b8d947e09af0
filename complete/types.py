"""The completion stage's interface: what the pipeline hands a completer and gets back.

It needs numpy alone; the network, its data and its training import neither Open3D nor pyrender
(setup.cfg's import contracts), so they train and test without them.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from reconstruct.types import GridHierarchy, VoxelGrid


@dataclass(frozen=True, eq=False)
class LevelPrediction:
    """One hierarchy level's prediction on that level's input grid."""

    tdf: np.ndarray  #: (X, Y, Z) float32 truncated unsigned distance, voxel units, in [0, 3]
    labels: np.ndarray  #: (X, Y, Z) uint8 class ids (``semantics.CLASSES``) of the nearest surface; 0 = empty
    grid: VoxelGrid  #: the input grid that was completed: frame, voxel size and origin
    seconds: float = 0.0  #: time this level took

    def __post_init__(self):
        if self.tdf.shape != self.grid.shape or self.labels.shape != self.grid.shape:
            raise ValueError(f"tdf {self.tdf.shape} and labels {self.labels.shape} must match the "
                             f"grid's shape {self.grid.shape}")


@dataclass(frozen=True, eq=False)
class CompletionResult:
    """Predicted geometry and semantics on the finest input grid (and, in ``levels``, on every
    hierarchy level that was predicted, finest first)."""

    tdf: np.ndarray  #: (X, Y, Z) float32 truncated unsigned distance, voxel units, in [0, 3]
    labels: np.ndarray  #: (X, Y, Z) uint8 class ids (``semantics.CLASSES``) of the nearest surface
    grid: VoxelGrid  #: the input grid that was completed: frame, voxel size and origin
    iso_level: float = 1.0  #: the surface is extracted where the TDF crosses this value, voxels
    levels: tuple[LevelPrediction, ...] = ()  #: every predicted level, finest first (the finest is the above)
    #: (X, Y, Z) float32 in [0, 1]: how sharply the prediction places a surface at each voxel
    #: (:func:`complete.restraint.surface_confidence`, set by :func:`~complete.restraint.restrain`), or None
    confidence: np.ndarray | None = None
    #: (X, Y, Z) bool voxels where completed surface may stand (:func:`complete.restraint.restrain`);
    #: None: everywhere. Meshing drops completed faces elsewhere; observed surface always stays.
    allowed: np.ndarray | None = None
    #: (X, Y, Z) bool voxels that ``allowed`` bars by the confidence rule alone (set by
    #: :func:`~complete.restraint.restrain`), or None. Meshing keeps the completed faces there that
    #: fill a small hole in the surface it keeps (``complete.config.CompletionConfig.max_hole_voxels``).
    unsure: np.ndarray | None = None

    def __post_init__(self):
        if self.tdf.shape != self.grid.shape or self.labels.shape != self.grid.shape:
            raise ValueError(f"tdf {self.tdf.shape} and labels {self.labels.shape} must match the "
                             f"grid's shape {self.grid.shape}")
        for name in ("confidence", "allowed", "unsure"):
            value = getattr(self, name)
            if value is not None and value.shape != self.grid.shape:
                raise ValueError(f"{name} {value.shape} must match the grid's shape {self.grid.shape}")


class Completer(Protocol):
    """Anything that completes a scan's fused grids (the ScanComplete network, or a test double)."""

    def complete(self, grids: GridHierarchy) -> CompletionResult:
        ...
