"""Batch throughput: logs/s of ``rcatool batch`` with -j 1, -j 2 and a Dask LocalCluster.

    python benchmarks/bench_batch.py --n 500            # the full benchmark (long on 2 cores)
    python benchmarks/bench_batch.py --n 12 --format json

Simulates N one-hour logs at 10 Hz (a third with a fault; cached in --workdir
and reused by later runs), then runs the whole batch once per configuration
into a fresh output directory and prints wall time, logs/s and the mean
per-log worker time (``elapsed_s`` of the summary), from which a larger N can
be extrapolated: wall(N) ~ startup + N * per_log / workers.

The first unit of each new worker process pays numba's JIT load (compiled
kernels are cached on disk with ``cache=True``; the very first run on a
machine compiles them). Local workers are forked from a warmed fork server, so
they start warm; Dask workers load the kernels on their first unit.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from pathlib import Path


def make_logs(root: Path, n: int, duration: float) -> list[Path]:
    from rcatool.model.simulate import FaultSpec, Scenario, simulate, write_simulation
    causes = [("process", "pressure_drop", 40e3), ("utility", "pneumatic_leak", 3e4),
              ("process", "spring_stiffness", 1500.0)]
    root.mkdir(parents=True, exist_ok=True)
    paths = []
    t = time.perf_counter()
    for i in range(n):
        p = root / f"log{i:04d}.parquet"
        paths.append(p)
        if p.exists():
            continue
        faults = ()
        if i % 3 == 1:
            valve, cause, change = causes[(i // 3) % len(causes)]
            faults = (FaultSpec(valve, cause, duration * (0.3 + 0.4 * ((i * 7) % 10) / 10), change),)
        scen = Scenario(duration=duration, noise=0.02, excitation="steps", seed=i, faults=faults)
        write_simulation(simulate(scen), p)
    print(f"logs ready: {n} x {duration:g} s in {root} ({time.perf_counter() - t:.0f} s)",
          file=sys.stderr)
    return paths


def run(label: str, logs: Path, out: Path, n: int, formats, **kw) -> dict:
    import pandas as pd

    from rcatool.engine.batch import run_batch
    shutil.rmtree(out, ignore_errors=True)
    t = time.perf_counter()
    res = run_batch([str(logs)], out, formats=formats, quiet=True, **kw)
    wall = time.perf_counter() - t
    df = pd.read_parquet(out / "summary.parquet").drop_duplicates("unit")
    row = {"config": label, "logs": n, "wall_s": round(wall, 1), "logs_per_s": round(n / wall, 3),
           "per_log_worker_s": round(float(df.elapsed_s.mean()), 2),
           "faulty": res.counts["faulty"], "errors": res.counts["error"]}
    print(json.dumps(row), flush=True)
    return row


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=500, help="number of logs (default 500)")
    ap.add_argument("--duration", type=float, default=3600.0, help="log length [s] (default 1 h)")
    ap.add_argument("--jobs", default="1,2", help="comma list of -j values (default 1,2)")
    ap.add_argument("--no-dask", action="store_true", help="skip the Dask LocalCluster run")
    ap.add_argument("--dask-workers", type=int, default=2)
    ap.add_argument("--format", default="json",
                    help="report formats (default json; 'json,md,html' adds the figures)")
    ap.add_argument("--workdir", default="/tmp/rcatool-bench-batch")
    args = ap.parse_args(argv)
    work = Path(args.workdir)
    logs = work / f"logs-{int(args.duration)}s"
    make_logs(logs, args.n, args.duration)
    # only the first N logs take part
    sel = work / f"sel-{args.n}"
    if sel.exists():
        shutil.rmtree(sel)
    sel.mkdir(parents=True)
    for i in range(args.n):
        os.symlink(logs / f"log{i:04d}.parquet", sel / f"log{i:04d}.parquet")
    formats = args.format.split(",")
    rows = []
    for j in [int(x) for x in args.jobs.split(",") if x]:
        rows.append(run(f"local -j {j}", sel, work / f"out-j{j}", args.n, formats, jobs=j))
    if not args.no_dask:
        from distributed import LocalCluster
        with LocalCluster(n_workers=args.dask_workers, threads_per_worker=1, processes=True,
                          dashboard_address=None) as cluster:
            rows.append(run(f"dask LocalCluster {args.dask_workers}x1", sel, work / "out-dask",
                            args.n, formats, executor="dask",
                            scheduler=cluster.scheduler_address))
    print("\nconfig                     logs   wall[s]  logs/s  per-log worker[s]")
    for r in rows:
        print(f"{r['config']:<26} {r['logs']:>4} {r['wall_s']:>9} {r['logs_per_s']:>7} "
              f"{r['per_log_worker_s']:>10}")


if __name__ == "__main__":
    main()
