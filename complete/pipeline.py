"""The whole pipeline: frames -> gravity-aligned fused grids -> (completion) -> mesh.

``Pipeline(config).run(frames)`` takes any sequence of :class:`RGBDFrame` (a lazy
:class:`FrameSequence` from :func:`load_frames` streams from disk). It runs in stages:

1. survey: a few frames, depth only, fused at a coarse voxel size to find the gravity-aligned
   frame (:mod:`reconstruct.gravity`) and the scene's extent, from which the memory of the run is
   estimated: a run that needs more than the machine has fails here, before any frame is fused
   (:mod:`reconstruct.resources`);
2. fuse: every frame, fused at all hierarchy levels directly in the aligned frame, with free-space
   carving (``PipelineConfig.grids=False``: the finest level alone, which is all a mesh needs);
3. export: dense grids in ScanComplete's encoding (:meth:`TSDFFusion.export`), when something
   asks for them: the completion stage, :meth:`PipelineResult.save_grids`, or
   :attr:`PipelineResult.grids`;
4. complete: the pluggable completion stage: the ``completer`` given to :class:`Pipeline`, else
   the ScanComplete network of ``PipelineConfig.completion`` (:class:`complete.config.CompletionConfig`:
   its weights, else the weights that ship with the package, :mod:`complete.network.shipped`),
   unless ``PipelineConfig.completion`` is None. The weights are loaded before any frame is read.
   Without shipped weights (an emptied folder), a default run logs one warning and reconstructs only;
5. mesh: marching cubes, written back in the input's world frame: on the completed grid,
   restrained (:func:`complete.meshing.mesh_completion`: labels, observed flags and colours per
   vertex), or else straight on the finest level's sparse blocks (:func:`viz.mesh.extract_block_mesh`).

A mesh-only run never builds the dense grids. With ``grids=False`` it does not fuse the coarser
levels or carve free space either; the mesh is the same, since it comes from the finest level's
blocks alone.
"""
from __future__ import annotations

import contextlib
import logging
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from complete.config import CompletionConfig
from reconstruct.frame_warnings import FrameWarnings
from reconstruct.fusion import FusionConfig, TSDFFusion
from reconstruct.gravity import Alignment, estimate_alignment
from reconstruct.tracking import estimate_trajectory
from reconstruct.tracking_config import TrackingConfig
from reconstruct.trajectory import Trajectory, with_trajectory
from reconstruct.grid_files import save_grid
from reconstruct.resources import MemoryEstimate, check_memory, estimate_memory
from reconstruct.runtime.errors import CheckpointError, InputError
from reconstruct.runtime.outputs import make_output_folder, outputs_together, write_json
from reconstruct.types import GridHierarchy, RGBDFrame
from viz.mesh import MeshConfig

log = logging.getLogger(__name__)

#: What a default run logs, once, while no weights ship with the package (%s: the folder).
NO_SHIPPED_WEIGHTS = ("no ScanComplete weights ship with this installation (%s holds none), so the scan is "
                      "reconstructed without completion; give weights with CompletionConfig(weights=DIR), or "
                      "sc-reconstruct --weights DIR")


