"""Torch datasets over ``sc-datagen`` shards (numpy + torch only; no Open3D).

Shards hold whole-scene volumes at every level (:mod:`complete.data.format`); crops are cut when read.

* :class:`SceneDataset`: the whole-scene volumes of any split, per scene and level.
* :class:`CropDataset`: the crops that the data generator picked (deterministic: validation).
* :class:`RandomCrops`: crops at random places of whole scenes held in memory, with the paper's
  height jitter, a pure function of (seed, index) so that a resumed training run sees the same
  crops (training).

Every sample is a dict of tensors for a crop (or volume) of X x Y x Z voxels:

* ``input``: (2, X, Y, Z) float32, the partial scan as :func:`complete.data.format.encode_scan` encodes
  it (TSDF / 3, known);
* ``target_tdf``: (1, X, Y, Z) float32 voxels in [0, 3]; ``target_labels``: (X, Y, Z) int64;
* for every level but the coarsest, ``coarse``: (13, X/2, Y/2, Z/2) float32, the next coarser
  level's TDF and classes over the same region (:func:`complete.data.format.encode_prediction`): its
  *predictions* when the dataset was given them (``coarse=``, "pred. train" in the paper), else
  its target.
"""
from __future__ import annotations

from collections import OrderedDict
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from complete.data.format import (FILL, TRUNCATION, VOLUME_KEYS, encode_prediction, encode_scan, holds_object,
                                  holds_surface, key, window)
from complete.data.splits import crop_size, load_shard, read_manifest
from reconstruct.runtime.errors import InputError


def level_keys(level: int, levels: int) -> tuple[str, ...]:
    """Shard members that a sample of ``level`` reads (its volumes, crops and the coarser target)."""
    keys = [key(level, k) for k in VOLUME_KEYS + ("target_known", "crops", "origin", "voxel_size")]
    if level + 1 < levels:
        keys += [key(level + 1, "target_tdf"), key(level + 1, "target_labels")]
    return tuple(keys)


def cut_sample(arrays: dict, level: int, start, size, coarse: tuple[np.ndarray, np.ndarray] | None = None) -> dict:
    """Tensors of the crop of ``size`` voxels at ``start`` (whole volume: ``start`` 0 and the
    volume's size) of ``level``, from a shard's ``arrays``; ``coarse``: the coarser level's
    (tdf, labels) over the whole scene to condition on, else its target if the arrays hold it. A
    ``teacher_tdf``/``teacher_labels`` member (per-scan adaptation's unadapted prediction) is cut too."""
    cut = {name: window(arrays[key(level, name)], start, size, FILL[name]) for name in VOLUME_KEYS}
    sample = {
        "input": torch.from_numpy(encode_scan(cut["input_tsdf"], cut["known"])),
        "target_tdf": torch.from_numpy(cut["target_tdf"].astype(np.float32)[None]),
        "target_labels": torch.from_numpy(cut["target_labels"].astype(np.int64)),
    }
    if key(level, "target_known") in arrays:  # the complete scan's targets: a loss ignores the rest
        sample["target_known"] = torch.from_numpy(window(arrays[key(level, "target_known")], start, size,
                                                         FILL["target_known"]))
    for name, dtype in (("teacher_tdf", np.float32), ("teacher_labels", np.int64)):  # per-scan adaptation's
        if key(level, name) in arrays:
            sample[name] = torch.from_numpy(window(arrays[key(level, name)], start, size, FILL[name]).astype(dtype))
    if "labeled" in arrays:  # set by the loader: False for a real scan's pair, whose labels are all empty
        sample["labeled"] = torch.tensor(bool(arrays["labeled"]))
    if coarse is None and key(level + 1, "target_tdf") in arrays:
        coarse = arrays[key(level + 1, "target_tdf")], arrays[key(level + 1, "target_labels")]
    if coarse is not None:
        half_start, half = np.asarray(start) // 2, (np.asarray(size) + 1) // 2
        tdf = window(coarse[0], half_start, half, np.float16(TRUNCATION))
        labels = window(coarse[1], half_start, half, np.uint8(0))
        sample["coarse"] = torch.from_numpy(encode_prediction(tdf, labels))
    return sample


