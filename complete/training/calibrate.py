"""The label decision rule, chosen on the validation split (``sc-calibrate``).

The semantic head is trained with a class-weighted cross entropy (structural classes to objects
1 : 10, as the paper), so its argmax is biased towards objects. A per-class bias added to the
logits before the argmax (:attr:`complete.network.level.LevelNet.label_bias`) moves the decision
boundaries without touching the weights. :func:`fit_label_bias` chooses it by coordinate ascent
on the voxels visible in the input (target surface the input observed, the paper's Table 3 "vis"
set, :func:`semantics.metrics.semantic_masks`) of a **validation** split; ``sc-calibrate``
refuses a split whose manifest calls it ``test``, so the test split stays unseen.

What the ascent maximises (:func:`objective`) is the class-average accuracy blended with the
overall accuracy (:data:`ACCURACY_WEIGHT`). The class average alone counts a window recalled as
much as a wall: on generated rooms, which put windows in every outside wall, its best rule labels
nearly every wall a window (1% of walls right, 76% of windows, on held-out validation scenes),
which a real room, where windows are a small part of the walls, punishes. The overall term keeps
the frequent classes from being traded for the rare ones.

    sc-calibrate --weights RUN --split-dir data/scan/val data/val --max-scenes 15

(:mod:`complete.cli.calibrate`) writes the bias, and the validation figures before and after, beside
the logits it applies to: into the label head's ``RUN/labels.json``, or ``RUN/level0.json``
without a head (``decode``, :func:`complete.network.labels.set_label_rule`; the safetensors are
unchanged). Inference then decodes with it.
"""
from __future__ import annotations

import logging
import sys
from pathlib import Path

import numpy as np

from reconstruct.runtime.errors import InputError
from semantics.labels import NUM_CLASSES
from semantics.metrics import confusion, summary

log = logging.getLogger(__name__)

#: Bias values tried for each class in a round of coordinate ascent (logit units).
BIAS_GRID = tuple(np.round(np.linspace(-4.0, 4.0, 33), 3))
ROUNDS = 3
#: Weight of the overall accuracy in :func:`objective` (the class average has the rest). Chosen on
#: validation scenes held out of the fit: see docs/training.md.
ACCURACY_WEIGHT = 0.25
#: Visible voxels kept per scene at most (a uniform sample), to bound memory and the fit's time.
MAX_VOXELS_PER_SCENE = 200_000


def decode(logits: np.ndarray, tdf: np.ndarray, bias: np.ndarray) -> np.ndarray:
    """The labels inference decodes (:func:`complete.network.level.decode_labels`) from (N, 12) logits plus
    ``bias`` at (N,) TDFs."""
    import torch

    from complete.network.level import decode_labels

    z = torch.from_numpy(logits.astype(np.float32) + np.asarray(bias, np.float32))
    return decode_labels(z, torch.from_numpy(np.asarray(tdf, np.float32))).numpy()


def class_average(pred: np.ndarray, target: np.ndarray) -> float:
    return summary(confusion(pred, target))["class_avg_accuracy"]


def accuracy(pred: np.ndarray, target: np.ndarray) -> float:
    """The share of voxels whose label is right (0 with none)."""
    return float(np.mean(pred == target)) if len(target) else 0.0


def objective(pred: np.ndarray, target: np.ndarray, accuracy_weight: float = ACCURACY_WEIGHT) -> float:
    """What the label rule maximises: ``(1 - accuracy_weight)`` times the class-average accuracy
    of ``pred`` against ``target`` plus ``accuracy_weight`` times :func:`accuracy`."""
    return (1.0 - accuracy_weight) * class_average(pred, target) + accuracy_weight * accuracy(pred, target)


def fit_label_bias(logits: np.ndarray, tdf: np.ndarray, target: np.ndarray, grid=BIAS_GRID,
                   rounds: int = ROUNDS, accuracy_weight: float = ACCURACY_WEIGHT) -> tuple[np.ndarray, float, float]:
    """The (12,) bias that maximises :func:`objective` of :func:`decode` against ``target`` ((N,)
    class ids) by coordinate ascent over ``grid`` (class 0, empty, is kept at 0); returns (bias,
    objective before, objective after).

    A step of the ascent moves one class's bias. The other classes' biased logits do not move,
    so their best class and value are found once per step, and each bias tried only compares
    that one class's logit with them: the labels are exactly :func:`decode`'s (the same float32
    sums; ties go to the lower class id, as ``argmax`` does), at a fraction of the cost."""
    from complete.network.level import label_regions

    z = np.asarray(logits, np.float32)
    tdf = np.asarray(tdf, np.float32)
    surface, truncated = label_regions(tdf)
    rows = np.arange(len(z))
    bias = np.zeros(NUM_CLASSES, np.float32)
    before = best = objective(decode(logits, tdf, bias), target, accuracy_weight)
    for _ in range(rounds):
        improved = False
        for c in range(1, NUM_CLASSES):
            others = z + bias
            others[:, c] = -np.inf
            others[surface, 0] = -np.inf
            rival = others.argmax(1)
            top = others[rows, rival]
            rival[truncated] = 0
            keep = bias[c]
            for b in grid:
                value = z[:, c] + np.float32(b)
                wins = ((value > top) | ((value == top) & (c < rival))) & ~truncated
                acc = objective(np.where(wins, c, rival), target, accuracy_weight)
                if acc > best + 1e-9:
                    best, keep, improved = acc, np.float32(b), True
            bias[c] = keep
        if not improved:
            break
    return bias, before, best


