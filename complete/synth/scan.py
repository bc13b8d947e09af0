"""Virtual scanning of procedural scenes, as ScanComplete describes it (Dai et al. 2018, Sec. 4).

Cameras. The floor plan is cut into 1.5 m regions; in each region we draw candidate cameras and
keep the one with the best view score: the surface area it sees, where area on objects counts
ten times area on bare walls, floor and ceiling (the paper favours views of objects). Each kept camera
records a short sweep (``frames_per_view`` frames turning about the vertical axis), as a handheld
sensor would. Views are sparse, so furniture leaves occlusion holes behind it, as in real scans.

Camera height and pitch follow handheld capture. Numbers and where they come from:

* pitch ~ N(-20 deg, 12 deg), clipped to [-50, 10] deg, and roll ~ N(0, 3 deg): measured on the
  real HoloLens 2 sequence in ``shared/data/hololens2_000`` after our gravity alignment
  (pitch -22 +- 10 deg, range -44 to +8 deg; roll sd 3.1 deg), widened a little for handheld use;
* height ~ N(1.45 m, 0.20 m) over the floor, clipped to [1.0, 1.9] m: the same sequence was
  recorded at head height (1.66 +- 0.03 m); a handheld sensor is held lower, at chest height, and
  its height varies more from scan to scan (ScanNet-style capture).

Sensor model (Kinect-class structured light, applied to the exact ray-cast depth):

* axial noise sd(z) = 1.2 mm + 1.9 mm * (z - 0.4 m)^2 (Nguyen, Izadi and Lovell 2012);
* disparity quantisation to 1/8 pixel with focal length x baseline = 580 px x 7.5 cm (Kinect v1),
  then millimetre quantisation as in a 16-bit PNG;
* dropouts at grazing angles: the chance of losing a pixel rises linearly from 0 at 75 deg to 1
  at 88 deg between the ray and the surface normal, plus 0.2 % random dropouts;
* range 0.4-4.5 m; nothing is returned beyond it.

This module needs Open3D through :mod:`reconstruct.synthetic` (ray casting).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from complete.synth.scene import SynthScene
from reconstruct.types import Intrinsics, RGBDFrame
from semantics.labels import STRUCTURAL


@dataclass
class SensorConfig:
    """The depth sensor: image size, intrinsics, noise, quantisation and dropouts."""

    width: int = 640
    height: int = 480
    focal: float = 525.0
    """Focal length in pixels at 640 px width (Kinect v1: 525, a 62-degree horizontal field of view)."""
    min_range: float = 0.4
    max_range: float = 4.5
    noise_base: float = 0.0012
    """Axial noise sd at 0.4 m, metres (Nguyen et al. 2012)."""
    noise_quadratic: float = 0.0019
    """Axial noise growth, metres per (z - 0.4 m)^2."""
    focal_baseline: float = 580.0 * 0.075
    """Disparity = focal_baseline / z, pixel metres (Kinect v1)."""
    disparity_step: float = 1 / 8
    """Disparity quantisation, pixels (0 disables)."""
    grazing_start_deg: float = 75.0
    grazing_end_deg: float = 88.0
    dropout: float = 0.002
    """Fraction of pixels lost at random."""

    @property
    def intrinsics(self) -> Intrinsics:
        return self.intrinsics_at(self.width, self.height)

    def intrinsics_at(self, width: int, height: int) -> Intrinsics:
        """The sensor's field of view at another image size."""
        f = self.focal * width / 640
        return Intrinsics(f, f, (width - 1) / 2, (height - 1) / 2, width, height)


def apply_sensor(depth: np.ndarray, cos_incidence: np.ndarray, config: SensorConfig, rng) -> np.ndarray:
    """Exact z-depth (H, W) float32 metres -> what the sensor reports (0 = no reading)."""
    z = depth.astype(np.float64)
    valid = (z >= config.min_range) & (z <= config.max_range)
    sd = config.noise_base + config.noise_quadratic * (z - 0.4) ** 2
    z = z + rng.standard_normal(z.shape) * sd
    if config.disparity_step > 0:
        disparity = config.focal_baseline / np.maximum(z, 1e-3)
        z = config.focal_baseline / np.maximum(np.round(disparity / config.disparity_step) * config.disparity_step,
                                               config.disparity_step)
    z = np.round(z * 1000) / 1000
    angle = np.degrees(np.arccos(np.clip(cos_incidence, 0, 1)))
    p_drop = np.clip((angle - config.grazing_start_deg) / (config.grazing_end_deg - config.grazing_start_deg), 0, 1)
    keep = valid & (rng.random(z.shape) >= np.maximum(p_drop, config.dropout)) & (z <= config.max_range)
    return np.where(keep, z, 0).astype(np.float32)


@dataclass
class ScanConfig:
    """How a scene is scanned: camera placement and the sensor."""

    region_size: float = 1.5
    """One camera per region of this size (metres) over the floor plan (Dai et al. 2018, Sec. 4)."""
    candidates_per_region: int = 12
    """Cameras drawn per region; the best-scoring one is kept."""
    score_size: tuple[int, int] = (80, 60)
    """Image size of the low-resolution renders that score candidates."""
    structure_weight: float = 0.1
    """A view scores the surface area it sees; area on walls, floor and ceiling counts this much,
    area on any other object counts 1."""
    height_mean: float = 1.45
    height_sd: float = 0.20
    height_range: tuple[float, float] = (1.0, 1.9)
    pitch_mean_deg: float = -20.0
    pitch_sd_deg: float = 12.0
    pitch_range_deg: tuple[float, float] = (-50.0, 10.0)
    roll_sd_deg: float = 3.0
    frames_per_view: int = 3
    """Frames per kept camera: a sweep about the vertical axis."""
    sweep_deg: float = 20.0
    """The sweep turns this far either side of the kept camera's heading."""
    clearance: float = 0.3
    """Cameras stay at least this far from every surface, metres."""
    sensor: SensorConfig = field(default_factory=SensorConfig)


