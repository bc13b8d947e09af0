"""Where the completion loses the surface the scan missed: each stage from the levels' predictions
to the mesh that ``sc-reconstruct`` writes.

The surface the fused mesh misses (points of the reference farther than 5 cm from the fused mesh)
is followed through the completion with the shipped (or ``--weights``) weights:

* **level L**: the share of those points where level L's predicted TDF, at the voxel of that
  level nearest the point, is below 1 voxel (the level places a surface there); for the finest
  also below 0.5 voxels;
* **meshed**: the share within 5 cm of the completed mesh (the whole mesh, and its completed
  surface alone: the whole mesh also re-meshes what the input saw too faintly for the fused mesh),
  meshed as each stage leaves it:
  ``unrestrained`` (no restraint rule, no confidence threshold, no piece dropped), ``+ floor,
  behind, walls`` (the restraint rules), ``+ confidence P`` (the default threshold, without the
  hole filling and the dropping of small pieces), ``+ holes filled`` and ``default`` (small
  pieces dropped too: what ``sc-reconstruct`` writes), each with the completed surface's own
  accuracy (its points within 5 cm of the reference, of those the reference can judge).

Three sets:

* **the demo room** (``make demo``'s scan, exact geometry): the reference is its floor in view,
  the floor with nothing within 1 m above it (sampled every 2 cm);
* **a validation split** (``--split-dir``, handheld scans: never a test split): the reference is
  each scene's complete mesh where its complete scan sees it (the target knows the voxel and its
  TDF is below 1 voxel), over the whole grid and in the rooms the scan walked through (the rooms
  whose footprint holds a camera position of the scan, regenerated from the scene's seed);
* **the HoloLens room** (``../shared/data/hololens2_000``, as ``benchmarks/real_scan.py`` cuts it:
  every other frame of the first half against the fusion of all 187 frames, which judges only
  what the whole scan observed).

    .venv/bin/python benchmarks/recall.py --split-dir data/scan/val [--scenes 10] [--weights DIR]

Writes benchmarks/results/recall.json and prints Markdown tables.
"""
from __future__ import annotations

import dataclasses
import json
import sys
import time
import typing
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
OUT = ROOT / "benchmarks" / "results" / "recall.json"
THRESHOLD_M = 0.05
DENSITY = 1000.0
FLOOR_STEP_M = 0.02


def stages(default) -> list[tuple[str, object]]:
    """The meshing stages, each a :class:`complete.config.CompletionConfig`, from nothing held back
    to ``default`` (the shipped settings)."""
    free = replace(default.restraint, min_confidence=0.0, below_floor=False, behind_voxels=0, wall_height=0.0)
    rules = replace(default.restraint, min_confidence=0.0)
    bare = replace(default, min_completed_faces=0, max_hole_voxels=0.0)
    return [("unrestrained", replace(bare, restraint=free)),
            ("+ floor, behind, walls", replace(bare, restraint=rules)),
            (f"+ confidence {default.restraint.min_confidence:g}", bare),
            ("+ holes filled", replace(bare, max_hole_voxels=default.max_hole_voxels)),
            ("default", default)]


class Tally:
    """Counts of one set, summed over its scenes."""

    def __init__(self):
        self.counts: dict[str, float] = {}

    def add(self, name: str, value: float) -> None:
        self.counts[name] = self.counts.get(name, 0.0) + float(value)

    def share(self, part: str, whole: str) -> float:
        return self.counts.get(part, 0.0) / self.counts[whole] if self.counts.get(whole) else float("nan")


