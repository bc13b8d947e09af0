"""The one home of ScanComplete's data format: shard keys, format version, truncation, and the
network's input encoding (grid -> channels).

Everything that writes or reads training data (``sc-datagen``, :mod:`complete.data`) and
everything that feeds the network (training and inference) goes through this module, so a fused
scan and a shard cannot be encoded differently. numpy only: no Open3D, no torch.

Shard layout (format :data:`FORMAT_VERSION`), one ``scene-NNNNNN.npz`` per scene, every split:

* per level ``l`` (0 = finest, 4.7 cm), the **whole-scene volumes** on the level's grid
  (``X, Y, Z``, y up, the scene's own frame):
  ``l{l}_input_tsdf`` float16 voxels in [-3, 3] (-3 where unknown), ``l{l}_known`` bool,
  ``l{l}_target_tdf`` float16 voxels in [0, 3], ``l{l}_target_labels`` uint8 class ids,
  ``l{l}_origin`` (3,) float64 metres (centre of voxel 0), ``l{l}_voxel_size`` float64 metres;
* ``l{l}_crops`` (N, 3) int64: the start voxel of each training crop that the data generator's
  rules picked (Dai et al. 2018, Sec. 4); crops are cut from the volumes when read. Starts are
  even, so a crop nests in the coarser level's voxels (coarse start = start // 2); they may lie
  partly outside the volume, which then reads as unknown input and empty target;
* with the complete scan's targets (``sc-datagen --targets complete-scan``,
  :mod:`complete.synth.visibility`), ``l{l}_target_tdf`` and ``l{l}_target_labels`` are those of the
  surfaces visible from the rooms' free space, and each level also holds ``l{l}_target_known``
  bool (the voxels a complete scan observes: a loss ignores the others) and the paper's target,
  the complete mesh's TDF, as ``l{l}_paper_tdf`` float16 and ``l{l}_paper_labels`` uint8;
* ``meta``: a JSON string (seed, rooms, extent, frames, crop counts, class histograms, timings).

Format 2 stores whole volumes in every split (format 1 stored only crops in train and val), so
that a finer level can be trained on the coarser level's *predictions*, computed over the whole
scene with its full spatial context (the paper's "pred. train" variant).
"""
from __future__ import annotations

import numpy as np

from reconstruct.types import TRUNCATION_VOXELS
from semantics.labels import NUM_CLASSES, STRUCTURAL

#: Version of the shard layout above; folders of another version are refused with a clear message.
FORMAT_VERSION = 2
MANIFEST = "manifest.json"
#: ScanComplete truncates the input TSDF and the target TDF at 3 voxels (Dai et al. 2018, Sec. 4).
TRUNCATION = TRUNCATION_VOXELS

#: Per-level volume members of a shard, and the array each holds.
VOLUME_KEYS = ("input_tsdf", "known", "target_tdf", "target_labels")
#: Per-level volume members of shards with the complete scan's targets (see above).
COMPLETE_SCAN_KEYS = ("target_known", "paper_tdf", "paper_labels")
#: Number of input channels of the partial scan (see :func:`encode_scan`).
SCAN_CHANNELS = 2
#: Channels that carry a prediction (coarser level's, or earlier voxel groups'): TDF / 3 and the
#: one-hot class (see :func:`encode_prediction`).
PREDICTION_CHANNELS = 1 + NUM_CLASSES
#: Training crop size (x, y, z) in voxels per level, finest first: the paper's crops, all 3 m tall
#: (Dai et al. 2018, Sec. 4), at 4.7, 9.4 and 18.8 cm. The data generator cuts these, the pairs of
#: real scans too, and per-scan adaptation trains on the finest.
CROP_SIZES = ((32, 64, 32), (32, 32, 32), (32, 16, 32))


def key(level: int, name: str) -> str:
    """The shard member of ``name`` (a :data:`VOLUME_KEYS` entry, ``origin``, ``voxel_size`` or
    ``crops``) at hierarchy level ``level``."""
    return f"l{level}_{name}"


def level_members(arrays: dict, level: int) -> dict:
    """The members of a shard's ``arrays`` at hierarchy level ``level``, under their keys."""
    prefix = key(level, "")
    return {k: v for k, v in arrays.items() if k.startswith(prefix)}


def encode_scan(tsdf: np.ndarray, known: np.ndarray) -> np.ndarray:
    """The partial scan as the network reads it: (2, X, Y, Z) float32, channel 0 the TSDF / 3
    (in [-1, 1]; -1 where unknown), channel 1 the known mask (1 observed, 0 not).

    ``tsdf`` is in voxel units (any float dtype; shards keep float16), ``known`` bool."""
    if tsdf.shape != known.shape or tsdf.ndim < 3:
        raise ValueError(f"tsdf {tsdf.shape} and known {known.shape} must be volumes of one shape")
    out = np.empty((SCAN_CHANNELS,) + tsdf.shape, np.float32)
    np.divide(tsdf, TRUNCATION, out=out[0], casting="unsafe")
    np.clip(out[0], -1.0, 1.0, out=out[0])
    out[0][~known] = -1.0
    out[1] = known
    return out


