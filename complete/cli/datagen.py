"""``sc-datagen``: procedural training data for ScanComplete, self-supervised pairs from RGB-D
sequences, or a preview of one scene.

    sc-datagen --out-dir DIR --scenes N --seed S --split train|val|test [--workers K] [--engine local|ADDRESS]
    sc-datagen --rgbd SEQ [SEQ ...] --out-dir DIR [--pairs N] [--keep P] [--segments K] [--seed S] [--engine ...]
    sc-datagen --preview SEED --out preview.png
"""
from __future__ import annotations

import argparse
import logging
import sys
import time
from dataclasses import replace
from functools import partial
from pathlib import Path

from reconstruct.runtime.commands import run_command
from reconstruct.runtime.engine import add_engine_arguments, engine_config
from reconstruct.runtime.errors import InputError

log = logging.getLogger("sc-datagen")


def build_parser() -> argparse.ArgumentParser:
    from complete.selfsup.pairs import PairConfig
    from complete.synth.datagen import SPLITS
    from complete.synth.pairs import GRID_EXTENTS, TARGETS
    from complete.synth.scan import SCANS
    from complete.synth.scene import PRESETS

    p = argparse.ArgumentParser(
        prog="sc-datagen",
        description="Generate ScanComplete training data: procedural apartments, scanned virtually and fused "
                    "with the reconstruct/ TSDF fusion, with complete TDF and semantic targets. Resumes: "
                    "scenes already in --out-dir are skipped.")
    p.add_argument("--out-dir", type=Path, metavar="DIR", help="the split's folder to write (shards + manifest.json)")
    p.add_argument("--out", type=Path, metavar="PNG", help="with --preview: the PNG to write")
    p.add_argument("--scenes", type=int, default=None, metavar="N", help="number of scenes in the split")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="base seed of the split (default 0)")
    p.add_argument("--split", default="train", choices=SPLITS,
                   help="train/val: crops; test: whole-scene volumes (default train)")
    add_engine_arguments(p, "scenes (or sequences of --rgbd)", "--out-dir and the sequences")
    p.add_argument("--preset", default="default", choices=sorted(PRESETS),
                   help="scene distribution: default (1-8 rooms, 3x3 m to ~15x15 m), two-room, small, large")
    p.add_argument("--scan", default="views", choices=sorted(SCANS),
                   help="views: the paper's cameras, one per floor-plan region, and a Kinect-class sensor (default); "
                        "handheld: walking loops through a room or a few, tracking drift, returns lost or smeared at "
                        "depth edges and on dark surfaces, glass and screens")
    p.add_argument("--grid-extent", default="scene", choices=GRID_EXTENTS,
                   help="scene: the grids cover the whole scene (default); scan: only what lies within 2.5 m of the "
                        "cameras' footprint, as a real scan's grid covers what was scanned (it may end mid-room)")
    p.add_argument("--targets", default="paper", choices=TARGETS,
                   help="paper: the TDF of the complete scene mesh (Dai et al. 2018; default); complete-scan: that of "
                        "the surfaces visible from the rooms' free space, with the voxels a complete scan knows and "
                        "the paper's target beside it")
    r = p.add_argument_group("pairs from RGB-D sequences", "--rgbd: a training folder of self-supervised pairs "
                             "(input: part of a sequence's frames fused; target: all of them), for sc-train --mix")
    r.add_argument("--rgbd", type=Path, nargs="+", metavar="SEQ", help="RGB-D sequence folders (any sc-reconstruct "
                   "layout)")
    r.add_argument("--pairs", type=int, default=PairConfig.pairs, metavar="N",
                   help="pairs per sequence (default %(default)s)")
    r.add_argument("--keep", type=float, default=PairConfig.keep, metavar="P",
                   help="share of the frames in a pair's input (default %(default)s)")
    r.add_argument("--segments", type=int, default=PairConfig.segments, metavar="K",
                   help="the input's frames as K runs of the trajectory (0: scattered; default %(default)s)")
    r.add_argument("--stride", type=int, default=1, metavar="N", help="read every N-th frame (default 1)")
    p.add_argument("--preview", type=int, default=None, metavar="SEED",
                   help="render the scene of this seed and its partial scan side by side into --out (a PNG)")
    p.add_argument("--force", action="store_true", help="with --preview: overwrite an existing PNG")
    p.add_argument("-v", "--verbose", action="count", default=0, help="more logging (-vv for debug)")
    return p


def run(args) -> int:
    if args.preview is not None:
        from complete.synth.preview import preview

        if args.out is None or args.out_dir is not None:
            raise InputError("--preview SEED writes one image: give --out FILE.png (and no --out-dir)")
        t = time.perf_counter()
        path = preview(args.preview, args.out, args.preset, args.force)
        print(f"sc-datagen: preview of scene {args.preview} -> {path} ({time.perf_counter() - t:.1f} s)", file=sys.stderr)
        return 0
    if args.out_dir is None or args.out is not None:
        raise InputError("sc-datagen writes a split into --out-dir DIR (--out FILE is for --preview)")
    if args.rgbd is not None:
        return _pairs(args)
    if args.scenes is None:
        raise InputError("--scenes N is required (or --preview SEED)")
    from complete.synth.datagen import generate
    from complete.synth.pairs import data_config
    from complete.synth.scan import SCANS

    t = time.perf_counter()
    config = replace(data_config(args.preset), targets=args.targets, scan=SCANS[args.scan], grid_extent=args.grid_extent)
    manifest = generate(args.out_dir, args.scenes, args.seed, args.split, args.workers, config, engine=engine_config(args))
    counts = manifest["counts"]
    print(f"sc-datagen: {counts['scenes']} {args.split} scenes, {counts['frames']} frames, crops per level "
          f"{counts['crops']} in {time.perf_counter() - t:.1f} s -> {args.out_dir}", file=sys.stderr)
    return 0


def _pairs(args) -> int:
    """``--rgbd``: self-supervised pairs (:mod:`complete.selfsup.generate`)."""
    from complete.pipeline import PipelineConfig
    from complete.selfsup.generate import generate_pairs
    from complete.selfsup.pairs import PairConfig
    from reconstruct.readers import load_frames

    if args.scenes is not None:
        raise InputError("--rgbd makes --pairs N pairs of each sequence; --scenes is for procedural data")
    config = PairConfig(keep=args.keep, segments=args.segments, pairs=args.pairs, seed=args.seed)
    t = time.perf_counter()
    manifest = generate_pairs(args.out_dir, args.rgbd, partial(load_frames, stride=args.stride), aligned_frame, config,
                              PipelineConfig().fusion, engine=engine_config(args))
    counts = manifest["counts"]
    print(f"sc-datagen: {counts['scenes']} pairs of {len(args.rgbd)} sequence(s), crops per level {counts['crops']} "
          f"in {time.perf_counter() - t:.1f} s -> {args.out_dir}", file=sys.stderr)
    return 0


def aligned_frame(frames):
    """A sequence's gravity-aligned frame (4x4 world_from_aligned), as ``sc-reconstruct`` finds it."""
    from complete.pipeline import Pipeline, PipelineConfig

    return Pipeline(PipelineConfig(completion=None)).survey(frames).alignment.world_from_aligned


def main(argv=None) -> int:
    return run_command("sc-datagen", build_parser(), run, argv,
                       interrupted="interrupted; finished scenes are kept, run the same command to resume",
                       settings={"out": "--out-dir", "sequences": "--rgbd"})


if __name__ == "__main__":
    sys.exit(main())
