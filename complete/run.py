"""One scan from its folder to the files a person asked for: what ``sc-reconstruct --rgbd`` runs,
and what each scan of a batch (:mod:`complete.batch`) runs.

A :class:`ScanRequest` names the frames (:class:`FrameSource`), the pipeline's configuration and
every output. :func:`run_scan` checks what can be checked before any frame is read (the outputs:
their folders exist and take a new file, and no two are one; the offscreen context a snapshot
needs; the weights, which are loaded then), the memory and disk space the run needs after the
survey, before fusion. The outputs are written under temporary names and renamed together when
all are complete, so a failed or interrupted run leaves no output file behind. Next to the mesh,
``<out>.json`` holds the run's numbers, the resolved config and the mesh's ``aligned_from_world``
transform (:meth:`PipelineResult.record`).
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

from complete.pipeline import Pipeline, PipelineConfig, PipelineResult, load_completer
from reconstruct.resources import check_output_space, grid_shape, output_bytes
from reconstruct.runtime.errors import InputError, SettingError
from reconstruct.runtime.outputs import check_outputs, outputs_together, sidecar

log = logging.getLogger(__name__)

#: Cameras of a snapshot (:attr:`ScanRequest.snapshot_view`): bird's-eye (ceiling cut away) or three-quarter.
SNAPSHOT_VIEWS = ("top", "persp")


@dataclass(frozen=True)
class FrameSource:
    """Where a scan's frames come from: the arguments of :func:`reconstruct.readers.load_frames`."""

    path: Path | None = None
    """The RGB-D sequence folder; None: the embedded demo scan (:func:`reconstruct.synthetic.demo_frames`)."""
    format: str = "auto"
    """The folder's layout (``reconstruct.readers.FORMATS``); 'auto' detects it."""
    stride: int = 1
    """Every ``stride``-th frame is read."""
    max_frames: int | None = None
    """At most this many frames (after the stride); None: all."""
    depth_scale: float | None = None
    """Raw depth units per metre; None: the layout's."""
    max_depth: float | None = None
    """Depth beyond this many metres reads invalid when decoded; None: no cut at decoding (the
    fusion's ``max_depth`` still applies, and the layout's depth units are checked against it)."""

    def __post_init__(self):
        if self.stride < 1:
            raise SettingError(f"{{}} must be >= 1, got {self.stride}", "stride")
        if self.max_frames is not None and self.max_frames < 1:
            raise SettingError(f"{{}} must be >= 1, got {self.max_frames}", "max_frames")
        if self.depth_scale is not None and not 0 < self.depth_scale < float("inf"):
            raise SettingError(f"{{}} must be a positive number of raw units per metre, got {self.depth_scale}",
                               "depth_scale")
        if self.max_depth is not None and not 0 < self.max_depth < float("inf"):
            raise SettingError(f"{{}} must be a positive number of metres, got {self.max_depth}", "max_depth")

    def load(self, estimate_poses: bool = False):
        """The frames: a lazy sequence of the folder's (pose files may be missing when
        ``estimate_poses``), or the demo scan's."""
        if self.path is None:
            from reconstruct.synthetic import demo_frames

            return demo_frames()[:: self.stride][: self.max_frames]
        from reconstruct.readers import load_frames

        return load_frames(self.path, format=self.format, stride=self.stride, max_frames=self.max_frames,
                           depth_scale=self.depth_scale, max_depth=self.max_depth,
                           poses="estimate" if estimate_poses else "file")


@dataclass(frozen=True)
class ScanRequest:
    """One scan's run: its frames, the pipeline's configuration and every file it writes. A batch
    makes each scan's request from one template with ``dataclasses.replace``."""

    frames: FrameSource
    out: Path
    """The mesh: ``.ply`` (binary), ``.obj`` or ``.glb``; its numbers go beside it (``<out>.json``)."""
    config: PipelineConfig = field(default_factory=PipelineConfig)
    snapshot: Path | None = None
    """Also a side-by-side PNG: fused input | completed geometry | semantic labels (the fused
    input alone when the run does not complete)."""
    snapshot_view: str = "persp"
    """The snapshot's camera (:data:`SNAPSHOT_VIEWS`)."""
    save_poses: Path | None = None
    """Also the camera poses fused (:func:`reconstruct.trajectory.write_trajectory`)."""
    save_grids: Path | None = None
    """Also the fused grids, ``level0.npz`` (finest) .. ``level2.npz``, in this folder (created)."""
    force: bool = False
    """Replace existing output files (never a folder, never an input)."""

    def __post_init__(self):
        if self.snapshot_view not in SNAPSHOT_VIEWS:
            raise SettingError(f"{{}} must be one of {', '.join(SNAPSHOT_VIEWS)}, got {self.snapshot_view!r}",
                               "snapshot_view")

    def outputs(self) -> list[Path]:
        """Every file the run writes."""
        paths = [Path(self.out), sidecar(self.out)]
        if self.snapshot is not None:
            paths.append(Path(self.snapshot))
        if self.save_poses is not None:
            paths.append(Path(self.save_poses))
        if self.save_grids is not None:
            paths += [Path(self.save_grids) / f"level{i}.npz" for i in range(3)]
        return paths


