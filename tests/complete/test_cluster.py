"""Scale-out on the task engine, with a Dask cluster of 2 workers started inside each test:
sc-datagen's shards and pairs byte for byte as without it, resumed alike; sc-reconstruct
--rgbd-list over three scans, one of them broken."""
import json
import shutil

import pytest

from complete.cli.datagen import main as datagen_main
from complete.cli.reconstruct import main as reconstruct_main
from complete.synth.datagen import generate
from reconstruct.runtime.engine import EngineConfig
from tests.complete.conftest import small_config
from tests.reconstruct.layouts import write_scan

pytest.importorskip("distributed", reason="the cluster extra (pip install '.[cluster]') is not installed")

CLUSTER = EngineConfig(address="local", workers=2)


def same_files(a, b, pattern="*"):
    names = sorted(p.name for p in a.glob(pattern))
    assert names and names == sorted(p.name for p in b.glob(pattern))
    for name in names:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


def test_scenes_on_a_cluster_are_the_shards_made_here_byte_for_byte_and_resume(dataset, tmp_path):
    here = dataset[0] / "train"  # 2 scenes, base seed 3, made in this process
    out = tmp_path / "train"
    out.mkdir()
    shutil.copy(here / "scene-000000.npz", out)  # one scene made already: not made again
    before = (out / "scene-000000.npz").stat().st_mtime_ns
    manifest = generate(out, 2, base_seed=3, split="train", config=small_config(), engine=CLUSTER)
    assert manifest["counts"]["scenes"] == 2 and (out / "scene-000000.npz").stat().st_mtime_ns == before
    same_files(here, out)  # the shards and the manifest


@pytest.fixture(scope="module")
def scans(tmp_path_factory, scan_frames):
    """Two demo-room scans of 12 frames each (office, lab) and a broken one (depth cut short)."""
    root = tmp_path_factory.mktemp("scans")
    for name, frames in (("office", scan_frames[::4]), ("lab", scan_frames[2::4]), ("broken", scan_frames[1::4])):
        write_scan(root / f".{name}", frames).rename(root / name)
    (root / "broken" / "depth" / "00003.png").write_bytes(b"\x89PNG cut short")
    return root


def test_pairs_on_a_cluster_are_the_pairs_made_here(scans, tmp_path):
    sequences = [str(scans / "office"), str(scans / "lab")]
    base = ["--rgbd", *sequences, "--pairs", "2"]
    assert datagen_main(base + ["--out-dir", str(tmp_path / "here")]) == 0
    assert datagen_main(base + ["--out-dir", str(tmp_path / "cluster"), "--engine", "local", "--workers", "2"]) == 0
    same_files(tmp_path / "here", tmp_path / "cluster")
    assert json.loads((tmp_path / "cluster" / "manifest.json").read_text())["counts"]["scenes"] == 4


def test_a_batch_goes_past_a_broken_scan_and_says_why(scans, random_weights, tmp_path, capsys):
    (tmp_path / "list.txt").write_text(f"# three scans\n{scans / 'office'}\n{scans / 'broken'}\n\n{scans / 'lab'}\n")
    out = tmp_path / "out"
    out.mkdir()
    # weights named: the workers are other processes, which the tests' stand-in for the shipped weights does not reach
    weights = ["--weights", str(random_weights)]
    batch = ["--rgbd-list", str(tmp_path / "list.txt"), "--out-dir", str(out), *weights, "--engine", "local",
             "--workers", "2"]
    assert reconstruct_main(batch) == 2
    err = capsys.readouterr().err
    assert "1 of 3 scans failed" in err and "00003.png" in err
    lines = (out / "summary.tsv").read_text().splitlines()
    assert lines[0].split("\t") == ["status", "scan", "mesh", "seconds", "reason"]
    rows = {row.split("\t")[1]: row.split("\t") for row in lines[1:]}
    assert [r[0] for r in rows.values()] == ["done", "failed", "done"]  # in the list's order
    assert "00003.png" in rows[str(scans / "broken")][4]
    assert sorted(p.name for p in out.iterdir()) == ["lab.ply", "lab.ply.json", "office.ply", "office.ply.json",
                                                     "summary.tsv"]
    # each scan's outputs are those of its single run
    single = tmp_path / "single.ply"
    assert reconstruct_main(["--rgbd", str(scans / "office"), "--out", str(single), *weights]) == 0
    mine, theirs = (json.loads(p.read_text()) for p in (out / "office.ply.json", tmp_path / "single.ply.json"))
    assert mine["config"] == theirs["config"]
    assert mine["stats"]["vertices"] == pytest.approx(theirs["stats"]["vertices"], rel=0.01)
    # run again: the two done are skipped, the broken one is tried again
    capsys.readouterr()
    assert reconstruct_main(batch[:6]) == 2
    rows = [row.split("\t") for row in (out / "summary.tsv").read_text().splitlines()[1:]]
    assert [r[0] for r in rows] == ["skipped", "failed", "skipped"]
