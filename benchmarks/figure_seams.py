"""The seams of block-wise completion: one scene completed by ScanComplete with
its whole spatial context ("ours") beside the same network on independent blocks of
:data:`complete.evaluation.baselines.BLOCK_VOXELS` voxels with none (the "3D-EPN (block-wise)" baseline,
:func:`complete.evaluation.baselines.complete_blockwise`), with the block grid overlaid.

Top row, drawn from the volumes (no OpenGL): a horizontal slice of the level-0 grid at
``--height`` metres, seen from above (x to the right, z down), for the input (|TSDF| where
observed, hatched grey where unknown), ours, block-wise, and where the two differ (|TDF
difference|, voxels). TDF panels: 0 voxels black to 3 voxels (truncated) white, surface (below 1
voxel) tinted blue. Block faces in red. Block-wise output changes across a block face where the
network lacked the other side's context: the seams.

Bottom row, when an offscreen OpenGL context exists (``PYOPENGL_PLATFORM=egl``; ``--no-render``
skips it): both completions meshed as ``sc-predict`` meshes them, rendered from above by one
camera with :mod:`viz.render` (ceiling cut at 2 m), the block faces projected at the cut height.

    PYOPENGL_PLATFORM=egl .venv/bin/python benchmarks/figure_seams.py --weights runs/cpu --split-dir data/val

Writes benchmarks/results/seams.png and seams.json (weights, commit, scene, seconds of each).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

#: Pixels per voxel of the slice panels.
PIXELS_PER_VOXEL = 3
GRID_COLOR = (220, 30, 30)
SURFACE_TINT = (40, 90, 200)
UNKNOWN_COLOR = (200, 200, 200)


def tdf_image(tdf_slice: np.ndarray) -> np.ndarray:
    """(X, Z) voxels in [0, 3] -> (Z, X, 3) uint8: black (0) to white (3), blue below 1 voxel."""
    grey = np.clip(tdf_slice / 3.0, 0, 1).T[..., None] * 255
    image = np.repeat(grey, 3, axis=2)
    surface = tdf_slice.T < 1.0
    image[surface] = 0.5 * image[surface] + 0.5 * np.array(SURFACE_TINT)
    return image.astype(np.uint8)


def input_image(tsdf_slice: np.ndarray, known_slice: np.ndarray) -> np.ndarray:
    """The input's |TSDF| as :func:`tdf_image`, unknown voxels hatched."""
    image = tdf_image(np.minimum(np.abs(tsdf_slice), 3.0))
    z, x = np.indices(image.shape[:2])
    hatch = (~known_slice.T) & ((x + z) % 4 < 2)
    image[hatch] = UNKNOWN_COLOR
    image[(~known_slice.T) & ~hatch] = 255
    return image


