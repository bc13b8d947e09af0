"""The shell of an apartment: its footprint split into rooms, walls with doors and windows, floors
and ceilings.

The footprint is split into rooms by a binary space partition; walls have thickness and stand on
the partition lines; every room is reachable through doors (openings) and exterior walls have
windows (openings with a frame and a pane, labelled ``window``). Frame and units as in
:mod:`.scene`.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from complete.synth.geometry import box
from complete.synth.materials import Finish, wood
from semantics.labels import CLASS_ID

if TYPE_CHECKING:  # annotations only: complete.synth.scene imports this module
    from complete.synth.scene import SceneConfig, _SceneBuilder

#: The kinds of room, each furnished by its own rules (:attr:`.furnishing.RoomLayout.RULES`).
ROOM_KINDS = ("living", "bedroom", "dining", "office", "kitchen")


@dataclass(frozen=True)
class Room:
    """One room of an apartment: its footprint, on the centre lines of its walls, and its kind."""

    lo: tuple[float, float]  #: (x, z) min corner of the room's footprint (wall centre lines), metres
    hi: tuple[float, float]  #: (x, z) max corner
    kind: str  #: one of ROOM_KINDS


@dataclass(frozen=True)
class Shell:
    """An apartment before anything is built: its footprint split into rooms, storey and walls."""

    width: float  #: footprint along x, metres
    depth: float  #: footprint along z, metres
    rooms: list[Room]
    height: float  #: ceiling height, metres
    wall_thickness: float  #: metres

    @property
    def rects(self) -> list[tuple[float, float, float, float]]:
        """(x0, z0, x1, z1) of each room, on the walls' centre lines."""
        return [(r.lo[0], r.lo[1], r.hi[0], r.hi[1]) for r in self.rooms]


def plan_shell(rng, config: SceneConfig) -> Shell:
    """The footprint (about the drawn room count times the drawn room area), its rooms and their
    kinds, the ceiling height and the wall thickness."""
    n = _room_count(rng, config)
    area = n * rng.uniform(*config.room_area)
    aspect = rng.uniform(*config.aspect)
    width = max(np.sqrt(area * aspect), config.min_room_side)
    depth = max(area / width, config.min_room_side)
    if rng.random() < 0.5:
        width, depth = depth, width
    width, depth = round(width, 2), round(depth, 2)
    rects = _partition(rng, width, depth, n, config.min_room_side)
    kinds = list(rng.permutation(ROOM_KINDS))
    if len(rects) == 1:
        kinds = [str(rng.choice(["living", "bedroom", "office", "dining"]))]
    rooms = [Room((r[0], r[1]), (r[2], r[3]), str(kinds[i % len(kinds)])) for i, r in enumerate(rects)]
    height = rng.uniform(*config.ceiling_height)
    return Shell(width, depth, rooms, height, rng.uniform(*config.wall_thickness))


def add_floors_and_ceilings(b: _SceneBuilder, rng, shell: Shell, finish: Finish, slab: float = 0.1) -> None:
    """A floor slab under and a ceiling slab over each room, out to its walls' outer faces."""
    for r in shell.rooms:
        lo = np.subtract(r.lo, shell.wall_thickness / 2)
        hi = np.add(r.hi, shell.wall_thickness / 2)
        b.add([box((lo[0], -slab, lo[1]), (hi[0], 0.0, hi[1]))], CLASS_ID["floor"],
              finish.floor if rng.random() < 0.6 else wood(rng))
        b.add([box((lo[0], shell.height, lo[1]), (hi[0], shell.height + slab, hi[1]))], CLASS_ID["ceiling"],
              finish.ceiling)


def place_doors(rng, config: SceneConfig, shell: Shell) -> tuple[dict, list[list]]:
    """Doors on a spanning tree over the rooms that share a wall (every room reachable), plus some
    loops. Returns the openings per wall line, ``{(axis, line): [(start, end, bottom, top, False)]}``,
    and per room the footprints (x0, z0, x1, z1) kept clear in front of its doors."""
    rects = shell.rects
    shared = _shared_walls(rects, min_overlap=config.door_width[1] + 0.6)
    parent = list(range(len(rects)))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    openings: dict[tuple, list] = {}
    keep_out: list[list] = [[] for _ in rects]
    for k in rng.permutation(len(shared)):
        i, j, axis, line, lo, hi = shared[k]
        if find(i) == find(j) and rng.random() > 0.3:
            continue
        parent[find(i)] = find(j)
        w = rng.uniform(*config.door_width)
        start = rng.uniform(lo + 0.3, hi - 0.3 - w)
        openings.setdefault((axis, line), []).append((start, start + w, 0.0, rng.uniform(*config.door_height), False))
        for room in (i, j):  # keep the doorway clear on both sides
            if axis == 0:
                keep_out[room].append((line - 0.9, start - 0.1, line + 0.9, start + w + 0.1))
            else:
                keep_out[room].append((start - 0.1, line - 0.9, start + w + 0.1, line + 0.9))
    return openings, keep_out


