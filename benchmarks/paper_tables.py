"""The paper's tables on our data: one command, Markdown tables shaped like
Dai et al. 2018's Tables 1, 2 and 3 and its timing table, plots, and snapshots of two test scenes.

Every row is an ``sc-predict`` prediction of the held-out test split scored by ``sc-eval``
(:mod:`complete.evaluation`), made here when its report is missing (``--fresh`` remakes them):

* **Table 2, methods** (4.7 cm): no completion, Poisson, 3D-EPN (block-wise), ScanComplete with
  3 levels, all with the shipped ``cpu`` weights (``--weights``).
* **Table 1, variants** (from ``make ablations``, ``--ablations``): the hierarchy at 4.7 cm (1 level
  against 3 levels), and at 9.4 cm (``sc-predict --level 1``: the 9.4 cm level read as the finest)
  non-autoregressive against autoregressive, probabilistic (32 bins) against deterministic, and
  shared against per-group weights. The shipped level is the autoregressive, deterministic,
  per-group row. A variant whose weights are missing is listed as not run, with the command that
  trains it.
* **Table 3, semantics**: per-class accuracy and IoU of the shipped weights on the voxels visible
  in the input (vis) and on those that are surface in both prediction and target (int).
* **Timing**: ``benchmarks/results/completion.json`` (the paper's four sizes) and ``scale.json``
  (larger scenes, tiled), as ``bench_completion.py`` and ``bench_scale.py`` wrote them; and
  block-wise beside ours per test scene, from the Table 2 runs.

The paper's figures (SUNCG, GTX 1080) stand beside ours where the paper gives them; ours are
measured on procedural scenes (``sc-datagen``), not SUNCG, so they compare orderings, not values.

    PYOPENGL_PLATFORM=egl .venv/bin/python benchmarks/paper_tables.py --split-dir data/test \\
        --weights runs/cpu --ablations runs/ablation

Writes benchmarks/results/paper_tables.md and .json (commit, data seeds, presets, weight digests),
paper_l1.png, paper_semantics.png and paper_scenes.png; the predictions and sc-eval reports go to
``--work`` (git-ignored).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import logging
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
RESULTS = ROOT / "benchmarks" / "results"
log = logging.getLogger("paper_tables")

#: The paper's figures (Dai et al. 2018, SUNCG) that we put beside ours, by row and column.
PAPER = {
    "l1": {"ScanComplete (3 levels)": {"entire": 0.182, "predicted_surface": 0.419, "target_surface": 0.534,
                                       "unknown": 0.225},
           "Poisson": {"entire": 0.531}, "3D-EPN (block-wise)": {"entire": 0.245}},
    "semantic_vis_class_avg": 0.686,
    "timing_204x64x222_s": 37.3,
}
REGIONS = ("entire", "predicted_surface", "target_surface", "unknown")
REGION_NAMES = {"entire": "entire", "predicted_surface": "pred. surf.", "target_surface": "target surf.",
                "unknown": "unk. space"}


@dataclass(frozen=True)
class Row:
    """One prediction of the test split: a method, the weights it uses, the level it is read at."""

    id: str  #: its folder under --work
    name: str  #: its name in the tables
    method: str  #: a method of complete.evaluation.methods.METHODS
    weights: str | None = None  #: None, "shipped", or an ablation's folder name under --ablations
    level: int = 0  #: the hierarchy level predicted and scored (0 = 4.7 cm, 1 = 9.4 cm)
    trains: str = ""  #: the command that trains its weights, when they are an ablation's


ABLATE = "make ablations"
RUN_ORDER = ("ours", "input", "poisson", "blockwise", "ours-l1")
METHODS_ROWS = (
    Row("input", "no completion", "input"),
    Row("poisson", "Poisson", "poisson"),
    Row("blockwise", "3D-EPN (block-wise)", "blockwise", "shipped"),
    Row("ours", "ScanComplete (3 levels)", "ours", "shipped"),
)
#: Table 1: (group, (row, row)): the variant first, the shipped configuration second.
VARIANT_GROUPS = (
    ("hierarchy (4.7 cm)", (Row("one-level", "1 level", "ours", "one-level", 0, ABLATE),
                            Row("ours", "3 levels", "ours", "shipped"))),
    ("autoregression (9.4 cm)", (Row("non-autoregressive-l1", "non-autoreg.", "ours", "non-autoregressive", 1, ABLATE),
                                 Row("ours-l1", "autoreg.", "ours", "shipped", 1))),
    ("TDF head (9.4 cm)", (Row("probabilistic-l1", "prob. (32 bins)", "ours", "probabilistic", 1, ABLATE),
                           Row("ours-l1", "deterministic", "ours", "shipped", 1))),
    ("group weights (9.4 cm)", (Row("shared-l1", "shared", "ours", "shared", 1, ABLATE),
                                Row("ours-l1", "per-group", "ours", "shipped", 1))),
)


def weight_digests(folder: Path) -> dict:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest()[:16] for p in sorted(folder.glob("level*.safetensors"))}


def level_info(folder: Path) -> dict:
    """Per level file, its run's preset, seed, steps, seconds, self-feed, crop and data seed."""
    out = {}
    for path in sorted(folder.glob("level*.json")):
        doc = json.loads(path.read_text())
        info = doc.get("info", {})
        train = info.get("train", {})
        out[path.stem] = {"preset": train.get("preset"), "seed": train.get("seed"), "steps": info.get("steps"),
                          "seconds": info.get("seconds"), "self_feed": train.get("self_feed"),
                          "crop": info.get("crop"), "data_seed": info.get("data", {}).get("train_seed")}
    return out


