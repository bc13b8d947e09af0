"""Scoring a prediction folder against its split (``sc-eval``).

Metrics, pooled over all scenes by summing, then dividing, and per scene:

* TDF L1 in voxels on the level-0 grid, both TDFs truncated at 3 voxels, over the regions entire,
  predicted surface, target surface and unknown (:mod:`complete.evaluation.metrics`), for the
  prediction and for the uncompleted input (:func:`~complete.evaluation.metrics.input_tdf`) as a
  reference; against the complete scan's target, on the voxels it knows;
* semantic per-class accuracy and IoU with class averages on the vis and int voxel sets
  (:func:`semantics.metrics.semantic_masks`);
* when the folder has meshes: accuracy, completeness, Chamfer distance, precision, recall and
  F-score at 5 cm against the **complete mesh**, the procedural scene's exact geometry regenerated
  from the shard's seed (:func:`complete_mesh`): points are sampled on both meshes, those inside
  the level-0 grid's bounds kept, and each one's exact distance to the other mesh is measured;
  the same for the uncompleted input's fused surface, and the F-score's gain over it;
* of the mesh's **completed surface** (its faces that the input did not observe;
  :func:`complete.evaluation.completed.completed_surface_scores`): its area, its own accuracy (the
  share within 5 cm of the complete mesh, of the points the split's target knows), the share in
  space the target knows as free (the complete scan sees through it), below the floor and outside
  the box of what the target knows, and its small holes per m^2
  (:func:`complete.evaluation.completed.hole_scores`: a lattice that follows the voxel groups).
"""
from __future__ import annotations

import math
from functools import partial
from pathlib import Path

import numpy as np

from complete.data.format import TRUNCATION, key
from complete.data.splits import grid_bounds, level_grid, read_split
from complete.evaluation.metrics import (L1Pool, MeshSums, distance_sums, input_tdf, inside_box, l1_means, mesh_area,
                                         sample_surface)
from complete.evaluation.predictions import (PREDICTION_JSON, git_commit, progress_bar, read_prediction_record,
                                             read_scene_prediction)
from reconstruct.distance import surface_distance
from reconstruct.runtime.errors import InputError
from reconstruct.types import VoxelGrid
from semantics.labels import NUM_CLASSES, SURFACE_VOXELS
from semantics.metrics import SEMANTIC_SETS, semantic_confusions, summary

#: F-score threshold of the mesh metrics, metres.
MESH_THRESHOLD = 0.05


#: Points sampled per square metre of each mesh (about 3 cm apart). Their distances to the other
#: mesh are exact (point to triangle), so the density sets only the metrics' sampling noise.
MESH_DENSITY = 1000.0


#: At most this many points per mesh (a noisy output can have a huge area).
MESH_MAX_SAMPLES = 2_000_000


#: A point on the complete mesh has a voxel centre within half a voxel diagonal (sqrt(3) / 2), so
#: the shard's target TDF there is at most this (plus float16 rounding) if the scene is the same.
SCENE_MATCH_VOXELS = math.sqrt(3) / 2 + 0.01


#: Share of sampled complete-mesh points that must meet :data:`SCENE_MATCH_VOXELS`.
SCENE_MATCH_SHARE = 0.99


def scene_config(manifest: dict):
    """The :class:`complete.synth.scene.SceneConfig` that a dataset's scenes were drawn with."""
    from complete.synth.scene import SceneConfig

    try:
        fields = manifest["config"]["scene"]
        return SceneConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in fields.items()})
    except (KeyError, TypeError) as err:
        raise InputError(f"manifest.json: no usable scene config ({err}); expected a manifest written by "
                         f"sc-datagen") from None


