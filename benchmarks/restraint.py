"""Where a completion may add surface: the precision and recall of the completed surface as the
confidence threshold rises (:mod:`complete.restraint`), on the HoloLens room and on a validation split.

The network completes each scan once; each threshold of ``RestraintConfig.min_confidence`` (with
the default rules: nothing below the floor, nothing just behind observed surfaces) then meshes it
as ``sc-reconstruct`` would. Per threshold:

* **precision**: the completed surface's own accuracy, the share within 5 cm of the reference of
  its points that the reference can confirm or refute
  (:func:`complete.evaluation.completed.completed_surface_scores`);
* **recall**: of the reference's surface that the uncompleted input's mesh misses (points farther
  than 5 cm from it), the share within 5 cm of the completed surface;
* the completed area, the share of it that the reference saw through, and the F-score of the whole
  mesh at 5 cm with its gain over the fused mesh's.

The references: on ``../shared/data/hololens2_000``, as in ``benchmarks/real_scan.py``, the input is
every other frame of the first half and the reference the fusion of all 187 frames (its mesh and
grid); on the split (``--split-dir``, the validation split: thresholds are chosen there and on the
HoloLens room, never on a test split), each scene's complete mesh and its target (the voxels the
complete scan knows). Also the mesh without any completed surface (``observed only``): the part of
the gain that comes from meshing the completion's grid rather than from the completion. And a
reliability table: the unthresholded completed surface's own accuracy by its confidence, which
shows whether the confidence is a calibrated probability of being right.

    .venv/bin/python benchmarks/restraint.py --split-dir data/scan/val [--scenes 10] [--weights DIR]

Writes benchmarks/results/restraint.json and restraint.png, and prints a Markdown table.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
OUT = ROOT / "benchmarks" / "results" / "restraint.json"
THRESHOLDS = (0.0, 0.2, 0.4, 0.6, 0.7, 0.72, 0.74, 0.76, 0.78, 0.8)
THRESHOLD_M = 0.05
DENSITY = 1000.0


class Pool:
    """Counts of one threshold, summed over scenes."""

    def __init__(self):
        self.c = {k: 0.0 for k in ("points", "known", "near", "seen_free", "below", "outside", "missed", "found",
                                   "area", "precise", "pred_points", "recalled", "ref_points", "base_precise",
                                   "base_pred_points", "base_recalled")}

    def add(self, **kw):
        for k, v in kw.items():
            self.c[k] += float(v)

    def means(self) -> dict:
        c = self.c

        def div(a, b):
            return a / b if b else float("nan")

        def fscore(p, r):
            return 2 * p * r / (p + r) if p + r else 0.0

        f = fscore(div(c["precise"], c["pred_points"]), div(c["recalled"], c["ref_points"]))
        base = fscore(div(c["base_precise"], c["base_pred_points"]), div(c["base_recalled"], c["ref_points"]))
        return {"precision": div(c["near"], c["known"]), "recall": div(c["found"], c["missed"]),
                "completed_m2": c["area"], "confirmable": div(c["known"], c["points"]),
                "seen_free": div(c["seen_free"], c["points"]), "below_floor": div(c["below"], c["points"]),
                "outside_room": div(c["outside"], c["points"]), "fscore": f, "fscore_gain": f - base}


#: Bins of the confidence (:func:`complete.restraint.surface_confidence`) in the reliability table.
RELIABILITY_BINS = (0.0, 0.2, 0.4, 0.6, 0.7, 0.8, 0.9, 1.0)


class Reliability:
    """The completed surface's own accuracy by its confidence, summed over scenes: of the
    unthresholded mesh's completed samples (the default rules, no confidence threshold), binned by
    the confidence at their nearest finest voxel, those the reference can judge and those within
    5 cm of it. A calibrated confidence has each bin's accuracy within the bin."""

    def __init__(self):
        self.known = np.zeros(len(RELIABILITY_BINS) - 1)
        self.near = np.zeros(len(RELIABILITY_BINS) - 1)

    def add(self, samples: np.ndarray, where: dict, completion) -> None:
        """``samples`` (N, 3) of ``completion``'s completed surface, ``where`` their readings
        against the reference (:func:`complete.evaluation.completed.completed_surface_points`)."""
        if completion.confidence is None or not len(samples):
            return
        grid = completion.grid
        ijk = np.clip(np.rint(grid.world_to_voxel(samples)).astype(np.int64), 0, np.array(grid.shape) - 1)
        known = where["known"]
        confidence = completion.confidence[tuple(ijk[known].T)]
        b = np.clip(np.searchsorted(RELIABILITY_BINS, confidence, side="right") - 1, 0, len(self.known) - 1)
        self.known += np.bincount(b, minlength=len(self.known))
        self.near += np.bincount(b, weights=where["near"][known].astype(float), minlength=len(self.known))

    def rows(self) -> list[dict]:
        return [{"from": lo, "to": hi, "points": int(n), "accuracy": (float(a / n) if n else float("nan"))}
                for lo, hi, n, a in zip(RELIABILITY_BINS[:-1], RELIABILITY_BINS[1:], self.known, self.near)]


