"""A preview of one procedural scene: the complete scene, its partial scan and the semantic labels,
side by side (``sc-datagen --preview SEED --out preview.png``)."""
from __future__ import annotations

from pathlib import Path

from reconstruct.runtime.errors import InputError
from reconstruct.runtime.outputs import check_outputs


def preview(seed: int, out: Path, preset: str = "default", force: bool = False) -> Path:
    """Write ``out``: the complete scene, its partial scan and the semantic labels, side by side."""
    import numpy as np

    from viz.mesh import Mesh, MeshConfig, extract_mesh
    from viz.render import RenderConfig, Renderer, require_offscreen
    from viz.snapshot import side_by_side, write_png

    if out.suffix.lower() != ".png":
        raise InputError(f"{out}: --preview writes a PNG; expected a .png file name")
    check_outputs([out], force=force)
    require_offscreen()
    from complete.synth.pairs import data_config, make_pair

    pair = make_pair(seed, data_config(preset))
    scene = pair.scene
    # Vertex attributes from the triangles (every vertex belongs to one primitive of one object).
    colors = np.zeros((len(scene.vertices), 3), np.uint8)
    labels = np.zeros(len(scene.vertices), np.uint8)
    colors[scene.triangles.ravel()] = np.repeat((scene.albedo * 255 + 0.5).astype(np.uint8), 3, axis=0)
    labels[scene.triangles.ravel()] = np.repeat(scene.labels, 3)
    complete = Mesh(scene.vertices, scene.triangles, colors, labels)
    partial = extract_mesh(pair.grids.finest, MeshConfig(min_weight=1, min_component_faces=50))
    config = RenderConfig(size=(480, 400), view="top", ceiling_cut=scene.ceiling_height - 0.3)
    bounds = scene.bounds
    with Renderer() as renderer:
        panels = [("complete scene", renderer.render(complete, config, "rgb", bounds=bounds)),
                  (f"partial scan ({len(pair.scan)} frames)", renderer.render(partial, config, "rgb", bounds=bounds)),
                  ("semantic labels", renderer.render(complete, config, "semantic", bounds=bounds))]
    return write_png(side_by_side(panels, legend=True), out)
