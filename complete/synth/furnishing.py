"""Furniture placement inside one room, by simple rules per room kind.

Beds, sofas, cabinets, shelves, desks and TVs stand against walls; tables stand free with chairs
around them; small objects stand on tables, shelves, nightstands and the floor. Nothing
interpenetrates: footprints are kept apart, except chairs tucked under a table's top.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from complete.synth.furniture import Item, bed, cabinet, chair, desk, shelf, small_object, sofa, squashed, table, tv
from complete.synth.shell import Room

if TYPE_CHECKING:  # annotations only: complete.synth.scene imports this module
    from complete.synth.scene import _SceneBuilder


class RoomLayout:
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
        stand = squashed(cabinet(rng, "cabinet"), h_stand)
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
