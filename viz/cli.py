"""``sc-render``: an offscreen image of a mesh the toolkit wrote (or any triangle mesh).

The camera is framed in the gravity-aligned frame. Its transform comes from ``--up``, else from
the JSON that ``sc-reconstruct`` writes next to a mesh (``<mesh>.json``, key
``aligned_from_world``), else the mesh is taken to be y-up (as written with ``--aligned``).

Exit codes: 0 success, 2 bad input (one line on stderr saying what and where), 3 a missing
dependency (no offscreen OpenGL context), 1 anything unexpected. The image and its JSON
(``<out>.json``: mesh numbers, view and render settings) are written under temporary names and
renamed when complete.
"""
from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from reconstruct.runtime.commands import run_command
from reconstruct.runtime.errors import InputError
from reconstruct.runtime.outputs import sidecar

log = logging.getLogger("sc-render")

#: --up choices: the mesh's axis that points up, mapped onto the aligned frame's +y.
UP_AXES = ("x", "y", "z", "-x", "-y", "-z")


def build_parser() -> argparse.ArgumentParser:
    from viz.render import COLOR_MODES, VIEWS, RenderConfig

    p = argparse.ArgumentParser(
        prog="sc-render",
        description="Render a mesh (.ply, .obj, .glb) offscreen to a PNG, with a camera framed from its "
                    "bounds in the gravity-aligned frame.")
    p.add_argument("mesh", type=Path, metavar="MESH", help="mesh file; labels and observed flags are read "
                   "from the PLY vertex properties 'label' and 'observed'")
    p.add_argument("--out", type=Path, required=True, metavar="PNG", help="output image (.png)")
    p.add_argument("--view", default=RenderConfig.view, choices=VIEWS,
                   help="top: bird's-eye view; persp: three-quarter view (default %(default)s)")
    p.add_argument("--size", default="x".join(map(str, RenderConfig.size)), metavar="WxH",
                   help="image size in pixels (default %(default)s); a semantic image adds a legend below")
    p.add_argument("--color", default="rgb", choices=COLOR_MODES,
                   help="rgb: vertex colours; semantic: class palette by vertex label; plain: grey; "
                        "completed: vertex colours with the completed surface (observed = 0) tinted orange "
                        "(default %(default)s)")
    p.add_argument("--up", choices=UP_AXES, default=None,
                   help="the mesh's up axis (default: from <MESH>.json when sc-reconstruct wrote one, else y)")
    p.add_argument("--ceiling-cut", default=str(RenderConfig.ceiling_cut), metavar="M",
                   help="cut away surfaces more than M metres above the floor (the mesh's lowest point); "
                        "'none' keeps them (default %(default)s)")
    p.add_argument("--force", action="store_true", help="overwrite an existing --out and its JSON")
    p.add_argument("-v", "--verbose", action="count", default=0, help="more logging (-vv for debug)")
    return p


def parse_size(text: str) -> tuple[int, int]:
    """'640x480' -> (640, 480); raises InputError otherwise."""
    from viz.render import MAX_IMAGE_SIDE

    parts = text.lower().split("x")
    if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
        raise InputError(f"--size must be WIDTHxHEIGHT in pixels, such as 640x480; got {text!r}")
    w, h = (int(p) for p in parts)
    if not (0 < w <= MAX_IMAGE_SIDE and 0 < h <= MAX_IMAGE_SIDE):
        raise InputError(f"--size {text}: width and height must be in [1, {MAX_IMAGE_SIDE}]")
    return w, h


def parse_ceiling_cut(text: str) -> float | None:
    if text.strip().lower() == "none":
        return None
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not value > 0 or not np.isfinite(value):
        raise InputError(f"--ceiling-cut must be positive metres or 'none', got {text!r}")
    return value


def up_transform(axis: str) -> np.ndarray:
    """(4, 4) rotation taking the mesh's ``axis`` to +y (a right-handed relabelling of axes)."""
    m = np.eye(4)
    rotations = {
        "y": np.eye(3),
        "-y": np.diag([1.0, -1.0, -1.0]),
        "z": np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]]),
        "-z": np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]),
        "x": np.array([[0, -1.0, 0], [1, 0, 0], [0, 0, 1]]),
        "-x": np.array([[0, 1.0, 0], [-1, 0, 0], [0, 0, 1]]),
    }
    m[:3, :3] = rotations[axis]
    return m


def mesh_frame(mesh_path: Path, up: str | None) -> tuple[np.ndarray, str]:
    """(aligned_from_world, where it came from) for the mesh at ``mesh_path``."""
    if up is not None:
        return up_transform(up), f"--up {up}"
    meta = sidecar(mesh_path)
    if meta.is_file():
        try:
            m = np.asarray(json.loads(meta.read_text())["aligned_from_world"], np.float64)
        except (ValueError, KeyError, TypeError) as err:
            log.warning("%s: no usable aligned_from_world (%s); taking the mesh as y-up", meta, err)
        else:
            if m.shape == (4, 4) and np.all(np.isfinite(m)):
                return m, meta.name
            log.warning("%s: aligned_from_world is not a finite 4x4 matrix; taking the mesh as y-up", meta)
    return np.eye(4), "y-up"




def run(args) -> int:
    from reconstruct.runtime.outputs import outputs_together, write_json
    from viz.export import read_mesh
    from viz.mesh import describe_mesh, mesh_stats
    from viz.render import RenderConfig, render_mesh, require_offscreen
    from viz.snapshot import check_png_output, with_legend, write_png

    size = parse_size(args.size)
    config = RenderConfig(size=size, view=args.view, ceiling_cut=parse_ceiling_cut(args.ceiling_cut))
    check_png_output(args.out, args.force)
    mesh = read_mesh(args.mesh)
    if args.color == "semantic" and mesh.labels is None:
        raise InputError(f"{args.mesh}: has no per-vertex 'label' property to colour by; "
                         f"use --color rgb or plain (labels are kept in PLY files only)")
    if args.color == "completed" and mesh.observed is None:
        raise InputError(f"{args.mesh}: has no per-vertex 'observed' property to tint the completed surface by; "
                         f"use --color rgb or plain (sc-reconstruct writes it into the PLY files of completed scans)")
    aligned_from_world, frame_source = mesh_frame(args.mesh, args.up)
    require_offscreen()
    t = time.perf_counter()
    image = render_mesh(mesh, config, args.color, aligned_from_world)
    if args.color == "semantic":
        image = with_legend(image, config.background)
    seconds = time.perf_counter() - t
    stats = mesh_stats(mesh)
    with outputs_together(replace=args.force):  # the image and its JSON: both or neither
        write_png(image, args.out)
        write_json({"mesh": str(args.mesh), "image": str(args.out), "color": args.color, "frame": frame_source,
                    "aligned_from_world": aligned_from_world, "render": asdict(config), "stats": stats,
                    "seconds": round(seconds, 3)}, sidecar(args.out))
    print(f"sc-render: {args.mesh.name}: {describe_mesh(stats)}; {args.view} view {size[0]}x{size[1]} "
          f"({frame_source}) in {seconds:.2f}s -> {args.out}", file=sys.stderr)
    return 0


def main(argv=None) -> int:
    return run_command("sc-render", build_parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())
