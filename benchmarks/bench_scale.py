"""Completion at scale: a scene larger than memory allows in one pass, through tiled inference.

Completes one synthetic partial scan of the given size (voxels at 4.7 cm, x, y (up), z; the
coarser levels halve it) through all three levels of a preset, with weights from a fixed seed,
in this process, and reports the tiles each level used, the seconds per level and the peak RSS.
The tiles come from the memory available (``max_memory``: half of it by default), as in
``sc-reconstruct``.

    .venv/bin/python benchmarks/bench_scale.py --size 600x64x600
    .venv/bin/python benchmarks/bench_scale.py --size 1480x64x1230   # the paper's largest scene

Appends a row to benchmarks/results/scale.json.
"""
from __future__ import annotations

import argparse
import json
import resource
import time
from pathlib import Path

import numpy as np

OUT = Path(__file__).parent / "results" / "scale.json"


def main() -> None:
    from bench_completion import make_model, make_scans
    from complete.network.numerics import cpu_description

    from complete.network.hierarchy import LevelRunner, memory_available

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", default="600x64x600", help="finest grid, voxels (x, y up, z)")
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--max-memory-gb", type=float, default=None, help="activation budget (default: half the available memory)")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()
    shape = tuple(int(v) for v in args.size.split("x"))
    available = memory_available()
    model = make_model(args.preset, "auto")
    model.max_memory = int(args.max_memory_gb * 2 ** 30) if args.max_memory_gb else None
    scans = make_scans(shape)
    tilings = []
    for lv, scan in enumerate(scans):
        runner = LevelRunner(model.nets[lv], model.device, model.numerics, model.max_memory)
        t = runner.tiling(scan.shape[1:])
        tilings.append({"level": lv, "cells": list(t.shape), "tile": list(t.size), "tiles": t.count})
    t0 = time.perf_counter()
    out = model.complete_levels(scans)
    total = time.perf_counter() - t0
    row = {"shape": list(shape), "voxels": int(np.prod(shape)), "preset": args.preset,
           "numerics": model.numerics.mode, "available_gb": round(available / 2 ** 30, 1),
           "max_memory_gb": args.max_memory_gb, "tilings": tilings,
           "levels_s": [round(o[2], 1) for o in out], "total_s": round(total, 1),
           "s_per_mvoxel": round(total / (np.prod(shape) / 1e6), 2),
           "peak_rss_gb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2 ** 20, 2),
           "tdf_range": [float(out[0].tdf.min()), float(out[0].tdf.max())], "machine": cpu_description()}
    rows = json.loads(args.out.read_text()) if args.out.exists() else []
    rows.append(row)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(rows, indent=1))
    print(json.dumps({k: row[k] for k in ("shape", "tilings", "levels_s", "total_s", "peak_rss_gb", "available_gb")}))


if __name__ == "__main__":
    import sys

    sys.path.insert(0, str(Path(__file__).parent))
    main()
