"""TSDF fusion with Open3D's VoxelBlockGrid, and export to ScanComplete's dense grids.

Frames are fused directly in the gravity-aligned frame (``world_from_aligned``, found by a
survey pass, see :mod:`complete.pipeline`), so the dense grids are copied out of Open3D's
blocks without any resampling.

Each hierarchy level has its own VoxelBlockGrid at its own voxel size, truncated at 3 of its
voxels (ScanComplete's encoding: the truncation is in voxels, so a coarse level cannot be derived
from a finer one). Level 0 also fuses colour. Level ``l``'s lattice is shifted by
``(2**l - 1) / 2`` finest voxels so that each coarse voxel is centred on the 2x2x2 finer voxels
it covers.

Known space. Open3D allocates blocks near surfaces only, and integration updates every voxel of
an allocated block that lies in front of the observed depth (or within the truncation band
behind it). So a voxel that a camera saw through is marked observed exactly when its block is
allocated. The coarsest level therefore allocates, besides the surface band, every block that the
camera rays cross on their way to the surface (rays through a strided pixel subset): free-space
carving done by Open3D's own kernel, at 1/64 of the finest level's voxel count. Finer levels take
observed free space from their parents: a voxel is free when its parent's observed distance in
front of the surface exceeds its own truncation plus its offset from the parent's centre
(:func:`children_within_truncation`, see :meth:`TSDFFusion.export`).

Block allocation runs on a strided copy of the depth image (blocks are 8 voxels wide at level 0
by default, 38 cm at 4.7 cm voxels, far wider than a pixel's footprint); integration uses the full
image. Open3D's kernel visits every voxel of every block in view, and the truncation band is only
6 voxels thick, so 8^3 blocks integrate faster than Open3D's usual 16^3 (1.3-1.6x on the HoloLens
scan, see benchmarks/bench_fusion.py).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from reconstruct.frame_warnings import FrameWarnings, note
from reconstruct.runtime.errors import DependencyError, InputError, SettingError
from reconstruct.types import TRUNCATION_VOXELS, BlockGrid, GridHierarchy, RGBDFrame, VoxelGrid

log = logging.getLogger(__name__)


@dataclass
class FusionConfig:
    """How frames are fused into the hierarchy's grids."""

    voxel_size: float = 0.047
    """Finest (level 0) voxel size in metres; level l has voxel_size * 2**l (ScanComplete: 4.7 cm)."""
    levels: int = 3
    """Number of hierarchy levels (ScanComplete uses 3: 4.7, 9.4 and 18.8 cm)."""
    max_depth: float = 4.0
    """Depth beyond this many metres is ignored (Kinect-class and HoloLens depth degrade past 4 m)."""
    block_resolution: int = 8
    """Voxels per side of a level-0 Open3D voxel block; coarser levels keep the block's size in
    metres, down to 4 voxels per side."""
    device: str = "cpu"
    """Open3D device for fusion: 'cpu', 'cuda' or 'cuda:N'."""
    carve_pixel_stride: int = 0
    """Free-space carving casts rays through every n-th pixel; 0 picks it so that neighbouring rays
    are a block apart at max_depth."""
    padding: float = 0.2
    """Metres of margin around the fused geometry in the exported dense grids."""
    min_surface_weight: float = 2.0
    """Surface samples seen fewer times than this are ignored for the bounds and gravity (outliers)."""
    initial_blocks: int = 1000
    """Initial capacity of each level's block hashmap; Open3D grows it as needed."""

    def __post_init__(self):
        if not 0.002 <= self.voxel_size <= 1.0:
            raise SettingError(f"{{}} must be between 0.002 and 1 m, got {self.voxel_size}", "voxel_size")
        if not 1 <= self.levels <= 5:
            raise SettingError(f"{{}} must be 1-5, got {self.levels}", "levels")
        if not 0 < self.max_depth < np.inf:
            raise SettingError(f"{{}} must be a positive number of metres, got {self.max_depth}", "max_depth")

    def level_voxel_size(self, level: int) -> float:
        return self.voxel_size * 2 ** level

    def level_block_resolution(self, level: int) -> int:
        return max(4, self.block_resolution // 2 ** level)

    def level_shift(self, level: int) -> float:
        """Offset of level ``level``'s lattice in the aligned frame, metres (same on every axis)."""
        return (2 ** level - 1) / 2 * self.voxel_size


def open3d_device(name: str):
    """An ``open3d.core.Device`` for 'cpu', 'cuda' or 'cuda:N', checked to exist."""
    import open3d.core as o3c

    kind, _, index = name.lower().partition(":")
    if kind == "cpu":
        return o3c.Device("CPU:0")
    if kind == "cuda":
        if not o3c.cuda.is_available():
            raise DependencyError("device 'cuda' was asked for, but this Open3D build sees no CUDA device; "
                                  "install the CUDA build of open3d (see the README) or use --device cpu")
        return o3c.Device(f"CUDA:{index or 0}")
    raise InputError(f"device must be 'cpu', 'cuda' or 'cuda:N', got {name!r}")


@dataclass(frozen=True)
class SurfaceSamples:
    """Points on the fused surface, in the input's world frame."""

    points: np.ndarray  #: (N, 3) float64 metres
    normals: np.ndarray  #: (N, 3) float64 unit, pointing out of the surface (towards free space)


#: Blocks allocated per block face of surveyed surface. The survey (24 frames, a few surface voxels
#: each) sees a fraction of the scan; calibrated on the HoloLens scan, where it saw 12 m^2 and
#: fusion at 2 cm allocated 2,470 level-0 blocks of 16^3 voxels (32 cm; twice that for carving).
#: With today's 8^3 blocks (16 cm) it allocates 9,679 against the 14,000 this factor reserves.
BLOCKS_PER_SURVEY_AREA = 30

#: :meth:`TSDFFusion.surface_samples` reads the box around a level's blocks densely; a box of more
#: voxels than this (3.2 GB of TSDF and weight; 100 x 30 x 130 m at the survey's 9.4 cm) holds no
#: building but frames with wrong poses.
MAX_SURFACE_BOX_VOXELS = 400_000_000


#: How far (in blocks) around each free-space sample the carving level allocates blocks. Half a
#: block needs 8x fewer samples than the quarter block used before (rays and samples both twice as
#: far apart), for the same known space on the HoloLens scan (see bench_fusion.py).
CARVE_REACH_BLOCKS = 0.5


def reserved_blocks(config: FusionConfig, level: int, carve: bool, surface_area_m2: float | None) -> int:
    """Blocks that :class:`TSDFFusion` reserves for level ``level`` up front (Open3D allocates and
    zeroes all of them at once): ``BLOCKS_PER_SURVEY_AREA`` per block face of surveyed surface,
    twice that at the carving level."""
    blocks = config.initial_blocks
    if surface_area_m2:
        side = config.level_block_resolution(level) * config.level_voxel_size(level)
        carving = 2 if carve and level == config.levels - 1 else 1
        blocks = max(blocks, int(np.ceil(BLOCKS_PER_SURVEY_AREA * carving * surface_area_m2 / side ** 2)))
    return blocks


def block_bytes(config: FusionConfig, level: int, color: bool) -> int:
    """Bytes of one Open3D voxel block of level ``level``: float32 tsdf and weight per voxel, and
    float32 RGB at level 0 with colour."""
    channels = 2 + (3 if color and level == 0 else 0)
    return config.level_block_resolution(level) ** 3 * channels * 4


def _translation(offset) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = offset
    return m


class TSDFFusion:
    """Integrates :class:`RGBDFrame` s into one VoxelBlockGrid per hierarchy level.

    Args:
        config: see :class:`FusionConfig`.
        world_from_aligned: (4, 4) rigid transform of the frame to fuse in (y up, floor at 0);
            identity fuses in the input's world frame.
        color: fuse colour into level 0.
        carve: carve observed free space (off for a quick survey of the surfaces).
        surface_area_m2: expected visible surface area (from a survey); sizes the block pools up
            front, since growing an Open3D hashmap copies every block allocated so far.
        warnings: where skipped frames are noted, folded per kind (see
            :mod:`reconstruct.frame_warnings`); None logs a warning per frame.
    """

    def __init__(self, config: FusionConfig | None = None, world_from_aligned=None, color: bool = True,
                 carve: bool = True, surface_area_m2: float | None = None, warnings: FrameWarnings | None = None):
        import open3d as o3d
        import open3d.core as o3c

        self.config = config or FusionConfig()
        self._o3d, self._o3c = o3d, o3c
        self.device = open3d_device(self.config.device)
        self.world_from_aligned = np.eye(4) if world_from_aligned is None else np.asarray(world_from_aligned, float)
        self.aligned_from_world = np.linalg.inv(self.world_from_aligned)
        self.with_color = color
        self.warnings = warnings
        # The coarsest level carves free space; finer levels inherit it (see export).
        self.carve_level = self.config.levels - 1 if carve else None
        self.grids = []
        # lattice_from_world[l]: world metres to the metric frame of level l's Open3D lattice.
        self.lattice_from_world = []
        for level in range(self.config.levels):
            blocks = reserved_blocks(self.config, level, carve, surface_area_m2)
            names, dtypes, channels = ["tsdf", "weight"], [o3c.float32, o3c.float32], [1, 1]
            if level == 0 and color:
                names.append("color"), dtypes.append(o3c.float32), channels.append(3)
            self.grids.append(o3d.t.geometry.VoxelBlockGrid(
                names, dtypes, channels, self.config.level_voxel_size(level),
                self.config.level_block_resolution(level), blocks, self.device))
            shift = _translation(-np.full(3, self.config.level_shift(level)))
            self.lattice_from_world.append(shift @ self.aligned_from_world)
        self.camera_poses: list[np.ndarray] = []
        self._ray_cache: dict = {}

    @property
    def frames_fused(self) -> int:
        return len(self.camera_poses)

    # -- integration ---------------------------------------------------------------------------
    def integrate(self, frame: RGBDFrame) -> bool:
        """Fuse one frame into every level. Returns False (and skips it) if its depth is all invalid."""
        o3d, o3c, cfg = self._o3d, self._o3c, self.config
        depth = frame.depth
        if not ((depth > 0) & (depth <= cfg.max_depth)).any():
            why = (f"all depth is beyond max_depth {cfg.max_depth:g} m (a wrong depth scale?); frame skipped"
                   if (depth > 0).any()
                   else "depth is 0 (invalid) everywhere; frame skipped")
            note(self.warnings, log, why, frame.name or "frame")
            return False
        self.camera_poses.append(frame.pose)
        intrinsic = o3c.Tensor(frame.intrinsics.matrix, o3c.float64)
        depth_image = o3d.t.geometry.Image(o3c.Tensor.from_numpy(np.ascontiguousarray(depth)).to(self.device))
        color_image = None
        if self.with_color:
            # Open3D takes uint8 colour only beside uint16 depth: float in [0, 1], in one pass.
            color = np.multiply(frame.color, np.float32(1 / 255), dtype=np.float32)
            color_image = o3d.t.geometry.Image(o3c.Tensor.from_numpy(color).to(self.device))
        for level, grid in enumerate(self.grids):
            lattice_pose = self.lattice_from_world[level] @ frame.pose
            extrinsic = o3c.Tensor(np.linalg.inv(lattice_pose), o3c.float64)
            if level == self.carve_level:
                blocks = grid.compute_unique_block_coordinates(
                    self._carving_samples(frame, lattice_pose, level),
                    trunc_voxel_multiplier=CARVE_REACH_BLOCKS * cfg.level_block_resolution(level))
            else:
                small, small_k = self._strided_depth(frame, 2 ** (level + 1))
                blocks = grid.compute_unique_block_coordinates(
                    small, small_k, extrinsic, 1.0, cfg.max_depth, TRUNCATION_VOXELS)
            if color_image is not None and level == 0:
                grid.integrate(blocks, depth_image, color_image, intrinsic, intrinsic, extrinsic,
                               1.0, cfg.max_depth, TRUNCATION_VOXELS)
            else:
                grid.integrate(blocks, depth_image, intrinsic, extrinsic, 1.0, cfg.max_depth,
                               TRUNCATION_VOXELS)
        return True

    def _strided_depth(self, frame: RGBDFrame, stride: int):
        """Every ``stride``-th depth pixel and the matching intrinsics, for block allocation."""
        o3d, o3c = self._o3d, self._o3c
        k = frame.intrinsics
        stride = max(1, min(stride, k.width // 16, k.height // 16))
        small = np.ascontiguousarray(frame.depth[::stride, ::stride])
        matrix = np.array([[k.fx / stride, 0, k.cx / stride], [0, k.fy / stride, k.cy / stride], [0, 0, 1]])
        image = o3d.t.geometry.Image(o3c.Tensor.from_numpy(small).to(self.device))
        return image, o3c.Tensor(matrix, o3c.float64)

    def _carving_samples(self, frame: RGBDFrame, lattice_pose: np.ndarray, level: int):
        """Points along camera rays, from the camera to the truncation band behind the surface.

        Each sample allocates the blocks within ``CARVE_REACH_BLOCKS`` blocks of it (Open3D's
        allocation radius), so samples are twice that apart along each ray (every point of a ray is
        within reach of one) and rays twice that apart at ``max_depth``. Each ray gets only the
        samples it needs.
        """
        o3d, o3c, cfg = self._o3d, self._o3c, self.config
        voxel = cfg.level_voxel_size(level)
        reach = CARVE_REACH_BLOCKS * cfg.level_block_resolution(level) * voxel
        s = cfg.carve_pixel_stride or int(np.clip(2 * reach * frame.intrinsics.fx / cfg.max_depth, 2, 64))
        key = (frame.intrinsics, s)
        if key not in self._ray_cache:
            self._ray_cache[key] = frame.intrinsics.pixel_rays(s)
        rays = self._ray_cache[key]
        depth = frame.depth[s // 2:: s, s // 2:: s][: rays.shape[0], : rays.shape[1]]
        keep = (depth > 0) & (depth <= cfg.max_depth)
        rays, depth = rays[keep], depth[keep].astype(np.float64)
        if len(depth) == 0:
            rays, depth = np.zeros((1, 3)), np.zeros(1)
        step = 2 * reach
        far = np.minimum(depth + TRUNCATION_VOXELS * voxel, cfg.max_depth)
        count = np.ceil(far / step).astype(np.int64) + 1  # samples 0, step, ..., and far itself
        ray = np.repeat(np.arange(len(far)), count)
        first = np.repeat(np.cumsum(count) - count, count)
        t = np.minimum((np.arange(len(ray)) - first) * step, far[ray])
        directions = rays @ lattice_pose[:3, :3].T  # z-depth 1 along each ray, lattice frame
        points = directions[ray] * t[:, None] + lattice_pose[:3, 3]
        return o3d.t.geometry.PointCloud(o3c.Tensor(points.astype(np.float32)).to(self.device))

    # -- read-out ------------------------------------------------------------------------------
    def surface_samples(self, level: int | None = None) -> SurfaceSamples:
        """Surface points and normals, world frame (default level: 1, or 0 if it is the only one).

        One sample per voxel within one voxel of the zero crossing, seen at least
        ``min_surface_weight`` times; normals are the TSDF gradient (towards free space).
        """
        if level is None:
            level = min(1, self.config.levels - 1)
        empty = SurfaceSamples(np.zeros((0, 3)), np.zeros((0, 3)))
        start, shape = self._block_bounds(level)
        if start is None:
            return empty
        if np.prod(shape, dtype=np.float64) > MAX_SURFACE_BOX_VOXELS:
            size = np.array(shape) * self.config.level_voxel_size(level)
            raise InputError(f"the fused frames span {size[0]:.0f} x {size[1]:.0f} x {size[2]:.0f} m, more than a building: "
                             f"the camera poses are probably wrong (a pose far from the others, poses in "
                             f"millimetres, or a trajectory that tracking lost)")
        dense = self._dense_level(level, start, shape, names=("tsdf", "weight"))
        tsdf, weight = dense["tsdf"], dense["weight"]
        observed = weight >= self.config.min_surface_weight
        # Central differences need both neighbours observed.
        inner = observed.copy()
        for axis in range(3):
            inner &= np.roll(observed, 1, axis) & np.roll(observed, -1, axis)
        near = inner & (np.abs(tsdf) <= 1.0 / TRUNCATION_VOXELS)
        near[[0, -1], :, :] = near[:, [0, -1], :] = near[:, :, [0, -1]] = False
        idx = np.argwhere(near)
        if len(idx) == 0:
            return empty
        x, y, z = idx.T
        gradient = np.stack([tsdf[x + 1, y, z] - tsdf[x - 1, y, z], tsdf[x, y + 1, z] - tsdf[x, y - 1, z],
                             tsdf[x, y, z + 1] - tsdf[x, y, z - 1]], axis=1).astype(np.float64)
        norm = np.linalg.norm(gradient, axis=1)
        ok = norm > 1e-6
        normals = gradient[ok] / norm[ok, None]
        voxel = self.config.level_voxel_size(level)
        distance = tsdf[x, y, z][ok, None] * TRUNCATION_VOXELS * voxel
        points = (idx[ok] + start) * voxel - distance * normals  # projected onto the zero crossing
        world_from_lattice = np.linalg.inv(self.lattice_from_world[level])
        return SurfaceSamples(points @ world_from_lattice[:3, :3].T + world_from_lattice[:3, 3],
                              normals @ world_from_lattice[:3, :3].T)

    def blocks(self, level: int = 0, color: bool = True) -> BlockGrid:
        """Level ``level``'s allocated blocks, copied out of Open3D: tsdf in voxel units, and the
        fused colour at level 0 (unless ``color`` is False)."""
        cfg = self.config
        grid = self.grids[level]
        index, keys = self._active_keys(level)
        # Open3D lays a block out as (z, y, x, channel); ours are [x, y, z].
        tsdf = self._active(grid.attribute("tsdf"), index)[..., 0].transpose(0, 3, 2, 1)
        tsdf = np.multiply(tsdf, np.float32(TRUNCATION_VOXELS), out=np.empty(tsdf.shape, np.float32))
        weight = np.ascontiguousarray(self._active(grid.attribute("weight"), index)[..., 0].transpose(0, 3, 2, 1))
        rgb = None
        if color and level == 0 and self.with_color:
            # A transposed view: the mesh reads the colour of a few voxels, so no copy to [x, y, z].
            rgb = fused_color(self._active(grid.attribute("color"), index)).transpose(0, 3, 2, 1, 4)
        rotation = self.world_from_aligned[:3, :3]
        origin = rotation @ np.full(3, cfg.level_shift(level)) + self.world_from_aligned[:3, 3]
        return BlockGrid(keys, tsdf, weight, cfg.level_voxel_size(level), origin, rotation, rgb)

    def fused_voxels(self, level: int = 0) -> int:
        """Voxels of level ``level`` that received a TSDF sample."""
        hashmap = self.grids[level].hashmap()
        return int(np.count_nonzero(self._active(self.grids[level].attribute("weight"), hashmap.active_buf_indices())))

    def _active_keys(self, level: int):
        """Level ``level``'s active buffer indices (an Open3D tensor, for :meth:`_active`) and the
        (N, 3) int64 keys of those blocks."""
        hashmap = self.grids[level].hashmap()
        index = hashmap.active_buf_indices()
        return index, self._active(hashmap.key_tensor(), index).astype(np.int64)

    def _active(self, tensor, index) -> np.ndarray:
        """The rows ``index`` (active buffer indices) of an Open3D tensor, as a numpy array."""
        if self.device.get_type() == self._o3c.Device.DeviceType.CPU:
            return tensor.numpy()[index.numpy()]  # numpy's gather is ~20x faster than Open3D's on CPU
        return tensor[index.to(self._o3c.int64)].cpu().numpy()

    def _block_bounds(self, level: int):
        """(start, shape) in lattice voxels of the box around every allocated block of a level."""
        br = self.config.level_block_resolution(level)
        _, keys = self._active_keys(level)
        if len(keys) == 0:
            return None, None
        lo, hi = keys.min(axis=0), keys.max(axis=0) + 1
        return lo * br, tuple(int(v) for v in (hi - lo) * br)

    def _dense_level(self, level: int, start: np.ndarray, shape: tuple[int, int, int], names=None):
        """Level ``level``'s voxels with lattice indices ``start + [0, shape)`` as dense arrays.

        Returns ``{name: array}`` with tsdf (Open3D's, in [-1, 1]) and weight as (X, Y, Z) float32
        and, at level 0, color as (X, Y, Z, 3) uint8; unallocated voxels read 0.
        """
        grid, br = self.grids[level], self.config.level_block_resolution(level)
        if names is None:
            names = ["tsdf", "weight"] + (["color"] if level == 0 and self.with_color else [])
        out = {n: np.zeros(shape + (3,), np.uint8) if n == "color" else np.zeros(shape, np.float32)
               for n in names}
        index, keys = self._active_keys(level)
        attrs = {n: self._active(grid.attribute(n), index) for n in names}  # (blocks, z, y, x, C)
        if "color" in attrs:  # converted for all blocks at once, then copied block by block
            attrs["color"] = fused_color(attrs["color"])
        size = np.array(shape)
        # One slice copy per block and attribute: far cheaper than scattering every voxel.
        for row, first in enumerate((keys * br - start).tolist()):
            lo = [max(0, -f) for f in first]
            hi = [min(br, n - f) for f, n in zip(first, size)]
            if any(h <= l for l, h in zip(lo, hi)):
                continue
            window = tuple(slice(f + l, f + h) for f, l, h in zip(first, lo, hi))
            for name in names:
                block = attrs[name][row, lo[2]:hi[2], lo[1]:hi[1], lo[0]:hi[0]].transpose(2, 1, 0, 3)
                out[name][window] = block if name == "color" else block[..., 0]
        return out

    def export(self, surface: SurfaceSamples | None = None, bounds=None) -> GridHierarchy:
        """Dense grids of every level, bounded by the fused geometry plus padding.

        ``bounds``: a (2, 3) min and max corner in the aligned frame, metres, that the grids must
        cover instead (no padding is added): scenes with known extents, such as training scenes.

        The finest grid's shape is a multiple of ``2**levels`` and its first voxel a multiple of
        ``2**(levels-1)`` on the lattice, so every level nests exactly in the finer ones. Levels are
        exported coarsest first: each carves the free space its parent observed
        (:meth:`_export_level`).
        """
        start0, dims = self._nested_box(*self._export_corners(surface, bounds))
        levels: list[VoxelGrid] = []
        parent_free = None
        for level in reversed(range(self.config.levels)):
            factor = 2 ** level
            grid, parent_free = self._export_level(level, start0 // factor, tuple(int(d) for d in dims // factor),
                                                   parent_free)
            levels.append(grid)
        return GridHierarchy(tuple(reversed(levels)), self.world_from_aligned.copy())

    def export_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The min and max corner (aligned frame, metres) that :meth:`export` covers by default:
        the fused surface plus padding. Another fusion exported with these ``bounds`` lands on the
        same voxels."""
        return self._export_corners(None, None)

    def _export_corners(self, surface: SurfaceSamples | None, bounds) -> tuple[np.ndarray, np.ndarray]:
        """The min and max corner, aligned frame, metres, that the grids cover: ``bounds`` (checked),
        else the fused surface (``surface``, or this fusion's own) plus ``padding``."""
        cfg = self.config
        if bounds is not None:
            lo, hi = (np.asarray(b, float) for b in bounds)
            if lo.shape != (3,) or hi.shape != (3,) or np.any(hi <= lo):
                raise InputError(f"export bounds must be a min and a max corner (3 values each, max > min), "
                                 f"got {bounds!r}")
            return lo, hi
        surface = surface if surface is not None else self.surface_samples()
        if len(surface.points) == 0:
            raise InputError(f"no surface was fused from {self.frames_fused} frame(s) with depth: the "
                             f"depth is empty, or no place was seen at least {cfg.min_surface_weight:g} times")
        points = surface.points @ self.aligned_from_world[:3, :3].T + self.aligned_from_world[:3, 3]
        return points.min(axis=0) - cfg.padding, points.max(axis=0) + cfg.padding

    def _nested_box(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The finest level's first lattice voxel and (3,) shape covering ``lo``..``hi``, rounded so
        that every coarser level nests in it (see :meth:`export`)."""
        cfg = self.config
        coarsest = 2 ** (cfg.levels - 1)
        start0 = np.floor(lo / (cfg.voxel_size * coarsest)).astype(np.int64) * coarsest
        dims = np.ceil((hi / cfg.voxel_size - start0) / (2 * coarsest)).astype(np.int64) * 2 * coarsest
        return start0, dims

    def _export_level(self, level: int, start: np.ndarray, shape: tuple[int, int, int],
                      parent_free: np.ndarray | None) -> tuple[VoxelGrid, np.ndarray | None]:
        """Level ``level``'s dense grid over the lattice voxels ``start + [0, shape)``, and what its
        children inherit (:func:`observed_free_space`; None at level 0).

        ``parent_free``: the next coarser level's observed free space (None for the coarsest). A
        child that its parent saw farther in front of a surface than the child's own truncation is
        free (:func:`children_within_truncation`): this carves the space that only the coarsest
        level's rays crossed.
        """
        cfg = self.config
        voxel = cfg.level_voxel_size(level)
        dense = self._dense_level(level, start, shape)
        seen = dense["weight"] > 0
        tsdf = dense["tsdf"]
        tsdf *= TRUNCATION_VOXELS
        tsdf[~seen] = -TRUNCATION_VOXELS
        known = seen
        if parent_free is not None:
            carved = ~children_within_truncation(parent_free, voxel) & ~seen
            tsdf[carved] = TRUNCATION_VOXELS
            known = seen | carved
        free = observed_free_space(tsdf, seen, voxel, parent_free) if level > 0 else None
        rotation = self.world_from_aligned[:3, :3]
        origin = rotation @ (start * voxel + cfg.level_shift(level)) + self.world_from_aligned[:3, 3]
        return VoxelGrid(tsdf, known, voxel, origin, rotation, dense.get("color"), dense["weight"]), free


def fused_color(raw: np.ndarray) -> np.ndarray:
    """Open3D's fused colour as uint8. Open3D keeps it in [0, 255] even when frames are float in
    [0, 1]: a weighted mean of values in [0, 255], so adding 0.5 and truncating rounds it, with no
    clipping (one pass, 5x faster than clip and astype)."""
    out = np.empty(raw.shape, np.uint8)
    np.add(raw, np.float32(0.5), out=out, casting="unsafe")
    return out


#: A child voxel's centre lies within sqrt(3)/2 of its own voxel size from its parent's centre.
CHILD_OFFSET = float(np.sqrt(3) / 2)


def upsample2(parent: np.ndarray) -> np.ndarray:
    """Each parent voxel copied onto the 2x2x2 children it covers."""
    return parent.repeat(2, 0).repeat(2, 1).repeat(2, 2)


def children_within_truncation(parent_distance: np.ndarray, voxel_size: float) -> np.ndarray:
    """Coarse-to-fine pruning: (2X, 2Y, 2Z) bool, False for the children of (X, Y, Z) parent voxels
    that are certainly farther from a surface than their truncation (``TRUNCATION_VOXELS`` of their
    own ``voxel_size``, metres), given each parent's distance to it in metres (a lower bound will
    do; -inf where nothing is known, inf where nothing is near).

    A child's centre lies within ``CHILD_OFFSET`` of its own voxel size from its parent's, and
    moving a point changes its distance by at most as much, so a child whose parent is farther than
    the child's truncation plus that offset is beyond its truncation too. Fusion carves free space
    with it (:meth:`TSDFFusion.export`), training targets skip distance queries with it.
    """
    return upsample2(parent_distance < (TRUNCATION_VOXELS + CHILD_OFFSET) * voxel_size)


def observed_free_space(tsdf: np.ndarray, seen: np.ndarray, voxel_size: float,
                        parent_free: np.ndarray | None) -> np.ndarray:
    """(X, Y, Z) float32 metres that each voxel was observed in front of a surface, -inf where
    none: its own positive TSDF (voxel units) where ``seen``, or at least its parent's
    ``parent_free`` less the voxel's offset from the parent's centre."""
    free = np.where(seen & (tsdf > 0), tsdf * voxel_size, -np.inf).astype(np.float32)
    if parent_free is not None:
        free = np.maximum(free, upsample2(parent_free) - CHILD_OFFSET * voxel_size)
    return free

