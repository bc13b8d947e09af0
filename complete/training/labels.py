"""Training the label head (:mod:`complete.network.labels`) of a set of weights.

    sc-calibrate --weights RUN --head-data data/scan/train data/scan/mix --split-dir data/scan/val data/scan/mix-val --max-scenes 15

The levels are frozen. Every scene of the training splits is completed by the weights' own levels;
at its visible voxels (target surface the input observed, the set the labels are scored on,
:func:`semantics.metrics.semantic_masks`), at most :data:`VOXELS_PER_SCENE` of them, the head's
features and the target's class are kept. The head is then trained on them with a class-weighted
cross entropy, each class weighted by the inverse square root of its share (:data:`WEIGHT_POWER`),
so that a wall counts for less than a window but rare classes do not drown the common ones.
Weighted so, the head's argmax still over-calls the rare classes; the label rule fitted after it
on the validation split (:mod:`complete.training.calibrate`) sets that right.

The settings were chosen on validation scenes held out of the fit (``docs/training.md``).
"""
from __future__ import annotations

import logging
import sys
import time
from pathlib import Path

import numpy as np

from reconstruct.runtime.errors import InputError
from semantics.labels import NUM_CLASSES

log = logging.getLogger(__name__)

#: Visible voxels kept per training scene at most (a uniform sample).
VOXELS_PER_SCENE = 40_000
#: Class weights: (voxels / class voxels) ** WEIGHT_POWER, normalised to mean 1 over the classes present.
WEIGHT_POWER = 0.5
EPOCHS = 4
BATCH = 8192
LR = 1e-3


def collect_features(model, split, shards: list[dict], seed: int = 0, progress: bool | None = None):
    """The label head's features (N, F) float32 and target classes (N,) int64 at the visible
    voxels of ``shards`` of ``split``, from ``model``'s own levels (any head it has is not used)."""
    from tqdm import tqdm

    from complete.data.format import encode_levels, key
    from complete.network.labels import label_features
    from semantics.metrics import semantic_masks

    rng = np.random.default_rng(seed)
    feats, targets = [], []
    show = sys.stderr.isatty() if progress is None else progress
    for shard in tqdm(shards, desc="label head: scenes", file=sys.stderr, disable=not show):
        arrays = split.load(shard)
        scans = encode_levels(arrays, range(model.levels))
        out = model.run_levels(scans, logits=set(range(model.levels)))
        tdf = out[0].tdf
        vis = semantic_masks(tdf, arrays[key(0, "target_tdf")].astype(np.float32), arrays[key(0, "known")])["vis"]
        idx = np.flatnonzero(vis & (out[0].labels > 0))  # the voxels the head labels
        if len(idx) > VOXELS_PER_SCENE:
            idx = np.sort(rng.choice(idx, VOXELS_PER_SCENE, replace=False))
        feats.append(label_features(out[0].logits, [r.logits for r in out[1:]], tdf, scans[0], idx))
        targets.append(arrays[key(0, "target_labels")].ravel()[idx].astype(np.int64))
    return np.concatenate(feats), np.concatenate(targets)


def class_weights(targets: np.ndarray, power: float = WEIGHT_POWER) -> np.ndarray:
    """(12,) float32 weights: (voxels / class voxels) ** ``power``, mean 1 over the classes present, 0 for absent ones."""
    count = np.bincount(targets, minlength=NUM_CLASSES).astype(np.float64)
    w = np.where(count > 0, (count.sum() / np.maximum(count, 1)) ** power, 0.0)
    return (w / w[count > 0].mean()).astype(np.float32)


