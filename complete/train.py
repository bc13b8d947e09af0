"""Training one hierarchy level: ``sc-train --data DIR --level L --preset P --out RUN``.

A run folder holds a whole hierarchy: level ``L`` trains into ``RUN/levelL/`` (``checkpoint.pt``,
``log.csv``, ``config.json``) and finishes by writing its weights ``RUN/levelL.safetensors`` +
``RUN/levelL.json``, so that ``ScanComplete.load(RUN)`` loads every level trained there. Train
the coarsest level first: a finer level is conditioned on the coarser levels' *predictions*
("pred. train", Dai et al. 2018), which it computes once at its start by running the coarser
levels' weights (``--coarse``, by default ``RUN`` itself) over every whole training and
validation scene, so each prediction has its full spatial context.

* Crops: :class:`complete.data.RandomCrops` at random places of the whole training scenes, with
  the paper's height jitter of 0-0.1875 m, a pure function of (seed, sample index), so a resumed
  run sees the same crops as an uninterrupted one. The earlier voxel groups are fed the ground
  truth, and all 8 groups train in one pass.
* Loss: TDF L1 in voxels (or the cross entropy over the probabilistic head's bins) plus the
  semantic cross entropy with :func:`semantics.weights.class_weights` (structural : objects 1:10).
* Adam, learning rate 1e-3 decayed exponentially to 1e-4 over the run.
* Validation every ``--val-every`` steps on the validation split's crops, through the real
  autoregressive inference (8 passes): TDF L1 on the whole crop and on its unknown space, the
  same for the uncompleted input, and the class-average semantic accuracy on target surface.
* Checkpoints every ``--checkpoint-every`` steps and at the end; ``--resume`` continues from the
  last one exactly (model, optimizer, step; the crops follow from the step).
* Numerics: see :mod:`complete.numerics` (detected at run time); CUDA with mixed precision.
* Distributed: ``torchrun --nproc-per-node K $(which sc-train) ...`` trains with
  DistributedDataParallel (gloo on CPU, NCCL on GPUs); each process draws its own crops, rank 0
  validates and writes.
"""
from __future__ import annotations

import argparse
import csv
import json
import logging
import os
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from reconstruct.errors import CheckpointError, InputError, run_command
from semantics.weights import class_weights

from .data import CropDataset, RandomCrops, SceneDataset, read_manifest
from .format import TRUNCATION, encode_scan, key
from .groups import split_groups
from .metrics import input_tdf, l1_sums
from .net import LEVELS, PRESETS, LevelConfig, LevelNet, count_parameters, encode_prediction_t, preset
from .numerics import choose_numerics
from .weights import load_checkpoint, save_checkpoint, save_level

log = logging.getLogger(__name__)


@dataclass
class TrainConfig:
    """Everything that decides a training run's result; saved in the run folder."""

    data: str
    """Dataset root holding ``train/`` and ``val/`` (``sc-datagen`` folders), or a train folder
    itself with ``--val`` given."""
    level: int
    """Hierarchy level to train: 0 = finest (4.7 cm) ... 2 = coarsest (18.8 cm)."""
    out: str
    """The run (hierarchy) folder."""
    preset: str = "cpu"
    """Architecture preset: 'tiny', 'cpu', 'paper'."""
    steps: int = 2000
    batch: int = 4
    """Crops per step and process."""
    lr: float = 1e-3
    lr_final: float = 1e-4
    seed: int = 0
    crop: tuple[int, int, int] | None = None
    """Crop size in voxels (x, y, z; even); default the data's (32x64x32, 32x32x32, 32x16x32)."""
    full_height: bool = False
    """Crops as tall as the tallest training scene at this level (:func:`full_height_crop`), the
    footprint from ``crop`` or the data's."""
    jitter_m: float = 0.1875
    """Height jitter of the crops, metres (0 to this)."""
    object_bias: float = 0.5
    """Share of crops redrawn until they hold a non-structural object."""
    semantic_weight: float = 1.0
    """Weight of the semantic cross entropy beside the TDF loss."""
    val: str | None = None
    """Validation folder (default ``DATA/val``)."""
    val_every: int = 250
    val_crops: int = 48
    checkpoint_every: int = 250
    coarse: str | None = None
    """Folder with the coarser levels' weights (default: the run folder)."""
    hierarchy: bool = True
    """Condition on the coarser levels (False: this level alone, the '1 level' ablation)."""
    autoregressive: bool = True
    self_feed: float = 0.0
    """Share of each batch (its first samples) whose earlier voxel groups are fed the network's
    own autoregressive predictions (:meth:`LevelNet.own_predictions`, no gradient) instead of
    the ground truth. Teacher forcing alone teaches a level to copy its neighbours' exact values,
    which it never sees at inference: its later groups then predict worse than its first."""
    group_weights: str = "per-group"
    tdf_head: str = ""
    """'deterministic' or 'probabilistic'; empty: the preset's."""
    device: str = "cpu"
    numerics: str = "auto"
    max_scenes: int | None = None
    """Use at most this many training scenes (tests)."""
    levels: int = LEVELS

    def level_config(self) -> LevelConfig:
        overrides = {"autoregressive": self.autoregressive, "group_weights": self.group_weights}
        if self.tdf_head:
            overrides["tdf_head"] = self.tdf_head
        config = preset(self.preset, self.level, self.levels, **overrides)
        if not self.hierarchy:
            from dataclasses import replace

            config = replace(config, coarse=False)
        return config


