"""Benchmark of rcatool.signal.derivative against filterpy.

Run:  python benchmarks/bench_derivative.py [--n 864000] [--slice 20000]

Generates 24 h at 10 Hz of a temperature-like signal (slow daily drift, valve
step responses through a 120 s first-order lag, white + AR(2) noise, a few
missing samples), then times

* ``kalman_smooth`` (fixed q, r: forward filter + RTS smoother), best of 5,
* ``estimate`` (r estimate, q tuning by likelihood for cv and ca, model
  choice, final smoothing), best of 3,
* filterpy ``KalmanFilter`` update/predict loop + ``rts_smoother`` on a
  slice,

and prints ns/sample, rows/s, the speed-up, peak memory and the maximum
absolute difference from filterpy on the slice (same q, r, x0, P0).
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import time
import tracemalloc

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from rcatool.signal.derivative import (default_initial_state, estimate,  # noqa: E402
                                kalman_smooth, kinematic_model)

DT = 0.1


def make_signal(n: int, seed: int = 0) -> np.ndarray:
    """Temperature-like test signal [degC] sampled at 10 Hz."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * DT
    base = 60.0 + 5.0 * np.sin(2 * np.pi * t / 86400.0)
    # valve steps every ~10 min, filtered by a first-order lag (tau = 120 s)
    steps = np.zeros(n)
    idx = np.sort(rng.choice(n, size=max(1, n // 6000), replace=False))
    steps[idx] = rng.normal(0.0, 2.0, idx.size)
    u = np.cumsum(steps)
    a = np.exp(-DT / 120.0)
    lag = np.empty(n)
    acc = 0.0
    for k in range(n):            # simple loop, done once
        acc = a * acc + (1 - a) * u[k]
        lag[k] = acc
    # AR(2) coloured noise + white noise
    e = rng.standard_normal(n) * 0.02
    ar = np.empty(n)
    p1 = p2 = 0.0
    for k in range(n):
        v = 1.2 * p1 - 0.4 * p2 + e[k]
        ar[k] = v
        p2, p1 = p1, v
    y = base + lag + ar + 0.05 * rng.standard_normal(n)
    y[rng.choice(n, size=n // 5000, replace=False)] = np.nan
    return y


def filterpy_smooth(y, model, q, r, x0, P0, dt=DT):
    """filterpy's KalmanFilter + rts_smoother: the reference the fast path is checked against."""
    from filterpy.kalman import KalmanFilter, rts_smoother
    F, Q = kinematic_model(model, dt, q)
    n = F.shape[0]
    kf = KalmanFilter(dim_x=n, dim_z=1)
    kf.F, kf.Q, kf.H, kf.R = F, Q, np.eye(1, n), np.array([[r]])
    kf.x = x0.reshape(n, 1).copy()
    kf.P = P0.copy()
    N = y.size
    xs = np.empty((N, n))
    Ps = np.empty((N, n, n))
    for k in range(N):
        kf.update(None if np.isnan(y[k]) else np.array([[y[k]]]))
        xs[k] = kf.x[:, 0]
        Ps[k] = kf.P
        kf.predict()
    xsm, _, _, _ = rts_smoother(xs, Ps, [F] * N, [Q] * N)
    return xsm


def best_of(f, rep):
    best = np.inf
    out = None
    for _ in range(rep):
        t0 = time.perf_counter()
        out = f()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=864_000)
    ap.add_argument("--slice", type=int, default=20_000)
    args = ap.parse_args(argv)
    N = args.n
    y = make_signal(N)
    print(f"signal: {N} samples ({N * DT / 3600:.1f} h at {1 / DT:g} Hz), "
          f"{int(np.isnan(y).sum())} missing")

    # warm-up (numba compile / cache load)
    estimate(y[:2000], DT)

    t_est, est = best_of(lambda: estimate(y, DT), 3)
    model, q, r = est.model, est.q, est.r
    print(f"estimate(auto): model={model} q={q:.4g} r={r:.4g} "
          f"loglik={est.loglik:.6g}")

    kalman_smooth(y[:2000], DT, model, q, r)
    t_ks, _ = best_of(lambda: kalman_smooth(y, DT, model, q, r), 5)
    other = "ca" if model == "cv" else "cv"
    est_o = estimate(y, DT, model=other)
    kalman_smooth(y[:2000], DT, other, est_o.q, r)
    t_ko, _ = best_of(lambda: kalman_smooth(y, DT, other, est_o.q, r), 5)

    tracemalloc.start()
    kalman_smooth(y, DT, model, q, r)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()

    # filterpy reference on a slice
    ys = y[: args.slice]
    x0, P0 = default_initial_state(ys, DT, model, r)
    t0 = time.perf_counter()
    xr = filterpy_smooth(ys, model, q, r, x0, P0)
    t_fp = time.perf_counter() - t0
    xs, _ = kalman_smooth(ys, DT, model, q, r, x0=x0, P0=P0)
    dv = np.max(np.abs(xs[:, 0] - xr[:, 0]))
    dr = np.max(np.abs(xs[:, 1] - xr[:, 1]))

    ns_ks = t_ks / N * 1e9
    ns_est = t_est / N * 1e9
    ns_fp = t_fp / ys.size * 1e9
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"kalman_smooth {model} (fixed q, r) : {t_ks * 1e3:8.1f} ms  {ns_ks:8.1f} ns/sample  "
          f"{N / t_ks:12.3g} rows/s")
    print(f"kalman_smooth {other} (q={est_o.q:.3g}): {t_ko * 1e3:8.1f} ms  "
          f"{t_ko / N * 1e9:8.1f} ns/sample  {N / t_ko:12.3g} rows/s")
    print(f"estimate (auto tuning)     : {t_est * 1e3:8.1f} ms  {ns_est:8.1f} ns/sample  "
          f"{N / t_est:12.3g} rows/s")
    print(f"filterpy filter+smoother   : {t_fp * 1e3:8.1f} ms  {ns_fp:8.1f} ns/sample  "
          f"({ys.size} samples)")
    print(f"speed-up kalman_smooth vs filterpy: {ns_fp / ns_ks:,.0f}x")
    print(f"peak memory: tracemalloc (numpy) during kalman_smooth {peak / 2**20:.1f} MiB "
          f"(= {peak / N:.0f} B/sample); process max RSS {rss:.0f} MiB")
    print(f"max |diff| vs filterpy on slice: value {dv:.3g} degC "
          f"(rel {dv / np.nanmax(np.abs(ys)):.2g}), rate {dr:.3g} degC/s "
          f"(rel {dr / np.max(np.abs(xr[:, 1])):.2g})")


if __name__ == "__main__":
    main()