def follow(tally: Tally, prefix: str, missed: np.ndarray, completion, meshes: dict, ref_distance, ref_known) -> None:
    """Add to ``tally`` where the ``missed`` points ((N, 3) world, metres) stand at each stage."""
    from complete.evaluation.scoring import surface_samples
    from complete.evaluation.completed import completed_faces
    from reconstruct.distance import surface_distance

    tally.add(f"{prefix}missed", len(missed))
    if not len(missed):
        return
    for lv, level in enumerate(completion.levels):
        grid = level.grid
        ijk = np.rint(grid.world_to_voxel(missed)).astype(np.int64)
        inside = np.all((ijk >= 0) & (ijk < np.array(grid.shape)), axis=1)
        tdf = np.full(len(missed), 3.0, np.float32)
        tdf[inside] = level.tdf[tuple(ijk[inside].T)]
        tally.add(f"{prefix}level{lv} < 1", (tdf < 1.0).sum())
        if lv == 0:
            tally.add(f"{prefix}level0 < 0.5", (tdf < 0.5).sum())
    for name, mesh in meshes.items():
        if len(mesh.faces):
            tally.add(f"{prefix}{name} found", (surface_distance(mesh.vertices, mesh.faces, missed) < THRESHOLD_M).sum())
        faces = completed_faces(mesh)
        if len(faces):
            tally.add(f"{prefix}{name} completed found",
                      (surface_distance(mesh.vertices, faces, missed) < THRESHOLD_M).sum())
        if prefix or not len(faces):
            continue  # the completed surface's own accuracy is the whole scene's, counted once
        lo, hi = mesh.bounds
        samples = surface_samples(mesh.vertices, faces, np.stack([lo - 1, hi + 1]), DENSITY, seed=3)
        known = ref_known(samples)
        tally.add(f"{name} points", known.sum())
        tally.add(f"{name} near", (ref_distance(samples[known]) < THRESHOLD_M).sum())
        area = np.linalg.norm(np.cross(*(mesh.vertices[faces[:, i]] - mesh.vertices[faces[:, 0]] for i in (1, 2))),
                              axis=1).sum() / 2
        tally.add(f"{name} m2", area)


def staged_meshes(completion, default, mesh_config) -> dict:
    """The mesh of each of :func:`stages`, from one completion."""
    from complete.meshing import mesh_completion

    plain = replace(completion, allowed=None, confidence=None, unsure=None)
    return {name: mesh_completion(plain, config, mesh_config)[1] for name, config in stages(default)}


@dataclasses.dataclass(frozen=True, eq=False)
class Case:
    """One completed scan and the reference surface its fused mesh misses."""

    completion: object  #: the completion, unrestrained (complete.types.CompletionResult, with its levels)
    missed: np.ndarray  #: (N, 3) world points of the reference farther than 5 cm from the fused mesh
    ref_distance: object  #: (M, 3) world points -> their distance to the reference, metres
    ref_known: object  #: (M, 3) world points -> (M,) bool: whether the reference can judge them
    reference: int  #: the reference's points (before the fused mesh's are taken out)
    walked: np.ndarray | None = None  #: (N,) bool: the missed points in rooms the scan walked through


def demo_case(weights) -> Case:
    """The demo room's floor in view (:func:`reconstruct.synthetic.floor_in_view`: nothing within
    1 m above it), completed."""
    from complete.config import CompletionConfig
    from complete.pipeline import Pipeline, PipelineConfig
    from reconstruct.distance import surface_distance
    from reconstruct.synthetic import demo_frames, demo_room, floor_in_view

    frames = demo_frames()
    fused = Pipeline(PipelineConfig(completion=None, grids=False)).run(frames)
    run = Pipeline(PipelineConfig(completion=CompletionConfig(weights=weights))).run(frames)
    room = demo_room()
    vertices, triangles, _, _ = room.arrays()
    in_view = floor_in_view(room, step=FLOOR_STEP_M)
    missed = in_view[surface_distance(fused.mesh.vertices, fused.mesh.faces, in_view) >= THRESHOLD_M]
    plain = replace(run.completion, allowed=None, confidence=None, unsure=None)
    return Case(plain, missed, lambda p: surface_distance(vertices, triangles, p), lambda p: np.ones(len(p), bool),
                len(in_view))


