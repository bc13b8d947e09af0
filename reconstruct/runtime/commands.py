"""The ``main`` of every console script: parse, log, run, and turn the toolkit's errors and signals
into one line on stderr and an exit code."""
from __future__ import annotations

import contextlib
import signal
import threading

from reconstruct.runtime.errors import (CheckpointError, DependencyError, InputError, ScanCompleteError, SettingError,
                                        Terminated)


def run_command(prog: str, parser, run, argv=None, interrupted: str = "interrupted",
                settings: dict[str, str] | None = None) -> int:
    """A console script's ``main``: parse ``argv``, set up logging (``-v``), call ``run(args)``,
    and turn the toolkit's errors into one line on stderr and an exit code: 2 for bad input (weights
    and checkpoints included), 3 for
    a missing dependency, 1 for any other toolkit error, an unforeseen ``OSError`` or running out of memory, 130 when
    interrupted (SIGINT, Ctrl-C), 143 when terminated (SIGTERM). A :class:`SettingError` names
    the option of each setting: the option whose destination is the setting's name, or the one
    ``settings`` gives (``{"out": "--out-dir"}``, for a setting whose option has another name)."""
    import logging
    import sys

    args = parser.parse_args(argv)
    level = [logging.WARNING, logging.INFO, logging.DEBUG][min(getattr(args, "verbose", 0), 2)]
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    try:
        with _signals_raise():
            return run(args)
    except (ScanCompleteError, OSError, MemoryError) as err:
        code, kind, message = error_report(err, {**options(parser), **(settings or {})})
        print(f"{prog}: {kind}: {message}", file=sys.stderr)
        return code
    except KeyboardInterrupt:
        print(f"{prog}: {interrupted}", file=sys.stderr)
        return 130
    except Terminated:
        print(f"{prog}: {interrupted} (SIGTERM)", file=sys.stderr)
        return 143


def options(parser) -> dict[str, str]:
    """Each option's long name by the field it sets (``{"stride": "--stride"}``), for
    :meth:`SettingError.message`."""
    names = {}
    for action in parser._actions:  # argparse keeps no public list of its options
        longest = max(action.option_strings, key=len, default=None)
        if longest is not None and longest.startswith("--"):
            names[action.dest] = longest
    return names


def error_report(err: BaseException, names: dict[str, str] | None = None) -> tuple[int, str, str]:
    """``(exit code, kind, message)`` of a toolkit error, an ``OSError`` or a ``MemoryError``: the
    one line a command prints is ``PROG: KIND: MESSAGE``, a :class:`SettingError`'s settings named
    as ``names`` says (:func:`options`). 2 for bad input (weights and checkpoints included), 3 for
    a missing dependency, 1 for the rest."""
    if isinstance(err, SettingError):
        return 2, "error", err.message(names or {})
    if isinstance(err, (InputError, CheckpointError)):  # a weights or checkpoint file is the user's input too
        return 2, "error", str(err)
    if isinstance(err, DependencyError):
        return 3, "missing dependency", str(err)
    if isinstance(err, ScanCompleteError):
        return 1, "error", str(err)
    if isinstance(err, OSError):  # what no check foresaw (a disk that fails mid-run): one line, not a traceback
        where = f"{err.filename}: " if err.filename else ""
        return 1, "error", f"{where}{err.strerror or err}"
    if isinstance(err, MemoryError):
        return 1, "error", f"out of memory ({err or 'an allocation failed'}); use a larger voxel size or fewer frames"
    raise TypeError(f"not an error a command reports in one line: {type(err).__name__}")


@contextlib.contextmanager
def _signals_raise():
    """While the block runs, SIGINT raises ``KeyboardInterrupt`` and SIGTERM :class:`Terminated`
    in the main thread, once: later ones are ignored until the block ends, so that the cleanup the
    first one started (removing temporary files) is not cut short. Signals that were ignored when
    the block began stay ignored (``nohup``)."""
    if threading.current_thread() is not threading.main_thread():  # only it may set handlers
        yield
        return
    signals = (signal.SIGINT, signal.SIGTERM)

    def handler(signum, frame):
        for s in signals:
            signal.signal(s, signal.SIG_IGN)
        raise KeyboardInterrupt if signum == signal.SIGINT else Terminated()

    previous = {s: signal.getsignal(s) for s in signals}
    for s in signals:
        if previous[s] is not signal.SIG_IGN:
            signal.signal(s, handler)
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h if h is not None else signal.SIG_DFL)
