"""Outputs written together or not at all (reconstruct.runtime.outputs): a failure injected at each
write and each rename of a run leaves the output folder byte for byte as it was; two runs that
publish to the same outputs at once leave one run's set."""
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from reconstruct.runtime import outputs
from reconstruct.runtime.errors import InputError
from tests.conftest import REPO


def tree(folder: Path) -> dict:
    """Every entry under ``folder``: a file's bytes, a folder as None."""
    return {str(p.relative_to(folder)): (p.read_bytes() if p.is_file() else None) for p in sorted(folder.rglob("*"))}


class Faults:
    """Counts calls of ``os.fsync`` (each written file is flushed once) and ``os.replace`` (each
    rename), and raises ``OSError`` at call number ``fail_at`` of both together. ``links`` False:
    ``os.link`` always fails, as on a file system without hard links (a replaced file is then
    kept as a copy)."""

    def __init__(self, monkeypatch, fail_at: int | None = None, links: bool = True):
        self.calls, self.fail_at, self.names = 0, fail_at, []
        for name in ("fsync", "replace"):
            monkeypatch.setattr(os, name, self._wrap(name, getattr(os, name)))
        if not links:
            def no_link(*args, **kwargs):
                raise OSError(1, "hard links are not supported here")
            monkeypatch.setattr(os, "link", no_link)

    def _wrap(self, name, real):
        def call(*args, **kwargs):
            self.calls += 1
            self.names.append(name)
            if self.calls == self.fail_at:
                raise OSError(5, f"injected failure of os.{name}")
            return real(*args, **kwargs)
        return call


@pytest.fixture(scope="module")
def demo_result():
    """A fused demo room (no completion) and a small snapshot image: what sc-reconstruct writes."""
    from complete.pipeline import Pipeline, PipelineConfig
    from reconstruct.synthetic import demo_frames

    result = Pipeline(PipelineConfig(completion=None, grids=True)).run(demo_frames()[::4])
    image = np.zeros((24, 32, 3), np.uint8)
    image[:, :16] = 200
    return result, image


def _write(result, image, out: Path):
    with outputs.outputs_together():
        result.write(out / "room.ply", out / "room.ply.json", out / "grids", (out / "room.png", image))


@pytest.mark.parametrize("existing, links", [("none", True), ("all", True), ("some", True), ("all", False)])
def test_a_failure_at_any_write_or_rename_leaves_the_folder_as_it_was(demo_result, tmp_path, monkeypatch, existing,
                                                                      links):
    """The mesh, its JSON, the snapshot and three grid files: 6 writes and 6 renames, with the
    files they replace kept as links (or copies). Failing each in turn leaves the folder byte for
    byte as before: the files replaced so far are put back, the new ones and every temporary file
    removed."""
    result, image = demo_result
    out = tmp_path / "out"
    out.mkdir()
    if existing != "none":
        names = ["room.ply", "room.ply.json", "room.png", "grids/level0.npz", "grids/level1.npz", "grids/level2.npz"]
        (out / "grids").mkdir()
        for name in names[:: 1 if existing == "all" else 2]:
            (out / name).write_bytes(f"the previous {name}".encode())
        (out / "grids" / "notes.txt").write_text("not ours")
    before = tree(out)
    with monkeypatch.context() as patch:  # a dry run over a copy of the folder counts the calls
        dry = tmp_path / "dry"
        subprocess.run(["cp", "-a", str(out), str(dry)], check=True)
        count = Faults(patch, links=links)
        _write(result, image, dry)
    assert count.names.count("fsync") == 6 and count.names.count("replace") == 6, count.names
    for k in range(1, count.calls + 1):
        with monkeypatch.context() as patch:
            faults = Faults(patch, fail_at=k, links=links)
            with pytest.raises(InputError, match="cannot write it"):
                _write(result, image, out)
        assert tree(out) == before, f"failure at call {k} ({faults.names[k - 1]}) changed the folder"
    _write(result, image, out)  # and without a failure, the new set is there, with nothing else
    after = tree(out)
    assert sorted(after) == sorted(set(before) | {"grids", "grids/level0.npz", "grids/level1.npz",
                                                  "grids/level2.npz", "room.ply", "room.ply.json", "room.png"})
    assert after["room.ply"] != before.get("room.ply") and not any(".partial-" in n or ".replaced-" in n
                                                                   for n in after)


