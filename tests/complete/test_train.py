"""sc-train: weights and checkpoints on disk, exact resume, the hierarchy, DDP, clear errors."""
import json
import os
import shutil
import subprocess
import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest
import torch

from complete.cli.train import build_parser, main, overrides_from_args
from complete.data.format import key
from complete.network.checkpoints import load_checkpoint, load_level, save_level
from complete.network.hierarchy import ScanComplete
from complete.training.config import TrainConfig
from complete.training.loop import full_height_crop, read_log, recipe_configs, train
from complete.training.recipes import get_recipe
from reconstruct.runtime.errors import CheckpointError, InputError
from tests.conftest import PACKAGE_WEIGHTS

TINY = dict(preset="tiny", batch=2, val_every=3, val_crops=2, checkpoint_every=3, crop=(16, 16, 16))


def tiny_config(root: Path, out: Path, level: int = 2, steps: int = 6, **kw) -> TrainConfig:
    return TrainConfig(data=str(root), level=level, out=str(out), steps=steps, **{**TINY, **kw})


@pytest.fixture(scope="module")
def coarse_run(dataset, tmp_path_factory):
    """Level 2 (coarsest) trained for 6 steps, and its final record."""
    out = tmp_path_factory.mktemp("run")
    return out, train(tiny_config(dataset[0], out), progress=False)


def test_a_level_trains_into_weights_and_a_log(coarse_run):
    out, final = coarse_run
    assert (out / "level2.safetensors").exists() and (out / "level2.json").exists()
    rows = read_log(out / "level2" / "log.csv")
    assert [int(r["step"]) for r in rows] == list(range(1, 7))
    assert all(np.isfinite(r["loss"]) for r in rows)
    validated = [r for r in rows if r["val_l1"] is not None]
    assert [int(r["step"]) for r in validated] == [3, 6]
    assert 0 <= validated[-1]["val_sem_acc"] <= 1 and validated[-1]["input_l1"] > 0
    assert final["validation"]["val_l1"] == pytest.approx(validated[-1]["val_l1"], rel=1e-4)
    doc = json.loads((out / "level2.json").read_text())
    assert doc["config"]["level"] == 2 and doc["info"]["steps"] == 6


def test_weights_round_trip_bit_for_bit(coarse_run, tmp_path):
    net, _ = load_level(coarse_run[0], 2)
    save_level(net, tmp_path)
    again, _ = load_level(tmp_path, 2)
    for (k, a), (_, b) in zip(net.state_dict().items(), again.state_dict().items()):
        assert torch.equal(a, b), k
    ckpt = torch.load(coarse_run[0] / "level2" / "checkpoint.pt", weights_only=True)
    assert ckpt["step"] == 6 and ckpt["format"] == "scancomplete-checkpoint"
    for k, v in net.state_dict().items():
        assert torch.equal(ckpt["model"][k], v), k


def test_init_starts_a_level_from_other_weights(dataset, coarse_run, tmp_path):
    """Fine-tuning: with ``init`` the level starts from those weights, not a random draw (one step
    at a vanishing learning rate leaves them as they were)."""
    start, _ = load_level(coarse_run[0], 2)
    out = tmp_path / "tuned"
    train(tiny_config(dataset[0], out, steps=1, lr=1e-30, lr_final=1e-30, init=str(coarse_run[0]), seed=5),
          progress=False)
    tuned, _ = load_level(out, 2)
    for (k, a), (_, b) in zip(start.state_dict().items(), tuned.state_dict().items()):
        assert torch.allclose(a, b, atol=1e-20), k
    fresh = tmp_path / "fresh"
    train(tiny_config(dataset[0], fresh, steps=1, lr=1e-30, lr_final=1e-30, seed=5), progress=False)
    drawn, _ = load_level(fresh, 2)
    assert not all(torch.equal(a, b) for a, b in zip(start.state_dict().values(), drawn.state_dict().values()))
    with pytest.raises(InputError, match="architecture differs"):
        train(tiny_config(dataset[0], tmp_path / "other", steps=1, init=str(coarse_run[0]), group_weights="shared"),
              progress=False)


def test_resume_continues_the_same_loss_curve(dataset, coarse_run, tmp_path):
    """Stopped after 3 steps and resumed, a run logs the losses an uninterrupted run logged."""
    out = tmp_path / "resumed"

    def interrupt(step):
        if step == 4:  # one step past the checkpoint at 3: that step is redone
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(tiny_config(dataset[0], out), progress=False, on_step=interrupt)
    assert load_checkpoint(out / "level2" / "checkpoint.pt")["step"] == 3
    train(tiny_config(dataset[0], out), resume=True, progress=False)
    straight = read_log(coarse_run[0] / "level2" / "log.csv")
    resumed = read_log(out / "level2" / "log.csv")
    assert [r["step"] for r in resumed] == [r["step"] for r in straight]
    for a, b in zip(straight, resumed):
        assert a["loss"] == pytest.approx(b["loss"], rel=1e-5, abs=1e-6), a["step"]
    a, _ = load_level(coarse_run[0], 2)
    b, _ = load_level(out, 2)
    for k, v in a.state_dict().items():
        torch.testing.assert_close(b.state_dict()[k], v, rtol=1e-5, atol=1e-6)


