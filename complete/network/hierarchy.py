"""Inference: the ScanComplete hierarchy on whole scenes, coarse to fine, tiled when memory asks.

``ScanComplete.load(path).complete(grids)`` runs the levels from the coarsest (18.8 cm) to the
finest (4.7 cm). At each level the scan's (and the coarser level's) features are computed once,
then the 8 voxel groups are predicted in order, each on its own sub-lattice (1/8 of the voxels)
and conditioned on the groups before it, so a level costs about one full-resolution pass of the
scan branch plus one of the trunk, whatever the scene's size.

**Tiling.** When the scene's activations would not fit in ``max_memory`` (default: half the
memory available), each pass runs over tiles of cells with a halo at least the network's
receptive field: a tile's scan and coarse features are recomputed with the halo of their branch,
and its group prediction with that of the trunk, and only the tile's centre is kept. Every pass
at a scene border sees the same zero padding as the whole-scene pass, so tiled and whole-scene
inference agree to rounding (fp32: max abs difference of the TDF 1e-5 in the tests). The group
passes read the earlier groups' predictions from scene-sized buffers (a TDF and a class per
voxel), which is all that crosses tiles.
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from complete.data.format import PREDICTION_CHANNELS, TRUNCATION, encode_grid
from complete.network.checkpoints import load_level, model_levels
from complete.network.groups import GROUPS, cells, merge_groups
from complete.network.labels import LabelHead, load_head
from complete.network.level import LevelNet, decode_labels, encode_prediction_t
from complete.network.numerics import Numerics, choose_numerics
from complete.types import CompletionResult, LevelPrediction
from reconstruct.runtime.errors import CheckpointError
from reconstruct.types import GridHierarchy
from semantics.labels import NUM_CLASSES

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Tiling:
    """Tiles of a level's cell grid: ``size`` cells per tile along x and z (y whole)."""

    shape: tuple[int, int, int]  #: the cell grid
    size: tuple[int, int, int]

    def tiles(self):
        """(lo, hi) cell corners of each tile."""
        nx, ny, nz = (math.ceil(s / t) for s, t in zip(self.shape, self.size))
        for i in range(nx):
            for j in range(ny):
                for k in range(nz):
                    lo = np.array([i, j, k]) * self.size
                    yield lo, np.minimum(lo + self.size, self.shape)

    @property
    def count(self) -> int:
        return int(np.prod([math.ceil(s / t) for s, t in zip(self.shape, self.size)]))


def _window(lo, hi, halo, shape):
    """Cell window of a tile grown by ``halo`` cells, clipped to the grid: (wlo, whi)."""
    return np.maximum(np.asarray(lo) - halo, 0), np.minimum(np.asarray(hi) + halo, shape)


def _sl(lo, hi, scale: int = 1):
    return tuple(slice(int(a) * scale, int(b) * scale) for a, b in zip(lo, hi))


