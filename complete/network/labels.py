"""The label head: the finest level's labels re-chosen from every level's semantic logits.

Each level's network labels its voxels from what it sees at its own voxel size. The finest
level's semantic head sees the least context (a wardrobe's front is a wall to it at 4.7 cm), and
the coarser levels' labels reach it only through its input. The label head is a small per-voxel
network that reads, at each voxel the finest level labels non-empty (:func:`label_features`):

* the log-probabilities of the finest level's logits, and of levels 1 and 2 at the voxel's parent
  cells (nearest, no interpolation);
* the mean of the finest level's log-probabilities over the predicted surface voxels (TDF below
  :data:`semantics.labels.SURFACE_VOXELS`) in cubes of radius 1 and 2 voxels around it
  (:data:`NEIGHBOURHOODS`);
* the predicted TDF / 3, and the scan's encoding at the voxel (TSDF / 3, known).

It outputs the class's logits; the voxel's label is the best non-empty class of them plus the
label rule's bias (``labels.json``'s ``decode``, fitted by ``sc-calibrate`` on the head's
logits). Where the finest level's own (unbiased) label is empty, the label stays empty: the head
chooses which class a voxel is, never whether it holds surface, and it never changes the TDF or
what the later voxel groups are fed, so the geometry is the network's alone.

It is trained (:mod:`complete.training.labels`) after the levels, on the training split's
visible voxels with the levels frozen, and kept beside them as ``labels.safetensors`` +
``labels.json``, in the format of :mod:`complete.network.checkpoints`; a weights folder without
those files has no head and decodes as before. The label rule is kept with the logits it applies
to (:func:`label_rule`): in ``labels.json`` beside a head, else in ``level0.json``.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from complete.network.checkpoints import (decode_record, label_bias, level_files, load_state, read_json,
                                          read_level_json, read_tensors, write_decode, write_weights)
from reconstruct.runtime.errors import CheckpointError
from reconstruct.runtime.outputs import outputs_together
from semantics.labels import NUM_CLASSES, SURFACE_VOXELS

HEAD_FORMAT = "scancomplete-label-head"
HEAD_VERSION = 1
#: Radii (voxels) of the cubes over which the finest level's log-probabilities are averaged.
NEIGHBOURHOODS = (1, 2)
#: Voxels the head labels per batch at inference (bounds its memory: about 1 KB a voxel).
BATCH_VOXELS = 1 << 18


@dataclass(frozen=True)
class LabelHeadConfig:
    """The head's architecture."""

    levels: int = 3
    """Hierarchy levels whose logits it reads (the finest and ``levels - 1`` coarser)."""
    hidden: int = 64
    """Width of its two hidden layers."""
    radii: tuple[int, ...] = NEIGHBOURHOODS
    """Cube radii (voxels) of the neighbourhood means."""

    @property
    def features(self) -> int:
        """Inputs per voxel: the levels' and neighbourhoods' log-probabilities, TDF, TSDF, known."""
        return NUM_CLASSES * (self.levels + len(self.radii)) + 3

    @classmethod
    def from_dict(cls, d: dict) -> "LabelHeadConfig":
        return cls(levels=int(d["levels"]), hidden=int(d["hidden"]), radii=tuple(int(r) for r in d["radii"]))