def train_head(features: np.ndarray, targets: np.ndarray, config=None, epochs: int = EPOCHS, batch: int = BATCH,
               seed: int = 0, progress: bool | None = None):
    """A :class:`~complete.network.labels.LabelHead` trained on ``features`` (N, F) and ``targets``
    (N,) with Adam and the weighted cross entropy; and the mean loss of each epoch."""
    import torch
    from tqdm import tqdm

    from complete.network.labels import LabelHead

    torch.manual_seed(seed)
    head = LabelHead(config)
    if features.shape[1] != head.config.features:
        raise InputError(f"label head: {features.shape[1]} features per voxel, its config reads {head.config.features}")
    x, y = torch.from_numpy(features), torch.from_numpy(targets)
    weight = torch.from_numpy(class_weights(targets))
    opt = torch.optim.Adam(head.parameters(), LR)
    gen = torch.Generator().manual_seed(seed)
    losses = []
    show = sys.stderr.isatty() if progress is None else progress
    for _ in tqdm(range(epochs), desc="label head: epochs", file=sys.stderr, disable=not show):
        order, total = torch.randperm(len(y), generator=gen), 0.0
        for i in range(0, len(order), batch):
            b = order[i:i + batch]
            loss = torch.nn.functional.cross_entropy(head(x[b]), y[b], weight=weight)
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(b)
        losses.append(total / len(y))
    return head.eval(), losses


def fit_label_head(weights, data, max_scenes: int | None = None, seed: int = 0, progress: bool | None = None) -> dict:
    """Train the label head of the weights in folder ``weights`` on the training splits ``data``
    (a folder or several; at most ``max_scenes`` scenes of each) and write it there
    (``labels.safetensors`` + ``labels.json``). The label rule fitted before it no longer applies:
    refit it (:func:`complete.training.calibrate.calibrate`). Returns the head's info record."""
    from complete.data.splits import read_split
    from complete.network.checkpoints import level_files, read_level_json, set_decode
    from complete.network.hierarchy import ScanComplete
    from complete.network.labels import head_files, save_head
    from reconstruct.runtime.outputs import check_outputs

    t0 = time.perf_counter()
    folders = [data] if isinstance(data, (str, Path)) else list(data)
    splits = [read_split(folder) for folder in folders]
    for split in splits:
        if split.manifest.get("split") != "train":
            raise InputError(f"{split.root}: is a {split.manifest.get('split')!r} split; the label head trains on "
                             f"training splits only")
    check_outputs(list(head_files(weights)) + [level_files(weights, 0)[1]], force=True)
    model = ScanComplete.load(weights)
    if model.first != 0 or model.levels != 3:
        raise InputError(f"{weights}: the label head reads 3 levels from level 0; these weights have levels "
                         f"{model.first}..{model.first + model.levels - 1}")
    parts, scenes = [], 0
    for split in splits:
        shards = split.shards[:max_scenes] if max_scenes else split.shards
        parts.append(collect_features(model, split, shards, seed=seed, progress=progress))
        scenes += len(shards)
    features, targets = (np.concatenate(p) for p in zip(*parts))
    head, losses = train_head(features, targets, seed=seed, progress=progress)
    info = {"data": [str(Path(f).resolve()) for f in folders], "seeds": [s.manifest.get("seed") for s in splits],
            "scenes": scenes, "voxels": int(len(targets)), "voxels_per_scene": VOXELS_PER_SCENE, "set": "vis",
            "epochs": len(losses), "loss": [round(v, 4) for v in losses], "batch": BATCH, "lr": LR,
            "class_weights": [round(float(w), 4) for w in class_weights(targets)], "weight_power": WEIGHT_POWER,
            "seed": seed, "wall_time_s": round(time.perf_counter() - t0, 1)}
    doc = read_level_json(level_files(weights, 0)[1])
    save_head(head, weights, info)
    if "decode" in doc:  # fitted on the level's own logits, not the head's
        set_decode(weights, 0, None)
    log.info("label head on %d visible voxels of %d scenes: loss %s (%.0f s)", len(targets), scenes,
             " -> ".join(f"{v:.3f}" for v in (losses[0], losses[-1])), info["wall_time_s"])
    return info