def score(pool: Pool, mesh, ref_vertices, ref_faces, ref_grid, aligned_from_world, ref_points, missed, base_sums,
          bounds):
    """Add one mesh's counts to ``pool``: the whole mesh against the reference, and its completed
    surface; returns the completed surface's samples and their readings against the reference
    (:func:`complete.evaluation.completed.completed_surface_points`), or None without any."""
    from complete.evaluation.completed import completed_faces, completed_surface_points
    from complete.evaluation.metrics import mesh_area
    from complete.evaluation.scoring import surface_samples
    from reconstruct.distance import surface_distance

    points = surface_samples(mesh.vertices, mesh.faces, bounds, DENSITY, seed=0) if len(mesh.faces) else np.zeros((0, 3))
    to_ref = surface_distance(ref_vertices, ref_faces, points) if len(points) else np.zeros(0)
    to_mesh = surface_distance(mesh.vertices, mesh.faces, ref_points) if len(points) else np.full(len(ref_points), np.inf)
    pool.add(precise=(to_ref < THRESHOLD_M).sum(), pred_points=len(points), recalled=(to_mesh < THRESHOLD_M).sum(),
             ref_points=len(ref_points), base_precise=base_sums[0], base_pred_points=base_sums[1],
             base_recalled=base_sums[2])
    faces = completed_faces(mesh)
    pool.add(missed=missed.sum())
    if not len(faces):
        return None
    samples = surface_samples(mesh.vertices, faces, bounds, DENSITY, seed=3)
    if not len(samples):
        return None
    where = completed_surface_points(samples, ref_vertices, ref_faces, ref_grid, aligned_from_world, THRESHOLD_M)
    found = surface_distance(mesh.vertices, faces, ref_points[missed]) < THRESHOLD_M if missed.any() else np.zeros(0)
    pool.add(points=len(samples), known=where["known"].sum(), near=(where["near"] & where["known"]).sum(),
             seen_free=where["seen_free"].sum(), below=where["below_floor"].sum(), outside=where["outside_room"].sum(),
             found=found.sum(), area=mesh_area(mesh.vertices, faces))
    return samples, where


def base_counts(input_mesh, ref_vertices, ref_faces, ref_points, bounds):
    """The fused mesh's (precise points, points, recalled reference points) and the reference points it misses."""
    from complete.evaluation.scoring import surface_samples
    from reconstruct.distance import surface_distance

    points = surface_samples(input_mesh.vertices, input_mesh.faces, bounds, DENSITY, seed=0)
    precise = (surface_distance(ref_vertices, ref_faces, points) < THRESHOLD_M).sum()
    missed = surface_distance(input_mesh.vertices, input_mesh.faces, ref_points) >= THRESHOLD_M
    return (precise, len(points), (~missed).sum()), missed


def sweep(pools: dict, reliability: Reliability, completion, input_mesh, ref_vertices, ref_faces, ref_grid,
          aligned_from_world, bounds):
    """Every threshold (and 'observed only') of one completed scan into ``pools``, and its
    unthresholded completed surface into ``reliability``."""
    from complete.evaluation.scoring import surface_samples
    from complete.config import CompletionConfig
    from complete.meshing import extract_completion_mesh
    from complete.restraint import RestraintConfig, restrain

    ref_points = surface_samples(ref_vertices, ref_faces, bounds, DENSITY, seed=1)
    base, missed = base_counts(input_mesh, ref_vertices, ref_faces, ref_points, bounds)
    plain = replace(completion, allowed=None, confidence=None, unsure=None)
    for name in list(THRESHOLDS) + ["observed only"]:
        cfg = RestraintConfig(min_confidence=name if name != "observed only" else 0.0)
        result = restrain(plain, cfg)
        if name == "observed only":
            result = replace(result, allowed=np.zeros_like(result.allowed), unsure=None)
        mesh = extract_completion_mesh(result, CompletionConfig(restraint=cfg))
        completed = score(pools.setdefault(str(name), Pool()), mesh, ref_vertices, ref_faces, ref_grid,
                          aligned_from_world, ref_points, missed, base, bounds)
        if name == 0.0 and completed is not None:
            reliability.add(*completed, result)


