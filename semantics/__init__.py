"""Semantic label set, palettes, class weighting and metrics."""
from semantics.labels import CLASS_ID, CLASSES, NUM_CLASSES, STRUCTURAL
from semantics.palette import PALETTE, colorize

__all__ = ["CLASSES", "CLASS_ID", "NUM_CLASSES", "STRUCTURAL", "PALETTE", "colorize"]
