"""Output helpers: every file the toolkit writes appears whole or not at all, and the files of one
run appear together or not at all (:func:`outputs_together`).

A command checks every path it will write before it reads its input (:func:`check_outputs`): a
folder where a file goes, a file where a folder goes, a parent that is missing, not a folder or not
writable, two outputs that are one file. It writes each file under a temporary name beside the
final one (:func:`atomic_path`), flushed to disk, and publishes them all at the end of its
:func:`outputs_together` block, holding a lock on each output folder: a file an output replaces is
kept under a hidden name until every rename has succeeded, and put back if one fails. ``--force``
replaces files only, never a folder.
"""
from __future__ import annotations

import contextlib
import contextvars
import json
import logging
import os
import signal
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from reconstruct.runtime.errors import InputError, SettingError

log = logging.getLogger(__name__)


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
    if path.is_dir():
        raise SettingError(f"{path}: is a folder, and a file goes here; give a file name ({{}} never replaces "
                           "a folder)", "force")
    tmp = path.with_name(f".{path.name}.partial-{os.getpid()}{path.suffix}")
    staged = _STAGED.get()
    done = False
    try:
        yield tmp
        _flush(tmp)
        if staged is not None:
            staged.files.append((tmp, path))
        else:
            publish([(tmp, path)])
        done = True
    except OSError as err:
        raise InputError(f"{path}: cannot write it ({err.strerror or err})") from None
    finally:
        if not done:
            tmp.unlink(missing_ok=True)


@contextlib.contextmanager
def outputs_together(replace: bool = True):
    """Files written through :func:`atomic_path` inside the block keep their temporary names until
    the block completes, and are then published together by :func:`publish` (with SIGINT and
    SIGTERM held back, so an interrupt cannot split them); if anything stops the block, they are
    removed, and so are the folders that :func:`make_output_folder` created in it. With ``replace``
    False an output that appeared meanwhile (another run's) stops the block instead of being
    replaced. A nested block joins the outer one."""
    if _STAGED.get() is not None:
        yield
        return
    staged = _Staged()
    token = _STAGED.set(staged)
    try:
        yield
        publish(staged.files, replace=replace)
        staged.files.clear()
        staged.folders.clear()
    finally:
        _STAGED.reset(token)
        for tmp, _ in staged.files:
            tmp.unlink(missing_ok=True)
        for folder in reversed(staged.folders):
            with contextlib.suppress(OSError):  # not empty: something else wrote there meanwhile
                folder.rmdir()


def publish(files: list[tuple[Path, Path]], replace: bool = True) -> None:
    """Rename each ``(temporary, final)`` pair into place, all or none: under an exclusive lock on
    every final folder (a second run publishing to the same outputs waits, so the set that stays
    is one run's), with SIGINT and SIGTERM held back. A final file that exists is first linked (or
    copied) to a hidden backup; if any step fails, the files already published are put back as
    they were and the error is raised. ``replace`` False: an existing final file is an
    :class:`InputError` (nothing is published)."""
    if not files:
        return
    folders = sorted({Path(os.path.abspath(final)).parent for _, final in files})
    with _signals_deferred(), _folders_locked(folders):
        for _, final in files:
            if final.is_dir():
                raise SettingError(f"{final}: is a folder, and a file goes here; give a file name ({{}} never "
                                   "replaces a folder)", "force")
            if not replace and (final.exists() or final.is_symlink()):
                raise SettingError(f"{final}: already exists (written by another run meanwhile); pass {{}} to "
                                   "overwrite it", "force")
        done: list[tuple[Path, Path | None]] = []
        final = files[0][1]
        try:
            for tmp, final in files:
                backup = _backup(final)
                done.append((final, backup))
                os.replace(tmp, final)
        except OSError as err:
            _restore(done)
            raise InputError(f"{final}: cannot write it ({err.strerror or err}); the outputs are as they were "
                             "before") from None
        except BaseException:
            _restore(done)
            raise
        for _, backup in done:
            if backup is not None:
                with contextlib.suppress(OSError):
                    backup.unlink()


def _backup(final: Path) -> Path | None:
    """A hidden second name for the file at ``final`` (a hard link, or a copy where links are not
    supported), or None when there is none to keep."""
    if not (final.exists() or final.is_symlink()):
        return None
    backup = final.with_name(f".{final.name}.replaced-{os.getpid()}")
    backup.unlink(missing_ok=True)
    try:
        os.link(final, backup, follow_symlinks=False)
    except OSError:
        import shutil

        shutil.copy2(final, backup, follow_symlinks=False)
    return backup


def _restore(done: list[tuple[Path, Path | None]]) -> None:
    """Undo the renames of :func:`publish` that happened, latest first: the replaced file back from
    its backup, a new file removed. A step that fails is logged, and its backup kept."""
    for final, backup in reversed(done):
        try:
            if backup is not None:
                os.replace(backup, final)
                backup.unlink(missing_ok=True)  # still there when the failed rename had left ``final`` as it was
            else:
                final.unlink(missing_ok=True)
        except OSError as err:
            log.error("%s: could not put the previous file back (%s); it is kept as %s", final,
                      err.strerror or err, backup)


@contextlib.contextmanager
def _folders_locked(folders: list[Path]):
    """An exclusive ``flock`` on each of ``folders`` (in a fixed order, so two runs cannot
    deadlock), where the platform has one."""
    try:
        import fcntl
    except ImportError:  # not POSIX: publishing is still all or none, but not serialised
        yield
        return
    fds = []
    try:
        for folder in folders:
            fd = os.open(folder, os.O_RDONLY)
            fds.append(fd)
            fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        for fd in reversed(fds):
            os.close(fd)  # releases the lock


