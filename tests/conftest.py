"""Shared fixtures: analytic scenes with known ground truth, the real data in ../shared/data, and
the CLI tests' rendered scan and output folder."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("SC_SHARED_DATA", REPO.parent / "shared" / "data"))
#: Where tests write what CI should keep (golden-image failures); gitignored.
ARTIFACTS = Path(os.environ.get("SC_TEST_ARTIFACTS", REPO / "test-artifacts"))


#: The folder the package's shipped weights live in (complete.network.shipped.SHIPPED), for tests of them.
PACKAGE_WEIGHTS = Path(__import__("complete.network.shipped", fromlist=["SHIPPED"]).SHIPPED)


@pytest.fixture(autouse=True, scope="session")
def no_shipped_weights(tmp_path_factory):
    """Every test sees no shipped weights (complete.network.shipped.SHIPPED is a folder that does not exist),
    so that what a test checks does not depend on the weights that ship: a default run warns and
    reconstructs only. Session-scoped, so that module-scoped fixtures that run the pipeline see it
    too. Tests of default completion point SHIPPED at weights of their own (monkeypatch); tests of
    the shipped weights themselves load :data:`PACKAGE_WEIGHTS`."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr("complete.network.shipped.SHIPPED", tmp_path_factory.getbasetemp() / "no-shipped-weights")
        yield


def pytest_addoption(parser):
    parser.addoption("--update-goldens", action="store_true", default=False,
                     help="rewrite the golden images in tests/viz/goldens from the current renders")


def shared_data(name: str) -> Path:
    """A folder of ../shared/data, or skip the test saying why."""
    path = SHARED_DATA / name
    if not path.is_dir():
        pytest.skip(f"real data {path} is absent (set SC_SHARED_DATA to the shared/data folder)")
    return path


@pytest.fixture(scope="session")
def offscreen():
    """Skip, saying why, when no offscreen OpenGL context can be created here (set
    SC_REQUIRE_OFFSCREEN=1 to fail instead, as CI should)."""
    from viz.render import offscreen_error

    reason = offscreen_error()
    if reason is not None:
        if os.environ.get("SC_REQUIRE_OFFSCREEN"):
            pytest.fail(reason)
        pytest.skip(f"no offscreen OpenGL context: {reason}")


@pytest.fixture
def golden(request):
    """``golden(image, name)``: compare with ``tests/viz/goldens/<name>.png`` (tests/viz/golden.py),
    or rewrite it under ``--update-goldens``."""
    from tests.viz.golden import check_golden

    update = request.config.getoption("--update-goldens")
    return lambda image, name: check_golden(image, name, update)


@pytest.fixture(scope="session")
def hololens_dir() -> Path:
    return shared_data("hololens2_000")


@pytest.fixture(scope="session")
def tum_pairs_dir() -> Path:
    return shared_data("tum_fr1xyz_pairs")


#: The solid box in :func:`analytic_room`, (lo, hi) corners in metres.
ROOM_BOX = ((2.3, 0.0, 2.1), (3.6, 1.2, 3.4))


def analytic_room():
    """A 4 x 2.6 x 3.6 m room with 0.6 m thick walls (thicker than any truncation band), a box
    and a sphere."""
    from reconstruct.synthetic import room

    scene = room(wall=0.6)
    scene.add_box(*ROOM_BOX, (0.8, 0.3, 0.2), label=5)
    scene.add_sphere((1.2, 1.0, 1.0), 0.35, (0.2, 0.6, 0.9), label=6)
    return scene


def room_poses(n: int = 24, half: bool = False):
    """Cameras on a loop inside :func:`analytic_room`; ``half`` keeps the ones looking towards +x."""
    from reconstruct.synthetic import orbit

    poses = orbit((2.0, 1.8), 0.4, 1.5, n, 2.0, 0.8)
    if half:
        poses = [p for p in poses if p[0, 2] > 0.5]  # optical axis (3rd column) pointing to +x
    return poses


@pytest.fixture(scope="session")
def room_scene():
    return analytic_room()


@pytest.fixture(scope="session")
def room_frames(room_scene):
    """24 rendered 240x180 frames of the analytic room, in memory."""
    from reconstruct.synthetic import RenderedSequence, demo_intrinsics

    seq = RenderedSequence(room_scene, demo_intrinsics(240, 180), room_poses(24), name="room")
    return [seq[i] for i in range(len(seq))]


@pytest.fixture(scope="session")
def scan_frames():
    """48 rendered 80x60 frames of the demo room, in memory: enough to fuse a mesh (the CLI tests
    of tests/complete and tests/reconstruct write them out as a scan)."""
    from reconstruct.synthetic import RenderedSequence, demo_intrinsics, demo_poses, demo_room

    seq = RenderedSequence(demo_room(), demo_intrinsics(80, 60), demo_poses(48))
    return [seq[i] for i in range(len(seq))]


@pytest.fixture
def out_dir(tmp_path):
    """An empty output folder."""
    d = tmp_path / "out"
    d.mkdir()
    return d


def project(points: np.ndarray, frame):
    """(u, v, z) pixel coordinates of world ``points`` in ``frame``'s camera."""
    world_to_cam = np.linalg.inv(frame.pose)
    cam = points @ world_to_cam[:3, :3].T + world_to_cam[:3, 3]
    k = frame.intrinsics
    z = cam[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = k.fx * cam[:, 0] / z + k.cx
        v = k.fy * cam[:, 1] / z + k.cy
    return u, v, z


def depth_margin(points: np.ndarray, frames, max_depth: float, behind: float = np.inf):
    """Per point: whether any camera's frustum (within ``max_depth``) holds it, and the smallest
    and largest margin by which the cameras saw through it (observed depth minus the point's
    depth), over the views that fusion integrates (margin >= -``behind``); +-inf if none."""
    in_view = np.zeros(len(points), bool)
    margin = np.full(len(points), -np.inf)
    smallest = np.full(len(points), np.inf)
    for frame in frames:
        u, v, z = project(points, frame)
        k = frame.intrinsics
        ui, vi = np.rint(u), np.rint(v)
        inside = (z > 0) & (z <= max_depth) & (ui >= 0) & (ui < k.width) & (vi >= 0) & (vi < k.height)
        in_view |= inside
        d = np.zeros(len(points))
        d[inside] = frame.depth[vi[inside].astype(int), ui[inside].astype(int)]
        seen = inside & (d > 0) & (d - z >= -behind)
        margin[seen] = np.maximum(margin[seen], d[seen] - z[seen])
        smallest[seen] = np.minimum(smallest[seen], d[seen] - z[seen])
    return in_view, smallest, margin


#: Offsets to the 3x3x3 block of points around a point (itself included), in units of a step.
NEIGHBOURHOOD = np.stack(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1], indexing="ij"), -1).reshape(-1, 3)
