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
weights (the teacher's completion, the pairs, at most ``AdaptConfig.pairs_share`` of it, and the
checks count against it; at least one pair is made, and one step when nothing is checked), or
after ``AdaptConfig.steps`` steps; the model it returns is a copy, the one passed in is left as
it was. Everything stays in memory: an interrupted adaptation leaves nothing behind.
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
from complete.data.format import CROP_SIZES, key, level_members
from complete.network.numerics import Numerics
from complete.selfsup.pairs import PairConfig, SequenceFusion, fuse_subset, make_pairs, subset
from complete.training.loop import TrainedLevel, batch_targets, coarse_prediction, train_step
from reconstruct.runtime.errors import InputError
from semantics.class_weights import class_weights

log = logging.getLogger(__name__)

#: Crops the training stream indexes: more than any budget draws (:class:`RandomCrops` is a pure
#: function of the sample index, so the length only bounds it).
CROP_STREAM = 10 ** 9


@dataclass(frozen=True)
class AdaptConfig:
    """How a scan adapts the network to itself."""

    seconds: float = 60.0
    """Wall-clock budget, pair making included."""
    steps: int | None = None
    """Most training steps (None: the time budget alone). With a count, the weights are checked
    every ``check_every`` of the steps and after the last, so that while the time budget lasts
    what adaptation does does not depend on the machine's speed."""
    level: int = 0
    """The level fine-tuned (0: the finest, whose prediction is meshed)."""
    lr: float = 3e-5
    """Adam's learning rate (constant)."""
    batch: int = 2
    """Crops per step."""
    crop: tuple[int, int, int] = CROP_SIZES[0]
    """Crop size, voxels (x, y, z; even)."""
    object_bias: float = 0.0
    """Share of the crops redrawn until they hold a non-structural object (the pairs' labels are
    empty, so none is redrawn)."""
    self_feed: float = 0.5
    """Share of each batch fed its own predictions as the earlier voxel groups."""
    gain_weight: float = 3.0
    """Weight of the surface that a pair's input lacks, in the TDF loss."""
    semantic_weight: float = 1.0
    """Weight of the semantic cross entropy beside the TDF loss."""
    distill: float = 5.0
    """Weight, in the TDF loss, of the voxels the scan never observed, whose target is the
    unadapted network's completion of the whole scan; its labels are the semantic target
    everywhere. What the scan cannot teach stays where the weights before adaptation put it.
    0: those voxels are ignored and semantics are not trained (SG-NN's loss alone)."""
    pairs: PairConfig = field(default_factory=lambda: PairConfig(pairs=4))
    """How pairs are cut from the scan's frames."""
    pairs_share: float = 0.5
    """Most share of the budget spent on the teacher's completion and the pairs (at least one pair
    is made)."""
    validate: int = 2
    """Held-out pairs that choose the weights returned (:class:`Validation`): the weights at each
    check, the unadapted ones first, are scored on them, and the best is kept if it beats the
    unadapted ones by ``min_gain``. 0: the weights of the last step are returned, unchecked."""
    validate_keep: float = 0.5
    """Share of the scan's frames in a held-out pair's input."""
    validate_segments: int = 2
    """Contiguous runs of the trajectory that a held-out pair's input fuses."""
    check_every: float = 0.125
    """Share of the budget (of ``steps``, when given) between two checks of the weights."""
    check_spacing: float = 2.0
    """Two checks are at least this many times a check's seconds apart (checking then takes at
    most a third of the training time)."""
    last_check_steps: float = 2.0
    """The weights are checked when fewer than this many steps and a check fit before the
    deadline, so that the last weights trained are checked."""
    step_smoothing: float = 0.2
    """Weight of the last step in the running estimate of a step's seconds, which says whether
    another step and its check fit before the deadline."""
    min_gain: float = 0.02
    """How much better than the unadapted weights (F-score on the held-out pairs, 0-1) the best
    check must score to be returned: the score of a few held-out pairs is noisy."""
    seed: int = 0
    """Seed of the crops."""

    def __post_init__(self):
        if not self.seconds > 0:
            raise InputError(f"adaptation needs a positive number of seconds, got {self.seconds}")
        if self.steps is not None and self.steps < 1:
            raise InputError(f"adaptation needs at least one step, or steps None (the time budget alone); got "
                             f"{self.steps}")
        if self.validate < 0 or not 0 < self.validate_keep < 1 or not self.check_every > 0:
            raise InputError(f"validate must be >= 0, validate_keep in (0, 1) and check_every > 0; got "
                             f"{self.validate}, {self.validate_keep} and {self.check_every}")
        if not 0 < self.pairs_share <= 1:
            raise InputError(f"pairs_share must be in (0, 1], got {self.pairs_share}")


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
    (:func:`complete.meshing.mesh_completion` with ``completion`` and ``mesh``), and scores the
    F-score at 5 cm of that mesh against the mesh of the whole scan's fusion, averaged over the
    pairs. The reference cannot
    confirm surface that the whole scan did not observe, as the user's complete room would: the
    score rewards completed surface where the scan saw it, and punishes it where the scan saw
    something else."""

    FIRST_PAIR = 1000  #: held-out pairs are subsets FIRST_PAIR, FIRST_PAIR + 1, ... of the scan

    def __init__(self, seq: SequenceFusion, config: AdaptConfig, completion=None, mesh=None):
        from complete.evaluation.scoring import surface_samples
        from reconstruct.distance import MeshDistance
        from viz.mesh import extract_mesh

        self.completion, self.mesh = completion, mesh
        held_out = replace(config.pairs, keep=config.validate_keep, segments=config.validate_segments)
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
        from complete.meshing import mesh_completion

        if self.to_reference is None:  # the scan has no fused surface: nothing can be confirmed
            return 0.0
        scores = []
        for grids in self.inputs:
            _, mesh = mesh_completion(model.complete(grids), self.completion, self.mesh)
            sums = mesh_sums(mesh.vertices, mesh.faces, lambda points: self.to_reference(points)[0],
                             self.reference_points, self.bounds)
            scores.append(sums.metrics()["fscore"])
        return float(np.mean(scores))


def adapt(model, seq: SequenceFusion, config: AdaptConfig, completion=None, mesh=None,
          progress: bool | None = None):
    """A copy of ``model`` (a :class:`complete.network.hierarchy.ScanComplete` from level 0) with
    level ``config.level`` fine-tuned on pairs of ``seq`` for at most ``config.seconds``; and the
    :class:`AdaptReport`. With ``config.validate`` held-out pairs, the weights returned are those
    of the check that scored best on them (:class:`Validation`, whose completions are restrained
    and meshed by ``completion``, a :class:`complete.config.CompletionConfig`, and ``mesh``, a
    :class:`viz.mesh.MeshConfig`, as the caller will): the unadapted ones when no step improved
    on them."""
    from tqdm import tqdm

    start = time.perf_counter()
    deadline = start + config.seconds
    if not 0 <= config.level < model.levels:
        raise InputError(f"adaptation of level {config.level}: the model has levels 0..{model.levels - 1}")
    report = AdaptReport()
    level = config.level
    scenes, coarse = [], []
    teacher = None
    chain = None  # the coarser levels, which condition the adapted one
    if level + 1 < model.levels:
        chain = copy.copy(model)
        chain.nets, chain.first = model.nets[level + 1:], level + 1
    if config.distill > 0:  # the unadapted completion of the whole scan, the target where it saw nothing
        before = model.complete(seq.target).levels[level]
        teacher = {key(level, "teacher_tdf"): before.tdf.astype(np.float16),
                   key(level, "teacher_labels"): before.labels.astype(np.uint8)}
        report.labels = before.labels.astype(np.uint8)
    for _, _, arrays, _ in make_pairs(seq, config.pairs):
        volumes = level_members(arrays, level)
        volumes["labeled"] = np.bool_(teacher is not None)
        volumes.update(teacher or {})
        scenes.append(volumes)
        if chain is not None:  # the coarser levels' prediction on this input, as inference makes it
            coarse.append(coarse_prediction(chain, arrays))
        report.pairs += 1
        per_pair = (time.perf_counter() - start) / report.pairs
        if time.perf_counter() + per_pair > start + config.pairs_share * config.seconds:
            break
    report.seconds_pairs = time.perf_counter() - start
    validation, best = None, None
    check_cost = 0.0  # one check's seconds
    if config.validate > 0:
        t = time.perf_counter()
        validation = Validation(seq, config, completion, mesh)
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
    trained = TrainedLevel(net, net, optimizer, Numerics("fp32"), None)
    weights = torch.from_numpy(class_weights()).to(device)
    crops = RandomCrops(scenes, level, config.crop, CROP_STREAM, config.seed, coarse=coarse or None,
                        object_bias=config.object_bias, coarsest=chain is None)
    bar = tqdm(total=round(max(0.0, deadline - time.perf_counter())), desc="adapt", unit="s", file=sys.stderr,
               leave=False, disable=not sys.stderr.isatty() if progress is None else not progress)
    t_train = time.perf_counter()
    every = max(config.check_every * config.seconds, config.check_spacing * check_cost)
    every_steps = max(1, round(config.check_every * config.steps)) if config.steps is not None else None
    last_check, per_step = t_train, 0.0
    # a step that would overrun is not begun, nor one that leaves no time to check the weights it makes;
    # without checks, one step is made whatever the budget
    while (config.steps is None or report.steps < config.steps) and (
            (report.steps == 0 and validation is None) or time.perf_counter() + per_step + check_cost < deadline):
        t = time.perf_counter()
        samples = [crops[report.steps * config.batch + j] for j in range(config.batch)]
        batch = {name: torch.stack([s[name] for s in samples]).to(device) for name in samples[0]}
        loss = _step(trained, batch, weights, device, config)
        report.losses.append(loss)
        report.steps += 1
        seconds = time.perf_counter() - t
        a = config.step_smoothing if report.steps > 1 else 1.0
        per_step = (1 - a) * per_step + a * seconds
        now = time.perf_counter()
        last_chance = now + config.last_check_steps * per_step + check_cost >= deadline
        if every_steps is None:
            due = now - last_check >= every
        else:
            due = report.steps % every_steps == 0 or report.steps == config.steps
        if validation is not None and (due or last_chance):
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
    stays. Returned as it was when the unadapted weights were kept, or without a teacher."""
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
    tdf, labels, known, labeled, geo_weight = batch_targets(batch, gain_weight)
    if "teacher_tdf" not in batch:
        return tdf, labels, known, labeled, geo_weight
    unseen = ~known
    base = geo_weight if geo_weight is not None else torch.ones_like(tdf[:, 0])
    return (torch.where(unseen[:, None], batch["teacher_tdf"][:, None], tdf), batch["teacher_labels"],
            torch.ones_like(known), torch.ones_like(labeled), torch.where(unseen, torch.full_like(base, distill), base))


def _step(trained: TrainedLevel, batch: dict, weights, device, config: AdaptConfig) -> float:
    """One step on a batch of pair crops, as training takes one
    (:func:`complete.training.loop.train_step`), against :func:`targets`: the earlier groups are
    fed the TDF target and the network's own classes (the first ``self_feed`` share of the batch:
    its own predictions entirely). Returns the loss."""
    step = train_step(config, trained, batch, weights, device, config.lr,
                      targets=targets(batch, config.gain_weight, config.distill), own_classes="all")
    return step["loss"]


def scan_pairs(frames: Sequence, grids, fusion_config, bounds) -> SequenceFusion:
    """The scan itself as the pairs' source: its frames, and its fused grids as the target."""
    return SequenceFusion(frames, fusion_config, np.asarray(grids.world_from_aligned), grids, np.asarray(bounds))
