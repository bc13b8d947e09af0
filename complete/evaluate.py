"""Evaluation of scene completion on ``sc-datagen`` splits (Dai et al. 2018, Sec. 6, Tables 1 and 3).

Two steps, so that any method (ours, the uncompleted input, later baselines) is scored by one code
path: :func:`produce` writes a method's predictions for every shard of a split into a
**prediction folder** (``sc-complete``), and :func:`evaluate` scores such a folder against the
shards' targets and the scenes' complete meshes (``sc-eval``).

Prediction folder (format :data:`PREDICTION_FORMAT`)::

    PRED/prediction.json    method, weights, git commit, data folder, its seed and split, per-scene
                            seconds and mesh faces (see :func:`produce`)
    PRED/scene-NNNNNN.npz   per shard of the split: ``tdf`` (X, Y, Z) float16 voxels in [0, 3] and
                            ``labels`` (X, Y, Z) uint8 class ids, on the shard's level-0 grid
    PRED/scene-NNNNNN.ply   optional: the output mesh in the scene's world frame (the shard's
                            frame, y up), metres, with a ``label`` vertex property

**Methods** are entries of :data:`METHODS`: a :class:`Method` names a factory that receives the
run's :class:`MethodOptions` once (to load weights, say) and returns a function from a shard's
arrays (the members of :mod:`complete.format`, every level) to a :class:`Prediction`. Registered:
``ours`` (the network, every level, on the whole scene), ``input`` (the uncompleted scan),
``poisson`` (screened Poisson reconstruction of the fused input, :func:`_make_poisson`) and
``blockwise`` (the network on independent blocks without context, :func:`complete_blockwise`).
To add one, write

.. code-block:: python

    def make_mine(options: MethodOptions):
        def run(arrays: dict) -> Prediction:
            grid = level_grid(arrays, 0)                   # the input scan at level 0 (a VoxelGrid)
            vertices, faces = ...                          # a surface, in the grid's voxel coordinates
            tdf = mesh_tdf(vertices, faces, grid.shape)    # voxels to it from each centre, truncated at 3
            labels = np.zeros(grid.shape, np.uint8)
            return Prediction(tdf, labels, completion_mesh(tdf, labels, grid) if options.mesh else None)
        return run

    register(Method("mine", make_mine, "what it is, for --help"))

in a module that the CLI imports (here, or :mod:`complete.eval_cli`); ``sc-complete --method
mine`` then offers it, and ``sc-eval`` scores it like any other.

Metrics (pooled over all scenes by summing, then dividing; and per scene):

* TDF L1 in voxels on the level-0 grid, both TDFs truncated at 3 voxels, over the regions entire,
  predicted surface, target surface and unknown (:mod:`complete.metrics`; a voxel is surface where
  its TDF is below :data:`complete.net.SURFACE_VOXELS` = 1.5 voxels), for the prediction and for
  the uncompleted input (:func:`complete.metrics.input_tdf`) as a reference;
* semantic per-class accuracy and IoU with class averages on the vis and int voxel sets
  (:func:`semantics.metrics.semantic_masks`);
* when the folder has meshes: accuracy, completeness, Chamfer distance, precision, recall and
  F-score at 5 cm against the **complete mesh**, the procedural scene's exact geometry regenerated
  from the shard's seed (:func:`complete_mesh`): points are sampled on both meshes, those inside
  the level-0 grid's bounds kept, and each one's exact distance to the other mesh is measured.
"""
from __future__ import annotations

import json
import math
import subprocess
import sys
import time
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from reconstruct.errors import InputError
from reconstruct.io import atomic_path, make_output_folder, outputs_together, write_json, write_npz
from reconstruct.types import VoxelGrid
from semantics.labels import CLASSES, NUM_CLASSES
from semantics.metrics import SEMANTIC_SETS, semantic_confusions, summary

from .format import FORMAT_VERSION, TRUNCATION, VOLUME_KEYS, key
from .metrics import REGIONS, MeshSums, distance_sums, input_tdf, inside_box, l1_sums, mesh_area, sample_surface
from .net import SURFACE_VOXELS

if TYPE_CHECKING:  # viz imports scikit-image and trimesh: only for the annotation
    from viz.mesh import Mesh

#: Version of the prediction folder's layout; folders of another version are refused.
PREDICTION_FORMAT = 1
PREDICTION_JSON = "prediction.json"
#: F-score threshold of the mesh metrics, metres.
MESH_THRESHOLD = 0.05
#: Points sampled per square metre of each mesh (about 3 cm apart). Their distances to the other
#: mesh are exact (point to triangle), so the density sets only the metrics' sampling noise: the
#: means of two scenes changed by under 1% (0.5 mm) between 250 and 4000 per m^2.
MESH_DENSITY = 1000.0
#: At most this many points per mesh (a noisy output can have a huge area).
MESH_MAX_SAMPLES = 2_000_000
#: A point on the complete mesh has a voxel centre within half a voxel diagonal (sqrt(3) / 2), so
#: the shard's target TDF there is at most this (plus float16 rounding) if the scene is the same.
SCENE_MATCH_VOXELS = math.sqrt(3) / 2 + 0.01
#: Share of sampled complete-mesh points that must meet :data:`SCENE_MATCH_VOXELS`.
SCENE_MATCH_SHARE = 0.99


# -- the split ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Split:
    """A dataset folder's manifest and its shards, checked to be there."""

    root: Path
    manifest: dict
    #: The hierarchy level that is evaluated, seen as level 0: :meth:`load` serves the shard's level
    #: ``level + l`` as level ``l``, so every method and metric runs unchanged on a coarser level
    #: (the ablations at 9.4 cm, ``sc-complete --level 1``).
    level: int = 0

    @property
    def shards(self) -> list[dict]:
        """Per scene, the manifest's record (``file``, ``seed``, ...)."""
        return self.manifest["shards"]

    @property
    def levels(self) -> int:
        """Levels from :attr:`level` up to the coarsest."""
        return len(self.manifest["counts"]["crops"]) - self.level

    def load(self, shard: dict, levels: int | None = None) -> dict:
        """The shard's volumes, origins and voxel sizes of its first ``levels`` levels (all), from
        :attr:`level` on, keyed as levels 0, 1, ..."""
        from .data import load_shard

        names = list(VOLUME_KEYS) + ["origin", "voxel_size"]
        wanted = {key(lv + self.level, n): key(lv, n) for lv in range(self.levels if levels is None else levels)
                  for n in names}
        path = self.root / shard["file"]
        arrays = load_shard(path, list(wanted))
        missing = sorted(set(wanted) - set(arrays))
        if missing:
            raise InputError(f"{path}: lacks {', '.join(missing)}; expected a format {FORMAT_VERSION} shard")
        return {wanted[k]: v for k, v in arrays.items()}


