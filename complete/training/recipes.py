"""Named training recipes: every setting that a set of weights was trained with, level by level.

``sc-train --recipe cpu --data DATA --out-dir RUN`` trains the recipe's levels coarsest first and
fits its label rule, and so reproduces the weights that ship with the package (from the same data:
``make data``). A recipe is recorded in the run it produced (``RUN/recipe.json``, and ``recipe`` in
each level's settings).

``procedural`` trains from scratch on the paper's data (its views and targets); ``cpu`` fine-tunes
those weights on handheld scans with the targets of a complete scan, mixed with the paper's data.

The ablations of the paper's Table 1 are recipes too: each trains one level like the
``procedural`` recipe with one thing changed, conditioned on its shipped coarser levels.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

from reconstruct.runtime.errors import InputError


@dataclass(frozen=True)
class LevelRecipe:
    """How one hierarchy level is trained (the fields of :class:`~complete.training.config.TrainConfig`
    that a recipe sets)."""

    steps: int
    """Optimisation steps."""
    self_feed: float = 0.0
    """Share of each batch fed its own autoregressive predictions as the earlier voxel groups."""
    full_height: bool = False
    """Crops as tall as the tallest training scene, not the data's 3 m crops."""
    autoregressive: bool = True
    """Predict the voxel groups in turn (False: all in one pass)."""
    tdf_head: str = ""
    """'deterministic' or 'probabilistic'; empty: the architecture preset's."""
    group_weights: str = "per-group"
    """'per-group' or 'shared' trunk weights across the voxel groups."""
    hierarchy: bool = True
    """Condition on the coarser levels' predictions."""
    gain_weight: float = 1.0
    """Weight of the target's surface that the input lacks, in the TDF loss."""


@dataclass(frozen=True)
class Recipe:
    """A named recipe: the architecture, the shared optimisation settings and each level's."""

    name: str
    description: str
    levels: dict[int, LevelRecipe]
    """The levels trained, by level; trained coarsest first."""
    preset: str = "cpu"
    """Architecture preset (:func:`complete.network.level.preset`)."""
    batch: int = 4
    """Crops per step and process."""
    lr: float = 1e-3
    """Adam's learning rate at the first step."""
    lr_final: float = 1e-4
    """The learning rate at the last step."""
    seed: int = 0
    """Seed of the initialisation and the crops."""
    calibration_scenes: int | None = 15
    """After level 0: fit the label rule (``sc-calibrate``) on this many scenes of the validation
    split (and of each of ``calibration_also``); None: no label rule."""
    label_head_data: tuple[str, ...] = ()
    """After level 0, before the label rule: train the label head (:mod:`complete.training.labels`)
    on these training splits, folders of ``DATA``; empty: no head."""
    calibration_also: tuple[str, ...] = ()
    """More validation splits the label rule is fitted on, folders of ``DATA`` (their voxels pooled
    with the validation split's)."""
    data: str = ""
    """The data the recipe was made for: the ``sc-datagen`` commands (``make data``)."""
    coarse_from: str = "run"
    """Where the coarser levels' weights come from: 'run' (the levels trained before, in the run
    folder) or the name of a shipped weights set (:func:`complete.network.shipped.weights_folder`:
    the ablations)."""
    init_from: str = ""
    """The shipped weights set each level starts from (fine-tuning; ``sc-train --init DIR`` starts
    from a run instead); empty: a seeded random initialisation."""
    mix_share: float = 0.0
    """Share of the crops drawn from a second split (``DATA/mix``, or ``sc-train --mix DIR``); 0: none."""
    mix_data: str = ""
    """The data of that split: the ``sc-datagen`` commands (``make data-procedural``)."""
    pane_weight: float | None = None
    """Class weight of window and tv voxels in the semantic loss (walls: 1); None: the paper's, as objects (10)."""
    whole_model: bool = False
    """Copy the coarser levels (``coarse_from``) into the run folder beside the levels trained,
    so that it is a whole model (``sc-reconstruct --weights RUN``)."""

    def order(self) -> list[int]:
        """The levels in training order: coarsest first."""
        return sorted(self.levels, reverse=True)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["levels"] = {str(k): v for k, v in d["levels"].items()}
        return d


_PROCEDURAL_DATA = ("sc-datagen --out-dir DATA/train --scenes 300 --seed 0 --split train; "
                    "sc-datagen --out-dir DATA/val --scenes 30 --seed 1 --split val")

#: From scratch on the paper's views and targets, sized for a 2-core CPU: the weights ``cpu`` is
#: fine-tuned from and the paper's tables measure (wall time: ``docs/model-card.md``).
PROCEDURAL = Recipe(
    name="procedural",
    description="the paper's data: cpu architecture, 3 levels from scratch, self-feeding half of each batch, "
                "full-height crops at 4.7 cm, label rule fitted on 15 val scenes",
    levels={2: LevelRecipe(steps=2500, self_feed=0.5),
            1: LevelRecipe(steps=1500, self_feed=0.5),
            0: LevelRecipe(steps=1200, self_feed=0.5, full_height=True)},
    data=_PROCEDURAL_DATA,
)

_SCAN = "--scan handheld --targets complete-scan --grid-extent scan"
_CPU_DATA = (f"sc-datagen --out-dir DATA/train --scenes 100 --seed 0 --split train {_SCAN}; "
             f"sc-datagen --out-dir DATA/val --scenes 30 --seed 1 --split val {_SCAN}; "
             "sc-datagen --out-dir DATA/mix-val --scenes 15 --seed 1 --split val")

