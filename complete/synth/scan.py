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
from semantics.labels import CLASS_ID, STRUCTURAL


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
    edge_jump: float = 0.0
    """A pixel is on a depth edge where a 4-neighbour is farther by more than this share of its
    depth (0: no edge effects)."""
    edge_dropout: float = 0.0
    """Chance that a pixel on a depth edge returns nothing."""
    flying_pixels: float = 0.0
    """Chance that a pixel on a depth edge returns a depth between its surface and the one behind
    (the mixed returns of real depth cameras at silhouettes)."""
    dark_luminance: float = 0.0
    """Surfaces whose albedo luminance is below this return less often (0: no effect)."""
    dark_dropout: float = 0.0
    """Chance that a pixel on the darkest surface returns nothing, falling linearly to 0 at
    ``dark_luminance``."""
    transparent_dropout: float = 0.0
    """Chance that a pixel on glass or a screen (window and tv panes) returns nothing."""
    projector_shadow: bool = False
    """No return where the projector, ``focal_baseline`` to the camera's left, cannot light the
    surface because something nearer is in the way (the shadows beside objects in structured-light
    depth)."""
    absorbing_share: float = 0.0
    """Share of the scene's objects whose material hardly returns the sensor's light (black
    fabric, glossy finishes), drawn per object from the scan's seed."""
    absorbing_dropout: float = 0.0
    """Chance that a pixel on such an object returns nothing."""
    patch_dropout: float = 0.0
    """Share of each frame lost in smooth patches that no surface property explains (specular
    highlights, sunlight, multipath, range ambiguity): where a coarse random field, drawn per frame,
    falls below this quantile (0: none)."""
    patch_cells: int = 6
    """The random field of ``patch_dropout`` has this many cells across the image's width."""

    @property
    def intrinsics(self) -> Intrinsics:
        return self.intrinsics_at(self.width, self.height)

    def intrinsics_at(self, width: int, height: int) -> Intrinsics:
        """The sensor's field of view at another image size."""
        f = self.focal * width / 640
        return Intrinsics(f, f, (width - 1) / 2, (height - 1) / 2, width, height)


def depth_edges(depth: np.ndarray, jump: float) -> tuple[np.ndarray, np.ndarray]:
    """(H, W) bool pixels with a 4-neighbour farther by more than ``jump`` times their depth (or
    with no return), and (H, W) float the farthest such neighbour's depth (0 for none)."""
    z = depth.astype(np.float64)
    behind = np.zeros_like(z)
    padded = np.pad(z, 1, mode="edge")
    h, w = z.shape
    for dy, dx in ((0, 1), (2, 1), (1, 0), (1, 2)):
        n = padded[dy:dy + h, dx:dx + w]
        far = (n == 0) | (n > z * (1 + jump))
        behind = np.where(far & (z > 0), np.maximum(behind, np.where(n == 0, z * (1 + 2 * jump), n)), behind)
    return behind > 0, behind


def projector_shadow(depth: np.ndarray, focal_baseline: float) -> np.ndarray:
    """(H, W) bool pixels the projector cannot light: it sits ``focal_baseline`` (pixel metres) to
    the camera's left, so a surface point seen at column x is lit along the disparity
    d = focal_baseline / z, and a nearer point at column x' < x blocks it when d(x') - d(x) > x - x'."""
    z = depth.astype(np.float64)
    d = np.where(z > 0, focal_baseline / np.maximum(z, 1e-6), -np.inf)
    x = np.arange(z.shape[1], dtype=np.float64)
    reach = d + x  # how far to the right each pixel's projector ray reaches, in columns
    before = np.maximum.accumulate(np.concatenate([np.full((z.shape[0], 1), -np.inf), reach[:, :-1]], axis=1), axis=1)
    return (z > 0) & (before > reach + 0.5)


def dropout_patches(shape: tuple[int, int], share: float, cells: int, rng) -> np.ndarray:
    """(H, W) bool: smooth patches covering ``share`` of the image, where a random field of
    ``cells`` cells across the width, bilinearly interpolated, is below its ``share`` quantile."""
    h, w = shape
    ch = max(2, round(cells * h / w)) + 1
    field = rng.standard_normal((ch, cells + 1))
    ys, xs = np.linspace(0, ch - 1, h), np.linspace(0, cells, w)
    y0, x0 = np.minimum(ys.astype(int), ch - 2), np.minimum(xs.astype(int), cells - 1)
    fy, fx = (ys - y0)[:, None], (xs - x0)[None, :]
    f = (field[y0][:, x0] * (1 - fy) * (1 - fx) + field[y0 + 1][:, x0] * fy * (1 - fx)
         + field[y0][:, x0 + 1] * (1 - fy) * fx + field[y0 + 1][:, x0 + 1] * fy * fx)
    return f < np.quantile(f, share)


