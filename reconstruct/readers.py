"""Readers for common RGB-D dataset layouts.

:func:`load_frames` reads a sequence's metadata (file lists, poses, intrinsics) at once, so
bad input fails before any fusion starts, and decodes the images lazily, one frame at a time:
a 5,000-frame scan is never held in memory.

Supported layouts (``format=``):

========== ==================================================================================
``tum``     TUM RGB-D: ``rgb.txt``, ``depth.txt``, ``groundtruth.txt``; depth / 5000 = metres
``7scenes`` 7-Scenes / 3DMatch / tsdf-fusion: ``frame-XXXXXX.{color.png|color.jpg,depth.png,
            pose.txt}``, optional ``camera-intrinsics.txt``; depth in mm, 0 and 65535 invalid
``scannet`` ScanNet export (SensReader): ``color/``, ``depth/``, ``pose/``,
            ``intrinsic/intrinsic_depth.txt``; colour resized to the depth resolution
``redwood`` Open3D / Redwood: ``color/`` or ``image/``, ``depth/``, a trajectory ``.log``,
            a PinholeCameraIntrinsic ``.json``; depth in mm
``dvmvs``   DeepVideoMVS: ``images/``, ``depth/``, ``poses.txt`` (a flattened 4x4
            camera-to-world per line), ``K.txt``; depth in mm
========== ==================================================================================
"""
from __future__ import annotations

import json
import logging
import os
import re
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np

from .errors import InputError
from .types import Intrinsics, RGBDFrame, check_pose

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
#: TUM's association tolerance (the benchmark's ``associate.py`` default), seconds.
TUM_MAX_GAP_S = 0.02
#: Calibrated TUM cameras, picked by the sequence name (TUM RGB-D "File Formats" page).
TUM_CAMERAS = {
    "freiburg1": (517.3, 516.5, 318.6, 255.3),
    "freiburg2": (520.9, 521.0, 325.1, 249.7),
    "freiburg3": (535.4, 539.2, 320.1, 247.6),
}
#: The PrimeSense / Kinect default that TUM, Redwood and Open3D fall back to.
KINECT_DEFAULT = (525.0, 525.0, 319.5, 239.5)
#: 7-Scenes publishes these for its Kinect depth camera.
SEVEN_SCENES_DEFAULT = (585.0, 585.0, 320.0, 240.0)


@dataclass(frozen=True)
class FrameRecord:
    """Where one frame's files are and its pose; no pixels."""

    color_path: Path
    depth_path: Path
    pose: np.ndarray  #: (4, 4) camera-to-world
    timestamp: float | None = None


@dataclass(frozen=True)
class DecodeOptions:
    """How a layout's raw images become an :class:`RGBDFrame`."""

    intrinsics: Intrinsics
    depth_scale: float  #: raw depth units per metre
    max_depth: float | None = None  #: metres; farther depth reads invalid
    invalid_depth: tuple[int, ...] = (0,)  #: raw values that mean "no depth"
    resize_color: bool = False  #: resample colour to the depth resolution (ScanNet)


def decode_depth(record: FrameRecord, options: DecodeOptions) -> np.ndarray:
    """(H, W) float32 metres of one frame, 0 = invalid."""
    raw = read_depth_png(record.depth_path)
    depth = raw.astype(np.float32) * np.float32(1.0 / options.depth_scale)
    for value in options.invalid_depth:
        if value:
            depth[raw == value] = 0.0
    if options.max_depth is not None:
        depth[depth > options.max_depth] = 0.0
    k = options.intrinsics
    if depth.shape != (k.height, k.width):
        raise InputError(f"{record.depth_path}: depth is {depth.shape[1]}x{depth.shape[0]} but the "
                         f"sequence's intrinsics are for {k.width}x{k.height}")
    return depth


def decode_frame(record: FrameRecord, options: DecodeOptions) -> RGBDFrame:
    """Read and check one frame's images."""
    depth = decode_depth(record, options)
    color = read_color(record.color_path)
    height, width = depth.shape
    if options.resize_color and color.shape[:2] != depth.shape:
        color = _resize(color, width, height)
    if color.shape[:2] != depth.shape:
        raise InputError(f"{record.color_path}: color is {color.shape[1]}x{color.shape[0]} but its depth "
                         f"{record.depth_path.name} is {width}x{height}; they must be registered at the "
                         f"same size")
    return RGBDFrame(color, depth, options.intrinsics, record.pose, name=str(record.depth_path),
                     timestamp=record.timestamp)