class LabelHead(nn.Module):
    """A per-voxel MLP: :meth:`LabelHeadConfig.features` inputs, two hidden layers, 12 logits."""

    def __init__(self, config: LabelHeadConfig | None = None):
        super().__init__()
        self.config = c = config or LabelHeadConfig()
        self.mlp = nn.Sequential(nn.Linear(c.features, c.hidden), nn.ReLU(), nn.Linear(c.hidden, c.hidden), nn.ReLU(),
                                 nn.Linear(c.hidden, NUM_CLASSES))
        #: (12,) the label rule's bias on the head's logits (None: none); see the module docstring.
        self.bias: torch.Tensor | None = None

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        """(N, features) -> (N, 12) logits, without the bias."""
        return self.mlp(features)

    @torch.no_grad()
    def logits(self, features: np.ndarray) -> np.ndarray:
        """(N, features) float32 -> (N, 12) float32 logits, without the bias, in batches."""
        out = np.empty((len(features), NUM_CLASSES), np.float32)
        for i in range(0, len(features), BATCH_VOXELS):
            out[i:i + BATCH_VOXELS] = self(torch.from_numpy(np.ascontiguousarray(features[i:i + BATCH_VOXELS]))).numpy()
        return out

    def relabel(self, finest_logits: np.ndarray, coarse_logits: list[np.ndarray], tdf: np.ndarray,
                scan: np.ndarray, labels: np.ndarray, dense: bool = False):
        """The finest level's labels re-chosen: (X, Y, Z) uint8, ``labels`` (the level's unbiased
        labels) where those are empty, the best non-empty class of the head's logits plus
        :attr:`bias` elsewhere. With ``dense``, also (12, X, Y, Z) float16 logits that
        :func:`complete.network.level.decode_labels` with the bias turns into the same labels
        (the head's where it labels, and empty certain elsewhere; for ``sc-calibrate``)."""
        idx = np.flatnonzero(labels.ravel() > 0)
        z = self.logits(label_features(finest_logits, coarse_logits, tdf, scan, idx, self.config.radii))
        biased = z + (self.bias.numpy() if self.bias is not None else 0.0)
        out = np.zeros(labels.size, np.uint8)
        out[idx] = biased[:, 1:].argmax(1) + 1
        out = out.reshape(labels.shape)
        if not dense:
            return out, None
        full = np.full((NUM_CLASSES, labels.size), -1e4, np.float16)
        full[0] = 0.0
        z[:, 0] = -1e4
        full[:, idx] = z.T.astype(np.float16)
        return out, full.reshape((NUM_CLASSES,) + labels.shape)


def _log_softmax(z: np.ndarray) -> np.ndarray:
    """log-softmax along axis 0 of float logits (any dtype) -> float32."""
    z = z.astype(np.float32)
    top = z.max(0)
    return z - (top + np.log(np.exp(z - top).sum(0)))


def label_features(finest_logits: np.ndarray, coarse_logits: list[np.ndarray], tdf: np.ndarray, scan: np.ndarray,
                   idx: np.ndarray, radii=NEIGHBOURHOODS) -> np.ndarray:
    """The head's inputs (N, features) float32 at the flat voxel indices ``idx`` of the finest grid
    (a transposed view of a (features, N) array).

    ``finest_logits`` (12, X, Y, Z) the finest level's unbiased semantic logits; ``coarse_logits``
    those of the coarser levels, finest first (level ``l``'s grid is ``shape // 2**l``, at least);
    ``tdf`` (X, Y, Z) the finest predicted TDF (voxels); ``scan`` (2, X, Y, Z) the finest
    encoded scan (:func:`complete.data.format.encode_scan`)."""
    from scipy import ndimage

    shape = tdf.shape
    idx = np.asarray(idx, np.int64)
    k = NUM_CLASSES
    # built feature-major, (features, N), so that each feature is written in one sweep
    out = np.empty((k * (1 + len(coarse_logits) + len(radii)) + 3, len(idx)), np.float32)
    flat = finest_logits.reshape(k, -1)
    out[:k] = _log_softmax(flat[:, idx])
    xyz = np.unravel_index(idx, shape)
    for lv, z in enumerate(coarse_logits, 1):  # a coarse grid is small: its log-probabilities whole, then gathered
        cell = np.ravel_multi_index(tuple(np.minimum(a >> lv, n - 1) for a, n in zip(xyz, z.shape[1:])), z.shape[1:])
        out[k * lv: k * (lv + 1)] = _log_softmax(z.reshape(k, -1))[:, cell]
    del xyz
    # the neighbourhood means over the surface voxels, a class at a time (memory: a few floats per voxel)
    surface = np.flatnonzero(tdf.ravel() < SURFACE_VOXELS)
    lp = _log_softmax(flat[:, surface])
    dense = np.zeros(tdf.size, np.float32)
    dense[surface] = 1.0
    sizes = [2 * r + 1 for r in radii]
    den = [1.0 / np.maximum(ndimage.uniform_filter(dense.reshape(shape), size, mode="constant").ravel()[idx], 1e-6)
           for size in sizes]
    first = k * (1 + len(coarse_logits))
    for c in range(k):
        dense[surface] = lp[c]
        for i, (size, d) in enumerate(zip(sizes, den)):
            np.multiply(ndimage.uniform_filter(dense.reshape(shape), size, mode="constant").ravel()[idx], d,
                        out=out[first + k * i + c])
    out[-3] = tdf.ravel()[idx] / 3.0
    out[-2] = scan[0].ravel()[idx]
    out[-1] = scan[1].ravel()[idx]
    return out.T