@dataclass(frozen=True)
class PipelineConfig:
    """Everything that decides a run's result; saved next to its outputs. Every field is checked
    when the config is made, and every combination against the completer (there is none while no
    weights ship) by :meth:`Pipeline.check`, before any frame is read."""

    fusion: FusionConfig = field(default_factory=FusionConfig)
    """TSDF fusion and grid export."""
    tracking: TrackingConfig | None = None
    """Camera poses: None, the frames' own (the layout's pose files); a :class:`TrackingConfig`,
    tracked from the frames' colour and depth before the survey (frames that cannot be tracked
    are dropped; its ``max_depth`` follows the fusion's)."""
    gravity: tuple[float, float, float] | None = None
    """Known gravity direction in the input's world frame (pointing down); estimated if None."""
    mesh_frame: str = "world"
    """Frame of the output mesh: 'world' (the input's) or 'aligned' (gravity-aligned, floor at y = 0)."""
    align_walls: bool = True
    """Turn the aligned frame about up so the dominant walls face the grid's x and z axes."""
    mesh: MeshConfig = field(default_factory=MeshConfig)
    """Display mesh extraction."""
    survey_frames: int = 24
    """Frames (spread over the scan, depth only) fused to find the gravity-aligned frame."""
    survey_voxel_size: float = 0.094
    """Voxel size of the survey fusion, metres (at least the finest level's)."""
    progress: bool | None = None
    """Show a tqdm progress bar per stage on stderr; None: only when stderr is a terminal."""
    grids: bool = True
    """Fuse every hierarchy level and carve free space, so that the result can export
    ScanComplete's grids (completion needs them). False fuses the finest level alone: the same
    mesh, faster, and no grids (reading ``PipelineResult.grids`` then raises); a run that
    completes refuses it."""
    completion: CompletionConfig | None = field(default_factory=CompletionConfig)
    """How the scan is completed (:class:`complete.config.CompletionConfig`: weights, device,
    adaptation, restraint, meshing); None reconstructs only. A ``completer`` given to
    :class:`Pipeline` is used whatever this says, with this config's restraint and meshing (the
    defaults when None)."""

    def __post_init__(self):
        if self.tracking is not None and not isinstance(self.tracking, TrackingConfig):
            raise InputError(f"tracking must be a TrackingConfig or None, got {self.tracking!r}")
        if self.mesh_frame not in ("world", "aligned"):
            raise InputError(f"mesh_frame must be 'world' or 'aligned', got {self.mesh_frame!r}")
        if self.completion is not None and not isinstance(self.completion, CompletionConfig):
            raise InputError(f"completion must be a CompletionConfig or None, got {self.completion!r}")
        if self.survey_frames < 1 or not self.survey_voxel_size > 0:
            raise InputError(f"survey_frames must be >= 1 and survey_voxel_size > 0, got {self.survey_frames} "
                             f"and {self.survey_voxel_size}")

    @property
    def completing(self) -> CompletionConfig:
        """The completion's settings: ``completion``, or the defaults when it is None (what a
        completer given to :class:`Pipeline` is restrained and meshed by)."""
        return self.completion if self.completion is not None else CompletionConfig()


@dataclass(frozen=True)
class Survey:
    """What the survey pass finds before fusion."""

    alignment: Alignment  #: the gravity-aligned frame to fuse in
    surface_area_m2: float  #: surface seen by the surveyed frames; sizes fusion's block pools
    extent_m: np.ndarray  #: (3,) size of the surveyed surface in the aligned frame, padding included, metres


