"""``sc-reconstruct``: RGB-D sequence in, mesh out: completed by the ScanComplete network with the
weights that ship with the package (or ``--weights DIR``), unless ``--no-complete``. Many scans at
once: ``--rgbd-list LIST --out-dir DIR``. The parser and its translation into a request; the run
itself is the library's (:func:`complete.run.run_scan`, :func:`complete.batch.run_batch`).

Exit codes: 0 success, 2 bad input (one line on stderr saying what and where), 3 a missing
dependency, 130 interrupted (Ctrl-C), 143 terminated (SIGTERM), 1 anything unexpected. A failed or
interrupted run leaves no output file behind (:mod:`complete.run`).
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

from reconstruct.runtime.commands import run_command
from reconstruct.runtime.engine import add_engine_arguments
from reconstruct.runtime.errors import InputError
from reconstruct.runtime.outputs import sidecar


def build_parser() -> argparse.ArgumentParser:
    from complete.config import COMPLETION_SURFACES, CompletionConfig
    from complete.run import SNAPSHOT_VIEWS, ScanRequest
    from reconstruct.fusion import FusionConfig
    from reconstruct.readers import FORMATS
    from reconstruct.trajectory import POSE_SOURCES
    from viz.mesh import MESH_COLORS, MeshConfig

    p = argparse.ArgumentParser(
        prog="sc-reconstruct",
        description="Fuse an RGB-D sequence with Open3D into ScanComplete grids (4.7 / 9.4 / 18.8 cm) "
                    "and write a coloured mesh.")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--rgbd", type=Path, metavar="DIR", help="RGB-D sequence folder")
    src.add_argument("--demo", action="store_true",
                     help="reconstruct the embedded demo scan (a procedural room rendered with Open3D)")
    src.add_argument("--rgbd-list", type=Path, metavar="LIST",
                     help="many scans: a text file with one RGB-D sequence folder per line, each reconstructed as "
                          "--rgbd FOLDER --out DIR/NAME.ply would be, into --out-dir DIR (NAME: the folder's name); "
                          "scans already there are skipped, a scan that fails does not stop the others, and "
                          "DIR/summary.tsv says how each went")
    p.add_argument("--out", type=Path, metavar="MESH",
                   help="output mesh; .ply (binary), .obj or .glb")
    b = p.add_argument_group("many scans (--rgbd-list)")
    b.add_argument("--out-dir", type=Path, metavar="DIR", help="the folder of the scans' outputs (existing)")
    b.add_argument("--mesh-format", default="ply", choices=("ply", "obj", "glb"),
                   help="the scans' mesh format (default %(default)s)")
    b.add_argument("--snapshots", action="store_true", help="also write each scan's snapshot, DIR/NAME.png")
    add_engine_arguments(b, "scans", "the scans and --out-dir")
    p.add_argument("--format", default="auto", choices=FORMATS, help="dataset layout (default: detect)")
    p.add_argument("--poses", default="file", choices=POSE_SOURCES,
                   help="camera poses: file, the layout's pose files; estimate, tracked from the frames' colour and "
                        "depth with Open3D's RGB-D odometry, registration and pose graph (pose files may then be "
                        "missing; default %(default)s)")
    p.add_argument("--save-poses", type=Path, metavar="FILE",
                   help="also write the camera poses fused: one line per frame, its source file and its 4x4 "
                        "camera-to-world matrix row by row (metres)")
    p.add_argument("--stride", type=int, default=1, metavar="N", help="use every N-th frame")
    p.add_argument("--max-frames", type=int, default=None, metavar="N", help="use at most N frames")
    p.add_argument("--voxel-size", type=float, default=FusionConfig.voxel_size, metavar="M",
                   help="finest voxel size in metres (default %(default)s; coarser levels double it)")
    p.add_argument("--max-depth", type=float, default=None, metavar="M",
                   help=f"ignore depth beyond M metres (default {FusionConfig.max_depth})")
    p.add_argument("--depth-scale", type=float, default=None, metavar="N",
                   help="raw depth units per metre (default: the layout's, 1000 or TUM's 5000)")
    p.add_argument("--device", default=FusionConfig.device,
                   help="the device of Open3D's fusion and of the network: cpu, cuda or cuda:N (default %(default)s)")
    p.add_argument("--weights", type=Path, metavar="DIR",
                   help="complete the scan with these ScanComplete weights (a folder of level0-2 .safetensors + "
                        ".json, as sc-train writes; default: the weights that ship with the package)")
    p.add_argument("--no-complete", action="store_true", help="reconstruction only, even with --weights")
    p.add_argument("--color", default=MeshConfig.color, choices=MESH_COLORS,
                   help="vertex colours of a completed mesh: rgb, the fused colour (carried from the nearest fused "
                        "voxel into completed surface), or semantic, the class palette (default %(default)s)")
    p.add_argument("--surface", default=CompletionConfig.surface, choices=COMPLETION_SURFACES,
                   help="the completed surface to mesh: signed, the fused TSDF where the input saw the surface and "
                        "the predicted TDF signed by free space elsewhere (one surface, in place), or tdf, the "
                        "predicted TDF at 1 voxel (the paper's: a shell a voxel off either side; default %(default)s)")
    p.add_argument("--min-confidence", type=float, default=None, metavar="P",
                   help="keep completed surface only where the prediction's confidence in it (how sharply the finest "
                        "and the next coarser level place a surface there) is at least P, in [0, 1] (default %s; 0 "
                        "keeps all)" % CompletionConfig().restraint.min_confidence)
    p.add_argument("--unrestrained", action="store_true",
                   help="keep completed surface below the scan's floor and behind observed surfaces and walls too "
                        "(default: dropped)")
    p.add_argument("--gravity", type=float, nargs=3, metavar=("GX", "GY", "GZ"),
                   help="known gravity direction in the input's world frame (default: estimated)")
    p.add_argument("--aligned", action="store_true",
                   help="write the mesh in the gravity-aligned frame (y up, floor at 0) instead of the input's")
    p.add_argument("--save-grids", type=Path, metavar="DIR",
                   help="also write DIR/level0.npz (finest), level1.npz, level2.npz (without it only the finest "
                        "level is fused, which is all the mesh needs)")
    p.add_argument("--snapshot", type=Path, metavar="PNG",
                   help="also write a side-by-side image: fused input | completed geometry (completed surface "
                        "tinted) | semantic labels (the fused input alone when the run does not complete)")
    p.add_argument("--snapshot-view", default=ScanRequest.snapshot_view, choices=SNAPSHOT_VIEWS,
                   help="camera of --snapshot: bird's-eye (ceiling cut away) or three-quarter (default %(default)s)")
    p.add_argument("--adapt", type=float, default=0.0, metavar="SECONDS",
                   help="first fine-tune the network on pairs cut from this scan's own frames for at most SECONDS "
                        "(self-supervised; nothing else is used), then complete with it (default 0: off)")
    p.add_argument("--force", action="store_true",
                   help="overwrite existing output files (--out, its JSON, --snapshot, --save-poses, the grid files); never a folder")
    p.add_argument("-v", "--verbose", action="count", default=0, help="more logging: -v lists every frame of a folded warning, -vv for debug")
    return p


def run(args) -> int:
    if args.rgbd_list is not None:
        return _run_batch(args)
    if args.out is None or args.out_dir is not None:
        raise InputError("one scan writes one mesh: give --out MESH (--out-dir DIR is for --rgbd-list)")
    batch_only = [name for name, given in (("--workers", args.workers != 1), ("--engine", args.engine is not None),
                                           ("--snapshots", args.snapshots)) if given]
    if batch_only:
        raise InputError(f"{', '.join(batch_only)} run many scans: give them with --rgbd-list LIST --out-dir DIR")
    from complete.run import run_scan

    outcome = run_scan(scan_request(args))
    outputs = f"{args.out}" + (f", {outcome.snapshot}" if outcome.snapshot is not None else "")
    print(f"sc-reconstruct: {outcome.result.summary(outcome.record['stats'])} -> {outputs} ({sidecar(args.out).name})",
          file=sys.stderr)
    return 0


def _run_batch(args) -> int:
    """``--rgbd-list``: every scan of the list, then a line of counts; exit 2 when a scan's input
    was bad, 1 when one failed otherwise."""
    from complete.batch import BatchRequest, run_batch
    from reconstruct.runtime.engine import engine_config

    if args.out is not None:
        raise InputError("--rgbd-list writes into --out-dir DIR (one NAME.ply per scan), not --out")
    scan = scan_request(args, out=Path(f"scan.{args.mesh_format}"))  # each scan's own folder and outputs replace these
    batch = BatchRequest(args.rgbd_list, args.out_dir, scan, args.mesh_format, args.snapshots, engine_config(args))
    outcome = run_batch(batch)
    print(f"sc-reconstruct: {len(outcome.rows)} scans: {outcome.count('done')} done, {outcome.count('skipped')} "
          f"skipped, {outcome.count('failed')} failed on {outcome.engine} -> {args.out_dir} ({outcome.summary.name})",
          file=sys.stderr)
    error = outcome.error()
    if error is not None:
        raise error
    return 0


def scan_request(args, out: Path | None = None):
    """The :class:`complete.run.ScanRequest` that the arguments ask for (``out``: instead of ``--out``)."""
    from complete.run import FrameSource, ScanRequest

    frames = FrameSource(None if args.demo else args.rgbd, args.format, args.stride, args.max_frames,
                         args.depth_scale, args.max_depth)
    return ScanRequest(frames, out if out is not None else args.out, pipeline_config(args), args.snapshot,
                       args.snapshot_view, args.save_poses, args.save_grids, args.force)


def pipeline_config(args):
    """The :class:`PipelineConfig` that the arguments ask for (grids fused for completion and
    ``--save-grids``; the run turns completion off when no weights ship)."""
    from complete.config import CompletionConfig
    from complete.pipeline import PipelineConfig
    from reconstruct.fusion import FusionConfig
    from reconstruct.tracking import TrackingConfig
    from viz.mesh import MeshConfig

    fusion = FusionConfig(voxel_size=args.voxel_size, device=args.device,
                          **({"max_depth": args.max_depth} if args.max_depth is not None else {}))
    if not 0 <= args.adapt < float("inf"):
        raise InputError(f"--adapt must be a number of seconds >= 0, got {args.adapt}")
    restraint = CompletionConfig().restraint  # checked with --no-complete too
    if args.unrestrained:
        restraint = replace(restraint, below_floor=False, behind_voxels=0, wall_height=0.0)
    if args.min_confidence is not None:
        restraint = replace(restraint, min_confidence=args.min_confidence)
    completion = None
    if not args.no_complete:
        adapt = None
        if args.adapt > 0:
            from complete.adapt import AdaptConfig

            adapt = AdaptConfig(seconds=args.adapt)
        completion = CompletionConfig(weights=str(args.weights) if args.weights is not None else None,
                                      device=args.device, restraint=restraint, surface=args.surface,
                                      adapt=adapt)
    elif args.adapt != 0:
        raise InputError("--adapt fine-tunes the network that completes the scan; it does nothing with --no-complete")
    return PipelineConfig(fusion=fusion, tracking=TrackingConfig() if args.poses == "estimate" else None,
                          gravity=tuple(args.gravity) if args.gravity else None,
                          mesh_frame="aligned" if args.aligned else "world", mesh=MeshConfig(color=args.color),
                          grids=args.save_grids is not None or completion is not None, completion=completion)


def main(argv=None) -> int:
    return run_command("sc-reconstruct", build_parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())