def collect(model, split, shards: list[dict], seed: int = 0, progress: bool | None = None):
    """The finest level's logits (N, 12) float16, TDF (N,) and target classes (N,) on the visible
    voxels of the ``shards`` of ``split`` (:func:`complete.data.splits.read_split`; at most
    :data:`MAX_VOXELS_PER_SCENE` a scene)."""
    from tqdm import tqdm

    from complete.data.format import encode_levels, key
    from semantics.metrics import semantic_masks

    rng = np.random.default_rng(seed)
    parts = ([], [], [])
    show = sys.stderr.isatty() if progress is None else progress
    for shard in tqdm(shards, desc="sc-calibrate", file=sys.stderr, disable=not show):
        arrays = split.load(shard)
        finest = model.complete_levels(encode_levels(arrays, range(model.levels)), logits=True)[0]
        tdf, logits = finest.tdf, finest.logits
        target_tdf = arrays[key(0, "target_tdf")].astype(np.float32)
        masks = semantic_masks(tdf, target_tdf, arrays[key(0, "known")])
        idx = np.flatnonzero(masks["vis"])
        if len(idx) > MAX_VOXELS_PER_SCENE:
            idx = np.sort(rng.choice(idx, MAX_VOXELS_PER_SCENE, replace=False))
        parts[0].append(logits.reshape(NUM_CLASSES, -1)[:, idx].T)
        parts[1].append(tdf.ravel()[idx])
        parts[2].append(arrays[key(0, "target_labels")].ravel()[idx])
    return tuple(np.concatenate(p) for p in parts)


def calibrate(weights, data, max_scenes: int | None = None, progress: bool | None = None) -> dict:
    """Fit the finest level's label bias on the validation split ``data`` (a folder, or several:
    their voxels pooled, at most ``max_scenes`` of each) and write it into ``weights``."""
    from complete.data.splits import read_split
    from complete.network.hierarchy import ScanComplete
    from complete.network.labels import rule_files, set_label_rule
    from reconstruct.runtime.outputs import check_outputs

    folders = [data] if isinstance(data, (str, Path)) else list(data)
    splits = [read_split(folder) for folder in folders]
    check_outputs(rule_files(weights), force=True)  # rewritten with the rule, at the end
    for split in splits:
        if split.manifest.get("split") == "test":
            raise InputError(f"{split.root}: is a test split; the decision rule is chosen on the validation split only")
    model = ScanComplete.load(weights)
    if model.first != 0:
        raise InputError(f"{weights}: sc-calibrate calibrates a whole model (levels from 0), this one starts at "
                         f"level {model.first}")
    model.label_bias = None  # fit from the raw logits (the label head's, if any), whatever the JSON holds now
    parts, scenes = [], 0
    for split in splits:
        shards = split.shards[:max_scenes] if max_scenes else split.shards
        parts.append(collect(model, split, shards, progress=progress))
        scenes += len(shards)
    logits, tdf, target = (np.concatenate(p) for p in zip(*parts))
    bias, _, _ = fit_label_bias(logits, tdf, target)
    figures = {}
    for when, b in (("before", np.zeros(NUM_CLASSES, np.float32)), ("after", bias)):
        pred = decode(logits, tdf, b)
        figures[f"class_avg_accuracy_{when}"] = round(class_average(pred, target), 4)
        figures[f"accuracy_{when}"] = round(accuracy(pred, target), 4)

    def each(values: list):  # one split's value as it is, several splits' as a list
        return values[0] if len(values) == 1 else values

    record = {"label_bias": [round(float(b), 4) for b in bias],
              "fit": {"data": each([str(Path(f).resolve()) for f in folders]),
                      "split": each([s.manifest.get("split") for s in splits]),
                      "seed": each([s.manifest.get("seed") for s in splits]), "scenes": scenes,
                      "logits": "label head" if model.labelled_by_head else "level 0", "voxels": int(len(target)), "set": "vis",
                      "objective": f"{1 - ACCURACY_WEIGHT:g} class average + {ACCURACY_WEIGHT:g} accuracy", **figures}}
    set_label_rule(weights, record)
    log.info("label bias on %d visible voxels of %s: class-average accuracy %.1f%% -> %.1f%%, accuracy %.1f%% -> %.1f%%",
             len(target), ", ".join(str(f) for f in folders), 100 * figures["class_avg_accuracy_before"],
             100 * figures["class_avg_accuracy_after"], 100 * figures["accuracy_before"], 100 * figures["accuracy_after"])
    return record
