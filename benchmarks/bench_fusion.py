"""Fusion throughput and memory on the real HoloLens sequence.

Compares, in one run and interleaved (this machine's timings drift between runs):

* ``bare``: a bare Open3D VoxelBlockGrid integrate loop at the finest voxel size, reading included
  (Open3D's own image reader, one grid, colour);
* ``sc-reconstruct``: the command ``sc-reconstruct --rgbd DIR --out mesh.ply --no-complete``, run
  in this process: survey, fusion of the finest level, the mesh from its sparse blocks, writing
  the PLY and its JSON;
* ``pipeline + grids``: ``Pipeline().run()`` fusing all three levels with free-space carving, plus
  the dense export of the grids that completion and ``--save-grids`` read (writing them excluded).

Then peak RSS of the whole pipeline in fresh processes over the sequence once and three times
(the same room, three times the frames): it must not grow with the number of frames.

Usage: python benchmarks/bench_fusion.py [--rgbd DIR] [--repeats N] [--out-dir benchmarks/results]
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DEFAULT_DATA = REPO.parent / "shared" / "data" / "hololens2_000"


def bare_loop(data: Path, voxel: float, max_depth: float, block_resolution: int = 16) -> float:
    """Seconds for a plain Open3D integrate loop over every frame, reading included (Open3D's
    usual 16^3 blocks unless told otherwise)."""
    import open3d as o3d
    import open3d.core as o3c

    k = o3c.Tensor(np.loadtxt(data / "K.txt"), o3c.float64)
    poses = np.loadtxt(data / "poses.txt").reshape(-1, 4, 4)
    colors = sorted((data / "images").glob("*.png"))
    depths = sorted((data / "depth").glob("*.png"))
    t = time.perf_counter()
    vbg = o3d.t.geometry.VoxelBlockGrid(("tsdf", "weight", "color"), (o3c.float32,) * 3, (1, 1, 3), voxel,
                                        block_resolution, 10000, o3c.Device("CPU:0"))
    for pose, c, d in zip(poses, colors, depths):
        color = o3d.t.io.read_image(str(c))
        depth = o3d.t.io.read_image(str(d))
        extrinsic = o3c.Tensor(np.linalg.inv(pose), o3c.float64)
        blocks = vbg.compute_unique_block_coordinates(depth, k, extrinsic, 1000.0, max_depth, 3.0)
        vbg.integrate(blocks, depth, color, k, k, extrinsic, 1000.0, max_depth, 3.0)
    return time.perf_counter() - t


def cli_run(data: Path, voxel: float, max_depth: float, out: Path) -> dict:
    """``sc-reconstruct --rgbd DATA --out OUT --no-complete``, in this process (its imports are
    warm, like the bare loop's): survey, fusion of the finest level, the mesh from its blocks,
    writing the PLY and its JSON."""
    from complete.cli.reconstruct import main

    t = time.perf_counter()
    code = main(["--rgbd", str(data), "--out", str(out), "--no-complete", "--voxel-size", str(voxel),
                 "--max-depth", str(max_depth), "--force"])
    total = time.perf_counter() - t
    if code != 0:
        raise RuntimeError(f"sc-reconstruct exited with {code}")
    stats = json.loads(out.with_name(out.name + ".json").read_text())["stats"]
    return {"total": total, "stages": stats["seconds"], "frames": stats["frames"], "vertices": stats["vertices"]}


def pipeline_grids_run(data: Path, voxel: float, max_depth: float) -> dict:
    """``Pipeline().run()`` with every level fused and free space carved (what completion and
    ``--save-grids`` run), then the dense export of the three grids (writing them excluded)."""
    from complete.pipeline import Pipeline, PipelineConfig
    from reconstruct.fusion import FusionConfig
    from reconstruct.readers import load_frames

    t = time.perf_counter()
    config = PipelineConfig(fusion=FusionConfig(voxel_size=voxel, max_depth=max_depth), progress=False,
                            completion=None)  # fusion and export alone, whether or not weights ship
    result = Pipeline(config).run(load_frames(data))
    result.grids  # the dense export, timed into result.timings['export']
    return {"total": time.perf_counter() - t, "stages": dict(result.timings), "grid": list(result.grids.finest.shape)}


def stage_costs(data: Path, voxel: float, max_depth: float) -> dict:
    """Integration against free-space carving and dense export, on frames decoded beforehand."""
    from complete.pipeline import Pipeline, PipelineConfig
    from reconstruct.fusion import FusionConfig, TSDFFusion
    from reconstruct.readers import load_frames

    frames = list(load_frames(data))
    config = FusionConfig(voxel_size=voxel, max_depth=max_depth)
    survey = Pipeline(PipelineConfig(fusion=config, progress=False)).survey(frames)  # sizes the pools
    timings = {}
    for carve in (False, True):
        fusion = TSDFFusion(config, survey.alignment.world_from_aligned, carve=carve,
                            surface_area_m2=survey.surface_area_m2)
        t = time.perf_counter()
        for frame in frames:
            fusion.integrate(frame)
        timings["integrate_carving" if carve else "integrate_no_carving"] = time.perf_counter() - t
    t = time.perf_counter()
    fusion.export()
    timings["dense_export"] = time.perf_counter() - t
    timings["carving"] = timings["integrate_carving"] - timings["integrate_no_carving"]
    return timings


def peak_rss_mb(data: Path, repeat: int) -> float:
    """Peak RSS of a fresh process fusing the sequence ``repeat`` times over."""
    code = f"""
import sys
sys.path.insert(0, {str(REPO)!r})
from complete.pipeline import Pipeline, PipelineConfig
from reconstruct.readers import load_frames
frames = load_frames({str(data)!r})
frames.records = frames.records * {repeat}
Pipeline(PipelineConfig(progress=False, completion=None)).run(frames).grids  # with the dense export
# VmHWM, not ru_maxrss: Linux carries ru_maxrss over exec from the forking parent.
print(int([l for l in open("/proc/self/status") if l.startswith("VmHWM")][0].split()[1]) / 1024)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rgbd", type=Path, default=DEFAULT_DATA)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--voxels", type=float, nargs="+", default=[0.047, 0.02])
    parser.add_argument("--max-depth", type=float, default=4.0)
    parser.add_argument("--out-dir", type=Path, default=REPO / "benchmarks" / "results")
    args = parser.parse_args(argv)
    if not args.rgbd.is_dir():
        print(f"bench_fusion: {args.rgbd} is absent; pass --rgbd", file=sys.stderr)
        return 2
    args.out_dir.mkdir(parents=True, exist_ok=True)
    import open3d  # noqa: F401  (import cost is outside every timed region)
    import skimage.measure  # noqa: F401
    import trimesh  # noqa: F401

    report = {"data": str(args.rgbd), "max_depth": args.max_depth, "runs": {}}
    for voxel in args.voxels:
        bare, bare8, pipe, pipe_grids = [], [], [], []
        bare_loop(args.rgbd, voxel, args.max_depth)  # warm the page cache and Open3D
        cli_run(args.rgbd, voxel, args.max_depth, args.out_dir / "bench_mesh.ply")  # and the pipeline's imports
        for _ in range(args.repeats):
            bare.append(bare_loop(args.rgbd, voxel, args.max_depth))
            # The same loop with the pipeline's level-0 block size: the like-for-like baseline.
            bare8.append(bare_loop(args.rgbd, voxel, args.max_depth, block_resolution=8))
            pipe.append(cli_run(args.rgbd, voxel, args.max_depth, args.out_dir / "bench_mesh.ply"))
            pipe_grids.append(pipeline_grids_run(args.rgbd, voxel, args.max_depth))
        n = pipe[0]["frames"]
        bare_s, bare8_s = statistics.median(bare), statistics.median(bare8)
        pipe_s = statistics.median(p["total"] for p in pipe)
        grids_s = statistics.median(p["total"] for p in pipe_grids)
        stages = {k: statistics.median(p["stages"][k] for p in pipe) for k in pipe[0]["stages"]}
        costs = stage_costs(args.rgbd, voxel, args.max_depth)
        report["runs"][f"{voxel * 100:.1f}cm"] = {
            "frames": n, "grid": pipe_grids[0]["grid"], "vertices": pipe[0]["vertices"],
            "bare_s": bare, "bare_8_s": bare8, "pipeline_s": [p["total"] for p in pipe],
            "pipeline_with_grids_s": [p["total"] for p in pipe_grids],
            "ratio_to_bare_8": pipe_s / bare8_s, "ratio_with_grids_to_bare_8": grids_s / bare8_s,
            "bare_fps": n / bare_s, "pipeline_fps": n / pipe_s, "ratio": pipe_s / bare_s,
            "pipeline_stages_s": stages,
            "pipeline_with_grids_stages_s": {k: statistics.median(p["stages"][k] for p in pipe_grids)
                                             for k in pipe_grids[0]["stages"]},
            "export_s": statistics.median(p["stages"]["export"] for p in pipe_grids),
            "stage_costs_s": costs,
        }
        print(f"{voxel * 100:.1f} cm: bare {bare_s:.2f} s (8^3 blocks: {bare8_s:.2f} s), pipeline {pipe_s:.2f} s "
              f"({n / pipe_s:.0f} fps), ratio {pipe_s / bare_s:.2f} ({pipe_s / bare8_s:.2f} to 8^3), with grids "
              f"{grids_s:.2f} s; carving {costs['carving']:.2f} s + export {costs['dense_export']:.2f} s vs "
              f"integration {costs['integrate_no_carving']:.2f} s", file=sys.stderr)
    for leftover in ("bench_mesh.ply", "bench_mesh.ply.json"):
        (args.out_dir / leftover).unlink(missing_ok=True)
    report["peak_rss_mb"] = {f"x{r}": peak_rss_mb(args.rgbd, r) for r in (1, 3)}
    print(f"peak RSS: {report['peak_rss_mb']}", file=sys.stderr)
    from complete.network.numerics import cpu_description

    report["machine"] = cpu_description()
    (args.out_dir / "fusion.json").write_text(json.dumps(report, indent=2) + "\n")
    print(markdown(report))
    return 0


