"""Camera poses tracked from the frames (reconstruct.tracking), on rendered sequences with exact poses."""
import shutil

import numpy as np
import pytest

from reconstruct.frame_warnings import FrameWarnings
from reconstruct.runtime.errors import InputError
from reconstruct.synthetic import RenderedSequence, demo_intrinsics, demo_room, look_at, orbit
from reconstruct.tracking import LOST, NO_DEPTH, _Tracker, estimate_trajectory
from reconstruct.tracking_config import TrackingConfig
from reconstruct.trajectory import read_trajectory
from reconstruct.trajectory_metrics import rotation_angle_deg, trajectory_errors
from tests.reconstruct.layouts import write_scan

#: A scan's ATE and RPE on exact rendered depth: millimetres (each pair registers to well under 1 cm).
ATE_TOLERANCE_M = 0.01


def inward(n: int = 32, turns: float = 0.5):
    """Cameras on a 1.2 m circle in the demo room, looking across it and down at the furniture
    (5.6 degrees and 12 cm between frames at the defaults)."""
    return orbit((2.0, 1.8), 1.2, 1.6, n, -1.0, 0.4, turns=turns)


@pytest.fixture(scope="module")
def sweep():
    seq = RenderedSequence(demo_room(), demo_intrinsics(160, 120), inward(), name="sweep")
    return [seq[i] for i in range(len(seq))]


@pytest.fixture(scope="module")
def tracked(sweep):
    return estimate_trajectory(sweep)


def test_the_estimated_trajectory_is_the_rendered_one(sweep, tracked):
    truth = np.stack([f.pose for f in sweep])
    errors = trajectory_errors(tracked.poses, truth[tracked.index])
    assert len(tracked) == len(sweep) and not tracked.dropped
    assert errors["ate_rmse_m"] < ATE_TOLERANCE_M and errors["rpe_rmse_m"] < ATE_TOLERANCE_M
    assert errors["rpe_mean_deg"] < 0.5
    assert tracked.source == "estimate" and sum(tracked.stats[k] for k in ("odometry_pairs", "feature_pairs", "global_pairs")) >= 30


def test_the_trajectory_starts_at_the_anchor(sweep):
    anchor = look_at((1.0, 1.0, 1.0), (2.0, 1.0, 1.0))
    trajectory = estimate_trajectory(sweep[:4], anchor=anchor)
    np.testing.assert_allclose(trajectory.poses[0], anchor, atol=1e-9)
    relative = np.linalg.inv(trajectory.poses[0]) @ trajectory.poses[3]
    truth = np.linalg.inv(sweep[0].pose) @ sweep[3].pose
    assert np.linalg.norm(relative[:3, 3] - truth[:3, 3]) < ATE_TOLERANCE_M


def test_a_frame_from_elsewhere_is_dropped_and_reported(sweep):
    stray = RenderedSequence(demo_room(), demo_intrinsics(160, 120), [look_at((1.0, 1.2, 0.8), (0.0, 0.6, 0.0))],
                             name="stray")[0]  # a corner that the sweep, 2 m away, never looks at
    frames = sweep[:8] + [stray] + sweep[8:12]
    warnings = FrameWarnings()
    trajectory = estimate_trajectory(frames, warnings=warnings)
    assert trajectory.dropped == (stray.name,)
    assert (LOST, 1, stray.name) in warnings.summary()
    assert stray.name not in trajectory.names and len(trajectory) == 12
    truth = np.stack([frames[i].pose for i in trajectory.index])
    assert trajectory_errors(trajectory.poses, truth)["ate_rmse_m"] < ATE_TOLERANCE_M


