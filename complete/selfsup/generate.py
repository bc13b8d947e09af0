"""A training folder of self-supervised pairs from RGB-D sequences (``sc-datagen --rgbd``).

Shard ``scene-NNNNNN.npz`` number ``s * pairs + i`` is pair ``i`` of sequence ``s`` (in the order
given), in the layout of :mod:`complete.data.format`; ``manifest.json`` indexes the finished ones
like a procedural split's, with ``"source": "rgbd"`` and the sequences in its config. A rerun
skips the shards already there (a sequence whose pairs are all there is not even read) and
refuses a folder made from other sequences or settings. Each sequence is one task of
:mod:`reconstruct.runtime.engine` (its frames are fused once for all its pairs), and its shards are
a pure function of it, byte for byte, wherever it runs.
"""
from __future__ import annotations

import json
import logging
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from complete.data.format import MANIFEST
from complete.data.splits import recorded_manifest, shard_name, write_index
from complete.selfsup.pairs import PairConfig, fuse_sequence, make_pairs
from reconstruct.fusion import FusionConfig
from reconstruct.runtime.engine import EngineConfig, run_tasks
from reconstruct.runtime.errors import SettingError
from reconstruct.runtime.outputs import check_outputs, write_npz
from semantics.labels import NUM_CLASSES

log = logging.getLogger(__name__)


def folder_config(sequences: Sequence[Path], config: PairConfig, fusion: FusionConfig) -> dict:
    """What a folder of pairs depends on (its manifest's ``config``)."""
    return json.loads(json.dumps({"source": "rgbd", "sequences": [str(Path(s).resolve()) for s in sequences],
                                  "pairs": asdict(config), "fusion": asdict(fusion)}))


@dataclass(frozen=True)
class SequenceJob:
    """Everything the pairs of one sequence depend on: a task for :func:`sequence_pairs`."""

    out: str  #: the folder of pairs
    number: int  #: the sequence's place in the folder's list (its pairs are shards number * pairs + i)
    path: str  #: the RGB-D sequence
    todo: tuple  #: the pairs to make (indices in 0 .. config.pairs - 1)
    load: Callable  #: load(path): the sequence's frames
    align: Callable  #: align(frames): its gravity-aligned frame (4x4 world_from_aligned, floor at y = 0)
    config: PairConfig
    fusion: FusionConfig


def sequence_pairs(job: SequenceJob) -> int:
    """Read and fuse one sequence, write the shards of its pairs ``job.todo``; returns how many."""
    t = time.perf_counter()
    frames = job.load(Path(job.path))
    frames = [frames[i] for i in range(len(frames))]  # read once: each pair fuses a part of them again
    seq = fuse_sequence(frames, job.align(frames), job.fusion)
    log.info("%s: %d frames read and fused in %.1f s", job.path, len(frames), time.perf_counter() - t)
    for i, indices, arrays, meta in make_pairs(seq, job.config, job.todo):
        index = job.number * job.config.pairs + i
        meta.update(file=shard_name(index), index=index, seed=job.config.seed, sequence=job.path,
                    frame_indices=indices.tolist(),
                    class_histogram=[[0] * NUM_CLASSES for _ in range(job.fusion.levels)])
        arrays["meta"] = np.array(json.dumps(meta))
        write_npz(arrays, Path(job.out) / shard_name(index))
    return len(job.todo)


def generate_pairs(out, sequences: Sequence[Path], load: Callable, align: Callable, config: PairConfig | None = None,
                   fusion: FusionConfig | None = None, progress: bool | None = None,
                   engine: EngineConfig | None = None) -> dict:
    """Write ``config.pairs`` pairs of each sequence into ``out``, one task per sequence on
    ``engine`` (default: here); returns the manifest.

    ``load(path)`` returns a sequence's frames (a sequence of :class:`reconstruct.types.RGBDFrame`);
    ``align(frames)`` its gravity-aligned frame (4x4 world_from_aligned, floor at y = 0). Both are
    picklable (module-level functions, or partials of them) when ``engine`` runs elsewhere."""
    from tqdm import tqdm

    config, fusion = config or PairConfig(), fusion or FusionConfig()
    out = Path(out)
    if not sequences:
        raise SettingError("{} needs at least one RGB-D sequence folder", "sequences")
    total = len(sequences) * config.pairs
    check_outputs([out / MANIFEST] + [out / shard_name(i) for i in range(total)], folders=[out], force=True)
    wanted = folder_config(sequences, config, fusion)
    _check_resume(out, wanted)
    out.mkdir(parents=True, exist_ok=True)
    jobs = []
    for s, path in enumerate(sequences):  # a sequence whose pairs are all there is not even read
        todo = tuple(i for i in range(config.pairs) if not (out / shard_name(s * config.pairs + i)).exists())
        if todo:
            jobs.append(SequenceJob(str(out.resolve()), s, str(Path(path).resolve()), todo, load, align, config, fusion))
    bar = tqdm(total=total, initial=total - sum(len(j.todo) for j in jobs), desc="sc-datagen pairs", unit="pair",
               file=sys.stderr, disable=not sys.stderr.isatty() if progress is None else not progress)
    with bar:
        for _, made in run_tasks(sequence_pairs, jobs, engine, name="sequence"):
            bar.update(made)
            write_manifest(out, total, wanted)
    return write_manifest(out, total, wanted)


def write_manifest(out: Path, total: int, config: dict) -> dict:
    """Index the finished pairs in ``out``."""
    return write_index(out, total, "train", config["pairs"]["seed"], config, config["fusion"]["levels"])


def _check_resume(out: Path, wanted: dict) -> None:
    old = recorded_manifest(out)
    if old is not None and old.get("config") != wanted:
        raise SettingError(f"{out}: holds pairs made from other sequences or settings; use another {{}}, or the "
                           "same sequences and settings to resume", "out")
