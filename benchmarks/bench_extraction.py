"""Which surface of a completion to mesh: how far the surfaces land from
the complete mesh, and how well the output respects what the sensor saw.

For each scene of a dataset split, a completion (the network's, from an ``sc-predict`` prediction
folder, or with ``--oracle`` the target itself: a perfect completion, which isolates what the
extraction alone costs) is meshed two ways:

* ``tdf``: the predicted TDF at its iso-level of 1 voxel (the paper's extraction);
* ``signed``: the zero level of :func:`complete.meshing.signed_completion_field` (the fused TSDF where the
  input saw the surface, the TDF signed by free space elsewhere);

beside the fused input's own mesh. Each mesh is scored against the complete mesh (the procedural
scene, :func:`complete.evaluation.scoring.complete_mesh`) inside the level-0 grid: accuracy, completeness,
Chamfer and F-score at 5 cm (:mod:`complete.evaluation.metrics`), and against the input:

* **in observed free space**: the share of the mesh's area (area-weighted samples) whose nearest
  level-0 voxel the input observed as free (:func:`complete.evaluation.metrics.observed_free_share`: at least
  1.5 voxels in front of a surface it saw);
* **observed surface dropped**: the share of the fused mesh's samples farther than one voxel from
  the output mesh.

    .venv/bin/python benchmarks/bench_extraction.py --split-dir data/val --oracle [--scenes 5]
    .venv/bin/python benchmarks/bench_extraction.py --split-dir data/val --pred runs/pred-val [--scenes 5]

Writes benchmarks/results/extraction-{oracle,PRED-NAME}.json and prints a Markdown table.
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

SURFACES = ("tdf", "signed")


def mesh_samples(mesh, bounds, density):
    from complete.evaluation.scoring import surface_samples

    return surface_samples(mesh.vertices, mesh.faces, bounds, density, seed=0) if len(mesh.faces) else np.zeros((0, 3))


def score(mesh, ref, ref_points, input_points, grid, bounds, density, threshold):
    from complete.evaluation.metrics import MeshSums, distance_sums, observed_free_share
    from reconstruct.distance import surface_distance

    points = mesh_samples(mesh, bounds, density)
    if len(points) == 0:
        sums = MeshSums(threshold, ref_points=len(ref_points), empty=1)
        dropped = 1.0
    else:
        sums = distance_sums(surface_distance(*ref, points), surface_distance(mesh.vertices, mesh.faces, ref_points),
                             threshold)
        dropped = float((surface_distance(mesh.vertices, mesh.faces, input_points) > grid.voxel_size).mean()) \
            if len(input_points) else float("nan")
    return sums, {"free_share": observed_free_share(points, grid), "dropped_share": dropped, "points": len(points)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--split-dir", type=Path, default=ROOT / "data" / "val")
    p.add_argument("--pred", type=Path, help="an sc-predict prediction folder of --split-dir")
    p.add_argument("--oracle", action="store_true", help="mesh the target TDF (a perfect completion)")
    p.add_argument("--scenes", type=int, default=5)
    p.add_argument("--density", type=float, default=1000.0, help="samples per m^2")
    p.add_argument("--threshold", type=float, default=0.05)
    args = p.parse_args(argv)
    if args.oracle == (args.pred is not None):
        p.error("give exactly one of --oracle and --pred")

    from complete.data.format import key
    from complete.data.splits import grid_bounds, level_grid, read_split
    from complete.evaluation.predictions import read_scene_prediction
    from complete.evaluation.scoring import complete_mesh, scene_config, surface_samples
    from complete.pipeline import PipelineConfig
    from complete.types import CompletionResult
    from complete.config import CompletionConfig
    from complete.meshing import extract_completion_mesh
    from viz.mesh import extract_mesh

    split = read_split(args.split_dir)
    config = scene_config(split.manifest)
    base = PipelineConfig().mesh
    totals: dict = {}
    rows = []
    for shard in split.shards[: args.scenes]:
        arrays = split.load(shard)
        grid = level_grid(arrays, 0)
        bounds = grid_bounds(arrays)
        if args.oracle:
            tdf = arrays[key(0, "target_tdf")].astype(np.float32)
            labels = arrays[key(0, "target_labels")]
        else:
            tdf, labels = read_scene_prediction(args.pred / shard["file"], grid.shape)
        ref = complete_mesh(shard["seed"], config, arrays, split.root / shard["file"])
        ref_points = surface_samples(*ref, bounds, args.density, seed=1)
        fused = extract_mesh(grid, base)
        input_points = mesh_samples(fused, bounds, args.density)
        meshes = {"input": fused}
        seconds = {}
        for surface in SURFACES:
            t = time.perf_counter()
            meshes[surface] = extract_completion_mesh(CompletionResult(tdf, labels.astype(np.uint8), grid),
                                                      CompletionConfig(surface=surface), base)
            seconds[surface] = time.perf_counter() - t
        row = {"scene": shard["file"]}
        for name, mesh in meshes.items():
            sums, extra = score(mesh, ref, ref_points, input_points, grid, bounds, args.density, args.threshold)
            acc = totals.setdefault(name, {"sums": None, "free": [], "dropped": []})
            acc["sums"] = sums if acc["sums"] is None else acc["sums"] + sums
            acc["free"].append(extra["free_share"])
            acc["dropped"].append(extra["dropped_share"])
            row[name] = {**sums.metrics(), **extra, "seconds": seconds.get(name)}
        rows.append(row)
        print(shard["file"], {n: round(row[n]["fscore"], 3) for n in meshes}, file=sys.stderr)

    table = {name: {**acc["sums"].metrics(), "free_share": float(np.nanmean(acc["free"])),
                    "dropped_share": float(np.nanmean(acc["dropped"]))} for name, acc in totals.items()}
    source = "oracle" if args.oracle else args.pred.name
    out = ROOT / "benchmarks" / "results" / f"extraction-{source}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    from complete.network.numerics import cpu_description

    out.write_text(json.dumps({"machine": cpu_description(), "data": str(args.split_dir), "seed": split.manifest.get("seed"), "source": source,
                               "scenes": len(rows), "pooled": table, "per_scene": rows}, indent=2, default=float))
    print(f"| mesh ({source}, {len(rows)} scenes of {args.split_dir}) | accuracy cm | completeness cm | Chamfer cm | "
          f"F@{args.threshold * 100:.0f}cm | in observed free space | observed surface dropped |")
    print("|---|---|---|---|---|---|---|")
    for name, m in table.items():
        print(f"| {name} | {100 * m['accuracy']:.2f} | {100 * m['completeness']:.2f} | {100 * m['chamfer']:.2f} | "
              f"{100 * m['fscore']:.1f}% | {100 * m['free_share']:.2f}% | {100 * m['dropped_share']:.2f}% |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
