"""Per-scan adaptation: the network fine-tuned, for a bounded time, on self-supervised pairs cut
from the scan being reconstructed, and nothing else (:mod:`complete.selfsup.pairs`).

The pairs' target is the scan's own fusion (all its frames); each input fuses a part of them. The
finest level (by default) is trained on crops of them against that target, on the voxels the scan
observed (its free space stays a negative), with the surface the input lacks weighted up. On the
voxels the scan never observed, the target is the unadapted network's own completion of the whole
scan, and its labels are the semantic target everywhere (``AdaptConfig.distill``): without that,
the pairs teach that what part of the frames missed is empty, and the network stops completing.
The completion with the adapted weights keeps the unadapted labels (:func:`keep_labels`).
The coarser levels condition it with their predictions on each pair's input, as at inference.

Which weights come back is decided on the scan too (``AdaptConfig.validate``): a few held-out
pairs, each fusing half of the frames, are completed by the unadapted weights and by the weights
at regular checks during training, and scored against the whole scan's fused mesh (F-score at 5 cm,
restrained and meshed as the pipeline does); the best scoring are returned, the unadapted ones
unless a check beat them clearly (``AdaptConfig.min_gain``). Longer training is then never chosen
for its own sake.

Training stops before a step that would end past the deadline, leaving time for the check of its
weights (the teacher's completion, the pairs, at most half of it, and the checks count against
it; at least one pair is made, and one step when nothing is checked); the model it returns is a
copy, the one passed in is left as it was. Everything stays in memory: an
interrupted adaptation leaves nothing behind.
"""
from __future__ import annotations

import copy
import logging
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import torch

from complete.data.datasets import RandomCrops
from complete.data.format import encode_scan, key
from complete.selfsup.pairs import PairConfig, SequenceFusion, fuse_subset, make_pairs, subset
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
    validate: int = 2
    """Held-out pairs that choose the weights returned (:class:`Validation`): the weights at each
    check, the unadapted ones first, are scored on them, and the best is kept if it beats the
    unadapted ones by ``min_gain``. 0: the weights of the last step are returned, unchecked."""
    validate_keep: float = 0.5
    """Share of the scan's frames in a held-out pair's input (two runs of the trajectory)."""
    check_every: float = 0.125
    """Share of the budget between two checks of the weights (at least twice a check's seconds)."""
    min_gain: float = 0.02
    """How much better than the unadapted weights (F-score on the held-out pairs, 0-1) the best
    check must score to be returned. The score is noisy: on the HoloLens room, checks 1-2 points
    above the unadapted weights completed the scan worse, those 4 or more points above better."""
    seed: int = 0
    """Seed of the crops."""

    def __post_init__(self):
        if not self.seconds > 0:
            raise InputError(f"adaptation needs a positive number of seconds, got {self.seconds}")
        if self.validate < 0 or not 0 < self.validate_keep < 1 or not self.check_every > 0:
            raise InputError(f"validate must be >= 0, validate_keep in (0, 1) and check_every > 0; got "
                             f"{self.validate}, {self.validate_keep} and {self.check_every}")


@dataclass
class AdaptReport:
    """What an adaptation did."""

    steps: int = 0
    pairs: int = 0
    seconds_pairs: float = 0.0
    seconds_training: float = 0.0
    losses: list[float] = field(default_factory=list)  #: per step
    checks: list[dict] = field(default_factory=list)  #: per check of the weights: step, F-score on the held-out pairs
    chosen_step: int | None = None  #: the step whose weights were returned (0: the unadapted ones)
    seconds_checks: float = 0.0
    #: (X, Y, Z) uint8: the unadapted weights' labels of the scan at the adapted level (the teacher's),
    #: which :func:`keep_labels` gives the adapted completion; None without a teacher
    labels: np.ndarray | None = field(default=None, repr=False)

    def as_dict(self) -> dict:
        first = float(np.mean(self.losses[:5])) if self.losses else None
        last = float(np.mean(self.losses[-5:])) if self.losses else None
        out = {"steps": self.steps, "pairs": self.pairs, "seconds_pairs": round(self.seconds_pairs, 2),
               "seconds_training": round(self.seconds_training, 2), "loss_first": first, "loss_last": last}
        if self.checks:
            out.update(checks=self.checks, chosen_step=self.chosen_step, seconds_checks=round(self.seconds_checks, 2))
        return out


