"""Independent tasks spread over processes: in this process, on a pool of local processes, or on
a Dask distributed cluster (the optional ``cluster`` extra, ``pip install '.[cluster]'``).

A task is ``fn(task)`` for a picklable module-level ``fn`` and a picklable ``task``; it must be a
pure function of its task (its own outputs written atomically, under names no other task uses), so
that running it again after a worker died, or on another machine, gives the same result.
:func:`run_tasks` yields ``(index, result)`` as tasks finish, in any order; an exception raised by
a task stops the run and is raised here (callers that go on past failing tasks catch them inside
``fn`` and return them as results).

Where tasks run (:class:`EngineConfig`):

- ``address=None``: here, one after another (``workers=1``), or on ``workers`` local processes
  (``concurrent.futures``, started by ``spawn``).
- ``address="local"``: a Dask cluster of ``workers`` processes on this machine, started for the
  run and stopped after it. A task whose worker dies (killed, out of memory) is run again on
  another, up to ``retries`` times.
- ``address="tcp://HOST:8786"``: the scheduler of a running Dask cluster (``dask scheduler`` on one
  machine, ``dask worker tcp://HOST:8786`` on each of the others). Its workers need the toolkit
  installed and the task's files (inputs and output folders) at the same paths: a shared file
  system. How often a task is retried is the scheduler's setting there
  (``distributed.scheduler.allowed-failures``).
"""
from __future__ import annotations

import logging
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from functools import partial
from multiprocessing import get_context

from reconstruct.runtime.errors import DependencyError, InputError, ScanCompleteError

log = logging.getLogger(__name__)

#: The thread counts of numerical libraries, set per worker process to its share of the cores.
THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")

#: What installs the engine.
EXTRA = "pip install '.[cluster]' (Dask distributed)"


