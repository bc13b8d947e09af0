"""The camera poses a run fuses (:class:`Trajectory`) and their file (``sc-reconstruct --save-poses``).

A trajectory's poses come from the layout's pose files (``source == 'file'``) or are tracked from
the frames (``'estimate'``: :func:`reconstruct.tracking.estimate_trajectory`); :data:`POSE_SOURCES`
names the two. Conventions: poses are camera-to-world, metres (:mod:`reconstruct.types`).

The file (:func:`write_trajectory`, :func:`read_trajectory`): comment lines start with ``#``
(:data:`TRAJECTORY_HEADER`, then ``# source: SOURCE`` and one ``# dropped: NAME`` per frame not
tracked), then one line per frame: its source file (quoted where it holds spaces) and its 4x4
camera-to-world matrix row by row, 16 numbers.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from reconstruct.runtime.errors import InputError
from reconstruct.types import check_pose

#: Pose sources: the layout's pose files, or tracked from the frames.
POSE_SOURCES = ("file", "estimate")


@dataclass(frozen=True, eq=False)
class Trajectory:
    """The camera poses a run fused with, one per frame kept, and where they came from.

    ``poses[i]`` is frame ``names[i]``'s camera-to-world (metres); ``index[i]`` is its position in
    the sequence given. With ``source == 'estimate'``, ``dropped`` names the frames that could not be
    tracked (not fused), and ``stats`` holds the tracker's numbers."""

    names: tuple[str, ...]  #: each kept frame's source file (or name)
    poses: np.ndarray  #: (N, 4, 4) float64 camera-to-world
    index: np.ndarray  #: (N,) int: position of each kept frame in the input sequence
    source: str = "file"  #: 'file' (the layout's poses) or 'estimate'
    dropped: tuple[str, ...] = ()  #: frames not tracked (estimate only)
    stats: dict = field(default_factory=dict)  #: tracker's numbers (estimate only)

    def __post_init__(self):
        poses = np.asarray(self.poses, np.float64).reshape(-1, 4, 4)
        if not len(poses) == len(self.names) == len(self.index):
            raise ValueError(f"a trajectory needs as many names, poses and indices, got {len(self.names)}, "
                             f"{len(poses)}, {len(self.index)}")
        object.__setattr__(self, "poses", poses)
        object.__setattr__(self, "index", np.asarray(self.index, np.int64))

    def __len__(self) -> int:
        return len(self.names)

    @classmethod
    def given(cls, frames) -> "Trajectory":
        """The poses that ``frames`` carry (a :class:`~reconstruct.readers.FrameSequence`'s are read
        without decoding an image)."""
        records = getattr(frames, "records", None)
        poses = np.asarray(frames.poses) if hasattr(frames, "poses") else np.stack([f.pose for f in frames])
        names = tuple(str(r.depth_path) for r in records) if records is not None else tuple(_frame_names(frames))
        return cls(names, poses, np.arange(len(names)), "file")

    def as_dict(self) -> dict:
        """What a run's JSON records of it (not the poses: :func:`write_trajectory` writes those)."""
        return {"source": self.source, "frames": len(self), "dropped": len(self.dropped), **self.stats}


def _frame_names(frames) -> list[str]:
    base = getattr(frames, "name", "frame")
    return [f"{base}/frame-{i:03d}" for i in range(len(frames))]


def with_trajectory(frames, trajectory: Trajectory):
    """The frames of ``trajectory`` (those it kept), each with its pose: a
    :class:`~reconstruct.readers.FrameSequence` stays lazy."""
    if hasattr(frames, "with_poses"):
        return frames.with_poses(trajectory.index, trajectory.poses)
    return [replace(frames[int(i)], pose=pose) for i, pose in zip(trajectory.index, trajectory.poses)]


# ---------------------------------------------------------------------------------------------
# Writing and reading trajectories

TRAJECTORY_HEADER = ("# camera poses: one frame per line, its source file then its 4x4 camera-to-world matrix "
                     "row by row (16 numbers, metres)")


def write_trajectory(trajectory: Trajectory, path) -> Path:
    """``path``: a header comment, then one line per frame, ``NAME m00 m01 ... m33`` (the frame's
    source file as the reader named it, then its camera-to-world matrix row-major; names with
    spaces are quoted). Written under a temporary name and renamed (inside
    :func:`~reconstruct.runtime.outputs.outputs_together`: with the run's other outputs)."""
    from reconstruct.runtime.outputs import atomic_path

    path = Path(path)
    lines = [TRAJECTORY_HEADER, f"# source: {trajectory.source}"]
    lines += [f"# dropped: {name}" for name in trajectory.dropped]
    for name, pose in zip(trajectory.names, trajectory.poses):
        shown = f'"{name}"' if any(c.isspace() for c in name) else name
        lines.append(shown + " " + " ".join(f"{v:.9g}" for v in pose.ravel()))
    with atomic_path(path) as tmp:
        Path(tmp).write_text("\n".join(lines) + "\n")
    return path


def read_trajectory(path) -> Trajectory:
    """A file of :func:`write_trajectory` (names, poses; ``source`` from its header)."""
    import shlex

    path = Path(path)
    names, poses, source, dropped = [], [], "file", []
    for number, line in enumerate(path.read_text().splitlines(), 1):
        if line.startswith("# source:"):
            source = line.split(":", 1)[1].strip()
        elif line.startswith("# dropped:"):
            dropped.append(line.split(":", 1)[1].strip())
        if not line.strip() or line.startswith("#"):
            continue
        parts = shlex.split(line)
        try:
            values = np.array([float(v) for v in parts[1:]])
        except ValueError:
            values = np.zeros(0)
        if len(parts) != 17 or values.size != 16:
            raise InputError(f"{path}:{number}: expected a frame name and 16 numbers, got {line[:80]!r}")
        names.append(parts[0])
        poses.append(check_pose(values.reshape(4, 4), f"{path}:{number}"))
    return Trajectory(tuple(names), np.array(poses).reshape(-1, 4, 4), np.arange(len(names)), source, tuple(dropped))