def read_split(root, level: int = 0) -> Split:
    """The sc-datagen folder ``root``: its manifest (format checked) and every shard it lists,
    evaluated at hierarchy ``level`` (see :attr:`Split.level`)."""
    from .data import read_manifest

    root = Path(root)
    if not root.is_dir():
        raise InputError(f"{root}: no such folder (expected a dataset folder written by sc-datagen)")
    manifest = read_manifest(root)
    if not manifest.get("shards"):
        raise InputError(f"{root / 'manifest.json'}: lists no scenes")
    for shard in manifest["shards"]:
        if not (root / shard["file"]).is_file():
            raise InputError(f"{root / shard['file']}: listed in manifest.json but missing")
    levels = len(manifest["counts"]["crops"])
    if not 0 <= level < levels:
        raise InputError(f"{root}: holds levels 0..{levels - 1}; cannot evaluate level {level}")
    return Split(root, manifest, level)


def level_grid(arrays: dict, level: int = 0) -> VoxelGrid:
    """A shard's input scan at ``level`` as a :class:`VoxelGrid` (scene frame: y up, axes the
    identity; no colour or weight)."""
    return VoxelGrid(arrays[key(level, "input_tsdf")].astype(np.float32), arrays[key(level, "known")].astype(bool),
                     float(arrays[key(level, "voxel_size")]), np.asarray(arrays[key(level, "origin")], np.float64))


def grid_bounds(arrays: dict, level: int = 0) -> np.ndarray:
    """(2, 3) min and max corner, metres, of the space the level's voxels cover."""
    vs = float(arrays[key(level, "voxel_size")])
    origin = np.asarray(arrays[key(level, "origin")], np.float64)
    shape = np.array(arrays[key(level, "known")].shape)
    return np.stack([origin - vs / 2, origin + (shape - 0.5) * vs])


# -- methods -----------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Prediction:
    """A method's output for one scene."""

    tdf: np.ndarray  #: (X, Y, Z) float32 voxels in [0, 3] on the shard's level-0 grid
    labels: np.ndarray  #: (X, Y, Z) uint8 class ids (``semantics.CLASSES``)
    mesh: "Mesh | None" = None  #: the output mesh in the scene's world frame, metres, or None
    info: dict = field(default_factory=dict)  #: method-specific numbers for prediction.json


@dataclass(frozen=True)
class MethodOptions:
    """What a run of ``sc-complete`` hands every method."""

    weights: Path | None = None
    """Folder of trained weights (``level0.safetensors`` + ``level0.json``, ...), for learned methods."""
    device: str = "cpu"
    """torch device for learned methods."""
    mesh: bool = True
    """Also make the output mesh."""
    level: int = 0
    """The hierarchy level predicted (and evaluated): 0 = 4.7 cm; the split serves it as level 0."""


MethodRun = Callable[[dict], Prediction]


@dataclass(frozen=True)
class Method:
    """A completion method that ``sc-complete --method NAME`` runs on every shard."""

    name: str
    make: Callable[[MethodOptions], MethodRun]
    """Called once per run with the options (weights resolved); returns shard arrays -> Prediction."""
    description: str = ""
    uses_weights: bool = False
    """Needs :attr:`MethodOptions.weights` (default: the shipped weights, :mod:`complete.shipped`;
    without them ``--weights`` is required)."""


#: Every method by name (see the module docstring to add one).
METHODS: dict[str, Method] = {}


def register(method: Method) -> Method:
    """Add ``method`` to :data:`METHODS`."""
    if method.name in METHODS:
        raise ValueError(f"a method named {method.name!r} is registered already")
    METHODS[method.name] = method
    return method


def completion_mesh(tdf: np.ndarray, labels: np.ndarray, grid: VoxelGrid, iso_level: float = 1.0):
    """The completed surface as the pipeline extracts it (:func:`viz.mesh.extract_completion_mesh`
    with the pipeline's default mesh settings), in the grid's world frame."""
    from viz.mesh import extract_completion_mesh

    from .pipeline import PipelineConfig
    from .types import CompletionResult

    return extract_completion_mesh(CompletionResult(np.asarray(tdf, np.float32), labels, grid, iso_level),
                                   PipelineConfig().mesh)


def _make_input(options: MethodOptions) -> MethodRun:
    from viz.mesh import extract_mesh

    from .pipeline import PipelineConfig

    def run(arrays: dict) -> Prediction:
        grid = level_grid(arrays, 0)
        tdf = input_tdf(grid.tsdf, grid.known)
        # the fused surface, as sc-reconstruct meshes a scan without completion (observed = known)
        mesh = extract_mesh(grid, PipelineConfig().mesh) if options.mesh else None
        return Prediction(tdf, np.zeros(tdf.shape, np.uint8), mesh)

    return run


def _load_model(options: MethodOptions):
    """The :class:`complete.model.ScanComplete` of ``options.weights``: its levels from the
    evaluated one (``options.level``) up."""
    from reconstruct.errors import CheckpointError

    from .model import ScanComplete
    from .weights import model_levels

    found = model_levels(options.weights)
    if options.level not in found:
        raise CheckpointError(f"{options.weights}: holds levels {found}; evaluating level {options.level} needs its weights")
    return ScanComplete.load(options.weights, device=options.device,
                             levels=[lv for lv in found if lv >= options.level])


def _check_levels(model, arrays: dict) -> None:
    levels = sum(1 for lv in range(model.levels) if key(lv, "input_tsdf") in arrays)
    if levels < model.levels:
        raise InputError(f"the model has {model.levels} hierarchy levels, but the shard's input only {levels}")


def _make_ours(options: MethodOptions) -> MethodRun:
    from .format import encode_scan

    model = _load_model(options)

    def run(arrays: dict) -> Prediction:
        _check_levels(model, arrays)
        scans = [encode_scan(arrays[key(lv, "input_tsdf")], arrays[key(lv, "known")]) for lv in range(model.levels)]
        results = model.complete_levels(scans)
        tdf, labels, _ = results[0]
        mesh = completion_mesh(tdf, labels, level_grid(arrays, 0)) if options.mesh else None
        return Prediction(tdf, labels.astype(np.uint8), mesh,
                          {"level_seconds": [round(s, 3) for _, _, s in results]})

    return run


