"""One hierarchy level of the ScanComplete network (Dai et al. 2018, Sec. 5 and Fig. 4).

The level predicts a truncated unsigned distance field (TDF, voxels in [0, 3]) and per-voxel
semantics at its voxel size from three inputs, each through a 3x3x3 convolution and bottleneck
blocks (1x1x1, 3x3x3, 1x1x1 with an identity or 1x1x1 shortcut), as the reference
implementation builds them:

* **scan** branch: the partial scan (:func:`complete.data.format.encode_scan`, 2 channels). Its 8
  voxel groups are stacked as channels (space to depth: 16 channels per 2x2x2 cell), so the branch
  runs on the cell lattice, sees every voxel of the scan, and is computed once per level for all
  groups. (The reference implementation runs it at full resolution and gives each group its own
  sub-lattice of the features, at 8x the cost; on a CPU that pass would dominate.)
* **coarse** branch (every level but the coarsest): the coarser level's predicted TDF and classes
  (:func:`complete.data.format.encode_prediction`, 13 channels). Upsampled 2x (nearest) and read on a
  voxel group's sub-lattice, that is exactly the coarser grid itself (see :mod:`complete.network.groups`),
  so the branch runs on the coarse grid. Computed once per level.
* **previous groups** branch (autoregressive): the TDF and classes already predicted for this
  level's earlier voxel groups. Each group's predictions are encoded by one shared branch on its
  sub-lattice; group ``g`` reads the features of groups ``0..g-1`` (the others are zeroed), so
  its prediction cannot depend on groups ``g..7`` (the causality that the tests check).

The branches' features are concatenated and pass through a trunk of bottleneck blocks and two
heads on the group's sub-lattice (1/8 of the voxels): TDF (deterministic with an L1 loss, or
probabilistic over ``tdf_bins`` quantised bins with a cross entropy) and semantics (a softmax
over empty and the 11 classes with a class-weighted cross entropy). With per-group weights (the
paper's 8 networks per level), trunk and heads are 8 independent networks, run together as
grouped convolutions in training; with shared weights one network is conditioned on the group
index (8 one-hot channels). The non-autoregressive variant has no previous-groups branch and
predicts all 8 groups in one pass.

Everything is convolutional with "same" zero padding and no normalisation layer, so the network
runs on grids of any size (odd sizes are padded by a voxel) and a tile with a halo of
:attr:`LevelNet.halo_cells` reproduces the whole-scene result.

Training feeds every group the ground truth of the earlier groups and trains all 8 in one pass
(:meth:`LevelNet.forward`); inference runs the 8 groups in order (:mod:`complete.network.hierarchy`).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import nn

from complete.data.format import PREDICTION_CHANNELS, SCAN_CHANNELS, TRUNCATION
from complete.network.groups import GROUPS, merge_groups, split_groups
from semantics.labels import NUM_CLASSES, SURFACE_VOXELS

#: Version of the network's parameter layout; weights of another version are refused.
ARCH_VERSION = 1
TDF_HEADS = ("deterministic", "probabilistic")
GROUP_WEIGHTS = ("per-group", "shared")


@dataclass(frozen=True)
class LevelConfig:
    """The architecture of one hierarchy level's network (saved with its weights)."""

    level: int = 0
    """Hierarchy level, 0 = finest (4.7 cm), 2 = coarsest (18.8 cm)."""
    coarse: bool = True
    """Conditioned on the coarser level's prediction (False for the coarsest level)."""
    autoregressive: bool = True
    """Predict the 8 voxel groups in order, each conditioned on the earlier ones; False predicts
    all of them in one pass from the scan and the coarser level (the paper's ablation)."""
    group_weights: str = "per-group"
    """'per-group': 8 trunks and heads per level (the paper); 'shared': one, conditioned on the
    group index."""
    tdf_head: str = "deterministic"
    """'deterministic' (regression, L1 loss) or 'probabilistic' (``tdf_bins`` classes)."""
    tdf_bins: int = 32
    """Quantisation of the probabilistic TDF head: bin centres at 0, 3 / (n - 1), ..., 3 voxels."""
    scan_width: int = 32
    """Channels of the scan branch."""
    scan_blocks: int = 1
    coarse_width: int = 16
    """Channels of the coarse-level branch."""
    coarse_blocks: int = 1
    prev_width: int = 8
    """Channels per earlier voxel group in the previous-groups branch."""
    prev_blocks: int = 1
    trunk_width: int = 32
    """Channels of the trunk and heads."""
    trunk_blocks: int = 2
    head_blocks: int = 1
    """Bottleneck blocks of each head before its final 1x1x1 convolution."""
    bottleneck: int = 2
    """A bottleneck block's 3x3x3 convolution has width / ``bottleneck`` channels, but at least
    ``min(width, 16)``: oneDNN runs 3D convolutions of 8 or fewer input channels on a slow
    fallback path (8 -> 8 channels: 10x the time per MAC of 16 -> 16 on this machine's CPU)."""

    def __post_init__(self):
        if self.tdf_head not in TDF_HEADS:
            raise ValueError(f"tdf_head must be one of {TDF_HEADS}, got {self.tdf_head!r}")
        if self.group_weights not in GROUP_WEIGHTS:
            raise ValueError(f"group_weights must be one of {GROUP_WEIGHTS}, got {self.group_weights!r}")
        if self.tdf_bins < 2:
            raise ValueError(f"tdf_bins must be at least 2, got {self.tdf_bins}")

    @property
    def tdf_channels(self) -> int:
        return 1 if self.tdf_head == "deterministic" else self.tdf_bins

    @property
    def weight_groups(self) -> int:
        """Independent copies of the trunk and heads: 8 with per-group weights, else 1."""
        return GROUPS if self.group_weights == "per-group" else 1

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "LevelConfig":
        names = {f.name for f in fields(cls)}
        unknown = set(data) - names
        if unknown:
            raise ValueError(f"unknown level config fields {sorted(unknown)}")
        return cls(**data)


