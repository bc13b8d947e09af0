"""``python -m tests.reconstruct.interruptible STAGE ARGS...``: sc-reconstruct with ARGS, which
prints ``STAGE`` on stdout and waits there for a signal, so that a test can interrupt it at that
stage for real (test_signals.py).

STAGE ``fuse``: after the first frame of the fusion stage is fused (the survey is done).
STAGE ``write``: once the mesh's temporary file is written, before it is renamed (the grids,
when asked for, are written already, under their temporary names).
STAGE ``adapt``: after the first step of per-scan adaptation (``--adapt``).
"""
import contextlib
import signal
import sys
import time

#: How long a stage waits for the signal before the run goes on (and the test fails).
WAIT_S = 60


def _wait_here(stage: str) -> None:
    """Prints ``stage``, then waits in short sleeps. One long sleep is not woken when the kernel
    delivers the signal to another of the process's threads (Open3D's, the frame decoders'):
    CPython runs the handler only when the main thread next runs bytecode, so the run slept on
    for the whole minute (a CI failure, SIGINT during fusion)."""
    print(stage, flush=True)
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        time.sleep(0.05)


def main(stage: str, argv: list[str]) -> int:
    # A shell starts a background job (`make test &`, `nohup ... &`) with SIGINT ignored, and Python
    # then leaves it ignored: Ctrl-C is delivered as at a terminal whatever started the tests.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    from complete.cli import reconstruct as cli
    from reconstruct import fusion

    if stage == "fuse":
        integrate = fusion.TSDFFusion.integrate

        def integrate_then_wait(self, frame):
            fused = integrate(self, frame)
            if self.with_color:  # the fusion stage's, not the survey's (depth only)
                _wait_here(stage)
            return fused

        fusion.TSDFFusion.integrate = integrate_then_wait
    elif stage == "write":
        from viz import export

        atomic_path = export.atomic_path

        @contextlib.contextmanager
        def written_then_wait(path):
            with atomic_path(path) as tmp:
                yield tmp
                _wait_here(stage)

        export.atomic_path = written_then_wait
    elif stage == "adapt":
        from complete import adapt

        step = adapt._step

        def step_then_wait(*args, **kwargs):
            loss = step(*args, **kwargs)
            _wait_here(stage)
            return loss

        adapt._step = step_then_wait
    else:
        raise SystemExit(f"unknown stage {stage!r}")
    return cli.main(argv)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2:]))