def resolve_weights(row: Row, shipped: Path, ablations: Path, work: Path) -> Path | None:
    """The weights folder of ``row``: the shipped one, or an ablation's level with the coarser
    levels it was trained on (linked beside it under ``work``); None when not trained yet."""
    if row.weights is None:
        return None
    if row.weights == "shipped":
        return shipped
    folder = ablations / row.weights
    own = folder / f"level{row.level}.json"
    if not own.is_file():
        return None
    doc = json.loads(own.read_text())
    train = doc.get("info", {}).get("train", {})
    if not train.get("hierarchy", True):
        return folder  # trained alone: its one level is the whole model
    coarse = Path(train.get("coarse") or shipped)
    coarse = coarse if coarse.is_absolute() else ROOT / coarse
    linked = work / "weights" / row.weights
    linked.mkdir(parents=True, exist_ok=True)
    for lv in range(row.level, 3):
        source = folder if lv == row.level else coarse
        for suffix in (".safetensors", ".json"):
            dst = linked / f"level{lv}{suffix}"
            if dst.is_symlink() or dst.exists():
                dst.unlink()
            dst.symlink_to((source / f"level{lv}{suffix}").resolve())
    return linked


def run_row(row: Row, weights: Path | None, data: Path, work: Path, fresh: bool) -> dict:
    """The sc-eval report of ``row``, predicting and scoring the test split when not done yet."""
    from complete.evaluation.methods import MethodOptions
    from complete.evaluation.predictions import produce
    from complete.evaluation.report import report_paths, write_report
    from complete.evaluation.scoring import evaluate

    pred, prefix = work / row.id, work / f"{row.id}-report"
    report_json, _ = report_paths(prefix)
    if report_json.is_file() and not fresh:
        return json.loads(report_json.read_text())
    t = time.perf_counter()
    produce(data, pred, row.method, MethodOptions(weights, mesh=row.level == 0, level=row.level), force=True)
    report = evaluate(pred, data)
    write_report(report, prefix)
    log.info("%s: predicted and scored in %.0f s", row.id, time.perf_counter() - t)
    return json.loads(report_json.read_text())


# -- tables --------------------------------------------------------------------------------------
def _f(v, digits=3, percent=False) -> str:
    from complete.evaluation.report import format_number

    return format_number(v, digits, percent, missing="—")


def l1_table(rows: list[tuple[str, dict | None, str]], paper: dict | None = None) -> list[str]:
    head = "| | " + " | ".join(REGION_NAMES[r] for r in REGIONS) + " |"
    lines = [head, "|---" * (len(REGIONS) + 1) + "|"]
    for name, report, note in rows:
        if report is None:
            # the note goes in the row's name: a cell after the last column would not be shown
            lines.append(f"| {name} (not run{': ' + note.strip('()') if note else ''}) | "
                         + " | ".join("—" for _ in REGIONS) + " |")
            continue
        l1 = report["l1"]["prediction"]
        lines.append(f"| {name} | " + " | ".join(_f(l1[r]) for r in REGIONS) + " |")
        if paper and name in paper:
            lines.append(f"| *paper (SUNCG): {name}* | " + " | ".join(_f(paper[name].get(r)) for r in REGIONS) + " |")
    return lines


