"""Per-scan adaptation: the network fine-tuned, for a bounded time, on self-supervised pairs cut
from the scan being reconstructed, and nothing else (:mod:`complete.selfsup.pairs`).

The pairs' target is the scan's own fusion (all its frames); each input fuses a part of them. The
finest level (by default) is trained on crops of them against that target, on the voxels the scan
observed (its free space stays a negative), with the surface the input lacks weighted up. On the
voxels the scan never observed, the target is the unadapted network's own completion of the whole
scan, and its labels are the semantic target everywhere (``AdaptConfig.distill``): without that,
the pairs teach that what part of the frames missed is empty, and the network stops completing.
The coarser levels condition it with their predictions on each pair's input, as at inference.

Training stops before a step that would end past the deadline (the teacher's completion and the
pairs, at most half of it, count against it; at least one pair and one step are made); the model
it returns is a copy, the one passed in is left as it was. Everything stays in memory: an
interrupted adaptation leaves nothing behind.
"""
from __future__ import annotations

import copy
import logging
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch

from complete.data.datasets import RandomCrops
from complete.data.format import encode_scan, key
from complete.selfsup.pairs import PairConfig, SequenceFusion, make_pairs
from complete.training.loss import encode_targets, gain_weights, level_loss
from reconstruct.runtime.errors import InputError
from semantics.class_weights import class_weights

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class AdaptConfig:
    """How a scan adapts the network to itself."""

    seconds: float = 60.0
    """Wall-clock budget, pair making included."""
    level: int = 0
    """The level fine-tuned (0: the finest, whose prediction is meshed)."""
    lr: float = 3e-5
    """Adam's learning rate (constant)."""
    batch: int = 2
    """Crops per step."""
    crop: tuple[int, int, int] = (32, 64, 32)
    """Crop size, voxels (x, y, z; even)."""
    self_feed: float = 0.5
    """Share of each batch fed its own predictions as the earlier voxel groups."""
    gain_weight: float = 3.0
    """Weight of the surface that a pair's input lacks, in the TDF loss."""
    distill: float = 5.0
    """Weight, in the TDF loss, of the voxels the scan never observed, whose target is the
    unadapted network's completion of the whole scan; its labels are the semantic target
    everywhere. What the scan cannot teach stays where the weights before adaptation put it.
    0: those voxels are ignored and semantics are not trained (SG-NN's loss alone)."""
    pairs: PairConfig = field(default_factory=lambda: PairConfig(pairs=4))
    """How pairs are cut from the scan's frames."""
    seed: int = 0
    """Seed of the crops."""

    def __post_init__(self):
        if not self.seconds > 0:
            raise InputError(f"adaptation needs a positive number of seconds, got {self.seconds}")


@dataclass
class AdaptReport:
    """What an adaptation did."""

    steps: int = 0
    pairs: int = 0
    seconds_pairs: float = 0.0
    seconds_training: float = 0.0
    losses: list[float] = field(default_factory=list)  #: per step

    def as_dict(self) -> dict:
        first = float(np.mean(self.losses[:5])) if self.losses else None
        last = float(np.mean(self.losses[-5:])) if self.losses else None
        return {"steps": self.steps, "pairs": self.pairs, "seconds_pairs": round(self.seconds_pairs, 2),
                "seconds_training": round(self.seconds_training, 2), "loss_first": first, "loss_last": last}


