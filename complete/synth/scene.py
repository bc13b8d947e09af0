"""Procedural indoor scenes: apartments of rooms, furnished with parametrised primitives.

ScanComplete trains on SUNCG (Dai et al. 2018, Sec. 4), which is no longer distributed. These
scenes stand in for it. Every scene is a pure function of its seed (:func:`generate_scene`): the
same seed gives identical arrays on any machine, so generation can be spread over processes or a
cluster without coordination.

Frame: metres, y up, the floor's top at y = 0, the apartment's footprint in x and z from 0.
Every triangle carries one of the 11 classes of :mod:`semantics.labels`.

Layout. The footprint is split into rooms by a binary space partition; walls have thickness and
stand on the partition lines; every room is reachable through doors (openings) and exterior walls
have windows (openings with a frame and a pane, labelled ``window``). Furniture is placed by
simple rules: beds, sofas, cabinets, shelves, desks and TVs against walls; tables free-standing
with chairs around them; small objects on tables, shelves, nightstands and the floor; nothing
interpenetrates (footprints are kept apart, except chairs tucked under a table's top).
"""
from __future__ import annotations

import colorsys
from dataclasses import dataclass, field

import numpy as np

from complete.synth.geometry import Part, box, merge, prism
from reconstruct.runtime.errors import InputError
from semantics.labels import CLASS_ID, NUM_CLASSES


@dataclass
class SceneConfig:
    """The distribution that scenes are drawn from."""

    rooms: tuple[int, int] = (1, 8)
    """Range of the number of rooms (inclusive); the count is drawn favouring small apartments."""
    room_area: tuple[float, float] = (9.0, 30.0)
    """Range of the mean room area, m^2 (9 m^2: a 3 x 3 m room; 8 rooms of 30 m^2 span about 15.5 x 15.5 m)."""
    aspect: tuple[float, float] = (0.6, 1.0)
    """Range of the footprint's short side over its long side."""
    min_room_side: float = 2.4
    """No room is narrower than this, metres."""
    wall_thickness: tuple[float, float] = (0.10, 0.20)
    ceiling_height: tuple[float, float] = (2.4, 3.0)
    door_width: tuple[float, float] = (0.8, 1.0)
    door_height: tuple[float, float] = (2.0, 2.15)
    windows_per_wall: tuple[int, int] = (0, 2)
    """Windows per room side on an exterior wall at least 1.6 m long."""
    furniture_scale: float = 1.0
    """Multiplies the number of optional pieces per room (0 keeps only each room's main pieces)."""

    def __post_init__(self):
        if not 1 <= self.rooms[0] <= self.rooms[1]:
            raise InputError(f"rooms must be a range (lo, hi) with 1 <= lo <= hi, got {self.rooms}")
        if not 0 < self.room_area[0] <= self.room_area[1]:
            raise InputError(f"room_area must be a positive range, got {self.room_area}")


#: Named scene distributions.
PRESETS = {
    "default": SceneConfig(),
    "two-room": SceneConfig(rooms=(2, 2), room_area=(12.0, 18.0)),
    "small": SceneConfig(rooms=(1, 1), room_area=(9.0, 9.0), aspect=(1.0, 1.0)),  # a 3 x 3 m room
    "large": SceneConfig(rooms=(8, 8), room_area=(30.0, 30.0), aspect=(1.0, 1.0)),  # 15.5 x 15.5 m
}

ROOM_KINDS = ("living", "bedroom", "dining", "office", "kitchen")


@dataclass(frozen=True)
class Room:
    lo: tuple[float, float]  #: (x, z) min corner of the room's footprint (wall centre lines), metres
    hi: tuple[float, float]  #: (x, z) max corner
    kind: str  #: one of ROOM_KINDS