def hololens(weights) -> tuple[dict, list[dict]]:
    import real_scan as rs
    from reconstruct.readers import load_frames

    frames = load_frames(rs.DATA)
    half = [frames[i] for i in range(0, len(frames) // 2, 2)]
    gt = rs.fuse(frames, 0.047)
    inp = rs.fuse(half, 0.047)
    ours = rs.fuse(half, 0.047, weights=str(weights), complete=True, surface="signed")
    lo, hi = gt.mesh.bounds
    bounds = np.stack([lo - 0.05, hi + 0.05])
    pools: dict = {}
    reliability = Reliability()
    sweep(pools, reliability, ours.completion, inp.mesh, gt.mesh.vertices, gt.mesh.faces, gt.grids.finest,
          gt.grids.aligned_from_world, bounds)
    return {k: p.means() for k, p in pools.items()}, reliability.rows()


def split(split_dir: Path, scenes: int, weights) -> tuple[dict, list[dict]]:
    from complete.data.format import key
    from complete.data.splits import grid_bounds, read_split
    from complete.evaluation.methods import shard_completion
    from complete.evaluation.scoring import complete_mesh, scene_config
    from complete.network.hierarchy import ScanComplete
    from reconstruct.types import VoxelGrid
    from viz.mesh import MeshConfig, extract_mesh

    data = read_split(split_dir, 0)
    config = scene_config(data.manifest)
    model = ScanComplete.load(weights)
    pools: dict = {}
    reliability = Reliability()
    for shard in data.shards[:scenes]:
        arrays = data.load(shard)
        completion = shard_completion(model, arrays)
        grid = completion.grid
        ref_vertices, ref_faces = complete_mesh(shard["seed"], config, arrays, split_dir / shard["file"])
        target = arrays[key(0, "target_tdf")].astype(np.float32)
        known = (arrays[key(0, "target_known")].astype(bool) if key(0, "target_known") in arrays
                 else np.ones(target.shape, bool))
        ref_grid = VoxelGrid(target, known, grid.voxel_size, grid.origin)
        sweep(pools, reliability, completion, extract_mesh(grid, MeshConfig()), ref_vertices, ref_faces, ref_grid,
              np.eye(4), grid_bounds(arrays))
    return {k: p.means() for k, p in pools.items()}, reliability.rows()


#: How the default threshold is chosen from the sets (HoloLens room and validation split together).
RULE = ("the lowest threshold (the most completed surface) whose completed surface is at least 90% accurate on "
        "the validation split and at least 70% where the whole HoloLens scan can judge it, with at most 2% of it in "
        "space the reference saw through and at most 3% below the floor or outside the room on every set (else the "
        "most accurate on average)")
#: The least own accuracy of the completed surface that :data:`RULE` accepts, by set (the validation
#: split's scenes are judged everywhere by their complete mesh; the HoloLens room only where the
#: whole scan looked, and its 187 frames are not a complete scan of the room).
MIN_PRECISION = {"HoloLens room": 0.7}
MIN_PRECISION_SPLIT = 0.9


def sound_thresholds(sets: dict) -> list[float]:
    """The thresholds whose completed surface meets :data:`RULE`'s bars on every set."""
    def sound(name: str, r: dict) -> bool:
        return (r["precision"] >= MIN_PRECISION.get(name, MIN_PRECISION_SPLIT) and r["seen_free"] <= 0.02
                and r["below_floor"] + r["outside_room"] <= 0.03)

    return [t for t in THRESHOLDS if all(sound(name, rows[str(t)]) for name, rows in sets.items())]


def choose(sets: dict) -> float:
    """The threshold of :data:`RULE`."""
    good = sound_thresholds(sets)
    if good:
        return min(good)
    return max(THRESHOLDS, key=lambda t: np.nan_to_num(np.mean([rows[str(t)]["precision"] for rows in sets.values()]),
                                                       nan=-1.0))


def plot(doc: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 4.2), dpi=120)
    for name, rows in doc["sets"].items():
        pts = [(rows[str(t)]["recall"], rows[str(t)]["precision"], t) for t in THRESHOLDS
               if np.isfinite(rows[str(t)]["precision"])]
        ax.plot([p[0] for p in pts], [p[1] for p in pts], marker="o", label=name)
        for r, p, t in pts:
            ax.annotate(f"{t:g}", (r, p), textcoords="offset points", xytext=(4, 3), fontsize=7)
    for least in {MIN_PRECISION_SPLIT, *MIN_PRECISION.values()}:
        ax.axhline(least, color="grey", lw=0.8, ls="--")
    ax.set_xlabel("recall of the surface the fused mesh misses (5 cm)")
    ax.set_ylabel("own accuracy of the completed surface (5 cm)")
    ax.set_title("completed surface by confidence threshold")
    ax.set_xlim(left=0)
    ax.set_ylim(0, 1)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)


