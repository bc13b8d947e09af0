"""sc-render end to end, and its handling of bad input (exit code 2, one line, no output)."""
import json

import numpy as np
import pytest

from tests.viz.conftest import labelled_room
from tests.viz.golden import MAX_DIFFERING_FRACTION, differing
from viz.cli import main, up_transform
from viz.export import write_mesh
from viz.mesh import Mesh


@pytest.fixture
def room_ply(tmp_path):
    return write_mesh(labelled_room(), tmp_path / "room.ply")


def _image(path):
    from PIL import Image

    return np.asarray(Image.open(path).convert("RGB"))


def test_renders_a_labelled_ply_with_a_legend_and_writes_its_numbers(offscreen, room_ply, tmp_path, capsys):
    out = tmp_path / "view.png"
    code = main([str(room_ply), "--out", str(out), "--view", "top", "--size", "160x120", "--color", "semantic"])
    assert code == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("sc-render: room.ply:")
    assert "96 vertices" in err[0] and "box 4.10 x 2.70 x 3.10 m" in err[0] and "top view 160x120" in err[0]
    image = _image(out)
    assert image.shape[1] == 160 and image.shape[0] > 120  # the legend is below the view
    stats = json.loads((tmp_path / "view.png.json").read_text())
    assert stats["stats"]["vertices"] == 96 and stats["stats"]["label_histogram"]["wall"] == 16
    assert stats["render"]["size"] == [160, 120] and stats["frame"] == "y-up"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["room.ply", "view.png", "view.png.json"]


def test_up_axis_turns_a_z_up_mesh_upright(offscreen, tmp_path):
    room = labelled_room()
    z_up = room.transformed(np.linalg.inv(up_transform("z")))
    write_mesh(room, tmp_path / "y.ply")
    write_mesh(z_up, tmp_path / "z.ply")
    assert main([str(tmp_path / "y.ply"), "--out", str(tmp_path / "y.png"), "--size", "160x120"]) == 0
    assert main([str(tmp_path / "z.ply"), "--out", str(tmp_path / "z.png"), "--size", "160x120", "--up", "z"]) == 0
    assert differing(_image(tmp_path / "y.png"), _image(tmp_path / "z.png")).mean() <= MAX_DIFFERING_FRACTION


def test_the_frame_comes_from_the_json_next_to_the_mesh(offscreen, tmp_path):
    room = labelled_room()
    world_from_aligned = up_transform("-x").T  # any rotation
    write_mesh(room.transformed(world_from_aligned), tmp_path / "m.ply")
    (tmp_path / "m.ply.json").write_text(json.dumps({"aligned_from_world": np.linalg.inv(world_from_aligned).tolist()}))
    write_mesh(room, tmp_path / "ref.ply")
    assert main([str(tmp_path / "m.ply"), "--out", str(tmp_path / "m.png"), "--size", "160x120"]) == 0
    assert main([str(tmp_path / "ref.ply"), "--out", str(tmp_path / "ref.png"), "--size", "160x120"]) == 0
    assert differing(_image(tmp_path / "m.png"), _image(tmp_path / "ref.png")).mean() <= MAX_DIFFERING_FRACTION
    assert json.loads((tmp_path / "m.png.json").read_text())["frame"] == "m.ply.json"


def _fails_cleanly(capsys, args, folder, match):
    before = sorted(p.name for p in folder.iterdir())
    code = main(args)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and err[0].startswith("sc-render: error:"), err
    assert match in err[0]
    assert sorted(p.name for p in folder.iterdir()) == before  # no image, no partial file


def test_missing_mesh(tmp_path, capsys):
    _fails_cleanly(capsys, [str(tmp_path / "nope.ply"), "--out", str(tmp_path / "v.png")], tmp_path,
                   "no such mesh file")


@pytest.mark.parametrize("size", ["640", "0x480", "axb", "640x480x3", "-1x5", "100000x10"])
def test_bad_size(room_ply, tmp_path, capsys, size):
    _fails_cleanly(capsys, [str(room_ply), "--out", str(tmp_path / "v.png"), f"--size={size}"], tmp_path, "--size")


