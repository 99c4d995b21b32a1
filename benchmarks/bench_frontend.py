"""Benchmark of the signal front end: read -> derivative -> reconstruction on 24 h at 10 Hz.

Run:  python benchmarks/bench_frontend.py [--hours 24] [--slice 20000] [--keep DIR]

1. Simulates 24 h of the nominal plant at 10 Hz (864,000 rows; step
   excitation every 10 min, white noise 0.05 degC) with :mod:`rcatool.model.simulate`
   and writes it to a temporary directory as Parquet and as CSV (ISO
   timestamps with a zone, as a historian would).
2. For each file, in a *fresh child process* (so that the process high-water
   mark ``ru_maxrss`` belongs to this run only), times the stages the
   diagnosis runs (:func:`rcatool.engine.pipeline.diagnose`'s front end):

   * ``read``: :func:`rcatool.io.reader.read_log` (the plant's command limits);
   * ``derivative``: :func:`rcatool.signal.derivative.estimate` of Tp and Tu (noise
     variance, q search by likelihood for cv and ca, model choice, RTS
     smoothing) with the pipeline's estimator settings, plus the causal
     forward filter the detection uses (:func:`kalman_filter`);
   * ``reconstruction``: :func:`rcatool.model.process.reconstruct_flows` on the
     smoothed and on the causal estimates.

   Each stage is timed twice without tracing (best of two is printed), then
   re-run under :mod:`tracemalloc` for its peak of traced allocations (numpy
   and Python; pyarrow's own pool is reported separately: it is not traced).
   ``ru_maxrss`` is read after each stage of the first pass (high-water mark
   of the child so far: imports + warm-up + the stages up to this one). The
   log is generated in a child of its own too, since ``ru_maxrss`` survives
   ``exec``.
3. The reference: filterpy's ``KalmanFilter`` predict/update loop +
   ``rts_smoother`` on a slice, same model, q, r, x0, P0, against
   :func:`rcatool.signal.derivative.kalman_smooth` on the same slice; prints both
   rows/s, the ratio, the peak memory of each and the largest difference.

All figures depend on the machine and its load; the script prints the
command line, the CPU count and the load average with them.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def _rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _traced(f):
    """(result, tracemalloc peak [bytes]) of f()."""
    tracemalloc.start()
    try:
        out = f()
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return out, peak


# --------------------------------------------------------------------------- data

def make_files(folder: Path, hours: float) -> tuple[Path, Path, int]:
    from rcatool.model.simulate import Scenario, simulate
    rate = 10.0
    n = int(round(hours * 3600 * rate))
    scen = Scenario(duration=(n - 1) / rate, rate=rate, noise=0.05, excitation="steps",
                    excitation_period=600.0, seed=0)
    t0 = time.perf_counter()
    sim = simulate(scen)
    t_sim = time.perf_counter() - t0
    log = sim.log
    assert len(log) == n, (len(log), n)
    import pandas as pd
    stamps = pd.Timestamp("2026-03-01T00:00:00+01:00") + pd.to_timedelta(
        np.round(log["time"].to_numpy() * 1e3).astype(np.int64), unit="ms")
    t0 = time.perf_counter()
    pq_path = folder / "day.parquet"
    log.to_parquet(pq_path, index=False)
    csv_path = folder / "day.csv"
    out = log.assign(time=stamps.strftime("%Y-%m-%dT%H:%M:%S.%f").str[:-3] + "+01:00")
    out.to_csv(csv_path, index=False, float_format="%.7f")
    t_write = time.perf_counter() - t0
    print(f"simulated {n:,} rows ({hours:g} h at {rate:g} Hz) in {t_sim:.1f} s; wrote "
          f"{pq_path.name} ({pq_path.stat().st_size / 2**20:.1f} MiB) and {csv_path.name} "
          f"({csv_path.stat().st_size / 2**20:.1f} MiB) in {t_write:.1f} s")
    return pq_path, csv_path, n


# --------------------------------------------------------------------------- child: stages

def run_stages(path: str) -> dict:
    import pyarrow as pa

    from rcatool.signal import derivative
    from rcatool.io.reader import read_log
    from rcatool.diagnosis.settings import DiagnoseSettings
    from rcatool.model.plant import default_plant
    from rcatool.model.process import reconstruct_flows

    plant = default_plant()
    s = DiagnoseSettings()
    kw = dict(model=s.estimator_model, q=s.estimator_q, r=s.estimator_r)
    if hasattr(s, "estimator_min_bandwidth"):
        kw["min_bandwidth"] = s.estimator_min_bandwidth
    limits = {v.command_column: (v.pc_min, v.pc_max) for v in plant.valves}
    fmax = tuple(20.0 * v.flow_nominal for v in plant.valves)

    # warm-up: numba compile / cache load, imports
    y0 = np.sin(np.arange(3000) * 0.01) + 0.01 * np.random.default_rng(0).standard_normal(3000)
    derivative.kalman_filter(y0, 0.1, "cv", 1.0, 1e-4)
    derivative.estimate(y0, 0.1, **kw)
    rss_start = _rss_mib()

    def read():
        return read_log(path, pc_limits=limits)

    def deriv(log):
        out = {}
        for name in ("Tp", "Tu"):
            est = derivative.estimate(log.signals[name], log.dt, **kw)
            xf = derivative.kalman_filter(log.signals[name], log.dt, est.model, est.q,
                                          est.r).x_filt
            out[name] = (est, xf)
        return out

    def recon(ests):
        (ep, fp), (eu, fu) = ests["Tp"], ests["Tu"]
        a = reconstruct_flows(ep.value, eu.value, ep.rate, eu.rate, plant.process,
                              min_drive=s.min_drive_K, max_flow=fmax)
        b = reconstruct_flows(fp[:, 0], fu[:, 0], fp[:, 1], fu[:, 1], plant.process,
                              min_drive=s.min_drive_K, max_flow=fmax)
        return a, b

    def timed(f):
        t0 = time.perf_counter()
        out = f()
        return out, time.perf_counter() - t0

    res = {"path": path, "rss_start_mib": rss_start, "stages": {}}
    pool = pa.default_memory_pool()
    log, t_read = timed(read)
    res["stages"]["read"] = {"s": t_read, "rss_mib": _rss_mib(),
                             "arrow_pool_peak_mib": pool.max_memory() / 2**20}
    ests, t_der = timed(lambda: deriv(log))
    res["stages"]["derivative"] = {"s": t_der, "rss_mib": _rss_mib()}
    rec, t_rec = timed(lambda: recon(ests))
    res["stages"]["reconstruction"] = {"s": t_rec, "rss_mib": _rss_mib()}
    res["rss_first_pass_mib"] = _rss_mib()
    # second timed pass (best of two: the machine may be shared)
    for name, f in (("read", read), ("derivative", lambda: deriv(log)),
                    ("reconstruction", lambda: recon(ests))):
        _, t = timed(f)
        res["stages"][name]["s"] = min(res["stages"][name]["s"], t)
    res["rows"] = len(log)
    res["rss_end_mib"] = _rss_mib()
    res["estimator"] = {k: {"model": e.model, "q": e.q, "r": e.r}
                        for k, (e, _) in ests.items()}
    res["ok_fraction"] = [float(rec[0].ok_p.mean()), float(rec[0].ok_u.mean())]
    res["warnings"] = list(log.warnings)
    # traced peaks (second run of each stage)
    _, res["stages"]["read"]["traced_peak_mib"] = _traced(read)
    _, res["stages"]["derivative"]["traced_peak_mib"] = _traced(lambda: deriv(log))
    _, res["stages"]["reconstruction"]["traced_peak_mib"] = _traced(lambda: recon(ests))
    for st in res["stages"].values():
        st["traced_peak_mib"] /= 2**20
    # keep the signal of the slice comparison for the parent
    return res


# --------------------------------------------------------------------------- reference

def filterpy_smooth(y, dt, model, q, r, x0, P0):
    """filterpy reference, shared with bench_derivative.py."""
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from bench_derivative import filterpy_smooth as reference_smooth
    return reference_smooth(y, model, q, r, x0, P0, dt=dt)


def reference(pq_path: Path, n_slice: int, est: dict) -> dict:
    import warnings

    from rcatool.signal.derivative import default_initial_state, kalman_smooth
    from rcatool.io.reader import read_log
    log = read_log(pq_path)
    y = log.signals["Tp"][:n_slice]
    model, q, r = est["Tp"]["model"], est["Tp"]["q"], est["Tp"]["r"]
    x0, P0 = default_initial_state(y, log.dt, model, r)
    kalman_smooth(y[:2000], log.dt, model, q, r)          # warm-up
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        filterpy_smooth(y[:200], log.dt, model, q, r, x0, P0)
        t0 = time.perf_counter()
        xr = filterpy_smooth(y, log.dt, model, q, r, x0, P0)
        t_fp = time.perf_counter() - t0
        _, peak_fp = _traced(lambda: filterpy_smooth(y, log.dt, model, q, r, x0, P0))
    best = np.inf
    for _ in range(5):
        t0 = time.perf_counter()
        xs, _ = kalman_smooth(y, log.dt, model, q, r, x0=x0, P0=P0)
        best = min(best, time.perf_counter() - t0)
    _, peak_ks = _traced(lambda: kalman_smooth(y, log.dt, model, q, r, x0=x0, P0=P0))
    return {"n": int(y.size), "model": model, "filterpy_s": t_fp, "ks_s": best,
            "filterpy_peak_mib": peak_fp / 2**20, "ks_peak_mib": peak_ks / 2**20,
            "max_diff_value": float(np.max(np.abs(xs[:, 0] - xr[:, 0]))),
            "max_diff_rate": float(np.max(np.abs(xs[:, 1] - xr[:, 1]))),
            "rate_scale": float(np.max(np.abs(xr[:, 1])))}


# --------------------------------------------------------------------------- report

def _print_run(kind: str, res: dict) -> float:
    n = res["rows"]
    total = sum(st["s"] for st in res["stages"].values())
    print(f"\n{kind}: {Path(res['path']).name}, {n:,} rows on the grid "
          f"(child RSS after imports/warm-up {res['rss_start_mib']:.0f} MiB)")
    print(f"  {'stage':<15}{'time s':>9}{'rows/s':>13}{'traced peak MiB':>17}"
          f"{'maxrss MiB':>12}")
    for name, st in res["stages"].items():
        extra = (f"  (+ arrow pool peak {st['arrow_pool_peak_mib']:.0f} MiB)"
                 if "arrow_pool_peak_mib" in st else "")
        print(f"  {name:<15}{st['s']:9.2f}{n / st['s']:13,.0f}{st['traced_peak_mib']:17.1f}"
              f"{st['rss_mib']:12.0f}{extra}")
    peak = max(st["traced_peak_mib"] for st in res["stages"].values())
    print(f"  {'total':<15}{total:9.2f}{n / total:13,.0f}{peak:17.1f}"
          f"{res['rss_first_pass_mib']:12.0f}   (traced: largest stage peak; maxrss: child's "
          "high-water mark after the first pass)")
    est = res["estimator"]
    print("  estimator: " + ", ".join(f"{k} {v['model']} q={v['q']:.3g} r={v['r']:.3g}"
                                      for k, v in est.items())
          + f"; well-conditioned fraction Fp {res['ok_fraction'][0]:.4f}, "
          f"Fu {res['ok_fraction'][1]:.4f}")
    if res["warnings"]:
        print("  reader warnings: " + " | ".join(res["warnings"]))
    return total


def _child(args: list[str], what: str):
    out = subprocess.run([sys.executable, __file__, *args], capture_output=True, text=True,
                         check=False)
    lines = out.stdout.strip().splitlines()
    for line in lines[:-1]:
        print(line)
    if out.returncode != 0:
        print(out.stderr, file=sys.stderr)
        raise SystemExit(f"{what} failed")
    return json.loads(lines[-1])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=24.0, help="log length [h] (default 24)")
    ap.add_argument("--slice", type=int, default=20_000,
                    help="samples of the filterpy comparison (default 20000)")
    ap.add_argument("--keep", metavar="DIR", default=None,
                    help="write the generated files here and keep them")
    ap.add_argument("--child", metavar="FILE", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--make", metavar="DIR", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(run_stages(args.child)))
        return
    if args.make:
        pq_path, csv_path, n = make_files(Path(args.make), args.hours)
        print(json.dumps([str(pq_path), str(csv_path), n]))
        return
    print(f"$ python {' '.join(sys.argv)}")
    print(f"machine: {os.cpu_count()} CPU(s), load average "
          f"{', '.join(f'{x:.2f}' for x in os.getloadavg())}; python {sys.version.split()[0]}")
    with tempfile.TemporaryDirectory(prefix="bench_frontend_") as tmp:
        folder = Path(args.keep) if args.keep else Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        # every heavy step runs in its own child: ru_maxrss survives exec(), so a
        # child forked from a big parent would start at the parent's high-water mark
        made = _child(["--make", str(folder), "--hours", str(args.hours)], "making the log")
        pq_path, csv_path, n = Path(made[0]), Path(made[1]), int(made[2])
        results = {}
        for kind, path in (("parquet", pq_path), ("csv", csv_path)):
            results[kind] = _child(["--child", str(path)], f"the run on {path}")
        totals = {k: _print_run(k, v) for k, v in results.items()}
        ref = reference(pq_path, args.slice, results["parquet"]["estimator"])
    fp_rows = ref["n"] / ref["filterpy_s"]
    ks_rows = ref["n"] / ref["ks_s"]
    full_rows = n / totals["parquet"]
    der_rows = n / results["parquet"]["stages"]["derivative"]["s"]
    print(f"\nreference on a {ref['n']:,}-sample slice of Tp ({ref['model']}, same q, r, x0, P0):")
    print(f"  filterpy KalmanFilter + rts_smoother : {ref['filterpy_s']:8.3f} s "
          f"{fp_rows:13,.0f} rows/s  traced peak {ref['filterpy_peak_mib']:.1f} MiB")
    print(f"  rcatool kalman_smooth                : {ref['ks_s']:8.4f} s "
          f"{ks_rows:13,.0f} rows/s  traced peak {ref['ks_peak_mib']:.1f} MiB")
    print(f"  ratio kalman_smooth / filterpy       : {ks_rows / fp_rows:,.0f}x rows/s, "
          f"{ref['filterpy_peak_mib'] / max(ref['ks_peak_mib'], 1e-9):.1f}x less memory")
    print(f"  ratio whole front end (parquet, read + tuned estimate of Tp and Tu + causal "
          f"filters + reconstruction) / filterpy smoothing one signal: "
          f"{full_rows / fp_rows:,.0f}x rows/s; derivative stage alone "
          f"{der_rows / fp_rows:,.0f}x")
    print(f"  max |diff|: value {ref['max_diff_value']:.2g} degC, rate "
          f"{ref['max_diff_rate']:.2g} K/s (rel {ref['max_diff_rate'] / ref['rate_scale']:.2g})")


if __name__ == "__main__":
    main()
