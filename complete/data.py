"""Torch datasets over ``sc-datagen`` shards, read lazily (numpy + torch only; no Open3D).

:class:`CropDataset` serves the training crops of one hierarchy level; :class:`SceneDataset` the
whole-scene volumes of a test split. Both index ``manifest.json`` up front and open a shard only
when one of its samples is asked for, keeping the few most recent shards decoded (shuffle within
shards, see :meth:`CropDataset.shard_order`, to make the most of that cache).
"""
from __future__ import annotations

import json
from collections import OrderedDict
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from reconstruct.errors import InputError

from .synth.datagen import FORMAT_VERSION, MANIFEST


def read_manifest(root) -> dict:
    """The manifest of a dataset folder, checked for its format version."""
    path = Path(root) / MANIFEST
    if not path.exists():
        raise InputError(f"{root}: no manifest.json; expected a folder written by sc-datagen")
    manifest = json.loads(path.read_text())
    if manifest.get("format_version") != FORMAT_VERSION:
        raise InputError(f"{path}: dataset format {manifest.get('format_version')!r}, this code reads "
                         f"format {FORMAT_VERSION}; regenerate it with this version's sc-datagen")
    return manifest


def _sample(arrays, level: int, index=Ellipsis) -> dict:
    """Tensors of one crop (``index``) or of a whole volume (``Ellipsis``) of level ``level``."""
    p = f"l{level}_"
    sample = {
        "input": torch.from_numpy(np.stack([arrays[p + "input_tsdf"][index].astype(np.float32) / 3,
                                            arrays[p + "known"][index].astype(np.float32)])),
        "target_tdf": torch.from_numpy(arrays[p + "target_tdf"][index].astype(np.float32)[None]),
        "target_labels": torch.from_numpy(arrays[p + "target_labels"][index].astype(np.int64)),
    }
    if p + "coarse_tdf" in arrays:
        sample["coarse_tdf"] = torch.from_numpy(arrays[p + "coarse_tdf"][index].astype(np.float32)[None])
        sample["coarse_labels"] = torch.from_numpy(arrays[p + "coarse_labels"][index].astype(np.int64))
    return sample


class _ShardCache:
    """The last ``size`` shards' arrays of one level, decoded."""

    def __init__(self, root: Path, keys: tuple[str, ...], size: int):
        self.root, self.keys, self.size = root, keys, max(1, size)
        self._cache: OrderedDict[str, dict] = OrderedDict()

    def get(self, name: str) -> dict:
        if name in self._cache:
            self._cache.move_to_end(name)
            return self._cache[name]
        path = self.root / name
        try:
            with np.load(path) as data:
                arrays = {k: data[k] for k in self.keys if k in data.files}
        except (OSError, ValueError) as err:
            raise InputError(f"{path}: unreadable shard ({err}); delete it and rerun sc-datagen to regenerate it") from None
        self._cache[name] = arrays
        while len(self._cache) > self.size:
            self._cache.popitem(last=False)
        return arrays


class CropDataset(Dataset):
    """Training crops of hierarchy level ``level`` (0 = finest, 4.7 cm) from a train/val folder.

    Each sample is a dict of tensors (shapes for a crop of X x Y x Z voxels):

    * ``input``: (2, X, Y, Z) float32, the partial scan: TSDF / 3 (in [-1, 1]; -1 where unknown)
      and the known mask;
    * ``target_tdf``: (1, X, Y, Z) float32 voxels, in [0, 3];
    * ``target_labels``: (X, Y, Z) int64 class ids;
    * for levels but the coarsest, ``coarse_tdf`` (1, X/2, Y/2, Z/2) float32 and ``coarse_labels``
      (X/2, Y/2, Z/2) int64, the next coarser level's target over the same region.
    """

    def __init__(self, root, level: int, cache_shards: int = 4):
        self.root = Path(root)
        self.manifest = read_manifest(self.root)
        if self.manifest["split"] == "test":
            raise InputError(f"{root}: a test split holds whole scenes; use SceneDataset")
        levels = len(self.manifest["counts"]["crops"])
        if not 0 <= level < levels:
            raise InputError(f"level must be in [0, {levels - 1}], got {level}")
        self.level = level
        self.index = [(s["file"], k) for s in self.manifest["shards"] for k in range(s["crops"][level])]
        p = f"l{level}_"
        self._keys = tuple(p + k for k in ("input_tsdf", "known", "target_tdf", "target_labels",
                                           "coarse_tdf", "coarse_labels"))
        self._cache = _ShardCache(self.root, self._keys, cache_shards)

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, i: int) -> dict:
        name, k = self.index[i]
        return _sample(self._cache.get(name), self.level, k)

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
    """Whole-scene volumes of a test folder: per scene, a list (finest first) of per-level dicts
    with ``input`` (2, X, Y, Z), ``target_tdf`` (1, X, Y, Z), ``target_labels`` (X, Y, Z),
    ``origin`` (3,) metres and ``voxel_size``."""

    def __init__(self, root):
        self.root = Path(root)
        self.manifest = read_manifest(self.root)
        if self.manifest["split"] != "test":
            raise InputError(f"{root}: a {self.manifest['split']} split holds crops; use CropDataset")
        self.shards = [s["file"] for s in self.manifest["shards"]]
        self.levels = len(self.manifest["counts"]["crops"])

    def __len__(self) -> int:
        return len(self.shards)

    def __getitem__(self, i: int) -> list[dict]:
        with np.load(self.root / self.shards[i]) as a:
            return [dict(_sample(a, lv), origin=a[f"l{lv}_origin"], voxel_size=float(a[f"l{lv}_voxel_size"]))
                    for lv in range(self.levels)]
