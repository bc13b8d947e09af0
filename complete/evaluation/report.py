"""The ``sc-eval`` report: JSON and Markdown tables in the paper's shape (Tables 1 and 3, and the
mesh metrics)."""
from __future__ import annotations

import math
from pathlib import Path

from complete.evaluation.metrics import REGIONS
from reconstruct.runtime.outputs import atomic_path, outputs_together, write_json
from semantics.labels import CLASSES
from semantics.metrics import SEMANTIC_SETS


def _jsonable(value):
    """NaN (an empty region, a class absent from the target) as null: JSON has no NaN."""
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def format_number(value, digits: int = 3, percent: bool = False, missing: str = "-") -> str:
    """A table cell: ``value`` to ``digits`` decimals, or as a percentage to one; ``missing``
    for None or a non-finite value (a metric with no voxels to average)."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return missing
    return f"{100 * value:.1f}" if percent else f"{value:.{digits}f}"


_f = format_number


REGION_TITLES = {"entire": "entire", "predicted_surface": "predicted surface", "target_surface": "target surface",
                 "unknown": "unknown"}


def report_markdown(report: dict) -> str:
    """The report as Markdown tables in the paper's shape (Tables 1 and 3, and the mesh metrics)."""
    vs_cm = 100 * report["voxel_size_m"]
    method = report["method"]
    lines = [f"# sc-eval: {method}", "",
             f"- method: `{method}`" + (f" ({report['description']})" if report.get("description") else ""),
             f"- weights: `{report['weights']}`" if report.get("weights") else "- weights: none",
             f"- predictions made at commit `{report['commit'] or 'unknown'}`, evaluated at "
             f"`{report['eval_commit'] or 'unknown'}`",
             f"- data: `{report['data']}` ({report['split']} split, seed {report['data_seed']}, "
             f"{report['scenes']} scenes)",
             f"- target: `{report.get('target', 'split')}` (the data's targets: "
             f"`{report.get('data_targets', 'paper')}`)",
             f"- mean seconds per scene: {_f(report['seconds_per_scene'], 2)}", ""]
    lines += ["## TDF L1", "",
              f"Mean absolute difference of the predicted and target TDF, in voxels, on the level-0 grid "
              f"({vs_cm:.1f} cm voxels), both truncated at {report['truncation_voxels']:g} voxels, pooled over "
              f"all scenes (summed, then divided). Regions: every voxel; voxels where the prediction is below "
              f"{report['surface_voxels']} voxels (predicted surface); voxels where the target is below "
              f"{report['surface_voxels']} voxels (target surface); voxels the input scan did not observe "
              f"(unknown). The input row is the uncompleted scan read as a TDF (|TSDF| where observed, "
              f"{report['truncation_voxels']:g} elsewhere). Lower is better.", "",
              "| | " + " | ".join(REGION_TITLES[r] for r in REGIONS) + " |",
              "|---|" + "---|" * len(REGIONS)]
    for title, row in (("input (uncompleted scan)", report["l1"]["input"]), (method, report["l1"]["prediction"])):
        lines.append(f"| {title} | " + " | ".join(_f(row[r]) for r in REGIONS) + " |")
    classes = CLASSES[1:]
    sem = report["semantics"]
    for metric, title in (("accuracy", "accuracy"), ("iou", "IoU")):
        lines += ["", f"## Semantic {title} (%)", "",
                  f"Per-class {title} of the predicted labels, pooled over all scenes, on two voxel sets: "
                  f"**vis**, target surface voxels (target TDF below {report['surface_voxels']} voxels) that "
                  f"the input scan observed, and **int**, voxels that are surface (below "
                  f"{report['surface_voxels']} voxels) in both the prediction and the target. The class "
                  f"average is over the classes present in the target.", "",
                  "| | " + " | ".join(classes) + " | class avg. | voxels |",
                  "|---|" + "---|" * (len(classes) + 2)]
        for name in SEMANTIC_SETS:
            s = sem[name]
            cells = [_f(s["classes"][c][metric], percent=True) for c in classes]
            lines.append(f"| {method} ({name}) | " + " | ".join(cells)
                         + f" | {_f(s[f'class_avg_{metric}'], percent=True)} | {s['voxels']} |")
    mesh = report.get("mesh")
    if mesh is not None:
        t_cm = 100 * mesh["threshold"]
        lines += ["", "## Mesh", "",
                  f"The output meshes against the complete mesh (each scene's exact procedural geometry, "
                  f"regenerated from its seed): points sampled on both at {mesh['density_per_m2']:g} per m^2, "
                  f"those inside the level-0 grid's bounds kept, and each one's exact distance to the other mesh, "
                  f"pooled over all scenes. Accuracy: mean distance of output points to the complete mesh; "
                  f"completeness: of complete-mesh points to the output; Chamfer: their mean (metres). "
                  f"Precision, recall and F-score (%): the shares within {t_cm:g} cm."
                  + (f" {mesh['empty']} scene(s) had an empty output mesh (counted in recall only)."
                     if mesh["empty"] else ""),
                  "", "| | Chamfer (m) | accuracy (m) | completeness (m) | precision | recall | "
                      f"F-score @ {t_cm:g} cm |",
                  "|---|---|---|---|---|---|---|",
                  f"| {method} | {_f(mesh['chamfer'], 4)} | {_f(mesh['accuracy'], 4)} | {_f(mesh['completeness'], 4)} "
                  f"| {_f(mesh['precision'], percent=True)} | {_f(mesh['recall'], percent=True)} "
                  f"| {_f(mesh['fscore'], percent=True)} |"]
        base, done = mesh.get("input"), mesh.get("completed")
        if base is not None:
            lines.append(f"| input (fused surface) | {_f(base['chamfer'], 4)} | {_f(base['accuracy'], 4)} "
                         f"| {_f(base['completeness'], 4)} | {_f(base['precision'], percent=True)} "
                         f"| {_f(base['recall'], percent=True)} | {_f(base['fscore'], percent=True)} |")
        if done is not None:
            lines += ["", f"The completed surface (the output's faces that the input did not observe): its area; "
                          f"its own accuracy, the share within {t_cm:g} cm of the complete mesh of its points that "
                          f"the target knows; the shares in space the target knows as free, below the floor and "
                          f"outside the box of what the target knows; its small holes (boundary loops of at most "
                          f"12 edges) per m^2; and the F-score's gain over the input's fused surface, in points.", "",
                      "| completed (m^2) | own accuracy | known to the target | seen through | below the floor | "
                      "outside the room | small holes per m^2 | F-score gain |", "|---|---|---|---|---|---|---|---|",
                      f"| {done['area_m2']:.1f} | {_f(done['accuracy'], percent=True)} "
                      f"| {_f(done['confirmable'], percent=True)} | {_f(done['seen_free'], percent=True)} "
                      f"| {_f(done['below_floor'], percent=True)} | {_f(done['outside_room'], percent=True)} "
                      f"| {_f(done.get('small_holes_per_m2'), 2)} | {100 * mesh['fscore_gain']:+.1f} |"]
    head = ["scene", "seed", "L1 entire", "L1 unknown", "input L1 entire", "input L1 unknown", "vis acc. (%)",
            "int acc. (%)"] + (["Chamfer (m)", "F-score (%)"] if mesh is not None else []) + ["seconds"]
    lines += ["", "## Per scene", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, s in report["per_scene"].items():
        row = [name, str(s["seed"]), _f(s["l1"]["entire"]), _f(s["l1"]["unknown"]), _f(s["input_l1"]["entire"]),
               _f(s["input_l1"]["unknown"]), _f(s["semantics"]["vis"]["class_avg_accuracy"], percent=True),
               _f(s["semantics"]["int"]["class_avg_accuracy"], percent=True)]
        if mesh is not None:
            row += [_f(s["mesh"]["chamfer"], 4), _f(s["mesh"]["fscore"], percent=True)]
        row.append(_f(s["seconds"], 2))
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def report_paths(prefix) -> tuple[Path, Path]:
    """The (JSON, Markdown) files of a report: ``PREFIX.json`` and ``PREFIX.md``."""
    prefix = Path(prefix)
    return prefix.with_name(prefix.name + ".json"), prefix.with_name(prefix.name + ".md")


def write_report(report: dict, prefix) -> tuple[Path, Path]:
    """``PREFIX.json`` and ``PREFIX.md``, written together (or neither)."""
    json_path, md_path = report_paths(prefix)
    with outputs_together():
        write_json(_jsonable(report), json_path)
        with atomic_path(md_path) as tmp:
            Path(tmp).write_text(report_markdown(report))
    return json_path, md_path