def test_a_frame_without_depth_is_dropped(sweep):
    blank = type(sweep[0])(sweep[0].color, np.zeros_like(sweep[0].depth), sweep[0].intrinsics, np.eye(4), name="blank")
    warnings = FrameWarnings()
    trajectory = estimate_trajectory(sweep[:3] + [blank] + sweep[3:5], warnings=warnings)
    assert trajectory.dropped == ("blank",) and [kind for kind, _, _ in warnings.summary()] == [NO_DEPTH]
    assert trajectory.stats["no_depth"] == 1 and trajectory.stats["lost"] == 0


def test_frames_that_cannot_be_tracked_fail_in_one_line(sweep):
    turns = np.radians(np.arange(6) * 60.0)  # each camera turned 60 degrees from the one before
    poses = [look_at((2.0, 1.5, 1.8), (2.0 + np.cos(a), 1.2, 1.8 + np.sin(a))) for a in turns]
    seq = RenderedSequence(demo_room(), demo_intrinsics(160, 120), poses, name="jumps")
    with pytest.raises(InputError, match=r"tracking failed: \d of 6 frames with depth could not be tracked"):
        estimate_trajectory([seq[i] for i in range(len(seq))], TrackingConfig(optimise=False))


def test_keypoint_ransac_recovers_a_motion_among_false_matches():
    rng = np.random.default_rng(3)
    motion = look_at((0.1, -0.05, 0.2), (1.0, 0.3, 2.0))
    a = rng.uniform(-1.5, 1.5, (80, 3)) + [0, 0, 3]
    b = a @ motion[:3, :3].T + motion[:3, 3] + rng.normal(0, 0.004, a.shape)
    b[:30] = rng.uniform(-1.5, 1.5, (30, 3)) + [0, 0, 3]  # 30 of 80 matches are wrong
    tracker = _Tracker(TrackingConfig(), demo_intrinsics(160, 120))
    found = tracker.feature_candidate((a, b), seed=0)
    np.testing.assert_allclose(found, motion, atol=0.01)
    assert tracker.agreement((a, b), found) == pytest.approx(50 / 80, abs=0.02)
    assert tracker.feature_candidate((a[:30], b[:30]), seed=0) is None  # no motion explains random matches


def test_a_fast_turn_over_a_bare_floor_is_held_by_keypoints(hololens_dir):
    """HoloLens frames 120-133: at the last but one the camera turns 19 degrees between frames and
    sees little but the floor, along which ICP slides; the floor's texture holds it."""
    from reconstruct.readers import load_frames

    seq = load_frames(hololens_dir)
    frames = [seq[i] for i in range(120, 134)]
    trajectory = estimate_trajectory(frames, TrackingConfig(optimise=False))
    assert len(trajectory) == 14
    given = seq.poses[120:134]
    step = np.linalg.inv(trajectory.poses[12]) @ trajectory.poses[13]
    error = np.linalg.inv(np.linalg.inv(given[12]) @ given[13]) @ step
    assert np.linalg.norm(error[:3, 3]) < 0.05 and rotation_angle_deg(error[:3, :3]) < 1.0


def test_the_fine_refinement_and_the_span_edges_bring_real_frames_closer(hololens_dir):
    """HoloLens frames 0-24 (16 cm and 8 degrees apart): refined at 2 cm, each pair is nearer its
    given relative pose than at the 5 cm of the frame-to-model registration; with the span edges
    to the frames 3 and 6 before, the pose graph averages the pairs' errors and the trajectory is
    nearer the given one than the chain of refined pairs."""
    from reconstruct.readers import load_frames

    seq = load_frames(hololens_dir)
    frames = [seq[i] for i in range(25)]
    errors = {}
    for name, config in (("coarse", TrackingConfig(fine_voxel_size=0.0)), ("fine", TrackingConfig(span_edges=())),
                         ("spans", TrackingConfig())):
        trajectory = estimate_trajectory(frames, config)
        errors[name] = trajectory_errors(trajectory.poses, seq.poses[trajectory.index])
        assert trajectory.stats["span_edges"] > 0 if name == "spans" else trajectory.stats["span_edges"] == 0
    assert errors["fine"]["rpe_rmse_m"] < 0.8 * errors["coarse"]["rpe_rmse_m"] and errors["fine"]["rpe_rmse_m"] < 0.02
    assert errors["spans"]["ate_rmse_m"] < 0.85 * errors["fine"]["ate_rmse_m"]