@dataclass(eq=False)
class PipelineResult:
    """A run's outputs; :meth:`save` writes them to a folder, :meth:`write` wherever asked.

    The dense grids are exported from the fusion the first time :attr:`grids` is read (and the
    time it takes is added to ``timings['export']``); a run with completion has read them already.
    The result holds the fusion, and with it every Open3D block, only until then: exporting
    releases it, and a run with ``PipelineConfig.grids=False`` never holds it.
    """

    mesh: object  #: viz.mesh.Mesh in the frame of ``config.mesh_frame``
    alignment: Alignment
    timings: dict[str, float]  #: seconds per stage
    frames: int  #: frames fused (frames with no valid depth are skipped)
    config: PipelineConfig
    fused_voxels: int  #: finest-level voxels that received a TSDF sample
    #: Builds the dense grids (the fusion's export); None once they are built, or when it cannot.
    export: Callable[[], GridHierarchy] | None = field(repr=False)
    completion: object | None = None  #: complete.CompletionResult, when a completer ran
    _grids: GridHierarchy | None = field(default=None, repr=False)
    weights: str | None = None  #: the folder of the network's weights, when a ScanComplete model completed
    adaptation: dict | None = None  #: what per-scan adaptation did (``CompletionConfig.adapt``), when it ran
    trajectory: Trajectory | None = None  #: the camera poses fused (given or estimated), one per frame kept

    @property
    def grids(self) -> GridHierarchy:
        """The fused grids in ScanComplete's encoding, finest first (exported on first use)."""
        if self._grids is None:
            if self.export is None:
                raise InputError("this run fused the finest level only (PipelineConfig.grids=False), so it "
                                 "has no ScanComplete grids; run with grids=True to export them")
            with _timed(self.timings, "export"):
                self._grids = self.export()
            self.export = None  # releases the fusion
        return self._grids

    @property
    def has_grids(self) -> bool:
        """Whether the run fused the grids (exported or not yet); False with ``PipelineConfig.grids=False``."""
        return self._grids is not None or self.export is not None

    @property
    def grids_exported(self) -> bool:
        return self._grids is not None

    def stats(self) -> dict:
        """Numbers of the run: frames, fused voxels, the grid (once exported), the mesh's
        (:func:`viz.mesh.mesh_stats`: counts, bounding box in the mesh's frame, area; for a
        completed mesh the completed and observed areas and the labels' histogram and area per
        class), alignment, seconds per stage and, for a completed run, ``completion``
        (:meth:`completion_stats`)."""
        from viz.mesh import mesh_stats

        grid = {}
        if self.grids_exported:
            finest = self.grids.finest
            grid = {"grid_shape": list(finest.shape), "known_voxels": int(finest.known.sum())}
        return {
            "frames": self.frames,
            "voxel_size": self.config.fusion.voxel_size,
            "fused_voxels": self.fused_voxels,
            **grid,
            **mesh_stats(self.mesh),
            "mesh_frame": self.config.mesh_frame,
            "up": self.alignment.up.tolist(),
            "alignment_method": self.alignment.method,
            "completed": self.completion is not None,
            **({"completion": self.completion_stats()} if self.completion is not None else {}),
            **({"adaptation": self.adaptation} if self.adaptation is not None else {}),
            **({"poses": self.trajectory.as_dict()} if self.trajectory is not None else {}),
            "seconds": {k: round(v, 3) for k, v in self.timings.items()},
        }

    def completion_stats(self) -> dict:
        """The completion's own numbers: the weights' folder (None for a completer that is not a
        loaded ScanComplete model), the surface that was meshed, and seconds per predicted level
        (``level0`` the finest; empty when the completer reports no levels)."""
        levels = getattr(self.completion, "levels", ())
        return {"weights": self.weights, "surface": self.config.completing.surface,
                "seconds_per_level": {f"level{i}": round(float(lv.seconds), 3) for i, lv in enumerate(levels)}}

    def summary(self, stats: dict | None = None) -> str:
        """One line from :meth:`stats` (computed here unless given): frames, voxels (fused; the
        grid's when exported), the mesh's numbers (vertices, faces, box, labels), seconds per stage."""
        from viz.mesh import describe_mesh

        s = self.stats() if stats is None else stats
        stages = ", ".join(f"{k} {v:.2f}s" for k, v in self.timings.items())
        voxels = f"{s['fused_voxels']} voxels fused at {s['voxel_size'] * 100:.1f} cm"
        if "grid_shape" in s:
            voxels += f" (grid {'x'.join(map(str, s['grid_shape']))}, {s['known_voxels']} known)"
        return f"{s['frames']} frames, {voxels}, {describe_mesh(s)}; {stages}"

    def record(self, mesh_path, snapshot_path=None) -> dict:
        """What is saved beside the mesh: the mesh's path, the snapshot's (or None), the mesh's
        frame and ``aligned_from_world`` (the mesh's frame to the aligned one, which ``sc-render``
        reads), :meth:`stats` and the resolved config."""
        aligned_from_world = np.eye(4) if self.config.mesh_frame == "aligned" else self.alignment.aligned_from_world
        return {"mesh": str(mesh_path), "snapshot": str(snapshot_path) if snapshot_path is not None else None,
                "frame": self.config.mesh_frame, "aligned_from_world": aligned_from_world,
                "stats": self.stats(), "config": asdict(self.config)}

    def save_grids(self, folder) -> list[Path]:
        """``level0.npz`` (finest), ``level1.npz``, ... in ``folder`` (created if missing); see
        :func:`reconstruct.grid_files.save_grid`. The levels that a completion predicted also hold
        ``tdf`` (float16, voxels in [0, 3]), ``labels`` (uint8 class ids, 0 = empty) and
        ``classes`` (the class names in id order)."""
        grids, folder = self.grids, Path(folder)  # raises before creating anything if there are none
        predictions = self._predictions()
        make_output_folder(folder)
        return [save_grid(grid, folder / f"level{i}.npz", grids.world_from_aligned, predictions.get(i))
                for i, grid in enumerate(grids.levels)]

    def _predictions(self) -> dict[int, dict]:
        """The completion's arrays per hierarchy level, for :meth:`save_grids`."""
        if self.completion is None:
            return {}
        from semantics.labels import CLASSES

        levels = getattr(self.completion, "levels", ()) or (self.completion,)  # finest first, from level 0
        out = {}
        for i, level in enumerate(levels):
            if level.tdf.shape != self.grids.levels[i].shape:
                raise ValueError(f"the completion's level {i} is {level.tdf.shape}, its grid {self.grids.levels[i].shape}")
            out[i] = {"tdf": np.asarray(level.tdf).astype(np.float16), "labels": np.asarray(level.labels, np.uint8),
                      "classes": np.array(CLASSES)}
        return out

    def write(self, mesh_path, json_path, grids_folder=None, snapshot=None, poses_path=None) -> dict:
        """The one save path, of :meth:`save` and ``sc-reconstruct``: the grids into
        ``grids_folder`` (when given), the mesh at ``mesh_path``, the snapshot (a ``(path, (H, W, 3)
        uint8 image)`` pair, when given), the camera poses fused at ``poses_path`` (when given;
        :func:`reconstruct.trajectory.write_trajectory`), then :meth:`record` at ``json_path``; returns
        that record.

        Each file is written under a temporary name, and they are renamed together once all are
        complete (:func:`reconstruct.runtime.outputs.outputs_together`): an error or an interrupt leaves none of
        them, and no grids folder that this call created. The grids are exported first (timed as
        'export'); writing the files is timed as 'write'.
        """
        from viz.export import write_mesh

        if grids_folder is not None:
            self.grids  # exported here, before the writing is timed
        with outputs_together():
            with _timed(self.timings, "write"):
                if grids_folder is not None:
                    self.save_grids(grids_folder)
                write_mesh(self.mesh, mesh_path)
                if snapshot is not None:
                    from viz.snapshot import write_png

                    write_png(snapshot[1], snapshot[0])
                if poses_path is not None:
                    from reconstruct.trajectory import write_trajectory

                    if self.trajectory is None:
                        raise InputError("this run recorded no camera poses to write")
                    write_trajectory(self.trajectory, poses_path)
            record = self.record(mesh_path, snapshot[0] if snapshot is not None else None)
            write_json(record, json_path)
        return record

    def save(self, folder, mesh_name: str = "mesh.ply") -> Path:
        """Mesh, grids (unless the run fused none: ``PipelineConfig.grids=False``) and ``run.json``
        (:meth:`record`) in ``folder``, through :meth:`write`."""
        folder = Path(folder)
        with outputs_together():
            make_output_folder(folder)
            self.write(folder / mesh_name, folder / "run.json", folder if self.has_grids else None)
        return folder


