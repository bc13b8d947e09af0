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

The modules, by concept:

- :mod:`.loading`: :func:`load_frames`, :func:`detect_format`, :data:`FORMATS`
- :mod:`.frames`: :class:`FrameRecord`, :class:`DecodeOptions`, decoding one frame, the lazy
  :class:`FrameSequence`
- :mod:`.decoding`: decoding a batch of frames at a time on a few threads
- :mod:`.images` and :mod:`.image_header`: depth and colour pixels; image sizes from the header
- :mod:`.text_files`: small files of numbers (camera matrices, poses) and text files
- :mod:`.sequence_files`: image lists, colour-depth pairing and pose files shared by the layouts
- :mod:`.registry` and :mod:`.layouts`: the layouts, one module each, in detection order
- :mod:`.tum_association`: TUM's index files, associated by timestamp
- :mod:`.depth_units`: the check that the depth scale gives a plausible scene

A new layout is one new module in :mod:`reconstruct.readers.layouts` that calls
:func:`~reconstruct.readers.registry.register` with a :class:`~reconstruct.readers.registry.Layout`.
"""
from reconstruct.readers.depth_units import check_depth_units
from reconstruct.readers.frames import DecodeOptions, FrameRecord, FrameSequence, decode_depth, decode_frame
from reconstruct.readers.image_header import image_size
from reconstruct.readers.images import read_color, read_depth_png
from reconstruct.readers.layouts import LAYOUTS
from reconstruct.readers.layouts.redwood import read_pinhole_json, read_trajectory_log
from reconstruct.readers.loading import FORMATS, detect_format, load_frames
from reconstruct.readers.sequence_files import KINECT_DEFAULT
from reconstruct.readers.tum_association import associate_tum, tum_pose

__all__ = [
    "FORMATS", "KINECT_DEFAULT", "LAYOUTS", "DecodeOptions", "FrameRecord", "FrameSequence", "associate_tum",
    "check_depth_units", "decode_depth", "decode_frame", "detect_format", "image_size", "load_frames",
    "read_color", "read_depth_png", "read_pinhole_json", "read_trajectory_log", "tum_pose",
]
