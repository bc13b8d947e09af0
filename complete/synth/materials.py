"""Albedo for procedural scenes: colours drawn for wood, fabric and neutral surfaces, and the
finish of an apartment's walls, window frames, floors and ceilings.

Every draw takes the scene's generator, so a scene's colours are a function of its seed.
"""
from __future__ import annotations

import colorsys
from dataclasses import dataclass


def hsv(rng, h, s, v) -> tuple[float, float, float]:
    """An RGB albedo with hue, saturation and value drawn from the given ranges."""
    return colorsys.hsv_to_rgb(rng.uniform(*h) % 1.0, rng.uniform(*s), rng.uniform(*v))


def wood(rng):
    """Brown to amber, medium saturation."""
    return hsv(rng, (0.05, 0.11), (0.35, 0.7), (0.3, 0.75))


def fabric(rng):
    """Any hue, muted to medium saturation."""
    return hsv(rng, (0.0, 1.0), (0.2, 0.7), (0.3, 0.85))


def neutral(rng, lo=0.6, hi=0.95):
    """Near grey, with value in [``lo``, ``hi``]."""
    return hsv(rng, (0.0, 1.0), (0.0, 0.12), (lo, hi))


@dataclass(frozen=True)
class Finish:
    """The albedo of an apartment's walls, window frames, floors and ceilings."""

    wall: tuple[float, float, float]
    window: tuple[float, float, float]
    floor: tuple[float, float, float]
    ceiling: tuple[float, float, float]

    @classmethod
    def draw(cls, rng) -> "Finish":
        wall, window = neutral(rng, 0.7, 0.95), neutral(rng, 0.8, 1.0)
        floor = wood(rng) if rng.random() < 0.6 else neutral(rng, 0.4, 0.8)
        return cls(wall, window, floor, neutral(rng, 0.85, 1.0))