class FrameSequence(Sequence):
    """A lazy, re-iterable sequence of :class:`RGBDFrame`: images are decoded on access.

    Iterating decodes a batch of frames at a time on ``workers`` threads (PNG and JPEG decoding is
    up to half of a reconstruction's time, and the decoders release the GIL), then hands them out
    one by one; ``workers=0`` decodes in the calling thread. See :func:`decode_batches`.
    """

    def __init__(self, records: list[FrameRecord], options: DecodeOptions, format: str = "",
                 root: Path | None = None, workers: int | None = None):
        if not records:
            raise InputError(f"{root}: no frames found ({format} layout)")
        self.records = records
        self.options = options
        self.format = format
        self.root = root
        self.workers = default_workers() if workers is None else workers

    @property
    def intrinsics(self) -> Intrinsics:
        return self.options.intrinsics

    def __len__(self) -> int:
        return len(self.records)

    def __getitem__(self, index):
        if isinstance(index, slice):
            return FrameSequence(self.records[index], self.options, self.format, self.root, self.workers)
        return decode_frame(self.records[index], self.options)

    def __iter__(self) -> Iterator[RGBDFrame]:
        yield from decode_batches(self.records, partial(decode_frame, options=self.options), self.workers)

    def depth_frame(self, index: int) -> RGBDFrame:
        """Frame ``index`` with its depth only (colour left black): half the decoding work."""
        record = self.records[index]
        depth = decode_depth(record, self.options)
        color = np.broadcast_to(np.zeros((1, 1, 3), np.uint8), depth.shape + (3,))
        return RGBDFrame(color, depth, self.intrinsics, record.pose, name=str(record.depth_path),
                         timestamp=record.timestamp)

    def depth_frames(self, indices) -> Iterator[RGBDFrame]:
        """:meth:`depth_frame` of each index in turn, decoded in batches like iteration."""
        yield from decode_batches([int(i) for i in indices], self.depth_frame, self.workers)

    @property
    def poses(self) -> np.ndarray:
        """(N, 4, 4) camera-to-world poses, without decoding any image."""
        return np.stack([r.pose for r in self.records])

    def __repr__(self) -> str:
        return f"FrameSequence({self.format}, {len(self)} frames, {self.root})"


#: Frames each decoding thread decodes per batch; a batch holds about 1.5 MB per VGA frame.
FRAMES_PER_WORKER = 8


def default_workers() -> int:
    """Decoding threads: one per core, up to 8."""
    return max(1, min(8, os.cpu_count() or 1))


def decode_batches(items: list, decode, workers: int) -> Iterator:
    """``decode(item)`` for each item, in order: ``FRAMES_PER_WORKER * workers`` items at a time,
    decoded on ``workers`` threads, then yielded.

    A batch is decoded while the consumer waits, not while it works. Open3D's integration already
    keeps every core busy (its TBB threads), and decoding beside it slowed a 2-core run down:
    3.6 s against 3.0-3.2 s in batches for the HoloLens scan at 2 cm.
    """
    if workers < 1 or len(items) < 2:
        yield from map(decode, items)
        return
    from concurrent.futures import ThreadPoolExecutor

    size = FRAMES_PER_WORKER * workers
    with ThreadPoolExecutor(workers, thread_name_prefix="decode") as pool:
        for start in range(0, len(items), size):
            yield from pool.map(decode, items[start:start + size])


# ---------------------------------------------------------------------------------------------
# Image decoding. Open3D's decoder is about 25% faster than Pillow's here; Pillow runs only to
# explain a failure, since Open3D returns an empty image without saying why.

def _read_o3d(path: Path):
    import open3d as o3d

    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        image = o3d.t.io.read_image(str(path))
    if image.is_empty():
        _explain_unreadable(path)
    return image.as_tensor().numpy()