def apply_sensor(depth: np.ndarray, cos_incidence: np.ndarray, config: SensorConfig, rng,
                 luminance: np.ndarray | None = None, transparent: np.ndarray | None = None,
                 absorbing: np.ndarray | None = None) -> np.ndarray:
    """Exact z-depth (H, W) float32 metres -> what the sensor reports (0 = no reading).
    ``luminance``: (H, W) albedo luminance of the surface each pixel sees, and ``transparent``:
    (H, W) bool pixels on glass or screens, and ``absorbing``: (H, W) bool pixels on objects that
    hardly return light, for the sensor's dark, transparent and absorbing dropouts."""
    z = depth.astype(np.float64)
    extra_drop = np.zeros(z.shape)
    if config.edge_jump > 0 and (config.edge_dropout > 0 or config.flying_pixels > 0):
        edge, behind = depth_edges(z, config.edge_jump)
        flying = edge & (rng.random(z.shape) < config.flying_pixels)
        z = np.where(flying, z + rng.random(z.shape) * (behind - z), z)
        extra_drop = np.where(edge & ~flying, config.edge_dropout, extra_drop)
    if luminance is not None and config.dark_luminance > 0 and config.dark_dropout > 0:
        darkness = np.clip(1 - luminance / config.dark_luminance, 0, 1)
        extra_drop = np.maximum(extra_drop, config.dark_dropout * darkness)
    if transparent is not None and config.transparent_dropout > 0:
        extra_drop = np.where(transparent, np.maximum(extra_drop, config.transparent_dropout), extra_drop)
    if absorbing is not None and config.absorbing_dropout > 0:
        extra_drop = np.where(absorbing, np.maximum(extra_drop, config.absorbing_dropout), extra_drop)
    if config.projector_shadow:
        extra_drop = np.where(projector_shadow(depth, config.focal_baseline), 1.0, extra_drop)
    if config.patch_dropout > 0:
        extra_drop = np.where(dropout_patches(z.shape, config.patch_dropout, config.patch_cells, rng), 1.0,
                              extra_drop)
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
    keep = valid & (rng.random(z.shape) >= np.maximum(np.maximum(p_drop, config.dropout), extra_drop)) \
        & (z <= config.max_range)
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
    pose_noise_m: float = 0.0
    """Tracking drift: the poses handed to fusion walk away from the true ones by a random step of
    this sd per frame, metres on each axis (0: exact poses)."""
    pose_noise_deg: float = 0.0
    """The same for rotation: a random step of this sd per frame about each axis, degrees."""
    trajectory: str = "views"
    """'views': one camera per floor-plan region with a short sweep (the paper's); 'walk': a person
    walking loops through one room or a few, looking at the walls and furniture (:func:`plan_walk`)."""
    walk: "WalkConfig" = field(default_factory=lambda: WalkConfig())
    """The walk, with ``trajectory='walk'``."""

    def __post_init__(self):
        if self.trajectory not in TRAJECTORIES:
            from reconstruct.runtime.errors import InputError

            raise InputError(f"unknown trajectory {self.trajectory!r}; expected one of {', '.join(TRAJECTORIES)}")


#: The camera trajectories a scan can follow (:attr:`ScanConfig.trajectory`).
TRAJECTORIES = ("views", "walk")


@dataclass
class WalkConfig:
    """A handheld scan: loops along the walls of a room, at eye height, looking at the walls or across
    the room."""

    step: float = 0.12
    """Metres walked between frames."""
    height_mean: float = 1.5
    height_sd: float = 0.12
    height_range: tuple[float, float] = (1.2, 1.8)
    """Camera height over the floor, metres: N(mean, sd) per walk, clipped, with a 2 cm gait bob."""
    wall_distance: tuple[float, float] = (0.6, 1.3)
    """The loop runs this far inside the room's walls, metres (drawn per room)."""
    coverage: tuple[float, float] = (0.4, 1.0)
    """Share of a room's loop that is walked (drawn per room): rooms are partly scanned."""
    next_room: float = 0.5
    """Chance of walking on through a doorway into a neighbouring room after each loop."""
    max_rooms: int = 3
    """Rooms walked at most."""
    look_at_walls: float = 0.5
    """Chance that a room's loop looks outwards at its walls; otherwise it looks inwards, across the room."""
    yaw_sd_deg: float = 25.0
    """The view turns from the outward direction by a smooth random angle of this sd, degrees."""
    pitch_mean_deg: float = -15.0
    pitch_sd_deg: float = 8.0
    max_frames: int = 150


