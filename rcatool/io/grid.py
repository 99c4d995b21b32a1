"""The uniform grid: aligned samples onto ``k * dt``, with gaps and segments.

Regular samples (timestamp jitter up to :data:`JITTER_TOL` of dt) are
snapped onto the grid; irregular ones are resampled (linear interpolation
for temperatures, previous-value hold for commands). Intervals longer than
the gap limit are not interpolated: they split the record into segments.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from rcatool.io.context import ReadContext
from rcatool.io.logconfig import COMMANDS

__all__ = ["JITTER_TOL", "Aligned", "to_grid", "fit_grid", "round_dt",
           "gap_limit", "interp_linear", "hold_previous", "RESAMPLE_EPS"]

#: Tolerance [fraction of dt] of the grid range of a resampled segment.
RESAMPLE_EPS = 1e-6

#: Largest timestamp jitter [fraction of dt] still snapped onto the grid.
JITTER_TOL = 0.1
#: A grid longer than this many times the sample count means a bad timestamp.
_GRID_POINTS_MAX_FACTOR = 100


@dataclass
class Aligned:
    """The samples of every signal on one sorted, unique time axis."""

    t: np.ndarray                         # float64 [s], sorted, unique
    values: dict[str, np.ndarray]         # signal -> float64
    present: dict[str, np.ndarray] | None  # signal -> sampled here (long)
    origin: pd.Timestamp | None


def to_grid(ctx: ReadContext, al: Aligned) -> dict:
    """Aligned samples on a uniform grid: the grid fields of a LogData."""
    n = len(al.t)
    if n < ctx.cfg.min_rows:
        raise ctx.error(f"only {n} usable sample(s) after repairs; at least "
                        f"{ctx.cfg.min_rows} are needed (min_rows)")
    t = al.t - al.t[0]
    origin = None if al.origin is None else \
        al.origin + pd.Timedelta(int(round(al.t[0] * 1e9)), unit="ns")
    steps = np.diff(t)
    dt0 = ctx.cfg.dt_s or float(np.median(steps))
    max_gap = gap_limit(ctx, dt0)
    gap_at = np.flatnonzero(steps > max_gap)
    starts, ends = np.r_[0, gap_at + 1], np.r_[gap_at, n - 1]
    inside = np.ones(n - 1, bool)
    inside[gap_at] = False
    _check_span(ctx, t, dt0, n)
    dt, k, jitter = fit_grid(t, steps, dt0, inside, ctx.cfg.dt_s is not None)
    if k is not None:
        signals, segments, size = _place(al, k, starts, ends)
        _warn_jitter(ctx, jitter, dt)
    else:
        dt = round_dt(dt0)
        signals, segments, size = _resample(al, t, dt, starts, ends)
        _warn_resampled(ctx, steps[inside], dt)
    time_s = np.arange(size, dtype=np.float64) * dt
    gaps = [(float(time_s[a[1] - 1]), float(time_s[b[0]]))
            for a, b in zip(segments[:-1], segments[1:])]
    _warn_gaps(ctx, gaps, max_gap)
    return dict(time_s=time_s, signals=signals, gaps=gaps, segments=segments,
                t0=origin, dt=dt, resampled=k is None)


def fit_grid(t, steps, dt0, inside, forced: bool):
    """Fit a uniform grid to regular samples.

    Returns ``(dt, k, jitter)`` with grid index `k` of every sample and the
    worst jitter [fraction of dt], or ``(dt0, None, None)`` when the samples
    are irregular (holes or jitter > JITTER_TOL) and must be resampled.
    """
    periods = np.maximum(np.rint(steps / dt0), 1.0)
    if np.any(periods[inside] != 1) or \
            np.any(np.abs(steps - periods * dt0) > JITTER_TOL * dt0):
        return dt0, None, None
    k = np.r_[0.0, np.cumsum(periods)]
    candidates = [dt0] if forced else _nice_periods(t[-1] / k[-1])
    for dt in candidates:
        jitter = float(np.max(np.abs(t - k * dt))) / dt
        if jitter <= JITTER_TOL:
            return dt, k.astype(np.int64), jitter
    return dt0, None, None


def _nice_periods(dt: float) -> list[float]:
    """`dt` rounded to 1..9 significant digits (fewest first), then `dt`."""
    if not np.isfinite(dt) or dt <= 0:
        return [dt]
    out = []
    for digits in range(1, 10):
        value = float(f"{dt:.{digits}g}")
        if value > 0 and value not in out and abs(value - dt) <= 0.01 * dt:
            out.append(value)
    return out + [dt]


def round_dt(dt: float) -> float:
    rounded = round(dt, 6)
    return rounded if rounded > 0 and abs(rounded - dt) <= 1e-6 * dt + 1e-9 \
        else dt


def gap_limit(ctx: ReadContext, dt: float) -> float:
    max_gap = ctx.cfg.max_gap_s
    if max_gap is None:
        return max(5.0, 20.0 * dt)
    if max_gap <= dt:
        raise ctx.error(f"the sampling period {dt:g} s is not shorter than "
                        f"max_gap_s = {max_gap:g} s; raise max_gap_s")
    return max_gap


def _check_span(ctx: ReadContext, t, dt, n) -> None:
    points = t[-1] / dt
    if points <= max(_GRID_POINTS_MAX_FACTOR * n, 2_000_000):
        return
    steps = np.diff(t)
    i = int(np.argmax(steps))
    raise ctx.error(f"the log spans {t[-1]:.6g} s with only {n} samples "
                    f"(dt = {dt:g} s): the largest jump is {steps[i]:.6g} s, "
                    f"between sorted samples {i + 1} and {i + 2}; is a "
                    "timestamp wrong?", column="time")


def _place(al: Aligned, k: np.ndarray, starts, ends):
    """Put on-grid samples at their grid index `k`."""
    size = int(k[-1]) + 1
    signals = {}
    for name, v in al.values.items():
        out = np.full(size, np.nan)
        out[k] = v
        signals[name] = out
    segments = [(int(k[s]), int(k[e]) + 1) for s, e in zip(starts, ends)]
    return signals, segments, size


def _resample(al: Aligned, t, dt, starts, ends) -> dict:
    eps = RESAMPLE_EPS
    ranges = []
    for s, e in zip(starts, ends):
        lo = int(np.ceil(t[s] / dt - eps))
        hi = int(np.floor(t[e] / dt + eps)) + 1
        if hi > lo:
            ranges.append((s, e, lo, hi))
    size = ranges[-1][3] if ranges else 1
    signals = {name: np.full(size, np.nan) for name in al.values}
    for s, e, lo, hi in ranges:
        grid = np.arange(lo, hi) * dt
        for name, v in al.values.items():
            x, y = t[s:e + 1], v[s:e + 1]
            if al.present is not None:
                m = al.present[name][s:e + 1]
                x, y = x[m], y[m]
            fill = hold_previous if name in COMMANDS else interp_linear
            signals[name][lo:hi] = fill(x, y, grid)
    segments = [(lo, hi) for _, _, lo, hi in ranges]
    return signals, segments, size


def interp_linear(x: np.ndarray, y: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Linear interpolation; NaN outside [x0, xn] and next to NaN samples."""
    out = np.full(len(grid), np.nan)
    if len(x) == 0:
        return out
    j = np.searchsorted(x, grid, side="right") - 1
    exact = (j >= 0) & (x[np.clip(j, 0, None)] == grid)
    out[exact] = y[j[exact]]
    mid = (j >= 0) & (j < len(x) - 1) & ~exact
    jm = j[mid]
    w = (grid[mid] - x[jm]) / (x[jm + 1] - x[jm])
    out[mid] = y[jm] + w * (y[jm + 1] - y[jm])
    return out


