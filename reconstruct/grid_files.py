"""Fused grids on disk: a :class:`~reconstruct.types.VoxelGrid` as a compressed ``.npz``
(:func:`save_grid`) and back (:func:`load_grid`)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from reconstruct.runtime.errors import InputError
from reconstruct.runtime.outputs import write_npz


def save_grid(grid, path, world_from_aligned=None, extra: dict | None = None) -> Path:
    """A :class:`VoxelGrid` as a compressed ``.npz``: input_tsdf, known, voxel_size, origin,
    world_from_grid (4x4, gravity alignment included), color/weight when present, and the arrays
    of ``extra`` (a completion's prediction on this grid, for one) under their keys."""
    arrays = {
        "input_tsdf": grid.tsdf,
        "known": grid.known,
        "voxel_size": np.float64(grid.voxel_size),
        "origin": grid.origin,
        "world_from_grid": grid.world_from_grid,
    }
    if world_from_aligned is not None:
        arrays["world_from_aligned"] = np.asarray(world_from_aligned)
    if grid.color is not None:
        arrays["color"] = grid.color
    if grid.weight is not None:
        arrays["weight"] = grid.weight
    for name, value in (extra or {}).items():
        if name in arrays:
            raise ValueError(f"save_grid: extra array {name!r} would replace the grid's own")
        arrays[name] = value
    return write_npz(arrays, path)


def load_grid(path):
    """Read a grid written by :func:`save_grid`."""
    from reconstruct.types import VoxelGrid

    path = Path(path)
    try:
        data = np.load(path)
    except (OSError, ValueError) as err:
        raise InputError(f"{path}: not a readable .npz grid ({err})") from None
    missing = {"input_tsdf", "known", "voxel_size", "world_from_grid"} - set(data.files)
    if missing:
        raise InputError(f"{path}: missing arrays {sorted(missing)}; expected a grid written by save_grid")
    m = data["world_from_grid"]
    voxel = float(data["voxel_size"])
    try:
        return VoxelGrid(data["input_tsdf"], data["known"], voxel, m[:3, 3], m[:3, :3] / voxel,
                         data["color"] if "color" in data.files else None,
                         data["weight"] if "weight" in data.files else None)
    except ValueError as err:  # arrays that disagree: the file is not one save_grid wrote
        raise InputError(f"{path}: not a consistent grid ({err})") from None
