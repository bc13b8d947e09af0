"""Writing meshes through trimesh: binary PLY, OBJ or GLB, chosen by the file extension."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from reconstruct.errors import InputError
from reconstruct.io import atomic_path

from .mesh import Mesh

MESH_FORMATS = {".ply": "ply", ".obj": "obj", ".glb": "glb"}


def mesh_format(path) -> str:
    """trimesh's file type for ``path``; raises InputError for an unsupported extension."""
    suffix = Path(path).suffix.lower()
    if suffix not in MESH_FORMATS:
        raise InputError(f"{path}: unsupported mesh extension {suffix or '(none)'!r}; "
                         f"expected one of {', '.join(MESH_FORMATS)}")
    return MESH_FORMATS[suffix]


def to_trimesh(mesh: Mesh):
    import trimesh

    colors = None
    if mesh.colors is not None:
        colors = np.concatenate([mesh.colors, np.full((len(mesh.colors), 1), 255, np.uint8)], axis=1)
    return trimesh.Trimesh(mesh.vertices, mesh.faces, vertex_colors=colors, process=False)


def write_mesh(mesh: Mesh, path) -> Path:
    """Write ``mesh`` to ``path`` (format from the extension) under a temporary name, then rename."""
    path = Path(path)
    file_type = mesh_format(path)
    data = to_trimesh(mesh).export(file_type=file_type)
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(data if isinstance(data, bytes) else data.encode())
    return path
