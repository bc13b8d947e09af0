"""``sc-calibrate``: fit the label decision rule of a set of weights on a validation split.

    sc-calibrate --weights RUN --split-dir VALDIR [VALDIR ...] [--max-scenes N]
        [--head-data TRAINDIR [TRAINDIR ...] [--head-scenes N]]

writes the per-class bias, and the validation figures before and after, beside the logits it
applies to (``decode``: ``RUN/labels.json`` with a label head, else ``RUN/level0.json``; the
safetensors are unchanged): :mod:`complete.training.calibrate`. With
``--head-data``, it first trains the label head on those training splits
(``RUN/labels.safetensors``: :mod:`complete.training.labels`), then fits the bias on its logits.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from reconstruct.runtime.commands import run_command


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sc-calibrate",
                                description="Fit the label decision rule (a per-class bias on the logits) of a "
                                            "set of weights on a validation split, and write it beside them (labels.json "
                                            "with a label head, else level0.json).")
    p.add_argument("--weights", required=True, type=Path, metavar="RUN", help="a folder of level0-2 weights")
    p.add_argument("--split-dir", required=True, type=Path, nargs="+", metavar="VALDIR",
                   help="validation splits (sc-datagen), their voxels pooled; a test split is refused")
    p.add_argument("--max-scenes", type=int, metavar="N", help="use each split's first N scenes")
    p.add_argument("--head-data", type=Path, nargs="+", metavar="TRAINDIR",
                   help="first train the label head on these training splits (sc-datagen), the levels frozen")
    p.add_argument("--head-scenes", type=int, metavar="N", help="the label head: use each training split's first N scenes")
    p.add_argument("-v", "--verbose", action="count", default=0)
    return p


def run(args) -> int:
    from complete.training.calibrate import calibrate

    if args.head_data:
        from complete.training.labels import fit_label_head

        info = fit_label_head(args.weights, args.head_data, args.head_scenes)
        print(f"sc-calibrate: label head trained on {info['voxels']} visible voxels of {info['scenes']} training "
              f"scenes in {info['wall_time_s']:.0f} s; written to {Path(args.weights) / 'labels.safetensors'}",
              file=sys.stderr)
    from complete.network.labels import label_rule

    record = calibrate(args.weights, args.split_dir, args.max_scenes)
    fit = record["fit"]
    _, written = label_rule(args.weights)
    print(f"sc-calibrate: class-average accuracy on {fit['voxels']} visible voxels of {fit['scenes']} val "
          f"scenes {100 * fit['class_avg_accuracy_before']:.1f}% -> {100 * fit['class_avg_accuracy_after']:.1f}%, "
          f"accuracy {100 * fit['accuracy_before']:.1f}% -> {100 * fit['accuracy_after']:.1f}%; "
          f"bias written to {written}", file=sys.stderr)
    return 0


def main(argv=None) -> int:
    return run_command("sc-calibrate", build_parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())