def repo_path(path) -> str:
    """``path`` as the results file records it: relative to the repository when it lies inside it
    (the results pages name no machine's own paths), else as given."""
    resolved = Path(path).resolve()
    return resolved.relative_to(ROOT).as_posix() if resolved.is_relative_to(ROOT) else str(path)


def validation_options(prog: str, description: str, out: Path, argv=None, split_required: bool = True,
                       made: str = "choices are made"):
    """The options of a benchmark that makes its choices on validation data (``--split-dir``,
    ``--scenes``, ``--weights``, ``--out``) parsed, with the weights they name and the split's
    manifest (None without ``--split-dir``); None, the reason on stderr, where no weights are named
    and none ship, or where the split is a test split (``made`` on validation data, the message
    says): before any work."""
    from complete.network.shipped import shipped_weights

    p = argparse.ArgumentParser(description=description)
    p.add_argument("--split-dir", type=Path, required=split_required,
                   help="a validation split (never a test split)" + ("" if split_required else "; without it, the "
                                                                      "demo alone"))
    p.add_argument("--scenes", type=int, default=10, help="its first N scenes (default %(default)s)")
    p.add_argument("--weights", type=Path, help="ScanComplete weights (default: the shipped ones)")
    p.add_argument("--out", type=Path, default=out)
    args = p.parse_args(argv)
    weights = args.weights or shipped_weights()
    if weights is None:
        print(f"{prog}: no --weights and none ship with the package", file=sys.stderr)
        return None
    manifest = None
    if args.split_dir is not None:
        manifest = json.loads((args.split_dir / "manifest.json").read_text())
        if manifest.get("split") == "test":
            print(f"{prog}: {args.split_dir} is a test split; {made} on validation data", file=sys.stderr)
            return None
    return args, weights, manifest


def main(argv=None) -> int:
    from complete.network.numerics import cpu_description

    options = validation_options("restraint", __doc__.split("\n\n")[0], OUT, argv, made="thresholds are chosen")
    if options is None:
        return 2
    args, weights, manifest = options
    t = time.perf_counter()
    sets, reliability = {}, {}
    if (ROOT.parent / "shared" / "data" / "hololens2_000").is_dir():
        sets["HoloLens room"], reliability["HoloLens room"] = hololens(weights)
    name = f"val split ({args.scenes} scenes)"
    sets[name], reliability[name] = split(args.split_dir, args.scenes, weights)
    digest = hashlib.sha256(b"".join((Path(weights) / f"level{lv}.safetensors").read_bytes() for lv in range(3)))
    doc = {"weights": repo_path(weights), "weights_sha256": digest.hexdigest(), "split": repo_path(args.split_dir),
           "split_seed": manifest.get("seed"),
           "scenes": args.scenes, "thresholds": list(THRESHOLDS), "threshold_m": THRESHOLD_M, "sets": sets,
           "reliability": reliability, "chosen": choose(sets), "sound": sound_thresholds(sets), "rule": RULE,
           "seconds": round(time.perf_counter() - t, 1),
           "machine": cpu_description()}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=2, default=float))
    plot(doc, args.out.with_suffix(".png"))
    print(f"chosen: min_confidence {doc['chosen']} ({RULE})")
    for name, rows in sets.items():
        print(f"\n{name}\n\n| min confidence | own accuracy | recall of missed | completed m^2 | seen through | "
              f"below floor | F@5cm | gain |\n|---|---|---|---|---|---|---|---|")
        for k, r in rows.items():
            print(f"| {k} | {r['precision']:.3f} | {r['recall']:.3f} | {r['completed_m2']:.1f} | {r['seen_free']:.3f} | "
                  f"{r['below_floor']:.3f} | {r['fscore']:.4f} | {100 * r['fscore_gain']:+.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