#: Named presets: per level (finest first) the architecture. ``cpu`` is sized for a 2-core CPU
#: (all three levels train in about 2 hours), ``paper`` follows the reference implementation's
#: widths (scan 64 -> 256, coarse 32 -> 128, 32 per earlier group, trunk 128), ``tiny`` is for tests.
_BASE = {
    "tiny": LevelConfig(scan_width=8, scan_blocks=1, coarse_width=4, coarse_blocks=1, prev_width=2,
                        prev_blocks=1, trunk_width=8, trunk_blocks=1, head_blocks=0, bottleneck=2),
    "cpu": LevelConfig(scan_width=32, scan_blocks=1, coarse_width=16, coarse_blocks=1, prev_width=16,
                       prev_blocks=1, trunk_width=32, trunk_blocks=2, head_blocks=1, bottleneck=2),
    "paper": LevelConfig(scan_width=256, scan_blocks=1, coarse_width=128, coarse_blocks=1, prev_width=32,
                         prev_blocks=1, trunk_width=128, trunk_blocks=2, head_blocks=1, bottleneck=4,
                         tdf_head="probabilistic"),
}
LEVELS = 3


def preset(name: str, level: int, levels: int = LEVELS, **overrides) -> LevelConfig:
    """The architecture of ``level`` in preset ``name`` ('tiny', 'cpu', 'paper')."""
    if name not in _BASE:
        raise ValueError(f"unknown preset {name!r}; expected one of {', '.join(sorted(_BASE))}")
    if not 0 <= level < levels:
        raise ValueError(f"level must be in [0, {levels - 1}], got {level}")
    return replace(_BASE[name], level=level, coarse=level < levels - 1, **overrides)


PRESETS = tuple(_BASE)


