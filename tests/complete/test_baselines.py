"""The baselines of the paper's Table 1: screened Poisson reconstruction of the fused input, and the
network on independent blocks without context (3D-EPN-style), on constructed cases with known
answers, and both end to end through sc-predict and sc-eval."""
import importlib.util
import json
import math
import sys

import numpy as np
import pytest

from complete.cli.evaluate import main as eval_main
from complete.cli.predict import main as predict_main
from complete.data.format import key
from complete.data.splits import level_grid
from complete.evaluation.baselines import (BLOCK_VOXELS, block_starts, complete_blockwise, oriented_points,
                                           poisson_depth, poisson_reconstruct, poisson_tdf)
from complete.evaluation.methods import METHODS, MethodOptions
from complete.evaluation.metrics import input_tdf
from reconstruct.distance import mesh_tdf
from tests.conftest import REPO

#: Poisson's surface on the box's flat faces, voxels from the true surface (measured 0.05: Open3D's
#: screened Poisson at octree cells of 0.6 voxels fits a plane of samples almost exactly).
FACE_TDF = 0.25
#: Over the filled hole: the lid Poisson spans across an 8 x 8 voxel hole sags towards the box
#: (measured 0.17 voxels at most from the true face).
HOLE_TDF = 0.5

# -- Poisson -----------------------------------------------------------------------------------------
BOX = (np.array([6.0, 10.0, 6.0]), np.array([26.0, 18.0, 26.0]))  # voxels, in a 32^3 grid
HOLE_HALF_WIDTH = 4  # voxels: a square hole in the box's top face


def _box_sdf(shape=(32, 32, 32)):
    """Exact signed distance (voxels, positive outside) to :data:`BOX` at every voxel centre, and
    each centre's offset from the box's faces, (X, Y, Z, 3)."""
    lo, hi = BOX
    p = np.moveaxis(np.indices(shape).astype(float), 0, -1)
    q = np.abs(p - (lo + hi) / 2) - (hi - lo) / 2
    return np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(-1), 0), q


@pytest.fixture(scope="module")
def holed_box():
    """A box fused as a perfect sensor would (the exact TSDF, truncated at 3 voxels, known outside
    and in the band behind the surface) except for a square hole in its top face, which the input
    never observed; as the level-0 members of a shard, and the box's signed distance."""
    sdf, q = _box_sdf()
    p = np.indices(sdf.shape)
    hole = (np.abs(p[0] - 16) < HOLE_HALF_WIDTH) & (np.abs(p[2] - 16) < HOLE_HALF_WIDTH) & (p[1] > 14)
    arrays = {key(0, "input_tsdf"): np.clip(sdf, -3, 3).astype(np.float16), key(0, "known"): (sdf > -3) & ~hole,
              key(0, "voxel_size"): np.float64(0.05), key(0, "origin"): np.array([1.0, -0.5, 2.0])}
    return arrays, sdf, q, hole


def test_poisson_depth_gives_octree_cells_of_at_most_a_voxel():
    for extent in (18, 159, 176, 600, 1480):
        depth = poisson_depth(extent)
        cell = 1.1 * extent / 2 ** depth  # the octree's cube is 1.1 times the samples' bounding cube
        assert 0.5 < cell <= 1.0, (extent, depth, cell)


def test_fused_normals_point_into_free_space(holed_box):
    from viz.mesh import extract_mesh

    arrays, sdf, _, _ = holed_box
    grid = level_grid(arrays)
    fused = extract_mesh(grid)
    points, normals = oriented_points(grid.world_to_voxel(fused.vertices), fused.faces)
    ahead = np.rint(points + 1.5 * normals).astype(int)
    assert len(points) > 1000 and (sdf[tuple(ahead.T)] > 0).mean() > 0.99


def test_poisson_closes_the_hole_and_lies_on_the_true_surface(holed_box):
    arrays, sdf, q, hole = holed_box
    grid = level_grid(arrays)
    tdf, info = poisson_tdf(grid, trim=0.0, threads=1)
    assert info["depth"] == 5 and tdf.shape == grid.shape and tdf.dtype == np.float32
    on = np.abs(sdf) < 0.5  # voxel centres within half a voxel of the true surface
    faces = on & ~hole & ((np.abs(q) < 3).sum(-1) < 2)  # away from the edges, which Poisson rounds
    assert tdf[faces].max() < FACE_TDF
    assert np.all(input_tdf(grid.tsdf, grid.known)[on & hole] == 3)  # the input has a hole there...
    assert tdf[on & hole].max() < HOLE_TDF  # ...which Poisson closes
    assert tdf[np.abs(sdf) > 3.5].min() == 3  # and nothing else: truncated far from the box


