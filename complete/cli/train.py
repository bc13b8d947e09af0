"""``sc-train``: train the ScanComplete network by a named recipe, or one level of it.

    sc-train --data DATA --out-dir RUN [--recipe cpu] [--level L] [--resume] [settings ...]

Without ``--level`` every level of the recipe trains, coarsest first, and the recipe's label rule
is fitted at the end: ``sc-train --data data --out-dir runs/cpu --resume`` reproduces the shipped
weights (``make weights``). A setting given on the command line (``--steps``, ``--self-feed``,
...) replaces the recipe's for every level trained. The run folder records the recipe
(``RUN/recipe.json``) and each level's settings (``RUN/levelL/config.json``, ``RUN/levelL.json``).
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from reconstruct.runtime.commands import run_command


def build_parser() -> argparse.ArgumentParser:
    from complete.network.level import PRESETS
    from complete.network.numerics import MODES
    from complete.training.config import TrainConfig
    from complete.training.recipes import RECIPES

    p = argparse.ArgumentParser(
        prog="sc-train",
        description="Train the ScanComplete network on sc-datagen data by a named recipe: its levels coarsest first "
                    "(finer levels read the coarser ones' predictions), then its label rule.",
        epilog="Recipes: " + "; ".join(f"{r.name}: {r.description}" for r in RECIPES.values()))
    p.add_argument("--data", required=True, type=Path, metavar="DATA", help="folder of splits: train/ and val/")
    p.add_argument("--out-dir", required=True, type=Path, metavar="RUN",
                   help="run folder: RUN/levelL/ (checkpoint, log.csv) and the weights RUN/levelL.safetensors + .json")
    p.add_argument("--recipe", default="cpu", choices=sorted(RECIPES), help="default %(default)s: the shipped weights'")
    p.add_argument("--level", type=int, metavar="L",
                   help="train this level alone (0 = finest, 4.7 cm ... 2 = coarsest, 18.8 cm); default: every level "
                        "of the recipe")
    p.add_argument("--resume", action="store_true",
                   help="continue a level from RUN/levelL/checkpoint.pt; levels with weights in RUN are kept")
    p.add_argument("--no-calibrate", action="store_true", help="do not train the recipe's label head nor fit its label rule after level 0")
    p.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N")
    p.add_argument("--numerics", default="auto", choices=MODES)
    p.add_argument("--val-dir", type=Path, metavar="DIR", help="validation split (default DATA/val)")
    p.add_argument("--val-every", type=int, default=TrainConfig.val_every, metavar="N")
    p.add_argument("--val-crops", type=int, default=TrainConfig.val_crops, metavar="N")
    p.add_argument("--checkpoint-every", type=int, default=TrainConfig.checkpoint_every, metavar="N")
    p.add_argument("--coarse", type=Path, metavar="DIR", help="coarser levels' weights (default: the recipe's)")
    p.add_argument("--init", type=Path, metavar="DIR",
                   help="start each level from its weights in DIR (default: the recipe's; for cpu, the shipped "
                        "procedural weights)")
    p.add_argument("--mix", type=Path, metavar="DIR",
                   help="a second training split mixed in for the recipe's share of the crops (default DATA/mix; cpu: "
                        "the paper's procedural data, 40%%, from make data)")
    p.add_argument("--max-scenes", type=int, metavar="N", help="use at most N training scenes")
    s = p.add_argument_group("settings", "each replaces the recipe's value for every level trained")
    s.add_argument("--preset", choices=PRESETS, help="architecture")
    s.add_argument("--steps", type=int, metavar="N")
    s.add_argument("--batch", type=int, metavar="B", help="crops per step (and process)")
    s.add_argument("--seed", type=int)
    s.add_argument("--crop", type=int, nargs=3, metavar=("X", "Y", "Z"), help="crop size in voxels (even)")
    s.add_argument("--full-height", action=argparse.BooleanOptionalAction, default=None,
                   help="crops as tall as the tallest training scene at the level")
    s.add_argument("--self-feed", type=float, metavar="P",
                   help="share of each batch fed its own autoregressive predictions as the earlier groups")
    s.add_argument("--non-autoregressive", action="store_true", default=None,
                   help="predict all voxel groups in one pass")
    s.add_argument("--no-hierarchy", action="store_true", default=None,
                   help="train the level alone, unconditioned (1-level ablation)")
    s.add_argument("--shared-weights", action="store_true", default=None,
                   help="one trunk for all voxel groups, given the group index")
    s.add_argument("--tdf-head", choices=("deterministic", "probabilistic"))
    s.add_argument("--mix-share", type=float, metavar="P", help="share of the crops drawn from --mix (0: none)")
    s.add_argument("--gain-weight", type=float, metavar="W",
                   help="weight of the target's surface that the input lacks, in the TDF loss (1: as the rest)")
    p.add_argument("-v", "--verbose", action="count", default=0)
    return p


def overrides_from_args(args) -> dict:
    """The TrainConfig fields given on the command line (run settings, and the recipe settings
    that were given)."""
    out = {"val_every": args.val_every, "val_crops": args.val_crops, "checkpoint_every": args.checkpoint_every,
           "device": args.device, "numerics": args.numerics, "max_scenes": args.max_scenes}
    if args.val_dir is not None:
        out["val"] = str(args.val_dir)
    if args.coarse is not None:
        out["coarse"] = str(args.coarse)
    if args.init is not None:
        out["init"] = str(args.init)
    if args.mix is not None:
        out["mix"] = str(args.mix)
    for name in ("preset", "steps", "batch", "seed", "full_height", "self_feed", "tdf_head", "mix_share", "gain_weight"):
        if getattr(args, name) is not None:
            out[name] = getattr(args, name)
    if args.crop is not None:
        out["crop"] = tuple(args.crop)
    if args.non_autoregressive:
        out["autoregressive"] = False
    if args.no_hierarchy:
        out["hierarchy"] = False
    if args.shared_weights:
        out["group_weights"] = "shared"
    return out


def run(args) -> int:
    from complete.training.loop import recipe_configs, train_recipe
    from complete.training.recipes import get_recipe

    recipe = get_recipe(args.recipe)
    configs = recipe_configs(recipe, args.data, args.out_dir, None if args.level is None else [args.level],
                             **overrides_from_args(args))
    t = time.perf_counter()
    finals = train_recipe(configs, recipe, resume=args.resume, calibrate=not args.no_calibrate)
    if int(os.environ.get("RANK", "0")) == 0:
        for level, final in finals.items():
            v = final["validation"]
            val = (f"; val L1 {v['val_l1']:.3f} (input {v['input_l1']:.3f}), semantic accuracy {v['val_sem_acc']:.1%}"
                   if v else "")
            print(f"sc-train: level {level} ({recipe.name}), {final['steps']} steps{val} "
                  f"-> {args.out_dir / f'level{level}.safetensors'}", file=sys.stderr)
        print(f"sc-train: recipe {recipe.name}, levels {[c.level for c in configs]} in "
              f"{time.perf_counter() - t:.0f} s -> {args.out_dir}", file=sys.stderr)
    return 0


def main(argv=None) -> int:
    return run_command("sc-train", build_parser(), run, argv,
                       interrupted="interrupted; rerun with --resume to continue from the last checkpoint",
                       settings={"out": "--out-dir", "val": "--val-dir"})


if __name__ == "__main__":
    sys.exit(main())
