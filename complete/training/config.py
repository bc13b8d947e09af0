"""The settings of one hierarchy level's training run (:class:`TrainConfig`), saved in the run folder."""
from __future__ import annotations

from dataclasses import dataclass, replace

from complete.network.level import LEVELS, LevelConfig, preset


@dataclass
class TrainConfig:
    """Everything that decides a training run's result; saved in the run folder. The values of a
    named recipe come from :func:`complete.training.recipes.level_settings`."""

    data: str
    """Dataset root holding ``train/`` and ``val/`` (``sc-datagen`` folders), or a train folder
    itself with ``val`` given."""
    level: int
    """Hierarchy level to train: 0 = finest (4.7 cm) ... 2 = coarsest (18.8 cm)."""
    out: str
    """The run (hierarchy) folder."""
    preset: str = "cpu"
    """Architecture preset: 'tiny', 'cpu', 'paper' (:func:`complete.network.level.preset`)."""
    steps: int = 2000
    """Optimisation steps."""
    batch: int = 4
    """Crops per step and process."""
    lr: float = 1e-3
    """Adam's learning rate at the first step."""
    lr_final: float = 1e-4
    """The learning rate at the last step (decayed exponentially from ``lr``)."""
    seed: int = 0
    """Seed of the weights' initialisation and of the crops."""
    crop: tuple[int, int, int] | None = None
    """Crop size in voxels (x, y, z; even); default the data's (:data:`complete.data.format.CROP_SIZES`)."""
    full_height: bool = False
    """Crops as tall as the tallest training scene at this level
    (:func:`complete.training.loop.full_height_crop`), the footprint from ``crop`` or the data's."""
    jitter_m: float = 0.1875
    """Height jitter of the crops, metres (0 to this)."""
    object_bias: float = 0.5
    """Share of crops redrawn until they hold a non-structural object."""
    semantic_weight: float = 1.0
    """Weight of the semantic cross entropy beside the TDF loss."""
    pane_weight: float | None = None
    """Class weight of window and tv voxels (:data:`semantics.labels.PANES`) in the semantic loss,
    against 1 for walls; None weighs them as the paper does, with the objects (10)."""
    gain_weight: float = 1.0
    """Weight in the TDF loss of the target's surface voxels that the input did not observe (the
    geometry a completion must add; SG-NN weights it up), against 1 for the others."""
    mix: str | None = None
    """A second training split (an ``sc-datagen`` folder) whose scenes join ``data``'s, for
    ``mix_share`` of the crops (default ``DATA/mix``): the paper's procedural data beside handheld
    scans, so that the weights keep what it taught."""
    mix_share: float = 0.0
    """Share of the crops drawn from ``mix``'s scenes (0: ``mix`` unused)."""
    val: str | None = None
    """Validation split folder (default ``DATA/val``)."""
    val_every: int = 250
    """Validate every this many steps (and at the last)."""
    val_crops: int = 48
    """Validation crops (the split's first)."""
    checkpoint_every: int = 250
    """Write a checkpoint every this many steps (and at the last)."""
    coarse: str | None = None
    """Folder with the coarser levels' weights (default: the run folder)."""
    init: str | None = None
    """Folder with weights of this level (``levelL.safetensors``) to start from: fine-tuning. None:
    a seeded random initialisation."""
    hierarchy: bool = True
    """Condition on the coarser levels (False: this level alone, the '1 level' ablation)."""
    autoregressive: bool = True
    """Predict the 8 voxel groups in turn, each conditioned on those before it."""
    self_feed: float = 0.0
    """Share of each batch (its first samples) whose earlier voxel groups are fed the network's
    own autoregressive predictions (:meth:`LevelNet.own_predictions`, no gradient) instead of
    the ground truth. Teacher forcing alone teaches a level to copy its neighbours' exact values,
    which it never sees at inference: its later groups then predict worse than its first."""
    group_weights: str = "per-group"
    """'per-group' (a trunk per voxel group) or 'shared' (one trunk, given the group index)."""
    tdf_head: str = ""
    """'deterministic' or 'probabilistic'; empty: the preset's."""
    device: str = "cpu"
    """torch device: cpu, cuda or cuda:N."""
    numerics: str = "auto"
    """Numerics (:mod:`complete.network.numerics`); auto: chosen from the CPU's flags."""
    max_scenes: int | None = None
    """Use at most this many training scenes (tests)."""
    levels: int = LEVELS
    """Levels of the hierarchy."""
    recipe: str = ""
    """The named recipe these settings came from (:data:`complete.training.recipes.RECIPES`), or empty."""

    def level_config(self) -> LevelConfig:
        """The architecture this run trains."""
        overrides = {"autoregressive": self.autoregressive, "group_weights": self.group_weights}
        if self.tdf_head:
            overrides["tdf_head"] = self.tdf_head
        config = preset(self.preset, self.level, self.levels, **overrides)
        if not self.hierarchy:
            config = replace(config, coarse=False)
        return config


#: Settings that do not change what a run learns: a run may be resumed with other values of them.
RUN_ONLY = ("val_every", "checkpoint_every", "device", "numerics", "steps", "recipe")