def test_finer_level_trains_on_the_coarser_predictions(dataset, coarse_run, tmp_path):
    out = tmp_path / "hier"
    shutil.copytree(coarse_run[0], out, ignore=shutil.ignore_patterns("level2"))
    final = train(tiny_config(dataset[0], out, level=1, steps=2, self_feed=0.5), progress=False)
    assert final["validation"] and final["train"]["self_feed"] == 0.5
    cache = out / "level1" / "coarse-train.npz"
    assert cache.exists()
    model = ScanComplete.load(out)  # levels 1 and 2: not a model (no level 0) ...
    assert model.first == 1 and model.levels == 2


def test_the_coarse_cache_follows_the_coarse_weights(dataset, coarse_run, tmp_path):
    """Cached coarse predictions are reused only for the weights that made them."""
    from complete.training.loop import _coarse_cache, load_scenes

    out = tmp_path / "cache"
    shutil.copytree(coarse_run[0], out, ignore=shutil.ignore_patterns("level2"))
    cfg = tiny_config(dataset[0], out, level=1)
    scenes, names = load_scenes(dataset[0] / "val", 2)
    chain = ScanComplete.load(out, levels=[2], numerics="fp32")
    first = _coarse_cache(cfg, out, "val", chain, scenes, names)
    assert [np.array_equal(a, b) for (a, _), (b, _) in zip(first, _coarse_cache(cfg, out, "val", chain, scenes, names))] == [True]
    net, _ = load_level(out, 2)
    with torch.no_grad():
        for p in net.parameters():
            p.add_(0.05)
    save_level(net, out)
    chain = ScanComplete.load(out, levels=[2], numerics="fp32")
    again = _coarse_cache(cfg, out, "val", chain, scenes, names)
    assert not np.array_equal(first[0][0], again[0][0])


def test_a_mismatched_checkpoint_fails_in_one_line(dataset, coarse_run, tmp_path, capsys):
    out = tmp_path / "other"
    shutil.copytree(coarse_run[0], out)
    with pytest.raises(CheckpointError, match="another architecture: .*shared"):
        load_checkpoint(out / "level2" / "checkpoint.pt",
                        tiny_config(dataset[0], out, group_weights="shared").level_config())
    args = ["--data", str(dataset[0]), "--level", "2", "--preset", "cpu", "--out-dir", str(out), "--resume", "--steps", "6"]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "checkpoint of another architecture" in err and "scan_width" in err


@pytest.mark.parametrize("damage", ["missing", "truncated", "other architecture", "other version"])
def test_bad_weights_fail_in_one_line(coarse_run, tmp_path, damage):
    out = tmp_path / "w"
    shutil.copytree(coarse_run[0], out, ignore=shutil.ignore_patterns("level2"))
    tensors, meta = out / "level2.safetensors", out / "level2.json"
    if damage == "missing":
        tensors.unlink()
    elif damage == "truncated":
        tensors.write_bytes(tensors.read_bytes()[:100])
    elif damage == "other architecture":
        doc = json.loads(meta.read_text())
        doc["config"]["trunk_width"] *= 2
        meta.write_text(json.dumps(doc))
    else:
        doc = json.loads(meta.read_text())
        doc["arch_version"] = 99
        meta.write_text(json.dumps(doc))
    with pytest.raises(CheckpointError) as err:
        ScanComplete.load(out, levels=[2])
    assert "\n" not in str(err.value) and str(out) in str(err.value)


def test_cli_refuses_to_overwrite_a_run_without_resume(dataset, coarse_run, capsys):
    args = ["--data", str(dataset[0]), "--level", "2", "--preset", "tiny", "--out-dir", str(coarse_run[0]), "--steps", "1"]
    assert main(args) == 2
    assert "--resume" in capsys.readouterr().err


