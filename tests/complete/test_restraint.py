"""Where a completion may add surface (complete.restraint), on a floor with exact geometry: the
floor's level, the band behind observed surfaces, the confidence, and the mesh that follows them."""
import numpy as np
import pytest

from complete.restraint import (RestraintConfig, behind_observed, behind_walls, floor_level, restrain,
                                sure_cells, surface_confidence)
from complete.types import CompletionResult, LevelPrediction
from reconstruct.runtime.errors import InputError
from reconstruct.types import VoxelGrid

SHAPE = (24, 16, 24)
FLOOR = 6  # the y index of the floor's top


def floor_grid(known_from: int = FLOOR - 3) -> VoxelGrid:
    """A floor at y index FLOOR seen from above: the TSDF is y - FLOOR (voxels), truncated at 3,
    observed from ``known_from`` up (the band behind the surface included); unknown below."""
    y = np.arange(SHAPE[1], dtype=np.float32)[None, :, None]
    tsdf = np.broadcast_to(np.clip(y - FLOOR, -3, 3), SHAPE).astype(np.float32).copy()
    known = np.broadcast_to(y >= known_from, SHAPE).copy()
    tsdf[~known] = -3.0
    return VoxelGrid(tsdf, known, 0.05, np.zeros(3))


def slab_completion(grid: VoxelGrid, underside: int = FLOOR - 3) -> CompletionResult:
    """A completion that predicts the floor and the underside of its slab at ``underside``
    (what the paper's targets teach): TDF to the nearer of the two planes."""
    y = np.arange(SHAPE[1], dtype=np.float32)[None, :, None]
    tdf = np.broadcast_to(np.minimum(np.minimum(np.abs(y - FLOOR), np.abs(y - underside)), 3.0), SHAPE)
    tdf = tdf.astype(np.float32).copy()
    labels = np.where(tdf < 1.5, 2, 0).astype(np.uint8)
    return CompletionResult(tdf, labels, grid)


def test_floor_level_is_the_lowest_large_upward_surface():
    grid = floor_grid()
    assert floor_level(grid) == FLOOR
    # a table top at y = 12 over a quarter of the room is upward-facing too, but higher
    tsdf, known = grid.tsdf.copy(), grid.known.copy()
    tsdf[:12, 12, :12] = 0.0
    tsdf[:12, 13:, :12] = np.arange(1, SHAPE[1] - 12)[None, :, None].clip(max=3)
    assert floor_level(VoxelGrid(tsdf, known, 0.05, np.zeros(3))) == FLOOR
    assert floor_level(VoxelGrid(np.full(SHAPE, -3, np.float32), np.zeros(SHAPE, bool), 0.05, np.zeros(3))) is None


def test_behind_observed_is_the_band_under_the_floor():
    band = behind_observed(floor_grid(), 4)
    ys = np.flatnonzero(band.any(axis=(0, 2)))
    assert list(ys) == [FLOOR - 4, FLOOR - 3, FLOOR - 2, FLOOR - 1]
    assert band[:, FLOOR - 4: FLOOR].all()
    assert not behind_observed(floor_grid(), 0).any()


def wall_grid(wall: int = 12, height: int = SHAPE[1]) -> VoxelGrid:
    """A wall at x index ``wall`` seen from x < wall over the lowest ``height`` voxels (above them,
    open space seen through); unknown behind it."""
    x = np.arange(SHAPE[0], dtype=np.float32)[:, None, None]
    tsdf = np.broadcast_to(np.clip(wall - x, -3, 3), SHAPE).astype(np.float32).copy()
    known = np.broadcast_to(x <= wall + 2, SHAPE).copy()
    tsdf[:, height:] = 3.0
    known[:, height:] = True
    tsdf[~known] = -3.0
    return VoxelGrid(tsdf, known, 0.05, np.zeros(3))


def test_nothing_at_any_depth_behind_an_observed_wall():
    behind = behind_walls(wall_grid(), 0.8)  # 16 voxels of 5 cm: the wall is just tall enough
    assert behind[13:].all() and not behind[:13].any()
    assert not behind_walls(wall_grid(height=10), 0.8).any()  # 50 cm observed: not a wall
    assert not behind_walls(wall_grid(), 0.85).any()


