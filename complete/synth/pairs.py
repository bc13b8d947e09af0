"""ScanComplete training pairs: partial fused input and complete targets on the same grids.

* Input: the virtual scan (:mod:`.scan`) fused by ``reconstruct.fusion.TSDFFusion``, the code that
  real scans go through, with the same configuration; the grids cover the scene's bounds (plus
  padding) in the scene's own y-up frame, which is already gravity-aligned.
* Targets, per level: the TDF (unsigned distance to the complete scene mesh, in voxels, truncated
  at 3) and the class of the nearest triangle (``empty`` where the TDF is truncated), from Open3D's
  RaycastingScene closest-point queries at the voxel centres.
* Crops (Dai et al. 2018, Sec. 4): :data:`complete.data.format.CROP_SIZES` voxels (x, y, z) per
  level, all 3 m tall, on a 3 m grid over the floor plan with a random
  offset and height jitter. Crops that hold a non-structural object are kept; 90% of those that
  hold only walls, floor and ceiling are dropped. Each fine crop also carries the next coarser
  level's target over the same region (half the voxels per side), the hierarchy's condition.
"""
from __future__ import annotations

import time
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from complete.data.format import CROP_SIZES, holds_object, holds_surface, window
from complete.synth.scan import ScanConfig, VirtualScan, scan_scene
from complete.synth.scene import PRESETS, SceneConfig, SynthScene, generate_scene
from complete.synth.visibility import (VisibilityConfig, complete_scan_known, free_space_viewpoints,
                                       visible_surface, visible_triangles)
from reconstruct.fusion import FusionConfig, children_within_truncation
from reconstruct.runtime.errors import InputError
from reconstruct.types import TRUNCATION_VOXELS, GridHierarchy, RGBDFrame


@dataclass
class CropConfig:
    """How training crops are cut from a scene's grids."""

    sizes: tuple[tuple[int, int, int], ...] = CROP_SIZES
    """Crop size (x, y, z) in voxels per level, finest first (Dai et al. 2018: all 3 m tall)."""
    spacing: float = 3.0
    """Crop centres lie on a horizontal grid of this spacing, metres, with a random offset."""
    floor_margin: float = 0.15
    """A crop's bottom sits this far below the floor, metres, before jitter."""
    height_jitter: tuple[float, float] = (-0.3, 0.15)
    """Range of the random vertical shift of each crop, metres."""
    keep_structural_only: float = 0.1
    """Fraction of the crops holding only walls, floor and ceiling that are kept."""


#: The training targets a dataset can hold (:attr:`DataConfig.targets`).
TARGETS = ("paper", "complete-scan")
#: What the grids of a scene cover (:attr:`DataConfig.grid_extent`).
GRID_EXTENTS = ("scene", "scan")


@dataclass
class DataConfig:
    """Everything that decides a generated scene's data; saved in the dataset's manifest."""

    scene: SceneConfig = field(default_factory=SceneConfig)
    scan: ScanConfig = field(default_factory=ScanConfig)
    fusion: FusionConfig = field(default_factory=FusionConfig)
    """The same fusion that real scans go through (defaults: 4.7 / 9.4 / 18.8 cm)."""
    crops: CropConfig = field(default_factory=CropConfig)
    padding: float = 0.2
    """Metres of margin around the scene's geometry in the grids."""
    targets: str = "paper"
    """'paper': the TDF of the complete scene mesh (Dai et al. 2018); 'complete-scan': that of the
    surfaces visible from the rooms' free space, with the voxels a complete scan knows
    (:mod:`complete.synth.visibility`), and the paper's target beside it."""
    visibility: VisibilityConfig = field(default_factory=VisibilityConfig)
    """Where the complete scan's viewpoints are (``targets='complete-scan'``)."""
    grid_extent: str = "scene"
    """'scene': the grids cover the whole scene; 'scan': only the floor plan within ``scan_reach``
    of the scan's cameras, as a real scan's grid covers what was scanned, so that it may end
    mid-room."""
    scan_reach: float = 2.5
    """With ``grid_extent='scan'``: metres around the cameras' footprint that the grids cover."""

    def __post_init__(self):
        if self.targets not in TARGETS:
            raise InputError(f"unknown targets {self.targets!r}; expected one of {', '.join(TARGETS)}")
        if self.grid_extent not in GRID_EXTENTS:
            raise InputError(f"unknown grid extent {self.grid_extent!r}; expected one of {', '.join(GRID_EXTENTS)}")