def test_two_process_ddp_training(dataset, tmp_path):
    """torchrun with 2 CPU processes (gloo): one run, rank 0 writes the weights and the log."""
    torchrun = Path(sys.executable).with_name("torchrun")
    if not torchrun.exists():
        pytest.skip(f"{torchrun} is absent")
    out = tmp_path / "ddp"
    cmd = [str(torchrun), "--nproc-per-node", "2", "--master-port", str(29500 + os.getpid() % 1000),
           "-m", "complete.cli.train", "--data", str(dataset[0]), "--recipe", "procedural", "--level", "2", "--preset", "tiny",
           "--out-dir", str(out), "--steps", "2", "--batch", "1", "--crop", "16", "16", "16", "--val-crops", "1"]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env, cwd=Path(__file__).parents[2])
    assert result.returncode == 0, result.stderr[-3000:]
    assert (out / "level2.safetensors").exists()
    assert [int(r["step"]) for r in read_log(out / "level2" / "log.csv")] == [1, 2]
    info = json.loads((out / "level2.json").read_text())["info"]
    assert info["steps"] == 2


def test_resume_takes_settings_a_checkpoint_predates_as_their_defaults():
    from complete.training.loop import _settings_diff

    mine = {"seed": 0, "object_bias": 0.5, "batch": 4}
    assert _settings_diff({"seed": 0, "batch": 4}, mine) == []  # object_bias: the default, 0.5
    assert _settings_diff({"seed": 0, "batch": 4}, dict(mine, object_bias=0.9)) == ["object_bias"]
    assert _settings_diff({"seed": 1, "batch": 4, "object_bias": 0.5}, mine) == ["seed"]


def test_full_height_crops_span_the_tallest_scene():
    scenes = [{key(1, "known"): np.zeros((40, h, 30), bool)} for h in (36, 41, 18)]
    assert full_height_crop((32, 32, 32), scenes, 1) == (32, 42, 32)  # 41 rounded up to even
    assert full_height_crop((32, 64, 32), scenes[:1], 1) == (32, 36, 32)


def test_a_mixed_split_gives_its_share_of_the_crops(dataset, tmp_path, capsys):
    """``mix_share`` of the crops come from the mixed-in split's scenes (here the test split's one
    scene beside the two of train); the run records what it mixed in; without the split, one line."""
    from complete.data.datasets import RandomCrops

    scenes = [{key(2, "known"): np.zeros((8, 8, 8), bool), key(2, "voxel_size"): np.float32(0.188),
               key(2, "target_tdf"): np.zeros((8, 8, 8), np.float16)} for _ in range(3)]
    crops = RandomCrops(scenes, 2, (4, 4, 4), 2000, object_bias=0, coarsest=True, scene_weights=[0.35, 0.35, 0.3])
    drawn = np.bincount([crops.start_of(i)[0] for i in range(len(crops))], minlength=3) / len(crops)
    assert drawn == pytest.approx([0.35, 0.35, 0.3], abs=0.04)
    root = dataset[0]
    final = train(tiny_config(root, tmp_path / "run", steps=2, mix=str(root / "test"), mix_share=0.3), progress=False)
    assert final["data"]["mix"] == {"folder": str(root / "test"), "seed": 5, "scenes": 1, "share": 0.3}
    assert final["data"]["scenes"] == 2
    with pytest.raises(InputError, match="give another with mix, or mix_share 0"):  # a Python caller's names
        train(tiny_config(root, tmp_path / "none", steps=2, mix_share=0.3), progress=False)
    assert main(["--data", str(root), "--out-dir", str(tmp_path / "none2"), "--recipe", "procedural", "--level", "2",
                 "--mix-share", "0.3", *TINY_CLI]) == 2
    assert "give another with --mix, or --mix-share 0" in capsys.readouterr().err  # the command's


def _cli_configs(*argv):
    args = build_parser().parse_args(["--data", "d", "--out-dir", "o", *argv])
    return recipe_configs(get_recipe(args.recipe), args.data, args.out_dir,
                          None if args.level is None else [args.level], **overrides_from_args(args))


@pytest.mark.parametrize("recipe", ["cpu", "procedural"])
def test_each_shipped_recipe_is_what_its_weights_were_trained_with(recipe):
    """Every setting that decides what a level learns, as the shipped levels' JSON records it (the
    folder that ``init`` names by its set's name: a checkout's path differs from the trainer's)."""
    from complete.training.config import RUN_ONLY

    folder = PACKAGE_WEIGHTS.parent / recipe  # (the tests' SHIPPED points elsewhere: tests/conftest.py)
    configs = _cli_configs("--recipe", recipe)  # every level
    assert [c.level for c in configs] == [2, 1, 0]
    for cfg in configs:
        shipped = json.loads((folder / f"level{cfg.level}.json").read_text())["info"]["train"]
        mine = asdict(cfg)
        learned = [k for k in mine if k not in RUN_ONLY + ("data", "out", "init")]
        assert {k: mine[k] for k in learned} == {k: shipped.get(k, mine[k]) for k in learned}, cfg.level
        assert mine["steps"] == shipped["steps"]
        init = shipped.get("init")
        assert (Path(init).name if init else None) == (Path(mine["init"]).name if mine["init"] else None)
    from complete.network.labels import label_rule

    rule, fit = get_recipe(recipe), label_rule(folder)[0]["decode"]["fit"]
    assert rule.calibration_scenes * (1 + len(rule.calibration_also)) == fit["scenes"]
    folders = fit["data"] if isinstance(fit["data"], list) else [fit["data"]]
    assert [Path(f).name for f in folders] == ["val", *rule.calibration_also]