def test_confidence_is_the_sharpness_of_both_levels_per_cell():
    grid = floor_grid()
    result = slab_completion(grid)
    fine = surface_confidence(result)
    # FLOOR is even: the cell of y = FLOOR, FLOOR + 1 holds the floor (TDF 0), the next one reads 2 at best
    assert fine[0, FLOOR, 0] == pytest.approx(1.0) and fine[0, FLOOR + 1, 0] == pytest.approx(1.0)
    assert fine[0, FLOOR + 2, 0] == 0.0
    # one voxel group that hedges (TDF 1.2 on every odd x) leaves the floor's confidence whole: no lattice
    hedged = result.tdf.copy()
    hedged[1::2, FLOOR] = 1.2
    patchy = surface_confidence(CompletionResult(hedged, result.labels, grid))
    assert np.array_equal(patchy[:, FLOOR], fine[:, FLOOR])
    coarse_grid = VoxelGrid(np.zeros((12, 8, 12), np.float32), np.ones((12, 8, 12), bool), 0.1, np.zeros(3))
    unsure = LevelPrediction(np.full((12, 8, 12), 1.2, np.float32), np.zeros((12, 8, 12), np.uint8), coarse_grid)
    both = surface_confidence(CompletionResult(result.tdf, result.labels, grid,
                                               levels=(LevelPrediction(result.tdf, result.labels, grid), unsure)))
    assert both.max() == pytest.approx(1 - 1.2 / 1.5, abs=1e-6)  # the coarser level's doubt caps it
    # a confidence that wavers from cell to cell about the threshold keeps the surface whole, not every other cell
    wavering = result.tdf.copy()
    wavering[np.arange(SHAPE[0]) % 4 < 2, FLOOR] = 0.6  # every other cell along x reads 0.6 at best
    raw = surface_confidence(CompletionResult(wavering, result.labels, grid))[:, FLOOR, 4]
    assert (raw >= 0.8).any() and (raw < 0.8).any()
    assert sure_cells(surface_confidence(CompletionResult(wavering, result.labels, grid)), 0.8)[2:-2, FLOOR, 2:-2].all()


def test_restrain_bars_below_the_floor_and_keeps_observed_space():
    grid = floor_grid()
    result = restrain(slab_completion(grid), RestraintConfig(behind_voxels=0, min_confidence=0.0))
    assert not result.allowed[:, : FLOOR - 1].any()
    assert result.allowed[:, FLOOR - 1:].all()
    assert result.confidence is not None and result.confidence.shape == SHAPE
    off = restrain(slab_completion(grid), RestraintConfig(below_floor=False, behind_voxels=0, min_confidence=0.0))
    assert off.allowed.all()
    sure = restrain(slab_completion(grid), RestraintConfig(below_floor=False, behind_voxels=0, min_confidence=0.5))
    assert np.array_equal(sure.allowed, sure_cells(sure.confidence, 0.5)) and not sure.allowed.all()
    assert np.array_equal(sure.unsure, ~sure.allowed)  # what the confidence rule alone bars
    both = restrain(slab_completion(grid), RestraintConfig(behind_voxels=0, min_confidence=0.5))
    assert not both.unsure[:, : FLOOR - 1].any()  # below the floor is barred by a hard rule
    assert np.array_equal(both.unsure, result.allowed & ~sure_cells(both.confidence, 0.5))
    assert result.unsure is None  # no confidence rule, nothing unsure


@pytest.mark.parametrize("bad", [dict(min_confidence=1.5), dict(behind_voxels=-1), dict(floor_margin=-1.0),
                                 dict(wall_height=-0.5)])
def test_bad_restraint_settings_fail(bad):
    with pytest.raises(InputError):
        RestraintConfig(**bad)


def test_the_mesh_has_no_slab_underside_once_restrained():
    from complete.meshing import extract_completion_mesh
    from viz.mesh import MeshConfig

    grid = floor_grid(known_from=FLOOR - 1)  # observed down to just behind the floor: the slab's underside is not
    config = MeshConfig(min_component_faces=0)
    free = extract_completion_mesh(restrain(slab_completion(grid), RestraintConfig(below_floor=False, behind_voxels=0,
                                                                                   min_confidence=0.0)), mesh=config)
    below = free.vertices[:, 1] < (FLOOR - 1.5) * grid.voxel_size
    assert below.any() and not free.observed[below].any()  # the completion meshes a second floor under the first
    kept = extract_completion_mesh(restrain(slab_completion(grid), RestraintConfig(min_confidence=0.0)), mesh=config)
    assert len(kept.faces) and not (kept.vertices[:, 1] < (FLOOR - 1.5) * grid.voxel_size).any()
    assert kept.observed.all()  # the observed floor stays, whole
    assert len(kept.faces) >= 0.9 * (SHAPE[0] - 1) * (SHAPE[2] - 1) * 2


def test_the_default_threshold_is_the_one_chosen_on_validation_data():
    """RestraintConfig's default min_confidence is what benchmarks/restraint.py chose for the shipped
    weights on the HoloLens room and the val split (its rule), and no test split took part."""
    import json
    from pathlib import Path

    import hashlib

    from tests.conftest import PACKAGE_WEIGHTS

    doc = json.loads((Path(__file__).resolve().parents[2] / "benchmarks" / "results" / "restraint.json").read_text())
    assert RestraintConfig().min_confidence == doc["chosen"]
    shipped = hashlib.sha256(b"".join((PACKAGE_WEIGHTS / f"level{lv}.safetensors").read_bytes() for lv in range(3)))
    assert doc["weights_sha256"] == shipped.hexdigest()  # measured with the weights that ship
    assert "test" not in Path(doc["split"]).name and set(doc["sets"]) >= {"HoloLens room"}
