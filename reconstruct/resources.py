"""What a run will need, estimated from the survey before any frame is fused, against what the
machine has: memory (:func:`estimate_memory`, :func:`check_memory`) and room for the outputs
(:func:`check_output_space`).

A run that cannot fit fails in one line before the work, saying the estimate, the limit and the
way out, instead of being killed by the kernel half-way through. Open3D allocates (and zeroes) each
level's whole block pool when the fusion is built, and the dense grids are boxes around the
scene, so both are known from the survey: its surface area sizes the pools
(:func:`reconstruct.fusion.reserved_blocks`), its extent the grids.
"""
from __future__ import annotations

import logging
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from reconstruct.fusion import FusionConfig, block_bytes, reserved_blocks
from reconstruct.runtime.errors import InputError
from reconstruct.runtime.memory import available_memory
from reconstruct.runtime.outputs import check_writable, existing_folder

log = logging.getLogger(__name__)

#: Bytes per voxel of the finest dense grid while the grids are exported: tsdf (float32), known
#: (bool), weight (float32) and colour (3 x uint8) are kept, 12 bytes, and carving the free space
#: takes about 4 more in temporary masks (checked against the peak memory of real runs:
#: ``benchmarks/bench_fusion.py``).
FINEST_GRID_BYTES_PER_VOXEL = 16
#: Bytes per voxel of a coarser level: 9 kept (no colour) and the free-space distances it hands
#: down (float32, and their upsampled copy at the next finer level).
COARSE_GRID_BYTES_PER_VOXEL = 17
#: The completion stage (``complete.network.hierarchy``), per finest voxel, besides its activations: the
#: encoded scan and its padded copy (16), the per-group TDF and class buffers and the merged
#: result (10), and the scene-sized feature maps it keeps when they fit (up to 88 for the ``cpu``
#: preset); the coarser levels add an eighth each. Its activations are bounded by the tiling's
#: budget (half the memory available when a level starts), so they are not counted here
#: (``benchmarks/bench_scale.py`` records the peak memory of whole-scene and tiled completion).
COMPLETION_BYTES_PER_VOXEL = 128
#: The mesh of the finest level's blocks: their tsdf, weight and colour gathered out of Open3D
#: (float32), copied to [x, y, z], then padded with their neighbours' first layers
#: (``viz.mesh.extract_block_mesh``), per voxel of the block pool.
MESH_BYTES_PER_BLOCK_VOXEL = 24
#: A run plans for at most this share of the memory available; the rest is for Python, Open3D,
#: the frames being decoded and what the estimate misses.
MEMORY_SHARE = 0.8
#: A mesh file per voxel face of the surveyed surface (surface area / voxel size^2): a vertex
#: (15 bytes in binary PLY) and two faces (13 bytes each) per voxel face of fused surface, which is
#: several times what the survey's frames see (the HoloLens room: 230 bytes at 4.7 cm, 260 at 2 cm).
MESH_FILE_BYTES_PER_VOXEL_FACE = 320
#: Compressed dense grids on disk, all levels, per finest voxel (unknown space compresses well:
#: the HoloLens room takes 1.0 byte at 4.7 cm, 0.45 at 2 cm).
GRID_FILE_BYTES_PER_VOXEL = 2.0
#: What a completion adds to them, per finest voxel: its float16 TDF and uint8 labels at every
#: level (1 + 1/8 + 1/64 of the finest's voxels), uncompressed as a bound.
PREDICTION_FILE_BYTES_PER_VOXEL = 3.5
#: Whatever the estimate, the output folder must have this much room (the JSON and the snapshot).
MIN_FREE_BYTES = 16 * 2 ** 20


def format_bytes(n: float) -> str:
    for unit, size in (("GB", 2 ** 30), ("MB", 2 ** 20), ("kB", 2 ** 10)):
        if n >= size:
            return f"{n / size:.1f} {unit}"
    return f"{int(n)} B"


@dataclass(frozen=True)
class MemoryEstimate:
    """Bytes a run will hold at its peak, by part."""

    fusion: int  #: Open3D's block pools, every fused level
    mesh: int  #: marching cubes on the finest level's blocks
    grids: int  #: the dense grids of every level while they are exported (0 when none are)
    completion: int  #: the completion stage (0 without a completer)
    grid_shape: tuple[int, int, int]  #: the finest dense grid's shape, voxels

    @property
    def total(self) -> int:
        return self.fusion + self.mesh + self.grids + self.completion

    def describe(self) -> str:
        parts = [f"fusion {format_bytes(self.fusion)}", f"mesh {format_bytes(self.mesh)}"]
        if self.grids:
            parts.append(f"dense grids {format_bytes(self.grids)} ({'x'.join(map(str, self.grid_shape))} voxels)")
        if self.completion:
            parts.append(f"completion {format_bytes(self.completion)}")
        return ", ".join(parts)


def grid_shape(config: FusionConfig, extent_m) -> tuple[int, int, int]:
    """The finest dense grid's shape for a scene ``extent_m`` (3,) metres wide, rounded as
    :meth:`TSDFFusion.export` rounds it (every level nests; one coarsest voxel for the start)."""
    step = 2 ** config.levels  # the finest shape is a multiple of twice the coarsest voxel
    voxels = np.asarray(extent_m, float) / config.voxel_size + 2 ** (config.levels - 1)
    return tuple(int(v) for v in np.ceil(voxels / step) * step)


