"""Training pairs from a real RGB-D sequence, with no ground truth (SG-NN, Dai et al. CVPR 2020):
the fusion of part of its frames is the input, the fusion of all of them the target.

The target at each level is the whole sequence's fusion read as a TDF: the distance in voxels to
its fused surface, truncated at 3, where the sequence observed the voxel (surface or carved free
space), with the observed voxels as its known mask (``target_known``): a loss ignores what no
frame saw, and space that frames saw through stays a negative. Both fusions run through the
toolkit's own fusion (:class:`reconstruct.fusion.TSDFFusion`, carving included) in one
gravity-aligned frame, over the same lattice box (the full fusion's), so input and target voxels
coincide at every level.

A pair's frames are ``PairConfig.segments`` contiguous runs of the trajectory at random places,
``PairConfig.keep`` of the frames in all: a scan that stopped early or skipped a corner. Pair
``i`` of a sequence is a pure function of ``(PairConfig.seed, i)``.

Shards use the layout of :mod:`complete.data.format` (the complete scan's keys), with empty labels
and ``"labels": false`` in their metadata: semantics are not trained from them. Their crops are the
places on a regular grid where the target holds surface that the input lacks.
"""
from __future__ import annotations

import logging
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np

from complete.data.format import CROP_SIZES, TRUNCATION, pack_level, window
from reconstruct.distance import mesh_tdf
from reconstruct.fusion import FusionConfig, TSDFFusion
from reconstruct.runtime.errors import InputError
from reconstruct.types import GridHierarchy, RGBDFrame
from viz.mesh import zero_crossing

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PairConfig:
    """How pairs are cut from a sequence."""

    keep: float = 0.35
    """Share of the sequence's frames fused as the input (SG-NN keeps about a third)."""
    segments: int = 3
    """The input's frames are this many contiguous runs of the trajectory, at random places (0:
    frames drawn one by one at random, which leaves far fewer holes)."""
    pairs: int = 4
    """Pairs per sequence, each from another random subset of its frames."""
    seed: int = 0
    """Seed of the subsets: pair ``i`` is a function of ``(seed, i)``."""
    crop_sizes: tuple = CROP_SIZES
    """Crop size per level, voxels (the procedural data's)."""
    crop_spacing: int = 16
    """Crops start every this many voxels along x and z (finest level; halved per coarser level)."""

    def __post_init__(self):
        if not 0 < self.keep < 1:
            raise InputError(f"keep must be in (0, 1) (the share of frames in the input), got {self.keep}")
        if self.segments < 0 or self.pairs < 1:
            raise InputError(f"segments must be >= 0 and pairs >= 1, got {self.segments} and {self.pairs}")


def subset(n: int, config: PairConfig, index: int) -> np.ndarray:
    """The sorted frame indices of pair ``index`` of an ``n``-frame sequence (at least one)."""
    rng = np.random.default_rng(np.random.SeedSequence([config.seed, 0x5E1F, int(index)]))
    count = max(1, int(round(config.keep * n)))
    if config.segments == 0 or config.segments >= count:
        return np.sort(rng.choice(n, count, replace=False))
    cuts = np.sort(rng.choice(np.arange(1, count), config.segments - 1, replace=False)) if config.segments > 1 else []
    lengths = np.diff(np.concatenate([[0], cuts, [count]])).astype(int)
    gaps = rng.multinomial(n - count, np.ones(config.segments + 1) / (config.segments + 1))
    out, at = [], int(gaps[0])
    for length, gap in zip(lengths, gaps[1:]):
        out.extend(range(at, at + int(length)))
        at += int(length) + int(gap)
    return np.asarray(out, np.int64)


@dataclass
class SequenceFusion:
    """A sequence's full fusion, the box every pair is exported over, and its frames."""

    frames: Sequence[RGBDFrame]
    fusion_config: FusionConfig
    world_from_aligned: np.ndarray
    target: GridHierarchy
    bounds: np.ndarray  #: (2, 3) aligned frame, metres
    skipped: list[int] = field(default_factory=list)  #: frames whose depth was unusable