def data_config(preset: str) -> DataConfig:
    """The data configuration whose scenes are drawn from the scene preset ``preset``
    (:data:`complete.synth.scene.PRESETS`)."""
    return DataConfig(scene=PRESETS[preset])


@dataclass(frozen=True, eq=False)
class Targets:
    """Complete-scene targets on one level's grid."""

    tdf: np.ndarray  #: (X, Y, Z) float32 unsigned distance in voxels, truncated at 3
    labels: np.ndarray  #: (X, Y, Z) uint8 class of the nearest surface; 0 (empty) where tdf = 3
    known: np.ndarray | None = None  #: (X, Y, Z) bool voxels the target knows; None: every voxel


@dataclass(eq=False)
class ScenePair:
    """One scene's partial input grids and complete targets, all levels, finest first."""

    seed: int
    scene: SynthScene
    scan: VirtualScan
    grids: GridHierarchy
    targets: tuple[Targets, ...]
    timings: dict[str, float]  #: seconds per stage: generation, planning, rendering, fusion, targets
    paper_targets: tuple[Targets, ...] | None = None
    """The paper's targets (the complete mesh's TDF) when ``targets`` are the complete scan's."""


def grid_bounds(scene: SynthScene, padding: float, cameras: np.ndarray | None = None,
                reach: float = 2.5) -> np.ndarray:
    """(2, 3) corners that the scene's grids cover: the scene's bounds grown by ``padding``; with
    ``cameras`` ((N, 3) positions), only the part of the floor plan within ``reach`` of them."""
    b = scene.bounds
    lo, hi = b[0] - padding, b[1] + padding
    if cameras is not None and len(cameras):
        c = np.asarray(cameras, np.float64)
        lo[[0, 2]] = np.maximum(lo[[0, 2]], c[:, [0, 2]].min(axis=0) - reach)
        hi[[0, 2]] = np.minimum(hi[[0, 2]], c[:, [0, 2]].max(axis=0) + reach)
    return np.stack([lo, hi])


def fuse_scan(frames: Iterable[RGBDFrame], bounds, config: FusionConfig) -> GridHierarchy:
    """Fuse a scan's frames (a :class:`VirtualScan`, or the frames rendered from it) with
    ``reconstruct``'s TSDF fusion into grids covering ``bounds``, (2, 3) corners in metres.

    The scene frame is y-up already, so the fusion runs with an identity alignment.
    """
    from reconstruct.fusion import TSDFFusion

    extent = np.asarray(bounds[1]) - np.asarray(bounds[0])
    area = 2 * (extent[0] * extent[2] + extent[1] * (extent[0] + extent[2]))  # walls, floor, ceiling
    fusion = TSDFFusion(config, np.eye(4), surface_area_m2=0.1 * area)
    for frame in frames:
        fusion.integrate(frame)
    return fusion.export(bounds=bounds)


def voxel_centres(grid, mask: np.ndarray | None = None) -> np.ndarray:
    """(N, 3) float32 world positions of a grid's voxel centres (those in ``mask``), in C order."""
    ijk = np.argwhere(np.ones(grid.shape, bool) if mask is None else mask)
    return grid.voxel_to_world(ijk).astype(np.float32)