def complete_mesh(seed: int, config, arrays: dict, path) -> tuple[np.ndarray, np.ndarray]:
    """The complete mesh of a shard: the procedural scene of ``seed`` (the manifest's per-shard
    ``seed``, which :func:`complete.synth.pairs.make_pair` generated the scene from) drawn with
    ``config``, as (V, 3) float32 metres and (T, 3) faces in the scene's frame (the shard's).

    Checked against the shard: the target TDF (the distance to this very mesh) must be within
    :data:`SCENE_MATCH_VOXELS` at the voxel nearest each of 10,000 points sampled on the mesh, for
    at least :data:`SCENE_MATCH_SHARE` of them; a scene generator that changed since the data
    was made fails here, naming the shard."""
    from complete.synth.scene import generate_scene

    scene = generate_scene(int(seed), config)
    points = sample_surface(scene.vertices, scene.triangles, 10_000, seed=2)
    vs = float(arrays[key(0, "voxel_size")])
    target = arrays.get(key(0, "paper_tdf"), arrays[key(0, "target_tdf")])  # the distance to this very mesh
    ijk = np.rint((points - np.asarray(arrays[key(0, "origin")])) / vs).astype(np.int64)
    inside = np.all((ijk >= 0) & (ijk < np.array(target.shape)), axis=1)
    values = target[tuple(ijk[inside].T)].astype(np.float32)
    share = float((values <= SCENE_MATCH_VOXELS).mean()) if len(values) else 0.0
    if share < SCENE_MATCH_SHARE:
        raise InputError(f"{path}: the scene regenerated from seed {seed} does not match the shard's target "
                         f"({share:.1%} of its surface points lie on target surface, expected at least "
                         f"{SCENE_MATCH_SHARE:.0%}); the data was made by another version of the scene generator")
    return scene.vertices, scene.triangles


def surface_samples(vertices, faces, bounds, density: float = MESH_DENSITY, seed: int = 0) -> np.ndarray:
    """Points drawn uniformly by area on a mesh, ``density`` per square metre (at most
    :data:`MESH_MAX_SAMPLES`), those inside ``bounds`` ((2, 3) corners) kept."""
    n = int(min(MESH_MAX_SAMPLES, math.ceil(density * mesh_area(vertices, faces))))
    points = sample_surface(vertices, faces, n, seed) if n else np.zeros((0, 3))
    return points[inside_box(points, bounds)]


def _semantics(confusions: dict) -> dict:
    out = {}
    for name in SEMANTIC_SETS:
        s = summary(confusions[name])
        out[name] = dict(s, confusion=np.asarray(confusions[name]).tolist())
    return out


#: What sc-eval scores against: the split's own target, or the paper's (the complete mesh's TDF).
TARGETS = ("split", "paper")