# -- data ------------------------------------------------------------------------------------------
def _split_folder(cfg: TrainConfig, split: str) -> Path:
    root = Path(cfg.data)
    if split == "val" and cfg.val is not None:
        return Path(cfg.val)
    if (root / split / "manifest.json").exists():
        return root / split
    if split == "train" and (root / "manifest.json").exists():
        return root
    raise InputError(f"{root}: expected sc-datagen folders {root / split} (or --val for validation)")


def load_scenes(folder: Path, level: int, max_scenes: int | None = None, with_coarser: int = 0) -> tuple[list[dict], list[str]]:
    """The whole-scene arrays of ``level`` (and the input volumes of the next ``with_coarser``
    coarser levels) of every scene in ``folder``, in memory, and their shard names."""
    ds = SceneDataset(folder)
    n = len(ds) if max_scenes is None else min(len(ds), max_scenes)
    scenes = []
    for i in range(n):
        arrays = ds.volumes(i, level)
        if with_coarser:
            from .data import load_shard

            keys = [key(lv, k) for lv in range(level + 1, level + 1 + with_coarser) for k in ("input_tsdf", "known")]
            arrays.update(load_shard(ds.root / ds.shards[i], keys))
        scenes.append(arrays)
    return scenes, ds.shards[:n]


def full_height_crop(size, scenes: list[dict], level: int) -> tuple[int, int, int]:
    """The crop ``size``'s footprint (x, z), as tall as the tallest of ``scenes`` at ``level``
    (rounded up to even), so that every crop holds a scene's floor, ceiling and the space above.

    At 4.7 cm the data's 3 m crops (Dai et al. 2018) stop 4-16 voxels below the top of the
    scenes' grids: a network trained on them never sees the unobserved space over a ceiling, and
    over whole val scenes it put surface there (L1 1.2-1.7 voxels in the top 6 layers, where the
    uncompleted input is exact, against 0.2-0.3 in the room)."""
    height = max(int(s[key(level, "known")].shape[1]) for s in scenes)
    return int(size[0]), height + height % 2, int(size[2])