def test_existing_out_needs_force(offscreen, room_ply, tmp_path, capsys):
    out = tmp_path / "v.png"
    out.write_text("keep me")
    _fails_cleanly(capsys, [str(room_ply), "--out", str(out)], tmp_path, "already exists; pass --force")
    assert out.read_text() == "keep me"
    assert main([str(room_ply), "--out", str(out), "--force", "--size", "160x120"]) == 0
    assert out.read_bytes().startswith(b"\x89PNG")


@pytest.mark.parametrize("args, match", [(["--out", "{d}/v.jpg"], "must be a .png"),
                                         (["--out", "{d}/no/v.png"], "does not exist"),
                                         (["--out", "{d}/v.png", "--ceiling-cut", "-2"], "--ceiling-cut")])
def test_bad_options(room_ply, tmp_path, capsys, args, match):
    _fails_cleanly(capsys, [str(room_ply)] + [a.format(d=tmp_path) for a in args], tmp_path, match)


def test_semantic_needs_labels(tmp_path, capsys):
    room = labelled_room()
    mesh = write_mesh(Mesh(room.vertices, room.faces, room.colors), tmp_path / "plain.obj")
    _fails_cleanly(capsys, [str(mesh), "--out", str(tmp_path / "v.png"), "--color", "semantic"], tmp_path,
                   "no per-vertex 'label' property")


def test_completed_colour_tints_what_a_completed_ply_marks_as_completed(offscreen, tmp_path, capsys):
    from semantics.labels import CLASS_ID

    room = labelled_room()
    args = ["--size", "160x120", "--view", "persp", "--ceiling-cut", "none"]
    images = {}
    for name, observed in [("ceiling", room.labels != CLASS_ID["ceiling"]), ("none", np.ones(len(room.labels), bool))]:
        path = write_mesh(Mesh(room.vertices, room.faces, room.colors, room.labels, observed), tmp_path / f"{name}.ply")
        for color in ("completed", "rgb"):
            assert main([str(path), "--out", str(tmp_path / f"{name}-{color}.png"), "--color", color, *args]) == 0
            images[name, color] = _image(tmp_path / f"{name}-{color}.png").astype(int)
    # Nothing completed: exactly the rgb image. The ceiling completed: it turns orange (red up,
    # blue down), and nothing else changes.
    np.testing.assert_array_equal(images["none", "completed"], images["none", "rgb"])
    tinted, rgb = images["ceiling", "completed"], images["ceiling", "rgb"]
    changed = np.abs(tinted - rgb).max(axis=2) > 16
    assert changed.mean() > 0.1  # the ceiling slab covers the top of the view
    redness = lambda image: (image[..., 0] - image[..., 2])[changed].mean()  # noqa: E731
    assert redness(tinted) > redness(rgb) + 60
    np.testing.assert_array_equal(images["ceiling", "rgb"], images["none", "rgb"])
    assert json.loads((tmp_path / "ceiling-completed.png.json").read_text())["stats"]["completed_area_m2"] > 10


def test_completed_needs_observed_flags(tmp_path, capsys):
    mesh = write_mesh(labelled_room(), tmp_path / "fused.ply")
    _fails_cleanly(capsys, [str(mesh), "--out", str(tmp_path / "v.png"), "--color", "completed"], tmp_path,
                   "no per-vertex 'observed' property")


@pytest.mark.parametrize("module", ["viz.cli", "complete.cli.reconstruct"])
def test_without_a_context_both_clis_exit_3_naming_the_packages(room_ply, tmp_path, module):
    import os
    import subprocess
    import sys

    from tests.conftest import REPO

    out = tmp_path / "out"
    out.mkdir()
    args = ([str(room_ply), "--out", str(out / "v.png")] if module == "viz.cli" else
            ["--demo", "--out", str(out / "m.ply"), "--snapshot", str(out / "s.png")])
    env = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}
    env["__EGL_VENDOR_LIBRARY_FILENAMES"] = str(tmp_path / "none.json")  # EGL without a driver
    run = subprocess.run([sys.executable, "-m", module, *args], cwd=REPO, env=env, capture_output=True,
                         text=True, timeout=120)
    if run.returncode == 0:
        pytest.skip("OSMesa is installed here, so a context was made without EGL")
    err = run.stderr.strip().splitlines()
    assert run.returncode == 3, run.stderr
    assert "missing dependency" in err[-1] and "libegl-mesa0" in err[-1] and "libosmesa6" in err[-1]
    assert "note: scene completion" not in run.stderr  # refused before any work
    assert list(out.iterdir()) == []
