"""Side-by-side figures in the manner of ScanComplete's teaser (Dai et al. 2018, Fig. 1): fused
input, completed geometry and semantic labels, each panel titled, with a legend of the palette."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from reconstruct.runtime.errors import InputError
from reconstruct.runtime.outputs import atomic_path, check_outputs, sidecar
from viz.render import RenderConfig, Renderer

TITLE_INPUT = "Fused input"
TITLE_COMPLETED = "Completed geometry"
TITLE_SEMANTIC = "Semantic labels"
#: Pixels between panels and around the figure.
GAP = 8
FONT_SIZE = 16
TEXT_COLOR = (40, 40, 40)


def _font(size: int = FONT_SIZE):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)  # Pillow >= 10.1: a scalable font
    except TypeError:
        return ImageFont.load_default()


def _text_size(draw, text: str, font) -> tuple[int, int]:
    left, top, right, bottom = draw.textbbox((0, 0), text, font=font)
    return right - left, bottom - top


def legend_image(width: int, background=(255, 255, 255), classes=None) -> np.ndarray:
    """(H, ``width``, 3) uint8 strip with a swatch and the name of each class (default: all of
    ``semantics.CLASSES``, in id order), wrapped into as many rows as ``width`` needs."""
    from PIL import Image, ImageDraw

    from semantics.labels import CLASSES
    from semantics.palette import PALETTE

    ids = range(len(CLASSES)) if classes is None else classes
    font = _font(FONT_SIZE - 2)
    probe = ImageDraw.Draw(Image.new("RGB", (1, 1)))
    swatch, pad, row_height = 14, 6, 22
    entries = [(i, CLASSES[i], _text_size(probe, CLASSES[i], font)[0] + swatch + 3 * pad) for i in ids]
    rows, row, used = [], [], 0
    for entry in entries:
        if row and used + entry[2] > width - 2 * GAP:
            rows.append(row)
            row, used = [], 0
        row.append(entry)
        used += entry[2]
    rows.append(row)
    image = Image.new("RGB", (width, len(rows) * row_height + GAP), tuple(background))
    draw = ImageDraw.Draw(image)
    for r, row in enumerate(rows):
        x = (width - sum(e[2] for e in row)) // 2
        y = GAP // 2 + r * row_height
        for class_id, name, entry_width in row:
            top = y + (row_height - swatch) // 2
            draw.rectangle([x + pad, top, x + pad + swatch - 1, top + swatch - 1],
                           fill=tuple(int(c) for c in PALETTE[class_id]), outline=TEXT_COLOR)
            draw.text((x + swatch + 2 * pad, y + row_height // 2), name, fill=TEXT_COLOR, font=font, anchor="lm")
            x += entry_width
    return np.asarray(image)


def side_by_side(panels: list[tuple[str, np.ndarray]], legend: bool = False,
                 background=(255, 255, 255)) -> np.ndarray:
    """(H, W, 3) uint8 figure: the (title, (h, w, 3) uint8 image) panels in a row, each under its
    title, and the semantic palette's legend below when ``legend``. Panels of different heights
    are top-aligned."""
    from PIL import Image, ImageDraw

    if not panels:
        raise ValueError("side_by_side needs at least one panel")
    for title, image in panels:
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise ValueError(f"panel {title!r} must be an (H, W, 3) uint8 image, got {image.dtype} {image.shape}")
    font = _font()
    title_height = FONT_SIZE + 2 * GAP
    width = sum(image.shape[1] for _, image in panels) + GAP * (len(panels) + 1)
    height = max(image.shape[0] for _, image in panels) + title_height + GAP
    figure = Image.new("RGB", (width, height), tuple(background))
    draw = ImageDraw.Draw(figure)
    x = GAP
    for title, image in panels:
        w = image.shape[1]
        draw.text((x + w // 2, title_height // 2 + 2), title, fill=TEXT_COLOR, font=font, anchor="mm")
        figure.paste(Image.fromarray(image), (x, title_height))
        x += w + GAP
    out = np.asarray(figure)
    return with_legend(out, background) if legend else out


def with_legend(image: np.ndarray, background=(255, 255, 255)) -> np.ndarray:
    """``image`` with the palette's legend below it."""
    return np.concatenate([image, legend_image(image.shape[1], background)], axis=0)


def check_png_output(out: Path, force: bool, option: str = "--out") -> None:
    """An image output and its JSON: .png, in an existing folder, not there yet unless ``force``."""
    if out.suffix.lower() != ".png":
        raise InputError(f"{out}: {option} must be a .png file")
    check_outputs([out, sidecar(out)], force=force)


def write_png(image: np.ndarray, path) -> Path:
    """Write an (H, W, 3) uint8 image as PNG under a temporary name, then rename."""
    from PIL import Image

    path = Path(path)
    if path.suffix.lower() != ".png":
        raise InputError(f"{path}: images are written as PNG; the name must end in .png")
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f"expected an (H, W, 3) uint8 image, got {image.dtype} {image.shape}")
    with atomic_path(path) as tmp:
        Image.fromarray(image).save(tmp, format="PNG")
    return path


def pipeline_snapshot(result, config: RenderConfig | None = None, renderer: Renderer | None = None) -> np.ndarray:
    """The side-by-side figure of a :class:`complete.pipeline.PipelineResult`.

    With a completion: the fused input (its RGB mesh from the finest grid), the completed geometry
    (grey, with the completed surface, ``observed`` False, tinted as by ``sc-render --color
    completed``) and the semantic labels, all seen by one camera framed on the union of both
    meshes. Without one (a run with completion off): the fused input alone.
    """
    from viz.mesh import Mesh, extract_mesh

    config = config or RenderConfig()
    aligned_from_world = result.alignment.aligned_from_world
    to_aligned = np.eye(4) if result.config.mesh_frame == "aligned" else aligned_from_world
    own = renderer is None
    renderer = renderer or Renderer()
    try:
        if result.completion is None:
            panel = renderer.render(result.mesh, config, "rgb", to_aligned)
            return side_by_side([(TITLE_INPUT, panel)], legend=False, background=config.background)
        fused = extract_mesh(result.grids.finest, result.config.mesh).transformed(aligned_from_world)
        completed = result.mesh.transformed(to_aligned)
        meshes = [m for m in (fused, completed) if len(m.vertices)]
        box = np.stack([np.min([m.bounds[0] for m in meshes], axis=0),
                        np.max([m.bounds[1] for m in meshes], axis=0)]) if meshes else np.zeros((2, 3))
        geometry = Mesh(completed.vertices, completed.faces, None, completed.labels, completed.observed)
        panels = [(TITLE_INPUT, renderer.render(fused, config, "rgb", bounds=box)),
                  (TITLE_COMPLETED, renderer.render(geometry, config, "completed" if completed.observed is not None
                                                    else "plain", bounds=box)),
                  (TITLE_SEMANTIC, renderer.render(completed, config, "semantic", bounds=box))]
        return side_by_side(panels, legend=True, background=config.background)
    finally:
        if own:
            renderer.close()
