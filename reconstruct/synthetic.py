"""Analytic scenes rendered with Open3D's RaycastingScene: the demo scan and test scenes.

Scenes are unions of closed boxes and spheres with one albedo per triangle. Rendering gives exact
z-depth, so fused grids can be checked against the true distance to the geometry.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from reconstruct.distance import closest_points, raycasting_scene
from reconstruct.types import Intrinsics, RGBDFrame
from semantics.labels import CLASS_ID


@dataclass
class Scene:
    """A triangle soup with one RGB albedo and one label per triangle."""

    vertices: list = field(default_factory=list)  #: list of (n, 3) float arrays
    triangles: list = field(default_factory=list)  #: list of (m, 3) int arrays (local indices)
    colors: list = field(default_factory=list)  #: list of (m, 3) float albedo in [0, 1]
    labels: list = field(default_factory=list)  #: list of (m,) int class ids

    def add(self, mesh, color, label: int = 0) -> "Scene":
        """Add an Open3D legacy TriangleMesh with one albedo."""
        v = np.asarray(mesh.vertices, dtype=np.float64)
        t = np.asarray(mesh.triangles, dtype=np.int64)
        self.vertices.append(v)
        self.triangles.append(t)
        self.colors.append(np.tile(np.asarray(color, dtype=np.float64), (len(t), 1)))
        self.labels.append(np.full(len(t), label, np.int64))
        return self

    def add_box(self, lo, hi, color, label: int = 0) -> "Scene":
        import open3d as o3d

        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        box = o3d.geometry.TriangleMesh.create_box(*(hi - lo))
        box.translate(lo)
        return self.add(box, color, label)

    def add_sphere(self, center, radius, color, label: int = 0) -> "Scene":
        import open3d as o3d

        sphere = o3d.geometry.TriangleMesh.create_sphere(radius, resolution=40)
        sphere.translate(np.asarray(center, float))
        return self.add(sphere, color, label)

    def arrays(self):
        """(V, 3) vertices, (T, 3) triangles, (T, 3) albedo, (T,) labels, concatenated."""
        offsets = np.cumsum([0] + [len(v) for v in self.vertices[:-1]])
        tris = np.concatenate([t + o for t, o in zip(self.triangles, offsets)])
        return (np.concatenate(self.vertices), tris, np.concatenate(self.colors), np.concatenate(self.labels))

    def transformed(self, transform: np.ndarray) -> "Scene":
        """The same scene moved by a 4x4 rigid transform."""
        m = np.asarray(transform, float)
        return Scene([v @ m[:3, :3].T + m[:3, 3] for v in self.vertices], list(self.triangles),
                     list(self.colors), list(self.labels))

    def raycasting_scene(self):
        v, t, _, _ = self.arrays()
        return raycasting_scene(v, t)


def room(size=(4.0, 2.6, 3.6), wall=0.1) -> Scene:
    """An empty room of inner ``size`` (x, y up, z) metres with its floor at y = 0.

    The six slabs do not overlap, so the union stays a set of disjoint closed meshes (signed
    distances from RaycastingScene stay valid).
    """
    sx, sy, sz = size
    s = Scene()
    s.add_box((-wall, -wall, -wall), (sx + wall, 0.0, sz + wall), (0.55, 0.45, 0.35), label=CLASS_ID["floor"])
    s.add_box((-wall, sy, -wall), (sx + wall, sy + wall, sz + wall), (0.92, 0.92, 0.90), label=CLASS_ID["ceiling"])
    s.add_box((-wall, 0.0, -wall), (0.0, sy, sz + wall), (0.80, 0.78, 0.70), label=CLASS_ID["wall"])
    s.add_box((sx, 0.0, -wall), (sx + wall, sy, sz + wall), (0.80, 0.78, 0.70), label=CLASS_ID["wall"])
    s.add_box((0.0, 0.0, -wall), (sx, sy, 0.0), (0.70, 0.75, 0.80), label=CLASS_ID["wall"])
    s.add_box((0.0, 0.0, sz), (sx, sy, sz + wall), (0.70, 0.75, 0.80), label=CLASS_ID["wall"])
    return s


def demo_room() -> Scene:
    """The embedded demo: a furnished 4 x 2.6 x 3.6 m room."""
    s = room()
    s.add_box((1.4, 0.0, 1.3), (2.6, 0.72, 2.1), (0.60, 0.35, 0.20), label=CLASS_ID["table"])
    s.add_box((0.1, 0.0, 0.1), (2.1, 0.45, 0.9), (0.20, 0.35, 0.65), label=CLASS_ID["sofa"])  # sofa seat
    s.add_box((0.1, 0.45, 0.1), (2.1, 0.85, 0.3), (0.20, 0.35, 0.65), label=CLASS_ID["sofa"])  # sofa back
    s.add_box((3.4, 0.0, 2.2), (3.9, 1.8, 3.5), (0.85, 0.85, 0.80), label=CLASS_ID["furniture"])  # cabinet
    s.add_sphere((2.0, 0.87, 1.7), 0.15, (0.90, 0.20, 0.15), label=CLASS_ID["objects"])  # object on the table
    s.add_box((2.8, 0.0, 0.4), (3.3, 0.9, 0.9), (0.35, 0.60, 0.30), label=CLASS_ID["chair"])  # chair-sized block
    return s


def floor_in_view(scene: Scene, size=(4.0, 3.6), step: float = 0.02, clear_above: float = 1.0) -> np.ndarray:
    """(N, 3) points every ``step`` metres on the floor (y = 0) of ``scene``'s room of inner ``size``
    (x, z metres, from the origin) with nothing within ``clear_above`` metres above them: the floor
    a camera in the room sees. A point under a solid on the floor (its ray up meets the solid's
    inside face) is left out, however tall the solid."""
    import open3d.core as o3c

    x, z = np.meshgrid(np.arange(step / 2, size[0], step), np.arange(step / 2, size[1], step), indexing="ij")
    floor = np.stack([x.ravel(), np.zeros(x.size), z.ravel()], axis=1)
    rays = np.concatenate([floor + [0, 1e-3, 0], np.tile([0.0, 1.0, 0.0], (len(floor), 1))], axis=1)
    hit = scene.raycasting_scene().cast_rays(o3c.Tensor.from_numpy(rays.astype(np.float32)))
    inside = hit["primitive_normals"].numpy()[:, 1] > 0  # the face above looks up: the point is inside a solid
    return floor[(hit["t_hit"].numpy() > clear_above) & ~inside]


def look_at(eye, target, up=(0.0, 1.0, 0.0)) -> np.ndarray:
    """4x4 camera-to-world of an OpenCV camera at ``eye`` looking at ``target`` (y down in the image)."""
    eye, target, up = (np.asarray(a, float) for a in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = x, y, z, eye
    return pose


def orbit(center, radius: float, height: float, n: int, look_radius: float, look_height: float,
          turns: float = 1.0) -> list[np.ndarray]:
    """Cameras on a circle around ``center`` looking outwards at a wider circle (a room scan)."""
    cx, cz = center
    poses = []
    for a in np.linspace(0, 2 * np.pi * turns, n, endpoint=False):
        eye = (cx + radius * np.cos(a), height, cz + radius * np.sin(a))
        target = (cx + look_radius * np.cos(a + 0.3), look_height, cz + look_radius * np.sin(a + 0.3))
        poses.append(look_at(eye, target))
    return poses


@dataclass(frozen=True, eq=False)
class RenderBuffers:
    """What one ray-cast view sees, per pixel."""

    depth: np.ndarray  #: (H, W) float32 z-depth, metres; 0 where no surface was hit
    color: np.ndarray  #: (H, W, 3) uint8 shaded albedo
    triangle: np.ndarray  #: (H, W) int64 index of the triangle hit, -1 where none
    cos_incidence: np.ndarray  #: (H, W) float32 |cos| of the angle between the ray and the surface normal


class SceneRaycaster:
    """Ray casting against a :class:`Scene` (Open3D's RaycastingScene): exact z-depth and shaded
    colour of a view (:meth:`cast`, :meth:`render`), and the distance from points to the nearest
    triangle (:meth:`nearest_surface`, for training targets; :mod:`reconstruct.distance`). ``threads`` = 0 uses every core.

    Not :class:`viz.render.Renderer`, which draws meshes with OpenGL for figures."""

    def __init__(self, scene: Scene, threads: int = 0):
        import open3d.core as o3c

        self._o3c = o3c
        self.threads = threads
        self.scene = scene.raycasting_scene()
        _, _, albedo, self.labels = scene.arrays()
        # Albedo per triangle, float32, with a black sentinel last (read by index -1 = no hit).
        self._albedo = np.concatenate([albedo, np.zeros((1, 3))]).astype(np.float32)
        self._pixels: dict = {}

    def _camera_rays(self, k: Intrinsics):
        """(H*W, 3) float32 rays through the pixel centres (camera frame, z = 1), and 1 / their length."""
        if k not in self._pixels:
            rays = k.pixel_rays().reshape(-1, 3)
            self._pixels[k] = rays.astype(np.float32), (1 / np.linalg.norm(rays, axis=1)).astype(np.float32)
        return self._pixels[k]

    def cast(self, intrinsics: Intrinsics, pose: np.ndarray) -> RenderBuffers:
        k = intrinsics
        cam, inv_length = self._camera_rays(k)
        rays = np.empty((len(cam), 6), np.float32)
        rays[:, :3] = pose[:3, 3]
        # Unnormalised directions: the hit parameter t is the z-depth.
        np.matmul(cam, pose[:3, :3].T.astype(np.float32), out=rays[:, 3:])
        hit = self.scene.cast_rays(self._o3c.Tensor.from_numpy(rays), nthreads=self.threads)
        t = hit["t_hit"].numpy()
        ok = np.isfinite(t)
        ids = np.where(ok, hit["primitive_ids"].numpy().astype(np.int64), -1)
        cos = np.abs(np.einsum("ij,ij->i", hit["primitive_normals"].numpy(), rays[:, 3:])) * inv_length
        cos[~ok] = 0
        rgb = self._albedo[ids] * (0.35 + 0.65 * cos)[:, None]  # ids -1 reads the black sentinel
        shape = (k.height, k.width)
        return RenderBuffers(np.where(ok, t, 0).astype(np.float32).reshape(shape),
                             (np.minimum(rgb, 1) * 255 + 0.5).astype(np.uint8).reshape(shape + (3,)),
                             ids.reshape(shape), cos.reshape(shape))

    def render(self, intrinsics: Intrinsics, pose: np.ndarray, name: str = "") -> RGBDFrame:
        buffers = self.cast(intrinsics, pose)
        return RGBDFrame(buffers.color, buffers.depth, intrinsics, pose, name=name)

    def nearest_surface(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Unsigned distance (metres) and nearest triangle index of each of (N, 3) points."""
        return closest_points(self.scene, points, self.threads)


def demo_intrinsics(width: int = 320, height: int = 240) -> Intrinsics:
    """A Kinect-like camera (62 degrees wide) at ``width`` x ``height``."""
    f = 525.0 * width / 640
    return Intrinsics(f, f, (width - 1) / 2, (height - 1) / 2, width, height)


def demo_poses(n: int = 48) -> list[np.ndarray]:
    """A handheld-style scan of the demo room in three loops: near the centre looking out at the
    furniture along the walls, then up at the walls and ceiling, then from further out looking in
    and down across the room (so the table in the middle is seen too)."""
    loop = 3 * n // 8
    low = orbit((2.0, 1.8), 0.5, 1.2, loop, 2.0, 0.6)
    high = orbit((2.0, 1.8), 0.7, 1.7, loop, 2.0, 2.0)
    inward = orbit((2.0, 1.8), 1.2, 1.7, n - 2 * loop, -1.0, 0.4)
    return low + high + inward


class RenderedSequence(Sequence):
    """A lazy sequence of frames rendered on access (like a :class:`FrameSequence` from disk)."""

    def __init__(self, scene: Scene, intrinsics: Intrinsics, poses: list[np.ndarray], name: str = "synthetic"):
        self.scene, self.intrinsics, self.pose_list, self.name = scene, intrinsics, list(poses), name
        self._raycaster = None

    def __len__(self) -> int:
        return len(self.pose_list)

    def __getitem__(self, index):
        if isinstance(index, slice):
            return RenderedSequence(self.scene, self.intrinsics, self.pose_list[index], self.name)
        if self._raycaster is None:
            self._raycaster = SceneRaycaster(self.scene)
        return self._raycaster.render(self.intrinsics, self.pose_list[index], name=f"{self.name}/frame-{index:03d}")

    @property
    def poses(self) -> np.ndarray:
        return np.stack(self.pose_list)


def demo_frames(n: int = 48, width: int = 320, height: int = 240) -> RenderedSequence:
    """The embedded demo scan: ``n`` frames of :func:`demo_room`, rendered one at a time."""
    return RenderedSequence(demo_room(), demo_intrinsics(width, height), demo_poses(n), name="demo")