@dataclass(frozen=True, eq=False)
class SynthScene:
    """A generated scene as one triangle soup, with a label, albedo and instance per triangle."""

    seed: int
    vertices: np.ndarray  #: (V, 3) float32 metres, y up, floor at y = 0
    triangles: np.ndarray  #: (T, 3) int32
    labels: np.ndarray  #: (T,) uint8 class ids (semantics.CLASSES)
    albedo: np.ndarray  #: (T, 3) float32 RGB in [0, 1]
    instances: np.ndarray  #: (T,) int32 object index
    rooms: tuple[Room, ...]
    ceiling_height: float  #: metres
    footprints: np.ndarray  #: (K, 4) float (x0, z0, x1, z1) of furniture on the floor, metres

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) min and max corner of all geometry, metres."""
        return np.stack([self.vertices.min(axis=0), self.vertices.max(axis=0)]).astype(np.float64)

    @property
    def extent(self) -> np.ndarray:
        return self.bounds[1] - self.bounds[0]

    def class_histogram(self) -> np.ndarray:
        """(NUM_CLASSES,) triangle count per class."""
        return np.bincount(self.labels, minlength=NUM_CLASSES)

    def inside_room(self, xz: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """(N,) bool: points (N, 2) inside some room, at least ``margin`` from its walls' centre lines."""
        xz = np.atleast_2d(xz)
        ok = np.zeros(len(xz), bool)
        for r in self.rooms:
            ok |= np.all((xz >= np.add(r.lo, margin)) & (xz <= np.subtract(r.hi, margin)), axis=1)
        return ok

    def on_furniture(self, xz: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """(N,) bool: points (N, 2) over some piece of furniture's footprint, grown by ``margin``."""
        xz = np.atleast_2d(xz)
        if len(self.footprints) == 0:
            return np.zeros(len(xz), bool)
        f = self.footprints
        inside = ((xz[:, None, 0] >= f[None, :, 0] - margin) & (xz[:, None, 0] <= f[None, :, 2] + margin)
                  & (xz[:, None, 1] >= f[None, :, 1] - margin) & (xz[:, None, 1] <= f[None, :, 3] + margin))
        return inside.any(axis=1)


# -- colours ---------------------------------------------------------------------------------------
def _hsv(rng, h, s, v) -> tuple[float, float, float]:
    """An RGB albedo with hue, saturation and value drawn from the given ranges."""
    return colorsys.hsv_to_rgb(rng.uniform(*h) % 1.0, rng.uniform(*s), rng.uniform(*v))


def _wood(rng):
    return _hsv(rng, (0.05, 0.11), (0.35, 0.7), (0.3, 0.75))


def _fabric(rng):
    return _hsv(rng, (0.0, 1.0), (0.2, 0.7), (0.3, 0.85))


def _neutral(rng, lo=0.6, hi=0.95):
    return _hsv(rng, (0.0, 1.0), (0.0, 0.12), (lo, hi))


# -- furniture, in a local frame: back against z = 0, facing +z, centred on x = 0, floor at y = 0 --
@dataclass
class Item:
    """A piece of furniture (or an object) in its local frame, with its surfaces for objects."""

    label: int
    color: tuple[float, float, float]
    parts: list[Part]
    surfaces: list[tuple[float, float, float, float, float]] = field(default_factory=list)
    """(height, x0, x1, z0, z1) rectangles in the local frame that objects can stand on."""


def bed(rng) -> Item:
    w = rng.uniform(0.9, 1.0) if rng.random() < 0.4 else rng.uniform(1.4, 1.8)
    length, h = rng.uniform(1.9, 2.1), rng.uniform(0.25, 0.4)
    m = rng.uniform(0.15, 0.25)
    parts = [box((-w / 2, 0, 0.06), (w / 2, h, length)),
             box((-w / 2 + 0.02, h, 0.08), (w / 2 - 0.02, h + m, length - 0.02)),
             box((-w / 2, 0, 0), (w / 2, rng.uniform(0.8, 1.2), 0.06))]
    pillows = [(0.0, w - 0.3)] if w < 1.2 else [(-w / 4, w / 2 - 0.2), (w / 4, w / 2 - 0.2)]
    for cx, pw in pillows:
        parts.append(box((cx - pw / 2, h + m, 0.12), (cx + pw / 2, h + m + 0.12, 0.5)))
    return Item(CLASS_ID["bed"], _fabric(rng), parts)


def chair(rng) -> Item:
    s, seat = rng.uniform(0.42, 0.5), rng.uniform(0.43, 0.48)
    t, leg = rng.uniform(0.04, 0.06), 0.035
    back = rng.uniform(0.8, 1.0)
    parts = [box((-s / 2, seat - t, 0), (s / 2, seat, s)),
             box((-s / 2, seat, 0), (s / 2, back, 0.04))]
    for x in (-s / 2, s / 2 - leg):
        for z in (0.0, s - leg):
            parts.append(box((x, 0, z), (x + leg, seat - t, z + leg)))
    return Item(CLASS_ID["chair"], _wood(rng) if rng.random() < 0.6 else _fabric(rng), parts)


def sofa(rng) -> Item:
    w, d = rng.uniform(1.4, 2.4), rng.uniform(0.8, 0.95)
    seat, back_t = rng.uniform(0.4, 0.45), rng.uniform(0.15, 0.25)
    arm_w, arm_h = rng.uniform(0.12, 0.18), rng.uniform(0.55, 0.65)
    parts = [box((-w / 2 + arm_w, 0, back_t), (w / 2 - arm_w, seat, d)),
             box((-w / 2, 0, 0), (w / 2, rng.uniform(0.8, 0.95), back_t)),
             box((-w / 2, 0, back_t), (-w / 2 + arm_w, arm_h, d)),
             box((w / 2 - arm_w, 0, back_t), (w / 2, arm_h, d))]
    return Item(CLASS_ID["sofa"], _fabric(rng), parts)


def table(rng, kind: str = "dining") -> Item:
    if kind == "coffee":
        w, d, h = rng.uniform(0.8, 1.2), rng.uniform(0.5, 0.7), rng.uniform(0.4, 0.5)
    else:
        w, d, h = rng.uniform(1.0, 1.8), rng.uniform(0.7, 1.0), rng.uniform(0.72, 0.76)
    t, leg, inset = rng.uniform(0.03, 0.05), rng.uniform(0.04, 0.07), 0.04
    parts = [box((-w / 2, h - t, 0), (w / 2, h, d))]
    for x in (-w / 2 + inset, w / 2 - inset - leg):
        for z in (inset, d - inset - leg):
            parts.append(box((x, 0, z), (x + leg, h - t, z + leg)))
    return Item(CLASS_ID["table"], _wood(rng), parts, [(h, -w / 2, w / 2, 0, d)])


def cabinet(rng, kind: str | None = None) -> Item:
    """Cabinets, dressers, wardrobes and nightstands: a body with drawer or door fronts."""
    kind = kind or rng.choice(["dresser", "wardrobe", "cabinet"])
    w, d, h = {"nightstand": (rng.uniform(0.4, 0.5), rng.uniform(0.35, 0.45), rng.uniform(0.45, 0.6)),
               "dresser": (rng.uniform(0.8, 1.4), rng.uniform(0.4, 0.55), rng.uniform(0.75, 1.0)),
               "wardrobe": (rng.uniform(0.9, 1.6), rng.uniform(0.5, 0.6), rng.uniform(1.8, 2.1)),
               "cabinet": (rng.uniform(0.6, 1.2), rng.uniform(0.35, 0.5), rng.uniform(0.8, 1.4)),
               "counter": (rng.uniform(1.2, 2.4), rng.uniform(0.55, 0.65), rng.uniform(0.86, 0.92))}[kind]
    parts = [box((-w / 2, 0.05, 0), (w / 2, h, d)), box((-w / 2 + 0.03, 0, 0.03), (w / 2 - 0.03, 0.05, d - 0.03))]
    rows = max(1, int(h / 0.3)) if kind != "wardrobe" else 1
    cols = 2 if w > 0.7 else 1
    gap = 0.015
    for r in range(rows):
        y0 = 0.05 + r * (h - 0.05) / rows
        y1 = 0.05 + (r + 1) * (h - 0.05) / rows
        for c in range(cols):
            x0 = -w / 2 + c * w / cols
            parts.append(box((x0 + gap, y0 + gap, d), (x0 + w / cols - gap, y1 - gap, d + 0.02)))
    surfaces = [(h, -w / 2, w / 2, 0, d)] if h < 1.3 else []
    return Item(CLASS_ID["furniture"], _wood(rng) if rng.random() < 0.6 else _neutral(rng), parts, surfaces)


def shelf(rng) -> Item:
    w, d, h = rng.uniform(0.6, 1.2), rng.uniform(0.28, 0.4), rng.uniform(1.2, 2.0)
    t = 0.025
    boards = int(rng.integers(3, 6))
    parts = [box((-w / 2, 0, 0), (-w / 2 + t, h, d)), box((w / 2 - t, 0, 0), (w / 2, h, d)),
             box((-w / 2 + t, 0, 0), (w / 2 - t, h, t))]
    surfaces = []
    for i in range(boards):
        y = i * (h - t) / (boards - 1)
        parts.append(box((-w / 2 + t, y, t), (w / 2 - t, y + t, d)))
        if i < boards - 1:
            surfaces.append((y + t, -w / 2 + t, w / 2 - t, t, d))
    return Item(CLASS_ID["furniture"], _wood(rng) if rng.random() < 0.7 else _neutral(rng), parts, surfaces)


def desk(rng) -> Item:
    w, d, h = rng.uniform(1.0, 1.6), rng.uniform(0.5, 0.7), rng.uniform(0.72, 0.76)
    t = 0.03
    parts = [box((-w / 2, h - t, 0), (w / 2, h, d)), box((-w / 2, 0, 0), (-w / 2 + t, h - t, d)),
             box((w / 2 - t, 0, 0), (w / 2, h - t, d)), box((-w / 2 + t, h - 0.3, 0), (w / 2 - t, h - t, 0.02))]
    return Item(CLASS_ID["furniture"], _wood(rng) if rng.random() < 0.6 else _neutral(rng), parts,
                [(h, -w / 2, w / 2, 0, d)])


def tv(rng, bottom: float, foot_from: float | None = None) -> Item:
    """A screen whose lower edge is at ``bottom`` metres: on a foot from ``foot_from`` (a stand's
    top), or on the wall."""
    w = rng.uniform(0.8, 1.4)
    h, d = w * rng.uniform(0.56, 0.6), rng.uniform(0.04, 0.08)
    parts = [box((-w / 2, bottom, 0.02), (w / 2, bottom + h, 0.02 + d))]
    if foot_from is not None and bottom > foot_from + 1e-3:
        parts.append(box((-0.1, foot_from, 0.03), (0.1, bottom, 0.03 + d)))
    return Item(CLASS_ID["tv"], _neutral(rng, 0.03, 0.15), parts)


def small_object(rng, max_w: float, max_d: float, floor: bool = False) -> Item:
    """A small item (books, a vase, a lamp, a box; on the floor: a plant, a bin, a floor lamp),
    centred on the local origin, standing on y = 0."""
    label, color = CLASS_ID["objects"], _hsv(rng, (0, 1), (0.4, 0.9), (0.4, 0.95))
    kind = rng.choice(["plant", "bin", "floor_lamp", "box"] if floor else ["books", "vase", "lamp", "box", "cup"])
    r = min(max_w, max_d) / 2
    if kind == "books":
        parts, x = [], -min(0.25, max_w / 2 - 0.02)
        for _ in range(int(rng.integers(2, 6))):
            t = rng.uniform(0.02, 0.05)
            if x + t > min(0.25, max_w / 2):
                break
            parts.append(box((x, 0, -min(0.1, r)), (x + t, rng.uniform(0.15, 0.28), min(0.1, r))))
            x += t
        parts = parts or [box((-0.05, 0, -0.05), (0.05, 0.2, 0.05))]
    elif kind == "vase":
        parts = [prism((0, 0), min(rng.uniform(0.05, 0.1), r), 0, rng.uniform(0.15, 0.4))]
    elif kind == "cup":
        parts = [prism((0, 0), min(0.045, r), 0, 0.1, sides=8)]
    elif kind == "lamp":
        rr = min(rng.uniform(0.1, 0.18), r)
        parts = [prism((0, 0), rr * 0.5, 0, 0.03, 8), prism((0, 0), 0.015, 0.03, 0.3, 6), prism((0, 0), rr, 0.3, 0.5)]
    elif kind == "plant":
        rr = min(rng.uniform(0.15, 0.25), r)
        pot = rng.uniform(0.25, 0.4)
        parts = [prism((0, 0), rr * 0.8, 0, pot), prism((0, 0), rr, pot, pot + rng.uniform(0.3, 0.8), 7)]
    elif kind == "bin":
        parts = [prism((0, 0), min(rng.uniform(0.12, 0.2), r), 0, rng.uniform(0.3, 0.45))]
    elif kind == "floor_lamp":
        parts = [prism((0, 0), min(0.15, r), 0, 0.03, 8), prism((0, 0), 0.02, 0.03, 1.4, 6),
                 prism((0, 0), min(0.22, r), 1.4, 1.7)]
    else:
        s = [rng.uniform(0.1, min(0.4, 2 * r)), rng.uniform(0.08, 0.35), rng.uniform(0.1, min(0.4, 2 * r))]
        parts = [box((-s[0] / 2, 0, -s[2] / 2), (s[0] / 2, s[1], s[2] / 2))]
    return Item(label, color, parts)


# -- layout ------------------------------------------------------------------------------------------
class _SceneBuilder:
    def __init__(self):
        self.parts: list[Part] = []
        self.labels: list[int] = []
        self.colors: list[tuple] = []
        self.instances: list[int] = []
        self.footprints: list[tuple] = []
        self._instance = 0

    def add(self, parts: list[Part], label: int, color, footprint=None) -> None:
        for p in parts:
            self.parts.append(p)
            self.labels.append(label)
            self.colors.append(color)
            self.instances.append(self._instance)
        self._instance += 1
        if footprint is not None:
            self.footprints.append(footprint)

    def build(self, seed, rooms, height) -> SynthScene:
        mesh = merge(self.parts)
        counts = [len(p.triangles) for p in self.parts]
        rep = lambda values: np.repeat(np.asarray(values), counts, axis=0)  # noqa: E731
        return SynthScene(seed, mesh.vertices.astype(np.float32), mesh.triangles.astype(np.int32),
                          rep(self.labels).astype(np.uint8), rep(self.colors).astype(np.float32),
                          rep(self.instances).astype(np.int32), tuple(rooms), float(height),
                          np.asarray(self.footprints, float).reshape(-1, 4))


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


class _RoomLayout:
    """Furniture placement inside one room: footprints kept apart, rules per room kind."""

    SIDES = ("south", "north", "west", "east")

    def __init__(self, builder: _SceneBuilder, rng, room: Room, wall_t: float, keep_out: list):
        self.b, self.rng, self.room = builder, rng, room
        self.inner = (room.lo[0] + wall_t / 2, room.lo[1] + wall_t / 2, room.hi[0] - wall_t / 2, room.hi[1] - wall_t / 2)
        self.occupied = list(keep_out)

    @staticmethod
    def _rect(parts):
        v = np.concatenate([p.vertices for p in parts])
        return (v[:, 0].min(), v[:, 2].min(), v[:, 0].max(), v[:, 2].max())

    def _free(self, rect, margin=0.05, ignore=()):
        x0, z0, x1, z1 = self.inner
        if rect[0] < x0 - 1e-6 or rect[1] < z0 - 1e-6 or rect[2] > x1 + 1e-6 or rect[3] > z1 + 1e-6:
            return False
        return all(rect[2] + margin <= o[0] or o[2] + margin <= rect[0] or rect[3] + margin <= o[1]
                   or o[3] + margin <= rect[1] for k, o in enumerate(self.occupied) if k not in ignore)

    def _wall_anchor(self, side, t):
        x0, z0, x1, z1 = self.inner
        return {"south": (0.0, (x0 + t * (x1 - x0), z0)), "north": (np.pi, (x0 + t * (x1 - x0), z1)),
                "west": (np.pi / 2, (x0, z0 + t * (z1 - z0))), "east": (-np.pi / 2, (x1, z0 + t * (z1 - z0)))}[side]

    def put(self, item: Item, yaw: float, anchor, check=True, occupy=True, ignore=()):
        """Place ``item`` with its local origin at ``anchor`` (x, z); returns the placement or None."""
        parts = [p.moved(yaw, (anchor[0], 0.0, anchor[1])) for p in item.parts]
        rect = self._rect(parts)
        if check and not self._free(rect, ignore=ignore):
            return None
        self.b.add(parts, item.label, item.color, footprint=rect if occupy else None)
        if occupy:
            self.occupied.append(rect)
        for h, sx0, sx1, sz0, sz1 in item.surfaces:
            self._objects_on(yaw, anchor, h, sx0, sx1, sz0, sz1)
        return yaw, anchor, rect

    def against_wall(self, item: Item, side=None, t=None, tries=40):
        for _ in range(tries):
            s = side or self.rng.choice(self.SIDES)
            placed = self.put(item, *self._wall_anchor(s, self.rng.uniform(0.05, 0.95) if t is None else t))
            if placed:
                return s, placed
            if t is not None:
                return None
        return None

    def free_standing(self, item: Item, margin=0.6, tries=40):
        x0, z0, x1, z1 = self.inner
        if x1 - x0 < 2 * margin or z1 - z0 < 2 * margin:
            return None
        for _ in range(tries):
            yaw = float(self.rng.choice([0.0, np.pi / 2]))
            placed = self.put(item, yaw, (self.rng.uniform(x0 + margin, x1 - margin), self.rng.uniform(z0 + margin, z1 - margin)))
            if placed:
                return placed
        return None

    def _objects_on(self, yaw, anchor, h, sx0, sx1, sz0, sz1, count=None):
        rng = self.rng
        count = int(rng.integers(0, 4)) if count is None else count
        taken = []
        c, s = np.cos(yaw), np.sin(yaw)
        for _ in range(count):
            for _ in range(8):
                obj = small_object(rng, (sx1 - sx0) * 0.8, (sz1 - sz0) * 0.8)
                v = np.concatenate([p.vertices for p in obj.parts])
                half = np.abs(v[:, [0, 2]]).max(axis=0) + 0.02
                if sx1 - sx0 < 2 * half[0] or sz1 - sz0 < 2 * half[1]:
                    continue
                lx, lz = rng.uniform(sx0 + half[0], sx1 - half[0]), rng.uniform(sz0 + half[1], sz1 - half[1])
                r = (lx - half[0], lz - half[1], lx + half[0], lz + half[1])
                if any(not (r[2] <= o[0] or o[2] <= r[0] or r[3] <= o[1] or o[3] <= r[1]) for o in taken):
                    continue
                taken.append(r)
                world = (anchor[0] + c * lx + s * lz, anchor[1] - s * lx + c * lz)
                self.b.add([p.moved(yaw, (world[0], h, world[1])) for p in obj.parts],
                           obj.label, obj.color)
                break

    def along_wall(self, placed, item: Item, gap=0.05):
        """``item`` against the same wall right beside a placed piece (left or right)."""
        yaw, anchor, rect = placed
        along = np.array([np.cos(yaw), -np.sin(yaw)])  # local +x in the world's (x, z)
        width = _extent_along(rect, along)
        v = np.concatenate([p.vertices for p in item.parts])
        w = v[:, 0].max() - v[:, 0].min()
        for sign in self.rng.permutation([-1, 1]):
            a = np.asarray(anchor) + sign * along * (width / 2 + gap + w / 2)
            if self.put(item, yaw, a):
                return True
        return False

    def chairs_around(self, placed, rng):
        """Chairs facing a table on its long sides (and ends when there is room)."""
        yaw, anchor, rect = placed
        cx, cz = (rect[0] + rect[2]) / 2, (rect[1] + rect[3]) / 2
        hx, hz = (rect[2] - rect[0]) / 2, (rect[3] - rect[1]) / 2
        template = chair(rng)
        seat = max(p.vertices[:, 2].max() for p in template.parts)  # the chair's depth
        table_index = len(self.occupied) - 1
        for axis in (0, 1):
            length = 2 * (hz if axis == 0 else hx)  # chairs on the x sides line up along z
            n = max(1, int(length / 0.65)) if length > 1.1 or rng.random() < 0.5 else 1
            for sign in (-1, 1):
                if rng.random() < 0.2:
                    continue
                for k in range(n):
                    off = (k + 0.5) / n * length - length / 2
                    if axis == 0:  # chairs on the x sides, facing -sign x
                        back = (cx + sign * (hx + seat - 0.05), cz + off)
                        chair_yaw = -sign * np.pi / 2
                    else:
                        back = (cx + off, cz + sign * (hz + seat - 0.05))
                        chair_yaw = 0.0 if sign < 0 else np.pi
                    self.put(template, chair_yaw, back, ignore=(table_index,))

    def furnish(self, kind: str, scale: float):
        """The pieces that the rules of the room's ``kind`` place, then small objects on the floor."""
        x0, z0, x1, z1 = self.inner
        # Bigger rooms hold more optional pieces: the rates of the rules are for a 12 m^2 room.
        density = scale * max(1.0, (x1 - x0) * (z1 - z0) / 12.0)
        optional = lambda k: int(self.rng.poisson(k * density))  # noqa: E731
        self.RULES[kind](self, optional, scale)
        for _ in range(optional(1.2)):
            self.against_wall(small_object(self.rng, 0.5, 0.5, floor=True), tries=10)

    def _bedroom(self, optional, scale):
        """A bed with nightstands beside it, dressers or wardrobes, sometimes a desk."""
        rng = self.rng
        placed = self.against_wall(bed(rng))
        if placed:
            for _ in range(int(rng.integers(1, 3))):
                self.along_wall(placed[1], cabinet(rng, "nightstand"))
        for _ in range(1 + optional(0.6)):
            self.against_wall(cabinet(rng, rng.choice(["dresser", "wardrobe"])))
        if rng.random() < 0.4 * scale:
            self._desk_corner()

    def _living(self, optional, scale):
        """A sofa facing a coffee table, a TV, shelves, a few chairs."""
        self._sofa_corner()
        self._tv_wall()
        for _ in range(optional(1.0)):
            self.against_wall(shelf(self.rng))
        for _ in range(optional(0.5)):
            self.free_standing(chair(self.rng), margin=0.5)

    def _dining(self, optional, scale):
        """A free-standing table with chairs around it, cabinets."""
        placed = self.free_standing(table(self.rng), margin=0.8)
        if placed:
            self.chairs_around(placed, self.rng)
        for _ in range(optional(1.0)):
            self.against_wall(cabinet(self.rng))

    def _office(self, optional, scale):
        """A desk and its chair, shelves, cabinets."""
        self._desk_corner()
        for _ in range(1 + optional(1.0)):
            self.against_wall(shelf(self.rng))
        for _ in range(optional(0.6)):
            self.against_wall(cabinet(self.rng, "cabinet"))

    def _kitchen(self, optional, scale):
        """Counters along the walls, a table with chairs."""
        for _ in range(1 + optional(1.0)):
            self.against_wall(cabinet(self.rng, "counter"))
        placed = self.free_standing(table(self.rng), margin=0.7)
        if placed:
            self.chairs_around(placed, self.rng)

    #: The furnishing rule of each room kind (ROOM_KINDS).
    RULES = {"bedroom": _bedroom, "living": _living, "dining": _dining, "office": _office, "kitchen": _kitchen}

    def _sofa_corner(self):
        """A sofa against a wall and a coffee table in front of it."""
        rng = self.rng
        placed = self.against_wall(sofa(rng))
        if placed:
            yaw, anchor, rect = placed[1]
            facing = np.array([np.sin(yaw), np.cos(yaw)])
            coffee = table(rng, "coffee")
            depth = _extent_along(rect, facing)
            self.put(coffee, yaw, np.asarray(anchor) + facing * (depth + rng.uniform(0.35, 0.5)))

    def _tv_wall(self):
        """A TV on a low cabinet against a wall, or on the wall where no cabinet fits."""
        rng = self.rng
        h_stand = rng.uniform(0.4, 0.6)
        stand = _low(cabinet(rng, "cabinet"), h_stand)
        screen = tv(rng, h_stand + 0.05, foot_from=h_stand)
        on_stand = self.against_wall(stand)
        if on_stand:
            yaw, anchor, _ = on_stand[1]
            self.put(screen, yaw, anchor, check=False, occupy=False)
        else:
            self.against_wall(tv(rng, rng.uniform(0.9, 1.2)))

    def _desk_corner(self):
        placed = self.against_wall(desk(self.rng))
        if placed:
            yaw, anchor, rect = placed[1]
            facing = np.array([np.sin(yaw), np.cos(yaw)])
            depth = _extent_along(rect, facing)
            seat = chair(self.rng)
            seat_depth = max(p.vertices[:, 2].max() for p in seat.parts)
            # The chair's front edge 8 cm under the desk's top, its back to the room.
            self.put(seat, yaw + np.pi, np.asarray(anchor) + facing * (depth + seat_depth - 0.08),
                     ignore=(len(self.occupied) - 1,))


def _extent_along(rect, direction) -> float:
    """Size of a footprint (x0, z0, x1, z1) along an axis-aligned unit ``direction`` (x, z)."""
    return float(np.dot([rect[2] - rect[0], rect[3] - rect[1]], np.abs(direction)))


def _low(item: Item, height: float) -> Item:
    """A cabinet squashed to ``height`` (a TV stand)."""
    top = max(p.vertices[:, 1].max() for p in item.parts)
    parts = [Part(p.vertices * [1, height / top, 1], p.triangles) for p in item.parts]
    return Item(item.label, item.color, parts)  # no surfaces: the TV stands on it


def generate_scene(seed: int, config: SceneConfig | None = None) -> SynthScene:
    """The scene of ``seed``: an apartment with walls, floor, ceiling, openings and furniture."""
    config = config or SceneConfig()
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5C5E]))
    shell = _plan_shell(rng, config)
    finish = _Finish.draw(rng)
    b = _SceneBuilder()
    _add_floors_and_ceilings(b, rng, shell, finish)
    openings, keep_out = _place_doors(rng, config, shell)
    _add_walls(b, rng, config, shell, openings, finish)
    for room, clear in zip(shell.rooms, keep_out):
        _RoomLayout(b, rng, room, shell.wall_thickness, clear).furnish(room.kind, config.furniture_scale)
    return b.build(int(seed), shell.rooms, shell.height)