def _flush(path: Path) -> None:
    """The written file's data on disk before it is renamed into place (a crash after the rename
    then leaves the new file whole, not empty)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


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


def check_outputs(files=(), folders=(), force: bool = False, inputs=()) -> None:
    """Every path a command will write, checked before it reads any input; raises an
    :class:`InputError` naming the first path that is wrong. ``files``: the files, in folders that
    exist or are among ``folders``; ``folders``: the folders the command creates where missing.
    Wrong: a folder where a file goes, a file where a folder goes or that should hold an output, a
    missing folder, a folder that cannot be written, an existing file without ``force`` (and one
    that is not a regular file, with it), two outputs that are one file (the same path, or links
    to one) or one path (a file and a folder), and an output that is one of ``inputs`` (the files
    the command reads: ``--force`` never overwrites them)."""
    files, folders = [Path(f) for f in files], [Path(d) for d in folders]
    made = {Path(os.path.abspath(d)) for d in folders}
    for folder in folders:
        if folder.exists() and not folder.is_dir():
            raise SettingError(f"{folder}: is a file, and a folder goes here; give a folder name ({{}} never "
                               "replaces a file with a folder)", "force")
        _check_ancestors(folder)
    for path in files:
        if path.is_dir():
            raise SettingError(f"{path}: is a folder, and a file goes here; give a file name ({{}} never replaces "
                               "a folder)", "force")
        parent = path.parent
        if parent.exists() and not parent.is_dir():
            raise InputError(f"{parent}: is a file, so {path.name} cannot be written inside it; give a folder")
        if not parent.exists():
            if Path(os.path.abspath(parent)) not in made:
                raise InputError(f"{path}: the output folder {parent} does not exist")
            _check_ancestors(parent)
        if path.exists() and not path.is_file():
            raise InputError(f"{path}: is not a regular file (a device, pipe or socket); give the name of a file")
        if (path.exists() or path.is_symlink()) and not force:
            raise SettingError(f"{path}: already exists; pass {{}} to overwrite it", "force")
        for folder in made:
            if folder == Path(os.path.abspath(path)) or Path(os.path.abspath(path)) in folder.parents:
                raise InputError(f"{path}: is both an output file and the output folder {folder} (or holds it); "
                                 "give them different paths")
    read = {identity: Path(p) for p in inputs for identity in _identities(Path(p))}
    for path in files:
        for identity in _identities(path):
            if identity in read:
                raise InputError(f"{path}: is {read[identity]}, which this command reads; write the output "
                                 "elsewhere")
    seen: dict = {}
    for path in files:
        for identity in _identities(path):
            if identity in seen and seen[identity] != path:
                raise InputError(f"{seen[identity]} and {path}: are one file; give each output a path of its own")
            seen[identity] = path
    for folder in sorted({_nearest_existing(p) for p in files + folders}):
        check_writable(folder)


def _check_ancestors(folder: Path) -> None:
    """The nearest existing ancestor of ``folder`` is a folder (one to be created inside)."""
    ancestor = _nearest_existing(folder)
    if not ancestor.is_dir():
        raise InputError(f"{ancestor}: is a file, so the folder {folder} cannot be created inside it")


def _nearest_existing(path: Path) -> Path:
    """The existing folder that is ``path`` or, nearest, above it (absolute)."""
    path = Path(os.path.abspath(path))
    return path if path.is_dir() else existing_folder(path)


def existing_folder(path: Path) -> Path:
    """The folder that will hold the file ``path``: its parent, or the nearest existing ancestor
    when the parent is created on writing (``--save-grids DIR``)."""
    folder = Path(path).parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    return folder


def _identities(path: Path) -> list:
    """What makes two output paths one file: the resolved path, and the inode of an existing file."""
    out = [("path", os.path.realpath(path))]
    with contextlib.suppress(OSError):
        st = os.stat(path)
        out.append(("inode", st.st_dev, st.st_ino))
    return out


def check_writable(folder: Path) -> None:
    """Create and remove a file in ``folder``: permissions, read-only file systems and full inode
    tables all show up here (``os.access`` does not see the latter two, nor applies to root)."""
    import tempfile

    try:
        fd, probe = tempfile.mkstemp(prefix=".sc-write-test-", dir=folder)
    except OSError as err:
        raise InputError(f"{folder}: cannot write the outputs here ({err.strerror or err})") from None
    os.close(fd)
    os.unlink(probe)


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
    """``arrays`` as a compressed ``.npz`` at ``path`` (what ``np.savez_compressed`` writes, less
    the time of writing: the same arrays make the same bytes), written under a temporary name and
    renamed."""
    import zipfile

    with atomic_path(path) as tmp:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED, allowZip64=True) as archive:
            for name, value in arrays.items():
                member = zipfile.ZipInfo(f"{name}.npy", date_time=NPZ_DATE)
                member.compress_type = zipfile.ZIP_DEFLATED
                with archive.open(member, "w", force_zip64=True) as f:
                    np.lib.format.write_array(f, np.asanyarray(value), allow_pickle=False)
    return Path(path)


#: The modification time of every member of the ``.npz`` files the toolkit writes (zip's epoch).
NPZ_DATE = (1980, 1, 1, 0, 0, 0)
