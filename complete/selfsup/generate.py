"""A training folder of self-supervised pairs from RGB-D sequences (``sc-datagen --rgbd``).

Shard ``scene-NNNNNN.npz`` number ``s * pairs + i`` is pair ``i`` of sequence ``s`` (in the order
given), in the layout of :mod:`complete.data.format`; ``manifest.json`` indexes the finished ones
like a procedural split's, with ``"source": "rgbd"`` and the sequences in its config. A rerun
skips the shards already there (a sequence whose pairs are all there is not even read) and
refuses a folder made from other sequences or settings.
"""
from __future__ import annotations

import json
import logging
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict
from pathlib import Path

import numpy as np

from complete.data.format import MANIFEST
from complete.data.splits import recorded_manifest, shard_name, write_index
from complete.selfsup.pairs import PairConfig, fuse_sequence, make_pairs
from reconstruct.fusion import FusionConfig
from reconstruct.runtime.errors import InputError
from reconstruct.runtime.outputs import check_outputs, write_npz
from semantics.labels import NUM_CLASSES

log = logging.getLogger(__name__)


def folder_config(sequences: Sequence[Path], config: PairConfig, fusion: FusionConfig) -> dict:
    """What a folder of pairs depends on (its manifest's ``config``)."""
    return json.loads(json.dumps({"source": "rgbd", "sequences": [str(Path(s).resolve()) for s in sequences],
                                  "pairs": asdict(config), "fusion": asdict(fusion)}))


def generate_pairs(out, sequences: Sequence[Path], load: Callable, align: Callable, config: PairConfig | None = None,
                   fusion: FusionConfig | None = None, progress: bool | None = None) -> dict:
    """Write ``config.pairs`` pairs of each sequence into ``out``; returns the manifest.

    ``load(path)`` returns a sequence's frames (a sequence of :class:`reconstruct.types.RGBDFrame`);
    ``align(frames)`` its gravity-aligned frame (4x4 world_from_aligned, floor at y = 0)."""
    from tqdm import tqdm

    config, fusion = config or PairConfig(), fusion or FusionConfig()
    out = Path(out)
    if not sequences:
        raise InputError("--rgbd needs at least one RGB-D sequence folder")
    total = len(sequences) * config.pairs
    check_outputs([out / MANIFEST] + [out / shard_name(i) for i in range(total)], folders=[out], force=True)
    wanted = folder_config(sequences, config, fusion)
    _check_resume(out, wanted)
    out.mkdir(parents=True, exist_ok=True)
    bar = tqdm(total=total, desc="sc-datagen pairs", unit="pair", file=sys.stderr,
               disable=not sys.stderr.isatty() if progress is None else not progress)
    for s, path in enumerate(sequences):
        todo = [i for i in range(config.pairs) if not (out / shard_name(s * config.pairs + i)).exists()]
        bar.update(config.pairs - len(todo))
        if not todo:
            continue
        t = time.perf_counter()
        frames = load(path)
        frames = [frames[i] for i in range(len(frames))]  # read once: each pair fuses a part of them again
        seq = fuse_sequence(frames, align(frames), fusion)
        log.info("%s: %d frames read and fused in %.1f s", path, len(frames), time.perf_counter() - t)
        for i, indices, arrays, meta in make_pairs(seq, config, todo):
            index = s * config.pairs + i
            meta.update(file=shard_name(index), index=index, seed=config.seed, sequence=str(path),
                        frame_indices=indices.tolist(),
                        class_histogram=[[0] * NUM_CLASSES for _ in range(fusion.levels)])
            arrays["meta"] = np.array(json.dumps(meta))
            write_npz(arrays, out / shard_name(index))
            bar.update(1)
        write_manifest(out, total, wanted)
    bar.close()
    return write_manifest(out, total, wanted)


def write_manifest(out: Path, total: int, config: dict) -> dict:
    """Index the finished pairs in ``out``."""
    return write_index(out, total, "train", config["pairs"]["seed"], config, config["fusion"]["levels"])


def _check_resume(out: Path, wanted: dict) -> None:
    old = recorded_manifest(out)
    if old is not None and old.get("config") != wanted:
        raise InputError(f"{out}: holds pairs made from other sequences or settings; use another --out-dir, or the "
                         "same sequences and settings to resume")