# -- files -----------------------------------------------------------------------------------------
def head_files(folder) -> tuple[Path, Path]:
    """The (safetensors, json) paths of the label head in weights folder ``folder``."""
    folder = Path(folder)
    return folder / "labels.safetensors", folder / "labels.json"


def save_head(head: LabelHead, folder, info: dict | None = None) -> Path:
    """Write ``head`` as ``folder/labels.safetensors`` + ``labels.json`` (both or neither), with
    its :attr:`LabelHead.bias` as the label rule, if it has one."""
    tensors, meta = head_files(folder)
    doc = {"format": HEAD_FORMAT, "version": HEAD_VERSION, "config": asdict(head.config), "info": info or {},
           **decode_record(head.bias)}
    return write_weights(head, tensors, meta, doc, {"format": HEAD_FORMAT})


def read_head_json(meta) -> dict:
    """The JSON of a label head, checked for format and version."""
    doc = read_json(meta, "label head")
    if not isinstance(doc, dict) or doc.get("format") != HEAD_FORMAT or doc.get("version") != HEAD_VERSION:
        raise CheckpointError(f"{meta}: expected {HEAD_FORMAT!r} version {HEAD_VERSION}, found "
                              f"{doc.get('format') if isinstance(doc, dict) else type(doc).__name__!r}")
    return doc


def load_head(folder) -> LabelHead | None:
    """The label head of weights folder ``folder``, its :attr:`LabelHead.bias` the folder's label
    rule (:func:`label_rule`); None when it has none."""
    tensors, meta = head_files(folder)
    if not meta.exists():
        return None
    doc = read_head_json(meta)
    try:
        config = LabelHeadConfig.from_dict(doc["config"])
    except (KeyError, TypeError, ValueError) as err:
        raise CheckpointError(f"{meta}: bad label head config ({err})") from None
    state = read_tensors(tensors)
    head = LabelHead(config)
    load_state(head, state, tensors)
    rule, path = label_rule(folder)
    head.bias = label_bias(rule, path)
    return head.eval()


# -- the label rule --------------------------------------------------------------------------------
def label_rule(folder) -> tuple[dict, Path]:
    """The JSON document that holds the label rule (``decode``) of weights folder ``folder``, and
    its path: the head's ``labels.json`` when the folder has a head, else ``level0.json``.

    Folders written before the rule moved beside the head keep it in ``level0.json`` next to the
    head's files: where ``labels.json`` holds no rule, that one is the head's (it was fitted on the
    head's logits). This is the one place that reads the older layout."""
    _, meta = head_files(folder)
    level0 = level_files(folder, 0)[1]
    if meta.exists():
        doc = read_head_json(meta)
        if "decode" in doc or not level0.exists():
            return doc, meta
        older = read_level_json(level0)
        return (older, level0) if "decode" in older else (doc, meta)
    return read_level_json(level0), level0


def rule_files(folder) -> list[Path]:
    """The JSON files that :func:`set_label_rule` may rewrite in weights folder ``folder``."""
    level0 = level_files(folder, 0)[1]
    return [head_files(folder)[1], level0] if head_files(folder)[1].exists() else [level0]


def set_label_rule(folder, decode: dict | None) -> Path:
    """Write the label rule ``decode`` (``label_bias`` and how it was fitted; None removes it) into
    weights folder ``folder``, beside the logits it applies to: into ``labels.json`` when the
    folder has a head (and out of ``level0.json``, where an older folder kept it), else into
    ``level0.json``. Returns the file written."""
    _, meta = head_files(folder)
    level0 = level_files(folder, 0)[1]
    if not meta.exists():
        return write_decode(level0, read_level_json(level0), decode)
    older = read_level_json(level0)
    with outputs_together():
        written = write_decode(meta, read_head_json(meta), decode)
        if "decode" in older:
            write_decode(level0, older, None)
    return written