def _explain_unreadable(path: Path):
    if not path.is_file():
        raise InputError(f"{path}: image file is missing")
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as img:
            img.load()
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as err:
        raise InputError(f"{path}: cannot decode image, the file is corrupt or truncated ({err})") from None
    raise InputError(f"{path}: cannot decode image (expected an 8-bit or 16-bit PNG, or a JPEG)")


def read_depth_png(path: Path) -> np.ndarray:
    """(H, W) uint16 raw depth from a 16-bit single-channel PNG."""
    array = _read_o3d(path)
    if array.dtype != np.uint16 or array.shape[2] != 1:
        raise InputError(f"{path}: depth must be a 16-bit single-channel PNG, got {array.dtype} "
                         f"with {array.shape[2]} channel(s)")
    return array[:, :, 0]


def read_color(path: Path) -> np.ndarray:
    """(H, W, 3) uint8 RGB from an 8-bit PNG or JPEG (grey is replicated, alpha dropped)."""
    array = _read_o3d(path)
    if array.dtype != np.uint8:
        raise InputError(f"{path}: color must be an 8-bit image, got {array.dtype}")
    channels = array.shape[2]
    if channels == 1:
        return np.repeat(array, 3, axis=2)
    if channels == 4:
        return np.ascontiguousarray(array[:, :, :3])
    if channels != 3:
        raise InputError(f"{path}: color must have 1, 3 or 4 channels, got {channels}")
    return array


def _resize(color: np.ndarray, width: int, height: int) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.fromarray(color).resize((width, height), Image.BILINEAR))


def _image_size(path: Path) -> tuple[int, int]:
    """(width, height) from the image header only."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as img:
            return img.size
    except (UnidentifiedImageError, OSError) as err:
        raise InputError(f"{path}: cannot read image header, the file is corrupt ({err})") from None


# ---------------------------------------------------------------------------------------------
# Metadata helpers

def _load_numbers(path: Path, what: str) -> np.ndarray:
    """A text file of whitespace-separated numbers as a 2-D float64 array (one row per line)."""
    if not path.is_file():
        raise InputError(f"{path}: {what} file is missing")
    try:
        return np.loadtxt(path, dtype=np.float64, ndmin=2)
    except ValueError as err:
        raise InputError(f"{path}: {what} must be whitespace-separated numbers ({err})") from None


def _load_matrix(path: Path, shape: tuple[int, ...], what: str) -> np.ndarray:
    values = _load_numbers(path, what)
    if values.size != int(np.prod(shape)):
        raise InputError(f"{path}: {what} must hold {'x'.join(map(str, shape))} numbers, "
                         f"got {values.size} (shape {values.shape})")
    return values.reshape(shape)


def _load_intrinsics(path: Path, width: int, height: int) -> Intrinsics:
    k = _load_numbers(path, "intrinsics")
    if k.shape not in ((3, 3), (4, 4)):
        raise InputError(f"{path}: expected a 3x3 (or 4x4) camera matrix, got shape {k.shape}")
    return Intrinsics.from_matrix(k, width, height, source=str(path))


def _intrinsics_from_tuple(values, width, height) -> Intrinsics:
    fx, fy, cx, cy = values
    return Intrinsics(fx, fy, cx, cy, width, height)


def _natural_key(path: Path):
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", path.name)]


def _list_images(folder: Path) -> list[Path]:
    return sorted((p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES), key=_natural_key)


def _pair_by_stem(colors: list[Path], depths: list[Path], root: Path) -> list[tuple[Path, Path]]:
    by_stem = {p.stem: p for p in colors}
    missing = [d.name for d in depths if d.stem not in by_stem]
    if missing or len(colors) != len(depths):
        raise InputError(f"{root}: {len(colors)} color and {len(depths)} depth images do not pair up by "
                         f"file name" + (f" (no color for {missing[:3]})" if missing else ""))
    return [(by_stem[d.stem], d) for d in depths]


def _require(files: list[Path], folder: Path, what: str) -> list[Path]:
    if not files:
        raise InputError(f"{folder}: holds no {what} (expected {', '.join(IMAGE_SUFFIXES)} files)")
    return files


def _check_count(poses, n_frames: int, source: Path):
    if len(poses) != n_frames:
        raise InputError(f"{source}: has {len(poses)} poses but there are {n_frames} frames; "
                         f"expected one pose per frame")


# ---------------------------------------------------------------------------------------------
# Layouts. Each has a detector (does this folder look like it?) and a loader.

@dataclass(frozen=True)
class _Listing:
    """What a layout's loader finds in a sequence folder, before any image is decoded."""

    records: list[FrameRecord]  #: every frame's files and pose, in order
    intrinsics: Intrinsics  #: of the depth images
    decode: dict  #: the layout's :class:`DecodeOptions` besides the intrinsics (depth_scale, ...)