def hold_previous(x: np.ndarray, y: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Previous-value hold; NaN before the first sample."""
    out = np.full(len(grid), np.nan)
    if len(x) == 0:
        return out
    j = np.searchsorted(x, grid, side="right") - 1
    ok = j >= 0
    out[ok] = y[j[ok]]
    return out


def _warn_jitter(ctx: ReadContext, worst: float, dt: float) -> None:
    if worst > 0.01:
        ctx.warn(f"timestamps deviate up to {100 * worst:.1f} % of dt = "
                 f"{dt:g} s from a uniform grid; snapped onto the grid")


def _warn_resampled(ctx: ReadContext, steps: np.ndarray, dt: float) -> None:
    off = int(np.count_nonzero(np.abs(steps - dt) > JITTER_TOL * dt))
    ctx.warn(f"irregular sampling ({off} of {len(steps)} intervals differ "
             f"from dt = {dt:g} s by more than {100 * JITTER_TOL:g} %): "
             f"resampled onto a uniform {dt:g} s grid (linear interpolation "
             "for temperatures, previous-value hold for commands)")


def _warn_gaps(ctx: ReadContext, gaps, max_gap: float) -> None:
    if not gaps:
        return
    longest = max(b - a for a, b in gaps)
    ctx.warn(f"{len(gaps)} gap(s) longer than {max_gap:g} s (longest "
             f"{longest:g} s, first from t = {gaps[0][0]:g} s): not "
             f"interpolated; the record has {len(gaps) + 1} segments")