class LevelRunner:
    """Runs one level network over a scene (whole or tiled)."""

    def __init__(self, net: LevelNet, device, numerics: Numerics, max_memory: int | None):
        self.net, self.device, self.numerics, self.max_memory = net, torch.device(device), numerics, max_memory

    def bytes_per_cell(self) -> int:
        """Peak activation bytes per cell of a tile's window (a conservative estimate)."""
        c = self.net.config
        per_voxel = 4 * c.scan_width + 2 * 2  # scan branch: a few live full-resolution tensors
        scan = 8 * per_voxel * 3
        group = 4 * (self.net.trunk_inputs * 2 + c.trunk_width * 4 + GROUPS * (c.prev_width + PREDICTION_CHANNELS) * 2
                     + c.coarse_width * 3 + c.tdf_channels + 24)
        return int(max(scan, group) * 1.5)

    def tiling(self, shape) -> Tiling:
        cshape = cells(shape)
        budget = self._budget()
        halo = self.net.halo_cells
        per_cell = self.bytes_per_cell()
        ny = cshape[1]
        whole = per_cell * np.prod(cshape)
        if whole <= budget:
            return Tiling(cshape, cshape)
        # square tiles in x, z (the whole height): the largest whose window fits the budget
        side = int(math.sqrt(max(budget / (per_cell * (ny + 2 * halo)), 1))) - 2 * halo
        side = max(side, 4)
        return Tiling(cshape, (min(side, cshape[0]), ny, min(side, cshape[2])))

    @torch.no_grad()
    def run(self, scan: np.ndarray, coarse: tuple[np.ndarray, np.ndarray] | None,
            tiling: Tiling | None = None, logits: bool = False) -> LevelResult:
        """(2, X, Y, Z) encoded scan and the coarser level's (tdf, labels) on the coarse grid ->
        this level's :class:`LevelResult`; with ``logits``, it holds the semantic logits that the
        labels were decoded from too (label bias included)."""
        t0 = time.perf_counter()
        net, dev = self.net, self.device
        shape = scan.shape[1:]
        cshape = cells(shape)
        tiling = tiling or self.tiling(shape)
        scan_t = torch.full((1, 2) + tuple(2 * s for s in cshape), 0.0)
        scan_t[:, 0] = -1.0  # padding voxels are unknown
        scan_t[0, :, : shape[0], : shape[1], : shape[2]] = torch.from_numpy(scan)
        coarse_t = None
        if net.coarse is not None:
            if coarse is None:
                raise ValueError(f"level {net.config.level} needs the coarser level's prediction")
            tdf = torch.full(cshape, TRUNCATION)
            lab = torch.zeros(cshape, dtype=torch.uint8)
            ctdf, clab = coarse
            n = tuple(min(a, b) for a, b in zip(cshape, ctdf.shape))
            tdf[: n[0], : n[1], : n[2]] = torch.from_numpy(np.ascontiguousarray(ctdf[: n[0], : n[1], : n[2]]))
            lab[: n[0], : n[1], : n[2]] = torch.from_numpy(np.ascontiguousarray(clab[: n[0], : n[1], : n[2]]))
            coarse_t = encode_prediction_t(tdf, lab)[None]
        pred_tdf = torch.zeros((GROUPS,) + cshape)
        pred_lab = torch.zeros((GROUPS,) + cshape, dtype=torch.uint8)
        pred_logits = torch.zeros((GROUPS, NUM_CLASSES) + cshape, dtype=torch.float16) if logits else None
        # The label bias decides the labels this level returns; the later groups are fed the
        # labels as the network was trained on them, unbiased (so the bias leaves the geometry alone).
        out_lab = torch.zeros((GROUPS,) + cshape, dtype=torch.uint8) if net.label_bias is not None else pred_lab
        tiles = list(tiling.tiles())
        trunk_halo = net.trunk_halo_cells
        # Scene-sized feature maps (computed tile by tile, each tile exact with its branch's halo)
        # when they fit a quarter of the budget each; else every tile recomputes what it reads.
        n_cells = int(np.prod(cshape))
        budget = self._budget()
        ns = net.config.scan_width + (net.config.coarse_width if net.coarse is not None else 0)
        cp = net.config.prev_width
        one = len(tiles) == 1
        shared_all = prev_all = None
        if one or 4 * ns * n_cells <= budget // 4:
            shared_all = torch.empty((1, ns) + cshape, device=dev)
            for lo, hi in tiles:
                shared_all[(slice(None), slice(None)) + _sl(lo, hi)] = self._shared(scan_t, coarse_t, lo, hi, cshape)
            shared_all = self.numerics.prepare(shared_all)
        if net.prev is not None and (one or 4 * GROUPS * cp * n_cells <= budget // 4):
            prev_all = torch.empty((1, GROUPS * cp) + cshape, device=dev)
        for g in range(GROUPS):
            if prev_all is not None and g > 0:  # the features of the group just predicted, everywhere
                for lo, hi in tiles:
                    prev_all[(slice(None), slice((g - 1) * cp, g * cp)) + _sl(lo, hi)] = \
                        self._prev_slot(pred_tdf, pred_lab, g - 1, lo, hi, cshape)
            for lo, hi in tiles:
                w_lo, w_hi = _window(lo, hi, trunk_halo, cshape)  # where the trunk reads branch features
                window = _sl(w_lo, w_hi)
                if shared_all is not None:
                    shared_f = shared_all[(slice(None), slice(None)) + window]
                else:
                    shared_f = self._shared(scan_t, coarse_t, w_lo, w_hi, cshape)
                prev_f = None
                if net.prev is not None and g > 0:
                    if prev_all is not None:
                        prev_f = prev_all[(slice(None), slice(0, g * cp)) + window]
                    else:
                        prev_f = torch.cat([self._prev_slot(pred_tdf, pred_lab, s, w_lo, w_hi, cshape)
                                            for s in range(g)], 1)
                with self.numerics.autocast(dev):
                    out = net.predict_group(shared_f, prev_f, g)
                tdf = net.decode_tdf(out.tdf.float())
                raw = out.semantics.float()
                labels = decode_labels(raw, tdf)
                inner = _sl(lo - w_lo, hi - w_lo)
                pred_tdf[g][_sl(lo, hi)] = tdf[0][inner].cpu()
                pred_lab[g][_sl(lo, hi)] = labels[0][inner].to(torch.uint8).cpu()
                sem = net.label_logits(raw)
                if out_lab is not pred_lab:
                    out_lab[g][_sl(lo, hi)] = decode_labels(sem, tdf)[0][inner].to(torch.uint8).cpu()
                if pred_logits is not None:
                    pred_logits[g][(slice(None),) + _sl(lo, hi)] = sem[0][(slice(None),) + inner].cpu().half()
        merged = merge_groups(pred_logits[None], shape)[0].numpy().copy() if pred_logits is not None else None
        return LevelResult(_merge(pred_tdf, shape), _merge(out_lab, shape), time.perf_counter() - t0, merged)

    def _budget(self) -> int:
        """Bytes one pass may take: ``max_memory``, else half the memory available now."""
        return self.max_memory if self.max_memory is not None else memory_available() // 2

    def _to(self, x):
        return self.numerics.prepare(x.to(self.device))

    def _shared(self, scan_t, coarse_t, w_lo, w_hi, cshape):
        """The shared (scan and coarse) features over the cell window [w_lo, w_hi), each branch run
        on the window grown by its own depth, so that they are exact."""
        net = self.net
        s_lo, s_hi = _window(w_lo, w_hi, net.scan.depth, cshape)
        x = self._to(scan_t[(slice(None), slice(None)) + _sl(s_lo, s_hi, 2)])
        with self.numerics.autocast(self.device):
            parts = [net.scan_features(x).float()[(slice(None), slice(None)) + _sl(w_lo - s_lo, w_hi - s_lo)]]
        if net.coarse is not None:
            c_lo, c_hi = _window(w_lo, w_hi, net.coarse.depth, cshape)
            with self.numerics.autocast(self.device):
                f = net.coarse_features(self._to(coarse_t[(slice(None), slice(None)) + _sl(c_lo, c_hi)])).float()
            parts.append(f[(slice(None), slice(None)) + _sl(w_lo - c_lo, w_hi - c_lo)])
        return self.numerics.prepare(torch.cat(parts, 1) if len(parts) > 1 else parts[0].contiguous())

    def _prev_slot(self, pred_tdf, pred_lab, s, w_lo, w_hi, cshape):
        """(1, prev_width, window) features of group ``s``'s predictions over [w_lo, w_hi), exact."""
        net = self.net
        p_lo, p_hi = _window(w_lo, w_hi, net.prev.depth, cshape)
        x = encode_prediction_t(pred_tdf[s][_sl(p_lo, p_hi)], pred_lab[s][_sl(p_lo, p_hi)])[None]
        with self.numerics.autocast(self.device):
            f = net.prev_features(self._to(x)).float()
        return f[(slice(None), slice(None)) + _sl(w_lo - p_lo, w_hi - p_lo)]


def _merge(groups: torch.Tensor, shape) -> np.ndarray:
    """(8, x, y, z) per-group values -> (X, Y, Z) voxels."""
    return merge_groups(groups[None, :, None], shape)[0, 0].numpy().copy()


def memory_available() -> int:
    """Bytes of memory this process may still use (:func:`reconstruct.runtime.memory.available_memory`;
    where the system says nothing, the free physical pages)."""
    import os

    from reconstruct.runtime.memory import available_memory

    room = available_memory()
    return room[0] if room is not None else os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")


@dataclass(frozen=True, eq=False)
class LevelResult:
    """One hierarchy level's prediction on that level's encoded scan (:meth:`ScanComplete.complete_levels`)."""

    tdf: np.ndarray  #: (X, Y, Z) float32 truncated unsigned distance, voxels, in [0, 3]
    labels: np.ndarray  #: (X, Y, Z) uint8 class ids (``semantics.CLASSES``); 0 = empty
    seconds: float  #: time this level took
    logits: np.ndarray | None = None  #: (12, X, Y, Z) float16 semantic logits, when asked for


class ScanComplete:
    """The ScanComplete hierarchy: level networks, coarsest conditioning the next finer.

    Args:
        nets: the level networks of consecutive levels, finest first (a full model starts at
            level 0; a chain of coarser levels, as training a finer level reads, at a later one).
        device: torch device for inference ("cpu", "cuda", "cuda:N").
        max_memory: bytes that one pass's activations may take (default: half the memory
            available when a level starts); larger scenes are tiled.
        numerics: see :func:`complete.network.numerics.choose_numerics` ("auto", "fp32", "bf16",
            "fp32-channels-last").
    """

    def __init__(self, nets: list[LevelNet], device="cpu", max_memory: int | None = None, numerics: str = "auto"):
        if not nets:
            raise CheckpointError("a ScanComplete model needs at least one level")
        self.first = nets[0].config.level
        for i, net in enumerate(nets):
            if net.config.level != self.first + i:
                raise CheckpointError(f"level networks must be consecutive levels, finest first: position {i} "
                                      f"holds level {net.config.level}")
            if net.config.coarse != (i + 1 < len(nets)):
                raise CheckpointError(f"level {i} {'expects' if net.config.coarse else 'does not expect'} a coarser "
                                      f"level, but the model has {len(nets)} level(s)")
        self.device = torch.device(device)
        self.numerics = choose_numerics(self.device, numerics)
        self.nets = [self.numerics.prepare_module(net.to(self.device).eval()) for net in nets]
        self.max_memory = max_memory
        self.source: str | None = None
        #: The label head (:mod:`complete.network.labels`) that re-chooses the finest level's labels
        #: from every level's logits; None: each level's own labels.
        self.label_head: LabelHead | None = None

    def attach_label_head(self, head: LabelHead | None) -> None:
        """Decode the finest level's labels with ``head`` (None: without one), and its bias: the
        label rule applies to the logits the labels come from. Under a head the finest level's own
        labels, which it keeps where they are empty, are decoded without a bias."""
        if head is not None:
            self.nets[0].label_bias = None
        self.label_head = head

    @property
    def label_bias(self) -> torch.Tensor | None:
        """The label rule's bias on the logits the finest labels are decoded from (the head's, if any)."""
        return self.label_head.bias if self.label_head is not None else self.nets[0].label_bias

    @label_bias.setter
    def label_bias(self, bias: torch.Tensor | None) -> None:
        if self.label_head is not None:
            self.label_head.bias = bias
        else:
            self.nets[0].label_bias = bias

    @property
    def labelled_by_head(self) -> bool:
        """Whether :meth:`complete_levels` decodes the finest labels with the label head: a head,
        and this model's levels are the whole hierarchy it reads (from level 0)."""
        return self.label_head is not None and self.first == 0 and self.levels == self.label_head.config.levels

    @classmethod
    def load(cls, path, device="cpu", levels: list[int] | None = None, **kwargs) -> "ScanComplete":
        """The model in folder ``path`` (``level0.safetensors`` + ``level0.json``, ...): all its
        levels, or those in ``levels``."""
        found = model_levels(path)
        levels = found if levels is None else list(levels)
        if levels != list(range(levels[0], levels[0] + len(levels))) or not set(levels) <= set(found):
            raise CheckpointError(f"{path}: holds weights of levels {found}; expected consecutive levels {levels}")
        if levels[0] == 0 and found != list(range(len(found))):
            raise CheckpointError(f"{path}: holds weights of levels {found}; a model needs levels 0..N-1")
        nets = [load_level(path, lv)[0] for lv in levels]
        model = cls(nets, device=device, **kwargs)
        model.source = str(Path(path))
        if levels[0] == 0:
            model.attach_label_head(load_head(path))
        return model

    @property
    def levels(self) -> int:
        return len(self.nets)

    def complete_levels(self, scans: list[np.ndarray], tiling: list[Tiling] | None = None, progress=None,
                        logits: bool = False) -> list[LevelResult]:
        """Encoded scans of the model's levels (finest first, (2, X, Y, Z) each, the next coarser
        of shape ``shape // 2``) -> each level's :class:`LevelResult`, finest first; with
        ``logits``, the finest level's holds the semantic logits its labels are decoded from
        (the label head's, when :attr:`labelled_by_head`)."""
        head = self.labelled_by_head
        every = set(range(self.levels)) if head else ({0} if logits else set())
        out = self.run_levels(scans, tiling, progress, logits=every)
        if head:
            t = time.perf_counter()
            finest = out[0]
            labels, dense = self.label_head.relabel(finest.logits, [r.logits for r in out[1:]], finest.tdf, scans[0],
                                                    finest.labels, dense=logits)
            out[0] = LevelResult(finest.tdf, labels, finest.seconds + time.perf_counter() - t, dense)
            out[1:] = [replace(r, logits=None) for r in out[1:]]
        return out

    def run_levels(self, scans: list[np.ndarray], tiling: list[Tiling] | None = None, progress=None,
                   logits: set[int] = frozenset()) -> list[LevelResult]:
        """The levels' own predictions, finest first, without the label head; those of the levels
        (indices, 0 the finest) in ``logits`` hold their semantic logits."""
        if len(scans) < self.levels:
            raise ValueError(f"the model has {self.levels} levels but only {len(scans)} grids were given")
        out: list[LevelResult | None] = [None] * self.levels
        coarse = None
        for lv in reversed(range(self.levels)):
            t = time.perf_counter()
            runner = LevelRunner(self.nets[lv], self.device, self.numerics, self.max_memory)
            tiles = tiling[lv] if tiling is not None else None
            result = runner.run(scans[lv], coarse, tiles, logits=lv in logits)
            out[lv] = LevelResult(result.tdf, result.labels, time.perf_counter() - t, result.logits)
            if progress is not None:
                progress(lv)
            coarse = result.tdf, result.labels
        return out

    def complete(self, grids: GridHierarchy) -> CompletionResult:
        """Complete a scan's fused grids (the :class:`complete.Completer` protocol)."""
        grid_levels = grids.levels[self.first: self.first + self.levels]
        if len(grid_levels) < self.levels:
            raise ValueError(f"the model's levels {self.first}..{self.first + self.levels - 1} need "
                             f"{self.first + self.levels} grids; got {len(grids.levels)}")
        results = self.complete_levels([encode_grid(g) for g in grid_levels])
        levels = tuple(LevelPrediction(r.tdf, r.labels, grid, r.seconds) for r, grid in zip(results, grid_levels))
        finest = levels[0]
        return CompletionResult(finest.tdf, finest.labels, finest.grid, levels=levels)

