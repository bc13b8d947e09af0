"""Training data without SUNCG: procedural scenes, virtual scans and ScanComplete training pairs.

Scenes (:mod:`.scene`, built from :mod:`.shell`, :mod:`.furniture`, :mod:`.furnishing`,
:mod:`.materials` and :mod:`.geometry`) are pure numpy. Scanning and targets (:mod:`.scan`,
:mod:`.pairs`) go through ``reconstruct/`` (Open3D), the same fusion code that real scans use.
"""
from complete.synth.scene import PRESETS, SceneConfig, SynthScene, generate_scene

__all__ = ["PRESETS", "SceneConfig", "SynthScene", "generate_scene"]