def add_walls(b: _SceneBuilder, rng, config: SceneConfig, shell: Shell, openings: dict, finish: Finish) -> None:
    """Every room side's wall, each stretch built once, with its doors (``openings``) and, on the
    apartment's exterior, windows (added to ``openings``)."""
    wall_t, height = shell.wall_thickness, shell.height
    segments: dict[tuple, list] = {}
    for r in shell.rects:
        for axis, line, lo, hi in ((0, r[0], r[1], r[3]), (0, r[2], r[1], r[3]), (1, r[1], r[0], r[2]), (1, r[3], r[0], r[2])):
            segments.setdefault((axis, line), []).append((lo, hi))
            if line in ((0.0, shell.width) if axis == 0 else (0.0, shell.depth)):
                openings.setdefault((axis, line), []).extend(_windows(rng, config, lo + wall_t, hi - wall_t, height))
    for (axis, line), spans in segments.items():
        for lo, hi in _union(spans):
            ops = [o for o in openings.get((axis, line), []) if lo <= o[0] and o[1] <= hi]
            lo_t, hi_t = lo - wall_t / 2, hi + wall_t / 2  # close the corners
            _wall(b, axis, line, lo_t, hi_t, height, wall_t, ops, finish.wall, finish.window)


def _union(spans):
    spans = sorted(spans)
    out = [list(spans[0])]
    for lo, hi in spans[1:]:
        if lo <= out[-1][1] + 1e-9:
            out[-1][1] = max(out[-1][1], hi)
        else:
            out.append([lo, hi])
    return [tuple(s) for s in out]


def _windows(rng, config, lo, hi, height):
    """Window openings (start, end, bottom, top, True) on one room's exterior side [lo, hi]."""
    out = []
    length = hi - lo
    if length < 1.6:
        return out
    for _ in range(int(rng.integers(config.windows_per_wall[0], config.windows_per_wall[1] + 1))):
        w = rng.uniform(0.8, min(1.6, length - 0.8))
        start = rng.uniform(lo + 0.4, hi - 0.4 - w)
        bottom, top = rng.uniform(0.8, 1.0), min(height - 0.2, rng.uniform(2.0, 2.2))
        if all(start + w + 0.2 <= o[0] or o[1] + 0.2 <= start for o in out):
            out.append((start, start + w, bottom, top, True))
    return out


def _room_count(rng, config: SceneConfig) -> int:
    lo, hi = config.rooms
    # Favour small apartments: P(n) proportional to 1 / n over the allowed range.
    n = np.arange(lo, hi + 1)
    p = 1.0 / n
    return int(rng.choice(n, p=p / p.sum()))


def _partition(rng, width: float, depth: float, count: int, min_side: float):
    """Split the footprint into ``count`` rooms (fewer if they would get too narrow)."""
    rects = [(0.0, 0.0, width, depth)]
    while len(rects) < count:
        rects.sort(key=lambda r: (r[2] - r[0]) * (r[3] - r[1]))
        x0, z0, x1, z1 = rects[-1]
        axis = 0 if (x1 - x0) >= (z1 - z0) else 1
        lo, hi = (x0, x1) if axis == 0 else (z0, z1)
        if hi - lo < 2 * min_side:
            break
        cut = float(np.clip(lo + (hi - lo) * rng.uniform(0.35, 0.65), lo + min_side, hi - min_side))
        cut = round(cut, 2)
        rects.pop()
        rects += [(x0, z0, cut, z1), (cut, z0, x1, z1)] if axis == 0 else [(x0, z0, x1, cut), (x0, cut, x1, z1)]
    return rects


def _shared_walls(rects, min_overlap: float):
    """(i, j, axis, line, lo, hi): rooms i and j share the wall ``axis = line`` over [lo, hi]."""
    pairs = []
    for i, a in enumerate(rects):
        for j, b in enumerate(rects[i + 1:], i + 1):
            for axis, (a_lo, a_hi, b_lo, b_hi) in ((0, (a[0], a[2], b[0], b[2])), (1, (a[1], a[3], b[1], b[3]))):
                other = (a[1], a[3], b[1], b[3]) if axis == 0 else (a[0], a[2], b[0], b[2])
                lo, hi = max(other[0], other[2]), min(other[1], other[3])
                for line in {a_hi} & {b_lo} | {a_lo} & {b_hi}:
                    if hi - lo >= min_overlap:
                        pairs.append((i, j, axis, line, lo, hi))
    return pairs


def _wall(builder, axis, line, lo, hi, height, thickness, openings, color, window_color) -> None:
    """A wall on ``axis = line`` (axis 0: a wall of constant x, running along z) from ``lo`` to
    ``hi``, with openings (start, end, bottom, top, is_window) along it."""
    t = thickness / 2

    def slab(a0, a1, y0, y1):
        if a1 - a0 < 1e-3 or y1 - y0 < 1e-3:
            return None
        return box((line - t, y0, a0), (line + t, y1, a1)) if axis == 0 else box((a0, y0, line - t), (a1, y1, line + t))

    parts, cursor = [], lo
    for start, end, bottom, top, is_window in sorted(openings):
        parts += [slab(cursor, start, 0, height), slab(start, end, 0, bottom), slab(start, end, top, height)]
        cursor = end
        if is_window:
            f = 0.04  # frame width
            frame = [slab(start, start + f, bottom, top), slab(end - f, end, bottom, top),
                     slab(start + f, end - f, bottom, bottom + f), slab(start + f, end - f, top - f, top)]
            pane_t = 0.01
            pane = (box((line - pane_t, bottom + f, start + f), (line + pane_t, top - f, end - f)) if axis == 0
                    else box((start + f, bottom + f, line - pane_t), (end - f, top - f, line + pane_t)))
            builder.add([p for p in frame if p is not None] + [pane], CLASS_ID["window"], window_color)
    parts.append(slab(cursor, hi, 0, height))
    builder.add([p for p in parts if p is not None], CLASS_ID["wall"], color)
