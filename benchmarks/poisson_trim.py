"""The Poisson baseline's density trim, chosen on the val split (never on test).

For each of the first ``--scenes`` val scenes, the fused level-0 surface is reconstructed once by
screened Poisson (:func:`complete.evaluation.baselines.poisson_reconstruct`, at the method's depth), then
trimmed at each quantile of ``--trims`` (:meth:`complete.evaluation.baselines.PoissonSurface.trimmed`, clipped to
the grid) and scored as ``sc-eval`` scores a prediction: the TDF L1 over the four regions against
the target, and the mesh of that TDF (:func:`complete.evaluation.methods.completion_mesh`) against the
complete mesh at 5 cm, pooled over the scenes. The trim with the lowest entire-volume L1 is
:data:`complete.evaluation.baselines.POISSON_TRIM`.

    OMP_NUM_THREADS=1 nice -n 19 .venv/bin/python benchmarks/poisson_trim.py --split-dir data/val --scenes 3

Writes benchmarks/results/poisson-trim.json and prints a Markdown table.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

TRIMS = (0.0, 0.01, 0.02, 0.03, 0.05, 0.1, 0.2, 0.3)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--split-dir", type=Path, default=ROOT / "data" / "val")
    p.add_argument("--scenes", type=int, default=3)
    p.add_argument("--trims", type=float, nargs="+", default=list(TRIMS))
    p.add_argument("--threads", type=int, default=1, help="Open3D threads (default 1: training may be running)")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "poisson-trim.json")
    args = p.parse_args(argv)

    from complete.data.format import key
    from complete.data.splits import grid_bounds, level_grid, read_split
    from complete.evaluation.baselines import POISSON_SCALE, oriented_points, poisson_depth, poisson_reconstruct
    from complete.evaluation.methods import completion_mesh
    from complete.evaluation.metrics import L1Pool, MeshSums, distance_sums, input_tdf, l1_means
    from complete.evaluation.predictions import git_commit
    from complete.evaluation.scoring import MESH_DENSITY, MESH_THRESHOLD, complete_mesh, scene_config, surface_samples
    from reconstruct.distance import mesh_tdf, surface_distance
    from viz.mesh import MeshConfig, extract_mesh

    split = read_split(args.split_dir)
    if split.manifest.get("split") == "test":
        p.error(f"{args.split_dir} is a test split: choose the trim on val")
    config = scene_config(split.manifest)
    l1 = {t: L1Pool() for t in args.trims}
    input_l1 = L1Pool()
    mesh = {t: MeshSums(MESH_THRESHOLD) for t in args.trims}
    scenes = []
    for shard in split.shards[: args.scenes]:
        arrays = split.load(shard, levels=1)
        grid = level_grid(arrays, 0)
        target, known = arrays[key(0, "target_tdf")].astype(np.float32), grid.known
        bounds = grid_bounds(arrays)
        input_l1.add(input_tdf(grid.tsdf, known), target, known)
        ref = complete_mesh(shard["seed"], config, arrays, split.root / shard["file"])
        ref_points = surface_samples(*ref, bounds, MESH_DENSITY, seed=1)
        fused = extract_mesh(grid, MeshConfig())  # the pipeline's default mesh settings
        points, normals = oriented_points(grid.world_to_voxel(fused.vertices), fused.faces)
        depth = poisson_depth(float(np.ptp(points, axis=0).max()))
        t = time.perf_counter()
        surface = poisson_reconstruct(points, normals, depth, threads=args.threads)
        poisson_seconds = time.perf_counter() - t
        scene = {"scene": shard["file"], "shape": list(grid.shape), "points": len(points), "depth": depth,
                 "cell_voxels": POISSON_SCALE * float(np.ptp(points, axis=0).max()) / 2 ** depth,
                 "poisson_vertices": len(surface.vertices), "poisson_seconds": round(poisson_seconds, 2), "trims": {}}
        voxel_bounds = np.stack([np.full(3, -0.5), np.array(grid.shape) - 0.5])
        for trim in args.trims:
            kept = surface.trimmed(trim, voxel_bounds)
            tdf = mesh_tdf(kept.vertices, kept.faces, grid.shape, threads=max(args.threads, 0))
            sums = l1[trim].add(tdf, target, known)
            out_mesh = completion_mesh(tdf, np.zeros(grid.shape, np.uint8), grid)
            samples = surface_samples(out_mesh.vertices, out_mesh.faces, bounds, MESH_DENSITY, seed=0) \
                if len(out_mesh.faces) else np.zeros((0, 3))
            if len(samples):
                ms = distance_sums(surface_distance(*ref, samples),
                                   surface_distance(out_mesh.vertices, out_mesh.faces, ref_points), MESH_THRESHOLD)
            else:
                ms = MeshSums(MESH_THRESHOLD, ref_points=len(ref_points), empty=1)
            mesh[trim] = mesh[trim] + ms
            scene["trims"][str(trim)] = {"vertices": len(kept.vertices),
                                         "l1": l1_means(sums),
                                         "fscore": ms.metrics()["fscore"]}
            print(shard["file"], trim, {r: round(v, 3) for r, v in l1_means(sums).items()},
                  f"F {ms.metrics()['fscore']:.3f}", file=sys.stderr)
        scenes.append(scene)

    pooled = {str(t): {"l1": l1[t].means(), "mesh": mesh[t].metrics()}
              for t in args.trims}
    best = min(args.trims, key=lambda t: pooled[str(t)]["l1"]["entire"])
    args.out.parent.mkdir(parents=True, exist_ok=True)
    input_means = input_l1.means()
    from complete.network.numerics import cpu_description

    args.out.write_text(json.dumps({"machine": cpu_description(), "data": str(args.split_dir), "seed": split.manifest.get("seed"),
                                    "split": split.manifest.get("split"), "commit": git_commit(),
                                    "scenes": len(scenes), "criterion": "lowest entire-volume TDF L1",
                                    "best_trim": best, "pooled": pooled, "input_l1": input_means,
                                    "per_scene": scenes}, indent=2, default=float))
    print(f"| trim ({len(scenes)} scenes of {args.split_dir}) | L1 entire | L1 pred. surface | L1 target surface | "
          f"L1 unknown | F@{MESH_THRESHOLD * 100:.0f}cm | accuracy cm | completeness cm |")
    print("|---|---|---|---|---|---|---|---|")
    r = input_means
    print(f"| input (uncompleted) | {r['entire']:.3f} | - | {r['target_surface']:.3f} | {r['unknown']:.3f} "
          f"| - | - | - |")
    for t in args.trims:
        r, m = pooled[str(t)]["l1"], pooled[str(t)]["mesh"]
        print(f"| {t:g}{' (chosen)' if t == best else ''} | {r['entire']:.3f} | {r['predicted_surface']:.3f} | "
              f"{r['target_surface']:.3f} | {r['unknown']:.3f} | {100 * m['fscore']:.1f}% | "
              f"{100 * m['accuracy']:.2f} | {100 * m['completeness']:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
