"""The completion's settings, in one place: which weights, on which device, adapted to the scan or
not, where completed surface may stand and how it is meshed.

``PipelineConfig(completion=CompletionConfig(...))`` completes a scan with them;
``PipelineConfig(completion=None)`` reconstructs only. The evaluation's ``ours`` method and per-scan
adaptation mesh a completion with the same fields, so a figure measured on a split is the mesh a
user gets.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from complete.restraint import RestraintConfig
from reconstruct.runtime.errors import InputError

#: Surfaces of a completion that can be meshed (:attr:`CompletionConfig.surface`).
COMPLETION_SURFACES = ("tdf", "signed")


@dataclass(frozen=True)
class CompletionConfig:
    """How a scan is completed and what of the completion is meshed."""

    weights: str | None = None
    """Folder of ScanComplete weights (``level0-2.safetensors`` + ``.json``, as ``sc-train``
    writes); None: those that ship with the package (``complete.network.shipped.SHIPPED``). Missing,
    truncated or mismatched weights raise :class:`CheckpointError` before any frame is read."""
    device: str = "cpu"
    """Torch device the network runs on: 'cpu', 'cuda' or 'cuda:N'."""
    adapt: object | None = None  # a complete.adapt.AdaptConfig, not imported here: adaptation imports torch
    """Per-scan adaptation before completing (:class:`complete.adapt.AdaptConfig`: the network
    fine-tuned on pairs cut from the scan's own frames for a bounded time); None: none. Only the
    ScanComplete network adapts."""
    restraint: RestraintConfig = field(default_factory=RestraintConfig)
    """Where completed surface may stand: not below the scan's floor, not just behind observed
    surfaces, only where the network is confident (:mod:`complete.restraint`)."""
    surface: str = "signed"
    """The surface of a completion that is meshed: 'signed' (the zero level of
    :func:`complete.meshing.signed_completion_field`: the fused TSDF where the input saw the
    surface, the predicted TDF signed by free space elsewhere; one surface, in place) or 'tdf'
    (the predicted TDF at its iso-level of 1 voxel, the paper's extraction: a shell about a voxel
    off either side of each surface)."""
    min_completed_faces: int = 100
    """Pieces of completed surface (the faces with a completed vertex, connected among themselves)
    with fewer faces (about 0.1 m^2 at 4.7 cm) are dropped, whether or not they touch observed
    surface: the specks a restrained completion leaves (0 keeps them)."""
    max_hole_voxels: float = 2.0
    """Completed faces that the confidence rule alone drops (``CompletionResult.unsure``) are kept
    where they form a piece enclosed by the surface that is kept and no vertex of it lies farther
    than this (voxels, along the surface) from that surface: the holes and slits that a confidence
    wavering about its threshold punches into a surface the rest of the network places, which
    follow the voxel groups (0: every such face is dropped)."""

    def __post_init__(self):
        if self.surface not in COMPLETION_SURFACES:
            raise InputError(f"the completed surface must be one of {', '.join(COMPLETION_SURFACES)}, "
                             f"got {self.surface!r}")
        if self.min_completed_faces < 0 or not self.max_hole_voxels >= 0:
            raise InputError(f"min_completed_faces and max_hole_voxels must be at least 0, got "
                             f"{self.min_completed_faces} and {self.max_hole_voxels}")
        if not isinstance(self.restraint, RestraintConfig):
            raise InputError(f"restraint must be a RestraintConfig, got {type(self.restraint).__name__}")
        if self.adapt is not None and not hasattr(self.adapt, "seconds"):
            raise InputError(f"adapt must be an AdaptConfig (complete.adapt) or None, got {self.adapt!r}")