def test_a_setting_on_the_command_line_replaces_the_recipes():
    (level0,) = _cli_configs("--level", "0")
    assert level0.full_height and level0.self_feed == 0.5 and level0.steps == 400 and level0.recipe == "cpu"
    assert Path(level0.init).name == "procedural"  # cpu fine-tunes the procedural weights
    (level0,) = _cli_configs("--level", "0", "--no-full-height", "--steps", "7", "--gain-weight", "5")
    assert not level0.full_height and level0.steps == 7 and level0.self_feed == 0.5 and level0.gain_weight == 5.0
    assert not TrainConfig(data="d", level=0, out="o").full_height


def test_an_ablation_recipe_trains_one_level_on_the_shipped_coarser_levels():
    (cfg,) = _cli_configs("--recipe", "ablation-non-autoregressive")
    assert cfg.level == 1 and not cfg.autoregressive and cfg.steps == 1500 and cfg.init is None
    from complete.network import shipped

    assert Path(cfg.coarse) == shipped.weights_folder("procedural")  # the weights the paper's tables measure


def test_a_recipe_without_the_level_asked_for_is_refused(capsys):
    assert main(["--data", "d", "--out-dir", "o", "--recipe", "ablation-shared", "--level", "0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "trains levels [1], not level 0" in err


def test_a_run_records_the_crop_it_trained_on(coarse_run):
    out, final = coarse_run
    assert final["crop"] == [16, 16, 16]
    assert json.loads((out / "level2" / "config.json").read_text())["crop"] == [16, 16, 16]


TINY_CLI = ["--preset", "tiny", "--steps", "2", "--batch", "1", "--crop", "16", "16", "16", "--val-crops", "1",
            "--val-every", "2", "--checkpoint-every", "2"]


def test_a_recipe_trains_every_level_coarsest_first_then_its_label_rule(dataset, tmp_path, capsys):
    """A recipe's run: the procedural recipe's three levels (tiny here; cpu's fine-tune the shipped
    cpu-sized weights), each conditioned on the ones before it, the label rule fitted on the
    validation split, the recipe recorded; rerun with --resume, the finished levels are kept."""
    root, _ = dataset
    out = tmp_path / "run"
    assert main(["--data", str(root), "--out-dir", str(out), "--recipe", "procedural", *TINY_CLI]) == 0
    assert [line.split(" (")[0] for line in capsys.readouterr().err.splitlines() if " steps" in line] == [
        "sc-train: level 2", "sc-train: level 1", "sc-train: level 0"]
    model = ScanComplete.load(out)
    assert model.first == 0 and model.levels == 3
    level0 = json.loads((out / "level0.json").read_text())
    assert level0["decode"]["fit"]["split"] == "val" and len(level0["decode"]["label_bias"]) == 12
    record = json.loads((out / "recipe.json").read_text())
    assert record["recipe"]["name"] == "procedural" and list(record["levels"]) == ["2", "1", "0"]
    for level in range(3):
        train_doc = json.loads((out / f"level{level}.json").read_text())["info"]["train"]
        assert train_doc["recipe"] == "procedural" and train_doc["steps"] == 2 and train_doc["preset"] == "tiny"
        assert train_doc["self_feed"] == 0.5 and train_doc["full_height"] == (level == 0)  # the recipe's
    stamps = {p.name: p.stat().st_mtime_ns for p in out.glob("level*.safetensors")}
    assert main(["--data", str(root), "--out-dir", str(out), "--recipe", "procedural", "--resume", *TINY_CLI]) == 0
    assert {p.name: p.stat().st_mtime_ns for p in out.glob("level*.safetensors")} == stamps
    assert "steps" not in capsys.readouterr().err.replace("levels [2, 1, 0]", "")


def test_the_scans_recipe_fine_tunes_the_shipped_finest_level_on_pairs():
    """``--recipe scans``: level 0 alone, from the shipped cpu weights and conditioned on their
    coarser levels, with the unseen surface weighted up and half of the crops from labelled data."""
    from complete.network import shipped

    (cfg,) = _cli_configs("--recipe", "scans", "--mix", "data/scan/train")
    assert cfg.level == 0 and cfg.gain_weight == 3.0 and cfg.mix_share == 0.5 and cfg.mix == "data/scan/train"
    assert Path(cfg.init) == Path(cfg.coarse) == shipped.weights_folder("cpu")
