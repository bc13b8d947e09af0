"""The memory estimate and the checks of memory and disk before fusion."""
import numpy as np
import pytest

from complete.cli.reconstruct import main
from complete.pipeline import Pipeline, PipelineConfig
from reconstruct import resources
from reconstruct.fusion import FusionConfig, TSDFFusion
from reconstruct.resources import available_memory, estimate_memory, grid_shape
from reconstruct.runtime.errors import InputError

#: The estimated grid covers the exported one: the survey's 24 frames see nearly all of a room,
#: and its padding and rounding are the export's. It may be larger by a few coarsest voxels a side.
SHAPE_SLACK_VOXELS = 16


def test_an_oversized_run_is_refused_before_any_frame_is_fused(hololens_dir, tmp_path, capsys, monkeypatch):
    """The issue's example: 0.5 cm voxels on a 10 m room, on a machine with 16 GB available."""
    fine = []
    init = TSDFFusion.__init__

    def record(self, config=None, *args, **kwargs):
        fine.append(config is not None and config.voxel_size == 0.005)
        init(self, config, *args, **kwargs)

    monkeypatch.setattr(TSDFFusion, "__init__", record)
    monkeypatch.setattr(resources, "available_memory", lambda: (16 * 2 ** 30, "a 16 GB test machine"))
    out = tmp_path / "room.ply"
    assert main(["--rgbd", str(hololens_dir), "--out", str(out), "--voxel-size", "0.005", "--no-complete",
                 "--save-grids", str(tmp_path / "grids")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("sc-reconstruct: error: this run needs about "), err
    assert "of memory" in err[0] and "more than the 12.8 GB it may use (80% of 16.0 GB available" in err[0]
    assert "use a larger --voxel-size (0.0" in err[0] and "a smaller --max-depth" in err[0]
    assert fine == [False]  # the survey's fusion (9.4 cm) only: no frame reached a 0.5 cm grid
    assert list(tmp_path.iterdir()) == []


def test_the_voxel_size_it_suggests_fits():
    config = FusionConfig(voxel_size=0.005)
    extent, area = np.array([9.7, 3.1, 10.6]), 12.0  # the HoloLens room, as its survey sees it

    def at(voxel):
        return estimate_memory(FusionConfig(voxel_size=voxel), extent, area, grids=True)

    limit = 2 ** 30
    with pytest.raises(InputError, match="m fits") as err:
        resources.check_memory(at, config.voxel_size, config.max_depth, (int(limit / resources.MEMORY_SHARE), "test"))
    fits = float(str(err.value).split("--voxel-size (")[1].split(" m fits")[0])
    assert at(fits).total <= limit < at(fits / 1.06).total


def test_the_estimated_grid_is_the_exported_grid():
    from reconstruct.synthetic import demo_frames

    frames = demo_frames()[::2]
    pipeline = Pipeline(PipelineConfig(fusion=FusionConfig(voxel_size=0.1), progress=False))
    surveys = []
    result = pipeline.run(frames, before_fusion=lambda survey, estimate: surveys.append((survey, estimate)))
    survey, estimate = surveys[0]
    exported = np.array(result.grids.finest.shape)
    assert np.all(exported <= np.array(estimate.grid_shape) + SHAPE_SLACK_VOXELS), (estimate.grid_shape, exported)
    assert np.all(np.array(estimate.grid_shape) <= exported + SHAPE_SLACK_VOXELS), (estimate.grid_shape, exported)
    assert estimate.grids > 16 * exported.prod() * 0.5 and estimate.completion == 0
    assert grid_shape(pipeline.config.fusion, survey.extent_m) == estimate.grid_shape


def test_completion_is_counted_when_a_completer_runs():
    config = FusionConfig(voxel_size=0.05)
    with_completion = estimate_memory(config, [4, 3, 4], 20.0, grids=True, completion=True)
    shape = grid_shape(config, [4, 3, 4])
    assert with_completion.completion == int(np.prod(shape)) * resources.COMPLETION_BYTES_PER_VOXEL
    assert estimate_memory(config, [4, 3, 4], 20.0, grids=False).grids == 0  # a mesh-only run exports none


def test_available_memory_takes_the_lower_of_meminfo_and_the_cgroup(tmp_path):
    (tmp_path / "proc/self").mkdir(parents=True)
    (tmp_path / "proc/meminfo").write_text("MemTotal: 16000000 kB\nMemAvailable:    8000000 kB\n")
    assert available_memory(tmp_path) == (8000000 * 1024, "MemAvailable in /proc/meminfo")
    (tmp_path / "proc/self/cgroup").write_text("0::/user.slice/job\n")
    group = tmp_path / "sys/fs/cgroup/user.slice/job"
    group.mkdir(parents=True)
    (group / "memory.max").write_text("max\n")
    (group / "memory.current").write_text("1000\n")
    assert available_memory(tmp_path)[0] == 8000000 * 1024  # no limit
    (group / "memory.max").write_text(f"{2 ** 30}\n")
    assert available_memory(tmp_path) == (2 ** 30 - 1000, "the cgroup limit in /sys/fs/cgroup/user.slice/job/memory.max")


def test_available_memory_here():
    room = available_memory()
    if room is None:
        pytest.skip("no /proc/meminfo here")
    assert room[0] > 0
