"""Per-scan adaptation on a real scan (``sc-reconstruct --adapt SECONDS``), by budget.

On ``../shared/data/hololens2_000``, as in ``benchmarks/real_scan.py``: the input is every other
frame of the first half of the sequence, the adaptation sees only those, and the reference is the
fusion of all 187 frames. For each budget (0: no adaptation) the default completed mesh's F-score
at 5 cm, the completed surface's area, own accuracy and share in space the whole scan saw through,
and what the adaptation did (pairs, steps, seconds, loss), with the CPU.

    .venv/bin/python benchmarks/adapt.py [--budgets 0 60 180 600] [--weights DIR] [--min-confidence P]

Writes benchmarks/results/adapt.json and prints a Markdown table.
"""
from __future__ import annotations

import argparse
import json
import resource
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
OUT = ROOT / "benchmarks" / "results" / "adapt.json"


def main(argv=None) -> int:
    from real_scan import DATA, DENSITY, fuse, mesh_scores

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--rgbd", type=Path, default=DATA)
    p.add_argument("--weights", type=Path, help="ScanComplete weights (default: the shipped ones)")
    p.add_argument("--budgets", type=float, nargs="+", default=[0, 60, 180, 600])
    p.add_argument("--min-confidence", type=float, help="the confidence threshold (default: the shipped default)")
    p.add_argument("--out", type=Path, default=OUT)
    args = p.parse_args(argv)
    if not args.rgbd.is_dir():
        print(f"adapt: {args.rgbd} is missing (the shared HoloLens sequence); nothing to measure", file=sys.stderr)
        return 2
    from complete.evaluation.scoring import surface_samples
    from complete.network.numerics import cpu_description
    from complete.network.shipped import shipped_weights
    from complete.adapt import AdaptConfig
    from complete.config import CompletionConfig
    from complete.pipeline import Pipeline, PipelineConfig
    from reconstruct.readers import load_frames

    weights = str(args.weights or shipped_weights())
    frames = load_frames(args.rgbd)
    n = len(frames)
    half = [frames[i] for i in range(0, n // 2, 2)]
    gt = fuse(frames, 0.047)
    inp = fuse(half, 0.047)
    lo, hi = gt.mesh.bounds
    bounds = np.stack([lo - 0.05, hi + 0.05])
    ref_points = surface_samples(gt.mesh.vertices, gt.mesh.faces, bounds, DENSITY, seed=1)
    input_points = surface_samples(inp.mesh.vertices, inp.mesh.faces, bounds, DENSITY, seed=2)
    base = mesh_scores(inp.mesh, gt, ref_points, input_points, inp.grids.finest, bounds)
    rows = {}
    for budget in args.budgets:
        completion = CompletionConfig(weights=weights, adapt=AdaptConfig(seconds=float(budget)) if budget > 0 else None)
        if args.min_confidence is not None:
            completion = replace(completion, restraint=replace(completion.restraint, min_confidence=args.min_confidence))
        config = PipelineConfig(completion=completion, progress=False)
        pipeline = Pipeline(config)
        t = time.perf_counter()
        run = pipeline.run(half)
        wall = time.perf_counter() - t
        scores = mesh_scores(run.mesh, gt, ref_points, input_points, run.completion.grid, bounds)
        rows[f"{budget:g}"] = {"budget_s": budget, "wall_s": round(wall, 1),
                               "adapt_s": round(run.timings.get("adapt", 0.0), 1),  # within the budget?
                               "fscore": scores["fscore"],
                               "fscore_gain": scores["fscore"] - base["fscore"],
                               "completed_area_m2": scores["completed_area_m2"],
                               "completed_accuracy": scores["completed_accuracy"],
                               "completed_seen_free": scores["completed_seen_free"],
                               "adaptation": pipeline.adaptation if budget > 0 else None}
        print(f"budget {budget:g} s: {json.dumps(rows[f'{budget:g}'], default=float)}", file=sys.stderr)
    doc = {"data": str(args.rgbd), "frames": n, "input_frames": len(half), "weights": weights,
           "fused_fscore": base["fscore"], "rows": rows, "machine": cpu_description(),
           "max_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=2, default=float))
    print("| budget (s) | wall (s) | F@5cm (gain over fused) | completed m^2 | own accuracy | seen through | pairs | "
          "steps | s per step |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows.values():
        a = r["adaptation"] or {}
        per_step = a["seconds_training"] / a["steps"] if a.get("steps") else float("nan")
        print(f"| {r['budget_s']:g} | {r['wall_s']:.0f} | {100 * r['fscore']:.1f}% ({100 * r['fscore_gain']:+.1f}) | "
              f"{r['completed_area_m2']:.1f} | {100 * r['completed_accuracy']:.1f}% | "
              f"{100 * r['completed_seen_free']:.2f}% | {a.get('pairs', '-')} | {a.get('steps', '-')} | {per_step:.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
