"""``sc-reconstruct``: RGB-D sequence in, mesh out: completed by the ScanComplete network with the
weights that ship with the package (or ``--weights DIR``), unless ``--no-complete``. Many scans at
once: ``--rgbd-list LIST --out-dir DIR`` (:mod:`complete.cli.batch`).

Exit codes: 0 success, 2 bad input (one line on stderr saying what and where), 3 a missing
dependency, 130 interrupted (Ctrl-C), 143 terminated (SIGTERM), 1 anything unexpected. The outputs
are checked before any frame is read (their folders exist and take a new file), the memory and
disk space the run needs after the survey, before fusion. Outputs are written under temporary
names and renamed together when all are complete, so a failed or interrupted run leaves no output
file behind. Next to the mesh, ``<out>.json`` holds the
run's numbers (vertices, faces, bounding box, label histogram, seconds per stage), the resolved
config and the mesh's ``aligned_from_world`` transform (which ``sc-render`` reads). The files are
written by :meth:`PipelineResult.write`, which :meth:`PipelineResult.save` writes through too.
"""
from __future__ import annotations

import argparse
import logging
import sys
import time
from dataclasses import replace
from pathlib import Path

from reconstruct.resources import check_output_space, output_bytes
from reconstruct.runtime.commands import run_command
from reconstruct.runtime.engine import add_engine_arguments
from reconstruct.runtime.errors import InputError
from reconstruct.runtime.outputs import check_outputs, outputs_together, sidecar

log = logging.getLogger("sc-reconstruct")


def build_parser() -> argparse.ArgumentParser:
    from complete.restraint import RestraintConfig
    from reconstruct.poses import POSE_SOURCES
    from reconstruct.readers import FORMATS
    from viz.mesh import COMPLETION_SURFACES, MESH_COLORS, MeshConfig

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
    p.add_argument("--voxel-size", type=float, default=0.047, metavar="M",
                   help="finest voxel size in metres (default 0.047; coarser levels double it)")
    p.add_argument("--max-depth", type=float, default=None, metavar="M",
                   help="ignore depth beyond M metres (default 4.0)")
    p.add_argument("--depth-scale", type=float, default=None, metavar="N",
                   help="raw depth units per metre (default: the layout's, 1000 or TUM's 5000)")
    p.add_argument("--device", default="cpu", help="Open3D fusion device: cpu, cuda or cuda:N")
    p.add_argument("--weights", type=Path, metavar="DIR",
                   help="complete the scan with these ScanComplete weights (a folder of level0-2 .safetensors + "
                        ".json, as sc-train writes; default: the weights that ship with the package)")
    p.add_argument("--no-complete", action="store_true", help="reconstruction only, even with --weights")
    p.add_argument("--color", default=MeshConfig.color, choices=MESH_COLORS,
                   help="vertex colours of a completed mesh: rgb, the fused colour (carried from the nearest fused "
                        "voxel into completed surface), or semantic, the class palette (default %(default)s)")
    p.add_argument("--surface", default=MeshConfig.completion_surface, choices=COMPLETION_SURFACES,
                   help="the completed surface to mesh: signed, the fused TSDF where the input saw the surface and "
                        "the predicted TDF signed by free space elsewhere (one surface, in place), or tdf, the "
                        "predicted TDF at 1 voxel (the paper's: a shell a voxel off either side; default %(default)s)")
    p.add_argument("--min-confidence", type=float, default=None, metavar="P",
                   help="keep completed surface only where the prediction's confidence in it (how sharply the finest "
                        "and the next coarser level place a surface there) is at least P, in [0, 1] (default %s; 0 "
                        "keeps all)" % RestraintConfig.min_confidence)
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
    p.add_argument("--snapshot-view", default="persp", choices=("top", "persp"),
                   help="camera of --snapshot: bird's-eye (ceiling cut away) or three-quarter (default %(default)s)")
    p.add_argument("--adapt", type=float, default=0.0, metavar="SECONDS",
                   help="first fine-tune the network on pairs cut from this scan's own frames for at most SECONDS "
                        "(self-supervised; nothing else is used), then complete with it (default 0: off)")
    p.add_argument("--force", action="store_true",
                   help="overwrite existing output files (--out, its JSON, --snapshot, --save-poses, the grid files); never a folder")
    p.add_argument("-v", "--verbose", action="count", default=0, help="more logging: -v lists every frame of a folded warning, -vv for debug")
    return p


