"""``sc-datagen``: procedural training data for ScanComplete, or a preview of one scene.

    sc-datagen --out DIR --scenes N --seed S --split train|val|test [--workers K] [--preset NAME]
    sc-datagen --preview SEED --out preview.png

Exit codes: 0 success, 2 bad input (one line on stderr), 3 a missing dependency, 1 anything else.
"""
from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

from reconstruct.errors import InputError, run_command
from reconstruct.io import check_new_outputs

log = logging.getLogger("sc-datagen")


def build_parser() -> argparse.ArgumentParser:
    from .datagen import SPLITS
    from .scene import PRESETS

    p = argparse.ArgumentParser(
        prog="sc-datagen",
        description="Generate ScanComplete training data: procedural apartments, scanned virtually and fused "
                    "with the reconstruct/ TSDF fusion, with complete TDF and semantic targets. Resumes: "
                    "scenes already in --out are skipped.")
    p.add_argument("--out", type=Path, required=True,
                   help="dataset folder (shards + manifest.json); with --preview, the PNG to write")
    p.add_argument("--scenes", type=int, default=None, metavar="N", help="number of scenes in the split")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="base seed of the split (default 0)")
    p.add_argument("--split", default="train", choices=SPLITS,
                   help="train/val: crops; test: whole-scene volumes (default train)")
    p.add_argument("--workers", type=int, default=1, metavar="K", help="local worker processes (default 1)")
    p.add_argument("--preset", default="default", choices=sorted(PRESETS),
                   help="scene distribution: default (1-8 rooms, 3x3 m to ~15x15 m), two-room, small, large")
    p.add_argument("--preview", type=int, default=None, metavar="SEED",
                   help="render the scene of this seed and its partial scan side by side into --out (PNG)")
    p.add_argument("--force", action="store_true", help="with --preview: overwrite an existing PNG")
    p.add_argument("-v", "--verbose", action="count", default=0, help="more logging (-vv for debug)")
    return p


def _config(preset: str):
    from .pairs import DataConfig
    from .scene import PRESETS

    return DataConfig(scene=PRESETS[preset])


def preview(seed: int, out: Path, preset: str = "default", force: bool = False) -> Path:
    """Write ``out``: the complete scene, its partial scan and the semantic labels, side by side."""
    import numpy as np

    from viz.mesh import Mesh, MeshConfig, extract_mesh
    from viz.render import RenderConfig, Renderer, require_offscreen
    from viz.snapshot import side_by_side, write_png

    if out.suffix.lower() != ".png":
        raise InputError(f"{out}: --preview writes a PNG; expected a .png file name")
    check_new_outputs(out, force=force)
    require_offscreen()
    from .pairs import make_pair

    pair = make_pair(seed, _config(preset))
    scene = pair.scene
    # Vertex attributes from the triangles (every vertex belongs to one primitive of one object).
    colors = np.zeros((len(scene.vertices), 3), np.uint8)
    labels = np.zeros(len(scene.vertices), np.uint8)
    colors[scene.triangles.ravel()] = np.repeat((scene.albedo * 255 + 0.5).astype(np.uint8), 3, axis=0)
    labels[scene.triangles.ravel()] = np.repeat(scene.labels, 3)
    complete = Mesh(scene.vertices, scene.triangles, colors, labels)
    partial = extract_mesh(pair.grids.finest, MeshConfig(min_weight=1, min_component_faces=50))
    config = RenderConfig(size=(480, 400), view="top", ceiling_cut=scene.ceiling_height - 0.3)
    bounds = scene.bounds
    with Renderer() as renderer:
        panels = [("complete scene", renderer.render(complete, config, "rgb", bounds=bounds)),
                  (f"partial scan ({len(pair.scan)} frames)", renderer.render(partial, config, "rgb", bounds=bounds)),
                  ("semantic labels", renderer.render(complete, config, "semantic", bounds=bounds))]
    return write_png(side_by_side(panels, legend=True), out)


def run(args) -> int:
    if args.preview is not None:
        t = time.perf_counter()
        path = preview(args.preview, args.out, args.preset, args.force)
        print(f"sc-datagen: preview of scene {args.preview} -> {path} ({time.perf_counter() - t:.1f} s)", file=sys.stderr)
        return 0
    if args.scenes is None:
        raise InputError("--scenes N is required (or --preview SEED)")
    from .datagen import generate

    t = time.perf_counter()
    manifest = generate(args.out, args.scenes, args.seed, args.split, args.workers, _config(args.preset))
    counts = manifest["counts"]
    print(f"sc-datagen: {counts['scenes']} {args.split} scenes, {counts['frames']} frames, crops per level "
          f"{counts['crops']} in {time.perf_counter() - t:.1f} s -> {args.out}", file=sys.stderr)
    return 0


def main(argv=None) -> int:
    return run_command("sc-datagen", build_parser(), run, argv, interrupted="interrupted; finished scenes are kept, run the same command to resume")


if __name__ == "__main__":
    sys.exit(main())
