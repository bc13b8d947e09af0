"""Depth units. A depth PNG holds integers; the layout says how many make a metre. A wrong guess is
off by orders of magnitude, so the median valid depth of a few frames tells it apart from a scene."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from reconstruct.readers.frames import DecodeOptions, FrameRecord
from reconstruct.readers.images import read_depth_png
from reconstruct.runtime.errors import SettingError

#: Median valid depth of a plausible RGB-D scan, metres (from a desk at arm's length to a hall).
PLAUSIBLE_MEDIAN_DEPTH_M = (0.1, 20.0)
#: Frames (spread over the sequence) whose depth is sampled at load, and every n-th pixel of them.
DEPTH_CHECK_FRAMES = 3
DEPTH_CHECK_PIXEL_STRIDE = 4
#: The depth units that datasets use, as (raw units per metre, name); the suggestion is the one
#: that puts the median nearest TYPICAL_MEDIAN_DEPTH_M.
DEPTH_UNITS = ((1.0, "whole metres"), (100.0, "centimetres"), (1000.0, "millimetres"),
               (5000.0, "TUM's 1/5000 m"), (10000.0, "0.1 mm"))
TYPICAL_MEDIAN_DEPTH_M = 2.0
#: When less than this share of the sampled depth lies within the max depth, almost nothing would
#: be fused: the depth scale is named.
BEYOND_MAX_DEPTH_SHARE = 0.01


def check_depth_units(records: list[FrameRecord], options: DecodeOptions, root: Path, given: bool = False,
                      max_depth: float | None = None) -> None:
    """Raise a :class:`~reconstruct.runtime.errors.SettingError` (an ``InputError``) when the median
    valid depth of a few frames (before any ``max_depth`` cut) is implausible at ``options.depth_scale``, or when nearly all of it lies
    beyond ``max_depth`` (metres; the fusion's, which ``options.max_depth`` overrides), saying
    which units the depth looks like and the ``depth_scale`` that reads it so. ``given``: the
    scale came from the user."""
    picks = np.unique(np.linspace(0, len(records) - 1, min(len(records), DEPTH_CHECK_FRAMES)).round().astype(int))
    samples = []
    for i in picks:
        path = records[int(i)].depth_path
        raw = read_depth_png(path, options.depth_scale)[::DEPTH_CHECK_PIXEL_STRIDE, ::DEPTH_CHECK_PIXEL_STRIDE]
        samples.append(raw[(raw > 0) & ~np.isin(raw, options.invalid_depth)])
    valid = np.concatenate(samples)
    if len(valid) == 0:
        return  # no depth to judge by; fusion says so if no frame has any
    raw_median = float(np.median(valid))
    median = raw_median / options.depth_scale
    low, high = PLAUSIBLE_MEDIAN_DEPTH_M
    max_depth = options.max_depth if options.max_depth is not None else max_depth
    beyond = max_depth is not None and np.mean(valid > max_depth * options.depth_scale) > 1 - BEYOND_MAX_DEPTH_SHARE
    if low <= median <= high and not beyond:
        return
    units = [u for u in DEPTH_UNITS if u[0] != options.depth_scale and low <= raw_median / u[0] <= high
             and (not beyond or raw_median / u[0] <= max_depth)]
    source = "{}" if given else "the layout's default"
    named = ["depth_scale"] if given else []
    found = (f"{root}: the median valid depth of {len(picks)} frames is {median:.3g} m (raw {raw_median:g} at "
             f"{options.depth_scale:g} units per metre, {source}; expected {low:g}-{high:g} m")
    found += f", and within the max depth {max_depth:g} m)" if beyond else ")"
    if not units:
        larger = " or a larger {}" if beyond else ""
        raise SettingError(f"{found}: pass the sensor's {{}} (raw units per metre){larger}", *named, "depth_scale",
                           *(["max_depth"] if beyond else []))
    scale, unit = min(units, key=lambda u: abs(np.log(raw_median / u[0] / TYPICAL_MEDIAN_DEPTH_M)))
    if scale == 1.0:
        raise SettingError(f"{found}: the depth looks like {unit} stored as 16-bit integers, too coarse to "
                           f"fuse; re-export it in millimetres, or pass {{}} 1 to fuse it anyway",
                           *named, "depth_scale")
    other = f", or a {{}} above {median:.3g} m" if beyond else ""
    raise SettingError(f"{found}: the depth looks like {unit}; pass {{}} {scale:g}{other}", *named, "depth_scale",
                       *(["max_depth"] if beyond else []))
