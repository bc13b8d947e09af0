"""Output helpers: every file the toolkit writes appears whole or not at all."""
from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path

import numpy as np

from .errors import InputError


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path beside ``path``; rename it onto ``path`` only if the block succeeds."""
    path = Path(path)
    if not path.parent.is_dir():
        raise InputError(f"{path}: the output folder {path.parent} does not exist")
    tmp = path.with_name(f".{path.name}.partial-{os.getpid()}{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def sidecar(path) -> Path:
    """The JSON written next to an output file: ``room.ply`` -> ``room.ply.json``."""
    path = Path(path)
    return path.with_name(path.name + ".json")


def check_new_outputs(*paths, force: bool = False) -> None:
    """Outputs about to be written: their folder exists, and none is there yet unless ``force``."""
    first = Path(paths[0])
    if not first.parent.is_dir():
        raise InputError(f"{first}: the output folder {first.parent} does not exist")
    for path in paths:
        if Path(path).exists() and not force:
            raise InputError(f"{path}: already exists; pass --force to overwrite it")


def write_json(data, path) -> Path:
    with atomic_path(path) as tmp:
        Path(tmp).write_text(json.dumps(data, indent=2, default=_jsonable) + "\n")
    return Path(path)


def _jsonable(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot write {type(value).__name__} as JSON")


def save_grid(grid, path, world_from_aligned=None) -> Path:
    """A :class:`VoxelGrid` as a compressed ``.npz``: input_tsdf, known, voxel_size, origin,
    world_from_grid (4x4, gravity alignment included), and color/weight when present."""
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
    return write_npz(arrays, path)


def write_npz(arrays: dict, path) -> Path:
    """``arrays`` as a compressed ``.npz`` at ``path``, written under a temporary name and renamed."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:  # a file object: np.savez would append .npz to the temporary name
            np.savez_compressed(f, **arrays)
    return Path(path)


def load_grid(path):
    """Read a grid written by :func:`save_grid`."""
    from .types import VoxelGrid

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
