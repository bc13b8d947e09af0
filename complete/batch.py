"""Many scans, each run as :func:`complete.run.run_scan` runs one, on this machine's cores or a
Dask cluster (:mod:`reconstruct.runtime.engine`): what ``sc-reconstruct --rgbd-list`` runs.

A list file holds one scan folder per line (relative paths are read from the list's folder; blank
lines and ``#`` comments are skipped). Each scan's outputs are named after its folder, ``NAME``, in
the batch's folder, so two scans of one name are refused. A scan whose mesh and JSON are both
there is skipped (``force``: made again). A scan that fails does not stop the others.
``summary.tsv`` in the folder lists every scan of the list, one line each, as the scans finish:
``done``, ``skipped`` or ``failed``, its folder, its mesh, seconds, and for a failure the one
line a single run would have printed. It is rewritten whole after each scan, so it is complete
whenever it is read.
"""
from __future__ import annotations

import logging
import os
import sys
import time
from dataclasses import dataclass, field, replace
from functools import partial
from pathlib import Path

from complete.run import ScanRequest, run_scan
from reconstruct.runtime.commands import error_report
from reconstruct.runtime.engine import EngineConfig, run_tasks
from reconstruct.runtime.errors import InputError, ScanCompleteError, SettingError
from reconstruct.runtime.outputs import atomic_path, check_outputs, sidecar

log = logging.getLogger(__name__)

SUMMARY = "summary.tsv"
COLUMNS = ("status", "scan", "mesh", "seconds", "reason")
MESH_FORMATS = ("ply", "obj", "glb")


@dataclass(frozen=True)
class BatchRequest:
    """A batch: the scans of a list, each run as ``scan`` with its folder, into ``out_dir``."""

    scans: Path
    """The list file: one RGB-D sequence folder per line."""
    out_dir: Path
    """The folder of the scans' outputs (``NAME.ply`` and its JSON, ``NAME.png``) and ``summary.tsv``."""
    scan: ScanRequest
    """Every scan's request; its frames' path and outputs are each scan's own (:func:`batch_jobs`),
    so it names no snapshot, poses or grids file of its own."""
    mesh_format: str = "ply"
    """The scans' mesh format (:data:`MESH_FORMATS`)."""
    snapshots: bool = False
    """Also each scan's snapshot, ``NAME.png``."""
    engine: EngineConfig = field(default_factory=EngineConfig)
    """Where the scans run."""

    def __post_init__(self):
        if self.mesh_format not in MESH_FORMATS:
            raise InputError(f"the mesh format must be one of {', '.join(MESH_FORMATS)}, got {self.mesh_format!r}")
        for name in ("snapshot", "save_poses", "save_grids"):
            if getattr(self.scan, name) is not None:
                raise SettingError("{} names one scan's output; a batch names each scan's outputs after it in its "
                                   "folder (snapshots adds NAME.png)", name, "snapshots")

    @property
    def summary(self) -> Path:
        return Path(self.out_dir) / SUMMARY


@dataclass(frozen=True)
class ScanJob:
    """One scan of a batch."""

    scan: str  #: the scan's folder, absolute
    request: ScanRequest  #: the batch's request with this scan's folder and outputs


def read_list(path: Path) -> list[Path]:
    """The scan folders of a list file, resolved against the list's folder."""
    try:
        lines = Path(path).read_text().splitlines()
    except OSError as err:
        raise InputError(f"{path}: cannot read the list of scans ({err.strerror or err})") from None
    scans = []
    for line in lines:
        line = line.split("#", 1)[0].strip()
        if line:
            scan = Path(line).expanduser()
            scans.append(scan if scan.is_absolute() else Path(path).parent / scan)
    if not scans:
        raise InputError(f"{path}: lists no scan folder (one per line expected)")
    return [Path(os.path.abspath(s)) for s in scans]  # not resolved: a symbolic link may name a scan


def batch_jobs(batch: BatchRequest, scans: list[Path]) -> list[ScanJob]:
    """Each scan's job, named after its folder (two of one name are refused)."""
    seen: dict[str, Path] = {}
    jobs = []
    out_dir = Path(batch.out_dir)
    for scan in scans:
        name = scan.name
        if name in seen:
            raise InputError(f"{batch.scans}: two scans are named {name!r} ({seen[name]} and {scan}); their "
                             f"outputs would share {out_dir / name}.{batch.mesh_format}")
        seen[name] = scan
        request = replace(batch.scan, frames=replace(batch.scan.frames, path=scan),
                          out=out_dir / f"{name}.{batch.mesh_format}",
                          snapshot=out_dir / f"{name}.png" if batch.snapshots else None)
        jobs.append(ScanJob(str(scan), request))
    return jobs