def test_a_folder_that_took_an_outputs_place_is_not_replaced(tmp_path):
    """A folder that appears where a file is to be published (after the checks) stops the whole
    set; nothing is renamed, the folder and its content stay."""
    with pytest.raises(InputError, match="b.json: is a folder"), outputs.outputs_together():
        outputs.write_json({"a": 1}, tmp_path / "a.json")
        outputs.write_json({"b": 1}, tmp_path / "b.json")
        (tmp_path / "b.json").mkdir()  # another program, after the checks
        (tmp_path / "b.json" / "keep").write_text("keep")
    assert tree(tmp_path) == {"b.json": None, "b.json/keep": b"keep"}


def test_without_replace_an_output_that_appeared_meanwhile_stops_the_set(tmp_path):
    with pytest.raises(InputError, match="already exists \\(written by another run meanwhile\\)"), \
            outputs.outputs_together(replace=False):
        outputs.write_json({"mine": 1}, tmp_path / "a.json")
        (tmp_path / "b.json").write_text("theirs")
        outputs.write_json({"mine": 2}, tmp_path / "b.json")
    assert tree(tmp_path) == {"b.json": b"theirs"}


def test_publishing_waits_for_a_run_that_holds_the_folder(tmp_path):
    """A second publisher blocks on the folder's lock until the first has renamed all its files."""
    import fcntl

    fd = os.open(tmp_path, os.O_RDONLY)
    fcntl.flock(fd, fcntl.LOCK_EX)  # another run, publishing
    done = threading.Event()

    def publish():
        with outputs.outputs_together():
            outputs.write_json({"a": 1}, tmp_path / "a.json")
        done.set()

    worker = threading.Thread(target=publish)
    worker.start()
    time.sleep(0.3)
    assert not done.is_set() and not (tmp_path / "a.json").exists()
    os.close(fd)  # released
    worker.join(10)
    assert done.is_set() and (tmp_path / "a.json").exists()


def _reconstruct(out: Path, scan: Path, stride: int, force: bool) -> subprocess.Popen:
    args = [sys.executable, "-m", "complete.cli.reconstruct", "--rgbd", str(scan), "--out", str(out / "room.ply"),
            "--no-complete", "--stride", str(stride), "--save-grids", str(out / "grids")] + (["--force"] if force else [])
    return subprocess.Popen(args, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.parametrize("force", [True, False])
def test_two_runs_on_the_same_outputs_leave_one_runs_set(tmp_path, scan_frames, force):
    """Two sc-reconstruct runs (different strides, so different files) started together on one
    output: with --force both succeed and the files are all the later one's; without it, the
    first to finish writes its set and the other exits 2 saying the outputs appeared meanwhile
    (unless they did not overlap). Either way mesh, JSON and grids are from one run."""
    import json

    from tests.reconstruct.layouts import write_scan

    scan = write_scan(tmp_path, scan_frames)
    out = tmp_path / "out"
    out.mkdir()
    runs = [_reconstruct(out, scan, stride, force) for stride in (1, 2)]
    results = [(p.wait(120), p.stderr.read()) for p in runs]
    codes = sorted(code for code, _ in results)
    assert codes == [0, 0] or (not force and codes == [0, 2]), results
    for code, err in results:
        assert "Traceback" not in err and len(err.strip().splitlines()) <= 3, err
        if code == 2:
            assert "already exists" in err, err
    record = json.loads((out / "room.ply.json").read_text())["stats"]
    from viz.export import read_mesh

    assert len(read_mesh(out / "room.ply").faces) == record["faces"]
    with np.load(out / "grids" / "level0.npz") as grid:
        assert int(grid["known"].sum()) == record["known_voxels"]
    assert not [p for p in out.rglob("*") if ".partial-" in p.name or ".replaced-" in p.name]


def test_a_file_and_a_folder_on_one_path_or_a_special_file_are_refused(tmp_path):
    with pytest.raises(InputError, match="is both an output file and the output folder"):
        outputs.check_outputs([tmp_path / "g.ply", tmp_path / "g.ply" / "level0.npz"], folders=[tmp_path / "g.ply"])
    os.mkfifo(tmp_path / "pipe.ply")
    with pytest.raises(InputError, match="is not a regular file"):
        outputs.check_outputs([tmp_path / "pipe.ply"], force=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pipe.ply"]


def test_an_output_that_is_an_input_is_refused_even_with_force(tmp_path):
    (tmp_path / "split").mkdir()
    shard = tmp_path / "split" / "scene-000000.npz"
    shard.write_bytes(b"irreplaceable")
    with pytest.raises(InputError, match="which this command reads"):
        outputs.check_outputs([tmp_path / "split" / "scene-000000.npz"], folders=[tmp_path / "split"], force=True,
                              inputs=[shard])
    assert shard.read_bytes() == b"irreplaceable"
