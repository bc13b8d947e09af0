"""Camera poses estimated from the frames (``sc-reconstruct --poses estimate``) against the given ones.

On the real sequences in ``../shared/data``:

* **HoloLens room** (``hololens2_000``, 187 frames, every second frame of the recording: about
  16 cm and 8 degrees between frames): the trajectory of each method against the given poses,
  ATE (RMSE of the camera positions after the best rigid alignment, metres) and RPE (frame to
  frame: RMSE of the translation, metres; mean rotation, degrees); the frames tracked; seconds
  per frame; and the mesh fused with the estimated poses (aligned as for the ATE) against the mesh
  fused with the given ones, at 5 cm: accuracy, completeness, F-score. Beside the ATE, the ATE after
  a similarity alignment (one scale more) and that scale: how much of the error is a trajectory
  uniformly too short or too long.
* **Virtual handheld scans** of the first validation-split scenes (``sc-datagen --scan handheld``:
  walking loops through a room or a few, 12 cm between frames, the handheld sensor's noise,
  dropouts and flying pixels, exact poses): ATE, RPE and frames tracked.
* **TUM fr1/xyz pairs** (``tum_fr1xyz_pairs``, two pairs of consecutive 30 Hz frames): the relative
  pose of each pair against the motion-capture poses.

Methods: ``ours`` (:func:`reconstruct.tracking.estimate_trajectory`, the default
:class:`~reconstruct.tracking_config.TrackingConfig`; run 3 times on the HoloLens room, for the
spread of its ATE), ``ours, no pose graph`` (the chained registrations alone), ``ours, no span
edges`` (the pose graph without the span edges, ``TrackingConfig.span_edges``), ``ours, no
keypoints`` (without the ORB candidates and checks), and two anchors from Open3D: ``Open3D
odometry``, frame-to-frame legacy RGB-D odometry (hybrid term, from the identity), which is what
Open3D's reconstruction system (``make_fragments.py``) chains between consecutive frames before
its pose graphs; and ``Open3D dense SLAM``, its frame-to-model tracker (:func:`open3d_slam`; 2 cm
voxels and a 20 cm depth difference).

    .venv/bin/python benchmarks/poses.py

Writes benchmarks/results/poses.json and prints Markdown tables. Record the CPU (``lscpu``) with it.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
DATA = ROOT.parent / "shared" / "data"
OUT = ROOT / "benchmarks" / "results" / "poses.json"
THRESHOLD = 0.05
#: A trajectory off by more than this somewhere is not fused (its mesh would span a smeared, far larger box).
MAX_MESHED_ATE_M = 3.0
#: Runs of ``ours`` on the HoloLens room, for the spread of its ATE.
REPEATS = 3


def open3d_odometry(frames) -> np.ndarray:
    """The anchor: Open3D's legacy RGB-D odometry (hybrid) between consecutive frames, chained."""
    import open3d as o3d

    k = frames[0].intrinsics
    camera = o3d.camera.PinholeCameraIntrinsic(k.width, k.height, k.fx, k.fy, k.cx, k.cy)
    option = o3d.pipelines.odometry.OdometryOption()
    term = o3d.pipelines.odometry.RGBDOdometryJacobianFromHybridTerm()

    def image(frame):
        return o3d.geometry.RGBDImage.create_from_color_and_depth(
            o3d.geometry.Image(np.ascontiguousarray(frame.color)), o3d.geometry.Image(frame.depth), depth_scale=1.0,
            depth_trunc=4.0, convert_rgb_to_intensity=True)

    poses, previous = [np.eye(4)], None
    for frame in frames:
        current = image(frame)
        if previous is not None:
            ok, transform, _ = o3d.pipelines.odometry.compute_rgbd_odometry(
                current, previous, camera, np.eye(4), term, option)
            poses.append(poses[-1] @ (transform if ok else np.eye(4)))
        previous = current
    return np.stack(poses)


def open3d_slam(frames, voxel_size: float = 0.02, depth_diff: float = 0.2, depth_max: float = 4.0) -> np.ndarray:
    """The second anchor: Open3D's dense RGB-D SLAM (``open3d.t.pipelines.slam``, as its
    ``dense_slam.py`` example runs it): each frame tracked against a raycast of the TSDF model
    fused so far (frame-to-model, point-to-plane, multi-scale), then fused at that pose."""
    import open3d as o3d

    o3c = o3d.core
    k = frames[0].intrinsics
    intrinsic = o3c.Tensor(k.matrix, o3c.Dtype.Float64)
    device = o3c.Device("CPU:0")
    model = o3d.t.pipelines.slam.Model(voxel_size, 16, 40000, o3c.Tensor(np.eye(4)), device)
    current = o3d.t.pipelines.slam.Frame(k.height, k.width, intrinsic, device)
    raycast = o3d.t.pipelines.slam.Frame(k.height, k.width, intrinsic, device)
    pose, poses = np.eye(4), []
    for i, frame in enumerate(frames):
        current.set_data_from_image("depth", o3d.t.geometry.Image(o3c.Tensor(
            np.round(frame.depth * 1000).astype(np.uint16))))
        current.set_data_from_image("color", o3d.t.geometry.Image(o3c.Tensor(np.ascontiguousarray(frame.color))))
        if i > 0:
            try:
                pose = pose @ model.track_frame_to_model(current, raycast, 1000.0, depth_max,
                                                         depth_diff).transformation.numpy()
            except RuntimeError:  # too few correspondences: keep the last pose
                pass
        poses.append(pose.copy())
        model.update_frame_pose(i, o3c.Tensor(pose))
        model.integrate(current, 1000.0, depth_max, 8.0)
        model.synthesize_model_frame(raycast, 1000.0, 0.1, depth_max, 8.0, False)
    return np.stack(poses)


