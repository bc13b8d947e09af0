"""The shipped weights on their splits: what the model card reports.

``sc-predict`` and ``sc-eval`` of the weights (default: the shipped ``cpu`` ones) on each split
given, with meshes: TDF L1 against the split's target (and the paper's, the complete mesh's TDF,
where the split keeps it), semantic class-average accuracy on visible voxels, the mesh's F-score at
5 cm against the complete mesh with its gain over the fused surface's, and the completed surface's
own accuracy and shares in space the target sees through, below the floor and outside the room.

    .venv/bin/python benchmarks/shipped_eval.py --split-dir data/scan/val data/scan/test data/test

Writes benchmarks/results/shipped.json; the predictions and reports go to ``--work`` (git-ignored).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
OUT = ROOT / "benchmarks" / "results" / "shipped.json"


def summary(report: dict) -> dict:
    """The figures of an sc-eval report that the model card shows."""
    l1 = report["l1"]
    mesh = report.get("mesh") or {}
    vis = report["semantics"]["vis"]
    return {"l1": l1["prediction"], "input_l1": l1["input"], "semantic_vis_class_avg": vis["class_avg_accuracy"],
            "fscore": mesh.get("fscore"), "input_fscore": (mesh.get("input") or {}).get("fscore"),
            "fscore_gain": mesh.get("fscore_gain"), "completed": mesh.get("completed"),
            "seconds_per_scene": report.get("seconds_per_scene")}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--split-dir", type=Path, nargs="+", required=True)
    p.add_argument("--weights", type=Path, help="default: the shipped cpu weights")
    p.add_argument("--work", type=Path, default=ROOT / "runs" / "shipped-eval")
    p.add_argument("--out", type=Path, default=OUT)
    args = p.parse_args(argv)
    from complete.evaluation.methods import MethodOptions
    from complete.evaluation.predictions import produce
    from complete.evaluation.report import write_report
    from complete.evaluation.scoring import evaluate
    from complete.network.numerics import cpu_description
    from complete.network.shipped import SHIPPED

    weights = args.weights or SHIPPED
    doc = {"weights": str(weights), "machine": cpu_description(), "splits": {}}
    t0 = time.perf_counter()
    for split_dir in args.split_dir:
        manifest = json.loads((split_dir / "manifest.json").read_text())
        name = f"{split_dir.parent.name}-{split_dir.name}" if split_dir.parent.name != "data" else split_dir.name
        pred = args.work / name
        produce(split_dir, pred, "ours", MethodOptions(weights=weights), force=True)
        config = manifest.get("config") or {}
        entry = {"split": manifest.get("split"), "seed": manifest.get("seed"), "scenes": len(manifest.get("shards", [])),
                 "targets": config.get("targets", "paper"), "grid_extent": config.get("grid_extent", "scene"),
                 "trajectory": (config.get("scan") or {}).get("trajectory", "views"), "data": str(split_dir)}
        for target in ("split", "paper"):
            report = evaluate(pred, split_dir, target=target)
            write_report(report, args.work / f"{name}-{target}")
            entry[target] = summary(report)
            if entry["targets"] == "paper":
                break  # the same target
        doc["splits"][name] = entry
        print(f"{name}: {json.dumps(entry, default=float)[:400]}", file=sys.stderr)
    doc["seconds"] = round(time.perf_counter() - t0, 1)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=2, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
