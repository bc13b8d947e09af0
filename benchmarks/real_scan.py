"""Completion of a real scan against a pseudo ground truth.

On ``../shared/data/hololens2_000`` (187 HoloLens 2 frames), the **input** is every other frame
of the first half of the sequence and the **pseudo ground truth** is the fusion of all frames,
both fused at 4.7 cm in the input's world frame. Reported:

* **L1 on revealed space**: on the input's level-0 grid, the voxels the input did not observe
  (``known`` False) but the whole scan did; the pseudo-ground-truth TDF there is the whole
  scan's |TSDF| (voxels, truncated at 3; a projective TSDF, so it overstates distances to
  surfaces seen at a slant). Rows: the input as it is (TDF 3 where unknown), ours, and any other
  method of :data:`complete.evaluation.methods.METHODS` given with ``--methods`` (e.g. ``poisson``).
* **Mesh metrics** at 5 cm against the pseudo-ground-truth mesh (accuracy, completeness,
  Chamfer, precision, recall, F-score; points sampled at 1000 per m^2 on both meshes inside the
  pseudo ground truth's bounding box, exact point-to-mesh distances).
* **Sensor consistency** of each output: the share of its surface in space the input observed
  as free (:func:`complete.evaluation.metrics.observed_free_share`), and the share of the input's fused
  surface farther than a voxel from it (dropped).
* **Speed** (``--timing``): ``sc-reconstruct`` on the whole sequence at 4.7 cm with the default
  completion and with ``--no-complete``, one after the other in this run: wall time and stages.

    .venv/bin/python benchmarks/real_scan.py [--weights DIR] [--methods poisson] [--timing]

Writes benchmarks/results/real_scan.json and prints Markdown tables.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
DATA = ROOT.parent / "shared" / "data" / "hololens2_000"
OUT = ROOT / "benchmarks" / "results" / "real_scan.json"
DENSITY = 1000.0
THRESHOLD = 0.05


def fuse(frames, voxel_size, weights=None, complete=False, surface="signed"):
    from complete.config import CompletionConfig
    from complete.pipeline import Pipeline, PipelineConfig
    from reconstruct.fusion import FusionConfig

    completion = CompletionConfig(weights=weights, surface=surface) if complete else None
    config = PipelineConfig(fusion=FusionConfig(voxel_size=voxel_size), completion=completion)
    return Pipeline(config).run(frames)


#: The rows of the network's completion: one completion, meshed as each option of sc-reconstruct would.
OURS = ("ours (signed surface)", "ours (signed, unrestrained)", "ours (observed part only)", "ours (tdf surface)")


def variants(run) -> dict:
    """The meshes of :data:`OURS` from one completed run (default options): the default, the same with
    ``--unrestrained --min-confidence 0``, the default's mesh without any completed surface (what
    meshing the completed grid gives the observed surface alone), and ``--surface tdf``."""
    from dataclasses import replace

    from complete.config import CompletionConfig
    from complete.meshing import extract_completion_mesh, mesh_completion
    from complete.restraint import RestraintConfig, restrain

    plain = replace(run.completion, allowed=None, confidence=None, unsure=None)
    default = restrain(plain, run.config.completing.restraint)
    unrestrained = CompletionConfig(restraint=RestraintConfig(min_confidence=0.0, below_floor=False, behind_voxels=0,
                                                              wall_height=0.0))
    return {OURS[0]: run.mesh,
            OURS[1]: mesh_completion(plain, unrestrained)[1],
            OURS[2]: extract_completion_mesh(replace(default, allowed=np.zeros_like(default.allowed), unsure=None)),
            OURS[3]: extract_completion_mesh(default, CompletionConfig(surface="tdf"))}


def lookup(grid, source, values, fill):
    """``values`` (an array on ``source``'s voxels) at the voxel centres of ``grid``, nearest voxel
    in the world frame; ``fill`` outside ``source``."""
    ijk = np.indices(grid.shape).reshape(3, -1).T.astype(np.float64)
    world = ijk @ grid.world_from_grid[:3, :3].T + grid.world_from_grid[:3, 3]
    src = np.rint(world @ source.grid_from_world[:3, :3].T + source.grid_from_world[:3, 3]).astype(np.int64)
    inside = np.all((src >= 0) & (src < np.array(source.shape)), axis=1)
    out = np.full(len(src), fill, dtype=values.dtype)
    out[inside] = values[tuple(src[inside].T)]
    return out.reshape(grid.shape)


def mesh_scores(mesh, ref, ref_points, input_points, grid, bounds) -> dict:
    """A mesh against the reference run ``ref`` (the whole scan): the mesh metrics, its share in the
    input's observed free space, the input surface it dropped, and where its completed surface lies
    (:func:`complete.evaluation.metrics.completed_surface_scores`, keys ``completed_*``)."""
    from complete.evaluation.completed import completed_faces, completed_surface_scores, hole_scores
    from complete.evaluation.metrics import MeshSums, distance_sums, mesh_area, observed_free_share
    from complete.evaluation.scoring import surface_samples
    from reconstruct.distance import surface_distance

    ref_mesh = ref.mesh
    if len(mesh.faces) == 0:
        return {**MeshSums(THRESHOLD, ref_points=len(ref_points), empty=1).metrics(), "free_share": float("nan"),
                "dropped_share": 1.0}
    points = surface_samples(mesh.vertices, mesh.faces, bounds, DENSITY, seed=0)
    sums = distance_sums(surface_distance(ref_mesh.vertices, ref_mesh.faces, points),
                         surface_distance(mesh.vertices, mesh.faces, ref_points), THRESHOLD)
    dropped = surface_distance(mesh.vertices, mesh.faces, input_points) > grid.voxel_size
    out = {**sums.metrics(), "free_share": observed_free_share(points, grid), "dropped_share": float(dropped.mean()),
           "area_m2": float(mesh_area(mesh.vertices, mesh.faces))}
    completed = completed_faces(mesh)
    out["completed_area_m2"] = float(mesh_area(mesh.vertices, completed)) if len(completed) else 0.0
    samples = surface_samples(mesh.vertices, completed, bounds, DENSITY, seed=3) if len(completed) else np.zeros((0, 3))
    scores = completed_surface_scores(samples, ref_mesh.vertices, ref_mesh.faces, ref.grids.finest,
                                      ref.grids.aligned_from_world, THRESHOLD)
    out.update({f"completed_{k}": v for k, v in scores.items()})
    out.update({f"completed_{k}": v for k, v in hole_scores(mesh.vertices, completed).items()})
    out.update({f"mesh_{k}": v for k, v in hole_scores(mesh.vertices, mesh.faces).items()})
    return out


def shard_arrays(grids) -> dict:
    """A fused hierarchy as the arrays of a shard's input (for the methods of complete.evaluation).
    The grids' own frame is kept: origin and voxel size only matter for meshes, which are made
    here from the returned TDF."""
    from complete.data.format import key

    arrays = {}
    for lv, g in enumerate(grids.levels):
        arrays[key(lv, "input_tsdf")] = g.tsdf
        arrays[key(lv, "known")] = g.known
        arrays[key(lv, "origin")] = np.zeros(3)
        arrays[key(lv, "voxel_size")] = np.float64(g.voxel_size)
    return arrays


def timing(data: Path, voxel_size: float, weights) -> dict:
    """sc-reconstruct on the whole sequence, completed and not, one after the other."""
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, extra in (("no-complete", ["--no-complete"]), ("complete", [])):
            cmd = [str(ROOT / ".venv" / "bin" / "sc-reconstruct"), "--rgbd", str(data), "--out", f"{tmp}/{name}.ply",
                   "--voxel-size", str(voxel_size)] + extra + (["--weights", str(weights)] if weights and not extra else [])
            t = time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True)
            wall = time.perf_counter() - t
            doc = json.loads(Path(f"{tmp}/{name}.ply.json").read_text())
            stats = doc["stats"]  # the JSON beside the mesh: the stages' seconds, the grid's shape
            out[name] = {"wall_s": round(wall, 2), "stages_s": stats.get("seconds"),
                         "grid_shape": stats.get("grid_shape"),
                         "levels_s": (stats.get("completion") or {}).get("seconds_per_level")}
    out["completion_adds_s"] = round(out["complete"]["wall_s"] - out["no-complete"]["wall_s"], 2)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--rgbd", type=Path, default=DATA)
    p.add_argument("--weights", type=Path, help="ScanComplete weights (default: the shipped ones)")
    p.add_argument("--voxel-size", type=float, default=0.047)
    p.add_argument("--methods", nargs="*", default=[], help="other complete.evaluation methods, e.g. poisson")
    p.add_argument("--timing", action="store_true", help="also time sc-reconstruct on the whole sequence")
    p.add_argument("--out", type=Path, default=OUT)
    args = p.parse_args(argv)
    if not args.rgbd.is_dir():
        print(f"real_scan: {args.rgbd} is missing (the shared HoloLens sequence); nothing to measure", file=sys.stderr)
        return 2

    from complete.evaluation.methods import METHODS, MethodOptions, completion_mesh
    from complete.evaluation.metrics import input_tdf
    from complete.evaluation.scoring import surface_samples
    from complete.network.shipped import shipped_weights
    from reconstruct.readers import load_frames

    weights = args.weights or shipped_weights()
    if weights is None:
        print("real_scan: no --weights and none ship with the package", file=sys.stderr)
        return 2
    frames = load_frames(args.rgbd)
    n = len(frames)
    half = [frames[i] for i in range(0, n // 2, 2)]
    t0 = time.perf_counter()
    gt = fuse(frames, args.voxel_size)
    inp = fuse(half, args.voxel_size)
    run = fuse(half, args.voxel_size, weights=str(weights), complete=True, surface="signed")
    ours = variants(run)
    grid = run.completion.grid
    gt_grid = gt.grids.finest
    gt_known = lookup(grid, gt_grid, gt_grid.known, False)
    gt_tdf = np.minimum(np.abs(lookup(grid, gt_grid, gt_grid.tsdf, np.float32(3.0))), 3.0)
    revealed = (~grid.known) & gt_known

    def l1(tdf):
        return float(np.abs(np.clip(tdf, 0, 3) - gt_tdf)[revealed].mean())

    lo, hi = gt.mesh.bounds
    bounds = np.stack([lo - 0.05, hi + 0.05])
    ref_points = surface_samples(gt.mesh.vertices, gt.mesh.faces, bounds, DENSITY, seed=1)
    input_points = surface_samples(inp.mesh.vertices, inp.mesh.faces, bounds, DENSITY, seed=2)
    rows = {"input (no completion)": {"l1_revealed": l1(input_tdf(grid.tsdf, grid.known)),
                                      **mesh_scores(inp.mesh, gt, ref_points, input_points, grid, bounds)}}
    for name, mesh in ours.items():
        rows[name] = {"l1_revealed": l1(run.completion.tdf),
                      **mesh_scores(mesh, gt, ref_points, input_points, grid, bounds),
                      "seconds_per_level": [round(lv.seconds, 2) for lv in run.completion.levels]}
    for name in args.methods:
        method = METHODS[name]
        method_run = method.make(MethodOptions(weights=str(weights), mesh=False) if method.uses_weights
                                 else MethodOptions(mesh=False))
        pred = method_run(shard_arrays(run.grids))
        mesh = completion_mesh(pred.tdf, pred.labels, grid)
        rows[name] = {"l1_revealed": l1(pred.tdf), **mesh_scores(mesh, gt, ref_points, input_points, grid, bounds)}
    base = rows["input (no completion)"]["fscore"]
    for r in rows.values():
        r["fscore_gain"] = r["fscore"] - base  # F-score at 5 cm over the fused mesh's
    doc = {"data": str(args.rgbd), "frames": n, "input_frames": len(half), "voxel_size": args.voxel_size,
           "weights": str(weights), "grid_shape": list(grid.shape), "revealed_voxels": int(revealed.sum()),
           "seconds": round(time.perf_counter() - t0, 1), "rows": rows}
    if args.timing:
        doc["timing"] = timing(args.rgbd, args.voxel_size, args.weights)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    from complete.network.numerics import cpu_description

    doc["machine"] = cpu_description()
    args.out.write_text(json.dumps(doc, indent=2, default=float))

    print(f"hololens2_000: input {len(half)} of {n} frames (every other frame of the first half), pseudo ground "
          f"truth all {n}; {args.voxel_size * 100:.1f} cm grid {tuple(grid.shape)}, {int(revealed.sum())} revealed voxels\n")
    print("| method | L1 revealed space | accuracy cm | completeness cm | Chamfer cm | recall | F@5cm | "
          "in observed free space | observed surface dropped |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, r in rows.items():
        print(f"| {name} | {r['l1_revealed']:.3f} | {100 * r['accuracy']:.2f} | {100 * r['completeness']:.2f} | "
              f"{100 * r['chamfer']:.2f} | {100 * r['recall']:.1f}% | {100 * r['fscore']:.1f}% | "
              f"{100 * r['free_share']:.2f}% | {100 * r['dropped_share']:.2f}% |")
    print("\nThe completed surface (the faces the input did not observe), against the whole scan:\n")
    print("| method | completed m^2 | accuracy @5cm (confirmable) | confirmable | seen through | below the floor | "
          "outside the room | small holes per m^2 | F@5cm gain |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, r in rows.items():
        if r.get("completed_area_m2"):
            print(f"| {name} | {r['completed_area_m2']:.1f} | {100 * r['completed_accuracy']:.1f}% | "
                  f"{100 * r['completed_confirmable']:.1f}% | {100 * r['completed_seen_free']:.2f}% | "
                  f"{100 * r['completed_below_floor']:.1f}% | {100 * r['completed_outside_room']:.1f}% | "
                  f"{r['completed_small_holes_per_m2']:.2f} | {100 * r['fscore_gain']:+.1f} |")
    if args.timing:
        t = doc["timing"]
        print(f"\nsc-reconstruct, all {n} frames at {args.voxel_size * 100:.1f} cm: {t['no-complete']['wall_s']} s "
              f"with --no-complete, {t['complete']['wall_s']} s completed (+{t['completion_adds_s']} s)")
        for name in ("no-complete", "complete"):
            stages = ", ".join(f"{k} {v:.2f} s" for k, v in (t[name]["stages_s"] or {}).items())
            levels = ", ".join(f"{k} {v:.2f} s" for k, v in (t[name]["levels_s"] or {}).items())
            print(f"  {name}: {stages}" + (f" (completion: {levels}; grid {t[name]['grid_shape']})" if levels else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
