"""The task engine (reconstruct.runtime.engine): the same results here, on local processes and on
a Dask cluster of 2 workers started inside the test; a task whose worker dies runs again; a
task's error stops the run. Only the tests of a Dask cluster need the cluster extra."""
import os
import sys
from pathlib import Path

import pytest

from reconstruct.runtime.engine import EngineConfig, run_tasks
from reconstruct.runtime.errors import DependencyError, InputError, ScanCompleteError


def dask_installed() -> bool:
    try:
        import distributed  # noqa: F401
    except ImportError:
        return False
    return True


needs_dask = pytest.mark.skipif(not dask_installed(),
                                reason="the cluster extra (pip install '.[cluster]') is not installed")


def square_and_pid(x):
    return x * x, os.getpid()


def dies_once(marker: str):
    """Kills its own process the first time (a worker lost mid-task), then answers."""
    if not Path(marker).exists():
        Path(marker).write_text("died")
        os._exit(1)
    return "answered"


def fails(x):
    raise ValueError(f"task {x} is broken")


@pytest.mark.parametrize("engine", [
    pytest.param(EngineConfig(), id="here"),
    pytest.param(EngineConfig(workers=2), id="two processes"),
    pytest.param(EngineConfig(address="local", workers=2), id="local dask cluster", marks=needs_dask),
])
def test_every_engine_gives_the_same_results(engine):
    results = dict(run_tasks(square_and_pid, range(6), engine))
    assert {i: r[0] for i, r in results.items()} == {i: i * i for i in range(6)}
    pids = {r[1] for r in results.values()}
    assert (pids == {os.getpid()}) == (not engine.parallel)


@needs_dask
def test_a_task_whose_worker_dies_runs_again(tmp_path):
    marker = tmp_path / "died"
    results = list(run_tasks(dies_once, [str(marker)], EngineConfig(address="local", workers=2, retries=1)))
    assert results == [(0, "answered")] and marker.read_text() == "died"


@needs_dask
def test_a_task_that_kills_every_worker_stops_the_run(tmp_path):
    with pytest.raises(ScanCompleteError, match="worker died"):
        list(run_tasks(os._exit, [3], EngineConfig(address="local", workers=1, retries=0)))


@pytest.mark.parametrize("engine", [
    pytest.param(EngineConfig(workers=2), id="two processes"),
    pytest.param(EngineConfig(address="local", workers=2), id="local dask cluster", marks=needs_dask),
])
def test_a_task_error_is_raised_here(engine):
    with pytest.raises(ValueError, match="task 1 is broken"):
        list(run_tasks(fails, [1], engine))


@needs_dask
def test_a_scheduler_that_does_not_answer_is_named():
    with pytest.raises(InputError, match="no Dask scheduler answered at tcp://127.0.0.1:9"):
        list(run_tasks(square_and_pid, [1], EngineConfig(address="tcp://127.0.0.1:9", timeout=1)))


def test_bad_settings_are_refused():
    with pytest.raises(InputError, match="at least 1"):
        EngineConfig(workers=0)
    with pytest.raises(InputError, match="address is empty"):
        EngineConfig(address=" ")


def test_a_missing_dask_names_the_extra(monkeypatch):
    # Dask absent, whether installed or not: importing either raises ImportError
    monkeypatch.setitem(sys.modules, "dask", None)
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(DependencyError, match=r"\.\[cluster\]"):
        list(run_tasks(square_and_pid, [1], EngineConfig(address="local")))
