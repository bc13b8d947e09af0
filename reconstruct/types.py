"""The small typed records that the pipeline's stages exchange.

Conventions, written once:

* Camera: OpenCV pinhole, x right, y down, z forward (the viewing direction).
* ``pose``: 4x4 camera-to-world, metres. ``world = pose @ [x_cam, y_cam, z_cam, 1]``.
* Depth: float32 metres along the camera's z axis; 0 means invalid.
* Voxel grids are indexed ``[x, y, z]`` with **y up** (after gravity alignment).
  ``origin`` is the world position of the *centre* of voxel ``(0, 0, 0)``;
  voxel ``(i, j, k)`` has its centre at ``origin + voxel_size * axes @ (i, j, k)``.
  ``axes`` holds the grid's x, y and z directions in world coordinates as columns,
  so ``axes[:, 1]`` is "up" in the input's world frame.

This module imports numpy only, so every stage (``complete/`` included) can use it
without Open3D.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from reconstruct.runtime.errors import InputError

#: ScanComplete truncates the (T)SDF at 3 voxels (Dai et al. 2018, Sec. 4).
TRUNCATION_VOXELS = 3.0
#: The largest image side and size the toolkit accepts (8K video is 7680 x 4320, 33 MP; depth
#: cameras are far smaller): larger headers are corrupt files or decompression bombs.
MAX_IMAGE_SIDE = 16384
MAX_IMAGE_PIXELS = 50_000_000
#: Rotation parts whose R @ R.T is within this of the identity count as rigid (poses written with
#: 6 decimals pass; a 0.1 % scale does not).
RIGID_ATOL = 1e-3


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of a ``width`` x ``height`` image, in pixels."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self):
        values = (self.fx, self.fy, self.cx, self.cy)
        if not all(np.isfinite(v) for v in values) or self.fx <= 0 or self.fy <= 0:
            raise InputError(f"intrinsics must have finite fx, fy > 0, got {values}")
        if not (0 < self.width <= MAX_IMAGE_SIDE and 0 < self.height <= MAX_IMAGE_SIDE
                and self.width * self.height <= MAX_IMAGE_PIXELS):
            raise InputError(f"intrinsics need an image size of 1 to {MAX_IMAGE_SIDE} pixels a side "
                             f"({MAX_IMAGE_PIXELS // 10**6} MP at most), got {self.width}x{self.height}")
        # Pixel centres sit at integer coordinates, so the image spans -0.5 .. size - 0.5.
        if not (-0.5 <= self.cx <= self.width - 0.5 and -0.5 <= self.cy <= self.height - 0.5):
            raise InputError(f"principal point ({self.cx:g}, {self.cy:g}) lies outside the "
                             f"{self.width}x{self.height} image; the intrinsics are probably for another "
                             f"resolution (such as the colour camera's)")

    @classmethod
    def from_matrix(cls, matrix, width: int, height: int, source: str = "intrinsics") -> "Intrinsics":
        """Build from a 3x3 (or 4x4, as ScanNet writes it) camera matrix."""
        k = np.asarray(matrix, dtype=np.float64)
        if k.shape not in ((3, 3), (4, 4)):
            raise InputError(f"{source}: expected a 3x3 or 4x4 camera matrix, got shape {k.shape}")
        if not np.all(np.isfinite(k)):
            raise InputError(f"{source}: camera matrix has non-finite entries")
        try:
            return cls(float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2]),
                       image_side(width, "width"), image_side(height, "height"))
        except InputError as err:
            raise InputError(f"{source}: {err}") from None

    @property
    def matrix(self) -> np.ndarray:
        """(3, 3) float64 camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def pixel_rays(self, stride: int = 1) -> np.ndarray:
        """(H', W', 3) float64 rays through the centres of every ``stride``-th pixel, from pixel
        ``stride // 2`` on each axis, in the camera frame with z = 1 (so ``depth * ray`` is the
        point a pixel sees)."""
        first = stride // 2
        v, u = np.mgrid[first: self.height: stride, first: self.width: stride]
        return np.stack([(u - self.cx) / self.fx, (v - self.cy) / self.fy, np.ones(u.shape)], -1)

    def resized(self, width: int, height: int) -> "Intrinsics":
        """The same camera for an image resampled to ``width`` x ``height``."""
        sx, sy = width / self.width, height / self.height
        # Pixel centres sit at integer coordinates, so the principal point maps as (c + 0.5) * s - 0.5.
        return Intrinsics(self.fx * sx, self.fy * sy, (self.cx + 0.5) * sx - 0.5,
                          (self.cy + 0.5) * sy - 0.5, width, height)


