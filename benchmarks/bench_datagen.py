"""Training-data throughput: seconds per typical two-room scene, all three levels, on one core.

Runs ``generate_shard`` (generation, camera planning, rendering, fusion, targets, crops and the
compressed write) for a few two-room scenes with one thread everywhere, and reports the median
seconds per stage and the projected time for the paper's 5,000 training scenes.

    .venv/bin/python benchmarks/bench_datagen.py [--scenes 5]

Writes benchmarks/results/datagen.json and prints a markdown table.
"""
from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core: set before Open3D is imported

import argparse  # noqa: E402
import json  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

STAGES = ("generation", "planning", "rendering", "fusion", "targets", "crops", "write")


def main() -> None:
    import open3d as o3d

    from complete.synth.datagen import ShardJob, generate_shard, scene_seed
    from complete.synth.pairs import DataConfig
    from complete.synth.scene import PRESETS

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=5)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "datagen.json")
    args = parser.parse_args()
    # Open3D parallelises with TBB, which OMP_NUM_THREADS does not limit.
    o3d.utility.set_max_threads(1)
    config = DataConfig(scene=PRESETS["two-room"])
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.scenes):
            t = time.perf_counter()
            meta = generate_shard(ShardJob(tmp, i, scene_seed(0, "train", i), "train", config, threads=1))
            wall = time.perf_counter() - t
            size = (Path(tmp) / meta["file"]).stat().st_size
            stages = dict(meta["seconds"])
            stages["write"] = round(wall - sum(stages.values()), 3)  # compression and file write
            rows.append({"seed": meta["seed"], "extent_m": meta["extent_m"], "frames": meta["frames"],
                         "crops_per_level": meta["crops"], "shard_mb": round(size / 1e6, 2),
                         "total_s": round(wall, 2), **stages})
    median = {k: float(np.median([r[k] for r in rows])) for k in STAGES + ("total_s", "frames", "shard_mb")}
    from complete.network.numerics import cpu_description

    threads = (f"one thread: OMP_NUM_THREADS={os.environ['OMP_NUM_THREADS']}, Open3D max threads "
               f"{o3d.utility.get_max_threads()}, ray casting 1")
    result = {"machine": {**cpu_description(), "note": threads},
              "scenes": rows, "median": median,
              "hours_for_5000_scenes_one_core": round(5000 * median["total_s"] / 3600, 1)}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1))
    print("| stage | median s per scene |\n|---|---|")
    for k in STAGES:
        print(f"| {k} | {median[k]:.2f} |")
    print(f"| **total** | **{median['total_s']:.2f}** |")
    print(f"\n{args.scenes} two-room scenes, median {median['frames']:.0f} frames and {median['shard_mb']:.2f} MB "
          f"each; 5,000 scenes on one core: {result['hours_for_5000_scenes_one_core']} h")


if __name__ == "__main__":
    main()
