"""How like real scans the virtual ones are: the same statistics of real frames and of virtual ones.

Real: the HoloLens 2 room (``../shared/data/hololens2_000``, all 187 frames) and the TUM fr1/xyz
Kinect frames (``../shared/data/tum_fr1xyz_pairs``, 4 frames). Virtual: scenes of the validation
split's seeds (default preset), scanned by each named scan of ``complete.synth.scan.SCANS``
(``views``, the paper's cameras and a Kinect-class sensor; ``handheld``, a walk with a sensor that
fails where real ones do). Per sequence:

* **valid pixels**: the share of the frame's pixels with a depth reading;
* **depth noise**: the median absolute difference between a pixel's depth and the mean of its 8
  neighbours (all valid, and within 5 cm of it: no edge), by depth range, in millimetres; on a
  plane this is about the sensor's noise, smoothed by its own filtering on real sensors;
* **hole boundary**: the share of the valid pixels next to a pixel without a reading (ragged
  holes and dropouts at edges make it large);
* **isolated returns**: the share of the valid pixels farther than 5 cm from all 8 neighbours
  (flying pixels at silhouettes, speckle);
* **surface per frame**: the fronto-parallel area the valid pixels cover, m^2 (z^2 / (fx fy) each);
* **unknown share** (sequences): fused by the pipeline at 4.7 cm without completion, the share of
  the voxels in the bounding box of the observed ones that no frame observed.

    .venv/bin/python benchmarks/scan_realism.py [--scenes 4]

Writes benchmarks/results/scan_realism.json and prints a Markdown table.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
SHARED = ROOT.parent / "shared" / "data"
OUT = ROOT / "benchmarks" / "results" / "scan_realism.json"
#: Depth ranges of the noise statistic, metres.
RANGES = ((0.5, 1.0), (1.0, 2.0), (2.0, 3.0), (3.0, 4.5))
#: Neighbours within this of a pixel's depth count for the noise statistic, metres.
SMOOTH_M = 0.05


def frame_stats(depth: np.ndarray, fx: float, fy: float) -> dict:
    """The per-frame statistics of one (H, W) depth image in metres (0 = no reading)."""
    z = depth.astype(np.float64)
    valid = z > 0
    padded = np.pad(z, 1)
    h, w = z.shape
    neighbours = [padded[1 + dy:1 + dy + h, 1 + dx:1 + dx + w] for dy in (-1, 0, 1) for dx in (-1, 0, 1)
                  if (dy, dx) != (0, 0)]
    stack = np.stack(neighbours)
    smooth = valid & np.all((stack > 0) & (np.abs(stack - z) < SMOOTH_M), axis=0)
    residual = np.abs(z - stack.mean(axis=0))
    noise = {}
    for lo, hi in RANGES:
        m = smooth & (z >= lo) & (z < hi)
        noise[f"{lo:g}-{hi:g}"] = float(np.median(residual[m]) * 1000) if m.sum() >= 100 else None
    four = [padded[1 + dy:1 + dy + h, 1 + dx:1 + dx + w] for dy, dx in ((-1, 0), (1, 0), (0, -1), (0, 1))]
    boundary = valid & np.any(np.stack(four) == 0, axis=0)
    isolated = valid & np.all(np.abs(stack - z) >= SMOOTH_M, axis=0)
    return {"valid": float(valid.mean()), "noise_mm": noise,
            "hole_boundary": float(boundary.sum() / max(valid.sum(), 1)),
            "isolated": float(isolated.sum() / max(valid.sum(), 1)),
            "surface_m2": float(np.sum(z[valid] ** 2) / (fx * fy))}


def summarise(frames: list[dict]) -> dict:
    """Medians over frames."""
    def med(values):
        values = [v for v in values if v is not None]
        return float(np.median(values)) if values else None

    return {"frames": len(frames), "valid": med([f["valid"] for f in frames]),
            "noise_mm": {r: med([f["noise_mm"][r] for f in frames]) for r in frames[0]["noise_mm"]},
            "hole_boundary": med([f["hole_boundary"] for f in frames]),
            "isolated": med([f["isolated"] for f in frames]),
            "surface_m2": med([f["surface_m2"] for f in frames])}


def unknown_share(known: np.ndarray) -> float:
    """The unobserved share of the box of a fused grid's observed voxels."""
    idx = np.argwhere(known)
    lo, hi = idx.min(axis=0), idx.max(axis=0) + 1
    return float(1 - known[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]].mean())