#: Named scans (``sc-datagen --scan NAME``). ``views``: the paper's cameras and a Kinect-class
#: sensor. ``handheld``: a person walking loops through a room or a few, with tracking drift, and a
#: sensor that also loses or smears returns at depth edges and on dark surfaces, glass and screens.
SCANS = {
    "views": ScanConfig(),
    "handheld": ScanConfig(trajectory="walk", pose_noise_m=0.002, pose_noise_deg=0.05,
                           sensor=SensorConfig(max_range=4.0, grazing_start_deg=70.0, dropout=0.05, edge_jump=0.03,
                                               edge_dropout=0.7, flying_pixels=0.25, dark_luminance=0.3,
                                               dark_dropout=0.7, transparent_dropout=0.9, projector_shadow=True,
                                               absorbing_share=0.2, absorbing_dropout=0.9, patch_dropout=0.15)),
}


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
        self.tracked = _drifted(self.pose_list, config, self.seed)
        sensor = config.sensor
        self._luminance = (scene.albedo @ np.array([0.2126, 0.7152, 0.0722], np.float32)
                           if sensor.dark_luminance > 0 and sensor.dark_dropout > 0 else None)
        self._transparent = (np.isin(scene.labels, [CLASS_ID["window"], CLASS_ID["tv"]])
                             if sensor.transparent_dropout > 0 else None)
        self._absorbing = None
        if sensor.absorbing_share > 0 and sensor.absorbing_dropout > 0:
            objects = np.random.default_rng(np.random.SeedSequence([self.seed, 0xAB5])).random(
                int(scene.instances.max()) + 1 if len(scene.instances) else 0) < sensor.absorbing_share
            structural = np.isin(scene.labels, list(STRUCTURAL))
            self._absorbing = objects[scene.instances] & ~structural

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
        hit = np.maximum(buffers.triangle, 0)
        luminance = None if self._luminance is None else np.where(buffers.triangle >= 0, self._luminance[hit], 1.0)
        transparent = None if self._transparent is None else (buffers.triangle >= 0) & self._transparent[hit]
        absorbing = None if self._absorbing is None else (buffers.triangle >= 0) & self._absorbing[hit]
        depth = apply_sensor(buffers.depth, buffers.cos_incidence, self.config.sensor, rng, luminance, transparent,
                             absorbing)
        # rendered from the true pose, fused with the tracked one (the same without pose noise)
        return RGBDFrame(buffers.color, depth, self.intrinsics, self.tracked[index],
                         name=f"scene-{self.seed}/frame-{index:03d}")

    @property
    def poses(self) -> np.ndarray:
        return np.stack(self.pose_list)


def _drifted(poses: list[np.ndarray], config: ScanConfig, seed: int) -> list[np.ndarray]:
    """The poses a tracker would report: the true ones with a random walk of translation and
    rotation (:attr:`ScanConfig.pose_noise_m`, :attr:`ScanConfig.pose_noise_deg`) applied in order."""
    if not poses or (config.pose_noise_m <= 0 and config.pose_noise_deg <= 0):
        return list(poses)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x9053]))
    steps_t = rng.standard_normal((len(poses), 3)) * config.pose_noise_m
    steps_r = np.radians(rng.standard_normal((len(poses), 3)) * config.pose_noise_deg)
    out, drift_t, drift_r = [], np.zeros(3), np.eye(3)
    for pose, st, sr in zip(poses, steps_t, steps_r):
        drift_t = drift_t + st
        drift_r = _rotation(sr) @ drift_r
        noisy = np.array(pose, float)
        noisy[:3, :3] = drift_r @ noisy[:3, :3]
        noisy[:3, 3] = noisy[:3, 3] + drift_t
        out.append(noisy)
    return out


def _rotation(angles: np.ndarray) -> np.ndarray:
    """Rotation matrix of a small rotation vector (radians), Rodrigues' formula."""
    theta = float(np.linalg.norm(angles))
    if theta < 1e-12:
        return np.eye(3)
    k = angles / theta
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(theta) * kx + (1 - np.cos(theta)) * kx @ kx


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


