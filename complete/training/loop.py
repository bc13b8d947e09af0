"""Training one hierarchy level, and a recipe's levels in order.

A run folder holds a whole hierarchy: level ``L`` trains into ``RUN/levelL/`` (``checkpoint.pt``,
``log.csv``, ``config.json``) and finishes by writing its weights ``RUN/levelL.safetensors`` +
``RUN/levelL.json``, so that ``ScanComplete.load(RUN)`` loads every level trained there. Train
the coarsest level first: a finer level is conditioned on the coarser levels' *predictions*
("pred. train", Dai et al. 2018), which it computes once at its start by running the coarser
levels' weights (``coarse``, by default ``RUN`` itself) over every whole training and validation
scene, so each prediction has its full spatial context. :func:`train_recipe` does that for a
named recipe (:mod:`complete.training.recipes`) and fits its label rule.

* Crops: :class:`complete.data.datasets.RandomCrops` at random places of the whole training
  scenes, with the paper's height jitter of 0-0.1875 m, a pure function of (seed, sample index),
  so a resumed run sees the same crops as an uninterrupted one. The earlier voxel groups are fed
  the ground truth (or, for ``self_feed`` of each batch, the network's own predictions), and all
  8 groups train in one pass.
* Loss: :mod:`complete.training.loss`.
* Adam, learning rate 1e-3 decayed exponentially to 1e-4 over the run.
* Validation every ``val_every`` steps on the validation split's crops, through the real
  autoregressive inference (8 passes): TDF L1 on the whole crop and on its unknown space, the
  same for the uncompleted input, and the class-average semantic accuracy on target surface.
* Checkpoints every ``checkpoint_every`` steps and at the end; ``resume`` continues from the
  last one exactly (model, optimizer, step; the crops follow from the step).
* Numerics: see :mod:`complete.network.numerics` (detected at run time); CUDA with mixed precision.
* Distributed: ``torchrun --nproc-per-node K $(which sc-train) ...`` trains with
  DistributedDataParallel (gloo on CPU, NCCL on GPUs); each process draws its own crops, rank 0
  validates and writes.
"""
from __future__ import annotations

import csv
import hashlib
import json
import logging
import os
import sys
import time
from dataclasses import MISSING, asdict, dataclass, fields
from pathlib import Path

import numpy as np
import torch

from complete.data.datasets import CropDataset, RandomCrops, SceneDataset
from complete.data.format import TRUNCATION, encode_levels, key
from complete.data.splits import crop_size, load_shard, read_manifest
from complete.evaluation.metrics import L1Pool, input_tdf
from complete.network.checkpoints import level_files, load_checkpoint, load_level, save_checkpoint, save_level
from complete.network.level import LevelConfig, LevelNet, count_parameters
from complete.network.numerics import Numerics, choose_numerics
from complete.training.config import RUN_ONLY, TrainConfig
from complete.training.loss import encode_targets, gain_weights, level_loss
from complete.training.recipes import Recipe, level_settings
from reconstruct.runtime.errors import CheckpointError, SettingError
from reconstruct.runtime.outputs import check_outputs, write_json
from semantics.class_weights import class_weights
from semantics.labels import SURFACE_VOXELS

log = logging.getLogger(__name__)

LOG_FIELDS = ("step", "lr", "loss", "geo", "sem", "val_l1", "val_l1_unknown", "input_l1", "input_l1_unknown",
              "val_sem_acc", "seconds")


# -- data ------------------------------------------------------------------------------------------
def _split_folder(cfg: TrainConfig, split: str) -> Path:
    root = Path(cfg.data)
    if split == "val" and cfg.val is not None:
        return Path(cfg.val)
    if (root / split / "manifest.json").exists():
        return root / split
    if split == "train" and (root / "manifest.json").exists():
        return root
    raise SettingError(f"{root}: expected sc-datagen folders {root / split} (or {{}} for validation)", "val")


def _mix_folder(cfg: TrainConfig) -> Path | None:
    """The split mixed into the training data (``mix``, default ``DATA/mix``), or None
    (``mix_share`` 0)."""
    if not cfg.mix_share:
        return None
    if not 0 < cfg.mix_share < 1:
        raise SettingError(f"{{}} must be in [0, 1), got {cfg.mix_share}", "mix_share")
    root = Path(cfg.mix) if cfg.mix is not None else Path(cfg.data) / "mix"
    folder = root / "train" if (root / "train" / "manifest.json").exists() else root
    if not (folder / "manifest.json").exists():
        raise SettingError(f"{root}: expected the sc-datagen split mixed into {cfg.mix_share:.0%} of the crops (make "
                           "data), found no manifest.json; give another with {}, or {} 0", "mix", "mix_share")
    return folder