def encode_prediction_t(tdf: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """Torch twin of :func:`complete.data.format.encode_prediction`: (..., x, y, z) TDF and class ids ->
    (..., 13, x, y, z) float32 (TDF / 3, one-hot class)."""
    one_hot = F.one_hot(labels.long(), PREDICTION_CHANNELS - 1).movedim(-1, -4).float()
    return torch.cat([(tdf.float() / TRUNCATION).clamp(0, 1).unsqueeze(-4), one_hot], -4)


# -- building blocks -------------------------------------------------------------------------------
def conv3d(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None, padding: int, groups: int = 1):
    """``F.conv3d``, but fp32 inference on the CPU goes to oneDNN directly.

    PyTorch picks oneDNN for a batch of one only when N * C * D * H > 20480 (a heuristic made for
    2D images, blind to the last axis); below that it runs a slow fallback, many times slower
    for the few-channel 3x3x3 convolutions of a room's grid (``benchmarks/bench_completion.py``).
    """
    if (not torch.is_grad_enabled() and x.device.type == "cpu" and x.dtype == torch.float32
            and weight.dtype == torch.float32 and torch.backends.mkldnn.is_available()
            and torch.backends.mkldnn.enabled and not torch.is_autocast_enabled("cpu")):
        p = [padding] * 3
        return torch.ops.aten.mkldnn_convolution(x, weight, bias, p, [1, 1, 1], [1, 1, 1], groups)
    return F.conv3d(x, weight, bias, padding=padding, groups=groups)


class GConv(nn.Module):
    """``groups`` independent k^3 convolutions (cin -> cout each) as one grouped convolution.

    ``forward(x)`` takes (B, groups * cin, ...) and runs all of them; ``forward(x, group=g)``
    takes (B, cin, ...) and runs copy ``g`` alone (inference of one voxel group).
    """

    def __init__(self, cin: int, cout: int, k: int = 1, groups: int = 1):
        super().__init__()
        self.cin, self.cout, self.k, self.groups = cin, cout, k, groups
        self.conv = nn.Conv3d(groups * cin, groups * cout, k, padding=k // 2, groups=groups)

    def forward(self, x: torch.Tensor, group: int | None = None) -> torch.Tensor:
        if group is None or self.groups == 1:
            return conv3d(x, self.conv.weight, self.conv.bias, self.k // 2, self.groups)
        return conv3d(x, *self.weights(group), self.k // 2)

    def weights(self, group: int) -> tuple[torch.Tensor, torch.Tensor]:
        """(weight, bias) of copy ``group`` (the only copy with a single group)."""
        if self.groups == 1:
            return self.conv.weight, self.conv.bias
        rows = slice(group * self.cout, (group + 1) * self.cout)
        return self.conv.weight[rows], self.conv.bias[rows]


class Bottleneck(nn.Module):
    """1x1x1 -> 3x3x3 -> 1x1x1 with an identity (or 1x1x1) shortcut, then ReLU."""

    def __init__(self, cin: int, cout: int, ratio: int, groups: int = 1):
        super().__init__()
        mid = max(cout // ratio, min(cout, 16))
        self.reduce = GConv(cin, mid, 1, groups)
        self.conv = GConv(mid, mid, 3, groups)
        self.expand = GConv(mid, cout, 1, groups)
        self.shortcut = None if cin == cout else GConv(cin, cout, 1, groups)
        nn.init.zeros_(self.expand.conv.weight)  # each block starts as the identity: deep stacks train

    def forward(self, x, group=None):
        y = F.relu(self.reduce(x, group), inplace=True)
        y = F.relu(self.conv(y, group), inplace=True)
        y = self.expand(y, group)
        skip = x if self.shortcut is None else self.shortcut(x, group)
        return F.relu(skip + y, inplace=True)


class Branch(nn.Module):
    """A 3x3x3 convolution then ``blocks`` bottleneck blocks, ``width`` channels."""

    def __init__(self, cin: int, width: int, blocks: int, ratio: int, groups: int = 1):
        super().__init__()
        self.stem = GConv(cin, width, 3, groups)
        self.blocks = nn.ModuleList(Bottleneck(width, width, ratio, groups) for _ in range(blocks))

    def forward(self, x, group=None):
        x = F.relu(self.stem(x, group), inplace=True)
        for block in self.blocks:
            x = block(x, group)
        return x

    @property
    def depth(self) -> int:
        """3x3x3 convolutions along the branch (its halo, in its own voxels)."""
        return 1 + len(self.blocks)


class Head(nn.Module):
    def __init__(self, width: int, out: int, blocks: int, ratio: int, groups: int):
        super().__init__()
        self.blocks = nn.ModuleList(Bottleneck(width, width, ratio, groups) for _ in range(blocks))
        self.out = GConv(width, out, 1, groups)

    def forward(self, x, group=None):
        for block in self.blocks:
            x = block(x, group)
        return self.out(x, group)


class LevelOutput(NamedTuple):
    """Raw outputs of a level network, per voxel group (B, 8, C, x, y, z) or on one group's
    sub-lattice (B, C, x, y, z). A tuple, so that DistributedDataParallel passes it through."""

    tdf: torch.Tensor  #: (..., 1, ...) voxels (deterministic) or (..., bins, ...) logits (probabilistic)
    semantics: torch.Tensor  #: (..., 12, ...) class logits


class LevelNet(nn.Module):
    """One hierarchy level (see the module docstring)."""

    def __init__(self, config: LevelConfig):
        super().__init__()
        self.config = c = config
        #: (12,) added to the semantic logits before the labels this level *returns* are decoded at
        #: inference (None: no bias); the later voxel groups are still fed the unbiased labels, as in
        #: training. A decision rule, not a weight: chosen on the validation split by
        #: :func:`complete.training.calibrate.fit_label_bias` and kept in the level's JSON (``decode``).
        self.label_bias: torch.Tensor | None = None
        self.scan = Branch(GROUPS * SCAN_CHANNELS, c.scan_width, c.scan_blocks, c.bottleneck)
        self.coarse = Branch(PREDICTION_CHANNELS, c.coarse_width, c.coarse_blocks, c.bottleneck) if c.coarse else None
        self.prev = Branch(PREDICTION_CHANNELS, c.prev_width, c.prev_blocks, c.bottleneck) if c.autoregressive else None
        self.trunk_groups = c.weight_groups
        cin = self.trunk_inputs
        self.trunk_in = GConv(cin, c.trunk_width, 1, self.trunk_groups)
        self.trunk = nn.ModuleList(Bottleneck(c.trunk_width, c.trunk_width, c.bottleneck, self.trunk_groups)
                                   for _ in range(c.trunk_blocks))
        self.tdf_head = Head(c.trunk_width, c.tdf_channels, c.head_blocks, c.bottleneck, self.trunk_groups)
        self.sem_head = Head(c.trunk_width, NUM_CLASSES, c.head_blocks, c.bottleneck, self.trunk_groups)
        # Start from "nothing there": most voxels are far from any surface (TDF truncated at 3).
        if c.tdf_head == "deterministic":
            nn.init.constant_(self.tdf_head.out.conv.bias, TRUNCATION)
        else:
            with torch.no_grad():
                self.tdf_head.out.conv.bias.view(self.trunk_groups, -1)[:, -1] = 2.0
        if c.tdf_head == "probabilistic":
            self.register_buffer("bin_centres", torch.linspace(0, TRUNCATION, c.tdf_bins), persistent=False)

    # -- sizes -------------------------------------------------------------------------------------
    @property
    def trunk_inputs(self) -> int:
        """Channels into the trunk of one voxel group."""
        c = self.config
        n = c.scan_width + (c.coarse_width if c.coarse else 0)
        if c.autoregressive:
            n += GROUPS * c.prev_width
        if c.group_weights == "shared":
            n += GROUPS  # the group index, one-hot
        return n

    @property
    def trunk_halo_cells(self) -> int:
        """Halo (cells) of the trunk and heads, given the branches' features."""
        return self.config.trunk_blocks + self.config.head_blocks

    @property
    def halo_cells(self) -> int:
        """Halo (cells) that makes one tile's pass exact: the deepest branch's and the trunk's
        (the receptive field's radius, in cells of 2x2x2 voxels)."""
        branches = [self.scan.depth] + ([self.coarse.depth] if self.coarse else []) + ([self.prev.depth] if self.prev else [])
        return max(branches) + self.trunk_halo_cells

    # -- pieces ------------------------------------------------------------------------------------
    def scan_features(self, scan: torch.Tensor) -> torch.Tensor:
        """(B, 2, X, Y, Z), X, Y, Z even -> (B, scan_width, X/2, Y/2, Z/2) on the cell lattice."""
        return self.scan(space_to_depth(scan))

    def coarse_features(self, coarse: torch.Tensor | None) -> torch.Tensor | None:
        if self.coarse is None:
            return None
        if coarse is None:
            raise ValueError(f"level {self.config.level} is conditioned on a coarser level; pass its prediction")
        return self.coarse(coarse)

    def prev_features(self, prev: torch.Tensor) -> torch.Tensor:
        """(B, 13, x, y, z) one group's predictions -> (B, prev_width, x, y, z)."""
        return self.prev(prev)

    def prev_mask(self) -> torch.Tensor:
        """(8, 8) 1 where voxel group ``g`` (row) reads the predictions of group ``s`` (column):
        the groups before it (strictly lower triangular)."""
        return torch.ones(GROUPS, GROUPS).tril(-1)

    def all_groups_trunk_input(self, shared_f: torch.Tensor, prev_f: torch.Tensor | None) -> torch.Tensor:
        """The trunk's first 1x1x1 convolution (and ReLU) for all 8 groups at once: (B, 8, trunk_width, ...).

        Group ``g``'s input is the concatenation [shared features, features of groups 0..7 with
        those not in :meth:`prev_mask` zeroed, one-hot of ``g`` (shared weights)]; instead of
        building those 8 concatenations, the convolution is applied as two dense ones, the
        earlier-group part with its weights masked, which is the same function."""
        c, gconv = self.config, self.trunk_in
        ct, ns = gconv.cout, shared_f.shape[1]
        w = gconv.conv.weight.view(gconv.groups, ct, gconv.cin)
        b = gconv.conv.bias.view(gconv.groups, ct)
        if gconv.groups == 1:  # shared weights: the same network for every group, told the group index
            b = b + w[:, :, self.trunk_inputs - GROUPS:].permute(2, 0, 1)[:, 0]
            w = w.expand(GROUPS, ct, gconv.cin)
        x = conv3d(shared_f, w[:, :, :ns].reshape(GROUPS * ct, ns, 1, 1, 1), b.reshape(-1), 0)
        if self.prev is not None:
            cp = c.prev_width
            mask = self.prev_mask().to(w)[:, None, :, None]  # (g, 1, s, 1)
            wp = (w[:, :, ns: ns + GROUPS * cp].reshape(GROUPS, ct, GROUPS, cp) * mask).reshape(GROUPS * ct, GROUPS * cp)
            x = x + conv3d(prev_f.flatten(1, 2), wp[..., None, None, None], None, 0)
        return F.relu(x, inplace=True).unflatten(1, (GROUPS, ct))

    def trunk_heads(self, x: torch.Tensor, group: int | None = None) -> LevelOutput:
        """Trunk blocks and heads after the trunk's first convolution."""
        for block in self.trunk:
            x = block(x, group)
        return LevelOutput(self.tdf_head(x, group), self.sem_head(x, group))

    def shared_features(self, scan: torch.Tensor, coarse: torch.Tensor | None) -> torch.Tensor:
        """The features every voxel group reads, computed once per level: the scan branch's and the
        coarse branch's, concatenated (B, scan_width [+ coarse_width], X/2, Y/2, Z/2)."""
        scan_f = self.scan_features(scan)
        coarse_f = self.coarse_features(coarse)
        return scan_f if coarse_f is None else torch.cat([scan_f, coarse_f], 1)

    def predict_group(self, shared_f: torch.Tensor, prev_f: torch.Tensor | None, group: int) -> LevelOutput:
        """Raw outputs of voxel group ``group`` on its sub-lattice (inference).

        ``shared_f``: :meth:`shared_features`; ``prev_f``: (B, >= group * prev_width, ...) the
        features (:meth:`prev_features`) of groups ``0..group-1``, in order. The trunk's first 1x1x1
        convolution over the concatenated inputs is applied as a sum over its parts, skipping the
        later groups (zeros in training) and folding the group's one-hot channel into the bias:
        the same function as in :meth:`forward`, without building the concatenation."""
        c = self.config
        weight, bias = self.trunk_in.weights(group)
        ns = shared_f.shape[1]
        if c.group_weights == "shared":
            bias = bias + weight[:, self.trunk_inputs - GROUPS + group, 0, 0, 0]
        x = conv3d(shared_f, weight[:, :ns], bias, 0)
        if self.prev is not None and group > 0:
            n = group * c.prev_width
            x = x + conv3d(prev_f[:, :n], weight[:, ns: ns + n], None, 0)
        return self.trunk_heads(F.relu(x, inplace=True), group)

    # -- training: all groups in one pass ----------------------------------------------------------
    def forward(self, scan: torch.Tensor, coarse: torch.Tensor | None = None,
                prev: torch.Tensor | None = None) -> LevelOutput:
        """All 8 voxel groups in one pass, each fed ``prev`` (the ground truth, encoded like
        :func:`complete.data.format.encode_prediction`) for the groups before it.

        ``scan`` (B, 2, X, Y, Z) with X, Y, Z even; ``coarse`` (B, 13, X/2, Y/2, Z/2);
        ``prev`` (B, 13, X, Y, Z). Returns outputs per group, (B, 8, C, X/2, Y/2, Z/2).
        """
        if any(s % 2 for s in scan.shape[2:]):
            raise ValueError(f"training crops must have even sizes, got {tuple(scan.shape[2:])}")
        b = scan.shape[0]
        scan_f = self.scan_features(scan)  # (B, Cs, cells)
        coarse_f = self.coarse_features(coarse)
        prev_f = None
        if self.prev is not None:
            if prev is None:
                raise ValueError("an autoregressive level needs the earlier groups' targets (prev)")
            groups = split_groups(prev)  # (B, 8, 13, ...)
            prev_f = self.prev(groups.flatten(0, 1)).unflatten(0, (b, GROUPS))
        shared_f = scan_f if coarse_f is None else torch.cat([scan_f, coarse_f], 1)
        x = self.all_groups_trunk_input(shared_f, prev_f)  # (B, 8, trunk_width, cells)
        if self.trunk_groups == GROUPS:  # 8 networks as grouped convolutions
            out = self.trunk_heads(x.flatten(1, 2), )
            unflat = lambda t: t.unflatten(1, (GROUPS, -1))  # noqa: E731
        else:  # one network, the groups in the batch
            out = self.trunk_heads(x.flatten(0, 1), )
            unflat = lambda t: t.unflatten(0, (b, GROUPS))  # noqa: E731
        return LevelOutput(unflat(out.tdf), unflat(out.semantics))

    @torch.no_grad()
    def own_predictions(self, scan: torch.Tensor, coarse: torch.Tensor | None = None) -> torch.Tensor:
        """The earlier groups' inputs as inference makes them: this network's own predictions of
        the 8 groups, each from the ones before it, encoded like the targets that :meth:`forward`
        is fed (B, 13, X, Y, Z). Training feeds them to part of each batch (``self_feed``) so
        that the level learns to read its own, imperfect, earlier groups and not only the ground
        truth (the exposure bias of teacher forcing)."""
        shared_f = self.shared_features(scan, coarse)
        feats, preds = [], []
        for g in range(GROUPS):
            out = self.predict_group(shared_f, torch.cat(feats, 1) if feats else None, g)
            tdf = self.decode_tdf(out.tdf.float())
            enc = encode_prediction_t(tdf, decode_labels(out.semantics.float(), tdf))
            preds.append(enc)
            if self.prev is not None and g < GROUPS - 1:
                feats.append(self.prev_features(enc.to(shared_f.dtype)))
        return merge_groups(torch.stack(preds, 1), scan.shape[2:])

    # -- decoding ----------------------------------------------------------------------------------
    def label_logits(self, raw: torch.Tensor, dim: int = 1) -> torch.Tensor:
        """Semantic logits as inference decodes them: ``raw`` plus :attr:`label_bias` along ``dim``."""
        if self.label_bias is None:
            return raw
        shape = [1] * raw.ndim
        shape[dim] = -1
        return raw + self.label_bias.to(raw).view(shape)

    def decode_tdf(self, raw: torch.Tensor, dim: int = 1) -> torch.Tensor:
        """Raw TDF output to voxels in [0, 3] (the probabilistic head: the expectation over bins)."""
        if self.config.tdf_head == "deterministic":
            return raw.squeeze(dim).clamp(0, TRUNCATION)
        p = raw.float().softmax(dim)
        shape = [1] * p.ndim
        shape[dim] = -1
        return (p * self.bin_centres.view(shape)).sum(dim)

    def tdf_bin(self, tdf: torch.Tensor) -> torch.Tensor:
        """Target TDF (voxels) to the probabilistic head's bin index."""
        n = self.config.tdf_bins
        return (tdf.clamp(0, TRUNCATION) / TRUNCATION * (n - 1)).round().long()


def space_to_depth(x: torch.Tensor) -> torch.Tensor:
    """(B, C, X, Y, Z), X, Y, Z even -> (B, 8 * C, X/2, Y/2, Z/2): each cell's 8 voxel groups as channels."""
    return split_groups(x).flatten(1, 2)


def label_regions(tdf):
    """The voxel sets of :func:`decode_labels`'s rule, from a TDF (a tensor or an array): where the
    label is the best non-empty class (surface, TDF < 1.5 voxels) and where it is empty whatever
    the logits (the TDF is truncated, or not a number)."""
    return tdf < SURFACE_VOXELS, ~(tdf < TRUNCATION - 1e-3)


def decode_labels(logits: torch.Tensor, tdf: torch.Tensor, dim: int = 1) -> torch.Tensor:
    """Class ids from semantic logits, consistent with the TDF: the most likely class, but a
    non-empty one on the surface (TDF < 1.5 voxels) and empty (0) where the TDF is truncated."""
    surface, empty = label_regions(tdf)
    labels = logits.argmax(dim)
    solid = logits[(slice(None),) * dim + (slice(1, None),)].argmax(dim) + 1
    labels = torch.where(surface, solid, labels)
    return torch.where(empty, torch.zeros_like(labels), labels)


def count_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())
