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

A layout's pose files (``groundtruth.txt``, ``.pose.txt``, ``pose/``, the ``.log``, ``poses.txt``)
may be missing when the poses are to be estimated (``load_frames(poses="estimate")``,
``sc-reconstruct --poses estimate``): a folder of ``color/`` and ``depth/`` images with a
PinholeCameraIntrinsic ``.json`` or a ``K.txt`` is read as the redwood layout, Open3D's own.
"""
from __future__ import annotations

import json
import logging
import os
import re
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path

import numpy as np

from reconstruct.frame_warnings import FrameWarnings, note
from reconstruct.fusion import FusionConfig
from reconstruct.runtime.errors import InputError
from reconstruct.types import MAX_IMAGE_PIXELS, MAX_IMAGE_SIDE, Intrinsics, RGBDFrame, check_pose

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
    pose: np.ndarray | None  #: (4, 4) camera-to-world; None where the layout has no pose for it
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
    raw = read_depth_png(record.depth_path, options.depth_scale)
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


def decode_frame(record: FrameRecord, options: DecodeOptions, warnings: FrameWarnings | None = None) -> RGBDFrame:
    """Read and check one frame's images; colour that needs converting is noted in ``warnings``."""
    depth = decode_depth(record, options)
    color = read_color(record.color_path, warnings)
    height, width = depth.shape
    if options.resize_color and color.shape[:2] != depth.shape:
        color = _resize(color, width, height)
    if color.shape[:2] != depth.shape:
        raise InputError(f"{record.color_path}: color is {color.shape[1]}x{color.shape[0]} but its depth "
                         f"{record.depth_path.name} is {width}x{height}; they must be registered at the "
                         f"same size")
    return RGBDFrame(color, depth, options.intrinsics, _pose(record), name=str(record.depth_path),
                     timestamp=record.timestamp)


def _pose(record: FrameRecord) -> np.ndarray:
    """The record's pose; identity for a frame without one (its pose is estimated before fusion)."""
    return np.eye(4) if record.pose is None else record.pose