def fuse_sequence(frames: Sequence[RGBDFrame], world_from_aligned: np.ndarray,
                  fusion_config: FusionConfig | None = None) -> SequenceFusion:
    """Every frame fused (the target) in the gravity-aligned frame ``world_from_aligned``."""
    config = fusion_config or FusionConfig()
    fusion = TSDFFusion(config, world_from_aligned, carve=True)
    skipped = [i for i, frame in enumerate(frames) if not fusion.integrate(frame)]
    if fusion.frames_fused == 0:
        raise InputError(f"no frame of the {len(frames)} had usable depth; no training pair can be made")
    bounds = np.asarray(fusion.export_bounds())
    return SequenceFusion(frames, config, np.asarray(world_from_aligned), fusion.export(bounds=bounds), bounds,
                          skipped)


def fuse_subset(seq: SequenceFusion, indices: np.ndarray) -> GridHierarchy:
    """The frames ``indices`` of ``seq`` fused over its box (the input of a pair)."""
    fusion = TSDFFusion(seq.fusion_config, seq.world_from_aligned, carve=True)
    for i in indices:
        fusion.integrate(seq.frames[int(i)])
    return fusion.export(bounds=seq.bounds)


def target_tdf(grid) -> tuple[np.ndarray, np.ndarray]:
    """A fused grid read as a target: (TDF in voxels, 3 where unobserved; the observed mask).

    The TDF is each observed voxel's Euclidean distance to the fused surface (the zero crossing
    that :func:`viz.mesh.extract_mesh` meshes), truncated at 3: the distance the procedural
    targets hold. It is not the fused ``|TSDF|``: that is the distance along the camera rays,
    longer wherever they meet the surface obliquely.
    """
    known = np.asarray(grid.known, bool)
    observed = known if grid.weight is None else known & (grid.weight > 0)
    vertices, faces = zero_crossing(grid.tsdf.astype(np.float32), observed)
    distance = mesh_tdf(vertices, faces, grid.tsdf.shape, TRUNCATION)
    return np.where(known, distance, np.float32(TRUNCATION)).astype(np.float32), known


def gain_crops(inputs, tdf: np.ndarray, size, spacing: int) -> np.ndarray:
    """Crop starts (even, on a grid every ``spacing`` voxels in x and z, from the floor up) whose
    target holds surface that the input did not observe."""
    shape = np.array(tdf.shape)
    size = np.asarray(size)
    surface = tdf < 1.0
    gained = surface & ~np.asarray(inputs.known, bool)
    starts = []
    for x in range(-(size[0] // 4) // 2 * 2, shape[0] - size[0] // 4, spacing):
        for z in range(-(size[2] // 4) // 2 * 2, shape[2] - size[2] // 4, spacing):
            start = np.array([x, 0, z]) // 2 * 2
            if window(gained, start, size, False).any():
                starts.append(start)
    return np.asarray(starts, np.int64).reshape(-1, 3)


def make_pairs(seq: SequenceFusion, config: PairConfig, indices: Sequence[int] | None = None) -> Iterator[tuple]:
    """``(index, frames, shard arrays, meta)`` of each pair (``indices``, default all of
    ``config.pairs``); the arrays as :func:`complete.data.format.pack_level` packs a level."""
    n = len(seq.frames)
    targets = [target_tdf(g) for g in seq.target.levels]
    for i in (range(config.pairs) if indices is None else indices):
        frames = subset(n, config, i)
        inputs = fuse_subset(seq, frames)
        arrays, crops = {}, []
        for level, (grid, (tdf, known)) in enumerate(zip(inputs.levels, targets)):
            spacing = max(2, config.crop_spacing // 2 ** level)
            starts = gain_crops(grid, tdf, config.crop_sizes[level], spacing)
            crops.append(len(starts))
            arrays.update(pack_level(level, grid, tdf, np.zeros(tdf.shape, np.uint8), starts, known))
        observed = [float(g.known.mean()) for g in inputs.levels]
        meta = {"pair": int(i), "frames": len(frames), "sequence_frames": n, "labels": False,
                "grid_shapes": [list(g.shape) for g in inputs.levels], "crops": crops,
                "input_known": observed, "target_known": [float(k.mean()) for _, k in targets]}
        yield int(i), frames, arrays, meta
