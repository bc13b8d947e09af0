"""Offscreen rendering: camera framing, the ceiling cut, colour modes, goldens and the GL platform."""
import os
import subprocess
import sys

import numpy as np
import pytest

from semantics.labels import CLASS_ID
from semantics.palette import PALETTE
from tests.conftest import REPO
from tests.viz.conftest import ROOM_CEILING, box
from tests.viz.golden import MAX_DIFFERING_FRACTION, differing
from viz.mesh import Mesh
from viz.render import RenderConfig, clip_below, frame_camera

#: Golden renders: small, no anti-aliasing, everything else at its default.
GOLDEN = dict(size=(160, 120), antialias=False)
#: Unshaded: every surface pixel is exactly its colour, so pixels can be told apart by class.
UNSHADED = dict(ambient=1.0, diffuse=0.0)
#: Pixels by which a silhouette may miss the projected box: a pixel is filled when its centre is
#: inside a triangle, so an edge falls up to half a pixel either side of its projection.
SILHOUETTE_PX = 1.0


def _count(image, rgb) -> int:
    return int(np.all(image == np.asarray(rgb, np.uint8), axis=2).sum())


BOXES = {
    "room": ((0.0, 0.0, 0.0), (4.0, 2.6, 3.6)),
    "flat": ((-3.0, 0.0, -1.0), (5.0, 0.2, 1.0)),
    "tall": ((0.0, 0.0, 0.0), (0.3, 3.0, 0.3)),
    "offset": ((10.0, -2.0, 7.0), (11.0, -1.5, 9.5)),
}


@pytest.mark.parametrize("view", ["top", "persp"])
@pytest.mark.parametrize("shape", list(BOXES))
@pytest.mark.parametrize("size", [(160, 120), (120, 200)])
def test_camera_frames_the_whole_box_and_fills_the_image(view, shape, size):
    config = RenderConfig(size=size, view=view)
    lo, hi = np.array(BOXES[shape])
    camera = frame_camera(np.array([lo, hi]), config)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    uv, depth = camera.project(corners)
    w, h = size
    assert np.all(depth > camera.znear) and np.all(depth < camera.zfar)
    assert np.all(uv >= 0) and np.all(uv[:, 0] <= w - 1) and np.all(uv[:, 1] <= h - 1)
    # Tight on one side: the box reaches the margin there.
    slack = np.minimum(uv, np.array([w - 1, h - 1]) - uv).min(axis=0) / np.array([w, h])
    assert slack.min() <= config.margin + 0.01


@pytest.mark.parametrize("size, right", [((160, 120), (0, 0, 1)), ((120, 160), (1, 0, 0))])
def test_top_view_puts_the_longer_side_along_the_longer_image_side(size, right):
    camera = frame_camera(np.array([[0.0, 0.0, 0.0], [1.0, 0.1, 3.0]]), RenderConfig(size=size, view="top"))
    np.testing.assert_allclose(camera.pose[:3, 0], right, atol=1e-12)
    np.testing.assert_allclose(camera.pose[:3, 2], (0, 1, 0), atol=1e-12)  # looking straight down


@pytest.mark.parametrize("view", ["top", "persp"])
def test_rendered_silhouette_matches_the_projected_box(renderer, view):
    lo, hi = np.array([0.5, 0.0, -0.4]), np.array([1.5, 0.8, 0.6])
    v, f = box(lo, hi)
    config = RenderConfig(**GOLDEN, view=view, ceiling_cut=None, **UNSHADED)
    image = renderer.render(Mesh(v, f), config, "plain")
    vv, uu = np.nonzero(np.any(image != 255, axis=2))
    uv, _ = frame_camera(np.array([lo, hi]), config).project(v)
    assert abs(uu.min() - uv[:, 0].min()) <= SILHOUETTE_PX and abs(uu.max() - uv[:, 0].max()) <= SILHOUETTE_PX
    assert abs(vv.min() - uv[:, 1].min()) <= SILHOUETTE_PX and abs(vv.max() - uv[:, 1].max()) <= SILHOUETTE_PX


def test_top_view_cuts_the_ceiling_away(renderer, room):
    ceiling, floor = PALETTE[CLASS_ID["ceiling"]], PALETTE[CLASS_ID["floor"]]
    closed = renderer.render(room, RenderConfig(**GOLDEN, view="top", ceiling_cut=None, **UNSHADED), "semantic")
    assert _count(closed, ceiling) > 0.5 * closed.shape[0] * closed.shape[1]
    assert _count(closed, floor) == 0
    cut = renderer.render(room, RenderConfig(**GOLDEN, view="top", ceiling_cut=2.0, **UNSHADED), "semantic")
    assert _count(cut, ceiling) == 0
    assert _count(cut, floor) > 0.2 * cut.shape[0] * cut.shape[1]
    assert _count(cut, PALETTE[CLASS_ID["wall"]]) > 0  # walls below the cut stay


