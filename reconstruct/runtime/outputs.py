"""Output helpers: every file the toolkit writes appears whole or not at all, and the files of one
run appear together or not at all (:func:`outputs_together`)."""
from __future__ import annotations

import contextlib
import contextvars
import json
import os
import signal
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from reconstruct.runtime.errors import InputError


@dataclass
class _Staged:
    """The outputs of an :func:`outputs_together` block so far."""

    files: list[tuple[Path, Path]] = field(default_factory=list)  #: (temporary, final) paths, written
    folders: list[Path] = field(default_factory=list)  #: folders the block created, outermost first


_STAGED: contextvars.ContextVar[_Staged | None] = contextvars.ContextVar("staged_outputs", default=None)


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path beside ``path``; rename it onto ``path`` only if the block succeeds
    (inside :func:`outputs_together`: when that block succeeds). The temporary file is removed
    whatever stops the block (an error, Ctrl-C, SIGTERM), and an ``OSError`` from writing it (a
    full disk, a read-only folder) becomes an :class:`InputError` naming ``path``."""
    path = Path(path)
    if not path.parent.is_dir():
        raise InputError(f"{path}: the output folder {path.parent} does not exist")
    tmp = path.with_name(f".{path.name}.partial-{os.getpid()}{path.suffix}")
    staged = _STAGED.get()
    done = False
    try:
        yield tmp
        if staged is not None:
            staged.files.append((tmp, path))
        else:
            os.replace(tmp, path)
        done = True
    except OSError as err:
        raise InputError(f"{path}: cannot write it ({err.strerror or err})") from None
    finally:
        if not done:
            tmp.unlink(missing_ok=True)


@contextlib.contextmanager
def outputs_together():
    """Files written through :func:`atomic_path` inside the block keep their temporary names until
    the block completes, and are then renamed together (with SIGINT and SIGTERM held back, so an
    interrupt cannot split them); if anything stops the block, they are removed, and so are the
    folders that :func:`make_output_folder` created in it. A nested block joins the outer one."""
    if _STAGED.get() is not None:
        yield
        return
    staged = _Staged()
    token = _STAGED.set(staged)
    try:
        yield
        with _signals_deferred():
            for tmp, path in staged.files:
                os.replace(tmp, path)
        staged.files.clear()
        staged.folders.clear()
    finally:
        _STAGED.reset(token)
        for tmp, _ in staged.files:
            tmp.unlink(missing_ok=True)
        for folder in reversed(staged.folders):
            with contextlib.suppress(OSError):  # not empty: something else wrote there meanwhile
                folder.rmdir()


@contextlib.contextmanager
def _signals_deferred():
    """SIGINT and SIGTERM that arrive during the block are handled after it, by the handlers that
    were in place. (Masking them would not do: Open3D's threads would still take them.)"""
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    arrived = []
    previous = {s: signal.signal(s, lambda signum, frame: arrived.append(signum))
                for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler if handler is not None else signal.SIG_DFL)
        for signum in arrived:
            signal.raise_signal(signum)


def make_output_folder(folder) -> Path:
    """``folder`` and its missing parents; inside :func:`outputs_together` they are removed again
    if the block fails."""
    folder = Path(folder)
    missing = []
    parent = folder
    while not parent.exists() and parent != parent.parent:
        missing.append(parent)
        parent = parent.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise InputError(f"{folder}: cannot create the output folder ({err.strerror or err})") from None
    staged = _STAGED.get()
    if staged is not None:
        staged.folders.extend(reversed(missing))
    return folder


def sidecar(path) -> Path:
    """The JSON written next to an output file: ``room.ply`` -> ``room.ply.json``."""
    path = Path(path)
    return path.with_name(path.name + ".json")


def check_new_outputs(*paths, force: bool = False) -> None:
    """Outputs about to be written: their folder exists, and none is there yet unless ``force``."""
    first = Path(paths[0])
    if not first.parent.is_dir():
        raise InputError(f"{first}: the output folder {first.parent} does not exist")
    for path in paths:
        if Path(path).exists() and not force:
            raise InputError(f"{path}: already exists; pass --force to overwrite it")


def write_json(data, path) -> Path:
    with atomic_path(path) as tmp:
        Path(tmp).write_text(json.dumps(data, indent=2, default=_jsonable) + "\n")
    return Path(path)


def _jsonable(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot write {type(value).__name__} as JSON")


def write_npz(arrays: dict, path) -> Path:
    """``arrays`` as a compressed ``.npz`` at ``path``, written under a temporary name and renamed."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:  # a file object: np.savez would append .npz to the temporary name
            np.savez_compressed(f, **arrays)
    return Path(path)
