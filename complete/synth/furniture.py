"""Furniture and small objects, built from parametrised boxes and prisms (:mod:`.geometry`).

Each piece is drawn in its local frame: back against z = 0, facing +z, centred on x = 0, floor at
y = 0 (metres). Placing it in a room (:mod:`.furnishing`) rotates it about +y and moves it.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from complete.synth.geometry import Part, box, prism
from complete.synth.materials import fabric, hsv, neutral, wood
from semantics.labels import CLASS_ID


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
    return Item(CLASS_ID["bed"], fabric(rng), parts)


def chair(rng) -> Item:
    s, seat = rng.uniform(0.42, 0.5), rng.uniform(0.43, 0.48)
    t, leg = rng.uniform(0.04, 0.06), 0.035
    back = rng.uniform(0.8, 1.0)
    parts = [box((-s / 2, seat - t, 0), (s / 2, seat, s)),
             box((-s / 2, seat, 0), (s / 2, back, 0.04))]
    for x in (-s / 2, s / 2 - leg):
        for z in (0.0, s - leg):
            parts.append(box((x, 0, z), (x + leg, seat - t, z + leg)))
    return Item(CLASS_ID["chair"], wood(rng) if rng.random() < 0.6 else fabric(rng), parts)


def sofa(rng) -> Item:
    w, d = rng.uniform(1.4, 2.4), rng.uniform(0.8, 0.95)
    seat, back_t = rng.uniform(0.4, 0.45), rng.uniform(0.15, 0.25)
    arm_w, arm_h = rng.uniform(0.12, 0.18), rng.uniform(0.55, 0.65)
    parts = [box((-w / 2 + arm_w, 0, back_t), (w / 2 - arm_w, seat, d)),
             box((-w / 2, 0, 0), (w / 2, rng.uniform(0.8, 0.95), back_t)),
             box((-w / 2, 0, back_t), (-w / 2 + arm_w, arm_h, d)),
             box((w / 2 - arm_w, 0, back_t), (w / 2, arm_h, d))]
    return Item(CLASS_ID["sofa"], fabric(rng), parts)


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
    return Item(CLASS_ID["table"], wood(rng), parts, [(h, -w / 2, w / 2, 0, d)])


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
    return Item(CLASS_ID["furniture"], wood(rng) if rng.random() < 0.6 else neutral(rng), parts, surfaces)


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
    return Item(CLASS_ID["furniture"], wood(rng) if rng.random() < 0.7 else neutral(rng), parts, surfaces)


def desk(rng) -> Item:
    w, d, h = rng.uniform(1.0, 1.6), rng.uniform(0.5, 0.7), rng.uniform(0.72, 0.76)
    t = 0.03
    parts = [box((-w / 2, h - t, 0), (w / 2, h, d)), box((-w / 2, 0, 0), (-w / 2 + t, h - t, d)),
             box((w / 2 - t, 0, 0), (w / 2, h - t, d)), box((-w / 2 + t, h - 0.3, 0), (w / 2 - t, h - t, 0.02))]
    return Item(CLASS_ID["furniture"], wood(rng) if rng.random() < 0.6 else neutral(rng), parts,
                [(h, -w / 2, w / 2, 0, d)])


def tv(rng, bottom: float, foot_from: float | None = None) -> Item:
    """A screen whose lower edge is at ``bottom`` metres: on a foot from ``foot_from`` (a stand's
    top), or on the wall."""
    w = rng.uniform(0.8, 1.4)
    h, d = w * rng.uniform(0.56, 0.6), rng.uniform(0.04, 0.08)
    parts = [box((-w / 2, bottom, 0.02), (w / 2, bottom + h, 0.02 + d))]
    if foot_from is not None and bottom > foot_from + 1e-3:
        parts.append(box((-0.1, foot_from, 0.03), (0.1, bottom, 0.03 + d)))
    return Item(CLASS_ID["tv"], neutral(rng, 0.03, 0.15), parts)


def small_object(rng, max_w: float, max_d: float, floor: bool = False) -> Item:
    """A small item (books, a vase, a lamp, a box; on the floor: a plant, a bin, a floor lamp),
    centred on the local origin, standing on y = 0."""
    label, color = CLASS_ID["objects"], hsv(rng, (0, 1), (0.4, 0.9), (0.4, 0.95))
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


def squashed(item: Item, height: float) -> Item:
    """A cabinet squashed to ``height`` (a TV stand)."""
    top = max(p.vertices[:, 1].max() for p in item.parts)
    parts = [Part(p.vertices * [1, height / top, 1], p.triangles) for p in item.parts]
    return Item(item.label, item.color, parts)  # no surfaces: the TV stands on it
