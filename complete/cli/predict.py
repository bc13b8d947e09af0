"""``sc-predict``: a method's predictions over every scene of a split, for ``sc-eval``.

    sc-predict --split-dir TESTDIR --out-dir PRED [--method ours|input|poisson|blockwise] [--weights DIR]
               [--mesh/--no-mesh]
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

from reconstruct.runtime.commands import run_command


def build_parser() -> argparse.ArgumentParser:
    from complete.evaluation.methods import METHODS

    p = argparse.ArgumentParser(
        prog="sc-predict",
        description="Complete every scene of an sc-datagen split with a method and write a prediction folder "
                    "(per shard scene-NNNNNN.npz with tdf and labels on the level-0 grid, the mesh as "
                    "scene-NNNNNN.ply, and prediction.json) for sc-eval.",
        epilog="Methods: " + "; ".join(f"{m.name}: {m.description}" for m in METHODS.values()))
    p.add_argument("--split-dir", required=True, type=Path, metavar="TESTDIR",
                   help="the split to predict (a folder sc-datagen wrote, usually the test split)")
    p.add_argument("--out-dir", required=True, type=Path, metavar="PRED", help="prediction folder to write")
    p.add_argument("--method", default="ours", choices=sorted(METHODS), help="default %(default)s")
    p.add_argument("--weights", type=Path, metavar="DIR",
                   help="ScanComplete weights (level0-2.safetensors + .json, as sc-train writes) for --method ours "
                        "and blockwise; default: the weights that ship with the package")
    p.add_argument("--mesh", action=argparse.BooleanOptionalAction, default=True,
                   help="also write each scene's output mesh (PLY; default: yes)")
    p.add_argument("--device", default="cpu", help="torch device for learned methods (cpu, cuda, cuda:N)")
    p.add_argument("--level", type=int, default=0, metavar="L",
                   help="hierarchy level to predict and evaluate (0 = 4.7 cm, default; 1 = 9.4 cm for the ablations)")
    p.add_argument("--min-confidence", type=float, default=None, metavar="P",
                   help="--method ours: keep completed surface in the mesh only where the prediction's confidence in "
                        "it is at least P (default: sc-reconstruct's)")
    p.add_argument("--unrestrained", action="store_true",
                   help="--method ours: keep completed surface below the floor and behind observed surfaces and walls "
                        "in the mesh too")
    p.add_argument("--force", action="store_true", help="write into a prediction folder that already holds files")
    p.add_argument("-v", "--verbose", action="count", default=0, help="more logging (-vv for debug)")
    return p


def run(args) -> int:
    from complete.evaluation.methods import MethodOptions
    from complete.evaluation.predictions import produce
    from complete.restraint import RestraintConfig

    restraint = RestraintConfig()
    if args.unrestrained:
        restraint = replace(restraint, below_floor=False, behind_voxels=0, wall_height=0.0)
    if args.min_confidence is not None:
        restraint = replace(restraint, min_confidence=args.min_confidence)
    t = time.perf_counter()
    record = produce(args.split_dir, args.out_dir, args.method,
                     MethodOptions(args.weights, args.device, args.mesh, args.level, restraint), force=args.force)
    n = len(record["scenes"])
    print(f"sc-predict: {args.method} on {n} scenes in {time.perf_counter() - t:.1f} s "
          f"({record['seconds_total'] / max(n, 1):.2f} s per scene) -> {args.out_dir}", file=sys.stderr)
    return 0


def main(argv=None) -> int:
    return run_command("sc-predict", build_parser(), run, argv, interrupted="interrupted; nothing was written")


if __name__ == "__main__":
    sys.exit(main())