#: The shipped weights' recipe: ``procedural`` fine-tuned on handheld scans, against what a
#: complete scan would show, with the paper's data for 40% of the crops so that what it taught
#: stays (wall time: ``docs/model-card.md``).
CPU = Recipe(
    name="cpu",
    description="the shipped weights: procedural's fine-tuned on handheld scans with the targets of a complete "
                "scan (60% of the crops) and the paper's data (40%, DATA/mix), windows and screens weighted as walls in the "
                "semantic loss, 3 levels, self-feeding half of "
                "each batch, full-height crops at 4.7 cm, label head trained on DATA/train and DATA/mix, label rule "
                "fitted on 15 val scenes of each kind (DATA/val, DATA/mix-val)",
    levels={2: LevelRecipe(steps=400, self_feed=0.5),
            1: LevelRecipe(steps=400, self_feed=0.5),
            0: LevelRecipe(steps=400, self_feed=0.5, full_height=True)},
    lr=3e-4,
    lr_final=3e-5,
    data=_CPU_DATA,
    init_from="procedural",
    mix_share=0.4,
    mix_data="sc-datagen --out-dir DATA/mix --scenes 60 --seed 0 --split train",
    pane_weight=1.0,
    label_head_data=("train", "mix"),
    calibration_also=("mix-val",),
)


#: A candidate for more completion: ``cpu`` with the surface a scan lacks weighted 3x in the TDF
#: loss and longer training, every level; not what ships (the figures: ``docs/training.md``).
RECALL = Recipe(
    name="recall",
    description="a candidate, not shipped: cpu with the surface the input lacks weighted 3x in the TDF loss and "
                "2000, 1500 and 1500 steps from coarsest to finest",
    levels={2: LevelRecipe(steps=2000, self_feed=0.5, gain_weight=3.0),
            1: LevelRecipe(steps=1500, self_feed=0.5, gain_weight=3.0),
            0: LevelRecipe(steps=1500, self_feed=0.5, full_height=True, gain_weight=3.0)},
    lr=CPU.lr,
    lr_final=CPU.lr_final,
    data=_CPU_DATA,
    init_from="procedural",
    mix_share=CPU.mix_share,
    mix_data=CPU.mix_data,
    pane_weight=CPU.pane_weight,
    label_head_data=CPU.label_head_data,
    calibration_also=CPU.calibration_also,
)


#: Fine-tuning on a user's own scans: the shipped weights' finest level on self-supervised pairs of
#: their RGB-D sequences (``sc-datagen --rgbd``), half of the crops from labelled data (``--mix``)
#: so that the labels and what the procedural scenes taught stay; the coarser levels are the
#: shipped ones.
SCANS = Recipe(
    name="scans",
    description="your own scans: the shipped cpu weights' finest level fine-tuned on pairs of your RGB-D sequences "
                "(sc-datagen --rgbd; the surface a pair's input lacks weighted 3x), half of the crops from labelled "
                "data (--mix, e.g. data/scan/train), label rule refitted on 15 scenes of --val-dir",
    levels={0: LevelRecipe(steps=300, self_feed=0.5, full_height=True, gain_weight=3.0)},
    lr=1e-4,
    lr_final=1e-5,
    data="sc-datagen --rgbd SEQ [SEQ ...] --out-dir DATA --pairs 8",
    coarse_from="cpu",
    init_from="cpu",
    mix_share=0.5,
    mix_data="make data (data/scan/train), or any labelled sc-datagen split",
    pane_weight=1.0,
    whole_model=True,
)


def _ablation(name: str, level: int, description: str, **changes) -> Recipe:
    base = PROCEDURAL.levels[level]
    fields = asdict(base) | changes
    return Recipe(name=f"ablation-{name}", description=description, levels={level: LevelRecipe(**fields)},
                  calibration_scenes=None, data=_PROCEDURAL_DATA, coarse_from="procedural")


#: Every named recipe.
RECIPES: dict[str, Recipe] = {r.name: r for r in (
    CPU,
    RECALL,
    PROCEDURAL,
    SCANS,
    _ablation("non-autoregressive", 1, "level 1 of procedural, all voxel groups in one pass", autoregressive=False,
              self_feed=0.0),
    _ablation("probabilistic", 1, "level 1 of procedural, the TDF as 32 bins", tdf_head="probabilistic"),
    _ablation("shared", 1, "level 1 of procedural, one trunk for all voxel groups", group_weights="shared"),
    _ablation("one-level", 0, "level 0 of procedural alone, not conditioned on coarser levels", hierarchy=False),
)}


def get_recipe(name: str) -> Recipe:
    """The recipe called ``name``."""
    if name not in RECIPES:
        raise InputError(f"unknown recipe {name!r}; expected one of {', '.join(RECIPES)}")
    return RECIPES[name]


def level_settings(recipe: Recipe, level: int) -> dict:
    """The :class:`~complete.training.config.TrainConfig` fields that ``recipe`` sets for ``level``."""
    if level not in recipe.levels:
        raise InputError(f"recipe {recipe.name!r} trains levels {recipe.order()}, not level {level}")
    return dict(asdict(recipe.levels[level]), preset=recipe.preset, batch=recipe.batch, lr=recipe.lr,
                lr_final=recipe.lr_final, seed=recipe.seed, mix_share=recipe.mix_share,
                pane_weight=recipe.pane_weight, recipe=recipe.name)
