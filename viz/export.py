"""Writing and reading meshes through trimesh: binary PLY, OBJ or GLB, chosen by the file extension.

A completed mesh's per-vertex values travel only in PLY, as vertex properties after the position
and colour ones: ``uchar label`` (class ids of ``semantics.CLASSES``) and ``uchar observed`` (1
where the input saw the surface, 0 where it was completed). OBJ has no place for them, and the
toolkit writes GLB files with geometry and colour alone, so both formats drop them.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from reconstruct.runtime.errors import InputError
from reconstruct.runtime.outputs import atomic_path
from viz.mesh import Mesh

MESH_FORMATS = {".ply": "ply", ".obj": "obj", ".glb": "glb"}


def mesh_format(path) -> str:
    """trimesh's file type for ``path``; raises InputError for an unsupported extension."""
    suffix = Path(path).suffix.lower()
    if suffix not in MESH_FORMATS:
        raise InputError(f"{path}: unsupported mesh extension {suffix or '(none)'!r}; "
                         f"expected one of {', '.join(MESH_FORMATS)}")
    return MESH_FORMATS[suffix]


def to_trimesh(mesh: Mesh, properties: bool = False):
    """A trimesh.Trimesh; ``properties`` also attaches the labels and the observed flags as the
    vertex attributes ``label`` and ``observed`` (uint8), which trimesh's PLY exporter writes as
    vertex properties."""
    import trimesh

    colors = None
    if mesh.colors is not None:
        colors = np.concatenate([mesh.colors, np.full((len(mesh.colors), 1), 255, np.uint8)], axis=1)
    out = trimesh.Trimesh(mesh.vertices, mesh.faces, vertex_colors=colors, process=False)
    if properties and mesh.labels is not None:
        out.vertex_attributes["label"] = mesh.labels.astype(np.uint8)
    if properties and mesh.observed is not None:
        out.vertex_attributes["observed"] = mesh.observed.astype(np.uint8)
    return out


def write_mesh(mesh: Mesh, path) -> Path:
    """Write ``mesh`` to ``path`` (format from the extension) under a temporary name, then rename.

    PLY files carry ``mesh.labels`` and ``mesh.observed`` as the vertex properties ``label`` and
    ``observed``; other formats drop them.
    """
    path = Path(path)
    file_type = mesh_format(path)
    data = to_trimesh(mesh, properties=file_type == "ply").export(file_type=file_type)
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(data if isinstance(data, bytes) else data.encode())
    return path


def read_mesh(path) -> Mesh:
    """A mesh written by :func:`write_mesh` (or any triangle mesh trimesh reads), vertex order kept.

    Colours come from per-vertex colours when the file has them; labels and observed flags from
    the PLY vertex properties ``label`` and ``observed``. Raises InputError for a missing,
    unreadable or face-less file, labels outside the label set, or observed flags other than 0
    and 1.
    """
    import trimesh

    from semantics.labels import NUM_CLASSES

    path = Path(path)
    file_type = mesh_format(path)
    if not path.is_file():
        raise InputError(f"{path}: no such mesh file")
    try:
        loaded = trimesh.load(path, file_type=file_type, process=False, force="mesh")
    except Exception as err:  # trimesh raises many types for malformed files
        raise InputError(f"{path}: cannot read it as a {file_type.upper()} mesh ({err})") from None
    faces = np.asarray(getattr(loaded, "faces", np.zeros((0, 3))))
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
        raise InputError(f"{path}: has no triangles; expected a triangle mesh, got "
                         f"{type(loaded).__name__} with {len(faces)} faces")
    vertices = np.asarray(loaded.vertices, dtype=np.float32)
    colors = None
    visual = getattr(loaded, "visual", None)
    if visual is not None and visual.kind == "vertex":
        colors = np.asarray(visual.vertex_colors)[:, :3].astype(np.uint8)
    labels = observed = None
    if file_type == "ply":
        raw = loaded.metadata.get("_ply_raw", {}).get("vertex", {}).get("data")
        names = (raw.dtype.names or ()) if raw is not None else ()
        if "label" in names:
            values = _vertex_property(raw, "label", len(vertices), path)
            if len(values) and (values.min() < 0 or values.max() >= NUM_CLASSES):
                raise InputError(f"{path}: vertex labels must be class ids in [0, {NUM_CLASSES - 1}], "
                                 f"got values in [{values.min()}, {values.max()}]")
            labels = values.astype(np.uint8)
        if "observed" in names:
            values = _vertex_property(raw, "observed", len(vertices), path)
            if len(values) and not np.isin(values, (0, 1)).all():
                raise InputError(f"{path}: the vertex property 'observed' must be 0 (completed) or 1 (observed), "
                                 f"got values in [{values.min()}, {values.max()}]")
            observed = values.astype(bool)
    return Mesh(vertices, faces.astype(np.int32), colors, labels, observed)


def _vertex_property(raw, name: str, n_vertices: int, path) -> np.ndarray:
    values = np.asarray(raw[name]).reshape(-1)
    if len(values) != n_vertices:
        raise InputError(f"{path}: {len(values)} values of the vertex property {name!r} for {n_vertices} vertices")
    return values