class FrameSequence(Sequence):
    """A lazy, re-iterable sequence of :class:`RGBDFrame`: images are decoded on access.

    Iterating decodes a batch of frames at a time on ``workers`` threads (PNG and JPEG decoding is
    up to half of a reconstruction's time, and the decoders release the GIL), then hands them out
    one by one; ``workers=0`` decodes in the calling thread. See :func:`decode_batches`.
    """

    def __init__(self, records: list[FrameRecord], options: DecodeOptions, format: str = "",
                 root: Path | None = None, workers: int | None = None, warnings: FrameWarnings | None = None):
        if not records:
            raise InputError(f"{root}: no frames found ({format} layout)")
        self.records = records
        self.options = options
        self.format = format
        self.root = root
        self.workers = default_workers() if workers is None else workers
        #: Problems of single frames met while decoding (converted colour), folded per kind.
        self.warnings = warnings if warnings is not None else FrameWarnings()

    @property
    def intrinsics(self) -> Intrinsics:
        return self.options.intrinsics

    def __len__(self) -> int:
        return len(self.records)

    def __getitem__(self, index):
        if isinstance(index, slice):
            return FrameSequence(self.records[index], self.options, self.format, self.root, self.workers,
                                 self.warnings)
        return decode_frame(self.records[index], self.options, self.warnings)

    def __iter__(self) -> Iterator[RGBDFrame]:
        decode = partial(decode_frame, options=self.options, warnings=self.warnings)
        yield from decode_batches(self.records, decode, self.workers)

    def depth_frame(self, index: int) -> RGBDFrame:
        """Frame ``index`` with its depth only (colour left black): half the decoding work."""
        record = self.records[index]
        depth = decode_depth(record, self.options)
        color = np.broadcast_to(np.zeros((1, 1, 3), np.uint8), depth.shape + (3,))
        return RGBDFrame(color, depth, self.intrinsics, _pose(record), name=str(record.depth_path),
                         timestamp=record.timestamp)

    def depth_frames(self, indices) -> Iterator[RGBDFrame]:
        """:meth:`depth_frame` of each index in turn, decoded in batches like iteration."""
        yield from decode_batches([int(i) for i in indices], self.depth_frame, self.workers)

    @property
    def poses(self) -> np.ndarray:
        """(N, 4, 4) camera-to-world poses, without decoding any image (identity for frames
        without one: see :attr:`has_poses`)."""
        return np.stack([_pose(r) for r in self.records])

    @property
    def has_poses(self) -> bool:
        """Whether every frame has a pose from the layout (``load_frames(poses='estimate')`` also
        reads sequences without)."""
        return all(r.pose is not None for r in self.records)

    def with_poses(self, index, poses) -> "FrameSequence":
        """The frames at positions ``index``, with ``poses`` (camera-to-world) instead of the
        layout's: still lazy."""
        records = [replace(self.records[int(i)], pose=check_pose(p, str(self.records[int(i)].depth_path)))
                   for i, p in zip(index, poses)]
        return FrameSequence(records, self.options, self.format, self.root, self.workers, self.warnings)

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
    keeps every core busy (its TBB threads), and decoding beside it slows a 2-core run down.
    """
    if workers < 1 or len(items) < 2:
        yield from map(decode, items)
        return
    from concurrent.futures import ThreadPoolExecutor

    size = FRAMES_PER_WORKER * workers
    pool = ThreadPoolExecutor(workers, thread_name_prefix="decode")
    try:
        for start in range(0, len(items), size):
            yield from pool.map(decode, items[start:start + size])
    finally:  # interrupted (Ctrl-C, a bad frame): the batch's frames not yet started are dropped
        pool.shutdown(wait=True, cancel_futures=True)


# ---------------------------------------------------------------------------------------------
# Image decoding. Open3D's decoder is about 25% faster than Pillow's here; Pillow runs only to
# explain a failure, since Open3D returns an empty image without saying why.

def _read_o3d(path: Path):
    import open3d as o3d

    image_size(path)  # the header first: a corrupt or huge one must not be decoded
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        image = o3d.t.io.read_image(str(path))
    if image.is_empty():
        _explain_unreadable(path)
    return image.as_tensor().numpy()


def _explain_unreadable(path: Path):
    from PIL import Image

    try:
        with Image.open(path) as img:
            img.load()
    except Exception as err:  # Pillow's decoders raise many types for corrupt files
        raise InputError(f"{path}: cannot decode image, the file is corrupt or truncated "
                         f"({type(err).__name__}: {err})") from None
    raise InputError(f"{path}: cannot decode image (expected an 8-bit or 16-bit PNG, or a JPEG)")


def read_depth_png(path: Path, depth_scale: float = 1000.0) -> np.ndarray:
    """(H, W) uint16 raw depth from a 16-bit single-channel PNG (``depth_scale`` raw units per
    metre, for the message about 8-bit depth)."""
    array = _read_o3d(path)
    if array.dtype == np.uint8:
        raise InputError(f"{path}: depth is an 8-bit image ({array.shape[2]} channel(s)), which holds at most "
                         f"255 raw units ({255 / depth_scale:.3g} m at {depth_scale:g} per metre): probably a "
                         f"visualisation; expected the sensor's 16-bit single-channel depth PNG")
    if array.dtype != np.uint16 or array.shape[2] != 1:
        raise InputError(f"{path}: depth must be a 16-bit single-channel PNG, got {array.dtype} "
                         f"with {array.shape[2]} channel(s)")
    return array[:, :, 0]


def read_color(path: Path, warnings: FrameWarnings | None = None) -> np.ndarray:
    """(H, W, 3) uint8 RGB from a PNG or JPEG. Grey is replicated; an alpha channel is dropped and
    16-bit colour is rounded to 8 bits, each noted in ``warnings`` (one line per kind)."""
    array = _read_o3d(path)
    if array.dtype == np.uint16:
        note(warnings, log, "colour is 16-bit; converted to 8 bits", str(path))
        array = np.rint(array / np.float32(257)).astype(np.uint8)  # 65535 -> 255
    if array.dtype != np.uint8:
        raise InputError(f"{path}: color must be an 8- or 16-bit image, got {array.dtype}")
    channels = array.shape[2]
    if channels in (2, 4):  # grey or RGB, with alpha
        note(warnings, log, "colour has an alpha channel; dropped (transparency is not fused)", str(path))
        array = array[:, :, : channels - 1]
        channels -= 1
    if channels == 1:
        return np.repeat(array, 3, axis=2)
    if channels != 3:
        raise InputError(f"{path}: color must have 1 to 4 channels, got {channels}")
    return np.ascontiguousarray(array)


def _resize(color: np.ndarray, width: int, height: int) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.fromarray(color).resize((width, height), Image.BILINEAR))


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def image_size(path: Path) -> tuple[int, int]:
    """(width, height) from the image header only, checked against :data:`MAX_IMAGE_SIDE` and
    :data:`MAX_IMAGE_PIXELS` (a larger one is a corrupt file or a decompression bomb).

    A PNG's size is read from its first 24 bytes (every frame's images are checked before they are
    decoded: a few microseconds); other formats go through Pillow.
    """
    try:
        with open(path, "rb") as f:
            head = f.read(24)
    except FileNotFoundError:
        raise InputError(f"{path}: image file is missing") from None
    except OSError as err:
        raise InputError(f"{path}: cannot read image ({err.strerror or err})") from None
    if head[:8] == _PNG_SIGNATURE and head[12:16] == b"IHDR":
        width, height = int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
    else:
        width, height = _pillow_size(path)
    if not (0 < width <= MAX_IMAGE_SIDE and 0 < height <= MAX_IMAGE_SIDE and width * height <= MAX_IMAGE_PIXELS):
        raise InputError(f"{path}: the image header says {width}x{height} pixels; expected 1 to "
                         f"{MAX_IMAGE_SIDE} a side and at most {MAX_IMAGE_PIXELS // 10**6} MP (a corrupt "
                         f"file?)")
    return width, height


def _pillow_size(path: Path) -> tuple[int, int]:
    import warnings

    from PIL import Image

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)  # checked by image_size
            with Image.open(path) as img:
                return img.size
    except Image.DecompressionBombError as err:
        raise InputError(f"{path}: the image header says more than {MAX_IMAGE_PIXELS // 10**6} MP ({err}); "
                         f"a corrupt file?") from None
    except Exception as err:  # Pillow's format plugins raise many types for corrupt headers
        raise InputError(f"{path}: cannot read image header, the file is not an image or is corrupt "
                         f"({type(err).__name__}: {err})") from None


# ---------------------------------------------------------------------------------------------
# Metadata helpers

#: A camera matrix or single pose file is a few hundred bytes; anything over this is not one.
MAX_MATRIX_FILE_BYTES = 64 * 1024


def _load_numbers(path: Path, what: str, max_bytes: int | None = None) -> np.ndarray:
    """A text file of whitespace-separated numbers as a 2-D float64 array (one row per line);
    ``max_bytes`` bounds the file's size."""
    if not path.is_file():
        raise InputError(f"{path}: {what} file is missing")
    if max_bytes is not None and path.stat().st_size > max_bytes:
        raise InputError(f"{path}: a {what} file of {path.stat().st_size} bytes; expected a few numbers "
                         f"(at most {max_bytes} bytes)")
    import warnings

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # numpy's "input contained no data"
            return np.loadtxt(path, dtype=np.float64, ndmin=2, comments="#")
    except (ValueError, OverflowError) as err:  # UnicodeDecodeError is a ValueError
        raise InputError(f"{path}: {what} must be whitespace-separated numbers ({_first_line(err)})") from None