register(Method("ours", _make_ours, "ScanComplete, every level coarse to fine, on the shard's input volumes",
                uses_weights=True))
register(Method("input", _make_input,
                "the uncompleted input scan read as a TDF (labels empty); mesh: the fused surface"))


# -- baselines (issue 13, item 2) --------------------------------------------------------------------
#: Poisson: the octree's cube is this many times the samples' bounding cube (Open3D's default).
POISSON_SCALE = 1.1
#: Poisson: the share of the reconstructed vertices with the lowest density (Open3D's estimate of
#: how many samples support a vertex) that is trimmed away, chosen on the val split (see
#: :func:`_make_poisson`).
POISSON_TRIM = 0.02
#: Block-wise completion's level-0 block, voxels (x, y, z; y up): the paper's 3D-EPN blocks of
#: 32 x 32 x 64 voxels with the long axis vertical (Dai et al. 2018, appendix), in our axes.
BLOCK_VOXELS = (32, 64, 32)


def poisson_depth(extent_voxels: float, scale: float = POISSON_SCALE) -> int:
    """The octree depth of a Poisson reconstruction whose samples span ``extent_voxels`` voxels
    (their bounding cube's side): the smallest whose finest cell, ``scale * extent / 2^depth``,
    is at most a voxel (so between half a voxel and a voxel)."""
    return max(1, math.ceil(math.log2(max(scale * float(extent_voxels), 1.0))))


def oriented_points(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) float64 vertices used by ``faces`` and (N, 3) unit normals, each the area-weighted
    mean of its faces' normals. The toolkit's meshes wind counter-clockwise seen from free space
    (:class:`viz.mesh.Mesh`), so the normals point into free space, as Poisson reconstruction
    wants them (towards the outside of the indicator function's solid)."""
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    face_normals = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])  # length: twice the area
    normals = np.zeros_like(v)
    for corner in range(3):
        np.add.at(normals, f[:, corner], face_normals)
    length = np.linalg.norm(normals, axis=1)
    keep = length > 1e-12  # unused vertices, and those whose faces cancel out
    return v[keep], normals[keep] / length[keep, None]


@dataclass(frozen=True, eq=False)
class PoissonSurface:
    """A screened Poisson reconstruction (:func:`poisson_reconstruct`), or what its density trim
    and clip kept of one (:meth:`trimmed`)."""

    vertices: np.ndarray  #: (V, 3) float64, the samples' units and frame
    faces: np.ndarray  #: (T, 3) int64
    densities: np.ndarray  #: (V,) float64 Open3D's density per vertex: low where few samples support it
    depth: int  #: octree depth
    vertices_untrimmed: int  #: vertices Poisson made, before any trim or clip

    def trimmed(self, trim: float = POISSON_TRIM, bounds: np.ndarray | None = None) -> "PoissonSurface":
        """The **density trim**: without the vertices whose density is below its ``trim`` quantile,
        nor those outside ``bounds`` ((2, 3) min and max corner; None: no clip), nor their faces.
        Poisson closes the surface everywhere; its surface far from any sample, where the octree
        stayed shallow, is the low-density part: spurious sheets, but also the lids over holes."""
        if not 0 <= trim < 1:
            raise ValueError(f"the density trim is a quantile in [0, 1), got {trim}")
        keep = np.ones(len(self.vertices), bool)
        if trim > 0 and len(self.densities):
            keep &= self.densities >= np.quantile(self.densities, trim)
        if bounds is not None:
            keep &= inside_box(self.vertices, bounds)
        faces = self.faces[keep[self.faces].all(axis=1)]
        used = np.zeros(len(self.vertices), bool)
        used[faces] = True
        remap = np.cumsum(used) - 1
        return PoissonSurface(self.vertices[used], remap[faces], self.densities[used], self.depth,
                              self.vertices_untrimmed)


def poisson_reconstruct(points: np.ndarray, normals: np.ndarray, depth: int, scale: float = POISSON_SCALE,
                        threads: int = -1) -> PoissonSurface:
    """Open3D's screened Poisson surface reconstruction (Kazhdan and Hoppe 2013) of (N, 3) ``points``
    with (N, 3) outward ``normals`` at octree ``depth``, untrimmed; Open3D's defaults otherwise
    (point weight 2, 1.5 samples per node). ``threads`` -1: Open3D's default (OpenMP's)."""
    import open3d as o3d

    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, np.float64)))
    cloud.normals = o3d.utility.Vector3dVector(np.asarray(normals, np.float64))
    mesh, densities = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(
        cloud, depth=int(depth), scale=float(scale), n_threads=int(threads))
    vertices = np.asarray(mesh.vertices)
    return PoissonSurface(vertices, np.asarray(mesh.triangles, np.int64), np.asarray(densities), int(depth),
                          len(vertices))


def mesh_tdf(vertices: np.ndarray, faces: np.ndarray, shape, truncation: float = TRUNCATION,
             chunk: int = 1 << 20, threads: int = 0) -> np.ndarray:
    """(X, Y, Z) float32 TDF of a mesh given in **voxel coordinates** (voxel centres at integers):
    the exact distance from each voxel centre to the nearest triangle (:func:`surface_distance`'s
    closest-point queries), truncated at ``truncation``.

    Only voxels that can be nearer than ``truncation`` are queried: those within ``truncation``
    plus the mesh's longest edge (a bound on how far a point of a triangle lies from its nearest
    vertex) plus half a voxel, in each axis, of a vertex's voxel (its nearest voxel in the grid,
    for vertices outside it); the rest are ``truncation``. Tested against querying every voxel."""
    from scipy.ndimage import maximum_filter

    from reconstruct.synthetic import Scene, SceneRaycaster

    shape = tuple(int(s) for s in shape)
    tdf = np.full(shape, np.float32(truncation))
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    if len(f) == 0:
        return tdf
    edges = np.concatenate([v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 1]], v[f[:, 0]] - v[f[:, 2]]])
    reach = math.ceil(truncation + float(np.linalg.norm(edges, axis=1).max()) + 0.5)
    # clipping a vertex to the grid moves it no farther from any voxel, in each axis
    seeds = np.zeros(shape, np.uint8)
    ijk = np.rint(np.clip(v[np.unique(f)], 0, np.array(shape) - 1)).astype(np.int64)
    seeds[tuple(ijk.T)] = 1
    band = maximum_filter(seeds, size=2 * reach + 1, mode="constant").astype(bool)
    n = len(f)
    scene = Scene([v], [f], [np.zeros((n, 3))], [np.zeros(n, np.int64)])
    raycaster = SceneRaycaster(scene, threads=threads)
    queries = np.argwhere(band)
    out = np.empty(len(queries), np.float32)
    for start in range(0, len(queries), chunk):
        part = queries[start:start + chunk].astype(np.float32)
        out[start:start + chunk] = raycaster.nearest_surface(part)[0]
    tdf[tuple(queries.T)] = np.minimum(out, truncation)
    return tdf