def evaluate(pred, data, density: float = MESH_DENSITY, threshold: float = MESH_THRESHOLD,
             progress: bool | None = None, target: str = "split") -> dict:
    """Score the prediction folder ``pred`` against the split ``data``: the report that
    :func:`write_report` writes (pooled and per-scene metrics; see the module docstring).
    ``target``: 'split', the split's own target (the complete scan's, for data made with
    ``--targets complete-scan``), or 'paper', the complete mesh's TDF (the same for the paper's data)."""
    if target not in TARGETS:
        raise InputError(f"unknown target {target!r}; expected one of {', '.join(TARGETS)}")
    if not density > 0 or not threshold > 0:
        raise InputError(f"the mesh sampling density and threshold must be positive, got {density} and {threshold}")
    pred = Path(pred)
    record = read_prediction_record(pred)
    split = read_split(data, int(record.get("level", 0)))
    theirs = (record.get("data_seed"), record.get("split"))
    mine = (split.manifest.get("seed"), split.manifest.get("split"))
    if theirs != mine:
        raise InputError(f"{pred / PREDICTION_JSON}: predictions for data of seed {theirs[0]} ({theirs[1]} split), "
                         f"but {split.root} holds seed {mine[0]} ({mine[1]} split)")
    with_mesh = bool(record.get("mesh"))
    config = scene_config(split.manifest) if with_mesh else None
    scenes_record = record.get("scenes", {})
    pooled = {"l1": L1Pool(), "input_l1": L1Pool(), "confusions": {n: np.zeros((NUM_CLASSES, NUM_CLASSES), np.int64)
                                                       for n in SEMANTIC_SETS},
              "mesh": MeshSums(threshold), "input_mesh": MeshSums(threshold), "completed": {}}
    for shard in split.shards:  # everything there before the long part starts
        entry = scenes_record.get(shard["file"], {})
        files = [pred / shard["file"]] + ([(pred / shard["file"]).with_suffix(".ply")]
                                          if with_mesh and entry.get("mesh_faces") != 0 else [])
        for f in files:
            if not f.is_file():
                raise InputError(f"{f}: the prediction of {split.root / shard['file']} is missing"
                                 + (f" ({PREDICTION_JSON} says the folder has meshes)" if f.suffix == ".ply" else ""))
    per_scene = {}
    voxel_size = None
    for shard in progress_bar(split.shards, "sc-eval", progress):
        name, path = shard["file"], split.root / shard["file"]
        arrays = split.load(shard, levels=1)
        voxel_size = float(arrays[key(0, "voxel_size")])
        known = arrays[key(0, "known")].astype(bool)
        prefix = "paper" if target == "paper" and key(0, "paper_tdf") in arrays else "target"
        target_tdf = arrays[key(0, f"{prefix}_tdf")].astype(np.float32)
        target_labels = arrays[key(0, f"{prefix}_labels")]
        tdf, labels = read_scene_prediction(pred / name, known.shape)
        base_tdf = input_tdf(arrays[key(0, "input_tsdf")], known)
        scored = np.ones(known.shape, bool)
        if prefix == "target" and key(0, "target_known") in arrays:  # the complete scan's: where it knows
            scored = arrays[key(0, "target_known")].astype(bool)
        l1 = pooled["l1"].add(tdf[scored], target_tdf[scored], known[scored])
        base = pooled["input_l1"].add(base_tdf[scored], target_tdf[scored], known[scored])
        conf = semantic_confusions(labels, tdf, target_labels, target_tdf, known)
        for n in SEMANTIC_SETS:
            pooled["confusions"][n] += conf[n]
        scene = {"seed": shard["seed"], "seconds": scenes_record.get(name, {}).get("seconds"),
                 "l1": l1_means(l1), "input_l1": l1_means(base),
                 "semantics": {n: summary(conf[n]) for n in SEMANTIC_SETS}}
        if with_mesh:
            sums, base_sums, completed = _mesh_sums(pred, name, scenes_record.get(name, {}), shard["seed"], path,
                                                    config, arrays, density, threshold, prefix)
            pooled["mesh"] = pooled["mesh"] + sums
            pooled["input_mesh"] = pooled["input_mesh"] + base_sums
            for k, v in completed.items():
                pooled["completed"][k] = pooled["completed"].get(k, 0) + v
            scene["mesh"] = dict(sums.metrics(), empty=bool(sums.empty),
                                 fscore_gain=sums.metrics()["fscore"] - base_sums.metrics()["fscore"],
                                 completed=_completed_means(completed))
        per_scene[name] = scene
    report = {
        "method": record.get("method"), "description": record.get("description"), "weights": record.get("weights"),
        "commit": record.get("commit"), "eval_commit": git_commit(), "prediction": str(pred.resolve()),
        "data": str(split.root.resolve()), "data_seed": split.manifest.get("seed"),
        "split": split.manifest.get("split"), "target": target,
        "data_targets": (split.manifest.get("config") or {}).get("targets", "paper"),
        "scenes": len(per_scene), "truncation_voxels": TRUNCATION, "surface_voxels": SURFACE_VOXELS,
        "voxel_size_m": voxel_size,
        "seconds_per_scene": _mean([s["seconds"] for s in per_scene.values()]),
        "l1": {"prediction": pooled["l1"].means(), "input": pooled["input_l1"].means(),
               "voxels": pooled["l1"].counts(), "input_voxels": pooled["input_l1"].counts()},
        "semantics": _semantics(pooled["confusions"]),
        "mesh": (dict(pooled["mesh"].metrics(), empty=pooled["mesh"].empty, density_per_m2=density,
                      points_pred=pooled["mesh"].pred_points, points_ref=pooled["mesh"].ref_points,
                      input=pooled["input_mesh"].metrics(),
                      fscore_gain=pooled["mesh"].metrics()["fscore"] - pooled["input_mesh"].metrics()["fscore"],
                      completed=_completed_means(pooled["completed"]))
                 if with_mesh else None),
        "per_scene": per_scene,
    }
    return report


def _mean(values):
    values = [v for v in values if v is not None]
    return float(np.mean(values)) if values else None


def mesh_sums(vertices, faces, to_reference, reference_points: np.ndarray, bounds, density: float = MESH_DENSITY,
              threshold: float = MESH_THRESHOLD) -> MeshSums:
    """:class:`MeshSums` of a mesh against a reference: points sampled on the mesh inside
    ``bounds``, their distances ``to_reference(points)`` ((N,) metres), and the distances of the
    reference's own samples ``reference_points`` to the mesh. A mesh with no sample inside the
    bounds is an empty output."""
    points = surface_samples(vertices, faces, bounds, density, seed=0) if len(faces) else np.zeros((0, 3))
    if len(points) == 0:
        return MeshSums(threshold, ref_points=len(reference_points), empty=1)
    return distance_sums(to_reference(points), surface_distance(vertices, faces, reference_points), threshold)


