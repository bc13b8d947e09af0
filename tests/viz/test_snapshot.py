"""Side-by-side figures: titled panels, the palette's legend, PNG output, and pipeline snapshots."""
from types import SimpleNamespace

import numpy as np
import pytest

from complete.types import CompletionResult
from reconstruct.types import GridHierarchy, VoxelGrid
from semantics.labels import CLASS_ID
from semantics.palette import PALETTE
from complete.meshing import extract_completion_mesh
from viz.mesh import MeshConfig
from viz.render import RenderConfig
from viz.snapshot import FONT_SIZE, GAP, legend_image, pipeline_snapshot, side_by_side, write_png

PANEL = (120, 160)
TITLE_HEIGHT = FONT_SIZE + 2 * GAP


def _has(image, rgb) -> bool:
    return bool(np.all(image == np.asarray(rgb, np.uint8), axis=2).any())


def _panel(figure, i, shape=PANEL):
    h, w = shape
    x = GAP + i * (w + GAP)
    return figure[TITLE_HEIGHT: TITLE_HEIGHT + h, x: x + w], figure[:TITLE_HEIGHT, x: x + w]


def test_panels_sit_side_by_side_under_their_titles():
    panels = [(f"panel {i}", np.full(PANEL + (3,), 60 * i, np.uint8)) for i in range(3)]
    figure = side_by_side(panels)
    assert figure.shape == (PANEL[0] + TITLE_HEIGHT + GAP, 3 * PANEL[1] + 4 * GAP, 3)
    for i in range(3):
        body, title = _panel(figure, i)
        assert np.all(body == 60 * i)
        assert (title.max(axis=2) < 128).sum() > 20  # dark text on white


def test_legend_shows_every_class_colour():
    strip = legend_image(640)
    assert strip.shape[1] == 640 and strip.shape[0] > 20
    for rgb in PALETTE:
        assert _has(strip, rgb)
    figure = side_by_side([("a", np.full(PANEL + (3,), 255, np.uint8))], legend=True)
    assert figure.shape[0] > PANEL[0] + TITLE_HEIGHT + GAP  # legend rows wrap at this width
    assert all(_has(figure, rgb) for rgb in PALETTE)


def test_write_png_is_atomic_and_png_only(tmp_path):
    from PIL import Image

    from reconstruct.runtime.errors import InputError

    image = np.zeros((4, 5, 3), np.uint8)
    image[1, 2] = (1, 2, 3)
    path = write_png(image, tmp_path / "a.png")
    np.testing.assert_array_equal(np.asarray(Image.open(path)), image)
    assert [p.name for p in tmp_path.iterdir()] == ["a.png"]
    with pytest.raises(InputError, match="must end in .png"):
        write_png(image, tmp_path / "a.jpg")


def _half_seen_sphere():
    """A fused grid that observed half a sphere, and a completion of the whole sphere labelled
    floor below its centre and chair above."""
    n, voxel, radius = 32, 0.05, 0.6
    centre = np.array([0.8, 0.8, 0.8])
    origin = centre - voxel * (n - 1) / 2
    ijk = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1)
    sdf = (np.linalg.norm(origin + voxel * ijk - centre, axis=-1) - radius) / voxel
    weight = np.where(ijk[..., 0] >= n // 2, 5.0, 0.0).astype(np.float32)
    color = np.full((n, n, n, 3), (200, 60, 40), np.uint8)
    grid = VoxelGrid(np.clip(sdf, -3, 3).astype(np.float32), weight > 0, voxel, origin, np.eye(3), color, weight)
    labels = np.where(ijk[..., 1] < n // 2, CLASS_ID["floor"], CLASS_ID["chair"]).astype(np.uint8)
    completion = CompletionResult(np.clip(np.abs(sdf), 0, 3).astype(np.float32), labels, grid)
    return grid, completion


def _result(completion):
    grid = completion.grid
    mesh = extract_completion_mesh(completion)
    return SimpleNamespace(mesh=mesh, grids=GridHierarchy((grid,), np.eye(4)), completion=completion,
                           alignment=SimpleNamespace(aligned_from_world=np.eye(4)),
                           config=SimpleNamespace(mesh_frame="world", mesh=MeshConfig(min_component_faces=0)))


def test_a_completed_result_shows_input_completion_and_labels_with_a_legend(renderer):
    _, completion = _half_seen_sphere()
    config = RenderConfig(size=PANEL[::-1], antialias=False, ambient=1.0, diffuse=0.0, ceiling_cut=None)
    figure = pipeline_snapshot(_result(completion), config, renderer)
    assert figure.shape[1] == 3 * PANEL[1] + 4 * GAP
    assert figure.shape[0] > PANEL[0] + TITLE_HEIGHT + GAP  # legend below
    fused, _ = _panel(figure, 0)
    completed, _ = _panel(figure, 1)
    semantic, _ = _panel(figure, 2)
    assert _has(fused, (200, 60, 40)) and not _has(fused, PALETTE[CLASS_ID["chair"]])
    # Grey where the input saw the sphere, tinted where it was completed.
    tint = np.rint((1 - config.completed_blend) * np.asarray(config.plain_color)
                   + config.completed_blend * np.asarray(config.completed_tint))
    assert _has(completed, config.plain_color) and _has(completed, tint)
    assert _has(semantic, PALETTE[CLASS_ID["floor"]]) and _has(semantic, PALETTE[CLASS_ID["chair"]])
    # One camera for all panels: the fused half sphere covers fewer pixels than the whole one.
    assert (fused != 255).any(axis=2).sum() < (completed != 255).any(axis=2).sum()


def test_without_completion_the_fused_input_is_shown_alone(renderer):
    grid, _ = _half_seen_sphere()
    from viz.mesh import extract_mesh

    result = SimpleNamespace(mesh=extract_mesh(grid, MeshConfig(min_component_faces=0)), completion=None,
                             alignment=SimpleNamespace(aligned_from_world=np.eye(4)),
                             config=SimpleNamespace(mesh_frame="world", mesh=MeshConfig()))
    config = RenderConfig(size=PANEL[::-1], antialias=False)
    figure = pipeline_snapshot(result, config, renderer)
    assert figure.shape == (PANEL[0] + TITLE_HEIGHT + GAP, PANEL[1] + 2 * GAP, 3)
    assert (_panel(figure, 0)[0] != 255).any(axis=2).sum() > 100
