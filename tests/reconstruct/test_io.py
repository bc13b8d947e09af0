"""Grid files: a round trip, and files that are not grids; outputs written together or not at all."""
import os

import numpy as np
import pytest

from reconstruct.grid_files import load_grid, save_grid
from reconstruct.runtime.errors import InputError
from reconstruct.runtime.outputs import write_npz
from reconstruct.types import VoxelGrid


def _grid():
    rng = np.random.default_rng(0)
    tsdf = rng.uniform(-3, 3, (4, 5, 6)).astype(np.float32)
    a = np.radians(25)
    axes = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    return VoxelGrid(tsdf, tsdf > 0, 0.05, np.array([1.0, 2.0, 3.0]), axes,
                     rng.integers(0, 256, (4, 5, 6, 3)).astype(np.uint8), np.ones((4, 5, 6), np.float32))


def test_a_saved_grid_loads_back(tmp_path):
    grid = _grid()
    loaded = load_grid(save_grid(grid, tmp_path / "g.npz"))
    for name in ("tsdf", "known", "color", "weight"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(grid, name))
    np.testing.assert_allclose(loaded.world_from_grid, grid.world_from_grid, atol=1e-12)


def test_a_file_whose_arrays_disagree_is_an_input_error(tmp_path):
    grid = _grid()
    path = write_npz({"input_tsdf": grid.tsdf, "known": grid.known[:2], "voxel_size": np.float64(0.05),
                      "world_from_grid": grid.world_from_grid}, tmp_path / "bad.npz")
    with pytest.raises(InputError, match="bad.npz: not a consistent grid"):
        load_grid(path)


def test_outputs_appear_together_or_not_at_all(tmp_path):
    from reconstruct.runtime.outputs import make_output_folder, outputs_together, write_json

    with pytest.raises(RuntimeError, match="stopped"):
        with outputs_together():
            grids = make_output_folder(tmp_path / "run" / "grids")
            save_grid(_grid(), grids / "level0.npz")
            write_json({"a": 1}, tmp_path / "run.json")
            pid = os.getpid()  # both written, under their temporary names
            assert sorted(p.name for p in tmp_path.rglob("*") if p.is_file()) == [
                f".level0.npz.partial-{pid}.npz", f".run.json.partial-{pid}.json"]
            raise RuntimeError("stopped")
    assert list(tmp_path.iterdir()) == []  # no files, no temporary files, no folders it created
    with outputs_together():
        save_grid(_grid(), make_output_folder(tmp_path / "grids") / "level0.npz")
        write_json({"a": 1}, tmp_path / "run.json")
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["grids", "level0.npz", "run.json"]


def test_a_full_disk_is_an_input_error_that_leaves_no_file(tmp_path, monkeypatch):
    import errno

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(np.lib.format, "write_array", full)  # what write_npz writes each array with
    with pytest.raises(InputError, match=r"g.npz: cannot write it \(No space left on device\)"):
        save_grid(_grid(), tmp_path / "g.npz")
    assert list(tmp_path.iterdir()) == []


def test_npz_files_are_a_function_of_their_arrays(tmp_path, monkeypatch):
    """The same arrays make the same bytes whenever they are written (shards made on a cluster are
    those made here), and np.load reads them back."""
    import time

    arrays = {"tsdf": np.linspace(-3, 3, 60, dtype=np.float16).reshape(3, 4, 5), "meta": np.array('{"a": 1}'),
              "known": np.eye(3, dtype=bool)}
    write_npz(arrays, tmp_path / "a.npz")
    later = time.time() + 86400 * 400
    monkeypatch.setattr(time, "time", lambda: later)
    monkeypatch.setattr(time, "localtime", lambda *a: time.gmtime(later))
    write_npz(arrays, tmp_path / "b.npz")
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()
    with np.load(tmp_path / "b.npz") as back:
        assert sorted(back.files) == sorted(arrays)
        for name, value in arrays.items():
            np.testing.assert_array_equal(back[name], value)
