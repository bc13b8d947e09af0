"""Writers of each supported dataset layout, for reader fixtures built from rendered frames."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from PIL import Image


def _depth_png(path: Path, depth_m: np.ndarray, scale: float):
    Image.fromarray(np.rint(depth_m * scale).astype(np.uint16)).save(path)


def _quat(rotation: np.ndarray) -> np.ndarray:
    """(qx, qy, qz, qw) of a rotation matrix."""
    m = rotation
    w = np.sqrt(max(0.0, 1 + m[0, 0] + m[1, 1] + m[2, 2])) / 2
    x = np.copysign(np.sqrt(max(0.0, 1 + m[0, 0] - m[1, 1] - m[2, 2])) / 2, m[2, 1] - m[1, 2])
    y = np.copysign(np.sqrt(max(0.0, 1 - m[0, 0] + m[1, 1] - m[2, 2])) / 2, m[0, 2] - m[2, 0])
    z = np.copysign(np.sqrt(max(0.0, 1 - m[0, 0] - m[1, 1] + m[2, 2])) / 2, m[1, 0] - m[0, 1])
    return np.array([x, y, z, w])


def write_tum(root: Path, frames, start: float = 1305031102.0, dt: float = 1 / 30):
    (root / "rgb").mkdir(parents=True)
    (root / "depth").mkdir()
    rgb, depth, gt = ["# color images", "# file: 'test'", "# timestamp filename"], ["# depth maps", "#", "#"], \
        ["# ground truth trajectory", "#", "# timestamp tx ty tz qx qy qz qw"]
    for i, f in enumerate(frames):
        t = start + i * dt
        Image.fromarray(f.color).save(root / "rgb" / f"{t + 0.004:.6f}.png")
        _depth_png(root / "depth" / f"{t:.6f}.png", f.depth, 5000.0)
        rgb.append(f"{t + 0.004:.6f} rgb/{t + 0.004:.6f}.png")
        depth.append(f"{t:.6f} depth/{t:.6f}.png")
    # Mocap at 100 Hz bracketing every frame; poses are piecewise constant between frames.
    for i, f in enumerate(frames):
        for dt_mocap in (-0.005, 0.0, 0.005):
            q, p = _quat(f.pose[:3, :3]), f.pose[:3, 3]
            gt.append(f"{start + i * dt + dt_mocap:.4f} " + " ".join(f"{v:.8f}" for v in [*p, *q]))
    for name, lines in (("rgb.txt", rgb), ("depth.txt", depth), ("groundtruth.txt", gt)):
        (root / name).write_text("\n".join(lines) + "\n")
    k = frames[0].intrinsics
    np.savetxt(root / "K.txt", k.matrix)


def write_7scenes(root: Path, frames, color_ext: str = ".png"):
    root.mkdir(parents=True)
    for i, f in enumerate(frames):
        Image.fromarray(f.color).save(root / f"frame-{i:06d}.color{color_ext}", quality=95)
        _depth_png(root / f"frame-{i:06d}.depth.png", f.depth, 1000.0)
        np.savetxt(root / f"frame-{i:06d}.pose.txt", f.pose)
    np.savetxt(root / "camera-intrinsics.txt", frames[0].intrinsics.matrix)


def write_scannet(root: Path, frames, color_scale: int = 2):
    for d in ("color", "depth", "pose", "intrinsic"):
        (root / d).mkdir(parents=True)
    for i, f in enumerate(frames):
        big = np.asarray(Image.fromarray(f.color).resize((f.width * color_scale, f.height * color_scale)))
        Image.fromarray(big).save(root / "color" / f"{i}.jpg", quality=95)
        _depth_png(root / "depth" / f"{i}.png", f.depth, 1000.0)
        np.savetxt(root / "pose" / f"{i}.txt", f.pose)
    k = np.eye(4)
    k[:3, :3] = frames[0].intrinsics.matrix
    np.savetxt(root / "intrinsic" / "intrinsic_depth.txt", k)


def write_redwood(root: Path, frames):
    (root / "image").mkdir(parents=True)
    (root / "depth").mkdir()
    blocks = []
    for i, f in enumerate(frames):
        Image.fromarray(f.color).save(root / "image" / f"{i:06d}.jpg", quality=95)
        _depth_png(root / "depth" / f"{i:06d}.png", f.depth, 1000.0)
        blocks.append(f"{i} {i} {i + 1}\n" + "\n".join(" ".join(f"{v:.10f}" for v in row) for row in f.pose))
    (root / "trajectory.log").write_text("\n".join(blocks) + "\n")
    k = frames[0].intrinsics
    (root / "intrinsic.json").write_text(json.dumps(
        {"width": k.width, "height": k.height, "intrinsic_matrix": list(k.matrix.T.reshape(-1))}))


def write_dvmvs(root: Path, frames):
    (root / "images").mkdir(parents=True)
    (root / "depth").mkdir()
    for i, f in enumerate(frames):
        Image.fromarray(f.color).save(root / "images" / f"{i:05d}.png")
        _depth_png(root / "depth" / f"{i:05d}.png", f.depth, 1000.0)
    np.savetxt(root / "poses.txt", np.stack([f.pose.reshape(-1) for f in frames]))
    np.savetxt(root / "K.txt", frames[0].intrinsics.matrix)


WRITERS = {"tum": write_tum, "7scenes": write_7scenes, "scannet": write_scannet, "redwood": write_redwood,
           "dvmvs": write_dvmvs}
DEPTH_STEP = {"tum": 1 / 5000, "7scenes": 1e-3, "scannet": 1e-3, "redwood": 1e-3, "dvmvs": 1e-3}


def write_scan(tmp_path: Path, frames, layout: str = "dvmvs") -> Path:
    """``frames`` written as a ``layout`` sequence in ``tmp_path / "scan"``."""
    root = tmp_path / "scan"
    WRITERS[layout](root, frames)
    return root