class _ShardCache:
    """The last ``size`` shards' arrays, decoded."""

    def __init__(self, root: Path, keys: tuple[str, ...], size: int):
        self.root, self.keys, self.size = root, keys, max(1, size)
        self._cache: OrderedDict[str, dict] = OrderedDict()
        self.decodes = 0  #: shards decoded so far (a cache miss each)

    def get(self, name: str) -> dict:
        if name in self._cache:
            self._cache.move_to_end(name)
            return self._cache[name]
        arrays = load_shard(self.root / name, self.keys)
        self.decodes += 1
        self._cache[name] = arrays
        while len(self._cache) > self.size:
            self._cache.popitem(last=False)
        return arrays


def _check_level(manifest: dict, root, level: int) -> int:
    levels = len(manifest["counts"]["crops"])
    if not 0 <= level < levels:
        raise InputError(f"{root}: level must be in [0, {levels - 1}], got {level}")
    return levels


class CropDataset(Dataset):
    """The crops of hierarchy level ``level`` (0 = finest, 4.7 cm) that ``sc-datagen`` picked
    (sizes from the manifest: :data:`complete.data.format.CROP_SIZES` by default), read lazily:
    a shard is decoded when one of its crops is asked for, and the last ``cache_shards`` are kept
    (pass :meth:`shard_order` as the sampler to decode each shard once per epoch).

    ``coarse``: per shard file name, the coarser level's predicted (tdf, labels) over the whole
    scene, to condition on instead of its target.
    """

    def __init__(self, root, level: int, cache_shards: int = 4, coarse: dict | None = None):
        self.root = Path(root)
        self.manifest = read_manifest(self.root)
        levels = _check_level(self.manifest, root, level)
        self.level = level
        self.size = crop_size(self.manifest, level)
        self.index = [(s["file"], k) for s in self.manifest["shards"] for k in range(s["crops"][level])]
        self.coarse = coarse
        self._cache = _ShardCache(self.root, level_keys(level, levels), cache_shards)

    @property
    def decodes(self) -> int:
        """How many shards were decoded so far."""
        return self._cache.decodes

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, i: int) -> dict:
        name, k = self.index[i]
        arrays = self._cache.get(name)
        coarse = self.coarse[name] if self.coarse is not None else None
        return cut_sample(arrays, self.level, arrays[key(self.level, "crops")][k], self.size, coarse)

    def shard_order(self, generator: torch.Generator | None = None) -> list[int]:
        """All sample indices, shards in random order and samples shuffled within each shard:
        pass it as a DataLoader ``sampler`` so each shard is decoded once per epoch."""
        by_shard: OrderedDict[str, list[int]] = OrderedDict()
        for i, (name, _) in enumerate(self.index):
            by_shard.setdefault(name, []).append(i)
        groups = list(by_shard.values())
        order = []
        for g in torch.randperm(len(groups), generator=generator).tolist():
            order += [groups[g][j] for j in torch.randperm(len(groups[g]), generator=generator).tolist()]
        return order


class SceneDataset(Dataset):
    """Whole-scene volumes of a dataset folder (any split): per scene, a list (finest first) of
    per-level sample dicts (see the module docstring; ``coarse`` is the coarser level's target)
    with ``origin`` (3,) metres and ``voxel_size`` added."""

    def __init__(self, root):
        self.root = Path(root)
        self.manifest = read_manifest(self.root)
        self.shards = [s["file"] for s in self.manifest["shards"]]
        self.levels = len(self.manifest["counts"]["crops"])

    def __len__(self) -> int:
        return len(self.shards)

    def volumes(self, i: int, level: int) -> dict:
        """The raw arrays of scene ``i`` that a sample of ``level`` reads (numpy, as stored)."""
        _check_level(self.manifest, self.root, level)
        return load_shard(self.root / self.shards[i], level_keys(level, self.levels))

    def __getitem__(self, i: int) -> list[dict]:
        keys = sorted({k for lv in range(self.levels) for k in level_keys(lv, self.levels)})
        a = load_shard(self.root / self.shards[i], keys)
        out = []
        for lv in range(self.levels):
            shape = a[key(lv, "known")].shape
            out.append(dict(cut_sample(a, lv, (0, 0, 0), shape), origin=a[key(lv, "origin")],
                            voxel_size=float(a[key(lv, "voxel_size")])))
        return out