class Validation:
    """Held-out pairs of the scan, which say which weights complete it best.

    Each input fuses ``AdaptConfig.validate_keep`` of the scan's frames (pairs of indices the
    training pairs never use); a set of weights completes it as the pipeline completes a scan
    (``restraint``, then the mesh of ``mesh_config``), and scores the F-score at 5 cm of that mesh
    against the mesh of the whole scan's fusion, averaged over the pairs. The reference cannot
    confirm surface that the whole scan did not observe, as the user's complete room would: the
    score rewards completed surface where the scan saw it, and punishes it where the scan saw
    something else."""

    FIRST_PAIR = 1000  #: held-out pairs are subsets FIRST_PAIR, FIRST_PAIR + 1, ... of the scan

    def __init__(self, seq: SequenceFusion, config: AdaptConfig, restraint=None, mesh_config=None):
        from complete.evaluation.scoring import surface_samples
        from reconstruct.distance import MeshDistance
        from viz.mesh import extract_mesh

        self.restraint, self.mesh_config = restraint, mesh_config
        held_out = replace(config.pairs, keep=config.validate_keep, segments=2)
        self.inputs = [fuse_subset(seq, subset(len(seq.frames), held_out, self.FIRST_PAIR + k))
                       for k in range(config.validate)]
        reference = extract_mesh(seq.target.levels[0])
        lo, hi = (reference.bounds if len(reference.faces) else (np.zeros(3), np.zeros(3)))
        self.bounds = np.stack([lo - 0.05, hi + 0.05])
        self.reference_points = surface_samples(reference.vertices, reference.faces, self.bounds, seed=1)
        self.to_reference = MeshDistance(reference.vertices, reference.faces) if len(reference.faces) else None

    def score(self, model) -> float:
        """The mean F-score at 5 cm of ``model``'s completions of the held-out inputs."""
        from complete.evaluation.scoring import mesh_sums
        from complete.restraint import RestraintConfig, restrain
        from viz.mesh import extract_completion_mesh

        if self.to_reference is None:  # the scan has no fused surface: nothing can be confirmed
            return 0.0
        scores = []
        for grids in self.inputs:
            completion = restrain(model.complete(grids), self.restraint or RestraintConfig())
            mesh = extract_completion_mesh(completion, self.mesh_config)
            sums = mesh_sums(mesh.vertices, mesh.faces, lambda points: self.to_reference(points)[0],
                             self.reference_points, self.bounds)
            scores.append(sums.metrics()["fscore"])
        return float(np.mean(scores))


