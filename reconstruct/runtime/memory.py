"""The memory this process may still use, read from the system (no Open3D, no torch), for the
estimates that refuse oversized runs (:mod:`reconstruct.resources`) and the completion's tiling
budget (:mod:`complete.network.hierarchy`)."""
from __future__ import annotations

from pathlib import Path


def available_memory(root: Path = Path("/")) -> tuple[int, str] | None:
    """(bytes, where that figure comes from): ``MemAvailable`` of ``/proc/meminfo``, or what is
    left under this process's cgroup memory limit when that is lower; None where neither can be
    read (not Linux). ``root``: where ``/proc`` and ``/sys`` are (tests)."""
    found = []
    try:
        for line in (root / "proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                found.append((int(line.split()[1]) * 1024, "MemAvailable in /proc/meminfo"))
    except (OSError, ValueError, IndexError):
        pass
    cgroup = _cgroup_room(root)
    if cgroup is not None:
        found.append(cgroup)
    return min(found) if found else None


def _cgroup_room(root: Path) -> tuple[int, str] | None:
    """The memory left under this process's cgroup limit (v2, else v1), if it has one."""
    try:
        lines = (root / "proc/self/cgroup").read_text().splitlines()
    except OSError:
        return None
    for line in lines:
        if line.count(":") < 2:
            continue
        _, controllers, path = line.split(":", 2)
        folders = []
        if controllers == "":  # cgroup v2
            folder = root / "sys/fs/cgroup" / path.lstrip("/")
            folders.append((folder / "memory.max", folder / "memory.current"))
        elif "memory" in controllers.split(","):
            for folder in (root / "sys/fs/cgroup/memory" / path.lstrip("/"), root / "sys/fs/cgroup/memory"):
                folders.append((folder / "memory.limit_in_bytes", folder / "memory.usage_in_bytes"))
        for limit_path, usage_path in folders:
            try:
                text = limit_path.read_text().strip()
                limit = None if text == "max" else int(text)
                usage = int(usage_path.read_text())
            except (OSError, ValueError):
                continue
            if limit is not None and limit < 2 ** 60:  # v1 writes "no limit" as about 2^63
                return max(0, limit - usage), f"the cgroup limit in /{limit_path.relative_to(root)}"
    return None