def compute_targets(scene: SynthScene, grids: GridHierarchy, nearest) -> tuple[Targets, ...]:
    """TDF and nearest-surface labels at every level, finest first (like ``grids.levels``), from
    ``nearest``: (N, 3) points -> (N,) distance, metres, and (N,) index of the nearest triangle
    (the whole scene's: ``SceneRaycaster.nearest_surface``; the visible ones':
    :func:`complete.synth.visibility.visible_surface`).

    Levels are computed coarsest first, so that each queries only the voxels whose parent may lie
    within their truncation of a surface (``reconstruct.fusion.children_within_truncation``); the
    others are truncated.
    """
    out = []
    parent = None  # metres, per voxel of the next coarser level
    for grid in reversed(grids.levels):
        vs = grid.voxel_size
        distance = np.full(grid.shape, np.inf, np.float32)
        triangle = np.full(grid.shape, -1, np.int64)
        query = np.ones(grid.shape, bool) if parent is None else children_within_truncation(parent, vs)
        points = voxel_centres(grid, query)
        if len(points):
            d, tri = nearest(points)
            distance[query], triangle[query] = d, tri
        tdf = np.minimum(distance / vs, TRUNCATION_VOXELS).astype(np.float32)
        labels = np.where(tdf < TRUNCATION_VOXELS, scene.labels[np.maximum(triangle, 0)], 0).astype(np.uint8)
        out.append(Targets(tdf, labels))
        parent = distance
    return tuple(reversed(out))


def make_pair(seed: int, config: DataConfig | None = None, threads: int = 0) -> ScenePair:
    """Generate, scan, fuse and label the scene of ``seed``: a pure function of its arguments."""
    config = config or DataConfig()
    timings = {}
    t = time.perf_counter()
    scene = generate_scene(seed, config.scene)
    timings["generation"] = time.perf_counter() - t
    t = time.perf_counter()
    scan = scan_scene(scene, config.scan, threads=threads)
    timings["planning"] = time.perf_counter() - t
    t = time.perf_counter()
    frames = [scan[i] for i in range(len(scan))]
    timings["rendering"] = time.perf_counter() - t
    t = time.perf_counter()
    cameras = scan.poses[:, :3, 3] if config.grid_extent == "scan" and len(scan) else None
    grids = fuse_scan(frames, grid_bounds(scene, config.padding, cameras, config.scan_reach), config.fusion)
    timings["fusion"] = time.perf_counter() - t
    t = time.perf_counter()
    targets = compute_targets(scene, grids, scan.raycaster.nearest_surface)
    timings["targets"] = time.perf_counter() - t
    if config.targets == "paper":
        return ScenePair(int(seed), scene, scan, grids, targets, timings)
    t = time.perf_counter()
    raycaster = scan.raycaster
    viewpoints = free_space_viewpoints(scene, raycaster, config.visibility)
    if len(scan):  # what the scan's own cameras saw is visible too
        viewpoints = np.concatenate([viewpoints, scan.poses[:, :3, 3].astype(np.float32)])
    visible = visible_triangles(scene, raycaster, viewpoints, config.visibility.rays)
    complete = complete_scan_targets(scene, grids, raycaster, visible)
    timings["visibility"] = time.perf_counter() - t
    return ScenePair(int(seed), scene, scan, grids, complete, timings, paper_targets=targets)


def complete_scan_targets(scene: SynthScene, grids: GridHierarchy, raycaster, visible: np.ndarray) -> tuple[Targets, ...]:
    """The complete scan's targets at every level, finest first: the TDF and labels of the
    ``visible`` triangles alone, and the voxels the complete scan knows
    (:mod:`complete.synth.visibility`)."""
    targets = compute_targets(scene, grids, visible_surface(scene, visible, raycaster.threads))
    return tuple(Targets(t.tdf, t.labels, complete_scan_known(scene, grid, raycaster, t.tdf))
                 for t, grid in zip(targets, grids.levels))


