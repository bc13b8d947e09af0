"""Dataset generation: one compressed shard per scene, a manifest, resumable, spread over processes.

Layout of a dataset folder::

    DIR/manifest.json          code version, config, split, seed, counts, class histograms, shards
    DIR/scene-000000.npz       one shard per scene (numpy .npz, deflate-compressed)
    ...

Every shard holds, for each level ``l`` (0 = finest, 4.7 cm), the whole-scene volumes and the
start voxels of the training crops picked by :func:`complete.synth.pairs.sample_crops`, as
:mod:`complete.data.format` lays them out (keys, dtypes, format version), plus ``meta``: a JSON string
with the scene's seed, rooms, extent, frame count, crop counts, class histograms and stage timings.

Each scene is a pure function of (base seed, split, index) through :func:`scene_seed`, and
:func:`generate_shard` is a pure function of its :class:`ShardJob`, down to the shard's bytes: the
scenes run anywhere :mod:`reconstruct.runtime.engine` runs tasks (local processes, or a Dask
cluster whose workers share the folder), and :func:`write_manifest` indexes the folder.

Shards are written under a temporary name and renamed when complete, so an interrupted run leaves
only finished shards (and, if killed hard, a hidden ``.partial`` file that the next run deletes).
Run one generator per folder at a time.
"""
from __future__ import annotations

import json
import logging
import os
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from complete.data.format import MANIFEST, pack_level
from complete.data.splits import recorded_manifest, shard_name, write_index
from complete.synth.pairs import DataConfig, make_pair, sample_crops
from reconstruct.runtime.engine import EngineConfig, run_tasks
from reconstruct.runtime.errors import InputError, SettingError
from reconstruct.runtime.outputs import check_outputs, write_npz
from semantics.labels import NUM_CLASSES

log = logging.getLogger(__name__)

SPLITS = ("train", "val", "test")


def scene_seed(base_seed: int, split: str, index: int) -> int:
    """The seed of scene ``index`` of ``split``; splits never share scenes."""
    if split not in SPLITS:
        raise InputError(f"split must be one of {', '.join(SPLITS)}, got {split!r}")
    state = np.random.SeedSequence([int(base_seed), SPLITS.index(split), int(index)]).generate_state(1)
    return int(state[0])


@dataclass(frozen=True)
class ShardJob:
    """Everything one scene's shard depends on."""

    out: str  #: dataset folder
    index: int
    seed: int
    split: str
    config: DataConfig
    threads: int = 0  #: ray-casting threads (0: all cores)


def generate_shard(job: ShardJob) -> dict:
    """Generate one scene and write its shard (atomically); returns the shard's metadata, with the
    seconds of each stage (``"seconds"``, which the shard leaves out)."""
    pair = make_pair(job.seed, job.config, threads=job.threads)
    t = time.perf_counter()
    rng = np.random.default_rng(np.random.SeedSequence([job.seed, 0xC209]))
    crops = sample_crops(pair, job.config.crops, rng)
    arrays = {}
    papers = pair.paper_targets or (None,) * len(pair.targets)
    for level, (grid, target, paper, level_crops) in enumerate(zip(pair.grids.levels, pair.targets, papers, crops)):
        arrays.update(pack_level(level, grid, target.tdf, target.labels, level_crops.start, target.known,
                                 None if paper is None else (paper.tdf, paper.labels)))
    histograms = [np.bincount(target.labels.ravel(), minlength=NUM_CLASSES).tolist() for target in pair.targets]
    crops_per_level = [len(c) for c in crops]
    meta = {
        "file": shard_name(job.index), "index": job.index, "seed": job.seed, "split": job.split,
        "rooms": [r.kind for r in pair.scene.rooms], "extent_m": np.round(pair.scene.extent, 3).tolist(),
        "frames": len(pair.scan), "grid_shapes": [list(g.shape) for g in pair.grids.levels],
        "crops": crops_per_level, "class_histogram": histograms,
    }
    pair.timings["crops"] = time.perf_counter() - t  # cutting and packing; the write itself follows
    arrays["meta"] = np.array(json.dumps(meta))  # no timings: a shard is a function of its job, byte for byte
    write_npz(arrays, Path(job.out) / shard_name(job.index))
    return {**meta, "seconds": {k: round(v, 3) for k, v in pair.timings.items()}}


