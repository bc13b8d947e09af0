"""Warnings about single frames, folded into one line per kind of problem.

A scan of 1,000 frames whose depth is all invalid would otherwise log 1,000 lines. Readers and
fusion note each problem in a :class:`FrameWarnings` (``warn(kind, source)``), and the pipeline
reports one line per kind at the end of a stage: how many frames, why, and the first file. At
logging level INFO (``sc-reconstruct -v``) every occurrence is logged as well, as it happens.
"""
from __future__ import annotations

import logging
import threading


class FrameWarnings:
    """Per-frame problems by kind (a short reason, such as "depth is 0 everywhere; frame skipped").

    Thread-safe: frames are decoded on several threads. A frame noted twice for the same kind (the
    survey and fusion both read it) counts, and is listed, once.
    """

    def __init__(self, logger: logging.Logger | None = None):
        self.log = logger or logging.getLogger("reconstruct")
        self._lock = threading.Lock()
        self._sources: dict[str, dict[str, None]] = {}  # kind -> sources, in order of arrival

    def warn(self, kind: str, source: str) -> None:
        """Note that frame ``source`` (its file, or a name) has problem ``kind``."""
        with self._lock:
            sources = self._sources.setdefault(kind, {})
            new = source not in sources
            sources[source] = None
        if new and self.log.isEnabledFor(logging.INFO):
            self.log.warning("%s: %s", source, kind)

    def summary(self) -> list[tuple[str, int, str]]:
        """(kind, frames, first frame) for each kind noted, in order of arrival."""
        with self._lock:
            return [(kind, len(sources), next(iter(sources))) for kind, sources in self._sources.items()]

    def report(self, frames: int) -> None:
        """One warning per kind, out of ``frames`` frames, naming the first frame; then forgets them."""
        for kind, count, first in self.summary():
            more = "" if count == 1 else "; -v lists them all"
            self.log.warning("%d of %d frames: %s (first: %s%s)", count, frames, kind, first, more)
        self.clear()

    def clear(self) -> None:
        with self._lock:
            self._sources = {}


def note(warnings: FrameWarnings | None, logger: logging.Logger, kind: str, source: str) -> None:
    """``warnings.warn(kind, source)``, or a warning of its own when no tally is kept (callers that
    fuse a few frames, such as the training-data generator)."""
    if warnings is not None:
        warnings.warn(kind, source)
    else:
        logger.warning("%s: %s", source, kind)
