"""Diagnosis cost of a faulty short log, and of a day of history against reading it.

    python benchmarks/bench_diagnose.py faulty [--seeds 3]     # CPU per faulty 5-min log
    python benchmarks/bench_diagnose.py day [--repeat 3]       # 24-h log vs pandas read

``faulty``: the scorecard's ``moving`` stratum (each cause on each valve, 5-min
10 Hz logs, +-10 % steps or PRBS, 0.02-0.05 degC noise; ``--seeds`` of them),
each diagnosed in this process by :func:`rcatool.diagnose` after a warm-up run
(compiled kernels loaded). Reports the CPU time of the library call
(``time.process_time``: both threads of the engine count) per log: p50, p95, max.

``day``: a healthy 24-hour record at 10 Hz (864 001 rows, steps, 0.03 degC,
written once to ``--dir``) diagnosed by ``rcatool diagnose --json`` in a child
process, against ``pandas.read_parquet`` of the same file in a child process
(both including interpreter start-up, as a user sees them); wall and CPU times
and their ratio, median over ``--repeat`` runs. Both children run with Python's
bytecode cache on (``PYTHONDONTWRITEBYTECODE`` removed from their environment): an
installed package has its compiled modules, and with the variable set, as some
sandboxes and containers do, every start-up recompiles rcatool's sources (pandas'
were compiled by pip), which would time the compiler, not the diagnosis.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def faulty(seeds: int) -> None:
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import scorecard
    from rcatool.engine.api import diagnose
    from rcatool.model.simulate import simulate
    items = list(scorecard.cases("moving", seeds, False))
    logs = [(it[1], simulate(it[2]).log) for it in items]
    diagnose(logs[0][1])                                   # warm-up: kernels, imports
    cpu, wall = [], []
    for label, log in logs:
        c0, w0 = time.process_time(), time.perf_counter()
        diagnose(log)
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
    cpu, wall = np.array(cpu), np.array(wall)
    print(f"faulty 5-min logs (moving stratum, {len(logs)} logs, seeds={seeds})")
    print(f"  CPU per log [s]:  p50 {np.median(cpu):.2f}  p95 {np.percentile(cpu, 95):.2f}  "
          f"max {cpu.max():.2f}")
    print(f"  wall per log [s]: p50 {np.median(wall):.2f}  p95 {np.percentile(wall, 95):.2f}")
    worst = sorted(zip(cpu, (lbl for lbl, _ in logs)), reverse=True)[:3]
    print("  slowest:", ", ".join(f"{lbl} {c:.2f} s" for c, lbl in worst))


def _child(cmd: list[str]) -> tuple[float, float]:
    """Wall and CPU (user + sys) time of a child process [s], run with the bytecode
    cache on (module doc)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    t = time.perf_counter()
    with tempfile.TemporaryFile("w+") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.DEVNULL, env=env)
        _, status, ru = os.wait4(proc.pid, 0)
        proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode not in (0, 1):
        raise SystemExit(f"{cmd} failed ({proc.returncode})")
    return time.perf_counter() - t, ru.ru_utime + ru.ru_stime


def day(directory: Path, repeat: int) -> None:
    import pandas as pd
    from rcatool.model.simulate import Scenario, simulate_chunks
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / "day.parquet"
    if not path.exists():
        scen = Scenario(name="day", duration=86400.0, noise=0.03, excitation="steps", seed=7)
        parts = [log for log, _ in simulate_chunks(scen, chunk_rows=200_000)]
        pd.concat(parts, ignore_index=True).to_parquet(path, index=False)
    diag = [sys.executable, "-m", "rcatool", "diagnose", str(path), "--json", "-q"]
    read = [sys.executable, "-c", f"import pandas; pandas.read_parquet({str(path)!r})"]
    _child(diag)                      # warm the kernel and bytecode caches
    _child(read)
    d = [_child(diag) for _ in range(repeat)]
    r = [_child(read) for _ in range(repeat)]
    dw, dc = np.median([x[0] for x in d]), np.median([x[1] for x in d])
    rw, rc = np.median([x[0] for x in r]), np.median([x[1] for x in r])
    print(f"24-h healthy log at 10 Hz ({path}, median of {repeat} runs)")
    print(f"  rcatool diagnose --json: {dw:.2f} s wall, {dc:.2f} s CPU")
    print(f"  pandas.read_parquet (python -c): {rw:.2f} s wall, {rc:.2f} s CPU")
    print(f"  ratio: {dw / rw:.2f}x wall, {dc / rc:.2f}x CPU")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("what", choices=("faulty", "day"))
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--dir", type=Path, default=Path(tempfile.gettempdir()) / "rcatool-bench")
    args = ap.parse_args(argv)
    if args.what == "faulty":
        faulty(args.seeds)
    else:
        day(args.dir, args.repeat)
    return 0


if __name__ == "__main__":
    sys.exit(main())