@pytest.mark.parametrize("layout, pose_files", [
    ("tum", ["groundtruth.txt"]), ("7scenes", ["*.pose.txt"]), ("scannet", ["pose"]), ("redwood", ["*.log"]),
    ("dvmvs", ["poses.txt"])])
def test_a_layout_without_its_pose_files_needs_estimate(tmp_path, sweep, layout, pose_files):
    from reconstruct.readers import load_frames

    root = write_scan(tmp_path, sweep[:4], layout)
    for pattern in pose_files:
        for path in root.glob(pattern):
            shutil.rmtree(path) if path.is_dir() else path.unlink()
    with pytest.raises(InputError, match="pass poses estimate") as error:
        load_frames(root)
    assert "pass --poses estimate" in error.value.message({"poses": "--poses"})  # as sc-reconstruct says it
    frames = load_frames(root, poses="estimate")
    assert len(frames) == 4 and not frames.has_poses
    np.testing.assert_array_equal(frames[1].pose, np.eye(4))


def test_the_pipeline_fuses_estimated_poses(tmp_path, sweep):
    from complete.pipeline import Pipeline, PipelineConfig
    from reconstruct.readers import load_frames

    root = write_scan(tmp_path, sweep[:12], "dvmvs")
    (root / "poses.txt").unlink()
    config = PipelineConfig(tracking=TrackingConfig(), completion=None, grids=False)
    result = Pipeline(config).run(load_frames(root, poses="estimate"))
    assert result.trajectory.source == "estimate" and result.frames == 12
    truth = np.stack([f.pose for f in sweep[:12]])
    assert trajectory_errors(result.trajectory.poses, truth)["ate_rmse_m"] < ATE_TOLERANCE_M
    assert result.stats()["poses"]["source"] == "estimate"
    with pytest.raises(InputError, match="has no camera pose in its layout; estimate the poses"):
        Pipeline(PipelineConfig(completion=None, grids=False)).run(load_frames(root, poses="estimate"))


def test_sc_reconstruct_saves_the_poses_it_fused(tmp_path, sweep, capsys):
    from complete.cli.reconstruct import main

    root = write_scan(tmp_path, sweep[:12], "dvmvs")
    out = tmp_path / "out"
    out.mkdir()
    assert main(["--rgbd", str(root), "--out", str(out / "m.ply"), "--no-complete", "--save-poses",
                 str(out / "given.txt")]) == 0
    given = read_trajectory(out / "given.txt")
    assert given.source == "file" and len(given) == 12 and given.names[0].endswith("depth/00000.png")
    np.testing.assert_allclose(given.poses, np.stack([f.pose for f in sweep[:12]]), atol=1e-6)

    (root / "poses.txt").unlink()
    assert main(["--rgbd", str(root), "--out", str(out / "n.ply"), "--no-complete"]) == 2
    assert "poses.txt: pose file is missing, so the frames have no camera poses; pass --poses estimate" in capsys.readouterr().err
    assert main(["--rgbd", str(root), "--out", str(out / "n.ply"), "--no-complete", "--poses", "estimate",
                 "--save-poses", str(out / "estimated.txt")]) == 0
    estimated = read_trajectory(out / "estimated.txt")
    assert estimated.source == "estimate" and estimated.names == given.names
    assert trajectory_errors(estimated.poses, given.poses)["ate_rmse_m"] < ATE_TOLERANCE_M
    assert sorted(p.name for p in out.iterdir()) == ["estimated.txt", "given.txt", "m.ply", "m.ply.json", "n.ply",
                                                      "n.ply.json"]