def _first_line(err: Exception) -> str:
    """An exception's message on one line (numpy's span several)."""
    lines = str(err).strip().splitlines()
    return lines[0] if lines else type(err).__name__


def _read_text(path: Path, what: str) -> str:
    """A text file's content; missing or undecodable files are InputErrors naming it."""
    if not path.is_file():
        raise InputError(f"{path}: {what} file is missing")
    try:
        return path.read_text()
    except UnicodeDecodeError as err:
        raise InputError(f"{path}: {what} must be a text file, got undecodable bytes at offset "
                         f"{err.start}") from None
    except OSError as err:
        raise InputError(f"{path}: cannot read the {what} file ({err.strerror or err})") from None


def _load_matrix(path: Path, shape: tuple[int, ...], what: str) -> np.ndarray:
    values = _load_numbers(path, what, MAX_MATRIX_FILE_BYTES)
    if values.size != int(np.prod(shape)):
        raise InputError(f"{path}: {what} must hold {'x'.join(map(str, shape))} numbers, "
                         f"got {values.size} (shape {values.shape})")
    return values.reshape(shape)


def _load_intrinsics(path: Path, width: int, height: int) -> Intrinsics:
    k = _load_numbers(path, "intrinsics", MAX_MATRIX_FILE_BYTES)
    if k.shape not in ((3, 3), (4, 4)):
        raise InputError(f"{path}: expected a 3x3 (or 4x4) camera matrix, got shape {k.shape}")
    return Intrinsics.from_matrix(k, width, height, source=str(path))


