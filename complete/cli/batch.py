"""``sc-reconstruct --rgbd-list LIST --out-dir DIR``: many scans, each reconstructed as one
``sc-reconstruct --rgbd SCAN --out DIR/NAME.ply`` with the same options would, on this machine's
cores (``--workers``) or a Dask cluster (``--engine``).

``LIST`` holds one scan folder per line (relative paths are read from the list's folder; blank
lines and ``#`` comments are skipped). ``NAME`` is the folder's name, so two scans of one name are
refused. A scan whose mesh and JSON are both in ``DIR`` is skipped (``--force``: made again). A
scan that fails does not stop the others. ``DIR/summary.tsv`` lists every scan of the list, one
line each, as the scans finish: ``done``, ``skipped`` or ``failed``, its folder, its mesh, seconds,
and for a failure the one line a single run would have printed. It is rewritten whole after each
scan, so it is complete whenever it is read.
"""
from __future__ import annotations

import argparse
import logging
import os
import sys
import time
from dataclasses import dataclass
from functools import partial
from pathlib import Path

from reconstruct.runtime.commands import error_report
from reconstruct.runtime.errors import InputError, ScanCompleteError
from reconstruct.runtime.outputs import atomic_path, check_outputs, sidecar

log = logging.getLogger("sc-reconstruct")

SUMMARY = "summary.tsv"
COLUMNS = ("status", "scan", "mesh", "seconds", "reason")
#: Options that name one output file of one scan: a batch names its outputs after each scan.
SINGLE_OUTPUTS = (("snapshot", "--snapshot"), ("save_poses", "--save-poses"), ("save_grids", "--save-grids"))


@dataclass(frozen=True)
class ScanJob:
    """One scan of a batch: the arguments of its single ``sc-reconstruct`` run."""

    scan: str  #: the scan's folder, absolute
    args: argparse.Namespace  #: ``sc-reconstruct --rgbd scan --out DIR/NAME.EXT`` and the batch's other options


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


def batch_jobs(args, scans: list[Path]) -> list[ScanJob]:
    """Each scan's job, named after its folder (two of one name are refused)."""
    seen: dict[str, Path] = {}
    jobs = []
    for scan in scans:
        name = scan.name
        if name in seen:
            raise InputError(f"{args.rgbd_list}: two scans are named {name!r} ({seen[name]} and {scan}); their "
                             f"outputs would share {args.out_dir / name}.{args.mesh_format}")
        seen[name] = scan
        single = argparse.Namespace(**vars(args))
        single.rgbd, single.rgbd_list, single.out_dir = scan, None, None
        single.workers, single.engine, single.snapshots = 1, None, False  # the batch's own options
        single.out = args.out_dir / f"{name}.{args.mesh_format}"
        single.snapshot = args.out_dir / f"{name}.png" if args.snapshots else None
        jobs.append(ScanJob(str(scan), single))
    return jobs


def done(job: ScanJob) -> bool:
    """Whether the scan's mesh and JSON are both there (a run writes them together)."""
    return job.args.out.exists() and sidecar(job.args.out).exists()


def reconstruct_scan(job: ScanJob) -> dict:
    """Run one scan as its single ``sc-reconstruct`` would; its failure is returned, not raised."""
    from complete.cli.reconstruct import run

    t = time.perf_counter()
    record = {"status": "done", "scan": job.scan, "mesh": str(job.args.out), "reason": ""}
    try:
        run(job.args)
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


def run_batch(args) -> int:
    """``--rgbd-list``: every scan of the list, then the summary; exit 2 when a scan's input was
    bad, 1 when one failed otherwise."""
    from tqdm import tqdm

    from reconstruct.runtime.engine import engine_config, run_tasks

    for attr, option in SINGLE_OUTPUTS:
        if getattr(args, attr) is not None:
            raise InputError(f"{option} names one scan's output; with --rgbd-list each scan's outputs are named after it "
                             f"in --out-dir (--snapshots adds NAME.png)")
    if args.out is not None:
        raise InputError("--rgbd-list writes into --out-dir DIR (one NAME.ply per scan), not --out")
    out_dir = args.out_dir
    check_outputs([out_dir / SUMMARY], force=True)
    if not out_dir.is_dir():
        raise InputError(f"{out_dir}: --out-dir must be an existing folder")
    engine = engine_config(args)
    jobs = batch_jobs(args, read_list(args.rgbd_list))
    rows = {}
    todo = []
    for job in jobs:
        if done(job) and not args.force:
            rows[job.scan] = {"status": "skipped", "scan": job.scan, "mesh": str(job.args.out), "seconds": 0.0,
                              "reason": "its mesh and JSON are there already"}
        else:
            check_outputs([job.args.out, sidecar(job.args.out)] + ([job.args.snapshot] if job.args.snapshot else []),
                          force=args.force)
            todo.append(job)
    summary = out_dir / SUMMARY

    def ordered():
        return [rows[j.scan] for j in jobs if j.scan in rows]

    write_summary(summary, ordered())
    bar = tqdm(total=len(jobs), initial=len(jobs) - len(todo), desc="sc-reconstruct scans", unit="scan",
               file=sys.stderr, disable=not sys.stderr.isatty())
    with bar:
        threads = partial(torch_threads, engine.task_threads) if engine.task_threads else None
        for _, record in run_tasks(reconstruct_scan, todo, engine, threads, name="scan"):
            rows[record["scan"]] = record
            write_summary(summary, ordered())
            bar.update()
            if record["status"] == "failed":
                log.warning("%s: failed: %s", record["scan"], record["reason"])
    counts = {s: sum(r["status"] == s for r in rows.values()) for s in ("done", "skipped", "failed")}
    print(f"sc-reconstruct: {len(jobs)} scans: {counts['done']} done, {counts['skipped']} skipped, "
          f"{counts['failed']} failed on {engine.describe()} -> {out_dir} ({SUMMARY})", file=sys.stderr)
    failed = [r for r in rows.values() if r["status"] == "failed"]
    if not failed:
        return 0
    message = f"{len(failed)} of {len(jobs)} scans failed (why: {summary}); the first: {failed[0]['scan']}: " \
              f"{failed[0]['reason']}"
    if all(r.get("input_error") for r in failed):
        raise InputError(message)
    raise ScanCompleteError(message)