def test_the_density_trim_drops_the_lowest_density_vertices_here_the_lid(holed_box):
    arrays, sdf, _, hole = holed_box
    grid = level_grid(arrays)
    from viz.mesh import extract_mesh

    fused = extract_mesh(grid)
    surface = poisson_reconstruct(*oriented_points(grid.world_to_voxel(fused.vertices), fused.faces), depth=5,
                                  threads=1)
    kept = surface.trimmed(0.05)
    assert len(kept.vertices) < len(surface.vertices)
    assert len(kept.vertices) == pytest.approx(0.95 * len(surface.vertices), abs=0.01 * len(surface.vertices))
    threshold = np.quantile(surface.densities, 0.05)
    assert kept.densities.min() >= threshold
    assert np.all(kept.faces < len(kept.vertices))
    # the vertices farthest from any sample are the least dense: the lid over the hole goes first
    on_hole = (np.abs(sdf) < 0.5) & hole
    untrimmed = mesh_tdf(surface.vertices, surface.faces, grid.shape)
    trimmed = mesh_tdf(kept.vertices, kept.faces, grid.shape)
    assert trimmed[on_hole].mean() > untrimmed[on_hole].mean() + 1
    # the clip keeps what lies in the bounds
    half = surface.trimmed(0.0, np.array([[-1, -1, -1], [16, 40, 40]]))
    assert 0 < len(half.vertices) < len(surface.vertices) and half.vertices[:, 0].max() <= 16
    with pytest.raises(ValueError, match="quantile"):
        surface.trimmed(1.0)


def test_the_poisson_method_on_a_shard(holed_box):
    arrays, _, _, _ = holed_box
    pred = METHODS["poisson"].make(MethodOptions())(arrays)
    assert pred.tdf.shape == pred.labels.shape == (32, 32, 32) and not pred.labels.any()  # no semantics
    assert pred.info["depth"] == 5 and pred.info["vertices"] < pred.info["poisson_vertices"]
    assert len(pred.mesh.faces) > 0 and not pred.mesh.labels.any()


# -- block-wise --------------------------------------------------------------------------------------
def _random_shard(shape, levels=3, seed=0):
    """Random input volumes of ``levels`` levels (each half the finer one, rounded up)."""
    rng = np.random.default_rng(seed)
    arrays = {}
    for lv in range(levels):
        s = tuple(math.ceil(n / 2 ** lv) for n in shape)
        arrays[key(lv, "input_tsdf")] = rng.uniform(-3, 3, s).astype(np.float16)
        arrays[key(lv, "known")] = rng.random(s) < 0.7
        arrays[key(lv, "voxel_size")] = np.float64(0.047 * 2 ** lv)
        arrays[key(lv, "origin")] = np.full(3, 0.047 * (2 ** lv - 1) / 2)
    return arrays


@pytest.fixture(scope="module")
def model(random_weights):
    from complete.network.hierarchy import ScanComplete

    return ScanComplete.load(random_weights, numerics="fp32")


def test_block_starts_tile_the_grid():
    starts = block_starts((70, 64, 33), BLOCK_VOXELS)
    assert len(starts) == 3 * 1 * 2 and (64, 0, 32) in starts and (0, 0, 0) in starts