def _intrinsics_from_tuple(values, width, height, source: str) -> Intrinsics:
    fx, fy, cx, cy = values
    try:
        return Intrinsics(fx, fy, cx, cy, width, height)
    except InputError as err:
        raise InputError(f"{source}: {err}") from None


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


#: What a missing pose file says, after naming it.
NO_POSES = ("pose file is missing, so the frames have no camera poses; pass --poses estimate to estimate them "
            "from the frames")


def _no_poses(path: Path) -> InputError:
    return InputError(f"{path}: {NO_POSES}")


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
    load: Callable[[Path, bool], _Listing]  #: (folder, poses required) -> listing


def _detect_tum(root: Path) -> bool:
    return (root / "rgb.txt").is_file() and (root / "depth.txt").is_file()


def _read_tum_list(path: Path) -> list[tuple[float, list[str]]]:
    """``(timestamp, values)`` per line of a TUM index file (``rgb.txt``, ``depth.txt``,
    ``groundtruth.txt``); comments and one uncommented header line are skipped."""
    rows = []
    for number, line in enumerate(_read_text(path, "TUM index").splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.split()
        try:
            t = float(parts[0])
        except ValueError:
            if not rows:  # an uncommented header line, as some copies of the index files have
                continue
            raise InputError(f"{path}:{number}: expected 'timestamp ...', got {line[:80]!r}") from None
        if not np.isfinite(t):
            raise InputError(f"{path}:{number}: timestamp must be a finite number of seconds, got {parts[0]!r}")
        rows.append((t, parts[1:]))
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
    try:
        v = np.asarray([float(value) for value in values], dtype=np.float64)
    except (TypeError, ValueError):
        v = np.zeros(0)
    if v.shape != (7,) or not np.all(np.isfinite(v)):
        raise InputError(f"{source}: expected 'tx ty tz qx qy qz qw' (7 finite numbers), got "
                         f"{' '.join(map(str, values))[:120]!r}")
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
    ``groundtruth`` None (a sequence without ``groundtruth.txt``): every pose is None.
    """
    rgb = sorted(rgb, key=lambda row: row[0])  # the nearest-neighbour search needs them in order
    rgb_times = np.array([t for t, _ in rgb])
    if groundtruth is not None:
        gt_times = np.array([t for t, _ in groundtruth])
        if len(gt_times) == 0:
            raise InputError(f"{root / 'groundtruth.txt'}: holds no poses")
        gt_poses, gt_quats = [], []
        for t, values in groundtruth:
            pose = tum_pose(values[:7], source=f"{root / 'groundtruth.txt'} at {t}")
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
        pose = None
        if groundtruth is not None:
            pose = _interpolate_pose(gt_times, gt_poses, gt_quats, t, max_gap)
            if pose is None:
                continue
        frames.append((t, rgb[j][1][0], depth_file, pose))
    return frames


def _explain_unpaired(root: Path, rgb, depth, gt, max_gap: float) -> str:
    """Why no depth image of a TUM sequence found a colour image and a pose within ``max_gap``."""
    if not depth:
        return f"{root / 'depth.txt'}: lists no depth images"
    if not rgb:
        return f"{root / 'rgb.txt'}: lists no colour images"
    depth_times = np.array([t for t, _ in depth])
    rgb_times = np.sort([t for t, _ in rgb])
    nearest = np.abs(rgb_times[[_nearest(rgb_times, t) for t in depth_times]] - depth_times).min()
    span = lambda times: f"{min(times):.3f}-{max(times):.3f} s"
    if nearest > max_gap:
        return (f"{root}: no depth image has a colour image within {max_gap:g} s (the closest pair is "
                f"{nearest:.3g} s apart; depth.txt spans {span(depth_times)}, rgb.txt {span(rgb_times)}): "
                f"the two lists are from different recordings or clocks")
    gt_times = [t for t, _ in gt]
    return (f"{root}: no depth image paired with a colour image has a groundtruth pose within {max_gap:g} s "
            f"(depth.txt spans {span(depth_times)}, groundtruth.txt {span(gt_times)})")


def _tum_intrinsics(root: Path, width: int, height: int) -> Intrinsics:
    for name in ("K.txt", "intrinsics.txt", "kinect_params.txt"):
        if (root / name).is_file():
            log.info("TUM intrinsics from %s", root / name)
            return _load_intrinsics(root / name, width, height)
    for key, values in TUM_CAMERAS.items():
        if key in str(root.resolve()):
            log.info("TUM intrinsics: calibrated %s camera", key)
            return _intrinsics_from_tuple(values, width, height, f"{root}: the calibrated {key} intrinsics")
    log.warning("%s: no K.txt and no freiburg1/2/3 in the name; using the Kinect default %s",
                root, KINECT_DEFAULT)
    return _intrinsics_from_tuple(KINECT_DEFAULT, width, height, f"{root}: the Kinect default intrinsics")


def _load_tum(root: Path, need_poses: bool = True, max_gap: float = TUM_MAX_GAP_S) -> _Listing:
    rgb = _read_tum_list(root / "rgb.txt")
    depth = _read_tum_list(root / "depth.txt")
    lists = [(root / "rgb.txt", rgb, 1), (root / "depth.txt", depth, 1)]
    gt = None  # a sequence without groundtruth.txt, whose poses are estimated
    if (root / "groundtruth.txt").is_file():
        gt = _read_tum_list(root / "groundtruth.txt")
        lists.append((root / "groundtruth.txt", gt, 7))
    elif need_poses:
        raise _no_poses(root / "groundtruth.txt")
    for source, rows, width in lists:
        bad = [values for _, values in rows if len(values) < width]
        if bad:
            raise InputError(f"{source}: expected {width} value(s) after each timestamp, got {bad[0]}")
    matched = associate_tum(rgb, depth, gt, max_gap, root)
    if not matched:
        raise InputError(_explain_unpaired(root, rgb, depth, gt or [], max_gap))
    dropped = len(depth) - len(matched)
    if dropped:
        log.info("TUM: %d of %d depth frames had no colour image or pose within %.3f s and were skipped",
                 dropped, len(depth), max_gap)
    source = root / "groundtruth.txt"
    records = [FrameRecord(root / c, root / d, None if p is None else check_pose(p, f"{source} at {t}"), t)
               for t, c, d, p in matched]
    width, height = image_size(records[0].depth_path)
    return _Listing(records, _tum_intrinsics(root, width, height), {"depth_scale": 5000.0})


_SEVEN_SCENES = re.compile(r"^frame-(\d+)\.depth\.png$")


def _detect_7scenes(root: Path) -> bool:
    return any(_SEVEN_SCENES.match(p.name) for p in root.glob("frame-*.depth.png"))


def _load_7scenes(root: Path, need_poses: bool = True) -> _Listing:
    depths = sorted(p for p in root.glob("frame-*.depth.png") if _SEVEN_SCENES.match(p.name))
    records = []
    for depth_path in depths:
        stem = depth_path.name[: -len(".depth.png")]
        color = next((root / f"{stem}.color{s}" for s in IMAGE_SUFFIXES
                      if (root / f"{stem}.color{s}").is_file()), None)
        if color is None:
            raise InputError(f"{root}: {depth_path.name} has no {stem}.color.png or .jpg")
        records.append(FrameRecord(color, depth_path, _pose_file(root / f"{stem}.pose.txt", need_poses)))
    width, height = image_size(depths[0])
    k_path = root / "camera-intrinsics.txt"
    if k_path.is_file():
        intrinsics = _load_intrinsics(k_path, width, height)
    else:
        log.warning("%s: no camera-intrinsics.txt; using the 7-Scenes default %s", root, SEVEN_SCENES_DEFAULT)
        intrinsics = _intrinsics_from_tuple(SEVEN_SCENES_DEFAULT, width, height,
                                            f"{root}: no camera-intrinsics.txt, and the 7-Scenes default")
    return _Listing(records, intrinsics, {"depth_scale": 1000.0, "invalid_depth": (0, 65535)})


def _pose_file(path: Path, need_poses: bool) -> np.ndarray | None:
    """A 4x4 camera-to-world from its own file; None for a missing one unless poses are needed."""
    if not path.is_file() and not need_poses:
        return None
    if not path.is_file():
        raise _no_poses(path)
    return check_pose(_load_matrix(path, (4, 4), "pose"), str(path))


def _detect_scannet(root: Path) -> bool:
    return all((root / d).is_dir() for d in ("color", "depth", "intrinsic"))


def _load_scannet(root: Path, need_poses: bool = True) -> _Listing:
    depths = _require(sorted((root / "depth").glob("*.png"), key=_natural_key), root / "depth", "depth images")
    colors = _list_images(root / "color")
    pairs = _pair_by_stem(colors, depths, root)
    records = []
    for color, depth_path in pairs:
        records.append(FrameRecord(color, depth_path, _pose_file(root / "pose" / f"{depth_path.stem}.txt", need_poses)))
    width, height = image_size(depths[0])
    intrinsics = _load_intrinsics(root / "intrinsic" / "intrinsic_depth.txt", width, height)
    return _Listing(records, intrinsics, {"depth_scale": 1000.0, "resize_color": True})


def _redwood_color_dir(root: Path) -> Path | None:
    return next((root / d for d in ("color", "image", "rgb") if (root / d).is_dir()), None)


def _detect_redwood(root: Path) -> bool:
    return (root / "depth").is_dir() and _redwood_color_dir(root) is not None


def read_trajectory_log(path: Path) -> list[np.ndarray]:
    """Camera-to-world poses from an Open3D / Redwood ``.log`` (a header line, then 4 rows, per frame)."""
    lines = [line.split() for line in _read_text(path, "trajectory").splitlines() if line.strip()]
    if len(lines) % 5:
        raise InputError(f"{path}: a trajectory .log holds 5 lines per frame (a header and a 4x4 matrix), "
                         f"got {len(lines)} lines")
    poses = []
    for i in range(0, len(lines), 5):
        rows = lines[i + 1: i + 5]
        try:
            matrix = np.array([[float(v) for v in row] for row in rows])
        except ValueError:  # also rows of different lengths
            raise InputError(f"{path}:{i + 2}: expected 4 rows of 4 numbers") from None
        if matrix.shape != (4, 4):
            raise InputError(f"{path}:{i + 2}: expected 4 rows of 4 numbers, got shape {matrix.shape}")
        poses.append(check_pose(matrix, f"{path} frame {i // 5}"))
    return poses


def read_pinhole_json(path: Path, width: int, height: int) -> Intrinsics | None:
    """The intrinsics of an Open3D PinholeCameraIntrinsic ``.json`` (``intrinsic_matrix``: 9 numbers,
    column-major; ``width``, ``height``, else the depth images'); None for JSON of another kind."""
    try:
        data = json.loads(_read_text(path, "JSON"))
    except (json.JSONDecodeError, RecursionError) as err:
        raise InputError(f"{path}: is not valid JSON ({_first_line(err)})") from None
    if not isinstance(data, dict) or "intrinsic_matrix" not in data:
        return None
    try:
        values = np.asarray(data["intrinsic_matrix"], dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        values = np.zeros(0)
    if values.size != 9 or values.ndim != 1:
        raise InputError(f"{path}: intrinsic_matrix must be a list of 9 numbers (3x3, column-major), "
                         f"got {str(data['intrinsic_matrix'])[:80]}")
    return Intrinsics.from_matrix(values.reshape(3, 3).T, data.get("width", width), data.get("height", height),
                                  source=str(path))


def _load_redwood(root: Path, need_poses: bool = True) -> _Listing:
    logs = sorted(root.glob("*.log"))
    depths = _require(_list_images(root / "depth"), root / "depth", "depth images")
    colors = _list_images(_redwood_color_dir(root))
    if len(colors) != len(depths):
        raise InputError(f"{root}: {len(colors)} color and {len(depths)} depth images; expected as many of each")
    if logs:
        log_path = next((p for p in logs if "traj" in p.name.lower()), logs[0])
        poses = read_trajectory_log(log_path)
        _check_count(poses, len(depths), log_path)
    elif need_poses:
        raise InputError(f"{root}: has no trajectory .log, so the frames have no camera poses; pass --poses "
                         f"estimate to estimate them from the frames")
    else:
        poses = [None] * len(depths)
    width, height = image_size(depths[0])
    intrinsics = None
    for json_path in sorted(root.glob("*.json")):
        intrinsics = read_pinhole_json(json_path, width, height)
        if intrinsics is not None:
            break
    k_path = next((root / n for n in ("K.txt", "intrinsics.txt") if (root / n).is_file()), None)
    if intrinsics is None and k_path is not None:
        intrinsics = _load_intrinsics(k_path, width, height)
    if intrinsics is None:
        log.warning("%s: no PinholeCameraIntrinsic .json; using the PrimeSense default %s", root, KINECT_DEFAULT)
        intrinsics = _intrinsics_from_tuple(KINECT_DEFAULT, width, height, f"{root}: the PrimeSense default")
    records = [FrameRecord(c, d, p) for c, d, p in zip(colors, depths, poses)]
    return _Listing(records, intrinsics, {"depth_scale": 1000.0})


def _detect_dvmvs(root: Path) -> bool:
    return (root / "images").is_dir() and (root / "depth").is_dir() and \
        ((root / "poses.txt").is_file() or (root / "K.txt").is_file())


def _load_dvmvs(root: Path, need_poses: bool = True) -> _Listing:
    depths = _require(_list_images(root / "depth"), root / "depth", "depth images")
    pairs = _pair_by_stem(_list_images(root / "images"), depths, root)
    width, height = image_size(pairs[0][1])
    intrinsics = _load_intrinsics(root / "K.txt", width, height)
    if not (root / "poses.txt").is_file():
        if need_poses:
            raise _no_poses(root / "poses.txt")
        return _Listing([FrameRecord(c, d, None) for c, d in pairs], intrinsics, {"depth_scale": 1000.0})
    flat = _load_numbers(root / "poses.txt", "poses")
    if flat.size and flat.shape[1] != 16:
        raise InputError(f"{root / 'poses.txt'}: expected 16 numbers (a flattened 4x4) per line, "
                         f"got {flat.shape[1]}")
    _check_count(flat, len(pairs), root / "poses.txt")
    poses = [check_pose(row.reshape(4, 4), f"{root / 'poses.txt'} line {i + 1}") for i, row in enumerate(flat)]
    records = [FrameRecord(c, d, p) for (c, d), p in zip(pairs, poses)]
    return _Listing(records, intrinsics, {"depth_scale": 1000.0})


LAYOUTS = {
    layout.name: layout for layout in (
        _Layout("tum", "rgb.txt + depth.txt [+ groundtruth.txt]", _detect_tum, _load_tum),
        _Layout("7scenes", "frame-XXXXXX.depth.png + .color.png|jpg [+ .pose.txt]", _detect_7scenes, _load_7scenes),
        _Layout("scannet", "color/ depth/ intrinsic/ [pose/]", _detect_scannet, _load_scannet),
        _Layout("dvmvs", "images/ depth/ K.txt [poses.txt]", _detect_dvmvs, _load_dvmvs),
        _Layout("redwood", "color/|image/|rgb/ depth/ [*.log] [*.json|K.txt]", _detect_redwood, _load_redwood),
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
                workers: int | None = None, poses: str = "file") -> FrameSequence:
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
        poses: 'file': every frame needs the layout's pose (a missing pose file raises, naming
            ``--poses estimate``); 'estimate': the poses will be estimated from the frames
            (:mod:`reconstruct.poses`), so pose files may be missing (:attr:`FrameSequence.has_poses`).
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
    if poses not in ("file", "estimate"):
        raise InputError(f"poses must be 'file' or 'estimate', got {poses!r}")
    if format == "auto":
        format = detect_format(root)
    elif format not in LAYOUTS:
        raise InputError(f"unknown format {format!r}; expected one of {', '.join(FORMATS)}")
    elif not LAYOUTS[format].detect(root):
        raise InputError(f"{root}: does not look like the {format} layout (expected "
                         f"{LAYOUTS[format].looks_for})")
    listing = LAYOUTS[format].load(root, poses == "file")
    records, intrinsics = listing.records[::stride][:max_frames], listing.intrinsics
    options = dict(listing.decode, **({"depth_scale": depth_scale} if depth_scale is not None else {}))
    log.info("%s: %s layout, %d frames, %dx%d", root, format, len(records), intrinsics.width, intrinsics.height)
    decode = DecodeOptions(intrinsics, max_depth=max_depth, **options)
    if records:
        _check_depth_size(records[0].depth_path, intrinsics)
        check_depth_units(records, decode, root, given=depth_scale is not None, max_depth=FusionConfig.max_depth)
    return FrameSequence(records, decode, format=format, root=root, workers=workers)


def _check_depth_size(path: Path, intrinsics: Intrinsics) -> None:
    """The first depth image is as large as the intrinsics say (before anything is decoded)."""
    width, height = image_size(path)
    if (width, height) != (intrinsics.width, intrinsics.height):
        raise InputError(f"{path}: depth is {width}x{height} but the sequence's intrinsics are for "
                         f"{intrinsics.width}x{intrinsics.height}")


# ---------------------------------------------------------------------------------------------
# Depth units. A depth PNG holds integers; the layout says how many make a metre. A wrong guess is
# off by orders of magnitude, so the median valid depth of a few frames tells it apart from a scene.

#: Median valid depth of a plausible RGB-D scan, metres (from a desk at arm's length to a hall).
PLAUSIBLE_MEDIAN_DEPTH_M = (0.1, 20.0)
#: Frames (spread over the sequence) whose depth is sampled at load, and every n-th pixel of them.
DEPTH_CHECK_FRAMES = 3
DEPTH_CHECK_PIXEL_STRIDE = 4
#: The depth units that datasets use, as (raw units per metre, name); the suggestion is the one
#: that puts the median nearest TYPICAL_MEDIAN_DEPTH_M.
DEPTH_UNITS = ((1.0, "whole metres"), (100.0, "centimetres"), (1000.0, "millimetres"),
               (5000.0, "TUM's 1/5000 m"), (10000.0, "0.1 mm"))
TYPICAL_MEDIAN_DEPTH_M = 2.0
#: When less than this share of the sampled depth lies within the max depth, almost nothing would
#: be fused: the depth scale is named.
BEYOND_MAX_DEPTH_SHARE = 0.01


def check_depth_units(records: list[FrameRecord], options: DecodeOptions, root: Path, given: bool = False,
                      max_depth: float | None = None) -> None:
    """Raise :class:`InputError` when the median valid depth of a few frames (before any
    ``max_depth`` cut) is implausible at ``options.depth_scale``, or when nearly all of it lies
    beyond ``max_depth`` (metres; the fusion's, which ``options.max_depth`` overrides), saying
    which units the depth looks like and the ``--depth-scale`` that reads it so. ``given``: the
    scale came from the user."""
    picks = np.unique(np.linspace(0, len(records) - 1, min(len(records), DEPTH_CHECK_FRAMES)).round().astype(int))
    samples = []
    for i in picks:
        path = records[int(i)].depth_path
        raw = read_depth_png(path, options.depth_scale)[::DEPTH_CHECK_PIXEL_STRIDE, ::DEPTH_CHECK_PIXEL_STRIDE]
        samples.append(raw[(raw > 0) & ~np.isin(raw, options.invalid_depth)])
    valid = np.concatenate(samples)
    if len(valid) == 0:
        return  # no depth to judge by; fusion says so if no frame has any
    raw_median = float(np.median(valid))
    median = raw_median / options.depth_scale
    low, high = PLAUSIBLE_MEDIAN_DEPTH_M
    max_depth = options.max_depth if options.max_depth is not None else max_depth
    beyond = max_depth is not None and np.mean(valid > max_depth * options.depth_scale) > 1 - BEYOND_MAX_DEPTH_SHARE
    if low <= median <= high and not beyond:
        return
    units = [u for u in DEPTH_UNITS if u[0] != options.depth_scale and low <= raw_median / u[0] <= high
             and (not beyond or raw_median / u[0] <= max_depth)]
    source = "--depth-scale" if given else "the layout's default"
    found = (f"{root}: the median valid depth of {len(picks)} frames is {median:.3g} m (raw {raw_median:g} at "
             f"{options.depth_scale:g} units per metre, {source}; expected {low:g}-{high:g} m")
    found += f", and within the max depth {max_depth:g} m)" if beyond else ")"
    if not units:
        raise InputError(f"{found}: pass the sensor's --depth-scale (raw units per metre)"
                         + (" or a larger --max-depth" if beyond else ""))
    scale, unit = min(units, key=lambda u: abs(np.log(raw_median / u[0] / TYPICAL_MEDIAN_DEPTH_M)))
    if scale == 1.0:
        raise InputError(f"{found}: the depth looks like {unit} stored as 16-bit integers, too coarse to "
                         f"fuse; re-export it in millimetres, or pass --depth-scale 1 to fuse it anyway")
    other = f", or a --max-depth above {median:.3g} m" if beyond else ""
    raise InputError(f"{found}: the depth looks like {unit}; pass --depth-scale {scale:g}{other}")