def _make_poisson(options: MethodOptions) -> MethodRun:
    """Screened Poisson surface reconstruction of the fused input, as a TDF.

    Per shard: the level-0 input's fused surface (:func:`viz.mesh.extract_mesh` with the
    pipeline's mesh settings), in voxel coordinates, its vertices with area-weighted normals
    pointing into free space (:func:`oriented_points`); Open3D's screened Poisson reconstruction
    of them (:func:`poisson_reconstruct`) at the smallest octree depth whose finest cell is at
    most a voxel (:func:`poisson_depth`: depth 8 or 9 on the val scenes, 136-272 voxels wide,
    cells of 0.52-0.69 voxels), with Open3D's defaults otherwise (scale 1.1, point weight 2, 1.5
    samples per node); the **density trim** of the :data:`POISSON_TRIM` = 2% lowest-density
    vertices and a clip to the level-0 grid's bounds (:meth:`PoissonSurface.trimmed`); then the
    TDF on the level-0 grid, the exact distance from each voxel centre to that surface in voxels,
    truncated at 3 (:func:`mesh_tdf`), meshed as ours is (:func:`completion_mesh`). Labels: all 0
    (empty), since Poisson has no semantics. A scan with no fused surface gives 3 everywhere.

    The trim was chosen on the val split, never on test: the 3 val scenes of ``data/val`` (seed 1),
    by the lowest entire-volume TDF L1, pooled (``benchmarks/poisson_trim.py``, which wrote
    ``benchmarks/results/poisson-trim.json``; mesh: the TDF's mesh against the complete mesh)::

        trim      L1 entire  L1 unknown  L1 target surface  F@5cm   accuracy  completeness
        input     0.532      0.736       1.718              -       -         -
        0         0.457      0.699       1.346              54.4%   7.63 cm   19.55 cm
        0.01      0.442      0.677       1.385              54.8%   5.19 cm   22.20 cm
        0.02      0.440      0.676       1.409              54.4%   4.76 cm   23.80 cm   (chosen)
        0.03      0.441      0.678       1.424              54.0%   4.61 cm   24.85 cm
        0.05      0.445      0.686       1.448              53.3%   4.49 cm   26.22 cm
        0.1       0.464      0.701       1.516              51.2%   4.36 cm   28.70 cm
        0.2       0.511      0.711       1.669              45.0%   4.21 cm   33.84 cm
        0.3       0.537      0.716       1.757              40.8%   4.15 cm   37.66 cm

    Trimming more removes spurious sheets in unknown space (accuracy improves) but also the lids
    Poisson spans over holes (completeness and the target-surface L1 worsen).
    """
    def run(arrays: dict) -> Prediction:
        grid = level_grid(arrays, 0)
        tdf, info = poisson_tdf(grid)
        labels = np.zeros(grid.shape, np.uint8)
        mesh = completion_mesh(tdf, labels, grid) if options.mesh else None
        return Prediction(tdf, labels, mesh, info)

    return run


def poisson_tdf(grid: VoxelGrid, mesh_config=None, trim: float = POISSON_TRIM,
                threads: int = -1) -> tuple[np.ndarray, dict]:
    """The Poisson baseline's (X, Y, Z) float32 TDF of a scan's level-0 ``grid`` (see
    :func:`_make_poisson`; ``mesh_config`` None: the pipeline's), and what prediction.json records
    of it: the octree depth, the oriented points, and Poisson's vertices before and after the trim
    and the clip."""
    from viz.mesh import extract_mesh

    if mesh_config is None:
        from .pipeline import PipelineConfig

        mesh_config = PipelineConfig().mesh
    fused = extract_mesh(grid, mesh_config)
    points, normals = oriented_points(grid.world_to_voxel(fused.vertices), fused.faces)
    info = {"points": len(points), "trim": trim}
    if len(points) == 0:
        return np.full(grid.shape, TRUNCATION, np.float32), info
    depth = poisson_depth(float(np.ptp(points, axis=0).max()))
    bounds = np.stack([np.full(3, -0.5), np.array(grid.shape) - 0.5])  # the voxels' extent
    surface = poisson_reconstruct(points, normals, depth, threads=threads).trimmed(trim, bounds)
    info.update(depth=depth, poisson_vertices=surface.vertices_untrimmed, vertices=len(surface.vertices))
    return mesh_tdf(surface.vertices, surface.faces, grid.shape, threads=max(threads, 0)), info


def block_starts(shape, block=BLOCK_VOXELS):
    """Level-0 start voxel of each block that tiles a grid of ``shape`` (the last ones overhang)."""
    return [tuple(int(s) for s in start) for start in
            np.stack(np.meshgrid(*(range(0, n, b) for n, b in zip(shape, block)), indexing="ij"), -1).reshape(-1, 3)]