def difference_image(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(X, Z) |a - b| in voxels -> white (equal) to black (3 voxels apart or more)."""
    return np.repeat((255 * (1 - np.clip(np.abs(a - b).T / 3.0, 0, 1)))[..., None], 3, axis=2).astype(np.uint8)


def upscale(image: np.ndarray, factor: int = PIXELS_PER_VOXEL) -> np.ndarray:
    return np.repeat(np.repeat(image, factor, axis=0), factor, axis=1)


def with_block_grid(image: np.ndarray, block, factor: int = PIXELS_PER_VOXEL) -> np.ndarray:
    """An upscaled (Z, X) slice image with lines on the block faces (every ``block`` voxels in x and z)."""
    out = image.copy()
    bx, bz = block[0] * factor, block[2] * factor
    out[:, bx::bx] = GRID_COLOR
    out[bz::bz, :] = GRID_COLOR
    return out


def render_row(meshes: dict, bounds: np.ndarray, block, origin, voxel_size, size) -> dict:
    """Top-view renders of ``meshes`` (title -> viz.mesh.Mesh) by one camera, block faces drawn."""
    from PIL import Image, ImageDraw

    from viz.render import RenderConfig, Renderer, ceiling_height, frame_camera

    config = RenderConfig(size=size, view="top")
    box = np.array(bounds, np.float64)
    cut = ceiling_height(box, config.ceiling_cut)
    camera_box = box.copy()
    camera_box[1, 1] = min(camera_box[1, 1], cut)
    camera = frame_camera(camera_box, config)  # the camera Renderer.render frames on this box
    # block faces: planes x = origin + (k * bx - 0.5) voxels (and z), drawn where they cross the cut height
    lo, hi = box
    faces = []
    for axis, other in ((0, 2), (2, 0)):
        n = block[axis]
        k = 1
        while True:
            c = origin[axis] + (k * n - 0.5) * voxel_size
            if c >= hi[axis]:
                break
            a, b = np.zeros(3), np.zeros(3)
            a[axis] = b[axis] = c
            a[1] = b[1] = camera_box[1, 1]
            a[other], b[other] = lo[other], hi[other]
            faces.append((a, b))
            k += 1
    panels = {}
    with Renderer() as renderer:
        for title, mesh in meshes.items():
            image = Image.fromarray(renderer.render(mesh, config, "plain", bounds=box))
            draw = ImageDraw.Draw(image)
            for a, b in faces:
                (ua, va), (ub, vb) = camera.project(np.stack([a, b]))[0]
                draw.line([(ua, va), (ub, vb)], fill=GRID_COLOR, width=2)
            panels[title] = np.asarray(image)
    return panels


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--weights", type=Path, required=True, help="ScanComplete weights (level0-2 .safetensors + .json)")
    p.add_argument("--split-dir", type=Path, default=ROOT / "data" / "val", help="an sc-datagen split (val)")
    p.add_argument("--scene", type=int, default=0, help="index of the scene in the split's manifest")
    p.add_argument("--height", type=float, default=1.0, help="height of the slice, metres (scene frame, y up)")
    p.add_argument("--render", action=argparse.BooleanOptionalAction, default=True,
                   help="also render both meshes from above (needs an offscreen OpenGL context; default: yes)")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "seams.png")
    args = p.parse_args(argv)

    from complete.data.splits import grid_bounds, level_grid, read_split
    from complete.evaluation.baselines import BLOCK_VOXELS
    from complete.evaluation.methods import METHODS, MethodOptions
    from complete.evaluation.predictions import git_commit
    from reconstruct.runtime.outputs import write_json
    from viz.snapshot import GAP, side_by_side, write_png

    split = read_split(args.split_dir)
    if not 0 <= args.scene < len(split.shards):
        p.error(f"--scene must be in [0, {len(split.shards) - 1}] for {args.split_dir}")
    if args.render:
        from viz.render import offscreen_error

        reason = offscreen_error()
        if reason is not None:
            print(f"figure_seams: no render row ({reason}); pass --no-render to skip it quietly", file=sys.stderr)
            args.render = False
    shard = split.shards[args.scene]
    arrays = split.load(shard)
    grid = level_grid(arrays, 0)
    options = MethodOptions(args.weights, mesh=args.render)
    predictions, seconds = {}, {}
    for name in ("ours", "blockwise"):
        run = METHODS[name].make(options)
        t = time.perf_counter()
        predictions[name] = run(arrays)
        seconds[name] = round(time.perf_counter() - t, 3)
    j = int(np.clip(round((args.height - grid.origin[1]) / grid.voxel_size), 0, grid.shape[1] - 1))
    ours, blocks = predictions["ours"].tdf[:, j, :], predictions["blockwise"].tdf[:, j, :]
    differ = np.abs(ours - blocks)
    block = BLOCK_VOXELS
    panels = [("input |TSDF| (hatched: unknown)", upscale(input_image(grid.tsdf[:, j, :], grid.known[:, j, :]))),
              (f"ours ({seconds['ours']:.1f} s)", with_block_grid(upscale(tdf_image(ours)), block)),
              (f"block-wise {'x'.join(map(str, block))} ({seconds['blockwise']:.1f} s)",
               with_block_grid(upscale(tdf_image(blocks)), block)),
              (f"|ours - block-wise| (max {differ.max():.1f} voxels)",
               with_block_grid(upscale(difference_image(ours, blocks)), block))]
    figure = side_by_side(panels)
    if args.render:
        h, w = panels[0][1].shape[:2]
        renders = render_row({"ours, meshed": predictions["ours"].mesh,
                              "block-wise, meshed": predictions["blockwise"].mesh},
                             grid_bounds(arrays), block, grid.origin, grid.voxel_size, (2 * w + GAP, 2 * h + GAP))
        row = side_by_side(list(renders.items()))
        width = max(figure.shape[1], row.shape[1])
        pad = lambda im: np.pad(im, ((0, 0), (0, width - im.shape[1]), (0, 0)), constant_values=255)  # noqa: E731
        figure = np.concatenate([pad(figure), pad(row)], axis=0)
    write_png(figure, args.out)
    # on the slice, the mean |difference| by distance (voxels) to the nearest block face: the faces are
    # where a block most lacks the context that ours had
    x = np.arange(grid.shape[0]) % block[0]
    z = np.arange(grid.shape[2]) % block[2]
    to_face = np.minimum.outer(np.minimum(x, block[0] - 1 - x), np.minimum(z, block[2] - 1 - z))
    record = {"weights": str(args.weights), "commit": git_commit(), "data": str(args.split_dir),
              "data_seed": split.manifest.get("seed"), "split": split.manifest.get("split"),
              "scene": shard["file"], "shape": list(grid.shape), "block_voxels": list(block),
              "slice_height_m": float(grid.origin[1] + j * grid.voxel_size), "seconds": seconds,
              "blocks": predictions["blockwise"].info["blocks"],
              "slice_mean_abs_difference_by_distance_to_block_face": {
                  int(d): float(differ[to_face == d].mean()) for d in np.unique(to_face)},
              "rendered": bool(args.render)}
    from complete.network.numerics import cpu_description

    record["machine"] = cpu_description()
    write_json(record, args.out.with_suffix(".json"))
    print(f"figure_seams: {shard['file']} ours {seconds['ours']:.1f} s, block-wise {seconds['blockwise']:.1f} s "
          f"({record['blocks']} blocks) -> {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
