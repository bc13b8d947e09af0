"""``sc-eval``: score a prediction folder (``sc-predict``) against its split.

    sc-eval --pred PRED --split-dir TESTDIR [--report PREFIX]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from reconstruct.runtime.commands import run_command
from reconstruct.runtime.errors import InputError


def build_parser() -> argparse.ArgumentParser:
    from complete.evaluation.scoring import MESH_DENSITY, MESH_THRESHOLD, TARGETS

    p = argparse.ArgumentParser(
        prog="sc-eval",
        description="Score a prediction folder (sc-predict) against its sc-datagen split: TDF L1 over four regions "
                    "(and the uncompleted input's), semantic accuracy and IoU on the vis and int voxel sets, and, "
                    "when the folder has meshes, Chamfer distance and F-score against the complete mesh. Writes "
                    "PREFIX.json and PREFIX.md.")
    p.add_argument("--pred", required=True, type=Path, metavar="PRED", help="prediction folder written by sc-predict")
    p.add_argument("--split-dir", required=True, type=Path, metavar="TESTDIR", help="the split it predicts")
    p.add_argument("--report", type=Path, metavar="PREFIX", help="writes PREFIX.json and PREFIX.md (default PRED/eval)")
    p.add_argument("--threshold", type=float, default=MESH_THRESHOLD, metavar="M",
                   help="F-score threshold, metres (default %(default)s)")
    p.add_argument("--density", type=float, default=MESH_DENSITY, metavar="N",
                   help="mesh points sampled per square metre (default %(default)g)")
    p.add_argument("--target", default="split", choices=TARGETS,
                   help="split: the split's own target (the complete scan's, for sc-datagen --targets complete-scan; "
                        "default); paper: the complete mesh's TDF, the paper's (the same for the paper's data)")
    p.add_argument("--force", action="store_true", help="overwrite an existing report")
    p.add_argument("-v", "--verbose", action="count", default=0, help="more logging (-vv for debug)")
    return p


def run(args) -> int:
    from complete.evaluation.report import report_paths, write_report
    from complete.evaluation.scoring import evaluate
    from reconstruct.runtime.outputs import check_outputs, outputs_together

    prefix = args.report if args.report is not None else args.pred / "eval"
    if args.report is None and not args.pred.is_dir():
        raise InputError(f"{args.pred}: no such folder (expected a prediction folder written by sc-predict)")
    read = [args.pred / "prediction.json", args.split_dir / "manifest.json"]
    if args.pred.is_dir():
        read += sorted(args.pred.iterdir())
    check_outputs(report_paths(prefix), force=args.force, inputs=read)
    t = time.perf_counter()
    report = evaluate(args.pred, args.split_dir, density=args.density, threshold=args.threshold, target=args.target)
    with outputs_together(replace=args.force):
        json_path, md_path = write_report(report, prefix)
    l1 = report["l1"]
    mesh = report["mesh"]
    tail = f", F-score {mesh['fscore']:.1%} at {mesh['threshold'] * 100:g} cm" if mesh is not None else ""
    print(f"sc-eval: {report['method']} on {report['scenes']} scenes: L1 {l1['prediction']['entire']:.3f} "
          f"(input {l1['input']['entire']:.3f}), unknown {l1['prediction']['unknown']:.3f} (input "
          f"{l1['input']['unknown']:.3f}), vis accuracy {report['semantics']['vis']['class_avg_accuracy']:.1%}{tail} "
          f"in {time.perf_counter() - t:.1f} s -> {json_path}, {md_path}", file=sys.stderr)
    return 0


def main(argv=None) -> int:
    return run_command("sc-eval", build_parser(), run, argv, interrupted="interrupted; nothing was written")


if __name__ == "__main__":
    sys.exit(main())