def complete_blockwise(model, arrays: dict, block=BLOCK_VOXELS) -> tuple[np.ndarray, np.ndarray, dict]:
    """The 3D-EPN-style block-wise completion of a shard: ``model`` (a :class:`complete.model.ScanComplete`
    from level 0, every level) run on each block of ``block`` level-0 voxels alone, with no
    surrounding context (Dai et al. 2018, appendix): level ``l`` reads the block's
    ``block / 2^l`` sub-volume of the shard's level-``l`` input, unknown where the block overhangs
    the scene, and the level-0 outputs are tiled back. Returns the (X, Y, Z) TDF (float32) and labels
    (uint8) of the level-0 grid and ``{"blocks", "block_voxels", "level_seconds"}``."""
    from .format import FILL, encode_scan, window

    factor = 2 ** model.levels  # each level's block must split into whole cells of 2x2x2 voxels
    if any(b % factor for b in block):
        raise ValueError(f"a block of {tuple(block)} voxels does not halve into whole cells at each of "
                         f"{model.levels} levels; each side must be a multiple of {factor}")
    shape = arrays[key(0, "known")].shape
    tdf = np.empty(shape, np.float32)
    labels = np.empty(shape, np.uint8)
    seconds = [0.0] * model.levels
    starts = block_starts(shape, block)
    for start in starts:
        scans = []
        for lv in range(model.levels):
            s, size = [a // 2 ** lv for a in start], [b // 2 ** lv for b in block]
            scans.append(encode_scan(window(arrays[key(lv, "input_tsdf")], s, size, FILL["input_tsdf"]),
                                     window(arrays[key(lv, "known")], s, size, FILL["known"])))
        results = model.complete_levels(scans)
        inside = tuple(slice(a, min(a + b, n)) for a, b, n in zip(start, block, shape))
        local = tuple(slice(0, r.stop - r.start) for r in inside)
        tdf[inside] = results[0][0][local]
        labels[inside] = results[0][1][local]
        for lv, (_, _, t) in enumerate(results):
            seconds[lv] += t
    return tdf, labels, {"blocks": len(starts), "block_voxels": list(block),
                         "level_seconds": [round(s, 3) for s in seconds]}


def _make_blockwise(options: MethodOptions) -> MethodRun:
    """The network of ``options.weights``, every level, on independent blocks of
    :data:`BLOCK_VOXELS` (:func:`complete_blockwise`); labels: the network's; meshed as ours."""
    model = _load_model(options)

    def run(arrays: dict) -> Prediction:
        _check_levels(model, arrays)
        tdf, labels, info = complete_blockwise(model, arrays)
        mesh = completion_mesh(tdf, labels, level_grid(arrays, 0)) if options.mesh else None
        return Prediction(tdf, labels, mesh, info)

    return run



register(Method("poisson", _make_poisson,
                f"screened Poisson reconstruction (Open3D) of the fused level-0 surface, octree cells of at most a "
                f"voxel, the {POISSON_TRIM:.0%} lowest-density vertices trimmed, read as a TDF (labels empty)"))
register(Method("blockwise", _make_blockwise,
                f"3D-EPN-style: the network, every level, on independent {'x'.join(map(str, BLOCK_VOXELS))} "
                f"blocks with no surrounding context", uses_weights=True))


def git_commit() -> str | None:
    """The checkout's commit (with ``+dirty`` when tracked files changed), or None outside one."""
    root = Path(__file__).resolve().parents[1]
    if not (root / ".git").exists():
        return None
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return head + ("+dirty" if dirty else "")


def _progress_bar(items, desc: str, progress: bool | None):
    from tqdm import tqdm

    return tqdm(items, desc=desc, unit="scene", file=sys.stderr, dynamic_ncols=True,
                disable=(not sys.stderr.isatty()) if progress is None else not progress)


def _check_prediction(pred: Prediction, shape, name: str, method: str) -> None:
    if pred.tdf.shape != tuple(shape) or pred.labels.shape != tuple(shape):
        raise ValueError(f"method {method!r} on {name}: tdf {pred.tdf.shape} and labels {pred.labels.shape} must "
                         f"have the shard's level-0 shape {tuple(shape)}")


def produce(data, out, method: str = "ours", options: MethodOptions | None = None, force: bool = False,
            progress: bool | None = None) -> dict:
    """Run ``method`` on every shard of the split ``data`` and write the prediction folder ``out``
    (see the module docstring); returns what ``prediction.json`` holds.

    The folder's files appear together when every scene is done (:func:`reconstruct.io.outputs_together`):
    an interrupted run leaves nothing. ``out`` must be new or empty unless ``force``."""
    options = options or MethodOptions()
    if method not in METHODS:
        raise InputError(f"unknown method {method!r}; expected one of {', '.join(METHODS)}")
    entry = METHODS[method]
    split = read_split(data, options.level)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: --out must be a folder, and this is a file")
    if out.is_dir() and any(out.iterdir()) and not force:
        raise InputError(f"{out}: already holds files; pass --force to overwrite the predictions there")
    weights = None
    if entry.uses_weights:
        from .shipped import shipped_weights

        weights = Path(options.weights) if options.weights is not None else shipped_weights()
        if weights is None:
            raise InputError(f"--method {method} needs --weights DIR (a folder of level0-2.safetensors + .json as "
                             f"sc-train writes); no trained weights ship with this installation")
    options = MethodOptions(weights, options.device, options.mesh, options.level)
    run = entry.make(options)  # loads the weights: bad ones fail before any scene is completed
    record = {
        "format_version": PREDICTION_FORMAT, "method": method, "description": entry.description,
        "weights": str(weights.resolve()) if weights is not None else None, "device": options.device,
        "commit": git_commit(), "data": str(split.root.resolve()), "data_seed": split.manifest.get("seed"),
        "split": split.manifest.get("split"), "data_code_version": split.manifest.get("code_version"),
        "mesh": options.mesh, "level": options.level, "scenes": {},
    }
    with outputs_together():
        make_output_folder(out)
        for shard in _progress_bar(split.shards, f"sc-complete {method}", progress):
            arrays = split.load(shard)
            shape = arrays[key(0, "known")].shape
            t = time.perf_counter()
            pred = run(arrays)
            seconds = time.perf_counter() - t
            _check_prediction(pred, shape, shard["file"], method)
            tdf = np.clip(np.asarray(pred.tdf, np.float32), 0, TRUNCATION)
            write_npz({"tdf": tdf.astype(np.float16), "labels": np.asarray(pred.labels, np.uint8)}, out / shard["file"])
            faces = None
            if options.mesh:
                faces = 0 if pred.mesh is None else len(pred.mesh.faces)
                if faces:
                    from viz.export import write_mesh

                    write_mesh(pred.mesh, (out / shard["file"]).with_suffix(".ply"))
            record["scenes"][shard["file"]] = dict({"seed": shard["seed"], "seconds": round(seconds, 3),
                                                    "mesh_faces": faces}, **pred.info)
        record["seconds_total"] = round(sum(s["seconds"] for s in record["scenes"].values()), 3)
        write_json(record, out / PREDICTION_JSON)
    return record


# -- the complete mesh -------------------------------------------------------------------------------
def scene_config(manifest: dict):
    """The :class:`complete.synth.scene.SceneConfig` that a dataset's scenes were drawn with."""
    from .synth.scene import SceneConfig

    try:
        fields = manifest["config"]["scene"]
        return SceneConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in fields.items()})
    except (KeyError, TypeError) as err:
        raise InputError(f"manifest.json: no usable scene config ({err}); expected a manifest written by "
                         f"sc-datagen") from None