def hololens_case(weights) -> Case:
    """The HoloLens room as ``benchmarks/real_scan.py`` cuts it: every other frame of the first half
    completed, against the fusion of all 187 frames (which can judge only what it observed)."""
    import real_scan as rs
    from complete.evaluation.scoring import surface_samples
    from reconstruct.distance import surface_distance
    from reconstruct.readers import load_frames

    frames = load_frames(rs.DATA)
    half = [frames[i] for i in range(0, len(frames) // 2, 2)]
    whole, fused = rs.fuse(frames, 0.047), rs.fuse(half, 0.047)
    run = rs.fuse(half, 0.047, weights=weights, complete=True)
    ref, grid = whole.mesh, whole.grids.finest
    lo, hi = ref.bounds
    points = surface_samples(ref.vertices, ref.faces, np.stack([lo - 0.05, hi + 0.05]), DENSITY, seed=1)
    missed = points[surface_distance(fused.mesh.vertices, fused.mesh.faces, points) >= THRESHOLD_M]

    def ref_known(p):
        ijk = np.rint(grid.world_to_voxel(p)).astype(np.int64)
        inside = np.all((ijk >= 0) & (ijk < np.array(grid.shape)), axis=1)
        known = np.zeros(len(p), bool)
        known[inside] = grid.known[tuple(ijk[inside].T)]
        return known

    plain = replace(run.completion, allowed=None, confidence=None, unsure=None)
    return Case(plain, missed, lambda p: surface_distance(ref.vertices, ref.faces, p), ref_known, len(points))


def one_case(case: Case) -> dict:
    """One case through the stages (the demo's and the HoloLens room's tables)."""
    from complete.config import CompletionConfig
    from viz.mesh import MeshConfig

    tally = Tally()
    tally.add("reference", case.reference)
    meshes = staged_meshes(case.completion, CompletionConfig(), MeshConfig())
    follow(tally, "", case.missed, case.completion, meshes, case.ref_distance, case.ref_known)
    return rows(tally, [""], meshes) | {"missed_share": tally.share("missed", "reference")}


def demo(weights) -> dict:
    """The demo room's floor in view, through the stages."""
    case = demo_case(weights)
    return one_case(case) | {"floor_in_view_m2": case.reference * FLOOR_STEP_M ** 2}


def from_fields(cls, values: dict):
    """A (nested, frozen) dataclass from the dict of a manifest: tuples for lists, defaults for
    fields the dict lacks."""
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name not in values:
            continue
        value, kind = values[f.name], hints[f.name]
        if dataclasses.is_dataclass(kind) and isinstance(value, dict):
            value = from_fields(kind, value)
        elif isinstance(value, list):
            value = tuple(value)
        kwargs[f.name] = value
    return cls(**kwargs)


def walked_rooms(data_config, scene) -> list:
    """The rooms of ``scene`` whose footprint holds a camera position of its scan."""
    from complete.synth.scan import scan_scene

    positions = scan_scene(scene, data_config.scan, threads=0).poses[:, :3, 3]
    return [room for room in scene.rooms
            if np.any((positions[:, 0] >= room.lo[0]) & (positions[:, 0] <= room.hi[0])
                      & (positions[:, 2] >= room.lo[1]) & (positions[:, 2] <= room.hi[1]))]


def split_cases(split_dir: Path, scenes, weights):
    """Each of the ``scenes`` (indices) of a validation split, completed: the complete scan's surface
    (the complete mesh where the target knows the voxel and its TDF is below 1 voxel) that the
    fused mesh misses, over the grid and in the rooms the scan walked through."""
    from complete.data.format import key
    from complete.data.splits import grid_bounds, read_split
    from complete.evaluation.methods import shard_completion
    from complete.evaluation.scoring import surface_samples
    from complete.network.hierarchy import ScanComplete
    from complete.synth.pairs import DataConfig
    from complete.synth.scene import generate_scene
    from reconstruct.distance import surface_distance
    from viz.mesh import MeshConfig, extract_mesh

    data = read_split(split_dir, 0)
    data_config = from_fields(DataConfig, data.manifest["config"])
    model = ScanComplete.load(weights)
    for index in scenes:
        shard = data.shards[index]
        arrays = data.load(shard)
        completion = shard_completion(model, arrays)
        grid = completion.grid
        scene = generate_scene(int(shard["seed"]), data_config.scene)
        target = arrays[key(0, "target_tdf")].astype(np.float32)
        target_known = arrays[key(0, "target_known")].astype(bool)

        def voxel_of(points, grid=grid):
            ijk = np.rint(grid.world_to_voxel(points)).astype(np.int64)
            return ijk, np.all((ijk >= 0) & (ijk < np.array(grid.shape)), axis=1)

        def ref_known(points, target_known=target_known):
            ijk, inside = voxel_of(points)
            known = np.zeros(len(points), bool)
            known[inside] = target_known[tuple(ijk[inside].T)]
            return known

        points = surface_samples(scene.vertices, scene.triangles, grid_bounds(arrays), DENSITY, seed=1)
        ijk, inside = voxel_of(points)
        seen = np.zeros(len(points), bool)
        seen[inside] = target_known[tuple(ijk[inside].T)] & (target[tuple(ijk[inside].T)] < 1.0)
        points = points[seen]  # the complete scan's surface
        fused = extract_mesh(grid, MeshConfig())
        missed = points[surface_distance(fused.vertices, fused.faces, points) >= THRESHOLD_M] if len(fused.faces) \
            else points
        walked = np.zeros(len(missed), bool)
        for room in walked_rooms(data_config, scene):
            walked |= ((missed[:, 0] >= room.lo[0]) & (missed[:, 0] <= room.hi[0])
                       & (missed[:, 2] >= room.lo[1]) & (missed[:, 2] <= room.hi[1]))
        yield Case(completion, missed, lambda p, v=scene.vertices, f=scene.triangles: surface_distance(v, f, p),
                   ref_known, len(points), walked)


def split(split_dir: Path, scenes: int, weights) -> dict:
    """The first ``scenes`` scenes of a validation split, through the stages."""
    from complete.config import CompletionConfig
    from viz.mesh import MeshConfig

    tally = Tally()
    for case in split_cases(split_dir, range(scenes), weights):
        meshes = staged_meshes(case.completion, CompletionConfig(), MeshConfig())
        tally.add("reference", case.reference)
        follow(tally, "", case.missed, case.completion, meshes, case.ref_distance, case.ref_known)
        follow(tally, "walked ", case.missed[case.walked], case.completion, meshes, None, None)
    out = rows(tally, ["", "walked "], meshes)
    out.update(missed_share=tally.share("missed", "reference"),
               walked_share=tally.share("walked missed", "missed"))
    return out


def rows(tally: Tally, prefixes: list[str], meshes: dict) -> dict:
    """The stages' shares of the missed points (per prefix) and the meshed stages' own accuracy."""
    out = {"missed_points": tally.counts.get("missed", 0.0), "stages": {}}
    names = ["level2 < 1", "level1 < 1", "level0 < 1", "level0 < 0.5"] + [f"{m} found" for m in meshes]
    for name in names:
        row = {(p.strip() or "all"): tally.share(f"{p}{name}", f"{p}missed") for p in prefixes}
        mesh = name[: -len(" found")] if name.endswith(" found") else None
        if mesh is not None:
            row.update({f"{p.strip() or 'all'} completed": tally.share(f"{p}{mesh} completed found", f"{p}missed")
                        for p in prefixes})
            row["own_accuracy"] = tally.share(f"{mesh} near", f"{mesh} points")
            row["completed_m2"] = tally.counts.get(f"{mesh} m2", 0.0)
        out["stages"][name.replace(" found", "")] = row
    return out


def main(argv=None) -> int:
    import real_scan as rs
    from complete.network.numerics import cpu_description
    from restraint import repo_path, validation_options

    options = validation_options("recall", __doc__.split("\n\n")[0], OUT, argv, split_required=False)
    if options is None:
        return 2
    args, weights, _ = options
    t = time.perf_counter()
    sets = {"demo room: floor in view": demo(str(weights))}
    if rs.DATA.is_dir():
        sets["HoloLens room"] = one_case(hololens_case(str(weights)))
    if args.split_dir is not None:
        sets[f"val split ({args.scenes} scenes)"] = split(args.split_dir, args.scenes, weights)
    doc = {"weights": repo_path(weights), "split": repo_path(args.split_dir) if args.split_dir is not None else None,
           "scenes": args.scenes, "threshold_m": THRESHOLD_M, "sets": sets,
           "seconds": round(time.perf_counter() - t, 1), "machine": cpu_description()}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=2, default=float))
    for name, s in sets.items():
        columns = [c for c in ("all", "all completed", "walked", "walked completed")
                   if c in list(s["stages"].values())[-1]]
        print(f"\n{name}: {s['missed_points']:.0f} points missed by the fused mesh ({100 * s['missed_share']:.1f}% "
              f"of the reference)\n")
        print("| stage | " + " | ".join(f"recall ({c})" for c in columns) + " | own accuracy | completed m^2 |")
        print("|---" * (len(columns) + 3) + "|")
        for stage, row in s["stages"].items():
            acc = f"{100 * row['own_accuracy']:.1f}%" if "own_accuracy" in row else ""
            area = f"{row['completed_m2']:.1f}" if "completed_m2" in row else ""
            print(f"| {stage} | " + " | ".join(f"{100 * row[c]:.1f}%" if c in row else "" for c in columns)
                  + f" | {acc} | {area} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