def adapt(model, seq: SequenceFusion, config: AdaptConfig, progress: bool | None = None, restraint=None,
          mesh_config=None):
    """A copy of ``model`` (a :class:`complete.network.hierarchy.ScanComplete` from level 0) with
    level ``config.level`` fine-tuned on pairs of ``seq`` for at most ``config.seconds``; and the
    :class:`AdaptReport`. With ``config.validate`` held-out pairs, the weights returned are those
    of the check that scored best on them (:class:`Validation`, whose completions are restrained
    by ``restraint`` and meshed by ``mesh_config``, as the caller will): the unadapted ones when no
    step improved on them."""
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
        report.labels = before.labels.astype(np.uint8)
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
    validation, best = None, None
    check_cost = 0.0  # one check's seconds
    if config.validate > 0:
        t = time.perf_counter()
        validation = Validation(seq, config, restraint, mesh_config)
        t_score = time.perf_counter()
        unadapted = validation.score(model)
        best = (unadapted, 0, None)  # (score, step, weights) of the best check after training
        report.checks.append({"step": 0, "fscore": round(unadapted, 4)})
        check_cost = time.perf_counter() - t_score
        report.seconds_checks += time.perf_counter() - t
    first_check = report.seconds_checks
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
    every = max(config.check_every * config.seconds, 2 * check_cost)  # checks take at most a third of the time
    last_check, per_step = t_train, 0.0
    # a step that would overrun is not begun, nor one that leaves no time to check the weights it makes;
    # without checks, one step is made whatever the budget
    while (report.steps == 0 and validation is None) or time.perf_counter() + per_step + check_cost < deadline:
        t = time.perf_counter()
        samples = [crops[report.steps * config.batch + j] for j in range(config.batch)]
        batch = {name: torch.stack([s[name] for s in samples]).to(device) for name in samples[0]}
        loss = _step(net, optimizer, batch, weights, k, config)
        report.losses.append(loss)
        report.steps += 1
        per_step = 0.8 * per_step + 0.2 * (time.perf_counter() - t) if report.steps > 1 else time.perf_counter() - t
        now = time.perf_counter()
        last_chance = now + 2 * per_step + check_cost >= deadline
        if validation is not None and (now - last_check >= every or last_chance):
            t = time.perf_counter()
            score = validation.score(_with_level(model, level, copy.deepcopy(net).eval()))
            report.checks.append({"step": report.steps, "fscore": round(score, 4)})
            if best[2] is None or score > best[0]:  # the best adapted weights
                best = (score, report.steps, copy.deepcopy(net.state_dict()))
            check_cost = max(check_cost, time.perf_counter() - t)
            report.seconds_checks += time.perf_counter() - t
            last_check = time.perf_counter()
        bar.n = min(bar.total, round(time.perf_counter() - t_train))
        bar.refresh()
    bar.close()
    report.seconds_training = time.perf_counter() - t_train - (report.seconds_checks - first_check)
    if validation is not None:
        score, step, state = best
        if state is None or score < unadapted + config.min_gain:
            report.chosen_step = 0
            log.info("adaptation: no check scored %.2f above the unadapted weights on the held-out pairs (F %.3f, "
                     "best %.3f); completing with those", config.min_gain, unadapted, score)
            return _with_level(model, level), report
        report.chosen_step = step
        net.load_state_dict(state)
    adapted = _with_level(model, level, net.eval())
    log.info("adapted level %d on %d pairs of the scan: %d steps in %.1f s (pairs %.1f s); weights of step %s",
             level, report.pairs, report.steps, report.seconds_training, report.seconds_pairs,
             report.chosen_step if report.chosen_step is not None else report.steps)
    return adapted, report


def keep_labels(completion, report: AdaptReport):
    """The adapted ``completion`` of the scan with the unadapted weights' labels wherever they
    name a class (the adapted ones only where those are empty): pairs carry no labels, so what
    adaptation changes in them is not learned from the scan, and what the procedural data taught
    stays (on the HoloLens room adaptation turned a sofa's furniture into objects). Returned as
    it was when the unadapted weights were kept, or without a teacher."""
    if report.labels is None or report.chosen_step == 0 or report.labels.shape != completion.labels.shape:
        return completion
    labels = np.where(report.labels > 0, report.labels, completion.labels).astype(completion.labels.dtype)
    levels = completion.levels
    if levels:
        levels = (replace(levels[0], labels=labels),) + tuple(levels[1:])
    return replace(completion, labels=labels, levels=levels)


def _with_level(model, level: int, net=None):
    """A copy of ``model`` whose level ``level`` is ``net`` prepared for inference (its own when
    None); the other levels are shared."""
    out = copy.copy(model)
    out.nets = list(model.nets)
    if net is not None:
        out.nets[level] = model.numerics.prepare_module(net)
    return out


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