def complete_mesh(seed: int, config, arrays: dict, path) -> tuple[np.ndarray, np.ndarray]:
    """The complete mesh of a shard: the procedural scene of ``seed`` (the manifest's per-shard
    ``seed``, which :func:`complete.synth.pairs.make_pair` generated the scene from) drawn with
    ``config``, as (V, 3) float32 metres and (T, 3) faces in the scene's frame (the shard's).

    Checked against the shard: the target TDF (the distance to this very mesh) must be within
    :data:`SCENE_MATCH_VOXELS` at the voxel nearest each of 10,000 points sampled on the mesh, for
    at least :data:`SCENE_MATCH_SHARE` of them; a scene generator that changed since the data
    was made fails here, naming the shard."""
    from .synth.scene import generate_scene

    scene = generate_scene(int(seed), config)
    points = sample_surface(scene.vertices, scene.triangles, 10_000, seed=2)
    vs = float(arrays[key(0, "voxel_size")])
    target = arrays[key(0, "target_tdf")]
    ijk = np.rint((points - np.asarray(arrays[key(0, "origin")])) / vs).astype(np.int64)
    inside = np.all((ijk >= 0) & (ijk < np.array(target.shape)), axis=1)
    values = target[tuple(ijk[inside].T)].astype(np.float32)
    share = float((values <= SCENE_MATCH_VOXELS).mean()) if len(values) else 0.0
    if share < SCENE_MATCH_SHARE:
        raise InputError(f"{path}: the scene regenerated from seed {seed} does not match the shard's target "
                         f"({share:.1%} of its surface points lie on target surface, expected at least "
                         f"{SCENE_MATCH_SHARE:.0%}); the data was made by another version of the scene generator")
    return scene.vertices, scene.triangles


def surface_samples(vertices, faces, bounds, density: float = MESH_DENSITY, seed: int = 0) -> np.ndarray:
    """Points drawn uniformly by area on a mesh, ``density`` per square metre (at most
    :data:`MESH_MAX_SAMPLES`), those inside ``bounds`` ((2, 3) corners) kept."""
    n = int(min(MESH_MAX_SAMPLES, math.ceil(density * mesh_area(vertices, faces))))
    points = sample_surface(vertices, faces, n, seed) if n else np.zeros((0, 3))
    return points[inside_box(points, bounds)]


# -- scoring -----------------------------------------------------------------------------------------
def read_prediction_record(pred) -> dict:
    """A prediction folder's ``prediction.json``, checked for its format version."""
    pred = Path(pred)
    if not pred.is_dir():
        raise InputError(f"{pred}: no such folder (expected a prediction folder written by sc-complete)")
    path = pred / PREDICTION_JSON
    if not path.is_file():
        raise InputError(f"{pred}: no {PREDICTION_JSON}; expected a prediction folder written by sc-complete")
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise InputError(f"{path}: not a readable prediction record ({err})") from None
    if not isinstance(record, dict) or record.get("format_version") != PREDICTION_FORMAT:
        version = record.get("format_version") if isinstance(record, dict) else None
        raise InputError(f"{path}: prediction format {version!r}, this code reads format {PREDICTION_FORMAT}; "
                         f"rerun sc-complete")
    return record