@dataclass(frozen=True, eq=False)
class _Meshed:
    """What the stages after fusion give the result."""

    mesh: object  #: viz.mesh.Mesh in the frame of ``PipelineConfig.mesh_frame``
    fused_voxels: int
    grids: GridHierarchy | None = None  #: exported for the completer
    completion: object | None = None


class Pipeline:
    """RGB-D frames to a mesh, through ScanComplete's grids.

    Args:
        config: see :class:`PipelineConfig`.
        completer: the completion stage (anything with ``complete(grids) -> CompletionResult``);
            None: the one that ``config`` asks for (:func:`load_completer`: the shipped weights by
            default), loaded when :attr:`completer` is first read (:meth:`run` reads it first).
    """

    def __init__(self, config: PipelineConfig | None = None, completer=None):
        self.config = config or PipelineConfig()
        self.adaptation: dict | None = None  #: what the last run's adaptation did (CompletionConfig.adapt)
        self._completer = completer
        self._loaded = completer is not None

    @property
    def completer(self):
        """The completion stage: the ``completer`` given, else :func:`load_completer` of the config
        (loaded once; None when the run reconstructs only)."""
        if not self._loaded:
            self._completer = load_completer(self.config)
            self._loaded = True
        return self._completer

    def _progress(self, iterable, desc: str, total: int | None = None):
        from tqdm import tqdm

        return tqdm(iterable, desc=desc, total=total, file=sys.stderr, unit="frame", leave=False,
                    disable=not _show_progress(self.config.progress), dynamic_ncols=True)

    def survey(self, frames: Sequence[RGBDFrame], warnings: FrameWarnings | None = None) -> Survey:
        """The gravity-aligned frame and the seen surface, from a coarse fusion of a few frames' depth.
        Frames skipped for their depth are noted in ``warnings``, for the caller to report (without
        it, they are reported here, one line per kind)."""
        cfg = self.config
        n = len(frames)
        picks = np.unique(np.linspace(0, n - 1, min(n, max(1, cfg.survey_frames))).round().astype(int))
        coarse = FusionConfig(voxel_size=max(cfg.survey_voxel_size, cfg.fusion.voxel_size), levels=1,
                              max_depth=cfg.fusion.max_depth, device=cfg.fusion.device,
                              min_surface_weight=1.0 if len(picks) < 8 else 2.0)
        own = warnings is None  # called on its own: it reports the frames it skipped itself
        warnings = FrameWarnings() if own else warnings
        fusion = TSDFFusion(coarse, color=False, carve=False, warnings=warnings)
        depth_only = getattr(frames, "depth_frames", None)
        picked = depth_only(picks) if depth_only else (frames[int(i)] for i in picks)
        for frame in self._progress(picked, "survey", total=len(picks)):
            fusion.integrate(frame)
        if fusion.frames_fused == 0:
            raise InputError(f"depth is invalid everywhere in all {len(picks)} surveyed frames"
                             f"{_where(frames)} ({_reasons(warnings)})")
        if own:
            warnings.report(len(picks))
        surface = fusion.surface_samples(0)
        alignment = estimate_alignment(surface, fusion.camera_poses, cfg.gravity, cfg.align_walls)
        extent = np.zeros(3)
        if len(surface.points):
            a = alignment.aligned_from_world
            aligned = surface.points @ a[:3, :3].T + a[:3, 3]
            extent = aligned.max(axis=0) - aligned.min(axis=0)
        return Survey(alignment, len(surface.points) * coarse.voxel_size ** 2, extent + 2 * cfg.fusion.padding)

    def estimate(self, survey: Survey, voxel_size: float | None = None) -> MemoryEstimate:
        """The memory this run will need after its survey (:func:`reconstruct.resources.estimate_memory`),
        at the configured voxel size or at ``voxel_size``."""
        cfg = self.config
        fusion = cfg.fusion if voxel_size is None else replace(cfg.fusion, voxel_size=voxel_size)
        return estimate_memory(fusion, survey.extent_m, survey.surface_area_m2, cfg.grids,
                               completion=self.completer is not None)

    def fuse(self, frames: Sequence[RGBDFrame], survey: Survey, warnings: FrameWarnings | None = None) -> TSDFFusion:
        """Every frame fused in the surveyed aligned frame: every level with free-space carving,
        or the finest level alone with ``PipelineConfig.grids=False``. Frames skipped for their
        depth are noted in ``warnings``, for the caller to report (without it, here)."""
        cfg = self.config
        fusion_config = cfg.fusion if cfg.grids else replace(cfg.fusion, levels=1)
        own = warnings is None  # called on its own: it reports the frames it skipped itself
        warnings = FrameWarnings() if own else warnings
        fusion = TSDFFusion(fusion_config, survey.alignment.world_from_aligned, carve=cfg.grids,
                            surface_area_m2=survey.surface_area_m2, warnings=warnings)
        for frame in self._progress(frames, "fuse", total=len(frames)):
            fusion.integrate(frame)
        if fusion.frames_fused == 0:
            raise InputError(f"depth is invalid everywhere in all {len(frames)} frames{_where(frames)} "
                             f"({_reasons(warnings)})")
        if own:
            warnings.report(len(frames))
        return fusion

    def run(self, frames: Iterable[RGBDFrame],
            before_fusion: Callable[[Survey, MemoryEstimate], None] | None = None) -> PipelineResult:
        """The stages of the module docstring, each timed in ``PipelineResult.timings``.

        After the survey the run's memory is estimated and checked against what is available
        (:func:`reconstruct.resources.check_memory`); ``before_fusion(survey, estimate)``, when
        given, runs next and may raise to stop the run before any frame is fused (the CLI checks
        the room for its outputs there).

        Problems of single frames (depth invalid everywhere, colour converted) are logged as one
        warning per kind once the frames are fused (:mod:`reconstruct.frame_warnings`).
        """
        cfg = self.config
        self.check()
        frames = _as_sequence(frames)
        warnings = getattr(frames, "warnings", None) or FrameWarnings()
        warnings.clear()
        timings: dict[str, float] = {}
        given = len(frames)
        if cfg.tracking is not None:
            with _timed(timings, "poses"):
                trajectory = estimate_trajectory(frames, replace(cfg.tracking, max_depth=cfg.fusion.max_depth),
                                                 warnings, progress=_show_progress(cfg.progress))
            frames = with_trajectory(frames, trajectory)
        elif not getattr(frames, "has_poses", True):
            missing = next(r.depth_path for r in frames.records if r.pose is None)
            raise InputError(f"{missing}: has no camera pose in its layout; estimate the poses from the frames "
                             f"(PipelineConfig(tracking=TrackingConfig()))")
        else:
            trajectory = Trajectory.given(frames)
        with _timed(timings, "survey"):
            survey = self.survey(frames, warnings)
        estimate = check_memory(lambda v: self.estimate(survey, v), cfg.fusion.voxel_size, cfg.fusion.max_depth)
        if before_fusion is not None:
            before_fusion(survey, estimate)
        with _timed(timings, "fuse"):
            fusion = self.fuse(frames, survey, warnings)
        warnings.report(given)
        if self.completer is not None:
            meshed = self._complete(fusion, survey.alignment, timings, frames)
        else:
            meshed = self._mesh_blocks(fusion, survey.alignment, timings)
        log.info("mesh: %d vertices, %d faces", len(meshed.mesh.vertices), len(meshed.mesh.faces))
        # Only a result that can still export its grids keeps the fusion (see PipelineResult).
        export = fusion.export if cfg.grids and meshed.grids is None else None
        weights = getattr(self.completer, "source", None) if meshed.completion is not None else None
        return PipelineResult(meshed.mesh, survey.alignment, timings, fusion.frames_fused, cfg,
                              meshed.fused_voxels, export, meshed.completion, meshed.grids, weights,
                              self.adaptation if self._adapts() else None, trajectory)

    def check(self) -> None:
        """Loads the completer (:attr:`completer`) and checks the configuration against it: what
        :meth:`run` does before it reads any frame (the configuration checks itself when made)."""
        cfg = self.config
        completer = self.completer
        if completer is not None and not cfg.grids:
            raise InputError("completion reads the fused grids: PipelineConfig.grids must be True to complete "
                             "(or completion=None, and no completer, to fuse the finest level alone)")
        if cfg.mesh.color == "semantic" and completer is None:
            raise InputError("mesh color 'semantic' colours the mesh by the completion's labels, but this run does not "
                             "complete (completion is off, or no weights ship with this installation); use color 'rgb'")
        if self._adapts() and not hasattr(completer, "nets"):
            raise InputError("adaptation (CompletionConfig.adapt) fine-tunes the ScanComplete network, but the "
                             f"completer is {'none' if completer is None else type(completer).__name__}")

    def _adapts(self) -> bool:
        return self.config.completion is not None and self.config.completion.adapt is not None

    def _complete(self, fusion: TSDFFusion, alignment: Alignment, timings: dict, frames=()) -> _Meshed:
        """Export, adaptation (``CompletionConfig.adapt``), completion, and the mesh of the completed grid."""
        from complete.meshing import mesh_completion

        settings = self.config.completing
        fused_voxels = fusion.fused_voxels(0)
        with _timed(timings, "export"):
            grids = fusion.export()
        completer = self.completer
        if self._adapts():
            from complete.adapt import adapt, scan_pairs

            with _timed(timings, "adapt"):
                seq = scan_pairs(frames, grids, fusion.config, fusion.export_bounds())
                completer, report = adapt(completer, seq, settings.adapt, settings, self.config.mesh,
                                          progress=_show_progress(self.config.progress))
            self.adaptation = report.as_dict()
        with _timed(timings, "complete"):
            completion = completer.complete(grids)
            if self._adapts():
                from complete.adapt import keep_labels

                completion = keep_labels(completion, report)
        with _timed(timings, "mesh"):
            completion, mesh = mesh_completion(completion, settings, self.config.mesh)
            mesh = self._in_mesh_frame(mesh, alignment)
        return _Meshed(mesh, fused_voxels, grids, completion)

    def _mesh_blocks(self, fusion: TSDFFusion, alignment: Alignment, timings: dict) -> _Meshed:
        """The mesh of the finest level's sparse blocks (no dense export)."""
        from viz.mesh import extract_block_mesh

        with _timed(timings, "mesh"):
            blocks = fusion.blocks(0)
            fused_voxels = int(np.count_nonzero(blocks.weight))
            mesh = self._in_mesh_frame(extract_block_mesh(blocks, self.config.mesh), alignment)
        return _Meshed(mesh, fused_voxels)

    def _in_mesh_frame(self, mesh, alignment: Alignment):
        """A world-frame mesh in the frame of ``PipelineConfig.mesh_frame``."""
        return mesh.transformed(alignment.aligned_from_world) if self.config.mesh_frame == "aligned" else mesh