def test_a_block_completes_without_the_scene_around_it(model):
    block = (16, 32, 16)
    shape = (24, 40, 20)  # not whole blocks: the last ones overhang
    arrays = _random_shard(shape)
    tdf, labels, info = complete_blockwise(model, arrays, block)
    assert tdf.shape == labels.shape == shape and info["blocks"] == 8 and info["block_voxels"] == list(block)
    assert 0 <= tdf.min() and tdf.max() <= 3 and labels.dtype == np.uint8
    # change every level's scan outside the first block
    changed = _random_shard(shape, seed=1)
    for lv in range(3):
        inside = tuple(slice(0, b // 2 ** lv) for b in block)
        for name in ("input_tsdf", "known"):
            changed[key(lv, name)][inside] = arrays[key(lv, name)][inside]
    tdf2, labels2, _ = complete_blockwise(model, changed, block)
    first = tuple(slice(0, b) for b in block)
    np.testing.assert_array_equal(tdf2[first], tdf[first])
    np.testing.assert_array_equal(labels2[first], labels[first])
    assert not np.array_equal(tdf2, tdf)  # the rest did change
    # ...whereas the whole-scene completion inside that block reads the scan around it
    from complete.data.format import encode_levels

    def whole(a):
        return model.complete_levels(encode_levels(a, range(3)))[0].tdf
    assert not np.allclose(whole(changed)[first], whole(arrays)[first])


def test_blockwise_keeps_the_grids_shape_with_the_paper_block(model):
    shape = (36, 50, 20)  # 2 x 1 x 1 blocks of 32 x 64 x 32, overhanging on every axis
    tdf, labels, info = complete_blockwise(model, _random_shard(shape))
    assert tdf.shape == labels.shape == shape and info["blocks"] == 2 and info["block_voxels"] == [32, 64, 32]
    assert len(info["level_seconds"]) == 3


def test_a_block_must_halve_into_cells_at_every_level(model):
    with pytest.raises(ValueError, match="multiple of 8"):
        complete_blockwise(model, _random_shard((16, 16, 16)), (12, 16, 16))


# -- end to end --------------------------------------------------------------------------------------
def _stub_complete_levels(self, scans, tiling=None, progress=None):
    """A stub network (declared as such; the real one is tested above on small volumes): each level's
    output is its input read as a TDF, so that tiled blocks must give back the input exactly."""
    from complete.data.format import TRUNCATION
    from complete.network.hierarchy import LevelResult

    return [LevelResult(input_tdf(scan[0] * TRUNCATION, scan[1] > 0.5), np.zeros(scan.shape[1:], np.uint8), 0.0)
            for scan in scans[: self.levels]]


@pytest.mark.parametrize("method", ["poisson", "blockwise"])
def test_the_baselines_end_to_end(method, split, random_weights, tmp_path, monkeypatch, capsys):
    if method == "blockwise":
        monkeypatch.setattr("complete.network.hierarchy.ScanComplete.complete_levels", _stub_complete_levels)
    pred = tmp_path / method
    argv = ["--split-dir", str(split.root), "--out-dir", str(pred), "--method", method]
    if method == "blockwise":
        argv += ["--weights", str(random_weights)]
    assert predict_main(argv) == 0
    record = json.loads((pred / "prediction.json").read_text())
    assert record["method"] == method and len(record["scenes"]) == 2
    for scene in record["scenes"].values():
        assert scene["seconds"] > 0 and scene["mesh_faces"] > 0
        assert scene["depth"] == 7 if method == "poisson" else scene["blocks"] == 3 * 2 * 3  # 80 x 72-80 x 80
    capsys.readouterr()
    assert eval_main(["--pred", str(pred), "--split-dir", str(split.root)]) == 0
    assert capsys.readouterr().err.startswith(f"sc-eval: {method} on 2 scenes")
    report = json.loads((pred / "eval.json").read_text())
    l1 = report["l1"]
    if method == "poisson":
        assert report["semantics"]["vis"]["class_avg_accuracy"] == 0  # the empty label everywhere
        assert l1["prediction"]["unknown"] < l1["input"]["unknown"]  # it completes something
    else:  # the stub's blocks tiled back are the input, every voxel of it
        assert l1["prediction"] == pytest.approx(l1["input"], rel=1e-6)
    assert f"| {method} |" in (pred / "eval.md").read_text()


def _benchmark(name, monkeypatch):
    """The script benchmarks/NAME.py as a module (registered while the test runs: dataclasses
    look their module up)."""
    spec = importlib.util.spec_from_file_location(name, REPO / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, name, module)
    spec.loader.exec_module(module)
    return module


def test_the_seams_figure(split, random_weights, tmp_path, monkeypatch, offscreen):
    """benchmarks/figure_seams.py on a fixture scene, with the stub network (fast; the script was
    also run by hand with the random weights themselves)."""
    monkeypatch.setattr("complete.network.hierarchy.ScanComplete.complete_levels", _stub_complete_levels)
    figure = _benchmark("figure_seams", monkeypatch)
    out = tmp_path / "seams.png"
    assert figure.main(["--weights", str(random_weights), "--split-dir", str(split.root), "--out", str(out)]) == 0
    from PIL import Image

    image = np.asarray(Image.open(out).convert("RGB"))
    record = json.loads(out.with_suffix(".json").read_text())
    assert record["rendered"] and record["blocks"] == 18 and set(record["seconds"]) == {"ours", "blockwise"}
    assert record["weights"] == str(random_weights) and record["split"] == "train"
    assert np.all(image == figure.GRID_COLOR, axis=-1).sum() > 1000  # the block grid, on slices and renders
    assert image.shape[0] > 2 * 80 * figure.PIXELS_PER_VOXEL  # a slice row and a render row below it


def test_paper_tables_rows_have_the_headers_cells(monkeypatch):
    """benchmarks/paper_tables.py's L1 tables: a measured row, a row with the paper's figures
    beside it, and a variant not trained yet (whose note goes in its name: Markdown shows no cell
    past the header's last) all have the header's number of cells."""
    tables = _benchmark("paper_tables", monkeypatch)
    measured = {"l1": {"prediction": {"entire": 0.3, "predicted_surface": 0.5, "target_surface": 0.6, "unknown": 0.4}}}
    paper = {"ours": {"entire": 0.182}}
    lines = tables.l1_table([("ours", measured, ""), ("1 level", None, "(`make ablations`)")], paper)
    cells = [line.count("|") for line in lines]
    assert len(lines) == 5 and len(set(cells)) == 1, lines
    assert lines[2].startswith("| ours | 0.300 | 0.500 | 0.600 | 0.400 |")
    assert lines[3].startswith("| *paper (SUNCG): ours* | 0.182 | —")
    assert lines[4].startswith("| 1 level (not run: `make ablations`) | —")