def _share_keys(scenes: list[dict], level: int) -> None:
    """Give every scene the complete scan's known mask where some have one: a scene with the
    paper's target knows every voxel."""
    k = key(level, "target_known")
    if any(k in s for s in scenes):
        for s in scenes:
            if k not in s:
                s[k] = np.ones(s[key(level, "target_tdf")].shape, bool)


def load_scenes(folder: Path, level: int, max_scenes: int | None = None,
                with_coarser: int = 0) -> tuple[list[dict], list[str]]:
    """The whole-scene arrays of ``level`` (and the input volumes of the next ``with_coarser``
    coarser levels) of every scene in ``folder``, in memory, and their shard names."""
    ds = SceneDataset(folder)
    n = len(ds) if max_scenes is None else min(len(ds), max_scenes)
    scenes = []
    for i in range(n):
        arrays = ds.volumes(i, level)
        arrays["labeled"] = np.bool_(ds.manifest["shards"][i].get("labels", True))  # a real scan's pair: False
        if with_coarser:
            keys = [key(lv, k) for lv in range(level + 1, level + 1 + with_coarser) for k in ("input_tsdf", "known")]
            arrays.update(load_shard(ds.root / ds.shards[i], keys))
        scenes.append(arrays)
    return scenes, ds.shards[:n]


def full_height_crop(size, scenes: list[dict], level: int) -> tuple[int, int, int]:
    """The crop ``size``'s footprint (x, z), as tall as the tallest of ``scenes`` at ``level``
    (rounded up to even), so that every crop holds a scene's floor, ceiling and the space above.
    The data's 3 m crops (Dai et al. 2018) stop below the top of the scenes' grids at 4.7 cm: a
    network trained on them never sees the unobserved space over a ceiling."""
    height = max(int(s[key(level, "known")].shape[1]) for s in scenes)
    return int(size[0]), height + height % 2, int(size[2])


def coarse_prediction(chain, arrays: dict) -> tuple[np.ndarray, np.ndarray]:
    """The prediction of ``chain`` (a :class:`complete.network.hierarchy.ScanComplete` of the
    levels coarser than the one it conditions) at its finest level over a whole scene's
    ``arrays``, as the conditioned level reads it: (X, Y, Z) float16 TDF and uint8 labels."""
    finest = chain.complete_levels(encode_levels(arrays, range(chain.first, chain.first + chain.levels)))[0]
    return finest.tdf.astype(np.float16), finest.labels


