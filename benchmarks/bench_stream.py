"""Streaming throughput and memory on a month of 10 Hz history.

    python benchmarks/bench_stream.py --log /tmp/month/month.parquet   # an existing record
    python benchmarks/bench_stream.py --days 30                        # generate it first
    python benchmarks/bench_stream.py --log /tmp/month/month.parquet --repeat 5   # median of 5

The record (``benchmarks/make_month.py``: three injected episodes, one
repaired, one incipient, one still active) is diagnosed by ``rcatool diagnose
--stream`` in a child process, whose wall time, CPU time (user + sys) and peak
RSS are measured from the outside (``--repeat``: several runs, the median one
reported; on a shared machine compare CPU times as well as wall times); the
same record is also read whole by pyarrow and by pandas, for the ratio
"diagnosis time / time to read the file". The episodes found are
matched against the truth file (valve, cause, onset, end, size; ``_match``). Prints one
table; ``--format json`` for a machine-readable record.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _read_times(path: Path) -> dict:
    import pandas as pd
    import pyarrow.parquet as pq
    t = time.perf_counter()
    n = pq.read_table(path).num_rows
    arrow_s = time.perf_counter() - t
    t = time.perf_counter()
    pd.read_parquet(path)
    pandas_s = time.perf_counter() - t
    return {"rows": n, "pyarrow_read_s": arrow_s, "pandas_read_s": pandas_s}


def _diagnose(path: Path, out: Path, chunk_rows: int | None, plant: Path | None = None) -> dict:
    """Run the CLI in a child; its wall time, CPU time (user + sys) and peak RSS [MiB].

    The CPU time is the child's own (``wait4``): on a shared machine it varies far
    less than the wall time, so variants are compared on both.
    """
    cmd = [sys.executable, "-m", "rcatool", "diagnose", str(path), "--stream", "-q", "--json"]
    if plant is not None:
        cmd += ["--plant", str(plant)]
    if chunk_rows:
        cmd += ["--chunk-rows", str(chunk_rows)]
    t = time.perf_counter()
    with open(out, "w") as f, tempfile.TemporaryFile("w+") as err:
        proc = subprocess.Popen(cmd, stdout=f, stderr=err, text=True)
        _, status, ru = os.wait4(proc.pid, 0)       # reaps the child: its own rusage
        wall = time.perf_counter() - t
        rc = proc.returncode = os.waitstatus_to_exitcode(status)    # (Popen must not wait)
        err.seek(0)
        stderr = err.read()
    if rc not in (0, 1):
        raise SystemExit(f"diagnose failed ({rc}): {stderr}")
    return {"wall_s": wall, "cpu_s": ru.ru_utime + ru.ru_stime,
            "peak_rss_mib": ru.ru_maxrss / 1024.0, "report": json.loads(out.read_text())}


def _true_size_at(t: dict, time_s: float) -> float:
    """The injected change at ``time_s`` [its unit]: an incipient fault's ramp grows
    linearly from its onset for ``ramp_s`` (model.md sec. 5), an abrupt one is whole."""
    if t["ramp_s"] <= 0.0:
        return t["change"]
    return t["change"] * min(1.0, max(0.0, (time_s - t["onset_s"]) / t["ramp_s"]))


SIZE_TOLERANCE = 0.05   # [-] a size within 5 % of the truth is right whatever its stated 1-sigma


def _match(found: list[dict], truth: list[dict]) -> list[dict]:
    """Each true episode against the found one of its valve and cause nearest in onset.

    The size is judged at the episode's last estimate, against the truth at that time
    (a ramp's size grows), and is right within SIZE_TOLERANCE or within twice its own
    stated 1-sigma (an estimate whose uncertainty exceeds the tolerance is judged by
    its uncertainty, as the scorecard's "size within 2 sd").
    """
    rows = []
    for t in truth:
        hit = [e for e in found if e["valve"] == t["valve"] and e["cause"] == t["cause"]]
        e = min(hit, key=lambda e: abs(e["onset_s"] - t["onset_s"])) if hit else None
        last = e and next((p for p in reversed(e["trend"]) if p["estimated_change"] != 0.0),
                          None)
        true_then = _true_size_at(t, last["time_s"]) if last else t["change"]
        err = e and abs(e["estimated_change"] - true_then)
        rows.append({
            "valve": t["valve"], "cause": t["cause"], "kind": t["kind"],
            "true_onset_s": t["onset_s"], "onset_s": e and e["onset_s"],
            "true_end_s": t["end_s"], "end_s": e and e["end_s"],
            "true_change": t["change"], "change": e and e["estimated_change"],
            "true_change_then": true_then, "change_std": e and e["change_std"],
            "size_error_pct": e and 100.0 * err / abs(true_then),
            "trend_points": e and len(e["trend"]),
            "ok": bool(e) and ((e["end_s"] is None) == (t["end_s"] is None))
            and err <= max(SIZE_TOLERANCE * abs(true_then), 2.0 * e["change_std"])})
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--log", type=Path, help="an existing record from make_month.py")
    ap.add_argument("--days", type=float, default=30.0, help="generate a record this long")
    ap.add_argument("--workdir", type=Path, default=Path(tempfile.gettempdir()) / "rcatool-bench")
    ap.add_argument("--chunk-rows", type=int, default=None)
    ap.add_argument("--plant", type=Path, default=None,
                    help="plant file the record was made with (make_month.py --plant)")
    ap.add_argument("--repeat", type=int, default=1,
                    help="diagnose the record this many times; report the median run")
    ap.add_argument("--format", choices=["table", "json"], default="table")
    args = ap.parse_args(argv)
    args.workdir.mkdir(parents=True, exist_ok=True)
    log = args.log
    if log is None:
        log = args.workdir / f"month_{args.days:g}d.parquet"
        if not log.exists():
            subprocess.run([sys.executable, str(Path(__file__).with_name("make_month.py")),
                            "--days", str(args.days), "-o", str(log)]
                           + (["--plant", str(args.plant)] if args.plant else []), check=True)
    truth = json.loads(log.with_name(log.name.replace(".parquet", ".truth.json")).read_text())
    # the child first: a child's peak RSS counts the parent's memory at the fork
    runs = []
    for k in range(max(1, args.repeat)):
        runs.append(_diagnose(log, args.workdir / "bench_stream_report.json", args.chunk_rows,
                              args.plant))
        if args.repeat > 1 and args.format == "table":
            print(f"run {k + 1}: {runs[-1]['wall_s']:.2f} s wall, {runs[-1]['cpu_s']:.2f} s CPU, "
                  f"peak RSS {runs[-1]['peak_rss_mib']:.0f} MiB", flush=True)
    run = sorted(runs, key=lambda r: r["wall_s"])[len(runs) // 2]      # the median run
    reads = _read_times(log)
    rep = run.pop("report")
    rows = reads["rows"]
    result = {
        "log": str(log), "rows": rows, "days": rows / truth["rate_hz"] / 86400.0,
        "wall_s": run["wall_s"], "rows_per_s": rows / run["wall_s"], "cpu_s": run["cpu_s"],
        "peak_rss_mib": run["peak_rss_mib"], **reads,
        "runs": [{k: r[k] for k in ("wall_s", "cpu_s", "peak_rss_mib")} for r in runs],
        "ratio_to_pyarrow_read": run["wall_s"] / reads["pyarrow_read_s"],
        "ratio_to_pandas_read": run["wall_s"] / reads["pandas_read_s"],
        "engine_elapsed_s": rep["settings"].get("elapsed_s"),
        "cpu_count": os.cpu_count(), "load_avg_1min": os.getloadavg()[0],
        "episodes": _match(rep["episodes"], truth["episodes"]),
        "extra_episodes": len(rep["episodes"]) - len(truth["episodes"]),
    }
    if args.format == "json":
        print(json.dumps(result, indent=1))
        return 0
    print(f"record: {log} ({rows:,} rows, {result['days']:.2f} d at {truth['rate_hz']:g} Hz)")
    print(f"diagnose --stream{' (median run)' if len(runs) > 1 else ''}: {run['wall_s']:.1f} s "
          f"wall = {result['rows_per_s'] / 1e6:.2f} M rows/s, {run['cpu_s']:.1f} s CPU, peak RSS "
          f"{run['peak_rss_mib']:.0f} MiB (engine {result['engine_elapsed_s']} s)")
    print(f"read only: pyarrow {reads['pyarrow_read_s']:.2f} s, pandas {reads['pandas_read_s']:.2f} s "
          f"-> diagnosis = {result['ratio_to_pyarrow_read']:.0f}x pyarrow, "
          f"{result['ratio_to_pandas_read']:.0f}x pandas")
    print(f"machine: {os.cpu_count()} cores, load {result['load_avg_1min']:.2f}")
    print("episode                          onset (true)          end (true)            "
          "size ± 1 sd (true then)            error  trend  ok")
    for e in result["episodes"]:
        def f(x):
            return "-" if x is None else f"{x:.1f}"
        print(f"{e['valve']:8s} {e['cause']:17s} {e['kind']:9s} {f(e['onset_s']):>10s} "
              f"({e['true_onset_s']:.0f})  {f(e['end_s']):>10s} ({f(e['true_end_s'])})  "
              f"{f(e['change']):>11s} ± {f(e['change_std'])} ({e['true_change_then']:.1f})  "
              f"{f(e['size_error_pct'])} %  {e['trend_points'] or 0:5d}  "
              f"{'yes' if e['ok'] else 'NO'}")
    print(f"episodes not in the truth: {result['extra_episodes']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