def write_manifest(out, split: str, base_seed: int, scenes: int, config: DataConfig) -> dict:
    """Index every finished shard in ``out`` into ``out/manifest.json``; returns the manifest."""
    return write_index(out, scenes, split, base_seed, asdict(config), config.fusion.levels)


def _with_defaults(recorded: dict, defaults: dict) -> dict:
    """``recorded`` with the settings it lacks (written by a version without them) taken from
    ``defaults``, at every depth."""
    out = dict(recorded)
    for k, v in defaults.items():
        if k not in out:
            out[k] = v
        elif isinstance(v, dict) and isinstance(out[k], dict):
            out[k] = _with_defaults(out[k], v)
    return out


def check_resume(out: Path, split: str, base_seed: int, config: DataConfig) -> None:
    """Refuse to add scenes to a folder generated with another split, seed or config."""
    old = recorded_manifest(out)
    if old is None:
        return
    new_config = json.loads(json.dumps(asdict(config)))
    if isinstance(old.get("config"), dict):  # settings newer than the folder's manifest: their defaults
        old = dict(old, config=_with_defaults(old["config"], json.loads(json.dumps(asdict(DataConfig())))))
    for key, mine in (("split", split), ("seed", base_seed), ("config", new_config)):
        if old.get(key) != mine:
            raise SettingError(f"{out}: holds data generated with a different {key} "
                               f"({old.get(key)!r} there); use another {{}}, or the same settings to resume", "out")


def generate(out, scenes: int, base_seed: int = 0, split: str = "train", workers: int = 1,
             config: DataConfig | None = None, progress: bool | None = None, engine: EngineConfig | None = None) -> dict:
    """Generate ``scenes`` scenes into ``out``, skipping those already there, on ``engine``
    (default: ``workers`` local processes); returns the manifest."""
    from tqdm import tqdm

    config = config or DataConfig()
    out = Path(out)
    if scenes < 1:
        raise SettingError(f"{{}} must be at least 1, got {scenes}", "scenes")
    if workers < 1:
        raise SettingError(f"{{}} must be at least 1, got {workers}", "workers")
    check_outputs([out / MANIFEST] + [out / shard_name(i) for i in range(scenes)], folders=[out], force=True)
    out.mkdir(parents=True, exist_ok=True)
    check_resume(out, split, base_seed, config)
    remove_stale_partials(out)
    todo = [i for i in range(scenes) if not (out / shard_name(i)).exists()]
    if len(todo) < scenes:
        log.info("%s: %d of %d scenes already there; generating the other %d", out, scenes - len(todo), scenes, len(todo))
    engine = engine or EngineConfig(workers=workers)
    jobs = [ShardJob(str(out.resolve()), i, scene_seed(base_seed, split, i), split, config, engine.task_threads)
            for i in todo]
    bar = tqdm(total=scenes, initial=scenes - len(todo), desc=f"sc-datagen {split}", unit="scene", file=sys.stderr,
               disable=(not sys.stderr.isatty()) if progress is None else not progress, dynamic_ncols=True)
    manifest_every = max(1, len(jobs) // 100)
    with bar:
        results = run_tasks(generate_shard, jobs, engine, name="scene")
        for done, (_, meta) in enumerate(results, 1):
            bar.update()
            bar.set_postfix_str(f"{meta['file']}: {sum(meta['crops'])} crops")
            if done % manifest_every == 0:
                write_manifest(out, split, base_seed, scenes, config)
    return write_manifest(out, split, base_seed, scenes, config)


def remove_stale_partials(out: Path) -> list[Path]:
    """Delete half-written shards left by runs that were killed (their process is gone)."""
    removed = []
    for path in out.glob(".scene-*.partial-*"):
        try:
            pid = int(path.name.split(".partial-")[1].split(".")[0])
            os.kill(pid, 0)
            continue  # still being written by a live process
        except (ValueError, IndexError, ProcessLookupError):
            pass
        except PermissionError:
            continue
        path.unlink(missing_ok=True)
        removed.append(path)
    if removed:
        log.info("%s: removed %d half-written shard(s) of killed runs", out, len(removed))
    return removed