def semantic_table(report: dict) -> list[str]:
    from semantics.labels import CLASSES

    classes = [c for c in CLASSES if c != "empty"]
    lines = ["| | " + " | ".join(classes) + " | class avg. |", "|---" * (len(classes) + 2) + "|"]
    for name in ("vis", "int"):
        s = report["semantics"][name]
        for metric, avg in (("accuracy", "class_avg_accuracy"), ("iou", "class_avg_iou")):
            cells = [_f(s["classes"].get(c, {}).get(metric), percent=True) for c in classes]
            lines.append(f"| ours ({name}), {metric} | " + " | ".join(cells) + f" | {_f(s[avg], percent=True)} |")
    lines.append("| *paper (SUNCG): ours (vis), accuracy* | " + " | ".join("—" for _ in classes)
                 + f" | {_f(PAPER['semantic_vis_class_avg'], percent=True)} |")
    return lines


def timing_tables(reports: dict) -> list[str]:
    lines = []
    completion = RESULTS / "completion.json"
    if completion.is_file():
        doc = json.loads(completion.read_text())
        lines += [f"Completion time on this machine ({doc['machine']['cpu']}, {doc['machine']['cores']} cores, "
                  f"numerics {doc['machine']['auto_numerics']}; `bench_completion.py`):", "",
                  "| voxels (4.7 cm) | level 2 (s) | level 1 (s) | level 0 (s) | total (s) | peak RSS (MB) | paper total, GTX 1080 (s) |",
                  "|---|---|---|---|---|---|---|"]
        for s in doc["sizes"]:
            shape = "x".join(map(str, s["shape"]))
            lv = s["levels_s"]
            paper = PAPER["timing_204x64x222_s"] if shape == "204x64x222" else None
            lines.append(f"| {shape} | {lv[2]:.2f} | {lv[1]:.2f} | {lv[0]:.2f} | {s['total_s']:.2f} | "
                         f"{s['peak_rss_mb']:.0f} | {_f(paper, 1)} |")
    scale = RESULTS / "scale.json"
    if scale.is_file():
        for s in json.loads(scale.read_text()):
            lv = s["levels_s"]
            cpu = (s.get("machine") or {}).get("cpu", "CPU not recorded")
            lines.append(f"| {'x'.join(map(str, s['shape']))} (tiled: {'/'.join(str(t['tiles']) for t in s['tilings'])} tiles; {cpu}) | "
                         f"{lv[2]:.1f} | {lv[1]:.1f} | {lv[0]:.1f} | {s['total_s']:.1f} | {1024 * s['peak_rss_gb']:.0f} | — |")
    if reports.get("ours") and reports.get("blockwise"):
        o, b = reports["ours"], reports["blockwise"]
        lines += ["", "Per test scene (mean over the split, same scenes and weights; includes meshing):", "",
                  "| method | seconds per scene |", "|---|---|",
                  f"| ScanComplete (3 levels, whole scene) | {o['seconds_per_scene']:.2f} |",
                  f"| 3D-EPN (block-wise, 32x64x32 blocks) | {b['seconds_per_scene']:.2f} |"]
    return lines


