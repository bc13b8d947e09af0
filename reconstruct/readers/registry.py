"""The registry of layouts: each module of :mod:`reconstruct.readers.layouts` registers one
:class:`Layout`, and format detection tries them in ``rank`` order."""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from reconstruct.readers.frames import FrameRecord
from reconstruct.types import Intrinsics


@dataclass(frozen=True)
class Listing:
    """What a layout's loader finds in a sequence folder, before any image is decoded."""

    records: list[FrameRecord]  #: every frame's files and pose, in order
    intrinsics: Intrinsics  #: of the depth images
    decode: dict  #: the layout's :class:`DecodeOptions` besides the intrinsics (depth_scale, ...)


@dataclass(frozen=True)
class Layout:
    """A dataset layout: a detector (does this folder look like it?) and a loader."""

    name: str  #: the ``format=`` name
    looks_for: str  #: what the detector checks, for the "unknown layout" message
    detect: Callable[[Path], bool]
    load: Callable[[Path, bool], Listing]  #: (folder, poses required) -> listing
    #: Detection order, lowest first; a layout whose detector also accepts another layout's
    #: folders ranks after it. It also orders ``FORMATS``.
    rank: int


_REGISTERED: dict[str, Layout] = {}


def register(layout: Layout) -> Layout:
    """Add ``layout`` to the registry; its name and rank must be new."""
    clash = next((known for known in _REGISTERED.values()
                  if known.name == layout.name or known.rank == layout.rank), None)
    if clash is not None:
        raise ValueError(f"layout {layout.name!r} (rank {layout.rank}) clashes with the registered "
                         f"{clash.name!r} (rank {clash.rank})")
    _REGISTERED[layout.name] = layout
    return layout


def registered() -> dict[str, Layout]:
    """The registered layouts by name, in detection order."""
    return {layout.name: layout for layout in sorted(_REGISTERED.values(), key=lambda layout: layout.rank)}