def _loop(room, inset: float, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Points every ``step`` metres along the rectangle ``inset`` inside a room's walls, and the
    outward direction (towards the nearest wall) at each, (N, 2) each in (x, z)."""
    lo, hi = np.asarray(room.lo, float), np.asarray(room.hi, float)
    inset = min(inset, 0.45 * float(np.min(hi - lo)))
    a, b = lo + inset, hi - inset
    corners = np.array([[a[0], a[1]], [b[0], a[1]], [b[0], b[1]], [a[0], b[1]], [a[0], a[1]]])
    points, outward = [], []
    for p, q in zip(corners[:-1], corners[1:]):
        n = max(1, int(np.ceil(np.linalg.norm(q - p) / step)))
        s = np.arange(n)[:, None] / n
        points.append(p + s * (q - p))
        edge = (q - p) / max(np.linalg.norm(q - p), 1e-9)
        outward.append(np.repeat([[edge[1], -edge[0]]], n, axis=0))  # the loop runs anticlockwise
    return np.concatenate(points), np.concatenate(outward)


def _smooth_noise(rng, n: int, sd: float, length: int = 12) -> np.ndarray:
    """(n,) a smooth random signal of standard deviation about ``sd`` (a random walk, low-passed)."""
    if n == 0:
        return np.zeros(0)
    raw = rng.standard_normal(n + 2 * length)
    kernel = np.hanning(2 * length + 1)
    smooth = np.convolve(raw, kernel / np.sqrt(np.sum(kernel ** 2)), mode="same")[length:length + n]
    return sd * smooth


def plan_walk(scene: SynthScene, config: ScanConfig, rng, raycaster) -> list[np.ndarray]:
    """A handheld scan (``trajectory='walk'``): a loop along the walls of a random room, partly
    walked, then on through an open doorway into a neighbouring room, a few times; the camera at
    eye height with a gait bob, looking outwards at the walls or inwards across the room, with a
    smooth random turn. Positions too close to a surface (furniture in the way) are skipped."""
    walk = config.walk
    rooms = list(scene.rooms)
    area = np.array([np.prod(np.subtract(r.hi, r.lo)) for r in rooms])
    current = int(rng.choice(len(rooms), p=area / area.sum()))
    visited, path, outward = [], [], []
    height = float(np.clip(rng.normal(walk.height_mean, walk.height_sd), *walk.height_range))
    while True:
        visited.append(current)
        points, out = _loop(rooms[current], rng.uniform(*walk.wall_distance), walk.step)
        start, n = int(rng.integers(len(points))), max(2, int(round(rng.uniform(*walk.coverage) * len(points))))
        order = (start + np.arange(n)) % len(points)
        if rng.random() < 0.5:  # clockwise
            order = (start - np.arange(n)) % len(points)
        path.append(points[order])
        # along the walls looking at them, or around the room looking across it at the furniture
        outward.append(out[order] * (1 if rng.random() < walk.look_at_walls else -1))
        if len(visited) >= walk.max_rooms or rng.random() >= walk.next_room:
            break
        here = np.append(path[-1][-1], height)[[0, 2, 1]]
        options = [i for i in rng.permutation(len(rooms)) if i not in visited]
        nxt = None
        for i in options:
            centre = np.mean([rooms[i].lo, rooms[i].hi], axis=0)
            there = np.array([centre[0], height, centre[1]])
            if _line_of_sight(raycaster, here, there):
                nxt = i
                break
        if nxt is None:
            break
        current = int(nxt)
    xz, out = np.concatenate(path), np.concatenate(outward)
    n = min(len(xz), walk.max_frames)
    xz, out = xz[:n], out[:n]
    heights = height + 0.02 * np.sin(np.arange(n) * walk.step / 0.35 * np.pi)  # a gait bob, about 0.7 m a step
    positions = np.column_stack([xz[:, 0], heights, xz[:, 1]]).astype(np.float32)
    yaw = np.arctan2(out[:, 0], out[:, 1]) + np.radians(_smooth_noise(rng, n, walk.yaw_sd_deg))
    pitch = np.radians(np.clip(walk.pitch_mean_deg + _smooth_noise(rng, n, walk.pitch_sd_deg), -60, 20))
    roll = np.radians(_smooth_noise(rng, n, config.roll_sd_deg))
    clear = raycaster.nearest_surface(positions)[0] >= config.clearance
    return [camera_pose(positions[k], yaw[k], pitch[k], roll[k]) for k in np.flatnonzero(clear)]


def _line_of_sight(raycaster, a: np.ndarray, b: np.ndarray) -> bool:
    """True when nothing lies between points ``a`` and ``b`` (an open doorway between rooms)."""
    import open3d.core as o3c

    d = np.asarray(b, float) - np.asarray(a, float)
    length = float(np.linalg.norm(d))
    ray = np.concatenate([a, d / max(length, 1e-9)]).astype(np.float32)[None]
    t = raycaster.scene.cast_rays(o3c.Tensor.from_numpy(ray), nthreads=raycaster.threads)["t_hit"].numpy()[0]
    return not np.isfinite(t) or t > length


def scan_scene(scene: SynthScene, config: ScanConfig | None = None, seed: int | None = None,
               threads: int = 0) -> VirtualScan:
    """Plan the cameras for ``scene`` and return its scan (frames rendered lazily)."""
    config = config or ScanConfig()
    seed = scene.seed if seed is None else int(seed)
    raycaster = make_raycaster(scene, threads)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0xCA3]))
    plan = plan_walk if config.trajectory == "walk" else plan_views
    return VirtualScan(scene, plan(scene, config, rng, raycaster), config, seed, raycaster=raycaster)