def adapt(model, seq: SequenceFusion, config: AdaptConfig, progress: bool | None = None):
    """A copy of ``model`` (a :class:`complete.network.hierarchy.ScanComplete` from level 0) with
    level ``config.level`` fine-tuned on pairs of ``seq`` for at most ``config.seconds``; and the
    :class:`AdaptReport`."""
    from tqdm import tqdm

    start = time.perf_counter()
    deadline = start + config.seconds
    if not 0 <= config.level < model.levels:
        raise InputError(f"adaptation of level {config.level}: the model has levels 0..{model.levels - 1}")
    report = AdaptReport()
    level = config.level
    scenes, coarse = [], []
    teacher = None
    if config.distill > 0:  # the unadapted completion of the whole scan, the target where it saw nothing
        before = model.complete(seq.target).levels[level]
        teacher = {key(level, "teacher_tdf"): before.tdf.astype(np.float16),
                   key(level, "teacher_labels"): before.labels.astype(np.uint8)}
    for _, _, arrays, _ in make_pairs(seq, config.pairs):
        volumes = {k: v for k, v in arrays.items() if k.startswith(f"l{level}_")}
        volumes["labeled"] = np.bool_(teacher is not None)
        volumes.update(teacher or {})
        scenes.append(volumes)
        if level + 1 < model.levels:  # the coarser levels' prediction on this input, as inference makes it
            scans = [encode_scan(arrays[key(lv, "input_tsdf")], arrays[key(lv, "known")])
                     for lv in range(level + 1, model.levels)]
            chain = copy.copy(model)
            chain.nets, chain.first = model.nets[level + 1:], level + 1
            finest = chain.complete_levels(scans)[0]
            coarse.append((finest.tdf.astype(np.float16), finest.labels))
        report.pairs += 1
        per_pair = (time.perf_counter() - start) / report.pairs
        if time.perf_counter() + per_pair > start + 0.5 * config.seconds:
            break  # at most half the budget on pairs
    report.seconds_pairs = time.perf_counter() - start
    adapted = copy.copy(model)
    adapted.nets = list(model.nets)
    net = copy.deepcopy(model.nets[level]).float()
    for p in net.parameters():  # trained in plain fp32 (inference's memory format and precision are restored after)
        p.data = p.data.contiguous()
    net.train()
    device = next(net.parameters()).device
    optimizer = torch.optim.Adam([p for p in net.parameters() if p.requires_grad], lr=config.lr)
    weights = torch.from_numpy(class_weights()).to(device)
    crops = RandomCrops(scenes, level, config.crop, 10 ** 9, config.seed, coarse=coarse or None, object_bias=0.0,
                        coarsest=level + 1 >= model.levels)
    k = round(config.self_feed * config.batch)
    bar = tqdm(total=round(max(0.0, deadline - time.perf_counter())), desc="adapt", unit="s", file=sys.stderr,
               leave=False, disable=not sys.stderr.isatty() if progress is None else not progress)
    t_train = time.perf_counter()
    per_step = 0.0
    while report.steps == 0 or time.perf_counter() + per_step < deadline:  # a step that would overrun is not begun
        samples = [crops[report.steps * config.batch + j] for j in range(config.batch)]
        batch = {name: torch.stack([s[name] for s in samples]).to(device) for name in samples[0]}
        loss = _step(net, optimizer, batch, weights, k, config)
        report.losses.append(loss)
        report.steps += 1
        per_step = (time.perf_counter() - t_train) / report.steps
        bar.n = min(bar.total, round(time.perf_counter() - t_train))
        bar.refresh()
    bar.close()
    report.seconds_training = time.perf_counter() - t_train
    net.eval()
    adapted.nets[level] = model.numerics.prepare_module(net)
    log.info("adapted level %d on %d pairs of the scan: %d steps in %.1f s (pairs %.1f s)", level, report.pairs,
             report.steps, report.seconds_training, report.seconds_pairs)
    return adapted, report


def targets(batch: dict, gain_weight: float, distill: float) -> tuple:
    """A batch's (TDF target, labels, known mask, labelled flags, TDF-loss weights) for
    :func:`complete.training.loss.level_loss`: the scan's fusion where it observed, the surface
    the input lacks weighted ``gain_weight``; with a teacher in the batch, its TDF where the scan
    observed nothing (weighted ``distill``) and its labels everywhere, every voxel counted."""
    tdf, labels, known, labeled = batch["target_tdf"], batch["target_labels"], batch["target_known"], batch["labeled"]
    geo_weight = gain_weights(tdf, batch["input"], gain_weight)
    if "teacher_tdf" not in batch:
        return tdf, labels, known, labeled, geo_weight
    unseen = ~known
    base = geo_weight if geo_weight is not None else torch.ones_like(tdf[:, 0])
    return (torch.where(unseen[:, None], batch["teacher_tdf"][:, None], tdf), batch["teacher_labels"],
            torch.ones_like(known), torch.ones_like(labeled), torch.where(unseen, torch.full_like(base, distill), base))


def _step(net, optimizer, batch: dict, weights, k: int, config: AdaptConfig) -> float:
    """One step on a batch of pair crops (:func:`targets`): earlier groups fed the TDF target and
    the network's own classes (the first ``k`` samples: its own predictions entirely)."""
    coarse = batch.get("coarse")
    tdf, labels, known, labeled, geo_weight = targets(batch, config.gain_weight, config.distill)
    with torch.no_grad():
        own = net.own_predictions(batch["input"], coarse)
    prev = encode_targets(tdf, labels)
    prev[:, 1:] = own[:, 1:]
    prev[:k] = own[:k]
    out = net(batch["input"], coarse, prev)
    loss, _ = level_loss(net, out, tdf, labels, weights, 1.0, known, labeled, geo_weight)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()
    return float(loss.detach())


def scan_pairs(frames: Sequence, grids, fusion_config, bounds) -> SequenceFusion:
    """The scan itself as the pairs' source: its frames, and its fused grids as the target."""
    return SequenceFusion(frames, fusion_config, np.asarray(grids.world_from_aligned), grids, np.asarray(bounds))