def read_scene_prediction(path, shape) -> tuple[np.ndarray, np.ndarray]:
    """(tdf float32 clipped to [0, 3], labels uint8) of one scene's prediction file, checked
    against the shard's level-0 ``shape``."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: the prediction of this shard is missing")
    try:
        with np.load(path) as data:
            missing = {"tdf", "labels"} - set(data.files)
            if missing:
                raise InputError(f"{path}: lacks {', '.join(sorted(missing))}; expected tdf and labels")
            tdf, labels = data["tdf"], data["labels"]
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as err:
        raise InputError(f"{path}: not a readable prediction ({err})") from None
    for name, a in (("tdf", tdf), ("labels", labels)):
        if a.shape != tuple(shape):
            raise InputError(f"{path}: {name} has shape {a.shape}, but the shard's level-0 grid is {tuple(shape)}")
    if not np.issubdtype(tdf.dtype, np.floating) or not np.isfinite(tdf).all():
        raise InputError(f"{path}: tdf must be finite floats (voxels in [0, 3]), got {tdf.dtype} with "
                         f"{'non-finite values' if np.issubdtype(tdf.dtype, np.floating) else 'no floats'}")
    in_range = labels.size == 0 or (labels.min() >= 0 and labels.max() < NUM_CLASSES)
    if not np.issubdtype(labels.dtype, np.integer) or not in_range:
        raise InputError(f"{path}: labels must be class ids in [0, {NUM_CLASSES - 1}], got {labels.dtype}"
                         + (f" in [{labels.min()}, {labels.max()}]" if labels.size else ""))
    return np.clip(tdf.astype(np.float32), 0, TRUNCATION), labels.astype(np.uint8)


def _l1_means(sums: dict) -> dict:
    return {name: (total / count if count else float("nan")) for name, (total, count) in sums.items()}


def _add_sums(acc: dict, sums: dict) -> None:
    for name, (total, count) in sums.items():
        t, c = acc.get(name, (0.0, 0))
        acc[name] = (t + total, c + count)


def _semantics(confusions: dict) -> dict:
    out = {}
    for name in SEMANTIC_SETS:
        s = summary(confusions[name])
        out[name] = dict(s, confusion=np.asarray(confusions[name]).tolist())
    return out


def evaluate(pred, data, density: float = MESH_DENSITY, threshold: float = MESH_THRESHOLD,
             progress: bool | None = None) -> dict:
    """Score the prediction folder ``pred`` against the split ``data``: the report that
    :func:`write_report` writes (pooled and per-scene metrics; see the module docstring)."""
    if not density > 0 or not threshold > 0:
        raise InputError(f"the mesh sampling density and threshold must be positive, got {density} and {threshold}")
    pred = Path(pred)
    record = read_prediction_record(pred)
    split = read_split(data, int(record.get("level", 0)))
    theirs = (record.get("data_seed"), record.get("split"))
    mine = (split.manifest.get("seed"), split.manifest.get("split"))
    if theirs != mine:
        raise InputError(f"{pred / PREDICTION_JSON}: predictions for data of seed {theirs[0]} ({theirs[1]} split), "
                         f"but {split.root} holds seed {mine[0]} ({mine[1]} split)")
    with_mesh = bool(record.get("mesh"))
    config = scene_config(split.manifest) if with_mesh else None
    scenes_record = record.get("scenes", {})
    pooled = {"l1": {}, "input_l1": {}, "confusions": {n: np.zeros((NUM_CLASSES, NUM_CLASSES), np.int64)
                                                       for n in SEMANTIC_SETS},
              "mesh": MeshSums(threshold)}
    for shard in split.shards:  # everything there before the long part starts
        entry = scenes_record.get(shard["file"], {})
        files = [pred / shard["file"]] + ([(pred / shard["file"]).with_suffix(".ply")]
                                          if with_mesh and entry.get("mesh_faces") != 0 else [])
        for f in files:
            if not f.is_file():
                raise InputError(f"{f}: the prediction of {split.root / shard['file']} is missing"
                                 + (f" ({PREDICTION_JSON} says the folder has meshes)" if f.suffix == ".ply" else ""))
    per_scene = {}
    voxel_size = None
    for shard in _progress_bar(split.shards, "sc-eval", progress):
        name, path = shard["file"], split.root / shard["file"]
        arrays = split.load(shard, levels=1)
        voxel_size = float(arrays[key(0, "voxel_size")])
        known = arrays[key(0, "known")].astype(bool)
        target = arrays[key(0, "target_tdf")].astype(np.float32)
        target_labels = arrays[key(0, "target_labels")]
        tdf, labels = read_scene_prediction(pred / name, known.shape)
        l1 = l1_sums(tdf, target, known)
        base = l1_sums(input_tdf(arrays[key(0, "input_tsdf")], known), target, known)
        conf = semantic_confusions(labels, tdf, target_labels, target, known)
        _add_sums(pooled["l1"], l1)
        _add_sums(pooled["input_l1"], base)
        for n in SEMANTIC_SETS:
            pooled["confusions"][n] += conf[n]
        scene = {"seed": shard["seed"], "seconds": scenes_record.get(name, {}).get("seconds"),
                 "l1": _l1_means(l1), "input_l1": _l1_means(base),
                 "semantics": {n: summary(conf[n]) for n in SEMANTIC_SETS}}
        if with_mesh:
            sums = _mesh_sums(pred, name, scenes_record.get(name, {}), shard["seed"], path, config, arrays,
                              density, threshold)
            pooled["mesh"] = pooled["mesh"] + sums
            scene["mesh"] = dict(sums.metrics(), empty=bool(sums.empty))
        per_scene[name] = scene
    report = {
        "method": record.get("method"), "description": record.get("description"), "weights": record.get("weights"),
        "commit": record.get("commit"), "eval_commit": git_commit(), "prediction": str(pred.resolve()),
        "data": str(split.root.resolve()), "data_seed": split.manifest.get("seed"),
        "split": split.manifest.get("split"),
        "scenes": len(per_scene), "truncation_voxels": TRUNCATION, "surface_voxels": SURFACE_VOXELS,
        "voxel_size_m": voxel_size,
        "seconds_per_scene": _mean([s["seconds"] for s in per_scene.values()]),
        "l1": {"prediction": _l1_means(pooled["l1"]), "input": _l1_means(pooled["input_l1"]),
               "voxels": {n: c for n, (_, c) in pooled["l1"].items()},
               "input_voxels": {n: c for n, (_, c) in pooled["input_l1"].items()}},
        "semantics": _semantics(pooled["confusions"]),
        "mesh": (dict(pooled["mesh"].metrics(), empty=pooled["mesh"].empty, density_per_m2=density,
                      points_pred=pooled["mesh"].pred_points, points_ref=pooled["mesh"].ref_points)
                 if with_mesh else None),
        "per_scene": per_scene,
    }
    return report


def _mean(values):
    values = [v for v in values if v is not None]
    return float(np.mean(values)) if values else None


def _mesh_sums(pred: Path, name: str, entry: dict, seed: int, shard_path: Path, config, arrays: dict,
               density: float, threshold: float) -> MeshSums:
    """One scene's mesh metrics: points sampled on the output mesh and on the complete mesh, those
    inside the level-0 grid's bounds, and each one's exact distance to the other mesh."""
    ply = (pred / name).with_suffix(".ply")
    faces = entry.get("mesh_faces")
    if faces != 0 and not ply.is_file():
        raise InputError(f"{ply}: the prediction's mesh is missing ({PREDICTION_JSON} says the folder has meshes"
                         + (f", this one of {faces} faces)" if faces else ")"))
    bounds = grid_bounds(arrays)
    ref_vertices, ref_faces = complete_mesh(seed, config, arrays, shard_path)
    ref = surface_samples(ref_vertices, ref_faces, bounds, density, seed=1)
    points = np.zeros((0, 3))
    if faces != 0:
        from viz.export import read_mesh

        mesh = read_mesh(ply)
        points = surface_samples(mesh.vertices, mesh.faces, bounds, density, seed=0)
    if len(points) == 0:
        return MeshSums(threshold, ref_points=len(ref), empty=1)
    return distance_sums(surface_distance(ref_vertices, ref_faces, points),
                         surface_distance(mesh.vertices, mesh.faces, ref), threshold)


def surface_distance(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(N,) exact distance, metres, from (N, 3) points to the triangle mesh (V, 3) / (T, 3)
    (closest-point queries of Open3D's RaycastingScene, through :mod:`reconstruct.synthetic`)."""
    from reconstruct.synthetic import Scene, SceneRaycaster

    n = len(faces)
    scene = Scene([np.asarray(vertices, np.float64)], [np.asarray(faces, np.int64)], [np.zeros((n, 3))],
                  [np.zeros(n, np.int64)])
    return SceneRaycaster(scene).nearest_surface(np.asarray(points, np.float32))[0]