def test_the_cut_is_measured_from_the_floor(renderer, room):
    lifted = room.transformed(np.array([[1, 0, 0, 0], [0, 1, 0, 5.0], [0, 0, 1, 0], [0, 0, 0, 1]]))
    config = RenderConfig(**GOLDEN, view="top", ceiling_cut=ROOM_CEILING - 0.5, **UNSHADED)
    assert _count(renderer.render(lifted, config, "semantic"), PALETTE[CLASS_ID["ceiling"]]) == 0


def test_clipping_keeps_the_part_below_and_interpolates_colours():
    corners = np.array([[[0, 0, 0], [1, 0, 0], [0, 2, 0]],  # one corner above y = 1
                        [[0, 0, 0], [1, 2, 0], [0, 2, 0]],  # two above
                        [[0, 0, 0], [1, 0.5, 0], [0, 0.5, 0]],  # below
                        [[0, 3, 0], [1, 3, 0], [0, 4, 0]]], np.float64)  # above
    colors = corners[:, :, 1:2] * 100  # colour = 100 * height
    out, out_colors = clip_below(corners, colors, 1.0)
    assert len(out) == 2 + 1 + 1
    assert out[:, :, 1].max() == pytest.approx(1.0)
    np.testing.assert_allclose(out_colors[:, :, 0], 100 * out[:, :, 1])

    def area(t):
        return 0.5 * np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])[:, 2]

    assert np.all(area(out) > 0)  # winding kept (all were counter-clockwise about +z)
    assert area(out).sum() == pytest.approx(0.75 + 0.25 + 0.25)


def test_semantic_faces_take_one_palette_colour_without_blending(renderer, room):
    image = renderer.render(room, RenderConfig(**GOLDEN, view="persp", **UNSHADED), "semantic")
    colours = {tuple(c) for c in np.unique(image.reshape(-1, 3), axis=0)}
    allowed = {tuple(int(x) for x in c) for c in PALETTE} | {(255, 255, 255)}
    assert colours <= allowed
    assert len(colours) >= 8


def test_antialiasing_can_be_turned_off(renderer, room):
    config = RenderConfig(**GOLDEN, view="persp", **UNSHADED)
    crisp = renderer.render(room, config, "semantic")
    assert len(np.unique(crisp.reshape(-1, 3), axis=0)) <= len(PALETTE) + 1
    if os.environ.get("PYOPENGL_PLATFORM") == "egl":  # OSMesa has no multisampling at all
        smooth = renderer.render(room, RenderConfig(**{**GOLDEN, "antialias": True}, view="persp", **UNSHADED),
                                 "semantic")
        assert len(np.unique(smooth.reshape(-1, 3), axis=0)) > len(PALETTE) + 1


def test_aligned_from_world_moves_the_mesh_into_the_camera_frame(renderer, room):
    a = np.radians(70)
    world_from_aligned = np.array([[1, 0, 0, 2.0], [0, np.cos(a), -np.sin(a), -1.0],
                                   [0, np.sin(a), np.cos(a), 3.0], [0, 0, 0, 1]])
    config = RenderConfig(**GOLDEN, view="persp")
    direct = renderer.render(room, config, "rgb")
    via_world = renderer.render(room.transformed(world_from_aligned), config, "rgb",
                                aligned_from_world=np.linalg.inv(world_from_aligned))
    assert differing(direct, via_world).mean() <= MAX_DIFFERING_FRACTION


def test_rendering_is_repeatable(renderer, room):
    from viz.render import render_mesh

    config = RenderConfig(**GOLDEN)
    np.testing.assert_array_equal(renderer.render(room, config), render_mesh(room, config))


def test_a_mesh_without_colours_renders_plain_and_without_labels_refuses_semantic(renderer, room):
    from reconstruct.runtime.errors import InputError

    bare = Mesh(room.vertices, room.faces)
    config = RenderConfig(**GOLDEN)
    np.testing.assert_array_equal(renderer.render(bare, config, "rgb"), renderer.render(room, config, "plain"))
    with pytest.raises(InputError, match="no per-vertex labels"):
        renderer.render(bare, config, "semantic")