class RandomCrops(Dataset):
    """Training crops of ``size`` voxels at random places of whole scenes, for level ``level``.

    ``scenes``: per scene, the arrays that :meth:`SceneDataset.volumes` returns, held in memory;
    ``coarse``: per scene, the coarser level's predicted (tdf, labels), or None to condition on its
    target. Sample ``i`` is a pure function of ``(seed, i)``: the scene, the horizontal place
    (uniform, starts even so that crops nest in the coarser level), and the height jitter, a
    shift up by 0 to ``jitter_m`` metres (Dai et al. 2018: 0-0.1875 m), in whole voxels at this
    level, even ones below the coarsest level. Crops without surface (target TDF < 1 nowhere) are
    redrawn; with ``object_bias`` > 0 that share of crops is redrawn (up to 8 times) until it
    holds a non-structural object. ``scene_weights``: the relative chance of each scene (default
    uniform).
    """

    def __init__(self, scenes: list[dict], level: int, size, length: int, seed: int = 0,
                 coarse: list | None = None, jitter_m: float = 0.1875, object_bias: float = 0.5,
                 coarsest: bool = False, scene_weights=None):
        if not scenes:
            raise InputError("RandomCrops needs at least one scene")
        self.scene_p = None
        if scene_weights is not None:
            w = np.asarray(scene_weights, np.float64)
            if w.shape != (len(scenes),) or (w < 0).any() or w.sum() <= 0:
                raise InputError(f"RandomCrops: expected {len(scenes)} non-negative scene weights, got {w.shape}")
            self.scene_p = w / w.sum()
        self.scenes, self.level, self.size = scenes, level, tuple(int(s) for s in size)
        if any(s % 2 for s in self.size):
            raise InputError(f"crop sizes must be even (voxel groups are 2x2x2 cells), got {self.size}")
        self.length, self.seed, self.coarse = int(length), int(seed), coarse
        vs = float(scenes[0][key(level, "voxel_size")])
        self.step = 1 if coarsest else 2
        self.max_jitter = int(round(jitter_m / vs)) // self.step * self.step
        self.object_bias = object_bias

    def __len__(self) -> int:
        return self.length

    def _draw(self, rng, scene: dict) -> np.ndarray:
        shape = np.array(scene[key(self.level, "known")].shape)
        size = np.array(self.size)
        lo = -(size // 2)
        hi = np.maximum(lo + 1, shape - size // 2)
        start = rng.integers(lo, hi)
        start -= start % 2
        start[1] = int(rng.integers(0, self.max_jitter // self.step + 1)) * self.step
        return start

    def start_of(self, i: int) -> tuple[int, np.ndarray]:
        """The scene index and start voxel of sample ``i``."""
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, int(i)]))
        want_object = rng.random() < self.object_bias
        best = None
        for attempt in range(8):
            s = int(rng.integers(len(self.scenes)) if self.scene_p is None
                    else rng.choice(len(self.scenes), p=self.scene_p))
            scene = self.scenes[s]
            start = self._draw(rng, scene)
            tdf = window(scene[key(self.level, "target_tdf")], start, self.size, FILL["target_tdf"])
            if not holds_surface(tdf):
                continue
            best = best or (s, start)
            if not want_object:
                return s, start
            labels = window(scene[key(self.level, "target_labels")], start, self.size, FILL["target_labels"])
            if holds_object(labels, tdf):
                return s, start
        return best if best is not None else (s, start)

    def __getitem__(self, i: int) -> dict:
        s, start = self.start_of(i)
        coarse = self.coarse[s] if self.coarse is not None else None
        return cut_sample(self.scenes[s], self.level, start, self.size, coarse)