# -- crops -----------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Crops:
    """Crops of one level, stacked: N crops of size (X, Y, Z)."""

    level: int
    input_tsdf: np.ndarray  #: (N, X, Y, Z) float32 voxels, in [-3, 3]; -3 where unknown
    known: np.ndarray  #: (N, X, Y, Z) bool
    target_tdf: np.ndarray  #: (N, X, Y, Z) float32 voxels, in [0, 3]
    target_labels: np.ndarray  #: (N, X, Y, Z) uint8
    coarse_tdf: np.ndarray | None  #: (N, X/2, Y/2, Z/2) float32: the next coarser level's target
    coarse_labels: np.ndarray | None  #: (N, X/2, Y/2, Z/2) uint8
    start: np.ndarray  #: (N, 3) int64 index of each crop's voxel 0 in the level's grid (may be < 0)
    origin: np.ndarray  #: (N, 3) float64 world position of each crop's voxel 0 centre, metres

    def __len__(self) -> int:
        return len(self.start)


def sample_crops(pair: ScenePair, config: CropConfig, rng) -> list[Crops]:
    """Training crops of every level, finest first (see the module docstring for the rules)."""
    grids, targets = pair.grids.levels, pair.targets
    out = []
    for level, (grid, target, size) in enumerate(zip(grids, targets, config.sizes)):
        vs = grid.voxel_size
        size = np.array(size)
        origin = grid.origin  # scene frame: axes are the identity
        lo, hi = pair.scene.bounds[0], pair.scene.bounds[1]
        offset = rng.uniform(0, config.spacing, 2)
        xs = np.arange(lo[0] + offset[0] - config.spacing, hi[0] + config.spacing / 2, config.spacing)
        zs = np.arange(lo[2] + offset[1] - config.spacing, hi[2] + config.spacing / 2, config.spacing)
        records = []
        for cx in xs:
            for cz in zs:
                bottom = -config.floor_margin + rng.uniform(*config.height_jitter)
                corner = np.array([cx - size[0] * vs / 2, bottom, cz - size[2] * vs / 2])
                start = np.round((corner - origin) / vs).astype(np.int64)
                start -= start % 2  # even, so the crop nests in the coarser level's voxels
                if np.any(start + size <= 0) or np.any(start >= np.array(grid.shape)):
                    continue
                tdf = window(target.tdf, start, size, np.float32(TRUNCATION_VOXELS))
                labels = window(target.labels, start, size, np.uint8(0))
                if not holds_surface(tdf):
                    continue  # nothing but empty space
                keep = holds_object(labels, tdf) or rng.random() < config.keep_structural_only
                if keep:
                    records.append((start, tdf, labels))
        out.append(_stack_crops(level, records, grid, pair, size))
    return out


def _stack_crops(level, records, grid, pair, size) -> Crops:
    n = len(records)
    coarse = level + 1 < len(pair.grids.levels)
    half = tuple(size // 2)
    starts = np.array([r[0] for r in records], np.int64).reshape(n, 3)
    stack = lambda arrays, shape, dtype: (np.stack(arrays) if arrays else np.zeros((0,) + tuple(shape), dtype))  # noqa: E731
    inputs = [window(grid.tsdf, s, size, np.float32(-TRUNCATION_VOXELS)) for s in starts]
    known = [window(grid.known, s, size, False) for s in starts]
    coarse_tdf = coarse_labels = None
    if coarse:
        parent = pair.targets[level + 1]
        coarse_tdf = stack([window(parent.tdf, s // 2, half, np.float32(TRUNCATION_VOXELS)) for s in starts], half, np.float32)
        coarse_labels = stack([window(parent.labels, s // 2, half, np.uint8(0)) for s in starts], half, np.uint8)
    return Crops(level, stack(inputs, size, np.float32), stack(known, size, bool),
                 stack([r[1] for r in records], size, np.float32), stack([r[2] for r in records], size, np.uint8),
                 coarse_tdf, coarse_labels, starts, grid.origin + starts * grid.voxel_size)
