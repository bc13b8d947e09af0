"""Procedural indoor scenes: apartments of rooms, furnished with parametrised primitives.

ScanComplete trains on SUNCG (Dai et al. 2018, Sec. 4), which is no longer distributed. These
scenes stand in for it. Every scene is a pure function of its seed (:func:`generate_scene`): the
same seed gives identical arrays on any machine, so generation can be spread over processes or a
cluster without coordination.

Frame: metres, y up, the floor's top at y = 0, the apartment's footprint in x and z from 0.
Every triangle carries one of the 11 classes of :mod:`semantics.labels`.

A scene is built in steps, one module each: the apartment's shell (rooms, walls, doors, windows,
floors and ceilings; :mod:`.shell`), its albedo (:mod:`.materials`), and the furniture
(:mod:`.furniture`) that the rules of each room's kind place (:mod:`.furnishing`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from complete.synth.furnishing import RoomLayout
from complete.synth.geometry import Part, merge
from complete.synth.materials import Finish
from complete.synth.shell import Room, add_floors_and_ceilings, add_walls, place_doors, plan_shell
from reconstruct.runtime.errors import InputError
from semantics.labels import NUM_CLASSES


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


class _SceneBuilder:
    """The parts of a scene as they are added, one label, albedo and instance per object (a call
    of :meth:`add`); :meth:`build` joins them into a :class:`SynthScene`."""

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


def generate_scene(seed: int, config: SceneConfig | None = None) -> SynthScene:
    """The scene of ``seed``: an apartment with walls, floor, ceiling, openings and furniture."""
    config = config or SceneConfig()
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5C5E]))
    shell = plan_shell(rng, config)
    finish = Finish.draw(rng)
    b = _SceneBuilder()
    add_floors_and_ceilings(b, rng, shell, finish)
    openings, keep_out = place_doors(rng, config, shell)
    add_walls(b, rng, config, shell, openings, finish)
    for room, clear in zip(shell.rooms, keep_out):
        RoomLayout(b, rng, room, shell.wall_thickness, clear).furnish(room.kind, config.furniture_scale)
    return b.build(int(seed), shell.rooms, shell.height)