@dataclass(frozen=True)
class _Layout:
    name: str
    looks_for: str  #: what the detector checks, for the "unknown layout" message
    detect: Callable[[Path], bool]
    load: Callable[[Path], _Listing]


def _detect_tum(root: Path) -> bool:
    return (root / "rgb.txt").is_file() and (root / "depth.txt").is_file()


def _read_tum_list(path: Path) -> list[tuple[float, list[str]]]:
    if not path.is_file():
        raise InputError(f"{path}: TUM index file is missing")
    rows = []
    for number, line in enumerate(path.read_text().splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.split()
        try:
            rows.append((float(parts[0]), parts[1:]))
        except ValueError:
            if not rows:  # an uncommented header line, as some copies of the index files have
                continue
            raise InputError(f"{path}:{number}: expected 'timestamp ...', got {line!r}") from None
    return rows


def _quat_to_matrix(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def tum_pose(values, source: str = "pose") -> np.ndarray:
    """4x4 camera-to-world from TUM's ``tx ty tz qx qy qz qw``."""
    v = np.asarray(values, dtype=np.float64)
    if v.shape != (7,) or not np.all(np.isfinite(v)):
        raise InputError(f"{source}: expected 'tx ty tz qx qy qz qw' (7 finite numbers), got {list(values)}")
    if np.linalg.norm(v[3:]) < 1e-9:
        raise InputError(f"{source}: quaternion has zero length")
    pose = np.eye(4)
    pose[:3, :3] = _quat_to_matrix(v[3:])
    pose[:3, 3] = v[:3]
    return pose


def _interpolate_pose(times: np.ndarray, poses: np.ndarray, quats: np.ndarray, t: float,
                      max_gap: float) -> np.ndarray | None:
    """Pose at ``t`` by linear / spherical interpolation of the two bracketing samples."""
    i = int(np.searchsorted(times, t))
    if i < len(times) and abs(times[i] - t) < 1e-9:
        return poses[i]
    if i == 0 or i == len(times) or times[i] - times[i - 1] > 2 * max_gap:
        return None
    a = (t - times[i - 1]) / (times[i] - times[i - 1])
    q0, q1 = quats[i - 1], quats[i]
    if np.dot(q0, q1) < 0:
        q1 = -q1
    q = (1 - a) * q0 + a * q1  # nlerp: within one 10 ms mocap step it matches slerp to 1e-6
    pose = np.eye(4)
    pose[:3, :3] = _quat_to_matrix(q)
    pose[:3, 3] = (1 - a) * poses[i - 1][:3, 3] + a * poses[i][:3, 3]
    return pose


def _nearest(times: np.ndarray, t: float) -> int:
    i = int(np.searchsorted(times, t))
    if i == len(times) or (i > 0 and t - times[i - 1] < times[i] - t):
        i -= 1
    return i


def associate_tum(rgb, depth, groundtruth, max_gap: float = TUM_MAX_GAP_S, root: Path = Path(".")):
    """Pair each depth image with the nearest colour image and an interpolated pose.

    Returns ``[(timestamp, rgb_file, depth_file, pose)]``; frames with no colour image or
    mocap pose within ``max_gap`` seconds are dropped (the mocap often starts late or ends early).
    """
    rgb_times = np.array([t for t, _ in rgb])
    gt_times = np.array([t for t, _ in groundtruth])
    if len(gt_times) == 0:
        raise InputError(f"{root / 'groundtruth.txt'}: holds no poses")
    gt_poses, gt_quats = [], []
    for t, values in groundtruth:
        pose = tum_pose([float(v) for v in values], source=f"{root / 'groundtruth.txt'} at {t}")
        gt_poses.append(pose)
        q = np.array([float(v) for v in values[3:7]])
        gt_quats.append(q / np.linalg.norm(q))
    gt_poses, gt_quats = np.array(gt_poses), np.array(gt_quats)
    order = np.argsort(gt_times)
    gt_times, gt_poses, gt_quats = gt_times[order], gt_poses[order], gt_quats[order]
    frames = []
    for t, (depth_file, *_) in depth:
        if len(rgb_times) == 0:
            break
        j = _nearest(rgb_times, t)
        if abs(rgb_times[j] - t) > max_gap:
            continue
        pose = _interpolate_pose(gt_times, gt_poses, gt_quats, t, max_gap)
        if pose is None:
            continue
        frames.append((t, rgb[j][1][0], depth_file, pose))
    return frames


def _tum_intrinsics(root: Path, width: int, height: int) -> Intrinsics:
    for name in ("K.txt", "intrinsics.txt", "kinect_params.txt"):
        if (root / name).is_file():
            log.info("TUM intrinsics from %s", root / name)
            return _load_intrinsics(root / name, width, height)
    for key, values in TUM_CAMERAS.items():
        if key in str(root.resolve()):
            log.info("TUM intrinsics: calibrated %s camera", key)
            return _intrinsics_from_tuple(values, width, height)
    log.warning("%s: no K.txt and no freiburg1/2/3 in the name; using the Kinect default %s",
                root, KINECT_DEFAULT)
    return _intrinsics_from_tuple(KINECT_DEFAULT, width, height)


def _load_tum(root: Path, max_gap: float = TUM_MAX_GAP_S) -> _Listing:
    rgb = _read_tum_list(root / "rgb.txt")
    depth = _read_tum_list(root / "depth.txt")
    gt = _read_tum_list(root / "groundtruth.txt")
    for source, rows, width in ((root / "rgb.txt", rgb, 1), (root / "depth.txt", depth, 1),
                                (root / "groundtruth.txt", gt, 7)):
        bad = [values for _, values in rows if len(values) < width]
        if bad:
            raise InputError(f"{source}: expected {width} value(s) after each timestamp, got {bad[0]}")
    matched = associate_tum(rgb, depth, gt, max_gap, root)
    if not matched:
        raise InputError(f"{root}: no depth frame has a colour image and a groundtruth pose within "
                         f"{max_gap} s")
    dropped = len(depth) - len(matched)
    if dropped:
        log.info("TUM: %d of %d depth frames had no colour image or pose within %.3f s and were skipped",
                 dropped, len(depth), max_gap)
    records = [FrameRecord(root / c, root / d, p, t) for t, c, d, p in matched]
    width, height = _image_size(records[0].depth_path)
    return _Listing(records, _tum_intrinsics(root, width, height), {"depth_scale": 5000.0})


_SEVEN_SCENES = re.compile(r"^frame-(\d+)\.depth\.png$")


def _detect_7scenes(root: Path) -> bool:
    return any(_SEVEN_SCENES.match(p.name) for p in root.glob("frame-*.depth.png"))


def _load_7scenes(root: Path) -> _Listing:
    depths = sorted(p for p in root.glob("frame-*.depth.png") if _SEVEN_SCENES.match(p.name))
    records = []
    for depth_path in depths:
        stem = depth_path.name[: -len(".depth.png")]
        color = next((root / f"{stem}.color{s}" for s in IMAGE_SUFFIXES
                      if (root / f"{stem}.color{s}").is_file()), None)
        if color is None:
            raise InputError(f"{root}: {depth_path.name} has no {stem}.color.png or .jpg")
        pose_path = root / f"{stem}.pose.txt"
        pose = check_pose(_load_matrix(pose_path, (4, 4), "pose"), str(pose_path))
        records.append(FrameRecord(color, depth_path, pose))
    width, height = _image_size(depths[0])
    k_path = root / "camera-intrinsics.txt"
    if k_path.is_file():
        intrinsics = _load_intrinsics(k_path, width, height)
    else:
        log.warning("%s: no camera-intrinsics.txt; using the 7-Scenes default %s", root, SEVEN_SCENES_DEFAULT)
        intrinsics = _intrinsics_from_tuple(SEVEN_SCENES_DEFAULT, width, height)
    return _Listing(records, intrinsics, {"depth_scale": 1000.0, "invalid_depth": (0, 65535)})


def _detect_scannet(root: Path) -> bool:
    return all((root / d).is_dir() for d in ("color", "depth", "pose")) and (root / "intrinsic").is_dir()


def _load_scannet(root: Path) -> _Listing:
    depths = _require(sorted((root / "depth").glob("*.png"), key=_natural_key), root / "depth", "depth images")
    colors = _list_images(root / "color")
    pairs = _pair_by_stem(colors, depths, root)
    records = []
    for color, depth_path in pairs:
        pose_path = root / "pose" / f"{depth_path.stem}.txt"
        pose = check_pose(_load_matrix(pose_path, (4, 4), "pose"), str(pose_path))
        records.append(FrameRecord(color, depth_path, pose))
    width, height = _image_size(depths[0])
    intrinsics = _load_intrinsics(root / "intrinsic" / "intrinsic_depth.txt", width, height)
    return _Listing(records, intrinsics, {"depth_scale": 1000.0, "resize_color": True})


def _redwood_color_dir(root: Path) -> Path | None:
    return next((root / d for d in ("color", "image", "rgb") if (root / d).is_dir()), None)


def _detect_redwood(root: Path) -> bool:
    return (root / "depth").is_dir() and _redwood_color_dir(root) is not None and any(root.glob("*.log"))


def read_trajectory_log(path: Path) -> list[np.ndarray]:
    """Camera-to-world poses from an Open3D / Redwood ``.log`` (a header line, then 4 rows, per frame)."""
    lines = [line.split() for line in path.read_text().splitlines() if line.strip()]
    if len(lines) % 5:
        raise InputError(f"{path}: a trajectory .log holds 5 lines per frame (a header and a 4x4 matrix), "
                         f"got {len(lines)} lines")
    poses = []
    for i in range(0, len(lines), 5):
        rows = lines[i + 1: i + 5]
        try:
            matrix = np.array([[float(v) for v in row] for row in rows])
        except ValueError:
            raise InputError(f"{path}:{i + 2}: expected 4 rows of 4 numbers") from None
        if matrix.shape != (4, 4):
            raise InputError(f"{path}:{i + 2}: expected 4 rows of 4 numbers, got shape {matrix.shape}")
        poses.append(check_pose(matrix, f"{path} frame {i // 5}"))
    return poses


def _load_redwood(root: Path) -> _Listing:
    logs = sorted(root.glob("*.log"))
    log_path = next((p for p in logs if "traj" in p.name.lower()), logs[0])
    depths = _require(_list_images(root / "depth"), root / "depth", "depth images")
    colors = _list_images(_redwood_color_dir(root))
    if len(colors) != len(depths):
        raise InputError(f"{root}: {len(colors)} color and {len(depths)} depth images; expected as many of each")
    poses = read_trajectory_log(log_path)
    _check_count(poses, len(depths), log_path)
    width, height = _image_size(depths[0])
    intrinsics = None
    for json_path in sorted(root.glob("*.json")):
        try:
            data = json.loads(json_path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            raise InputError(f"{json_path}: is not valid JSON ({err})") from None
        if isinstance(data, dict) and "intrinsic_matrix" in data:
            values = np.asarray(data["intrinsic_matrix"], dtype=np.float64)
            if values.size != 9:
                raise InputError(f"{json_path}: intrinsic_matrix must hold 9 numbers (3x3, column-major), "
                                 f"got {values.size}")
            intrinsics = Intrinsics.from_matrix(values.reshape(3, 3).T, data.get("width", width),
                                                data.get("height", height), source=str(json_path))
            break
    if intrinsics is None:
        log.warning("%s: no PinholeCameraIntrinsic .json; using the PrimeSense default %s", root, KINECT_DEFAULT)
        intrinsics = _intrinsics_from_tuple(KINECT_DEFAULT, width, height)
    records = [FrameRecord(c, d, p) for c, d, p in zip(colors, depths, poses)]
    return _Listing(records, intrinsics, {"depth_scale": 1000.0})


def _detect_dvmvs(root: Path) -> bool:
    return (root / "images").is_dir() and (root / "depth").is_dir() and (root / "poses.txt").is_file()


def _load_dvmvs(root: Path) -> _Listing:
    depths = _require(_list_images(root / "depth"), root / "depth", "depth images")
    pairs = _pair_by_stem(_list_images(root / "images"), depths, root)
    flat = _load_numbers(root / "poses.txt", "poses")
    if flat.size and flat.shape[1] != 16:
        raise InputError(f"{root / 'poses.txt'}: expected 16 numbers (a flattened 4x4) per line, "
                         f"got {flat.shape[1]}")
    _check_count(flat, len(pairs), root / "poses.txt")
    poses = [check_pose(row.reshape(4, 4), f"{root / 'poses.txt'} line {i + 1}") for i, row in enumerate(flat)]
    width, height = _image_size(pairs[0][1])
    intrinsics = _load_intrinsics(root / "K.txt", width, height)
    records = [FrameRecord(c, d, p) for (c, d), p in zip(pairs, poses)]
    return _Listing(records, intrinsics, {"depth_scale": 1000.0})


LAYOUTS = {
    layout.name: layout for layout in (
        _Layout("tum", "rgb.txt + depth.txt + groundtruth.txt", _detect_tum, _load_tum),
        _Layout("7scenes", "frame-XXXXXX.depth.png + .color.png|jpg + .pose.txt", _detect_7scenes, _load_7scenes),
        _Layout("scannet", "color/ depth/ pose/ intrinsic/", _detect_scannet, _load_scannet),
        _Layout("dvmvs", "images/ depth/ poses.txt K.txt", _detect_dvmvs, _load_dvmvs),
        _Layout("redwood", "color/|image/ depth/ *.log [*.json]", _detect_redwood, _load_redwood),
    )
}
FORMATS = ("auto",) + tuple(LAYOUTS)


def detect_format(path: Path) -> str:
    """Name of the layout that ``path`` holds; raises :class:`InputError` listing what was looked for."""
    for layout in LAYOUTS.values():
        if layout.detect(path):
            return layout.name
    wanted = "; ".join(f"{l.name}: {l.looks_for}" for l in LAYOUTS.values())
    raise InputError(f"{path}: unknown RGB-D layout. Looked for {wanted}")


def load_frames(path, format: str = "auto", stride: int = 1, max_frames: int | None = None,
                depth_scale: float | None = None, max_depth: float | None = None,
                workers: int | None = None) -> FrameSequence:
    """Open an RGB-D sequence; returns a lazy :class:`FrameSequence`.

    Args:
        path: the sequence's folder.
        format: one of :data:`FORMATS`; ``auto`` detects it.
        stride: keep every ``stride``-th frame.
        max_frames: keep at most this many frames (after ``stride``).
        depth_scale: raw depth units per metre; the layout's default (1000, or 5000 for TUM) if None.
        max_depth: depth beyond this many metres is treated as invalid.
        workers: threads that decode each batch of frames while iterating (0: decode in the
            calling thread; None: one per core, up to 8).
    """
    root = Path(path)
    if not root.is_dir():
        raise InputError(f"{root}: no such folder (expected an RGB-D sequence folder)")
    if stride < 1:
        raise InputError(f"stride must be >= 1, got {stride}")
    if max_frames is not None and max_frames < 1:
        raise InputError(f"max_frames must be >= 1, got {max_frames}")
    if depth_scale is not None and not depth_scale > 0:
        raise InputError(f"depth_scale must be positive, got {depth_scale}")
    if format == "auto":
        format = detect_format(root)
    elif format not in LAYOUTS:
        raise InputError(f"unknown format {format!r}; expected one of {', '.join(FORMATS)}")
    elif not LAYOUTS[format].detect(root):
        raise InputError(f"{root}: does not look like the {format} layout (expected "
                         f"{LAYOUTS[format].looks_for})")
    listing = LAYOUTS[format].load(root)
    records, intrinsics = listing.records[::stride][:max_frames], listing.intrinsics
    options = dict(listing.decode, **({"depth_scale": depth_scale} if depth_scale is not None else {}))
    log.info("%s: %s layout, %d frames, %dx%d", root, format, len(records), intrinsics.width, intrinsics.height)
    decode = DecodeOptions(intrinsics, max_depth=max_depth, **options)
    return FrameSequence(records, decode, format=format, root=root, workers=workers)
