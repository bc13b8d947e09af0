"""The loss of one hierarchy level (Dai et al. 2018, Sec. 5): over all 8 voxel groups, TDF L1 in
voxels (or the cross entropy over the probabilistic head's bins) plus the semantic cross entropy
with :func:`semantics.class_weights.class_weights` (structural classes to objects 1 : 10)."""
from __future__ import annotations

import torch
import torch.nn.functional as F

from complete.network.groups import split_groups
from complete.network.level import LevelNet, encode_prediction_t


def encode_targets(tdf: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """(B, 1, X, Y, Z) TDF and (B, X, Y, Z) labels -> (B, 13, X, Y, Z), as the earlier groups'
    ground truth is fed to the network: encoded like their predictions at inference."""
    return encode_prediction_t(tdf[:, 0], labels)


def level_loss(net: LevelNet, out, tdf: torch.Tensor, labels: torch.Tensor, weights: torch.Tensor,
               semantic_weight: float) -> tuple[torch.Tensor, dict]:
    """Loss of all 8 groups: TDF (L1 in voxels, or bins' cross entropy) + weighted semantic CE;
    returns it and its parts (``geo``, ``sem``) as floats."""
    t = split_groups(tdf)  # (B, 8, 1, cells)
    lab = split_groups(labels[:, None]).squeeze(2)  # (B, 8, cells)
    raw_tdf, raw_sem = out.tdf.float(), out.semantics.float()
    if net.config.tdf_head == "deterministic":
        geo = (raw_tdf - t).abs().mean()
    else:
        geo = F.cross_entropy(raw_tdf.flatten(0, 1), net.tdf_bin(t.squeeze(2)).flatten(0, 1))
    sem = F.cross_entropy(raw_sem.flatten(0, 1), lab.flatten(0, 1), weight=weights)
    return geo + semantic_weight * sem, {"geo": float(geo.detach()), "sem": float(sem.detach())}