def coarse_predictions(chain, scenes: list[dict], level: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """The coarser levels' prediction at level ``level + 1`` over each whole scene."""
    from tqdm import tqdm

    out = []
    for arrays in tqdm(scenes, desc=f"coarse predictions for level {level}", file=sys.stderr, leave=False,
                       disable=not sys.stderr.isatty()):
        scans = [encode_scan(arrays[key(lv, "input_tsdf")], arrays[key(lv, "known")])
                 for lv in range(chain.first, chain.first + chain.levels)]
        tdf, labels, _ = chain.complete_levels(scans)[0]
        out.append((tdf.astype(np.float16), labels))
    return out


def _coarse_cache(cfg: TrainConfig, run_dir: Path, split: str, chain, scenes, names):
    """Coarse predictions of a split, cached in the run folder (they depend on the coarse weights)."""
    import hashlib

    from .weights import level_files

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
    from reconstruct.io import write_npz

    write_npz(arrays, path)
    return preds


# -- loss --------------------------------------------------------------------------------------------
def encode_targets(tdf: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """(B, 1, X, Y, Z) TDF and (B, X, Y, Z) labels -> (B, 13, X, Y, Z), as the earlier groups'
    ground truth is fed to the network: encoded like their predictions at inference."""
    return encode_prediction_t(tdf[:, 0], labels)


def level_loss(net: LevelNet, out, tdf: torch.Tensor, labels: torch.Tensor, weights: torch.Tensor,
               semantic_weight: float) -> tuple[torch.Tensor, dict]:
    """Loss of all 8 groups: TDF (L1 in voxels, or bins' cross entropy) + weighted semantic CE."""
    t = split_groups(tdf)  # (B, 8, 1, cells)
    lab = split_groups(labels[:, None]).squeeze(2)  # (B, 8, cells)
    raw_tdf, raw_sem = out.tdf.float(), out.semantics.float()
    if net.config.tdf_head == "deterministic":
        geo = (raw_tdf - t).abs().mean()
    else:
        geo = F.cross_entropy(raw_tdf.flatten(0, 1), net.tdf_bin(t.squeeze(2)).flatten(0, 1))
    sem = F.cross_entropy(raw_sem.flatten(0, 1), lab.flatten(0, 1), weight=weights)
    return geo + semantic_weight * sem, {"geo": float(geo.detach()), "sem": float(sem.detach())}


def learning_rate(cfg: TrainConfig, step: int) -> float:
    return cfg.lr * (cfg.lr_final / cfg.lr) ** (step / max(1, cfg.steps))


# -- validation --------------------------------------------------------------------------------------
def validate(net: LevelNet, samples: list[dict], device, numerics) -> dict:
    """Autoregressive inference on validation crops: L1 (entire, unknown) of the prediction and of
    the uncompleted input, and the class-average semantic accuracy on target surface."""
    from semantics.metrics import confusion, summary

    from .model import LevelRunner

    runner = LevelRunner(net, device, numerics, max_memory=None)
    sums = {"entire": [0.0, 0], "unknown": [0.0, 0]}
    base = {"entire": [0.0, 0], "unknown": [0.0, 0]}
    conf = 0
    net.eval()
    for s in samples:
        scan = s["input"].numpy()
        coarse = None
        if net.coarse is not None:
            c = s["coarse"].numpy()
            coarse = (c[0] * TRUNCATION, c[1:].argmax(0).astype(np.uint8))
        tdf, labels = runner.run(scan, coarse)
        target, tlab = s["target_tdf"].numpy()[0], s["target_labels"].numpy()
        known = scan[1] > 0.5
        for acc, pred in ((sums, tdf), (base, input_tdf(scan[0] * TRUNCATION, known))):
            r = l1_sums(pred, target, known)
            for name in acc:
                acc[name][0] += r[name][0]
                acc[name][1] += r[name][1]
        conf = conf + confusion(labels, tlab, target < 1.5)
    net.train()
    mean = lambda a: a[0] / a[1] if a[1] else float("nan")  # noqa: E731
    return {"val_l1": mean(sums["entire"]), "val_l1_unknown": mean(sums["unknown"]),
            "input_l1": mean(base["entire"]), "input_l1_unknown": mean(base["unknown"]),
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


LOG_FIELDS = ("step", "lr", "loss", "geo", "sem", "val_l1", "val_l1_unknown", "input_l1", "input_l1_unknown",
              "val_sem_acc", "seconds")


def train(cfg: TrainConfig, resume: bool = False, progress: bool | None = None, on_step=None) -> dict:
    """Train level ``cfg.level``; returns the final record (also in ``RUN/levelL.json``).
    ``on_step(step)`` is called after each step (and its checkpoint, if one is due)."""
    from tqdm import tqdm

    dist_info = _init_distributed(cfg.device)
    device = torch.device(cfg.device if not cfg.device.startswith("cuda") or dist_info.world == 1
                          else f"cuda:{dist_info.local_rank}")
    if device.type == "cuda" and not torch.cuda.is_available():
        raise InputError("--device cuda: this torch has no CUDA device; install a CUDA build of torch or use --device cpu")
    config = cfg.level_config()
    if not 0 <= cfg.level < cfg.levels:
        raise InputError(f"--level must be in [0, {cfg.levels - 1}], got {cfg.level}")
    if cfg.steps < 1 or cfg.batch < 1:
        raise InputError(f"--steps and --batch must be at least 1, got {cfg.steps} and {cfg.batch}")
    out = Path(cfg.out)
    run_dir = out / f"level{cfg.level}"
    run_dir.mkdir(parents=True, exist_ok=True)
    ckpt_path = run_dir / "checkpoint.pt"
    train_doc = {k: v for k, v in asdict(cfg).items() if k not in ("val_every", "checkpoint_every", "device",
                                                                    "numerics", "steps")}
    start_step, ckpt = 0, None
    if resume and ckpt_path.exists():
        ckpt = load_checkpoint(ckpt_path, config)
        diff = _settings_diff(ckpt["train"], train_doc)
        if diff:
            raise CheckpointError(f"{ckpt_path}: was trained with other settings ({', '.join(diff)}); "
                                  f"use another --out or the same settings to resume")
        start_step = int(ckpt["step"])
    elif ckpt_path.exists():
        raise InputError(f"{ckpt_path} exists: pass --resume to continue that run, or another --out")

    train_dir, val_dir = _split_folder(cfg, "train"), _split_folder(cfg, "val")
    manifest = read_manifest(train_dir)
    t0 = time.perf_counter()
    scenes, names = load_scenes(train_dir, cfg.level, cfg.max_scenes)
    size = tuple(cfg.crop or manifest["config"]["crops"]["sizes"][cfg.level])
    if cfg.full_height:
        size = full_height_crop(size, scenes, cfg.level)
    val_ds = CropDataset(val_dir, cfg.level)
    chain = None
    coarse_train = coarse_val = None
    if config.coarse:
        from .model import ScanComplete

        coarse_dir = Path(cfg.coarse) if cfg.coarse else out
        chain = ScanComplete.load(coarse_dir, device=device, levels=list(range(cfg.level + 1, cfg.levels)),
                                  numerics="fp32" if device.type == "cpu" else "auto")
        full, _ = load_scenes(train_dir, cfg.level + 1, cfg.max_scenes, with_coarser=cfg.levels - cfg.level - 2)
        coarse_train = _coarse_cache(cfg, run_dir, "train", chain, full, names)
        del full
        vscenes, vnames = load_scenes(val_dir, cfg.level + 1, None, with_coarser=cfg.levels - cfg.level - 2)
        coarse_val = dict(zip(vnames, _coarse_cache(cfg, run_dir, "val", chain, vscenes, vnames)))
        del vscenes
    val_ds.coarse = coarse_val
    val_samples = [val_ds[i] for i in range(min(cfg.val_crops, len(val_ds)))]
    log.info("level %d: %d training scenes, %d validation crops, loaded in %.1f s", cfg.level, len(scenes),
             len(val_samples), time.perf_counter() - t0)
    length = cfg.steps * cfg.batch * dist_info.world
    crops = RandomCrops(scenes, cfg.level, size, length, cfg.seed, coarse=coarse_train, jitter_m=cfg.jitter_m,
                        object_bias=cfg.object_bias, coarsest=not config.coarse)

    torch.manual_seed(cfg.seed)
    net = LevelNet(config)
    numerics = choose_numerics(device, cfg.numerics)
    net = numerics.prepare_module(net.to(device))
    optimizer = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    if ckpt is not None:
        net.load_state_dict(ckpt["model"])
        optimizer.load_state_dict(ckpt["optimizer"])
    model = net
    if dist_info.world > 1:
        from torch.nn.parallel import DistributedDataParallel

        model = DistributedDataParallel(net, device_ids=[device.index] if device.type == "cuda" else None)
    scaler = torch.amp.GradScaler("cuda") if numerics.mode == "fp16" else None
    weights = torch.from_numpy(class_weights()).to(device)

    log_path = run_dir / "log.csv"
    if dist_info.main:
        _trim_log(log_path, start_step)
        (run_dir / "config.json").write_text(json.dumps({"train": json.loads(json.dumps(asdict(cfg))),
                                                         "level": config.to_dict(), "numerics": numerics.mode,
                                                         "crop": list(size), "parameters": count_parameters(net)},
                                                        indent=2))
    bar = tqdm(total=cfg.steps, initial=start_step, desc=f"sc-train level {cfg.level}", unit="step", file=sys.stderr,
               dynamic_ncols=True, disable=(not dist_info.main) or (not sys.stderr.isatty() if progress is None else not progress))
    seconds = float(ckpt["extra"].get("seconds", 0.0)) if ckpt is not None else 0.0
    last_val: dict = dict(ckpt["extra"].get("val", {})) if ckpt is not None else {}
    t_step = time.perf_counter()
    net.train()
    record: dict = {}
    for step in range(start_step, cfg.steps):
        lr = learning_rate(cfg, step)
        for group in optimizer.param_groups:
            group["lr"] = lr
        first = (step * dist_info.world + dist_info.rank) * cfg.batch
        batch = _collate([crops[i] for i in range(first, first + cfg.batch)], device, numerics)
        prev = None
        if config.autoregressive:
            prev = encode_targets(batch["target_tdf"], batch["target_labels"])
            k = round(cfg.self_feed * cfg.batch)
            if k:
                coarse_k = batch["coarse"][:k] if "coarse" in batch else None
                with numerics.autocast(device):
                    own = net.own_predictions(batch["input"][:k], coarse_k)
                prev = torch.cat([own.to(prev.dtype), prev[k:]])
        with numerics.autocast(device):
            out_ = model(batch["input"], batch.get("coarse"), prev)
        loss, parts = level_loss(net, out_, batch["target_tdf"], batch["target_labels"], weights, cfg.semantic_weight)
        optimizer.zero_grad(set_to_none=True)
        if scaler is not None:
            scaler.scale(loss).backward()
            scaler.step(optimizer)
            scaler.update()
        else:
            loss.backward()
            optimizer.step()
        done = step + 1
        record = {"step": done, "lr": lr, "loss": float(loss.detach()), **parts}
        bar.update()
        bar.set_postfix(loss=f"{record['loss']:.3f}", geo=f"{parts['geo']:.3f}", sem=f"{parts['sem']:.3f}",
                        **({"val_l1": f"{last_val['val_l1']:.3f}"} if "val_l1" in last_val else {}))
        if dist_info.main and (done % cfg.val_every == 0 or done == cfg.steps) and val_samples:
            last_val = validate(net, val_samples, device, numerics)
            record.update(last_val)
        now = time.perf_counter()
        seconds += now - t_step
        t_step = now
        record["seconds"] = round(seconds, 2)
        if dist_info.main:
            _append_log(log_path, record)
        if done % cfg.checkpoint_every == 0 or done == cfg.steps:
            if dist_info.main:
                save_checkpoint(ckpt_path, net, optimizer, done, config, train_doc,
                                extra={"seconds": seconds, "val": last_val})
            if dist_info.world > 1:
                torch.distributed.barrier()
        if on_step is not None:
            on_step(done)
    bar.close()
    final = {"steps": cfg.steps, "seconds": round(seconds, 1), "numerics": numerics.mode, "crop": list(size),
             "parameters": count_parameters(net), "train": json.loads(json.dumps(asdict(cfg))),
             "data": {"train": str(train_dir), "train_seed": manifest.get("seed"), "scenes": len(scenes),
                      "code_version": manifest.get("code_version")},
             "validation": last_val, "last": record}
    if dist_info.main:
        save_level(net.cpu() if device.type != "cpu" else net, out, info=final)
    if dist_info.world > 1:
        torch.distributed.barrier()
        torch.distributed.destroy_process_group()
    return final


def _settings_diff(theirs: dict, mine: dict) -> list[str]:
    """The training settings in which a checkpoint's differ from this run's. A setting that the
    checkpoint does not record (it was written by a version without it) counts as its default."""
    from dataclasses import MISSING, fields

    defaults = json.loads(json.dumps({f.name: f.default for f in fields(TrainConfig) if f.default is not MISSING}))
    mine = json.loads(json.dumps(mine))
    return [k for k, v in mine.items() if theirs.get(k, defaults.get(k)) != v]


def _collate(samples: list[dict], device, numerics) -> dict:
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
    with open(path, newline="") as f:
        return [{k: float(v) if v not in ("", None) else None for k, v in r.items()} for r in csv.DictReader(f)]


# -- CLI ---------------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="sc-train", description="Train one hierarchy level of the ScanComplete network on sc-datagen data "
                                     "(train the coarsest level, 2, first: finer levels read its predictions).")
    p.add_argument("--data", required=True, type=Path, metavar="DIR", help="folder with train/ and val/ splits")
    p.add_argument("--level", required=True, type=int, metavar="L", help="0 = finest (4.7 cm) ... 2 = coarsest (18.8 cm)")
    p.add_argument("--preset", default="cpu", choices=PRESETS, help="architecture (default %(default)s)")
    p.add_argument("--out", required=True, type=Path, metavar="RUN",
                   help="run folder: RUN/levelL/ (checkpoint, log.csv) and the weights RUN/levelL.safetensors + .json")
    p.add_argument("--resume", action="store_true", help="continue from RUN/levelL/checkpoint.pt")
    p.add_argument("--steps", type=int, default=TrainConfig.steps, metavar="N")
    p.add_argument("--batch", type=int, default=TrainConfig.batch, metavar="B", help="crops per step (and process)")
    p.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--crop", type=int, nargs=3, metavar=("X", "Y", "Z"), help="crop size in voxels (even)")
    p.add_argument("--val", type=Path, metavar="DIR", help="validation folder (default DATA/val)")
    p.add_argument("--val-every", type=int, default=TrainConfig.val_every, metavar="N")
    p.add_argument("--val-crops", type=int, default=TrainConfig.val_crops, metavar="N")
    p.add_argument("--checkpoint-every", type=int, default=TrainConfig.checkpoint_every, metavar="N")
    p.add_argument("--coarse", type=Path, metavar="DIR", help="coarser levels' weights (default: RUN)")
    p.add_argument("--no-hierarchy", action="store_true", help="train this level alone, unconditioned (1-level ablation)")
    p.add_argument("--non-autoregressive", action="store_true", help="predict all voxel groups in one pass")
    p.add_argument("--full-height", action="store_true",
                   help="crops as tall as the tallest training scene at this level (default: the data's crop height)")
    p.add_argument("--self-feed", type=float, default=TrainConfig.self_feed, metavar="P",
                   help="share of each batch fed its own autoregressive predictions as the earlier groups "
                        "(default %(default)s: the preset's recipe uses 0.5)")
    p.add_argument("--shared-weights", action="store_true", help="one trunk for all voxel groups, given the group index")
    p.add_argument("--tdf-head", choices=("deterministic", "probabilistic"), help="default: the preset's")
    p.add_argument("--numerics", default="auto", choices=("auto", "fp32", "fp32-channels-last", "bf16", "fp16"))
    p.add_argument("--max-scenes", type=int, metavar="N", help="use at most N training scenes")
    p.add_argument("-v", "--verbose", action="count", default=0)
    return p


def config_from_args(args) -> TrainConfig:
    return TrainConfig(
        data=str(args.data), level=args.level, out=str(args.out), preset=args.preset, steps=args.steps,
        batch=args.batch, seed=args.seed, crop=tuple(args.crop) if args.crop else None,
        val=str(args.val) if args.val else None, val_every=args.val_every, val_crops=args.val_crops,
        checkpoint_every=args.checkpoint_every, coarse=str(args.coarse) if args.coarse else None,
        hierarchy=not args.no_hierarchy, autoregressive=not args.non_autoregressive, self_feed=args.self_feed,
        full_height=args.full_height,
        group_weights="shared" if args.shared_weights else "per-group", tdf_head=args.tdf_head or "",
        device=args.device, numerics=args.numerics, max_scenes=args.max_scenes)


def run(args) -> int:
    cfg = config_from_args(args)
    t = time.perf_counter()
    final = train(cfg, resume=args.resume)
    if int(os.environ.get("RANK", "0")) == 0:
        v = final["validation"]
        val = (f"; val L1 {v['val_l1']:.3f} (input {v['input_l1']:.3f}), semantic accuracy {v['val_sem_acc']:.1%}"
               if v else "")
        print(f"sc-train: level {cfg.level} ({cfg.preset}), {cfg.steps} steps in {time.perf_counter() - t:.0f} s{val} "
              f"-> {Path(cfg.out) / f'level{cfg.level}.safetensors'}", file=sys.stderr)
    return 0


def main(argv=None) -> int:
    return run_command("sc-train", build_parser(), run, argv,
                       interrupted="interrupted; rerun with --resume to continue from the last checkpoint")


if __name__ == "__main__":
    sys.exit(main())