def similarity_ate(estimate: np.ndarray, reference: np.ndarray) -> tuple[float, float]:
    """(scale, ATE RMSE in metres) after the similarity alignment (Umeyama 1991: rotation,
    translation and one scale) of the camera positions of ``estimate`` onto ``reference``. Its
    rotation is the rigid alignment's; the scale is the least-squares one for that rotation."""
    from reconstruct.trajectory_metrics import align_rigid

    a, b = estimate[:, :3, 3], reference[:, :3, 3]
    ca, cb = a.mean(0), b.mean(0)
    turned = (a - ca) @ align_rigid(a, b)[:3, :3].T
    scale = float((turned * (b - cb)).sum() / ((a - ca) ** 2).sum())
    return scale, float(np.sqrt(((scale * turned + cb - b) ** 2).sum(1).mean()))


def fused_mesh(frames, poses):
    from complete.pipeline import Pipeline, PipelineConfig

    posed = [replace(f, pose=p) for f, p in zip(frames, poses)]
    mesh = Pipeline(PipelineConfig(completion=None, grids=False)).run(posed).mesh
    return np.asarray(mesh.vertices), np.asarray(mesh.faces)


def hololens(report: dict) -> None:
    from complete.evaluation.metrics import mesh_metrics
    from reconstruct.readers import load_frames
    from reconstruct.tracking import estimate_trajectory
    from reconstruct.tracking_config import TrackingConfig
    from reconstruct.trajectory_metrics import align_rigid, trajectory_errors

    seq = load_frames(DATA / "hololens2_000")
    frames = list(seq)
    given = seq.poses
    reference = fused_mesh(frames, given)
    rows = {}
    repeats = []
    for _ in range(REPEATS - 1):  # Open3D's ICP and RANSAC run on several threads: runs differ a little
        trajectory = estimate_trajectory(frames)
        repeats.append(trajectory_errors(trajectory.poses, given[trajectory.index])["ate_rmse_m"])
    for name, run in (("ours", lambda: estimate_trajectory(frames)),
                      ("ours, no pose graph", lambda: estimate_trajectory(frames, TrackingConfig(optimise=False))),
                      ("ours, no span edges", lambda: estimate_trajectory(frames, TrackingConfig(span_edges=()))),
                      ("ours, no keypoints", lambda: estimate_trajectory(frames, TrackingConfig(features=0))),
                      ("Open3D odometry", lambda: open3d_odometry(frames)),
                      ("Open3D dense SLAM", lambda: open3d_slam(frames))):
        t = time.perf_counter()
        out = run()
        seconds = time.perf_counter() - t
        poses, index = (out.poses, out.index) if hasattr(out, "poses") else (out, np.arange(len(frames)))
        errors = trajectory_errors(poses, given[index])
        errors["scale"], errors["ate_similarity_m"] = similarity_ate(poses, given[index])
        if name == "ours":
            errors["ate_runs_m"] = sorted(repeats + [errors["ate_rmse_m"]])
        metrics = {"accuracy": None, "completeness": None, "fscore": None}
        if errors["ate_max_m"] < MAX_MESHED_ATE_M:
            m = align_rigid(poses[:, :3, 3], given[index][:, :3, 3])
            mesh = fused_mesh([frames[i] for i in index], m @ poses)
            metrics = mesh_metrics(*mesh, *reference, THRESHOLD)
        rows[name] = {**errors, "tracked": int(len(index)), "of": len(frames),
                      "seconds_per_frame": round(seconds / len(frames), 3),
                      "mesh_accuracy_m": metrics["accuracy"], "mesh_completeness_m": metrics["completeness"],
                      "mesh_fscore": metrics["fscore"], **({"stats": out.stats} if hasattr(out, "stats") else {})}
        print(f"hololens {name}: {rows[name]}", file=sys.stderr)
    report["hololens2_000"] = rows


