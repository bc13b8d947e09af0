"""The poses a run fuses (reconstruct.trajectory): the Trajectory type and the --save-poses file."""
import numpy as np
import pytest

from reconstruct.runtime.errors import InputError
from reconstruct.synthetic import demo_intrinsics, orbit
from reconstruct.trajectory import Trajectory, read_trajectory, with_trajectory, write_trajectory
from reconstruct.types import RGBDFrame


def test_a_trajectory_file_reads_back(tmp_path):
    poses = np.stack(orbit((2.0, 1.8), 1.2, 1.6, 3, -1.0, 0.4, turns=0.5))
    trajectory = Trajectory(("a/0.png", "with space/1.png", "c/2.png"), poses, np.arange(3), "estimate",
                            ("lost.png",))
    path = write_trajectory(trajectory, tmp_path / "poses.txt")
    back = read_trajectory(path)
    assert back.names == trajectory.names and back.source == "estimate" and back.dropped == ("lost.png",)
    np.testing.assert_allclose(back.poses, poses, atol=1e-8)
    assert [p.name for p in tmp_path.iterdir()] == ["poses.txt"]


def test_a_line_without_16_numbers_is_refused_with_its_place(tmp_path):
    path = tmp_path / "poses.txt"
    path.write_text("# camera poses\nframe.png " + " ".join(["0"] * 15) + "\n")
    with pytest.raises(InputError, match=r"poses.txt:2: expected a frame name and 16 numbers"):
        read_trajectory(path)


def test_a_trajectory_needs_as_many_names_poses_and_indices():
    with pytest.raises(ValueError, match="as many names, poses and indices, got 2, 1, 2"):
        Trajectory(("a", "b"), np.eye(4)[None], np.arange(2))


def test_the_frames_of_a_trajectory_carry_its_poses():
    k = demo_intrinsics(8, 6)
    frames = [RGBDFrame(np.zeros((6, 8, 3), np.uint8), np.ones((6, 8), np.float32), k, np.eye(4), name=f"f{i}")
              for i in range(4)]
    poses = np.stack(orbit((2.0, 1.8), 1.2, 1.6, 2, -1.0, 0.4))
    kept = with_trajectory(frames, Trajectory(("f1", "f3"), poses, np.array([1, 3]), "estimate", ("f0", "f2")))
    assert [f.name for f in kept] == ["f1", "f3"]
    np.testing.assert_array_equal(np.stack([f.pose for f in kept]), poses)
    given = Trajectory.given(frames)
    assert len(given) == 4 and given.source == "file" and given.as_dict()["frames"] == 4