@dataclass(frozen=True)
class _Shell:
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


@dataclass(frozen=True)
class _Finish:
    """The albedo of an apartment's walls, window frames, floors and ceilings."""

    wall: tuple[float, float, float]
    window: tuple[float, float, float]
    floor: tuple[float, float, float]
    ceiling: tuple[float, float, float]

    @classmethod
    def draw(cls, rng) -> "_Finish":
        wall, window = _neutral(rng, 0.7, 0.95), _neutral(rng, 0.8, 1.0)
        floor = _wood(rng) if rng.random() < 0.6 else _neutral(rng, 0.4, 0.8)
        return cls(wall, window, floor, _neutral(rng, 0.85, 1.0))


def _plan_shell(rng, config: SceneConfig) -> _Shell:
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
    return _Shell(width, depth, rooms, height, rng.uniform(*config.wall_thickness))


def _add_floors_and_ceilings(b: _SceneBuilder, rng, shell: _Shell, finish: _Finish, slab: float = 0.1) -> None:
    """A floor slab under and a ceiling slab over each room, out to its walls' outer faces."""
    for r in shell.rooms:
        lo = np.subtract(r.lo, shell.wall_thickness / 2)
        hi = np.add(r.hi, shell.wall_thickness / 2)
        b.add([box((lo[0], -slab, lo[1]), (hi[0], 0.0, hi[1]))], CLASS_ID["floor"],
              finish.floor if rng.random() < 0.6 else _wood(rng))
        b.add([box((lo[0], shell.height, lo[1]), (hi[0], shell.height + slab, hi[1]))], CLASS_ID["ceiling"],
              finish.ceiling)


def _place_doors(rng, config: SceneConfig, shell: _Shell) -> tuple[dict, list[list]]:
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


def _add_walls(b: _SceneBuilder, rng, config: SceneConfig, shell: _Shell, openings: dict, finish: _Finish) -> None:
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