def camera_pose(position, yaw: float, pitch: float, roll: float = 0.0) -> np.ndarray:
    """4x4 camera-to-world of an OpenCV camera (x right, y down, z forward) in a y-up world.

    ``yaw`` turns the heading about +y from +z towards +x; ``pitch`` > 0 looks up; radians.
    """
    forward = np.array([np.cos(pitch) * np.sin(yaw), np.sin(pitch), np.cos(pitch) * np.cos(yaw)])
    right = np.cross(forward, [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    c, s = np.cos(roll), np.sin(roll)
    right, down = c * right + s * down, -s * right + c * down
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = right, down, forward, position
    return pose


class VirtualScan(Sequence):
    """The frames of a virtual scan, rendered (with sensor noise) one at a time on access.

    Frame ``i`` is a pure function of the scene, its pose and ``seed``: the same scan can be
    regenerated and fused again, frame for frame.
    """

    def __init__(self, scene: SynthScene, poses: list[np.ndarray], config: ScanConfig, seed: int,
                 raycaster=None, threads: int = 0):
        self.scene, self.pose_list, self.config, self.seed = scene, list(poses), config, int(seed)
        self.intrinsics = config.sensor.intrinsics
        self._raycaster, self._threads = raycaster, threads

    @property
    def raycaster(self):
        if self._raycaster is None:
            self._raycaster = make_raycaster(self.scene, self._threads)
        return self._raycaster

    def __len__(self) -> int:
        return len(self.pose_list)

    def __getitem__(self, index):
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(len(self)))]
        buffers = self.raycaster.cast(self.intrinsics, self.pose_list[index])
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, 0x5CA, index]))
        depth = apply_sensor(buffers.depth, buffers.cos_incidence, self.config.sensor, rng)
        return RGBDFrame(buffers.color, depth, self.intrinsics, self.pose_list[index],
                         name=f"scene-{self.seed}/frame-{index:03d}")

    @property
    def poses(self) -> np.ndarray:
        return np.stack(self.pose_list)


def make_raycaster(scene: SynthScene, threads: int = 0):
    from reconstruct.synthetic import Scene, SceneRaycaster

    return SceneRaycaster(Scene([scene.vertices.astype(np.float64)], [scene.triangles], [scene.albedo],
                                [scene.labels]), threads=threads)


def plan_views(scene: SynthScene, config: ScanConfig, rng, raycaster) -> list[np.ndarray]:
    """One camera per floor-plan region: the best-scoring of several candidates (poses, 4x4)."""
    lo, hi = scene.bounds[0][[0, 2]], scene.bounds[1][[0, 2]]
    cells = np.ceil((hi - lo) / config.region_size).astype(int)
    w, h = config.score_size
    small = config.sensor.intrinsics_at(w, h)
    structural = np.isin(scene.labels, list(STRUCTURAL))
    poses = []
    for ci in range(cells[0]):
        for cj in range(cells[1]):
            cell_lo = lo + np.array([ci, cj]) * config.region_size
            xz = cell_lo + rng.random((config.candidates_per_region, 2)) * config.region_size
            ok = scene.inside_room(xz, margin=config.clearance + 0.1) & ~scene.on_furniture(xz, margin=config.clearance)
            if not ok.any():
                continue
            n = int(ok.sum())
            heights = np.clip(rng.normal(config.height_mean, config.height_sd, n), *config.height_range)
            positions = np.stack([xz[ok, 0], heights, xz[ok, 1]], axis=1)
            distance, _ = raycaster.nearest_surface(positions)
            yaw = rng.uniform(0, 2 * np.pi, n)
            pitch = np.radians(np.clip(rng.normal(config.pitch_mean_deg, config.pitch_sd_deg, n), *config.pitch_range_deg))
            roll = np.radians(rng.normal(0, config.roll_sd_deg, n))
            best, best_score = None, 0.0
            for k in np.flatnonzero(distance >= config.clearance):
                pose = camera_pose(positions[k], yaw[k], pitch[k], roll[k])
                view = raycaster.cast(small, pose)
                seen = (view.triangle >= 0) & (view.depth <= config.sensor.max_range)
                # Surface area seen (a pixel covers z^2 / f^2 of a fronto-parallel surface), so a
                # close-up of one table does not beat a view over the room.
                weight = np.where(structural[view.triangle[seen]], config.structure_weight, 1.0)
                score = float(np.sum(weight * view.depth[seen] ** 2))
                if score > best_score:
                    best, best_score = (positions[k], yaw[k], pitch[k], roll[k]), score
            if best is None:
                continue
            position, yaw0, pitch0, roll0 = best
            for offset in np.linspace(-config.sweep_deg, config.sweep_deg, config.frames_per_view) if config.frames_per_view > 1 else [0.0]:
                poses.append(camera_pose(position, yaw0 + np.radians(offset), pitch0, roll0))
    return poses


def scan_scene(scene: SynthScene, config: ScanConfig | None = None, seed: int | None = None,
               threads: int = 0) -> VirtualScan:
    """Plan the cameras for ``scene`` and return its scan (frames rendered lazily)."""
    config = config or ScanConfig()
    seed = scene.seed if seed is None else int(seed)
    raycaster = make_raycaster(scene, threads)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0xCA3]))
    return VirtualScan(scene, plan_views(scene, config, rng, raycaster), config, seed, raycaster=raycaster)