def estimate_memory(config: FusionConfig, extent_m, surface_area_m2: float, grids: bool,
                    completion: bool = False) -> MemoryEstimate:
    """The memory of a run that fuses with ``config`` a scene ``extent_m`` (3,) metres wide (in the
    aligned frame, padding included) whose survey saw ``surface_area_m2``.

    ``grids``: every level is fused with free-space carving and the dense grids are exported;
    False fuses the finest level alone (``PipelineConfig.grids``). ``completion``: a completer runs.
    """
    levels = range(config.levels if grids else 1)
    fusion = sum(reserved_blocks(config, level, grids, surface_area_m2) * block_bytes(config, level, True)
                 for level in levels)
    pool0 = reserved_blocks(config, 0, grids, surface_area_m2) * config.level_block_resolution(0) ** 3
    shape = grid_shape(config, extent_m)
    finest = int(np.prod(shape, dtype=np.int64))
    dense = 0
    if grids or completion:
        dense = finest * FINEST_GRID_BYTES_PER_VOXEL + sum(
            finest // 8 ** level * COARSE_GRID_BYTES_PER_VOXEL for level in range(1, config.levels))
    return MemoryEstimate(fusion, pool0 * MESH_BYTES_PER_BLOCK_VOXEL, dense,
                          finest * COMPLETION_BYTES_PER_VOXEL if completion else 0, shape)


def check_memory(estimate_at: Callable[[float], MemoryEstimate], voxel_size: float, max_depth: float,
                 available: tuple[int, str] | None = None) -> MemoryEstimate:
    """Raise :class:`InputError` when the run at ``voxel_size`` needs more than ``MEMORY_SHARE`` of
    the memory available (:func:`available_memory` unless given), naming the estimate, the limit and
    the way out: the voxel size that would fit, a smaller max depth, tiled completion. Returns the
    estimate. ``estimate_at(voxel_size)``: the run's estimate at another finest voxel size."""
    estimate = estimate_at(voxel_size)
    available = available if available is not None else available_memory()
    if available is None:
        log.info("memory: estimated %s (%s); the memory available is unknown here",
                 format_bytes(estimate.total), estimate.describe())
        return estimate
    room, source = available
    limit = int(room * MEMORY_SHARE)
    log.info("memory: estimated %s (%s), limit %s", format_bytes(estimate.total), estimate.describe(),
             format_bytes(limit))
    if estimate.total <= limit:
        return estimate
    fits = _fitting_voxel_size(estimate_at, voxel_size, limit)
    ways = [f"a larger --voxel-size ({fits:.3g} m fits)" if fits else "a larger --voxel-size",
            f"a smaller --max-depth (now {max_depth:g} m)"]
    if estimate.completion:
        ways.append("tiled completion")
    raise InputError(f"this run needs about {format_bytes(estimate.total)} of memory ({estimate.describe()}) "
                     f"at {voxel_size:g} m voxels, more than the {format_bytes(limit)} it may use "
                     f"({MEMORY_SHARE:.0%} of {format_bytes(room)} available: {source}); use "
                     + ", ".join(ways[:-1]) + " or " + ways[-1])


#: The largest voxel size FusionConfig accepts, metres: where the search for one that fits stops.
MAX_VOXEL_SIZE = 1.0


def _fitting_voxel_size(estimate_at: Callable[[float], MemoryEstimate], voxel_size: float, limit: int) -> float | None:
    """The smallest voxel size on a 5 % ladder above ``voxel_size`` whose estimate fits ``limit``."""
    for v in voxel_size * 1.05 ** np.arange(1, 200):
        if v > MAX_VOXEL_SIZE:
            break
        if estimate_at(float(v)).total <= limit:
            return float(v)
    return None


def output_bytes(surface_area_m2: float, voxel_size: float, grid: tuple[int, int, int] | None,
                 predicted: bool = False) -> tuple[int, int]:
    """(mesh file, grid files) bytes estimated from the survey; ``grid``: the finest grid's shape,
    None when no grids are written; ``predicted``: the grid files hold a completion's prediction too."""
    mesh = int(surface_area_m2 / voxel_size ** 2 * MESH_FILE_BYTES_PER_VOXEL_FACE)
    per_voxel = GRID_FILE_BYTES_PER_VOXEL + (PREDICTION_FILE_BYTES_PER_VOXEL if predicted else 0.0)
    grids = int(np.prod(grid, dtype=np.int64) * per_voxel) if grid is not None else 0
    return mesh, grids


def check_output_space(needs: dict) -> None:
    """Each output's folder takes a new file and has room for what is written there: ``needs``
    maps output paths to their estimated bytes (at least :data:`MIN_FREE_BYTES` a folder).
    Raises :class:`InputError` naming the folder otherwise."""
    folders: dict[Path, int] = {}
    for path, size in needs.items():
        folder = existing_folder(Path(path))
        folders[folder] = folders.get(folder, 0) + int(size)
    for folder, size in folders.items():
        check_writable(folder)
        needed = max(size, MIN_FREE_BYTES)
        free = shutil.disk_usage(folder).free
        if free < needed:
            raise InputError(f"{folder}: only {format_bytes(free)} free, and the outputs need about "
                             f"{format_bytes(needed)}; free some space or write elsewhere")