@contextlib.contextmanager
def _timed(timings: dict[str, float], stage: str):
    """Adds the seconds the block takes to ``timings[stage]``."""
    t = time.perf_counter()
    yield
    timings[stage] = time.perf_counter() - t


def load_completer(config: PipelineConfig):
    """The ScanComplete network that ``config`` asks for: None with ``completion=None``; the weights
    in ``config.completion.weights``, else the shipped ones (:func:`complete.network.shipped.shipped_weights`),
    on ``config.completion.device``. While none ship, it logs :data:`NO_SHIPPED_WEIGHTS` once and
    returns None. Weights that are missing, truncated or of another format or architecture raise
    :class:`CheckpointError` in one line; so do weights without the finest level."""
    completion = config.completion
    if completion is None:
        return None
    from complete.network.shipped import SHIPPED, shipped_weights

    path = completion.weights if completion.weights is not None else shipped_weights()
    if path is None:
        log.warning(NO_SHIPPED_WEIGHTS, SHIPPED)
        return None
    from complete.network.hierarchy import ScanComplete

    model = ScanComplete.load(path, device=completion.device)
    if model.first != 0:
        raise CheckpointError(f"{path}: holds levels {model.first}..{model.first + model.levels - 1}; completing "
                              f"a scan needs level 0 (the finest) and the coarser ones")
    return model


def _as_sequence(frames: Iterable[RGBDFrame]) -> Sequence[RGBDFrame]:
    """``frames`` as a sequence (the survey reads a few before fusion reads them all), not empty."""
    if not isinstance(frames, Sequence):
        log.info("frames is a one-shot iterable; holding it in memory for the survey pass "
                 "(pass a FrameSequence from load_frames to stream from disk)")
        frames = list(frames)
    if len(frames) == 0:
        raise InputError("no frames to reconstruct")
    return frames


def _show_progress(setting: bool | None) -> bool:
    return sys.stderr.isatty() if setting is None else setting


def _reasons(warnings: FrameWarnings) -> str:
    """Why the frames were skipped, for the message that none was fused."""
    return "; ".join(f"{n} with {kind.split(';')[0]}, first {first}"
                     for kind, n, first in warnings.summary()) or "no valid depth"


def _where(frames) -> str:
    root = getattr(frames, "root", None)
    return f" of {root}" if root is not None else ""
