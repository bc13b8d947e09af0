"""``sc-complete`` and ``sc-eval``: predictions of a method on a test split, and their scores.

    sc-complete --data TESTDIR --out PRED [--method ours|input|poisson|blockwise] [--weights DIR]
                [--mesh/--no-mesh]
    sc-eval --pred PRED --data TESTDIR [--out PREFIX]

Exit codes: 0 success, 2 bad input (one line on stderr), 3 a missing dependency, 1 anything else.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from reconstruct.errors import InputError, run_command


def build_complete_parser() -> argparse.ArgumentParser:
    from .evaluate import METHODS

    p = argparse.ArgumentParser(
        prog="sc-complete",
        description="Complete every scene of an sc-datagen split with a method and write a prediction folder "
                    "(per shard scene-NNNNNN.npz with tdf and labels on the level-0 grid, the mesh as "
                    "scene-NNNNNN.ply, and prediction.json) for sc-eval.",
        epilog="Methods: " + "; ".join(f"{m.name}: {m.description}" for m in METHODS.values()))
    p.add_argument("--data", required=True, type=Path, metavar="TESTDIR", help="sc-datagen folder (a test split)")
    p.add_argument("--out", required=True, type=Path, metavar="PRED", help="prediction folder to write")
    p.add_argument("--method", default="ours", choices=sorted(METHODS), help="default %(default)s")
    p.add_argument("--weights", type=Path, metavar="DIR",
                   help="ScanComplete weights (level0-2.safetensors + .json, as sc-train writes) for --method ours "
                        "and blockwise; default: the weights that ship with the package")
    p.add_argument("--mesh", action=argparse.BooleanOptionalAction, default=True,
                   help="also write each scene's output mesh (PLY; default: yes)")
    p.add_argument("--device", default="cpu", help="torch device for learned methods (cpu, cuda, cuda:N)")
    p.add_argument("--level", type=int, default=0, metavar="L",
                   help="hierarchy level to predict and evaluate (0 = 4.7 cm, default; 1 = 9.4 cm for the ablations)")
    p.add_argument("--force", action="store_true", help="write into a prediction folder that already holds files")
    p.add_argument("-v", "--verbose", action="count", default=0, help="more logging (-vv for debug)")
    return p


def run_complete(args) -> int:
    from .evaluate import MethodOptions, produce

    t = time.perf_counter()
    record = produce(args.data, args.out, args.method, MethodOptions(args.weights, args.device, args.mesh, args.level),
                     force=args.force)
    n = len(record["scenes"])
    print(f"sc-complete: {args.method} on {n} scenes in {time.perf_counter() - t:.1f} s "
          f"({record['seconds_total'] / max(n, 1):.2f} s per scene) -> {args.out}", file=sys.stderr)
    return 0


def complete_main(argv=None) -> int:
    return run_command("sc-complete", build_complete_parser(), run_complete, argv,
                       interrupted="interrupted; nothing was written")


def build_eval_parser() -> argparse.ArgumentParser:
    from .evaluate import MESH_DENSITY, MESH_THRESHOLD

    p = argparse.ArgumentParser(
        prog="sc-eval",
        description="Score a prediction folder (sc-complete) against its sc-datagen split: TDF L1 over four regions "
                    "(and the uncompleted input's), semantic accuracy and IoU on the vis and int voxel sets, and, "
                    "when the folder has meshes, Chamfer distance and F-score against the complete mesh. Writes "
                    "PREFIX.json and PREFIX.md.")
    p.add_argument("--pred", required=True, type=Path, metavar="DIR", help="prediction folder written by sc-complete")
    p.add_argument("--data", required=True, type=Path, metavar="TESTDIR", help="the sc-datagen folder it predicts")
    p.add_argument("--out", type=Path, metavar="PREFIX", help="writes PREFIX.json and PREFIX.md (default DIR/eval)")
    p.add_argument("--threshold", type=float, default=MESH_THRESHOLD, metavar="M",
                   help="F-score threshold, metres (default %(default)s)")
    p.add_argument("--density", type=float, default=MESH_DENSITY, metavar="N",
                   help="mesh points sampled per square metre (default %(default)g)")
    p.add_argument("--force", action="store_true", help="overwrite an existing report")
    p.add_argument("-v", "--verbose", action="count", default=0, help="more logging (-vv for debug)")
    return p


def run_eval(args) -> int:
    from reconstruct.io import check_new_outputs

    from .evaluate import evaluate, report_paths, write_report

    prefix = args.out if args.out is not None else args.pred / "eval"
    if args.out is None and not args.pred.is_dir():
        raise InputError(f"{args.pred}: no such folder (expected a prediction folder written by sc-complete)")
    check_new_outputs(*report_paths(prefix), force=args.force)
    t = time.perf_counter()
    report = evaluate(args.pred, args.data, density=args.density, threshold=args.threshold)
    json_path, md_path = write_report(report, prefix)
    l1 = report["l1"]
    mesh = report["mesh"]
    tail = f", F-score {mesh['fscore']:.1%} at {mesh['threshold'] * 100:g} cm" if mesh is not None else ""
    print(f"sc-eval: {report['method']} on {report['scenes']} scenes: L1 {l1['prediction']['entire']:.3f} "
          f"(input {l1['input']['entire']:.3f}), unknown {l1['prediction']['unknown']:.3f} (input "
          f"{l1['input']['unknown']:.3f}), vis accuracy {report['semantics']['vis']['class_avg_accuracy']:.1%}{tail} "
          f"in {time.perf_counter() - t:.1f} s -> {json_path}, {md_path}", file=sys.stderr)
    return 0


def eval_main(argv=None) -> int:
    return run_command("sc-eval", build_eval_parser(), run_eval, argv, interrupted="interrupted; nothing was written")


if __name__ == "__main__":
    sys.exit(eval_main())