@dataclass(frozen=True, eq=False)
class ScanOutcome:
    """What :func:`run_scan` made."""

    result: PipelineResult
    record: dict  #: what was written beside the mesh (:meth:`PipelineResult.record`)
    snapshot: Path | None  #: the snapshot written, if any


def check_request(request: ScanRequest) -> None:
    """What can be checked before any weight or frame is read: the outputs (their format, their
    folders, no two the same file, none there already without ``force``, room on disk for the
    smallest of them) and the offscreen context a snapshot needs."""
    from viz.export import mesh_format

    mesh_format(request.out)
    if request.snapshot is not None and Path(request.snapshot).suffix.lower() != ".png":
        raise InputError(f"{request.snapshot}: the snapshot must be a .png file")
    grids = [request.save_grids] if request.save_grids is not None else []
    check_outputs(request.outputs(), folders=grids, force=request.force)
    check_output_space({path: 0 for path in request.outputs()})  # with MIN_FREE_BYTES free
    if request.snapshot is not None:
        from viz.render import require_offscreen

        require_offscreen()


def prepare(request: ScanRequest) -> Pipeline:
    """The pipeline that runs ``request``, its completer loaded (bad weights fail here, before any
    frame is read; no weights shipped: one warning) and its configuration checked against it."""
    config = request.config
    completer = load_completer(config)
    if completer is None:  # reconstruction only: a fused mesh needs the finest level alone
        config = replace(config, completion=None, grids=request.save_grids is not None)
    pipeline = Pipeline(config, completer=completer)
    pipeline.check()
    return pipeline


def run_scan(request: ScanRequest) -> ScanOutcome:
    """Reconstructs (and completes) one scan and writes every output it asks for, together."""
    check_request(request)
    pipeline = prepare(request)
    config = pipeline.config
    frames = request.frames.load(estimate_poses=config.tracking is not None)
    result = pipeline.run(frames, before_fusion=lambda survey, _: _check_space(request, config, survey))
    if len(result.mesh.faces) == 0:
        raise InputError(f"no surface was seen by at least {config.mesh.min_weight:g} frames, so the mesh is "
                         f"empty; the scan is too sparse or its depth too noisy")
    image = _snapshot(request, result)
    snapshot = (request.snapshot, image) if image is not None else None
    with outputs_together(replace=request.force):  # a run that wrote these outputs meanwhile is not overwritten
        record = result.write(request.out, sidecar(request.out), request.save_grids, snapshot, request.save_poses)
    return ScanOutcome(result, record, request.snapshot if image is not None else None)


def _check_space(request: ScanRequest, config: PipelineConfig, survey) -> None:
    """After the survey, before fusion: room on disk for the outputs (estimated from the survey)."""
    grids = grid_shape(config.fusion, survey.extent_m) if request.save_grids is not None else None
    mesh, grid_files = output_bytes(survey.surface_area_m2, config.fusion.voxel_size, grids,
                                    predicted=config.completion is not None)
    needs = {request.out: mesh}
    if request.save_grids is not None:
        needs[Path(request.save_grids) / "level0.npz"] = grid_files
    check_output_space(needs)


def _snapshot(request: ScanRequest, result: PipelineResult):
    """The snapshot's image ((H, W, 3) uint8), timed as 'snapshot'; None when none is asked for."""
    if request.snapshot is None:
        return None
    from viz.render import RenderConfig
    from viz.snapshot import pipeline_snapshot

    t = time.perf_counter()
    image = pipeline_snapshot(result, RenderConfig(view=request.snapshot_view))
    result.timings["snapshot"] = time.perf_counter() - t
    return image