# -- the report --------------------------------------------------------------------------------------
def _jsonable(value):
    """NaN (an empty region, a class absent from the target) as null: JSON has no NaN."""
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def format_number(value, digits: int = 3, percent: bool = False, missing: str = "-") -> str:
    """A table cell: ``value`` to ``digits`` decimals, or as a percentage to one; ``missing``
    for None or a non-finite value (a metric with no voxels to average)."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return missing
    return f"{100 * value:.1f}" if percent else f"{value:.{digits}f}"


_f = format_number


REGION_TITLES = {"entire": "entire", "predicted_surface": "predicted surface", "target_surface": "target surface",
                 "unknown": "unknown"}


def report_markdown(report: dict) -> str:
    """The report as Markdown tables in the paper's shape (Tables 1 and 3, and the mesh metrics)."""
    vs_cm = 100 * report["voxel_size_m"]
    method = report["method"]
    lines = [f"# sc-eval: {method}", "",
             f"- method: `{method}`" + (f" ({report['description']})" if report.get("description") else ""),
             f"- weights: `{report['weights']}`" if report.get("weights") else "- weights: none",
             f"- predictions made at commit `{report['commit'] or 'unknown'}`, evaluated at "
             f"`{report['eval_commit'] or 'unknown'}`",
             f"- data: `{report['data']}` ({report['split']} split, seed {report['data_seed']}, "
             f"{report['scenes']} scenes)",
             f"- mean seconds per scene: {_f(report['seconds_per_scene'], 2)}", ""]
    lines += ["## TDF L1", "",
              f"Mean absolute difference of the predicted and target TDF, in voxels, on the level-0 grid "
              f"({vs_cm:.1f} cm voxels), both truncated at {report['truncation_voxels']:g} voxels, pooled over "
              f"all scenes (summed, then divided). Regions: every voxel; voxels where the prediction is below "
              f"{report['surface_voxels']} voxels (predicted surface); voxels where the target is below "
              f"{report['surface_voxels']} voxels (target surface); voxels the input scan did not observe "
              f"(unknown). The input row is the uncompleted scan read as a TDF (|TSDF| where observed, "
              f"{report['truncation_voxels']:g} elsewhere). Lower is better.", "",
              "| | " + " | ".join(REGION_TITLES[r] for r in REGIONS) + " |",
              "|---|" + "---|" * len(REGIONS)]
    for title, row in (("input (uncompleted scan)", report["l1"]["input"]), (method, report["l1"]["prediction"])):
        lines.append(f"| {title} | " + " | ".join(_f(row[r]) for r in REGIONS) + " |")
    classes = CLASSES[1:]
    sem = report["semantics"]
    for metric, title in (("accuracy", "accuracy"), ("iou", "IoU")):
        lines += ["", f"## Semantic {title} (%)", "",
                  f"Per-class {title} of the predicted labels, pooled over all scenes, on two voxel sets: "
                  f"**vis**, target surface voxels (target TDF below {report['surface_voxels']} voxels) that "
                  f"the input scan observed, and **int**, voxels that are surface (below "
                  f"{report['surface_voxels']} voxels) in both the prediction and the target. The class "
                  f"average is over the classes present in the target.", "",
                  "| | " + " | ".join(classes) + " | class avg. | voxels |",
                  "|---|" + "---|" * (len(classes) + 2)]
        for name in SEMANTIC_SETS:
            s = sem[name]
            cells = [_f(s["classes"][c][metric], percent=True) for c in classes]
            lines.append(f"| {method} ({name}) | " + " | ".join(cells)
                         + f" | {_f(s[f'class_avg_{metric}'], percent=True)} | {s['voxels']} |")
    mesh = report.get("mesh")
    if mesh is not None:
        t_cm = 100 * mesh["threshold"]
        lines += ["", "## Mesh", "",
                  f"The output meshes against the complete mesh (each scene's exact procedural geometry, "
                  f"regenerated from its seed): points sampled on both at {mesh['density_per_m2']:g} per m^2, "
                  f"those inside the level-0 grid's bounds kept, and each one's exact distance to the other mesh, "
                  f"pooled over all scenes. Accuracy: mean distance of output points to the complete mesh; "
                  f"completeness: of complete-mesh points to the output; Chamfer: their mean (metres). "
                  f"Precision, recall and F-score (%): the shares within {t_cm:g} cm."
                  + (f" {mesh['empty']} scene(s) had an empty output mesh (counted in recall only)."
                     if mesh["empty"] else ""),
                  "", "| | Chamfer (m) | accuracy (m) | completeness (m) | precision | recall | "
                      f"F-score @ {t_cm:g} cm |",
                  "|---|---|---|---|---|---|---|",
                  f"| {method} | {_f(mesh['chamfer'], 4)} | {_f(mesh['accuracy'], 4)} | {_f(mesh['completeness'], 4)} "
                  f"| {_f(mesh['precision'], percent=True)} | {_f(mesh['recall'], percent=True)} "
                  f"| {_f(mesh['fscore'], percent=True)} |"]
    head = ["scene", "seed", "L1 entire", "L1 unknown", "input L1 entire", "input L1 unknown", "vis acc. (%)",
            "int acc. (%)"] + (["Chamfer (m)", "F-score (%)"] if mesh is not None else []) + ["seconds"]
    lines += ["", "## Per scene", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, s in report["per_scene"].items():
        row = [name, str(s["seed"]), _f(s["l1"]["entire"]), _f(s["l1"]["unknown"]), _f(s["input_l1"]["entire"]),
               _f(s["input_l1"]["unknown"]), _f(s["semantics"]["vis"]["class_avg_accuracy"], percent=True),
               _f(s["semantics"]["int"]["class_avg_accuracy"], percent=True)]
        if mesh is not None:
            row += [_f(s["mesh"]["chamfer"], 4), _f(s["mesh"]["fscore"], percent=True)]
        row.append(_f(s["seconds"], 2))
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def report_paths(prefix) -> tuple[Path, Path]:
    """The (JSON, Markdown) files of a report: ``PREFIX.json`` and ``PREFIX.md``."""
    prefix = Path(prefix)
    return prefix.with_name(prefix.name + ".json"), prefix.with_name(prefix.name + ".md")


def write_report(report: dict, prefix) -> tuple[Path, Path]:
    """``PREFIX.json`` and ``PREFIX.md``, written together (or neither)."""
    json_path, md_path = report_paths(prefix)
    with outputs_together():
        write_json(_jsonable(report), json_path)
        with atomic_path(md_path) as tmp:
            Path(tmp).write_text(report_markdown(report))
    return json_path, md_path