@dataclass(frozen=True)
class EngineConfig:
    """Where :func:`run_tasks` runs tasks."""

    address: str | None = None
    """None: this machine without Dask (one process, or a pool of ``workers``); ``"local"``: a
    Dask cluster of ``workers`` processes started here for the run; any other string: the address
    of a running Dask scheduler (``tcp://HOST:8786``)."""
    workers: int = 1
    """Processes on this machine (``address`` None or ``"local"``); ignored for a running cluster,
    which has its own."""
    retries: int = 2
    """``"local"``: times a task is started again after its worker died, before the run fails."""
    timeout: float = 20.0
    """Seconds to wait for a running cluster's scheduler to answer."""

    def __post_init__(self):
        if self.workers < 1:
            raise InputError(f"workers must be at least 1, got {self.workers}")
        if self.retries < 0:
            raise InputError(f"retries must be >= 0, got {self.retries}")
        if self.address is not None and not str(self.address).strip():
            raise InputError("the engine's address is empty; give 'local' or a Dask scheduler's tcp://HOST:PORT")

    @property
    def parallel(self) -> bool:
        """Whether tasks run in other processes than this one."""
        return self.address is not None or self.workers > 1

    @property
    def task_threads(self) -> int:
        """Threads a task may use: this machine's cores shared by the ``workers`` processes that
        run tasks on it at once; 0 (as many as the process has) when tasks run here one at a
        time, or on a running cluster, whose workers' threads are its own setting."""
        if self.address is None and self.workers == 1 or self.address not in (None, "local"):
            return 0
        return max(1, (os.cpu_count() or 1) // self.workers)

    def describe(self) -> str:
        if self.address is None:
            return "this process" if self.workers == 1 else f"{self.workers} local processes"
        if self.address == "local":
            return f"a local Dask cluster of {self.workers} worker(s)"
        return f"the Dask cluster at {self.address}"


def add_engine_arguments(parser, tasks: str, shared: str) -> None:
    """``--workers K`` and ``--engine ADDRESS`` on a command's ``parser`` (or argument group), the
    same in every command: ``tasks`` says what runs as tasks, ``shared`` what a running cluster's
    workers must see at the same paths."""
    parser.add_argument("--workers", type=int, default=1, metavar="K",
                        help=f"{tasks} at a time on this machine, each with its share of the cores, with or without "
                             f"--engine local (default 1)")
    parser.add_argument("--engine", default=None, metavar="ADDRESS",
                        help=f"run the {tasks} on Dask distributed: local, a cluster of --workers processes started "
                             f"here, or a running scheduler's tcp://HOST:8786, whose workers see {shared} at the same "
                             "paths (needs the cluster extra: pip install '.[cluster]')")


def engine_config(args) -> EngineConfig:
    """The :class:`EngineConfig` of a command's ``--workers`` and ``--engine``."""
    return EngineConfig(address=args.engine, workers=args.workers)


def run_tasks(fn: Callable, tasks: Sequence, engine: EngineConfig | None = None,
              initializer: Callable[[], None] | None = None, name: str = "task") -> Iterator[tuple[int, object]]:
    """``(index, fn(tasks[index]))`` for every task, as they finish, on ``engine``.

    Each process that runs tasks on this machine beside others is held to its share of the cores
    first (:func:`limit_threads` with ``engine.task_threads``); then ``initializer()`` runs in it
    once, before its first task (in this process too, when ``engine`` runs them here): the
    threads of a library the engine does not know, say. ``name`` prefixes the tasks' keys on a
    Dask cluster (its dashboard shows them)."""
    engine = engine or EngineConfig()
    tasks = list(tasks)
    if not tasks:
        return
    if engine.task_threads:
        initializer = partial(_start_worker, engine.task_threads, initializer)
    if engine.address is not None:
        yield from _dask(fn, tasks, engine, initializer, name)
    elif engine.workers == 1:
        if initializer is not None:
            initializer()
        for i, task in enumerate(tasks):
            yield i, fn(task)
    else:
        yield from _pool(fn, tasks, engine.workers, initializer)


def _pool(fn, tasks, workers: int, initializer) -> Iterator[tuple[int, object]]:
    pool = ProcessPoolExecutor(min(workers, len(tasks)), mp_context=get_context("spawn"), initializer=initializer)
    try:
        pending = {pool.submit(fn, task): i for i, task in enumerate(tasks)}
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                yield pending.pop(future), future.result()
    finally:
        pool.shutdown(cancel_futures=True)


def limit_threads(threads: int) -> None:
    """This process's threads: OpenMP's, MKL's and OpenBLAS's (for the libraries that start their
    pools later) and Open3D's, ``threads`` each."""
    import open3d as o3d

    for name in THREAD_VARIABLES:
        os.environ[name] = str(threads)
    o3d.utility.set_max_threads(threads)


def _start_worker(threads: int, initializer) -> None:
    limit_threads(threads)
    if initializer is not None:
        initializer()


_INITIALIZED: set = set()


def _call(fn, task, initializer):
    """A task on a Dask worker: the process's ``initializer`` first, once."""
    if initializer is not None:
        name = getattr(initializer, "__qualname__", None) or repr(initializer)
        if (initializer.__module__, name) not in _INITIALIZED:
            initializer()
            _INITIALIZED.add((initializer.__module__, name))
    return fn(task)


def connect(engine: EngineConfig):
    """``(client, cluster)`` for ``engine.address``: a new local cluster (``cluster`` to close
    after the client), or a client of a running one (``cluster`` None)."""
    try:
        import dask
        from distributed import Client, LocalCluster
    except ImportError:
        raise DependencyError(f"the engine {engine.address!r} needs Dask distributed: {EXTRA}") from None
    if engine.address == "local":
        # No pre-spawn environment: Dask's nanny would start workers with MALLOC_TRIM_THRESHOLD_=65536,
        # which makes glibc give memory back after every large numpy temporary and slows numpy-heavy tasks
        settings = {"distributed.scheduler.allowed-failures": engine.retries, "distributed.nanny.pre-spawn-environ": {}}
        with dask.config.set(settings):
            cluster = LocalCluster(n_workers=engine.workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None, silence_logs=logging.ERROR,
                                   env={name: str(engine.task_threads) for name in THREAD_VARIABLES})
        return Client(cluster), cluster
    try:
        return Client(engine.address, timeout=f"{engine.timeout}s"), None
    except (OSError, TimeoutError, ValueError) as err:
        raise InputError(f"no Dask scheduler answered at {engine.address} ({err}); start one with "
                         "'dask scheduler', or use --engine local") from None


def _dask(fn, tasks, engine: EngineConfig, initializer, name: str) -> Iterator[tuple[int, object]]:
    client, cluster = connect(engine)  # first: it says when Dask is not installed
    from distributed import as_completed
    from distributed.scheduler import KilledWorker

    futures = []
    try:
        log.info("%d %s(s) on %s (%s)", len(tasks), name, engine.describe(), client.dashboard_link or "no dashboard")
        futures = [client.submit(_call, fn, task, initializer, key=f"{name}-{os.getpid()}-{i}", pure=False)
                   for i, task in enumerate(tasks)]
        index = {f.key: i for i, f in enumerate(futures)}
        for future in as_completed(futures):
            i = index[future.key]
            try:
                result = future.result()
            except KilledWorker:
                raise ScanCompleteError(f"{name} {i} was started {engine.retries + 1} time(s) and its worker died "
                                        f"each time (out of memory?); the run stops") from None
            future.release()
            yield i, result
    finally:
        for future in futures:
            future.cancel()
        client.close()
        if cluster is not None:
            cluster.close()