def virtual(report: dict, scenes: int) -> None:
    from complete.synth.datagen import scene_seed
    from complete.synth.scan import SCANS, scan_scene
    from complete.synth.scene import generate_scene
    from reconstruct.tracking import estimate_trajectory
    from reconstruct.trajectory_metrics import trajectory_errors

    config = replace(SCANS["handheld"], pose_noise_m=0.0, pose_noise_deg=0.0)  # the true poses are the reference
    rows = {}
    for index in range(scenes):
        seed = scene_seed(1, "val", index)
        scan = scan_scene(generate_scene(seed), config)
        frames = list(scan)
        t = time.perf_counter()
        trajectory = estimate_trajectory(frames)
        seconds = time.perf_counter() - t
        truth = np.stack([f.pose for f in frames])
        rows[f"val scene {index}"] = {**trajectory_errors(trajectory.poses, truth[trajectory.index]),
                                      "tracked": len(trajectory), "of": len(frames),
                                      "seconds_per_frame": round(seconds / len(frames), 3),
                                      "path_m": float(np.linalg.norm(np.diff(truth[:, :3, 3], axis=0), axis=1).sum())}
        print(f"virtual {index}: {rows[f'val scene {index}']}", file=sys.stderr)
    report["virtual_handheld"] = rows


def tum_pairs(report: dict) -> None:
    from reconstruct.readers import KINECT_DEFAULT, DecodeOptions, FrameRecord, decode_frame, tum_pose
    from reconstruct.tracking import estimate_trajectory
    from reconstruct.types import Intrinsics

    root = DATA / "tum_fr1xyz_pairs"
    rows = {}
    for case in ("case_1", "case_2"):
        folder = root / case
        poses = [tum_pose(np.loadtxt(folder / f"pose_{w}.txt").ravel()) for w in ("prev", "curr")]
        k = Intrinsics(*KINECT_DEFAULT, 640, 480)  # the K of kinect_params.txt
        options = DecodeOptions(k, depth_scale=5000.0)
        frames = [decode_frame(FrameRecord(folder / f"img_{w}.png", folder / f"dep_{w}.png", p), options)
                  for w, p in zip(("prev", "curr"), poses)]
        truth = np.linalg.inv(poses[0]) @ poses[1]
        for name, run in (("ours", lambda: estimate_trajectory(frames).poses),
                          ("Open3D odometry", lambda: open3d_odometry(frames))):
            est = run()
            relative = np.linalg.inv(est[0]) @ est[1]
            err = np.linalg.inv(truth) @ relative
            angle = np.degrees(np.arccos(np.clip((np.trace(err[:3, :3]) - 1) / 2, -1, 1)))
            rows.setdefault(name, {})[case] = {"translation_error_m": float(np.linalg.norm(err[:3, 3])),
                                               "rotation_error_deg": float(angle),
                                               "motion_m": float(np.linalg.norm(truth[:3, 3]))}
    report["tum_fr1xyz_pairs"] = rows


def _num(value) -> str:
    return "-" if value is None else f"{value:.3f}"


def markdown(report: dict) -> str:
    lines = ["| HoloLens room, 187 frames | ATE RMSE (m) | ATE max (m) | RPE (m) | RPE (deg) | tracked | s/frame | "
             "mesh acc. (m) | mesh compl. (m) | mesh F@5cm |", "|---|---|---|---|---|---|---|---|---|---|"]
    for name, r in report.get("hololens2_000", {}).items():
        lines.append(f"| {name} | {r['ate_rmse_m']:.3f} | {r['ate_max_m']:.3f} | {r['rpe_rmse_m']:.3f} | "
                     f"{r['rpe_mean_deg']:.2f} | {r['tracked']}/{r['of']} | {r['seconds_per_frame']:.2f} | "
                     f"{_num(r['mesh_accuracy_m'])} | {_num(r['mesh_completeness_m'])} | {_num(r['mesh_fscore'])} |")
    lines += ["", "| virtual handheld scan | ATE RMSE (m) | RPE (m) | RPE (deg) | tracked | path (m) |",
              "|---|---|---|---|---|---|"]
    for name, r in report.get("virtual_handheld", {}).items():
        lines.append(f"| {name} | {r['ate_rmse_m']:.3f} | {r['rpe_rmse_m']:.3f} | {r['rpe_mean_deg']:.2f} | "
                     f"{r['tracked']}/{r['of']} | {r['path_m']:.1f} |")
    lines += ["", "| TUM fr1/xyz pair | method | translation error (cm) | rotation error (deg) | motion (cm) |",
              "|---|---|---|---|---|"]
    for name, cases in report.get("tum_fr1xyz_pairs", {}).items():
        for case, r in cases.items():
            lines.append(f"| {case} | {name} | {100 * r['translation_error_m']:.2f} | {r['rotation_error_deg']:.2f} | "
                         f"{100 * r['motion_m']:.1f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--scenes", type=int, default=3, help="virtual handheld scans (val split scenes)")
    args = parser.parse_args(argv)
    if not DATA.is_dir():
        print(f"skipped: {DATA} is missing (the real sequences)", file=sys.stderr)
        return 0
    from complete.network.numerics import cpu_description

    report = {"machine": cpu_description()}
    tum_pairs(report)
    virtual(report, args.scenes)
    hololens(report)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print(markdown(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