def encode_grid(grid) -> np.ndarray:
    """:func:`encode_scan` of a fused :class:`reconstruct.types.VoxelGrid`."""
    return encode_scan(grid.tsdf, grid.known)


def encode_levels(arrays: dict, levels, crop=None) -> list[np.ndarray]:
    """The network's input at each of ``levels`` (level ids, in the order given; finest first for
    :meth:`complete.network.hierarchy.ScanComplete.complete_levels`) from a shard's ``arrays``:
    :func:`encode_scan` of the level's input TSDF and known mask.

    ``crop``: (start, size) in level-0 voxels, or None for the whole volumes; level ``l`` then
    reads the :func:`window` ``start // 2**l``, ``size // 2**l`` (unknown where it leaves the volume)."""
    out = []
    for lv in levels:
        tsdf, known = arrays[key(lv, "input_tsdf")], arrays[key(lv, "known")]
        if crop is not None:
            start, size = [a // 2 ** lv for a in crop[0]], [b // 2 ** lv for b in crop[1]]
            tsdf, known = window(tsdf, start, size, FILL["input_tsdf"]), window(known, start, size, FILL["known"])
        out.append(encode_scan(tsdf, known))
    return out


def encode_prediction(tdf: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """A TDF (voxels, [0, 3]) and class ids as network input: (13, X, Y, Z) float32, channel 0
    TDF / 3 in [0, 1], channels 1.. the one-hot class (``semantics.CLASSES`` order)."""
    out = np.zeros((PREDICTION_CHANNELS,) + tdf.shape, np.float32)
    np.divide(tdf, TRUNCATION, out=out[0], casting="unsafe")
    np.clip(out[0], 0.0, 1.0, out=out[0])
    lab = np.asarray(labels).astype(np.intp)
    np.put_along_axis(out[1:], lab[None], 1.0, axis=0)
    return out


def window(array: np.ndarray, start, size, fill) -> np.ndarray:
    """``array[start : start + size]`` on the first three axes, ``fill`` where it leaves the array."""
    out = np.full(tuple(int(s) for s in size) + array.shape[3:], fill, array.dtype)
    src = tuple(slice(max(0, int(s)), min(n, int(s) + int(c))) for s, c, n in zip(start, size, array.shape))
    dst = tuple(slice(r.start - int(s), r.stop - int(s)) for r, s in zip(src, start))
    if all(r.stop > r.start for r in src):
        out[dst] = array[src]
    return out


#: A crop's surface, when crops are chosen: the voxels whose target TDF is below this, voxels.
CROP_SURFACE_VOXELS = 1.0


def holds_surface(tdf: np.ndarray) -> bool:
    """True if a crop's target TDF has any surface (:data:`CROP_SURFACE_VOXELS`)."""
    return bool(np.any(tdf < CROP_SURFACE_VOXELS))


def holds_object(labels: np.ndarray, tdf: np.ndarray) -> bool:
    """True if a crop's target holds surface of a non-structural class: the crops that the data
    generator keeps and that training redraws for (Dai et al. 2018, Sec. 4)."""
    surface = labels[tdf < CROP_SURFACE_VOXELS]
    return bool(np.any((surface != 0) & ~np.isin(surface, list(STRUCTURAL))))


#: What lies outside a volume: unknown input, empty target (unknown to a complete scan too).
FILL = {"input_tsdf": np.float16(-TRUNCATION), "known": False, "target_tdf": np.float16(TRUNCATION),
        "target_labels": np.uint8(0), "target_known": False, "paper_tdf": np.float16(TRUNCATION),
        "paper_labels": np.uint8(0), "teacher_tdf": np.float16(TRUNCATION), "teacher_labels": np.uint8(0)}


def pack_level(level: int, grid, target_tdf: np.ndarray, target_labels: np.ndarray,
               crop_starts: np.ndarray, target_known: np.ndarray | None = None,
               paper: tuple[np.ndarray, np.ndarray] | None = None) -> dict:
    """One level's shard members from its fused grid, its targets and its crops' starts; with the
    complete scan's targets, also their known mask and the paper's (tdf, labels)."""
    arrays = {key(level, "input_tsdf"): grid.tsdf.astype(np.float16), key(level, "known"): grid.known,
              key(level, "target_tdf"): target_tdf.astype(np.float16),
              key(level, "target_labels"): target_labels.astype(np.uint8),
              key(level, "origin"): np.asarray(grid.origin, np.float64),
              key(level, "voxel_size"): np.float64(grid.voxel_size),
              key(level, "crops"): np.asarray(crop_starts, np.int64).reshape(-1, 3)}
    if target_known is not None:
        arrays[key(level, "target_known")] = np.asarray(target_known, bool)
    if paper is not None:
        arrays[key(level, "paper_tdf")] = paper[0].astype(np.float16)
        arrays[key(level, "paper_labels")] = paper[1].astype(np.uint8)
    return arrays
