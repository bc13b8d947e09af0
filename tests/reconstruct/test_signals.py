"""Ctrl-C (SIGINT) and SIGTERM sent to a real sc-reconstruct process during fusion and during
writing: exit 130 or 143 with one line, and nothing left behind, neither outputs nor temporary
files."""
import os
import signal
import subprocess
import sys

import pytest

from reconstruct.readers import load_frames
from tests.conftest import REPO
from tests.reconstruct.layouts import write_scan

#: Seconds a run may take to reach its stage (imports, survey) and then to exit after the signal.
REACH_S, EXIT_S = 120, 60


@pytest.fixture(scope="module")
def scan(tmp_path_factory):
    from reconstruct.synthetic import RenderedSequence, demo_intrinsics, demo_poses, demo_room

    seq = RenderedSequence(demo_room(), demo_intrinsics(80, 60), demo_poses(12))
    root = write_scan(tmp_path_factory.mktemp("signals"), [seq[i] for i in range(len(seq))])
    load_frames(root)  # a readable scan: the runs fail only for the signal
    return root


@pytest.mark.parametrize("stage", ["fuse", "write"])
@pytest.mark.parametrize("name, code", [("SIGINT", 130), ("SIGTERM", 143)])
def test_a_signal_leaves_nothing_behind(scan, tmp_path, stage, name, code):
    out = tmp_path / "out"
    out.mkdir()
    args = ["--rgbd", str(scan), "--out", str(out / "m.ply"), "--no-complete", "--save-grids", str(out / "grids")]
    process = subprocess.Popen([sys.executable, "-m", "tests.reconstruct.interruptible", stage, *args], cwd=REPO,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               env={**os.environ, "PYTHONPATH": str(REPO)})
    try:
        reached = process.stdout.readline().strip()  # the stage prints its name, then waits
        assert reached == stage, process.communicate(timeout=EXIT_S)[1]
        if stage == "write":  # the grids and the mesh exist under their temporary names
            assert len(list(out.rglob(".*.partial-*"))) == 4
        process.send_signal(getattr(signal, name))
        _, err = process.communicate(timeout=EXIT_S)
    finally:
        process.kill()
        process.wait()
    assert process.returncode == code, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("sc-reconstruct: interrupted"), lines
    assert list(out.iterdir()) == []  # no mesh, no JSON, no grids folder, no temporary file