def fused_unknown_share(frames) -> float:
    """Fused at 4.7 cm without completion: :func:`unknown_share` of the finest grid."""
    from complete.pipeline import Pipeline, PipelineConfig

    return unknown_share(Pipeline(PipelineConfig(completion=None, progress=False)).run(frames).grids.finest.known)


def real_sequences() -> dict:
    from reconstruct.readers import load_frames

    out = {}
    holo = SHARED / "hololens2_000"
    if holo.is_dir():
        frames = load_frames(holo)
        stats = [frame_stats(f.depth, f.intrinsics.fx, f.intrinsics.fy) for f in frames]
        out["HoloLens 2 room"] = dict(summarise(stats), unknown_share=fused_unknown_share(frames), sensor="HoloLens 2")
    tum = SHARED / "tum_fr1xyz_pairs"
    if tum.is_dir():
        from PIL import Image

        stats = []
        for case in sorted(tum.glob("case_*")):
            for name in ("dep_prev.png", "dep_curr.png"):
                depth = np.asarray(Image.open(case / name), np.float64) / 5000.0
                stats.append(frame_stats(depth, 525.0, 525.0))
        out["TUM fr1/xyz frames"] = dict(summarise(stats), unknown_share=None, sensor="Kinect v1")
    return out


def virtual_sequences(scenes: int) -> dict:
    from dataclasses import replace

    from complete.synth.datagen import scene_seed
    from complete.synth.pairs import data_config, make_pair
    from complete.synth.scan import SCANS

    out = {}
    for name, scan in SCANS.items():
        stats, unknown = [], []
        for index in range(scenes):
            pair = make_pair(scene_seed(1, "val", index), replace(data_config("default"), scan=scan))
            k = pair.scan.intrinsics
            stats += [frame_stats(f.depth, k.fx, k.fy) for f in (pair.scan[i] for i in range(len(pair.scan)))]
            unknown.append(unknown_share(pair.grids.finest.known))
        out[f"virtual, {name}"] = dict(summarise(stats), unknown_share=float(np.median(unknown)), scenes=scenes,
                                       frames_per_scene=len(stats) / scenes)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenes", type=int, default=4, help="virtual scenes per scan (val seeds)")
    p.add_argument("--out", type=Path, default=OUT)
    args = p.parse_args(argv)
    from complete.network.numerics import cpu_description

    rows = {**real_sequences(), **virtual_sequences(args.scenes)}
    doc = {"machine": cpu_description(), "ranges_m": [list(r) for r in RANGES], "smooth_m": SMOOTH_M,
           "sequences": rows}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=2) + "\n")
    head = ["sequence", "frames", "valid pixels"] + [f"noise {r} m (mm)" for r in rows[next(iter(rows))]["noise_mm"]]
    head += ["hole boundary", "isolated returns", "surface per frame (m^2)", "unknown share"]
    print("| " + " | ".join(head) + " |\n|" + "---|" * len(head))
    for name, r in rows.items():
        cells = [name, str(r["frames"]), f"{r['valid']:.0%}"] + [
            "-" if v is None else f"{v:.1f}" for v in r["noise_mm"].values()]
        cells += [f"{r['hole_boundary']:.1%}", f"{r['isolated']:.2%}", f"{r['surface_m2']:.1f}",
                  "-" if r["unknown_share"] is None else f"{r['unknown_share']:.0%}"]
        print("| " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
