"""ScanComplete's voxel groups (Dai et al. 2018, Sec. 5): the 8 interleaved sub-grids of stride 2.

Group ``g = 4a + 2b + c`` holds the voxels ``(2i + a, 2j + b, 2k + c)``: one voxel of every
2x2x2 *cell*. The cells form the lattice of the next coarser hierarchy level (coarse voxel ``I``
covers fine voxels ``2I`` and ``2I + 1``), so a group's sub-grid lines up voxel for voxel with the
coarser level, and a network that predicts one group runs on 1/8 of the voxels.

Grids of odd size are padded by one voxel (with ``fill``) to even size before splitting, and
:func:`merge_groups` crops them back.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

#: Number of voxel groups per hierarchy level.
GROUPS = 8
#: (a, b, c) offset of each group's voxels within their 2x2x2 cell, in group order.
OFFSETS = tuple((a, b, c) for a in (0, 1) for b in (0, 1) for c in (0, 1))


def cells(shape) -> tuple[int, int, int]:
    """The cell grid of a voxel grid of ``shape`` (X, Y, Z): ceil(X / 2), ..."""
    return tuple((int(s) + 1) // 2 for s in shape)


def pad_even(x: torch.Tensor, fill: float = 0.0) -> torch.Tensor:
    """(..., X, Y, Z) padded at the far end of each odd axis by one voxel of ``fill``."""
    pad = []
    for s in reversed(x.shape[-3:]):
        pad += [0, s % 2]
    return F.pad(x, pad, value=fill) if any(pad) else x


def split_groups(x: torch.Tensor, fill: float = 0.0) -> torch.Tensor:
    """(B, C, X, Y, Z) -> (B, 8, C, ceil(X/2), ceil(Y/2), ceil(Z/2)): the voxel groups in order."""
    x = pad_even(x, fill)
    b, c, nx, ny, nz = x.shape
    x = x.reshape(b, c, nx // 2, 2, ny // 2, 2, nz // 2, 2)
    return x.permute(0, 3, 5, 7, 1, 2, 4, 6).reshape(b, GROUPS, c, nx // 2, ny // 2, nz // 2)


def merge_groups(groups: torch.Tensor, shape=None) -> torch.Tensor:
    """Inverse of :func:`split_groups`: (B, 8, C, x, y, z) -> (B, C, X, Y, Z), cropped to ``shape``
    (X, Y, Z; default the full 2x size)."""
    b, g, c, nx, ny, nz = groups.shape
    if g != GROUPS:
        raise ValueError(f"expected {GROUPS} voxel groups on axis 1, got {g}")
    x = groups.reshape(b, 2, 2, 2, c, nx, ny, nz).permute(0, 4, 5, 1, 6, 2, 7, 3)
    x = x.reshape(b, c, 2 * nx, 2 * ny, 2 * nz)
    if shape is not None:
        x = x[..., : shape[0], : shape[1], : shape[2]]
    return x
