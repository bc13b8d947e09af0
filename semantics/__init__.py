"""Semantic label set, palettes, class weighting and metrics."""
from .labels import CLASS_ID, CLASSES, NUM_CLASSES, STRUCTURAL
from .palette import PALETTE, colorize

__all__ = ["CLASSES", "CLASS_ID", "NUM_CLASSES", "STRUCTURAL", "PALETTE", "colorize"]
