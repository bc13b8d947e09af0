"""Scale-out on this machine: sc-datagen scenes per minute and sc-reconstruct --rgbd-list scans per
minute, with 1 and 2 workers, without Dask (this process, or local processes) and on a local Dask
cluster; and the engine's own cost: a cluster's start and stop, and the round trip of a task that
does nothing.

    .venv/bin/python benchmarks/bench_cluster.py [--scenes 6] [--scans 4] [--rgbd DIR] [--stride 4]

The scans are the HoloLens room (``../shared/data/hololens2_000``, every ``--stride``-th frame),
listed ``--scans`` times under different names; each is completed with the shipped weights.
Writes benchmarks/results/cluster.json and prints a Markdown table.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
OUT = ROOT / "benchmarks" / "results" / "cluster.json"
DATA = ROOT.parent / "shared" / "data" / "hololens2_000"
ENGINES = (("here", None, 1), ("2 local processes", None, 2), ("Dask, 1 worker", "local", 1),
           ("Dask, 2 workers", "local", 2))


def nothing(x):
    return x


def overhead(workers: int, tasks: int) -> dict:
    """A local cluster's start and stop, and the seconds per task of ``tasks`` tasks that do nothing."""
    from reconstruct.runtime.engine import EngineConfig, connect, run_tasks

    engine = EngineConfig(address="local", workers=workers)
    t = time.perf_counter()
    client, cluster = connect(engine)
    started = time.perf_counter() - t
    client.close()
    cluster.close()
    t = time.perf_counter()
    assert len(list(run_tasks(nothing, range(tasks), engine))) == tasks
    whole = time.perf_counter() - t
    return {"workers": workers, "start_stop_s": round(started, 2), "tasks": tasks, "run_s": round(whole, 2),
            "ms_per_task": round(1000 * max(0.0, whole - started) / tasks, 2)}


def main(argv=None) -> int:
    from complete.cli.reconstruct import main as reconstruct
    from complete.network.numerics import cpu_description
    from complete.synth.datagen import generate
    from complete.synth.pairs import data_config
    from reconstruct.runtime.engine import EngineConfig

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenes", type=int, default=6)
    p.add_argument("--scans", type=int, default=4)
    p.add_argument("--rgbd", type=Path, default=DATA)
    p.add_argument("--stride", type=int, default=4)
    p.add_argument("--out", type=Path, default=OUT)
    args = p.parse_args(argv)
    doc = {"machine": cpu_description(), "scenes": args.scenes, "preset": "default", "datagen": {}, "batch": {},
           "overhead": [overhead(w, 200) for w in (1, 2)]}
    print(json.dumps(doc["overhead"]), file=sys.stderr)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for label, address, workers in ENGINES:
            out = tmp / f"data-{address}-{workers}"
            t = time.perf_counter()
            generate(out, args.scenes, base_seed=0, split="train", workers=workers, config=data_config("default"),
                     progress=False, engine=EngineConfig(address=address, workers=workers))
            seconds = time.perf_counter() - t
            doc["datagen"][label] = {"workers": workers, "dask": address is not None, "seconds": round(seconds, 1),
                                     "scenes_per_minute": round(60 * args.scenes / seconds, 2)}
            print(label, doc["datagen"][label], file=sys.stderr)
        shards = [sorted(p.read_bytes() for p in (tmp / f"data-{a}-{w}").glob("scene-*.npz")) for _, a, w in ENGINES]
        doc["datagen_identical"] = all(s == shards[0] for s in shards)
        if args.rgbd.is_dir():
            scans = tmp / "scans"
            scans.mkdir()
            for i in range(args.scans):
                (scans / f"room{i}").symlink_to(args.rgbd.resolve(), target_is_directory=True)
            (tmp / "list.txt").write_text("".join(f"{scans / f'room{i}'}\n" for i in range(args.scans)))
            doc.update(scans=args.scans, rgbd=str(args.rgbd), stride=args.stride)
            for label, address, workers in ENGINES:
                out = tmp / f"out-{address}-{workers}"
                out.mkdir()
                argv = ["--rgbd-list", str(tmp / "list.txt"), "--out-dir", str(out), "--stride", str(args.stride),
                        "--workers", str(workers)] + (["--engine", address] if address else [])
                t = time.perf_counter()
                assert reconstruct(argv) == 0
                seconds = time.perf_counter() - t
                doc["batch"][label] = {"workers": workers, "dask": address is not None, "seconds": round(seconds, 1),
                                       "scans_per_minute": round(60 * args.scans / seconds, 2)}
                print(label, doc["batch"][label], file=sys.stderr)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=2))
    print("| engine | scenes per minute | scans per minute |")
    print("|---|---|---|")
    for label, _, _ in ENGINES:
        scans = doc["batch"].get(label, {}).get("scans_per_minute", "-")
        print(f"| {label} | {doc['datagen'][label]['scenes_per_minute']} | {scans} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