def run(args) -> int:
    from complete.pipeline import Pipeline, load_completer

    if getattr(args, "rgbd_list", None) is not None:
        from complete.cli.batch import run_batch

        return run_batch(args)
    if args.out is None or getattr(args, "out_dir", None) is not None:
        raise InputError("one scan writes one mesh: give --out MESH (--out-dir DIR is for --rgbd-list)")
    batch_only = [name for name, given in (("--workers", getattr(args, "workers", 1) != 1),
                                           ("--engine", getattr(args, "engine", None) is not None),
                                           ("--snapshots", getattr(args, "snapshots", False))) if given]
    if batch_only:
        raise InputError(f"{', '.join(batch_only)} run many scans: give them with --rgbd-list LIST --out-dir DIR")
    _check_args(args)
    config = pipeline_config(args)
    completer = load_completer(config)  # bad weights fail before any frame is read; no weights: one warning
    if completer is None:  # reconstruction only: a fused mesh needs the finest level alone
        config = replace(config, complete=False, grids=args.save_grids is not None)
    pipeline = Pipeline(config, completer=completer)
    pipeline.check()  # the rest of the configuration (--color semantic needs a completion), before any frame is read
    frames = _frames(args)
    result = pipeline.run(frames, before_fusion=lambda survey, _: _check_space(args, config, survey))
    if len(result.mesh.faces) == 0:
        raise InputError(f"no surface was seen by at least {config.mesh.min_weight:g} frames, so the mesh is "
                         f"empty; the scan is too sparse or its depth too noisy")
    image = _snapshot(args, result)
    snapshot = (args.snapshot, image) if image is not None else None
    with outputs_together(replace=args.force):  # a run that wrote these outputs meanwhile is not overwritten
        record = result.write(args.out, sidecar(args.out), args.save_grids, snapshot, args.save_poses)
    outputs = f"{args.out}" + (f", {args.snapshot}" if image is not None else "")
    print(f"sc-reconstruct: {result.summary(record['stats'])} -> {outputs} ({sidecar(args.out).name})",
          file=sys.stderr)
    return 0


def _check_args(args) -> None:
    """What can be checked before any frame is read: the outputs, the offscreen context a snapshot
    needs, the stride."""
    _check_outputs(args)
    if args.snapshot is not None:
        from viz.render import require_offscreen

        require_offscreen()
    if args.stride < 1:
        raise InputError(f"--stride must be >= 1, got {args.stride}")
    if not 0 <= args.adapt < float("inf"):
        raise InputError(f"--adapt must be a number of seconds >= 0, got {args.adapt}")
    if args.depth_scale is not None and not 0 < args.depth_scale < float("inf"):
        raise InputError(f"--depth-scale must be a positive number of raw units per metre, got {args.depth_scale}")


def _outputs(args) -> list[Path]:
    """Every file the run will write."""
    paths = [args.out, sidecar(args.out)]
    if args.snapshot is not None:
        paths.append(args.snapshot)
    if args.save_poses is not None:
        paths.append(args.save_poses)
    if args.save_grids is not None:
        paths += [args.save_grids / f"level{i}.npz" for i in range(3)]
    return paths


def _check_outputs(args) -> None:
    from viz.export import mesh_format

    mesh_format(args.out)
    if args.snapshot is not None and args.snapshot.suffix.lower() != ".png":
        raise InputError(f"{args.snapshot}: --snapshot must be a .png file")
    check_outputs(_outputs(args), folders=[args.save_grids] if args.save_grids is not None else [], force=args.force)
    check_output_space({path: 0 for path in _outputs(args)})  # with MIN_FREE_BYTES free


def _check_space(args, config, survey) -> None:
    """After the survey, before fusion: room on disk for the outputs (estimated from the survey)."""
    from reconstruct.resources import grid_shape

    grids = grid_shape(config.fusion, survey.extent_m) if args.save_grids is not None else None
    mesh, grid_files = output_bytes(survey.surface_area_m2, config.fusion.voxel_size, grids, predicted=config.complete)
    needs = {args.out: mesh}
    if args.save_grids is not None:
        needs[args.save_grids / "level0.npz"] = grid_files
    check_output_space(needs)


def pipeline_config(args):
    """The :class:`PipelineConfig` that the arguments ask for (grids fused for completion and
    ``--save-grids``; ``run`` turns them off when no weights ship)."""
    from complete.pipeline import PipelineConfig
    from complete.restraint import RestraintConfig
    from reconstruct.fusion import FusionConfig
    from viz.mesh import MeshConfig

    max_depth = args.max_depth if args.max_depth is not None else FusionConfig.max_depth
    fusion = FusionConfig(voxel_size=args.voxel_size, max_depth=max_depth, device=args.device)
    complete = not args.no_complete
    restraint = RestraintConfig()
    if args.unrestrained:
        restraint = replace(restraint, below_floor=False, behind_voxels=0, wall_height=0.0)
    if args.min_confidence is not None:
        restraint = replace(restraint, min_confidence=args.min_confidence)
    return PipelineConfig(fusion=fusion, poses=args.poses, gravity=tuple(args.gravity) if args.gravity else None,
                          mesh_frame="aligned" if args.aligned else "world",
                          mesh=MeshConfig(color=args.color, completion_surface=args.surface),
                          grids=args.save_grids is not None or complete, complete=complete,
                          weights=str(args.weights) if args.weights is not None else None, restraint=restraint,
                          adapt=args.adapt)


def _frames(args):
    """The frames to fuse: the demo scan's, or a lazy sequence from ``--rgbd``."""
    if args.demo:
        from reconstruct.synthetic import demo_frames

        return demo_frames()[:: args.stride][: args.max_frames]
    from reconstruct.readers import load_frames

    return load_frames(args.rgbd, format=args.format, stride=args.stride, max_frames=args.max_frames,
                       depth_scale=args.depth_scale, max_depth=args.max_depth, poses=args.poses)


def _snapshot(args, result):
    """The ``--snapshot`` figure ((H, W, 3) uint8), timed as 'snapshot'; None without the option."""
    if args.snapshot is None:
        return None
    from viz.render import RenderConfig
    from viz.snapshot import pipeline_snapshot

    t = time.perf_counter()
    image = pipeline_snapshot(result, RenderConfig(view=args.snapshot_view))
    result.timings["snapshot"] = time.perf_counter() - t
    return image


def main(argv=None) -> int:
    return run_command("sc-reconstruct", build_parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())