def _mesh_sums(pred: Path, name: str, entry: dict, seed: int, shard_path: Path, config, arrays: dict,
               density: float, threshold: float, prefix: str) -> tuple[MeshSums, MeshSums, dict]:
    """One scene's mesh metrics: points sampled on the output mesh and on the complete mesh, those
    inside the level-0 grid's bounds, and each one's exact distance to the other mesh; the same
    for the input's fused surface; and the output's completed surface (:func:`_completed_counts`)."""
    ply = (pred / name).with_suffix(".ply")
    faces = entry.get("mesh_faces")
    if faces != 0 and not ply.is_file():
        raise InputError(f"{ply}: the prediction's mesh is missing ({PREDICTION_JSON} says the folder has meshes"
                         + (f", this one of {faces} faces)" if faces else ")"))
    bounds = grid_bounds(arrays)
    ref_vertices, ref_faces = complete_mesh(seed, config, arrays, shard_path)
    ref = surface_samples(ref_vertices, ref_faces, bounds, density, seed=1)
    base = _input_sums(arrays, ref_vertices, ref_faces, ref, bounds, density, threshold)
    if faces == 0:
        completed = _completed_counts(None, ref_vertices, ref_faces, arrays, prefix, bounds, density, threshold)
        return MeshSums(threshold, ref_points=len(ref), empty=1), base, completed
    from viz.export import read_mesh

    mesh = read_mesh(ply)
    completed = _completed_counts(mesh, ref_vertices, ref_faces, arrays, prefix, bounds, density, threshold)
    return (mesh_sums(mesh.vertices, mesh.faces, partial(surface_distance, ref_vertices, ref_faces), ref, bounds,
                      density, threshold), base, completed)


#: The completed-surface scores that sc-eval pools over scenes (weighted by their points).
COMPLETED_KEYS = ("accuracy", "confirmable", "seen_free", "below_floor", "outside_room")


def _input_sums(arrays: dict, ref_vertices, ref_faces, ref: np.ndarray, bounds, density: float,
                threshold: float) -> MeshSums:
    """The mesh metrics of the uncompleted input: its fused surface, as sc-reconstruct meshes a scan
    without completion."""
    from viz.mesh import MeshConfig, extract_mesh

    mesh = extract_mesh(level_grid(arrays, 0), MeshConfig())
    return mesh_sums(mesh.vertices, mesh.faces, partial(surface_distance, ref_vertices, ref_faces), ref, bounds,
                     density, threshold)


def _completed_counts(mesh, ref_vertices, ref_faces, arrays: dict, prefix: str, bounds, density: float,
                      threshold: float) -> dict:
    """The completed surface of ``mesh`` against the complete mesh and the split's target: its area,
    its points, its small holes, and the points behind each share of :data:`COMPLETED_KEYS`
    (accuracy: of the known ones)."""
    from complete.evaluation.completed import completed_faces, completed_surface_scores, hole_scores

    faces = completed_faces(mesh) if mesh is not None else np.zeros((0, 3), np.int64)
    out = {"area_m2": float(mesh_area(mesh.vertices, faces)) if len(faces) else 0.0, "points": 0, "small_holes": 0.0}
    out.update({k: 0.0 for k in COMPLETED_KEYS})
    if not len(faces):
        return out
    out["small_holes"] = hole_scores(mesh.vertices, faces)["small_holes_per_m2"] * out["area_m2"]
    points = surface_samples(mesh.vertices, faces, bounds, density, seed=3)
    if not len(points):
        return out
    grid = level_grid(arrays, 0)
    tdf = arrays[key(0, f"{prefix}_tdf")].astype(np.float32)
    known = (arrays[key(0, "target_known")].astype(bool) if prefix == "target" and key(0, "target_known") in arrays
             else np.ones(tdf.shape, bool))
    ref_grid = VoxelGrid(tdf, known, grid.voxel_size, grid.origin)  # unsigned: free where far from surface
    scores = completed_surface_scores(points, ref_vertices, ref_faces, ref_grid, np.eye(4), threshold)
    n = len(points)
    out["points"] = n
    for k in COMPLETED_KEYS:
        share = scores[k] if np.isfinite(scores[k]) else 0.0
        out[k] = share * n * (scores["confirmable"] if k == "accuracy" else 1.0)
    return out


def _completed_means(counts: dict) -> dict:
    """Pooled counts of :func:`_completed_counts` -> the shares (accuracy among the known points)."""
    n = counts["points"]
    out = {"area_m2": counts["area_m2"], "points": n,
           "small_holes_per_m2": counts["small_holes"] / counts["area_m2"] if counts["area_m2"] else float("nan")}
    for k in COMPLETED_KEYS:
        out[k] = (counts[k] / (counts["confirmable"] if k == "accuracy" else n)
                  if n and (k != "accuracy" or counts["confirmable"]) else float("nan"))
    return out
