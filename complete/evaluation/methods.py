"""The completion methods that ``sc-predict --method NAME`` runs on every shard of a split.

A :class:`Method` names a factory that receives the run's :class:`MethodOptions` once (to load
weights, say) and returns a function from a shard's arrays (the members of
:mod:`complete.data.format`, every level) to a :class:`Prediction`. Registered: ``ours`` (the
network, every level, on the whole scene), ``input`` (the uncompleted scan), ``poisson`` (screened
Poisson reconstruction of the fused input) and ``blockwise`` (the network on independent blocks
without context); the last two are :mod:`complete.evaluation.baselines`. To add one, write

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

in a module that the CLI imports (here, or :mod:`complete.cli.predict`); ``sc-predict --method
mine`` then offers it, and ``sc-eval`` scores it like any other.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from complete.data.format import key
from complete.data.splits import level_grid
from complete.evaluation.baselines import BLOCK_VOXELS, POISSON_TRIM, complete_blockwise, poisson_tdf
from complete.evaluation.metrics import input_tdf
from complete.config import CompletionConfig
from complete.restraint import RestraintConfig
from reconstruct.runtime.errors import InputError
from reconstruct.types import VoxelGrid

if TYPE_CHECKING:  # viz imports scikit-image and trimesh: only for the annotation
    from viz.mesh import Mesh


@dataclass(frozen=True, eq=False)
class Prediction:
    """A method's output for one scene."""

    tdf: np.ndarray  #: (X, Y, Z) float32 voxels in [0, 3] on the shard's level-0 grid
    labels: np.ndarray  #: (X, Y, Z) uint8 class ids (``semantics.CLASSES``)
    mesh: "Mesh | None" = None  #: the output mesh in the scene's world frame, metres, or None
    info: dict = field(default_factory=dict)  #: method-specific numbers for prediction.json


@dataclass(frozen=True)
class MethodOptions:
    """What a run of ``sc-predict`` hands every method."""

    weights: Path | None = None
    """Folder of trained weights (``level0.safetensors`` + ``level0.json``, ...), for learned methods."""
    device: str = "cpu"
    """torch device for learned methods."""
    mesh: bool = True
    """Also make the output mesh."""
    level: int = 0
    """The hierarchy level predicted (and evaluated): 0 = 4.7 cm; the split serves it as level 0."""
    restraint: RestraintConfig = field(default_factory=RestraintConfig)
    """Where the network's mesh may hold completed surface, as in the pipeline (:mod:`complete.restraint`)."""


MethodRun = Callable[[dict], Prediction]


@dataclass(frozen=True)
class Method:
    """A completion method that ``sc-predict --method NAME`` runs on every shard."""

    name: str
    make: Callable[[MethodOptions], MethodRun]
    """Called once per run with the options (weights resolved); returns shard arrays -> Prediction."""
    description: str = ""
    uses_weights: bool = False
    """Needs :attr:`MethodOptions.weights` (default: the shipped weights, :mod:`complete.network.shipped`;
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
    """The completed surface as the pipeline extracts it (:func:`complete.meshing.extract_completion_mesh`
    with the pipeline's default settings), unrestrained, in the grid's world frame."""
    from complete.meshing import extract_completion_mesh
    from complete.types import CompletionResult

    return extract_completion_mesh(CompletionResult(np.asarray(tdf, np.float32), labels, grid, iso_level))


def _make_input(options: MethodOptions) -> MethodRun:
    from viz.mesh import MeshConfig, extract_mesh

    def run(arrays: dict) -> Prediction:
        grid = level_grid(arrays, 0)
        tdf = input_tdf(grid.tsdf, grid.known)
        # the fused surface, as sc-reconstruct meshes a scan without completion (observed = known)
        mesh = extract_mesh(grid, MeshConfig()) if options.mesh else None
        return Prediction(tdf, np.zeros(tdf.shape, np.uint8), mesh)

    return run


def _load_model(options: MethodOptions):
    """The :class:`complete.network.hierarchy.ScanComplete` of ``options.weights``: its levels from the
    evaluated one (``options.level``) up."""
    from complete.network.hierarchy import ScanComplete
    from complete.network.checkpoints import model_levels
    from reconstruct.runtime.errors import CheckpointError

    found = model_levels(options.weights)
    if options.level not in found:
        raise CheckpointError(f"{options.weights}: holds levels {found}; evaluating level {options.level} needs its weights")
    return ScanComplete.load(options.weights, device=options.device,
                             levels=[lv for lv in found if lv >= options.level])


def _check_levels(model, arrays: dict) -> None:
    levels = sum(1 for lv in range(model.levels) if key(lv, "input_tsdf") in arrays)
    if levels < model.levels:
        raise InputError(f"the model has {model.levels} hierarchy levels, but the shard's input only {levels}")


def shard_completion(model, arrays: dict):
    """``model``'s completion of a shard's input volumes, every level coarse to fine: a
    :class:`complete.types.CompletionResult` on the shard's level-0 grid, each level's prediction
    on its own grid in ``levels``."""
    from complete.data.format import encode_levels
    from complete.types import CompletionResult, LevelPrediction

    results = model.complete_levels(encode_levels(arrays, range(model.levels)))
    levels = tuple(LevelPrediction(r.tdf, r.labels, level_grid(arrays, lv), r.seconds) for lv, r in enumerate(results))
    return CompletionResult(results[0].tdf, results[0].labels, levels[0].grid, levels=levels)


def _make_ours(options: MethodOptions) -> MethodRun:
    model = _load_model(options)

    def run(arrays: dict) -> Prediction:
        _check_levels(model, arrays)
        result = shard_completion(model, arrays)
        mesh = None
        if options.mesh:
            from complete.meshing import mesh_completion

            _, mesh = mesh_completion(result, CompletionConfig(restraint=options.restraint))
        return Prediction(result.tdf, result.labels.astype(np.uint8), mesh,
                          {"level_seconds": [round(lv.seconds, 3) for lv in result.levels]})

    return run


register(Method("ours", _make_ours, "ScanComplete, every level coarse to fine, on the shard's input volumes",
                uses_weights=True))


register(Method("input", _make_input,
                "the uncompleted input scan read as a TDF (labels empty); mesh: the fused surface"))


def _make_poisson(options: MethodOptions) -> MethodRun:
    """Screened Poisson surface reconstruction of the fused input, as a TDF
    (:func:`complete.evaluation.baselines.poisson_tdf`), meshed as ours is (:func:`completion_mesh`).
    Labels: all 0 (empty), since Poisson has no semantics."""
    def run(arrays: dict) -> Prediction:
        grid = level_grid(arrays, 0)
        tdf, info = poisson_tdf(grid)
        labels = np.zeros(grid.shape, np.uint8)
        mesh = completion_mesh(tdf, labels, grid) if options.mesh else None
        return Prediction(tdf, labels, mesh, info)

    return run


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
