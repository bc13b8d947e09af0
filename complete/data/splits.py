"""One split of a dataset: an ``sc-datagen`` folder (``manifest.json`` and one shard per scene),
read and checked. numpy only."""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from complete.data.format import COMPLETE_SCAN_KEYS, FORMAT_VERSION, MANIFEST, VOLUME_KEYS, key
from reconstruct.runtime.errors import InputError
from reconstruct.runtime.outputs import write_json
from reconstruct.types import VoxelGrid
from semantics.labels import CLASSES, NUM_CLASSES


def shard_name(index: int) -> str:
    """The file of scene (or pair) ``index`` in a dataset folder."""
    return f"scene-{index:06d}.npz"


def read_meta(path) -> dict:
    """A shard's metadata (reads only that member)."""
    with np.load(path) as data:
        return json.loads(str(data["meta"]))


def code_version() -> str:
    """The package version, plus the git commit when running from a checkout."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        v = version("scancomplete-toolkit")
    except PackageNotFoundError:
        v = "unknown"
    head = Path(__file__).resolve().parents[2] / ".git"
    try:
        ref = (head / "HEAD").read_text().strip()
        commit = (head / ref[5:]).read_text().strip() if ref.startswith("ref: ") else ref
        v += f"+g{commit[:10]}"
    except OSError:
        pass
    return v


def recorded_manifest(out) -> dict | None:
    """The manifest already in a folder being generated into, or None when there is none (what a
    rerun checks its settings against before it adds scenes)."""
    path = Path(out) / MANIFEST
    if not path.exists():
        return None
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise InputError(f"{path}: not a readable manifest ({err}); remove it to re-index the folder") from None


def write_index(out, scenes: int, split: str, seed, config: dict, levels: int) -> dict:
    """Index the finished shards among the first ``scenes`` of ``out`` into its manifest (their
    metadata, counts and summed class histograms, with ``config`` as the folder's settings);
    returns the manifest."""
    out = Path(out)
    shards = [read_meta(out / shard_name(i)) for i in range(scenes) if (out / shard_name(i)).exists()]
    histogram = np.zeros((levels, NUM_CLASSES), np.int64)
    for s in shards:
        histogram += np.asarray(s["class_histogram"], np.int64)
    manifest = {
        "format_version": FORMAT_VERSION, "code_version": code_version(), "split": split, "seed": seed,
        "scenes_requested": scenes, "config": config,
        "counts": {"scenes": len(shards), "frames": sum(s["frames"] for s in shards),
                   "crops": [sum(s["crops"][lv] for s in shards) for lv in range(levels)]},
        "class_histogram": {f"level{lv}": dict(zip(CLASSES, histogram[lv].tolist())) for lv in range(levels)},
        "shards": shards,
    }
    write_json(manifest, out / MANIFEST)
    return manifest


def read_manifest(root) -> dict:
    """The manifest of a dataset folder, checked for its format version."""
    path = Path(root) / MANIFEST
    if not path.exists():
        raise InputError(f"{root}: no manifest.json; expected a folder written by sc-datagen")
    try:
        manifest = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise InputError(f"{path}: not a readable manifest ({err})") from None
    if manifest.get("format_version") != FORMAT_VERSION:
        raise InputError(f"{path}: dataset format {manifest.get('format_version')!r}, this code reads "
                         f"format {FORMAT_VERSION}; regenerate it with this version's sc-datagen")
    return manifest


def crop_size(manifest: dict, level: int) -> tuple[int, int, int]:
    """The crop size (voxels) at ``level`` of a dataset folder's manifest: the procedural data's
    (``config.crops.sizes``) or a folder of real scans' pairs' (``config.pairs.crop_sizes``)."""
    config = manifest.get("config", {})
    sizes = config.get("crops", {}).get("sizes") or config.get("pairs", {}).get("crop_sizes")
    if not sizes or level >= len(sizes):
        raise InputError(f"dataset manifest names no crop size for level {level}; regenerate it with sc-datagen")
    return tuple(int(v) for v in sizes[level])


def load_shard(path, keys) -> dict:
    """The members ``keys`` of one shard (those present), decoded."""
    try:
        with np.load(path) as data:
            return {k: data[k] for k in keys if k in data.files}
    except (OSError, ValueError, EOFError) as err:
        raise InputError(f"{path}: unreadable shard ({err}); delete it and rerun sc-datagen to regenerate it") from None


@dataclass(frozen=True)
class Split:
    """A dataset folder's manifest and its shards, checked to be there."""

    root: Path
    manifest: dict
    #: The hierarchy level that is evaluated, seen as level 0: :meth:`load` serves the shard's level
    #: ``level + l`` as level ``l``, so every method and metric runs unchanged on a coarser level
    #: (the ablations at 9.4 cm, ``sc-predict --level 1``).
    level: int = 0

    @property
    def shards(self) -> list[dict]:
        """Per scene, the manifest's record (``file``, ``seed``, ...)."""
        return self.manifest["shards"]

    @property
    def levels(self) -> int:
        """Levels from :attr:`level` up to the coarsest."""
        return len(self.manifest["counts"]["crops"]) - self.level

    def load(self, shard: dict, levels: int | None = None) -> dict:
        """The shard's volumes, origins and voxel sizes of its first ``levels`` levels (all), from
        :attr:`level` on, keyed as levels 0, 1, ... (with the complete scan's targets, also their
        known mask and the paper's target)."""
        names = list(VOLUME_KEYS) + ["origin", "voxel_size"]
        count = self.levels if levels is None else levels
        wanted = {key(lv + self.level, n): key(lv, n) for lv in range(count) for n in names}
        optional = {key(lv + self.level, n): key(lv, n) for lv in range(count) for n in COMPLETE_SCAN_KEYS}
        path = self.root / shard["file"]
        arrays = load_shard(path, list(wanted) + list(optional))
        wanted.update({k: v for k, v in optional.items() if k in arrays})
        missing = sorted(set(wanted) - set(arrays))
        if missing:
            raise InputError(f"{path}: lacks {', '.join(missing)}; expected a format {FORMAT_VERSION} shard")
        return {wanted[k]: v for k, v in arrays.items()}


def read_split(root, level: int = 0) -> Split:
    """The sc-datagen folder ``root``: its manifest (format checked) and every shard it lists,
    evaluated at hierarchy ``level`` (see :attr:`Split.level`)."""
    root = Path(root)
    if not root.is_dir():
        raise InputError(f"{root}: no such folder (expected a dataset folder written by sc-datagen)")
    manifest = read_manifest(root)
    if not manifest.get("shards"):
        raise InputError(f"{root / 'manifest.json'}: lists no scenes")
    for shard in manifest["shards"]:
        if not (root / shard["file"]).is_file():
            raise InputError(f"{root / shard['file']}: listed in manifest.json but missing")
    levels = len(manifest["counts"]["crops"])
    if not 0 <= level < levels:
        raise InputError(f"{root}: holds levels 0..{levels - 1}; cannot evaluate level {level}")
    return Split(root, manifest, level)


def level_grid(arrays: dict, level: int = 0) -> VoxelGrid:
    """A shard's input scan at ``level`` as a :class:`VoxelGrid` (scene frame: y up, axes the
    identity; no colour or weight)."""
    return VoxelGrid(arrays[key(level, "input_tsdf")].astype(np.float32), arrays[key(level, "known")].astype(bool),
                     float(arrays[key(level, "voxel_size")]), np.asarray(arrays[key(level, "origin")], np.float64))


def grid_bounds(arrays: dict, level: int = 0) -> np.ndarray:
    """(2, 3) min and max corner, metres, of the space the level's voxels cover."""
    vs = float(arrays[key(level, "voxel_size")])
    origin = np.asarray(arrays[key(level, "origin")], np.float64)
    shape = np.array(arrays[key(level, "known")].shape)
    return np.stack([origin - vs / 2, origin + (shape - 0.5) * vs])
