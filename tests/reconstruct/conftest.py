"""Fixtures shared by the CLI tests: a small rendered scan and an empty output folder."""
import pytest


@pytest.fixture(scope="session")
def scan_frames():
    """48 rendered 80x60 frames of the demo room, in memory: enough to fuse a mesh."""
    from reconstruct.synthetic import RenderedSequence, demo_intrinsics, demo_poses, demo_room

    seq = RenderedSequence(demo_room(), demo_intrinsics(80, 60), demo_poses(48))
    return [seq[i] for i in range(len(seq))]


@pytest.fixture
def out_dir(tmp_path):
    d = tmp_path / "out"
    d.mkdir()
    return d