def image_side(value, what: str = "width") -> int:
    """An image width or height read from a file: a whole number (checked for range by
    :class:`Intrinsics`)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not np.isfinite(value) or value != int(value):
        raise InputError(f"image {what} must be a whole number of pixels, got {value!r}")
    return int(value)


def check_pose(pose, source: str) -> np.ndarray:
    """Validate a 4x4 rigid camera-to-world matrix; returns it as float64. A pose that is not rigid
    is named for what it does: a scale (a similarity transform), a shear, a reflection."""
    p = np.asarray(pose, dtype=np.float64)
    if p.shape != (4, 4):
        raise InputError(f"{source}: expected a 4x4 camera-to-world pose, got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise InputError(f"{source}: pose has non-finite entries (inf or nan)")
    if not np.allclose(p[3], [0, 0, 0, 1]):
        raise InputError(f"{source}: pose is not a rigid transform: its last row is "
                         f"{' '.join(f'{v:g}' for v in p[3])}, expected 0 0 0 1")
    rotation = p[:3, :3]
    if not np.allclose(rotation @ rotation.T, np.eye(3), atol=RIGID_ATOL):
        raise InputError(f"{source}: pose is not a rigid transform: {_not_a_rotation(rotation)}")
    if np.linalg.det(rotation) < 0:
        raise InputError(f"{source}: pose is not a rigid transform: its rotation part is a reflection "
                         f"(determinant -1; a left-handed camera or world frame)")
    return p


def _not_a_rotation(rotation: np.ndarray) -> str:
    """What a 3x3 matrix that is not orthonormal does instead: scale uniformly, or scale and shear."""
    s = np.linalg.svd(rotation, compute_uv=False)
    if s.max() - s.min() <= RIGID_ATOL:
        return (f"its rotation part scales by {s.mean():.4g} (a similarity transform); divide the "
                f"rotation by the scale, or export metric camera-to-world poses")
    return (f"its rotation part scales and shears (singular values {', '.join(f'{v:.4g}' for v in s)}; "
            f"a rotation has 1, 1, 1)")


@dataclass(frozen=True, eq=False)
class RGBDFrame:
    """One registered colour and depth image with its camera."""

    color: np.ndarray  #: (H, W, 3) uint8 RGB
    depth: np.ndarray  #: (H, W) float32 metres along the optical axis, 0 = invalid
    intrinsics: Intrinsics  #: of the depth image (colour is registered to it)
    pose: np.ndarray  #: (4, 4) float64 camera-to-world
    name: str = ""  #: where the frame came from (file name), for messages
    timestamp: float | None = None  #: seconds, where the dataset records it

    def __post_init__(self):
        where = self.name or "frame"
        if self.depth.ndim != 2 or self.depth.dtype != np.float32:
            raise InputError(f"{where}: depth must be an (H, W) float32 array in metres, "
                             f"got {self.depth.dtype} of shape {self.depth.shape}")
        if self.color.ndim != 3 or self.color.shape[2] != 3 or self.color.dtype != np.uint8:
            raise InputError(f"{where}: color must be an (H, W, 3) uint8 array, "
                             f"got {self.color.dtype} of shape {self.color.shape}")
        if self.color.shape[:2] != self.depth.shape:
            raise InputError(f"{where}: depth is {self.depth.shape[1]}x{self.depth.shape[0]} but color is "
                             f"{self.color.shape[1]}x{self.color.shape[0]}; they must be registered "
                             f"at the same size")
        if (self.intrinsics.height, self.intrinsics.width) != self.depth.shape:
            raise InputError(f"{where}: intrinsics are for {self.intrinsics.width}x{self.intrinsics.height} "
                             f"but depth is {self.depth.shape[1]}x{self.depth.shape[0]}")
        object.__setattr__(self, "pose", check_pose(self.pose, where))

    @property
    def height(self) -> int:
        return self.depth.shape[0]

    @property
    def width(self) -> int:
        return self.depth.shape[1]


def _rigid_inverse(m: np.ndarray) -> np.ndarray:
    inv = np.eye(4)
    inv[:3, :3] = m[:3, :3].T
    inv[:3, 3] = -m[:3, :3].T @ m[:3, 3]
    return inv


class _Lattice:
    """A regular lattice in the world: the centre of voxel (i, j, k) is at
    ``origin + voxel_size * axes @ (i, j, k)`` (the grids' ``voxel_size``, ``origin`` and ``axes``)."""

    def _check_lattice(self) -> None:
        """Checks ``voxel_size`` and ``axes`` (a proper rotation), and stores origin and axes as float64."""
        if not self.voxel_size > 0:
            raise ValueError(f"voxel_size must be positive, got {self.voxel_size}")
        origin = np.asarray(self.origin, dtype=np.float64).reshape(3)
        axes = np.asarray(self.axes, dtype=np.float64)
        if axes.shape != (3, 3) or not np.allclose(axes.T @ axes, np.eye(3), atol=1e-6) \
                or np.linalg.det(axes) < 0:
            raise ValueError("axes must be a proper rotation matrix (orthonormal columns, det +1)")
        object.__setattr__(self, "origin", origin)
        object.__setattr__(self, "axes", axes)

    def world_to_voxel(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) world metres to continuous voxel indices (centres at integers)."""
        return (np.asarray(points, dtype=np.float64) - self.origin) @ self.axes / self.voxel_size

    def voxel_to_world(self, ijk: np.ndarray) -> np.ndarray:
        """(N, 3) continuous voxel indices to world metres."""
        return np.asarray(ijk, dtype=np.float64) * self.voxel_size @ self.axes.T + self.origin


@dataclass(frozen=True, eq=False)
class VoxelGrid(_Lattice):
    """A dense grid in ScanComplete's input encoding (see the module docstring for axes).

    ``tsdf`` is in voxel units, truncated at :data:`TRUNCATION_VOXELS`; positive in
    front of surfaces. Voxels that are not ``known`` hold ``-TRUNCATION_VOXELS``
    (as if behind a surface); the ``known`` mask is what tells them apart.
    """

    tsdf: np.ndarray  #: (X, Y, Z) float32, voxel units, in [-3, 3]
    known: np.ndarray  #: (X, Y, Z) bool: observed free space or near-surface
    voxel_size: float  #: metres
    origin: np.ndarray  #: (3,) world position of the centre of voxel (0, 0, 0), metres
    axes: np.ndarray = field(default_factory=lambda: np.eye(3))  #: (3, 3) grid x, y, z in world, as columns
    color: np.ndarray | None = None  #: (X, Y, Z, 3) uint8 fused RGB, or None
    weight: np.ndarray | None = None  #: (X, Y, Z) float32 fusion weight (0 = no TSDF sample)

    def __post_init__(self):
        if self.tsdf.ndim != 3 or self.tsdf.dtype != np.float32:
            raise ValueError(f"tsdf must be (X, Y, Z) float32, got {self.tsdf.dtype} {self.tsdf.shape}")
        if self.known.shape != self.tsdf.shape or self.known.dtype != bool:
            raise ValueError(f"known must be a bool array of shape {self.tsdf.shape}, "
                             f"got {self.known.dtype} {self.known.shape}")
        if self.color is not None and self.color.shape != self.tsdf.shape + (3,):
            raise ValueError(f"color must have shape {self.tsdf.shape + (3,)}, got {self.color.shape}")
        if self.weight is not None and self.weight.shape != self.tsdf.shape:
            raise ValueError(f"weight must have shape {self.tsdf.shape}, got {self.weight.shape}")
        self._check_lattice()

    @property
    def shape(self) -> tuple[int, int, int]:
        return self.tsdf.shape

    @property
    def world_from_grid(self) -> np.ndarray:
        """(4, 4) maps voxel indices (i, j, k, 1) to world metres; voxel centres at integers."""
        m = np.eye(4)
        m[:3, :3] = self.axes * self.voxel_size
        m[:3, 3] = self.origin
        return m

    @property
    def grid_from_world(self) -> np.ndarray:
        """(4, 4) inverse of :attr:`world_from_grid`."""
        m = np.eye(4)
        m[:3, :3] = self.axes.T / self.voxel_size
        m[:3, 3] = -self.axes.T @ self.origin / self.voxel_size
        return m

    @property
    def extent(self) -> np.ndarray:
        """(3,) size of the grid along its x, y, z axes, metres."""
        return np.array(self.shape) * self.voxel_size


@dataclass(frozen=True, eq=False)
class BlockGrid(_Lattice):
    """One fused level as Open3D keeps it: only its allocated blocks of ``b^3`` voxels (sparse).

    Voxel ``(i, j, k)`` of block ``n`` is the lattice voxel ``keys[n] * b + (i, j, k)``, whose centre
    is at ``origin + voxel_size * axes @ lattice_index`` (the same conventions as :class:`VoxelGrid`;
    lattice voxel 0 need not be allocated). Voxels outside every block were never fused; voxels
    inside one with zero weight were not seen either.
    """

    keys: np.ndarray  #: (N, 3) int64 block coordinates
    tsdf: np.ndarray  #: (N, b, b, b) float32 voxel units in [-3, 3], indexed [block, x, y, z]
    weight: np.ndarray  #: (N, b, b, b) float32 fusion weight (0 = no TSDF sample)
    voxel_size: float  #: metres
    origin: np.ndarray  #: (3,) world position of the centre of lattice voxel (0, 0, 0), metres
    axes: np.ndarray = field(default_factory=lambda: np.eye(3))  #: (3, 3) lattice x, y, z in world, as columns
    color: np.ndarray | None = None  #: (N, b, b, b, 3) uint8 fused RGB (may be a strided view), or None

    def __post_init__(self):
        n = len(self.keys)
        if self.keys.shape != (n, 3) or not np.issubdtype(self.keys.dtype, np.integer):
            raise ValueError(f"keys must be (N, 3) integers, got {self.keys.dtype} {self.keys.shape}")
        b = self.tsdf.shape[1] if self.tsdf.ndim == 4 else 0
        if self.tsdf.shape != (n, b, b, b) or b == 0 or self.tsdf.dtype != np.float32:
            raise ValueError(f"tsdf must be ({n}, b, b, b) float32, got {self.tsdf.dtype} {self.tsdf.shape}")
        if self.weight.shape != self.tsdf.shape:
            raise ValueError(f"weight must have shape {self.tsdf.shape}, got {self.weight.shape}")
        if self.color is not None and self.color.shape != self.tsdf.shape + (3,):
            raise ValueError(f"color must have shape {self.tsdf.shape + (3,)}, got {self.color.shape}")
        self._check_lattice()

    @property
    def block_resolution(self) -> int:
        return self.tsdf.shape[1]

    def __len__(self) -> int:
        return len(self.keys)


@dataclass(frozen=True, eq=False)
class GridHierarchy:
    """The fused grids at ScanComplete's hierarchy levels, finest first.

    Level ``l`` has voxel size ``levels[0].voxel_size * 2**l``, shape ``levels[0].shape // 2**l``
    and is nested in the finer ones: coarse voxel ``I`` covers fine voxels ``2I`` and ``2I + 1``
    along each axis.
    """

    levels: tuple[VoxelGrid, ...]
    world_from_aligned: np.ndarray  #: (4, 4) rigid: gravity-aligned frame (y up, floor at y=0) to world

    @property
    def aligned_from_world(self) -> np.ndarray:
        return _rigid_inverse(self.world_from_aligned)

    @property
    def finest(self) -> VoxelGrid:
        return self.levels[0]