def _with_observed(room, completed_label: int) -> Mesh:
    """The room with the vertices of one class completed (observed False), the others observed."""
    return Mesh(room.vertices, room.faces, room.colors, room.labels, room.labels != completed_label)


def test_completed_mode_tints_exactly_the_completed_vertices(room):
    from viz.render import vertex_colors

    config = RenderConfig()
    mesh = _with_observed(room, CLASS_ID["bed"])
    tinted = vertex_colors(mesh, "completed", config)
    completed = ~mesh.observed
    np.testing.assert_array_equal(tinted[~completed], room.colors[~completed])
    a, tint = config.completed_blend, np.asarray(config.completed_tint)
    expected = np.rint((1 - a) * room.colors[completed] + a * tint).astype(np.uint8)
    np.testing.assert_array_equal(tinted[completed], expected)
    bare = Mesh(room.vertices, room.faces, None, None, mesh.observed)  # no colours: plain grey, tinted
    plain = vertex_colors(bare, "completed", config)
    assert np.all(plain[~completed] == config.plain_color) and np.all(plain[completed] != config.plain_color)


def test_completed_mode_renders_the_tint_and_needs_observed_flags(renderer, room):
    from reconstruct.runtime.errors import InputError

    config = RenderConfig(**GOLDEN, view="top", **UNSHADED)
    bare = Mesh(room.vertices, room.faces, None, room.labels)
    tint = np.rint((1 - config.completed_blend) * np.asarray(config.plain_color)
                   + config.completed_blend * np.asarray(config.completed_tint)).astype(np.uint8)
    image = renderer.render(Mesh(bare.vertices, bare.faces, None, None, room.labels != CLASS_ID["bed"]),
                            config, "completed")
    plain = renderer.render(bare, config, "plain")
    assert _count(image, tint) > 200 and _count(plain, tint) == 0  # the bed, from above
    assert _count(image, config.plain_color) > 1000  # everything else as it was
    with pytest.raises(InputError, match="no per-vertex 'observed'"):
        renderer.render(bare, config, "completed")


def test_an_empty_mesh_renders_the_background(renderer):
    empty = Mesh.empty()
    image = renderer.render(empty, RenderConfig(**GOLDEN))
    assert image.shape == (120, 160, 3) and np.all(image == 255)


@pytest.mark.parametrize("bad, match", [(dict(size=(0, 10)), "image size"), (dict(view="side"), "view"),
                                        (dict(ceiling_cut=-1.0), "ceiling_cut")])
def test_render_config_is_validated(bad, match):
    from reconstruct.runtime.errors import InputError

    with pytest.raises(InputError, match=match):
        RenderConfig(**bad)


@pytest.mark.parametrize("view", ["top", "persp"])
@pytest.mark.parametrize("color", ["rgb", "semantic"])
def test_golden_images(renderer, room, golden, view, color):
    image = renderer.render(room, RenderConfig(**GOLDEN, view=view), color)
    assert image.shape == (120, 160, 3)
    golden(image, f"room_{view}_{color}")


def _python(code: str, **env):
    environment = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}
    environment.update(env)
    return subprocess.run([sys.executable, "-c", code], cwd=REPO, env=environment, capture_output=True,
                          text=True, timeout=120)


def test_viz_chooses_a_platform_when_none_is_set(offscreen):
    run = _python("import os\nfrom viz.render import offscreen_error\nprint(offscreen_error())\n"
                  "print(os.environ['PYOPENGL_PLATFORM'])")
    assert run.returncode == 0, run.stderr
    reason, platform = run.stdout.split("\n")[:2]
    assert reason == "None" and platform in ("egl", "osmesa")


def test_without_a_context_the_error_names_the_packages(tmp_path):
    # No EGL vendor library (as with libegl1 but no libegl-mesa0), and OSMesa not asked for.
    run = _python("from viz.render import offscreen_error\nprint(offscreen_error())",
                  __EGL_VENDOR_LIBRARY_FILENAMES=str(tmp_path / "none.json"))
    assert run.returncode == 0, run.stderr
    message = run.stdout.strip()
    if message == "None":
        pytest.skip("OSMesa is installed here, so a context was made without EGL")
    assert "libegl1 libegl-mesa0 libgl1-mesa-dri" in message and "libosmesa6" in message


def test_one_renderer_serves_several_sizes(renderer, room):
    from viz.render import render_mesh

    for size in [(160, 120), (90, 70), (160, 120)]:
        config = RenderConfig(**{**GOLDEN, "size": size})
        np.testing.assert_array_equal(renderer.render(room, config), render_mesh(room, config))