def coarse_predictions(chain, scenes: list[dict], level: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """The coarser levels' prediction at level ``level + 1`` over each whole scene."""
    from tqdm import tqdm

    return [coarse_prediction(chain, arrays)
            for arrays in tqdm(scenes, desc=f"coarse predictions for level {level}", file=sys.stderr, leave=False,
                               disable=not sys.stderr.isatty())]


def _coarse_cache(cfg: TrainConfig, run_dir: Path, split: str, chain, scenes, names):
    """Coarse predictions of a split, cached in the run folder (they depend on the coarse weights)."""
    from reconstruct.runtime.outputs import write_npz

    path = run_dir / f"coarse-{split}.npz"
    digests = [hashlib.sha256(level_files(chain.source, lv)[0].read_bytes()).hexdigest()[:16]
               for lv in range(chain.first, chain.first + chain.levels)]
    stamp = json.dumps({"coarse": str(chain.source), "weights": digests, "scenes": names}, sort_keys=True)
    if path.exists():
        with np.load(path) as data:
            if str(data["stamp"]) == stamp:
                return [(data[f"tdf{i}"], data[f"labels{i}"]) for i in range(len(names))]
    preds = coarse_predictions(chain, scenes, cfg.level)
    arrays = {"stamp": np.array(stamp)}
    for i, (t, lab) in enumerate(preds):
        arrays[f"tdf{i}"], arrays[f"labels{i}"] = t, lab
    write_npz(arrays, path)
    return preds


@dataclass
class TrainingData:
    """What one level's run trains and validates on."""

    crops: RandomCrops  #: the training crops, indexed by sample
    val_samples: list[dict]  #: the validation crops, in memory
    size: tuple[int, int, int]  #: crop size, voxels
    scenes: int  #: training scenes
    train_dir: Path
    manifest: dict  #: the training split's manifest
    mix: dict | None = None  #: the split mixed in: folder, seed, scenes, share; None when none is


def load_data(cfg: TrainConfig, config: LevelConfig, run_dir: Path, device, world: int) -> TrainingData:
    """The training scenes in memory, their crops, the validation crops and, for a conditioned
    level, the coarser levels' predictions over both (cached in ``run_dir``)."""
    t0 = time.perf_counter()
    train_dir, val_dir = _split_folder(cfg, "train"), _split_folder(cfg, "val")
    manifest = read_manifest(train_dir)
    scenes, names = load_scenes(train_dir, cfg.level, cfg.max_scenes)
    mix_dir, weights, mixed = _mix_folder(cfg), None, []
    if mix_dir is not None:
        mixed, mix_names = load_scenes(mix_dir, cfg.level, cfg.max_scenes)
        _share_keys(scenes + mixed, cfg.level)
        weights = ([(1 - cfg.mix_share) / len(scenes)] * len(scenes) + [cfg.mix_share / len(mixed)] * len(mixed))
        log.info("level %d: %d scenes of %s mixed in for %.0f%% of the crops", cfg.level, len(mixed), mix_dir,
                 100 * cfg.mix_share)
    size = tuple(cfg.crop) if cfg.crop else crop_size(manifest, cfg.level)
    if cfg.full_height:
        size = full_height_crop(size, scenes + mixed, cfg.level)
    val_ds = CropDataset(val_dir, cfg.level)
    coarse_train = None
    if config.coarse:
        from complete.network.hierarchy import ScanComplete

        coarse_dir = Path(cfg.coarse) if cfg.coarse else Path(cfg.out)
        chain = ScanComplete.load(coarse_dir, device=device, levels=list(range(cfg.level + 1, cfg.levels)),
                                  numerics="fp32" if device.type == "cpu" else "auto")
        full, _ = load_scenes(train_dir, cfg.level + 1, cfg.max_scenes, with_coarser=cfg.levels - cfg.level - 2)
        coarse_train = _coarse_cache(cfg, run_dir, "train", chain, full, names)
        del full
        if mix_dir is not None:
            full, _ = load_scenes(mix_dir, cfg.level + 1, cfg.max_scenes, with_coarser=cfg.levels - cfg.level - 2)
            coarse_train = coarse_train + _coarse_cache(cfg, run_dir, "mix", chain, full, mix_names)
            del full
        vscenes, vnames = load_scenes(val_dir, cfg.level + 1, None, with_coarser=cfg.levels - cfg.level - 2)
        val_ds.coarse = dict(zip(vnames, _coarse_cache(cfg, run_dir, "val", chain, vscenes, vnames)))
        del vscenes
    val_samples = [val_ds[i] for i in range(min(cfg.val_crops, len(val_ds)))]
    log.info("level %d: %d training scenes, %d validation crops, loaded in %.1f s", cfg.level, len(scenes),
             len(val_samples), time.perf_counter() - t0)
    crops = RandomCrops(scenes + mixed, cfg.level, size,
                        cfg.steps * cfg.batch * world, cfg.seed, coarse=coarse_train, jitter_m=cfg.jitter_m,
                        object_bias=cfg.object_bias, coarsest=not config.coarse, scene_weights=weights)
    mix = None if mix_dir is None else {"folder": str(mix_dir), "seed": read_manifest(mix_dir).get("seed"),
                                        "scenes": len(mixed), "share": cfg.mix_share}
    return TrainingData(crops, val_samples, size, len(scenes), train_dir, manifest, mix)


def learning_rate(cfg: TrainConfig, step: int) -> float:
    """Exponential decay from ``lr`` at step 0 to ``lr_final`` at the last step."""
    return cfg.lr * (cfg.lr_final / cfg.lr) ** (step / max(1, cfg.steps))


# -- validation --------------------------------------------------------------------------------------
def validate(net: LevelNet, samples: list[dict], device, numerics: Numerics) -> dict:
    """Autoregressive inference on validation crops: L1 (entire, unknown) of the prediction and of
    the uncompleted input (on the voxels the target knows, for the complete scan's targets), and the
    class-average semantic accuracy on target surface."""
    from complete.network.hierarchy import LevelRunner
    from semantics.metrics import confusion, summary

    runner = LevelRunner(net, device, numerics, max_memory=None)
    ours, base = L1Pool(), L1Pool()
    conf = 0
    net.eval()
    for s in samples:
        scan = s["input"].numpy()
        coarse = None
        if net.coarse is not None:
            c = s["coarse"].numpy()
            coarse = (c[0] * TRUNCATION, c[1:].argmax(0).astype(np.uint8))
        result = runner.run(scan, coarse)
        tdf, labels = result.tdf, result.labels
        target, tlab = s["target_tdf"].numpy()[0], s["target_labels"].numpy()
        conf = conf + confusion(labels, tlab, target < SURFACE_VOXELS)
        known = scan[1] > 0.5
        base_tdf = input_tdf(scan[0] * TRUNCATION, known)
        if "target_known" in s:  # the complete scan's target: scored where it knows the answer
            scored = s["target_known"].numpy().astype(bool)
            tdf, target, known, base_tdf = tdf[scored], target[scored], known[scored], base_tdf[scored]
        ours.add(tdf, target, known)
        base.add(base_tdf, target, known)
    net.train()
    ours_l1, base_l1 = ours.means(), base.means()
    return {"val_l1": ours_l1["entire"], "val_l1_unknown": ours_l1["unknown"],
            "input_l1": base_l1["entire"], "input_l1_unknown": base_l1["unknown"],
            "val_sem_acc": summary(conf)["class_avg_accuracy"]}


# -- the run -----------------------------------------------------------------------------------------
@dataclass
class _Dist:
    rank: int = 0
    world: int = 1
    local_rank: int = 0

    @property
    def main(self) -> bool:
        return self.rank == 0


def _init_distributed(device: str) -> _Dist:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return _Dist()
    import torch.distributed as dist

    backend = "nccl" if device.startswith("cuda") else "gloo"
    dist.init_process_group(backend)
    return _Dist(dist.get_rank(), dist.get_world_size(), int(os.environ.get("LOCAL_RANK", "0")))


def _check_config(cfg: TrainConfig, dist_info: _Dist) -> tuple[torch.device, LevelConfig]:
    device = torch.device(cfg.device if not cfg.device.startswith("cuda") or dist_info.world == 1
                          else f"cuda:{dist_info.local_rank}")
    if device.type == "cuda" and not torch.cuda.is_available():
        raise SettingError("{} cuda: this torch has no CUDA device; install a CUDA build of torch or use {} cpu",
                           "device", "device")
    config = cfg.level_config()
    if not 0 <= cfg.level < cfg.levels:
        raise SettingError(f"{{}} must be in [0, {cfg.levels - 1}], got {cfg.level}", "level")
    if not cfg.gain_weight >= 0:
        raise SettingError(f"{{}} must be at least 0, got {cfg.gain_weight}", "gain_weight")
    if cfg.steps < 1 or cfg.batch < 1:
        raise SettingError(f"{{}} and {{}} must be at least 1, got {cfg.steps} and {cfg.batch}", "steps", "batch")
    return device, config


def _train_settings(cfg: TrainConfig) -> dict:
    """The settings a checkpoint records, and a resumed run must match."""
    return {k: v for k, v in asdict(cfg).items() if k not in RUN_ONLY}


def _resume_point(cfg: TrainConfig, config: LevelConfig, ckpt_path: Path, resume: bool) -> dict | None:
    """The checkpoint to continue from (``resume`` and one exists), else None; refuses to start
    over an existing checkpoint without ``resume``, or to resume one trained with other settings."""
    if not ckpt_path.exists():
        return None
    if not resume:
        raise SettingError(f"{ckpt_path} exists: pass {{}} to continue that run, or another {{}}", "resume", "out")
    ckpt = load_checkpoint(ckpt_path, config)
    diff = _settings_diff(ckpt["train"], _train_settings(cfg))
    if diff:
        raise CheckpointError(f"{ckpt_path}: was trained with other settings ({', '.join(diff)}); "
                              f"use another --out-dir or the same settings to resume")
    return ckpt


@dataclass
class TrainedLevel:
    """What a training step (:func:`train_step`) updates."""

    net: LevelNet  #: the level being trained
    model: torch.nn.Module  #: ``net``, or its DistributedDataParallel wrapper
    optimizer: torch.optim.Optimizer
    numerics: Numerics
    scaler: object  #: the fp16 gradient scaler, or None


def build_model(cfg: TrainConfig, config: LevelConfig, device, ckpt: dict | None, dist_info: _Dist) -> TrainedLevel:
    """The level's network (seeded, or the checkpoint's state), its optimizer and numerics."""
    torch.manual_seed(cfg.seed)
    net = LevelNet(config)
    numerics = choose_numerics(device, cfg.numerics)
    net = numerics.prepare_module(net.to(device))
    optimizer = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    if ckpt is not None:
        net.load_state_dict(ckpt["model"])
        optimizer.load_state_dict(ckpt["optimizer"])
    elif cfg.init:
        start, _ = load_level(cfg.init, cfg.level)
        if start.config != net.config:
            raise SettingError(f"{cfg.init}: level {cfg.level}'s architecture differs from the one trained "
                               f"({{}} needs the same preset and settings; a recipe that trains from scratch, "
                               f"such as {{}} procedural, needs none)", "init", "recipe")
        net.load_state_dict(start.state_dict())
    model = net
    if dist_info.world > 1:
        from torch.nn.parallel import DistributedDataParallel

        model = DistributedDataParallel(net, device_ids=[device.index] if device.type == "cuda" else None)
    scaler = torch.amp.GradScaler("cuda") if numerics.mode == "fp16" else None
    return TrainedLevel(net, model, optimizer, numerics, scaler)


#: Which samples' earlier voxel groups are fed the network's own classes (:func:`earlier_groups`).
OWN_CLASSES = ("unlabelled", "all")


def batch_targets(batch: dict, gain_weight: float) -> tuple:
    """A batch's (TDF target, labels, known mask, labelled flags, TDF-loss weights) for
    :func:`complete.training.loss.level_loss`: its own targets, the surface the input lacks
    weighted ``gain_weight`` (:func:`complete.training.loss.gain_weights`)."""
    return (batch["target_tdf"], batch["target_labels"], batch.get("target_known"), batch.get("labeled"),
            gain_weights(batch["target_tdf"], batch["input"], gain_weight))


def earlier_groups(m: TrainedLevel, batch: dict, tdf: torch.Tensor, labels: torch.Tensor, labeled, k: int, device,
                   own_classes: str = "unlabelled") -> torch.Tensor:
    """What the earlier voxel groups are fed (B, 13, X, Y, Z): the targets ``tdf`` and ``labels``
    encoded, the first ``k`` samples' replaced by the network's own predictions entirely, and the
    network's own classes with the TDF target for the samples ``own_classes`` names: 'unlabelled',
    those after the first ``k`` whose ``labeled`` flag is False (a real scan's pair has no labels);
    'all', every sample (per-scan adaptation, whose labels are a teacher's: trained, not fed), its
    predictions made in one pass over the batch."""
    prev = encode_targets(tdf, labels)
    coarse = batch.get("coarse")
    if own_classes == "all":
        with m.numerics.autocast(device):
            own = m.net.own_predictions(batch["input"], coarse)
        prev[:, 1:] = own[:, 1:].to(prev.dtype)
        prev[:k] = own[:k].to(prev.dtype)
        return prev
    if own_classes != "unlabelled":
        raise ValueError(f"own_classes must be one of {', '.join(OWN_CLASSES)}, got {own_classes!r}")
    if k:
        with m.numerics.autocast(device):
            own = m.net.own_predictions(batch["input"][:k], coarse[:k] if coarse is not None else None)
        prev = torch.cat([own.to(prev.dtype), prev[k:]])
    if labeled is not None and not bool(labeled[k:].all()):
        idx = k + torch.nonzero(~labeled[k:]).squeeze(1)
        with m.numerics.autocast(device):
            own = m.net.own_predictions(batch["input"][idx], coarse[idx] if coarse is not None else None)
        prev[idx, 1:] = own[:, 1:].to(prev.dtype)
    return prev


def train_step(cfg, m: TrainedLevel, batch: dict, weights: torch.Tensor, device, lr: float,
               targets: tuple | None = None, own_classes: str = "unlabelled") -> dict:
    """One optimisation step on ``batch``; returns the loss and its parts.

    ``cfg``: the step's settings, a :class:`TrainConfig` or a
    :class:`complete.adapt.AdaptConfig` (``self_feed``, ``batch``, ``semantic_weight``,
    ``gain_weight``). ``targets``: what the loss compares with, as :func:`batch_targets` returns
    them (default: the batch's own); the earlier groups are fed them (:func:`earlier_groups`,
    with ``own_classes``)."""
    for group in m.optimizer.param_groups:
        group["lr"] = lr
    tdf, labels, known, labeled, geo_weight = targets if targets is not None else batch_targets(batch, cfg.gain_weight)
    prev = None
    if m.net.config.autoregressive:
        prev = earlier_groups(m, batch, tdf, labels, labeled, round(cfg.self_feed * cfg.batch), device, own_classes)
    with m.numerics.autocast(device):
        out = m.model(batch["input"], batch.get("coarse"), prev)
    loss, parts = level_loss(m.net, out, tdf, labels, weights, cfg.semantic_weight, known, labeled, geo_weight)
    m.optimizer.zero_grad(set_to_none=True)
    if m.scaler is not None:
        m.scaler.scale(loss).backward()
        m.scaler.step(m.optimizer)
        m.scaler.update()
    else:
        loss.backward()
        m.optimizer.step()
    return {"loss": float(loss.detach()), **parts}


def run_outputs(cfg: TrainConfig) -> tuple[list[Path], list[Path]]:
    """The files and the folders that training ``cfg``'s level writes in its run folder."""
    out = Path(cfg.out)
    run_dir = out / f"level{cfg.level}"
    files = [*level_files(out, cfg.level)] + [run_dir / name for name in (
        "checkpoint.pt", "log.csv", "config.json", "coarse-train.npz", "coarse-val.npz", "coarse-mix.npz")]
    return files, [out, run_dir]


def train(cfg: TrainConfig, resume: bool = False, progress: bool | None = None, on_step=None) -> dict:
    """Train level ``cfg.level``; returns the final record (also in ``RUN/levelL.json``).
    ``on_step(step)`` is called after each step (and its checkpoint, if one is due)."""
    from tqdm import tqdm

    dist_info = _init_distributed(cfg.device)
    device, config = _check_config(cfg, dist_info)
    check_outputs(*run_outputs(cfg), force=True)
    out = Path(cfg.out)
    run_dir = out / f"level{cfg.level}"
    run_dir.mkdir(parents=True, exist_ok=True)
    ckpt_path = run_dir / "checkpoint.pt"
    ckpt = _resume_point(cfg, config, ckpt_path, resume)
    start_step = int(ckpt["step"]) if ckpt is not None else 0
    data = load_data(cfg, config, run_dir, device, dist_info.world)
    m = build_model(cfg, config, device, ckpt, dist_info)
    weights = torch.from_numpy(class_weights(panes=cfg.pane_weight)).to(device)

    log_path = run_dir / "log.csv"
    if dist_info.main:
        _trim_log(log_path, start_step)
        write_json({"train": json.loads(json.dumps(asdict(cfg))), "level": config.to_dict(),
                    "numerics": m.numerics.mode, "crop": list(data.size), "parameters": count_parameters(m.net)},
                   run_dir / "config.json")
    bar = tqdm(total=cfg.steps, initial=start_step, desc=f"sc-train level {cfg.level}", unit="step", file=sys.stderr,
               dynamic_ncols=True,
               disable=(not dist_info.main) or (not sys.stderr.isatty() if progress is None else not progress))
    seconds = float(ckpt["extra"].get("seconds", 0.0)) if ckpt is not None else 0.0
    last_val: dict = dict(ckpt["extra"].get("val", {})) if ckpt is not None else {}
    t_step = time.perf_counter()
    m.net.train()
    record: dict = {}
    for step in range(start_step, cfg.steps):
        lr = learning_rate(cfg, step)
        first = (step * dist_info.world + dist_info.rank) * cfg.batch
        batch = _collate([data.crops[i] for i in range(first, first + cfg.batch)], device, m.numerics)
        done = step + 1
        record = {"step": done, "lr": lr, **train_step(cfg, m, batch, weights, device, lr)}
        bar.update()
        bar.set_postfix(loss=f"{record['loss']:.3f}", geo=f"{record['geo']:.3f}", sem=f"{record['sem']:.3f}",
                        **({"val_l1": f"{last_val['val_l1']:.3f}"} if "val_l1" in last_val else {}))
        if dist_info.main and (done % cfg.val_every == 0 or done == cfg.steps) and data.val_samples:
            last_val = validate(m.net, data.val_samples, device, m.numerics)
            record.update(last_val)
        now = time.perf_counter()
        seconds += now - t_step
        t_step = now
        record["seconds"] = round(seconds, 2)
        if dist_info.main:
            _append_log(log_path, record)
        if done % cfg.checkpoint_every == 0 or done == cfg.steps:
            if dist_info.main:
                save_checkpoint(ckpt_path, m.net, m.optimizer, done, config, _train_settings(cfg),
                                extra={"seconds": seconds, "val": last_val})
            if dist_info.world > 1:
                torch.distributed.barrier()
        if on_step is not None:
            on_step(done)
    bar.close()
    final = {"steps": cfg.steps, "seconds": round(seconds, 1), "numerics": m.numerics.mode, "crop": list(data.size),
             "parameters": count_parameters(m.net), "train": json.loads(json.dumps(asdict(cfg))),
             "data": {"train": str(data.train_dir), "train_seed": data.manifest.get("seed"), "scenes": data.scenes,
                      "code_version": data.manifest.get("code_version"), "mix": data.mix},
             "validation": last_val, "last": record}
    if dist_info.main:
        save_level(m.net.cpu() if device.type != "cpu" else m.net, out, info=final)
    if dist_info.world > 1:
        torch.distributed.barrier()
        torch.distributed.destroy_process_group()
    return final


# -- a recipe's levels -------------------------------------------------------------------------------
def recipe_configs(recipe: Recipe, data, out, levels: list[int] | None = None, **overrides) -> list[TrainConfig]:
    """The :class:`TrainConfig` of each level that ``recipe`` trains (or of ``levels``), coarsest
    first: the recipe's settings, then ``overrides`` (TrainConfig fields) on top."""
    from complete.network.shipped import weights_folder

    order = recipe.order() if levels is None else sorted(levels, reverse=True)
    coarse = str(weights_folder(recipe.coarse_from)) if recipe.coarse_from != "run" else None
    init = str(weights_folder(recipe.init_from)) if recipe.init_from else None
    configs = []
    for level in order:
        settings = dict(level_settings(recipe, level), coarse=coarse, init=init)
        settings.update(overrides)
        configs.append(TrainConfig(data=str(data), level=level, out=str(out), **settings))
    return configs


def _finished(cfg: TrainConfig) -> bool:
    """The level's weights are in the run folder and its checkpoint (checked against ``cfg``'s
    settings) is at its last step."""
    if not level_files(cfg.out, cfg.level)[0].exists():
        return False
    ckpt_path = Path(cfg.out) / f"level{cfg.level}" / "checkpoint.pt"
    ckpt = _resume_point(cfg, cfg.level_config(), ckpt_path, resume=True)
    return ckpt is None or int(ckpt["step"]) >= cfg.steps


def train_recipe(configs: list[TrainConfig], recipe: Recipe, resume: bool = False, calibrate: bool = True,
                 progress: bool | None = None) -> dict[int, dict]:
    """Train ``configs`` in order (coarsest first). With ``resume`` a level with a checkpoint
    continues from it, and one that finished (its weights are in the run folder) is kept. Then, when the recipe has a
    label rule and level 0 was trained, fit it on the validation split (unless the weights carry
    one already). Writes ``RUN/recipe.json``; returns each trained level's final record."""
    from complete.network.labels import label_rule

    if not configs:
        return {}
    out = Path(configs[0].out)
    record_path = out / "recipe.json"
    for cfg in configs:  # every level's outputs, before the first level trains
        files, folders = run_outputs(cfg)
        check_outputs(files + [record_path], folders, force=True)
    out.mkdir(parents=True, exist_ok=True)
    levels = {}
    if record_path.exists():  # a run trained level by level: keep what the earlier levels recorded
        try:
            earlier = json.loads(record_path.read_text())
        except ValueError:
            earlier = {}
        if earlier.get("recipe", {}).get("name") == recipe.name:
            levels = earlier.get("levels", {})
    levels.update({str(c.level): asdict(c) for c in configs})
    write_json({"recipe": recipe.to_dict(), "levels": dict(sorted(levels.items(), reverse=True))}, record_path)
    finals = {}
    for cfg in configs:
        if resume and _finished(cfg):
            log.info("level %d: done (%s)", cfg.level, level_files(out, cfg.level)[0])
            continue
        finals[cfg.level] = train(cfg, resume=resume, progress=progress)
    if recipe.whole_model:
        _copy_coarse_levels(configs)
    trained_finest = any(c.level == 0 for c in configs)
    if calibrate and trained_finest and recipe.label_head_data:
        from complete.network.labels import head_files
        from complete.training.labels import fit_label_head

        if not head_files(out)[1].exists():
            cfg0 = next(c for c in configs if c.level == 0)
            fit_label_head(out, [Path(cfg0.data) / name for name in recipe.label_head_data], progress=progress)
    if calibrate and trained_finest and recipe.calibration_scenes:
        from complete.training.calibrate import calibrate as fit_label_rule

        if "decode" not in label_rule(out)[0]:
            cfg0 = next(c for c in configs if c.level == 0)
            folders = [_split_folder(cfg0, "val")] + [Path(cfg0.data) / name for name in recipe.calibration_also]
            fit_label_rule(out, folders, recipe.calibration_scenes, progress=progress)
    return finals


def _copy_coarse_levels(configs: list[TrainConfig]) -> None:
    """The coarser levels a run was conditioned on, and their label head, copied beside the levels
    it trained (each file whole, or not at all), so that the run folder is a whole model. The
    head's label rule was fitted with the finest level it was copied from: it comes along only
    with that level (else the run's own rule applies, or none, which the recipe refits)."""
    import shutil

    from complete.network.checkpoints import model_levels
    from reconstruct.runtime.outputs import atomic_path, outputs_together

    from complete.network.labels import head_files, read_head_json

    out, trained = Path(configs[0].out), {c.level for c in configs}
    coarse = Path(next((c.coarse for c in configs if c.coarse), configs[0].out))
    copied = [level for level in model_levels(coarse)
              if level not in trained and not level_files(out, level)[0].exists()]
    copies = [zip(level_files(coarse, level), level_files(out, level)) for level in copied]
    ruleless = None  # the head's JSON without its rule, when the rule stays behind
    if head_files(coarse)[1].exists() and not head_files(out)[1].exists():  # its label head, too
        copies.append(zip(head_files(coarse), head_files(out)))
        doc = read_head_json(head_files(coarse)[1])
        if 0 not in copied and "decode" in doc:
            ruleless = {k: v for k, v in doc.items() if k != "decode"}
    with outputs_together():
        for pairs in copies:
            for src, dst in pairs:
                with atomic_path(dst) as tmp:
                    if ruleless is not None and dst == head_files(out)[1]:
                        Path(tmp).write_text(json.dumps(ruleless, indent=2))
                    else:
                        shutil.copyfile(src, tmp)


# -- logs and settings --------------------------------------------------------------------------------
def _settings_diff(theirs: dict, mine: dict) -> list[str]:
    """The training settings in which a checkpoint's differ from this run's. A setting that the
    checkpoint does not record (it was written by a version without it) counts as its default."""
    defaults = json.loads(json.dumps({f.name: f.default for f in fields(TrainConfig) if f.default is not MISSING}))
    mine = json.loads(json.dumps(mine))
    return [k for k, v in mine.items() if theirs.get(k, defaults.get(k)) != v]


def _collate(samples: list[dict], device, numerics: Numerics) -> dict:
    batch = {k: torch.stack([s[k] for s in samples]).to(device) for k in samples[0]}
    for k in ("input", "coarse"):
        if k in batch:
            batch[k] = numerics.prepare(batch[k])
    return batch


def _trim_log(path: Path, step: int) -> None:
    """Keep the log's rows up to ``step`` (a resumed run rewrites what follows)."""
    if not path.exists():
        return
    with open(path, newline="") as f:
        rows = [r for r in csv.DictReader(f) if int(r["step"]) <= step]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, LOG_FIELDS)
        w.writeheader()
        w.writerows(rows)


def _append_log(path: Path, record: dict) -> None:
    new = not path.exists()
    with open(path, "a", newline="") as f:
        w = csv.DictWriter(f, LOG_FIELDS, extrasaction="ignore")
        if new:
            w.writeheader()
        w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in record.items()})


def read_log(path) -> list[dict]:
    """The rows of a level's ``log.csv``, numbers as floats (None where a row has no value)."""
    with open(path, newline="") as f:
        return [{k: float(v) if v not in ("", None) else None for k, v in r.items()} for r in csv.DictReader(f)]