# -- figures -------------------------------------------------------------------------------------
def plot_l1(named: list[tuple[str, dict]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 3.6), dpi=120)
    width = 0.8 / max(1, len(named))
    x = np.arange(len(REGIONS))
    for i, (name, report) in enumerate(named):
        values = [report["l1"]["prediction"][r] for r in REGIONS]
        ax.bar(x + (i - (len(named) - 1) / 2) * width, values, width, label=name)
    ax.set_xticks(x, [REGION_NAMES[r] for r in REGIONS])
    ax.set_ylabel("TDF L1 (voxels, lower is better)")
    ax.set_title("TDF L1 per region, held-out procedural test split, 4.7 cm")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_semantics(report: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from semantics.labels import CLASSES

    classes = [c for c in CLASSES if c != "empty"]
    fig, ax = plt.subplots(figsize=(8, 3.6), dpi=120)
    x = np.arange(len(classes))
    for i, name in enumerate(("vis", "int")):
        values = [100 * report["semantics"][name]["classes"].get(c, {}).get("accuracy", np.nan) for c in classes]
        ax.bar(x + (i - 0.5) * 0.4, values, 0.4, label=f"{name} (class avg. "
               f"{100 * report['semantics'][name]['class_avg_accuracy']:.1f}%)")
    ax.set_xticks(x, classes, rotation=30)
    ax.set_ylabel("accuracy (%)")
    ax.set_ylim(0, 100)
    ax.set_title("Semantic accuracy per class, ScanComplete (3 levels), test split")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def snapshots(data: Path, work: Path, scenes: int, path: Path) -> list[str] | None:
    """Top views of the first ``scenes`` test scenes: input, Poisson, block-wise, ours, the complete
    mesh, and the semantic labels of ours and of the complete mesh. None without offscreen GL."""
    from complete.data.splits import grid_bounds, read_split
    from complete.evaluation.scoring import scene_config
    from complete.synth.scene import generate_scene
    from viz.export import read_mesh
    from viz.mesh import Mesh
    from viz.render import RenderConfig, Renderer, offscreen_error
    from viz.snapshot import side_by_side, with_legend, write_png

    reason = offscreen_error()
    if reason is not None:
        log.warning("no scene snapshots: %s", reason)
        return None
    split = read_split(data)
    config = RenderConfig(size=(320, 320), view="top")
    both_sides = RenderConfig(size=(320, 320), view="top", cull_back_faces=False)
    rows, names = [], []
    with Renderer() as renderer:
        for shard in split.shards[:scenes]:
            arrays = split.load(shard, levels=1)
            bounds = grid_bounds(arrays)
            # sc-eval has checked that the seed's scene is the shard's (complete.evaluation.scoring.complete_mesh)
            scene = generate_scene(int(shard["seed"]), scene_config(split.manifest))
            labels = np.zeros(len(scene.vertices), np.uint8)
            labels[scene.triangles.reshape(-1)] = np.repeat(scene.labels, 3)
            truth = Mesh(np.asarray(scene.vertices, np.float32), np.asarray(scene.triangles, np.int32), labels=labels)
            panels = []
            for title, folder, color in (("input", "input", "plain"), ("Poisson", "poisson", "plain"),
                                         ("3D-EPN (block-wise)", "blockwise", "plain"),
                                         ("ours (completed tinted)", "ours", "completed")):
                ply = (work / folder / shard["file"]).with_suffix(".ply")
                image = (renderer.render(read_mesh(ply), config, color, bounds=bounds) if ply.is_file()
                         else np.full((320, 320, 3), 255, np.uint8))
                panels.append((title, image))
            panels.append(("ground truth", renderer.render(truth, both_sides, "plain", bounds=bounds)))
            ours = (work / "ours" / shard["file"]).with_suffix(".ply")
            if ours.is_file():
                panels.append(("ours, labels", renderer.render(read_mesh(ours), config, "semantic", bounds=bounds)))
            panels.append(("ground truth, labels", renderer.render(truth, both_sides, "semantic", bounds=bounds)))
            rows.append(side_by_side(panels))
            names.append(shard["file"])
    width = max(r.shape[1] for r in rows)
    figure = np.concatenate([np.pad(r, ((0, 0), (0, width - r.shape[1]), (0, 0)), constant_values=255) for r in rows])
    write_png(with_legend(figure), path)
    return names


# -- main ------------------------------------------------------------------------------------------
def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--split-dir", type=Path, default=ROOT / "data" / "test", help="the held-out test split")
    p.add_argument("--weights", type=Path, default=None, help="the shipped weights (default: complete/network/weights/cpu)")
    p.add_argument("--ablations", type=Path, default=ROOT / "runs" / "ablation", help="make ablations' output")
    p.add_argument("--work", type=Path, default=ROOT / "runs" / "paper", help="predictions and sc-eval reports")
    p.add_argument("--out-dir", type=Path, default=RESULTS, help="where the tables and figures go")
    p.add_argument("--scenes", type=int, default=2, help="test scenes in the snapshot figure (the first ones)")
    p.add_argument("--fresh", action="store_true", help="remake every prediction and report")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s", stream=sys.stderr)

    from complete.data.splits import read_split
    from complete.evaluation.predictions import git_commit
    from complete.network.shipped import shipped_weights
    from reconstruct.runtime.outputs import write_json

    shipped = args.weights or shipped_weights()
    if shipped is None:
        p.error("no shipped weights in this installation; pass --weights DIR")
    split = read_split(args.split_dir)
    if split.manifest.get("split") != "test":
        log.warning("%s is a %s split, not the held-out test split", args.split_dir, split.manifest.get("split"))
    args.work.mkdir(parents=True, exist_ok=True)
    args.out_dir.mkdir(parents=True, exist_ok=True)
    reports, record_rows = {}, {}
    # the shipped weights' rows first: an interrupted run (the rows are cached) has the bars' figures
    all_rows = sorted(list(METHODS_ROWS) + [r for _, pair in VARIANT_GROUPS for r in pair],
                      key=lambda r: RUN_ORDER.index(r.id) if r.id in RUN_ORDER else len(RUN_ORDER))
    for row in all_rows:
        if row.id in reports:  # a row shared by two tables
            continue
        weights = resolve_weights(row, shipped, args.ablations, args.work)
        if row.weights is not None and weights is None:
            reports[row.id] = None
            record_rows[row.id] = {"name": row.name, "run": False, "trains": row.trains}
            log.warning("%s: no weights in %s (train them with `%s`)", row.name, args.ablations / str(row.weights),
                        row.trains)
            continue
        reports[row.id] = run_row(row, weights, args.split_dir, args.work, args.fresh)
        record_rows[row.id] = {"name": row.name, "run": True, "method": row.method, "level": row.level,
                               "weights": str(weights) if weights else None,
                               "digests": weight_digests(weights) if weights else None,
                               "training": level_info(weights) if weights else None,
                               "predicted_at": reports[row.id].get("commit"),
                               "l1": reports[row.id]["l1"]["prediction"]}
    ours = reports["ours"]
    commit = git_commit()
    md = ["# The paper's tables, measured on procedural scenes", "",
          f"Commit `{commit}`; test split `{args.split_dir}` (seed {split.manifest.get('seed')}, "
          f"{len(split.shards)} scenes, never used for training or choices); weights `{shipped}` "
          f"(preset {next(iter(level_info(shipped).values()), {}).get('preset')}). Written by "
          "`benchmarks/paper_tables.py`. TDF L1 in voxels (truncated at 3; surface: below 1.5 voxels). "
          "The paper's figures (*italic*) are on SUNCG: compare orderings, not values.", "",
          "## Table 2 shape: completion methods (4.7 cm)", ""]
    md += l1_table([(r.name, reports[r.id], "") for r in METHODS_ROWS], PAPER["l1"])
    md += ["", "## Table 1 shape: variants", ""]
    for group, pair in VARIANT_GROUPS:
        md += [f"**{group}**", ""]
        md += l1_table([(r.name, reports[r.id], f"(`{r.trains}`)" if r.trains else "") for r in pair])
        md += [""]
    md += ["## Table 3 shape: semantics (4.7 cm, %)", ""] + semantic_table(ours)
    md += ["", "## Timing", ""] + timing_tables(reports)
    plot_l1([(r.name, reports[r.id]) for r in METHODS_ROWS]
            + ([("1 level", reports["one-level"])] if reports.get("one-level") else []), args.out_dir / "paper_l1.png")
    plot_semantics(ours, args.out_dir / "paper_semantics.png")
    shown = snapshots(args.split_dir, args.work, args.scenes, args.out_dir / "paper_scenes.png")
    md += ["", "## Figures", "", "![TDF L1 per region](paper_l1.png)", "", "![semantic accuracy](paper_semantics.png)"]
    if shown:
        md += ["", f"Top views of the first {len(shown)} test scenes ({', '.join(shown)}): input, Poisson, "
               "block-wise, ours with the completed part tinted, the complete mesh, and the labels of ours and "
               "of the complete mesh.", "", "![test scenes](paper_scenes.png)"]
    (args.out_dir / "paper_tables.md").write_text("\n".join(md) + "\n")
    from complete.network.numerics import cpu_description

    write_json({"machine": cpu_description(), "commit": commit, "data": str(args.split_dir), "data_seed": split.manifest.get("seed"),
                "split": split.manifest.get("split"), "scenes": len(split.shards), "weights": str(shipped),
                "rows": record_rows, "paper": PAPER, "snapshot_scenes": shown}, args.out_dir / "paper_tables.json")
    print(f"paper_tables: {sum(1 for r in reports.values() if r)} rows measured, "
          f"{sum(1 for r in reports.values() if r is None)} not run -> {args.out_dir / 'paper_tables.md'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