def done(job: ScanJob) -> bool:
    """Whether the scan's mesh and JSON are both there (a run writes them together)."""
    return job.request.out.exists() and sidecar(job.request.out).exists()


def reconstruct_scan(job: ScanJob) -> dict:
    """Run one scan as its single run would; its failure is returned, not raised."""
    t = time.perf_counter()
    record = {"status": "done", "scan": job.scan, "mesh": str(job.request.out), "reason": ""}
    try:
        run_scan(job.request)
    except (ScanCompleteError, OSError, MemoryError) as err:  # the line its single run would print
        code, _, message = error_report(err)
        record.update(status="failed", reason=message, input_error=code == 2)
    except Exception as err:  # a bug shows in the summary and the log, and the batch goes on
        log.exception("%s: unexpected error", job.scan)
        record.update(status="failed", reason=f"{type(err).__name__}: {err}", input_error=False)
    record["seconds"] = round(time.perf_counter() - t, 1)
    return record


def torch_threads(threads: int) -> None:
    """A worker's torch threads: its share of the cores (the engine sets the others')."""
    import torch

    torch.set_num_threads(threads)


def write_summary(path: Path, rows: list[dict]) -> None:
    """The summary file, whole, atomically."""
    lines = ["\t".join(COLUMNS)]
    for r in rows:
        reason = " ".join(str(r.get("reason", "")).split())  # one line, no tabs
        lines.append("\t".join([r["status"], r["scan"], r["mesh"], f"{r.get('seconds', 0):.1f}", reason]))
    with atomic_path(path) as tmp:
        Path(tmp).write_text("\n".join(lines) + "\n")


@dataclass(frozen=True)
class BatchOutcome:
    """What a batch did: one summary row per scan of the list, in its order."""

    rows: list[dict]
    engine: str  #: where the scans ran, in words

    summary: Path  #: the summary file written

    def count(self, status: str) -> int:
        return sum(r["status"] == status for r in self.rows)

    def error(self) -> ScanCompleteError | None:
        """None when no scan failed; else the error that names the first failure: an
        :class:`InputError` when every scan that failed had bad input."""
        failed = [r for r in self.rows if r["status"] == "failed"]
        if not failed:
            return None
        message = (f"{len(failed)} of {len(self.rows)} scans failed (why: {self.summary}); the first: "
                   f"{failed[0]['scan']}: {failed[0]['reason']}")
        return InputError(message) if all(r.get("input_error") for r in failed) else ScanCompleteError(message)


def run_batch(batch: BatchRequest, progress: bool | None = None) -> BatchOutcome:
    """Every scan of the list, and the summary after each. A scan that fails is a row of the
    outcome (:meth:`BatchOutcome.error`); what stops the whole batch (a bad list, an output that
    cannot be written) raises."""
    from tqdm import tqdm

    out_dir = Path(batch.out_dir)
    check_outputs([batch.summary], force=True)
    if not out_dir.is_dir():
        raise InputError(f"{out_dir}: the batch's output folder must be an existing folder")
    jobs = batch_jobs(batch, read_list(batch.scans))
    rows = {}
    todo = []
    for job in jobs:
        if done(job) and not batch.scan.force:
            rows[job.scan] = {"status": "skipped", "scan": job.scan, "mesh": str(job.request.out), "seconds": 0.0,
                              "reason": "its mesh and JSON are there already"}
        else:
            check_outputs(job.request.outputs()[:2] + ([job.request.snapshot] if job.request.snapshot else []),
                          force=batch.scan.force)
            todo.append(job)

    def ordered():
        return [rows[j.scan] for j in jobs if j.scan in rows]

    write_summary(batch.summary, ordered())
    engine = batch.engine
    bar = tqdm(total=len(jobs), initial=len(jobs) - len(todo), desc="sc-reconstruct scans", unit="scan",
               file=sys.stderr, disable=not sys.stderr.isatty() if progress is None else not progress)
    with bar:
        threads = partial(torch_threads, engine.task_threads) if engine.task_threads else None
        for _, record in run_tasks(reconstruct_scan, todo, engine, threads, name="scan"):
            rows[record["scan"]] = record
            write_summary(batch.summary, ordered())
            bar.update()
            if record["status"] == "failed":
                log.warning("%s: failed: %s", record["scan"], record["reason"])
    return BatchOutcome(ordered(), engine.describe(), batch.summary)
