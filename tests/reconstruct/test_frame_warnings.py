"""Per-frame warnings folded into one line per kind."""
import logging

from reconstruct.frame_warnings import FrameWarnings

LOG = logging.getLogger("reconstruct.test")


def test_one_line_per_kind_naming_the_first_frame(caplog):
    warnings = FrameWarnings(LOG)
    for i in range(1000):
        warnings.warn("depth is 0 everywhere; frame skipped", f"depth/{i:05d}.png")
    warnings.warn("depth is 0 everywhere; frame skipped", "depth/00000.png")  # the same frame again
    warnings.warn("colour is 16-bit; converted", "rgb/00003.png")
    assert caplog.records == []  # nothing until the report, at the default level
    warnings.report(1200)
    assert [r.getMessage() for r in caplog.records] == [
        "1000 of 1200 frames: depth is 0 everywhere; frame skipped (first: depth/00000.png; -v lists them all)",
        "1 of 1200 frames: colour is 16-bit; converted (first: rgb/00003.png)"]
    caplog.clear()
    warnings.report(1200)
    assert caplog.records == []  # reported once


def test_verbose_lists_every_frame_once(caplog):
    caplog.set_level(logging.INFO, logger="reconstruct.test")
    warnings = FrameWarnings(LOG)
    for name in ("a.png", "b.png", "a.png"):
        warnings.warn("depth is 0 everywhere", name)
    assert [r.getMessage() for r in caplog.records] == ["a.png: depth is 0 everywhere", "b.png: depth is 0 everywhere"]
