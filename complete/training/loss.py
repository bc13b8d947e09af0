"""The loss of one hierarchy level (Dai et al. 2018, Sec. 5): over all 8 voxel groups, TDF L1 in
voxels (or the cross entropy over the probabilistic head's bins) plus the semantic cross entropy
with :func:`semantics.class_weights.class_weights` (structural classes to objects 1 : 10), over
the voxels the target knows (every voxel of the paper's target; those a complete scan observes,
with ``sc-datagen --targets complete-scan``; those a real scan observed, for its self-supervised
pairs, which train no semantics)."""
from __future__ import annotations

import torch
import torch.nn.functional as F

from complete.network.groups import split_groups
from complete.network.level import LevelNet, encode_prediction_t


def encode_targets(tdf: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """(B, 1, X, Y, Z) TDF and (B, X, Y, Z) labels -> (B, 13, X, Y, Z), as the earlier groups'
    ground truth is fed to the network: encoded like their predictions at inference."""
    return encode_prediction_t(tdf[:, 0], labels)


def gain_weights(tdf: torch.Tensor, scan: torch.Tensor, gain_weight: float) -> torch.Tensor | None:
    """Per-voxel TDF-loss weights (B, X, Y, Z): ``gain_weight`` on the target's surface (TDF below
    1 voxel) that the input scan (B, 2, X, Y, Z; channel 1 known) did not observe, 1 elsewhere;
    None when ``gain_weight`` is 1."""
    if gain_weight == 1:
        return None
    gained = (tdf[:, 0] < 1) & (scan[:, 1] < 0.5)
    return 1 + (gain_weight - 1) * gained.float()


def level_loss(net: LevelNet, out, tdf: torch.Tensor, labels: torch.Tensor, weights: torch.Tensor,
               semantic_weight: float, known: torch.Tensor | None = None, labeled: torch.Tensor | None = None,
               geo_weight: torch.Tensor | None = None) -> tuple[torch.Tensor, dict]:
    """Loss of all 8 groups: TDF (L1 in voxels, or bins' cross entropy) + weighted semantic CE;
    returns it and its parts (``geo``, ``sem``) as floats.

    ``known``: (B, X, Y, Z) bool, the voxels the target knows (the complete scan's targets, a real
    scan's observed voxels); the others count neither as surface nor as empty. ``labeled``: (B,)
    bool, the samples whose target has labels (a real scan's pair has none: no semantic loss).
    ``geo_weight``: (B, X, Y, Z) float, each voxel's weight in the TDF loss (default 1). The TDF
    loss is the weighted mean over the known voxels, the semantic loss the class-weighted mean
    over the known voxels of labelled samples. With none of the three every voxel counts once."""
    t = split_groups(tdf)  # (B, 8, 1, cells)
    lab = split_groups(labels[:, None]).squeeze(2)  # (B, 8, cells)
    raw_tdf, raw_sem = out.tdf.float(), out.semantics.float()
    if known is None and labeled is None and geo_weight is None:
        if net.config.tdf_head == "deterministic":
            geo = (raw_tdf - t).abs().mean()
        else:
            geo = F.cross_entropy(raw_tdf.flatten(0, 1), net.tdf_bin(t.squeeze(2)).flatten(0, 1))
        sem = F.cross_entropy(raw_sem.flatten(0, 1), lab.flatten(0, 1), weight=weights)
        return geo + semantic_weight * sem, {"geo": float(geo.detach()), "sem": float(sem.detach())}
    ones = torch.ones_like(tdf[:, 0])
    mask = split_groups((known.float() if known is not None else ones)[:, None]).squeeze(2)  # (B, 8, cells)
    wgeo = mask * (split_groups(geo_weight[:, None].float()).squeeze(2) if geo_weight is not None else 1.0)
    if net.config.tdf_head == "deterministic":
        geo = ((raw_tdf - t).abs().squeeze(2) * wgeo).sum() / mask.sum().clamp(min=1)
    else:
        per_voxel = F.cross_entropy(raw_tdf.flatten(0, 1), net.tdf_bin(t.squeeze(2)).flatten(0, 1), reduction="none")
        geo = (per_voxel * wgeo.flatten(0, 1)).sum() / mask.sum().clamp(min=1)
    smask = mask if labeled is None else mask * labeled.float().view(-1, *([1] * (mask.dim() - 1)))
    flat_lab, flat_mask = lab.flatten(0, 1), smask.flatten(0, 1)
    per_voxel = F.cross_entropy(raw_sem.flatten(0, 1), flat_lab, weight=weights, reduction="none")
    # the weighted mean over the counted voxels, as cross_entropy's own mean over all: sum w l / sum w
    sem = (per_voxel * flat_mask).sum() / (weights[flat_lab] * flat_mask).sum().clamp(min=1e-12)
    return geo + semantic_weight * sem, {"geo": float(geo.detach()), "sem": float(sem.detach())}