def markdown(report: dict) -> str:
    lines = ["| voxel | frames | bare loop, 16^3 blocks | bare loop, 8^3 blocks | `sc-reconstruct --no-complete` "
             "| ratio to 16^3 / 8^3 | pipeline + dense grids | ratio to 8^3 | integration | "
             "carving + dense export |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for name, r in report["runs"].items():
        bare, bare8 = statistics.median(r["bare_s"]), statistics.median(r["bare_8_s"])
        pipe, grids = statistics.median(r["pipeline_s"]), statistics.median(r["pipeline_with_grids_s"])
        c = r["stage_costs_s"]
        lines.append(f"| {name} | {r['frames']} | {bare:.2f} s ({r['frames'] / bare:.0f} fps) | {bare8:.2f} s | "
                     f"{pipe:.2f} s ({r['pipeline_fps']:.0f} fps) | {r['ratio']:.2f} / {r['ratio_to_bare_8']:.2f} | "
                     f"{grids:.2f} s | {r['ratio_with_grids_to_bare_8']:.2f} | {c['integrate_no_carving']:.2f} s | "
                     f"{c['carving'] + c['dense_export']:.2f} s |")
    rss = report["peak_rss_mb"]
    lines.append("")
    lines.append(f"Peak RSS at 4.7 cm: {rss['x1']:.0f} MB for the 187 frames, {rss['x3']:.0f} MB for the same "
                 f"room scanned three times over (561 frames).")
    lines.append("")
    lines.append("Stages of `sc-reconstruct` (median): " + "; ".join(
        f"{name}: " + ", ".join(f"{k} {v:.2f} s" for k, v in r["pipeline_stages_s"].items())
        for name, r in report["runs"].items()) + ".")
    lines.append("")
    lines.append("Stages of the pipeline with grids (median): " + "; ".join(
        f"{name}: " + ", ".join(f"{k} {v:.2f} s" for k, v in r["pipeline_with_grids_stages_s"].items())
        + f" (grid {'x'.join(map(str, r['grid']))})" for name, r in report["runs"].items()) + ".")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
