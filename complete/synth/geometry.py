"""Triangle primitives for procedural scenes: boxes and prisms, with one label and albedo per part.

Pure numpy, so scenes can be generated (and tested) without Open3D. Every primitive is a closed,
outward-facing (counter-clockwise seen from outside) triangle mesh.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Corner k of a unit box has coordinates (k & 1, k >> 1 & 1, k >> 2 & 1) in (x, y, z).
_BOX_CORNERS = np.array([[(k >> a) & 1 for a in range(3)] for k in range(8)], dtype=np.float64)
_BOX_TRIANGLES = np.array([
    [0, 4, 6], [0, 6, 2],  # x = 0
    [1, 3, 7], [1, 7, 5],  # x = 1
    [0, 1, 5], [0, 5, 4],  # y = 0
    [2, 6, 7], [2, 7, 3],  # y = 1
    [0, 2, 3], [0, 3, 1],  # z = 0
    [4, 5, 7], [4, 7, 6],  # z = 1
], dtype=np.int32)


@dataclass
class Part:
    """One closed primitive: ``(n, 3)`` float64 vertices and ``(m, 3)`` int32 triangles."""

    vertices: np.ndarray
    triangles: np.ndarray

    def moved(self, yaw: float = 0.0, offset=(0.0, 0.0, 0.0)) -> "Part":
        """Rotated by ``yaw`` radians about +y (up), then translated by ``offset``."""
        c, s = np.cos(yaw), np.sin(yaw)
        rotation = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
        return Part(self.vertices @ rotation.T + np.asarray(offset, float), self.triangles)


def box(lo, hi) -> Part:
    """Axis-aligned box from corner ``lo`` to corner ``hi`` (metres)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    if np.any(hi <= lo):
        raise ValueError(f"box needs hi > lo on every axis, got lo {lo}, hi {hi}")
    return Part(lo + _BOX_CORNERS * (hi - lo), _BOX_TRIANGLES.copy())


def prism(center_xz, radius: float, y0: float, y1: float, sides: int = 12) -> Part:
    """A vertical ``sides``-gon prism (a cylinder) from height ``y0`` to ``y1``."""
    a = np.linspace(0, 2 * np.pi, sides, endpoint=False)
    ring = np.stack([center_xz[0] + radius * np.cos(a), np.zeros(sides), center_xz[1] + radius * np.sin(a)], 1)
    bottom, top = ring + [0, y0, 0], ring + [0, y1, 0]
    vertices = np.concatenate([bottom, top, [[center_xz[0], y0, center_xz[1]], [center_xz[0], y1, center_xz[1]]]])
    i = np.arange(sides)
    j = (i + 1) % sides
    cb, ct = 2 * sides, 2 * sides + 1
    # Angles grow from +x towards +z, i.e. clockwise seen from above (+y): orient accordingly.
    sides_tris = np.concatenate([np.stack([i, i + sides, j], 1), np.stack([j, i + sides, j + sides], 1)])
    caps = np.concatenate([np.stack([np.full(sides, cb), i, j], 1), np.stack([np.full(sides, ct), j + sides, i + sides], 1)])
    return Part(vertices, np.concatenate([sides_tris, caps]).astype(np.int32))


def merge(parts: list[Part]) -> Part:
    """One vertex/triangle list for several parts."""
    offsets = np.cumsum([0] + [len(p.vertices) for p in parts[:-1]])
    return Part(np.concatenate([p.vertices for p in parts]),
                np.concatenate([p.triangles + o for p, o in zip(parts, offsets)]).astype(np.int32))


def signed_volume(part: Part) -> float:
    """Volume enclosed by a closed mesh; positive when its triangles face outwards."""
    v = part.vertices[part.triangles]
    return float(np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6)
