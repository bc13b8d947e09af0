"""Completion speed: seconds per level and in total for the paper's four scene sizes (its appendix
timing table: 82x64x64, 100x64x114, 162x64x164, 204x64x222 voxels at 4.7 cm, three levels), the
seconds per million voxels, peak RSS, and the numerics (fp32, fp32 channels-last, bf16) with the
largest TDF difference to fp32.

Each measurement runs in a fresh process (so peak RSS is that run's), on the ``cpu`` preset's
architecture with weights drawn from a fixed seed (the cost does not depend on their values) and a
random partial scan of the size, after one warm-up run of the same size in the same process.

    .venv/bin/python benchmarks/bench_completion.py [--preset cpu] [--repeats 2]

Writes benchmarks/results/completion.json and prints markdown tables.
"""
from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

SIZES = ((82, 64, 64), (100, 64, 114), (162, 64, 164), (204, 64, 222))
NUMERICS = ("fp32", "fp32-channels-last", "bf16")
OUT = Path(__file__).parent / "results" / "completion.json"


def make_model(preset: str, numerics: str, seed: int = 0):
    import torch

    from complete.network.hierarchy import ScanComplete
    from complete.network.level import LevelNet
    from complete.network.level import preset as level_preset

    torch.manual_seed(seed)
    nets = []
    for lv in range(3):
        net = LevelNet(level_preset(preset, lv))
        for p in net.parameters():  # all weights random (the zero-initialised block outputs too)
            torch.nn.init.normal_(p, std=0.05)
        nets.append(net)
    return ScanComplete(nets, numerics=numerics)


def make_scans(shape, seed: int = 0):
    rng = np.random.default_rng(seed)
    scans, s = [], tuple(shape)
    for _ in range(3):
        scan = np.empty((2,) + s, np.float32)
        scan[1] = rng.random(s) < 0.6
        scan[0] = np.where(scan[1] > 0, rng.uniform(-1, 1, s), -1)
        scans.append(scan)
        s = tuple(x // 2 for x in s)
    return scans


def one(shape, preset: str, numerics: str, repeats: int, save_tdf: str | None) -> dict:
    """Time completing one size in this process."""
    model = make_model(preset, numerics)
    scans = make_scans(shape)
    model.complete_levels(scans)  # warm-up: oneDNN primitives, allocator
    runs = []
    for _ in range(repeats):
        t = time.perf_counter()
        out = model.complete_levels(scans)
        runs.append((time.perf_counter() - t, [o.seconds for o in out]))
    best = min(runs, key=lambda r: r[0])
    if save_tdf:
        np.save(save_tdf, out[0].tdf)
    voxels = int(np.prod(shape))
    return {"shape": list(shape), "numerics": model.numerics.mode, "total_s": round(best[0], 3),
            "levels_s": [round(x, 3) for x in best[1]],  # finest first
            "s_per_mvoxel": round(best[0] / (voxels / 1e6), 3),
            "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
            "runs_s": [round(r[0], 3) for r in runs]}




def child(args) -> dict:
    cmd = [sys.executable, __file__, "--one", "x".join(map(str, args["shape"])), "--preset", args["preset"],
           "--numerics", args["numerics"], "--repeats", str(args["repeats"])]
    if args.get("save_tdf"):
        cmd += ["--save-tdf", args["save_tdf"]]
    result = subprocess.run(cmd, capture_output=True, text=True, check=True)
    return json.loads(result.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--numerics-size", default="100x64x114", help="the size at which every numerics is compared")
    parser.add_argument("--one", help=argparse.SUPPRESS)
    parser.add_argument("--numerics", default="auto", help=argparse.SUPPRESS)
    parser.add_argument("--save-tdf", help=argparse.SUPPRESS)
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()
    if args.one:
        shape = tuple(int(v) for v in args.one.split("x"))
        print(json.dumps(one(shape, args.preset, args.numerics, args.repeats, args.save_tdf)))
        return

    import tempfile

    from complete.network.numerics import cpu_description

    machine = cpu_description()
    sizes = [child({"shape": s, "preset": args.preset, "numerics": "auto", "repeats": args.repeats}) for s in SIZES]
    shape = tuple(int(v) for v in args.numerics_size.split("x"))
    numerics = []
    with tempfile.TemporaryDirectory() as tmp:
        for mode in NUMERICS:
            path = f"{tmp}/{mode}.npy"
            numerics.append(child({"shape": shape, "preset": args.preset, "numerics": mode, "repeats": args.repeats,
                                   "save_tdf": path}))
        ref = np.load(f"{tmp}/fp32.npy")
        for row in numerics:
            row["max_tdf_diff_to_fp32"] = float(np.abs(np.load(f"{tmp}/{row['numerics']}.npy") - ref).max())
    result = {"machine": machine, "preset": args.preset, "sizes": sizes, "numerics": numerics,
              "paper_gtx1080_total_s_204x64x222": 37.3}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1))
    print(f"CPU: {machine['cpu']}, {machine['cores']} cores, flags {machine['flags']}, auto numerics {machine['auto_numerics']}")
    print("\n| voxels | level 2 (18.8 cm) | level 1 (9.4 cm) | level 0 (4.7 cm) | total | s per Mvoxel | peak RSS |")
    print("|---|---|---|---|---|---|---|")
    for r in sizes:
        lv = r["levels_s"]
        print(f"| {'x'.join(map(str, r['shape']))} | {lv[2]:.2f} s | {lv[1]:.2f} s | {lv[0]:.2f} s | {r['total_s']:.2f} s "
              f"| {r['s_per_mvoxel']:.2f} | {r['peak_rss_mb']:.0f} MB |")
    print(f"\n| numerics ({args.numerics_size}) | total | max TDF difference to fp32 (voxels) |")
    print("|---|---|---|")
    for r in numerics:
        print(f"| {r['numerics']} | {r['total_s']:.2f} s | {r['max_tdf_diff_to_fp32']:.2e} |")


if __name__ == "__main__":
    main()
