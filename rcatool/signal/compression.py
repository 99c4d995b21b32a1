"""Historian compression: swinging-door trending, interpolated exports, the deviation behind them.

Plant historians (OSIsoft PI and its peers) do not store every scan of a tag.
A value first passes an optional *exception* test, then the *compression*
test, the swinging door of Bristol (1990); only the points the door keeps
are archived. Exports are then either those archived points (irregular
times) or values interpolated back onto a regular grid. The error this adds
is bounded by the compression deviation, piecewise linear and strongly
correlated, not white noise (model notes sec. 7).

References: E. H. Bristol (1990), "Swinging door trending: adaptive trend
recording?", ISA National Conference Proceedings, pp. 749-754; OSIsoft,
"PI Server: exception and compression" (the PI Data Archive's
``ExcDev``/``CompDev`` tag attributes).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rcatool.jit import njit

__all__ = ["swinging_door", "exception_filter", "interpolated_export", "estimate_deviation",
           "DeviationEstimate", "KNOT_TOL", "MAX_KNOT_FRACTION"]

#: Relative size of a second difference still taken for zero (a sample on the line
#: through its neighbours) in an interpolated export: float64 rounding leaves ~1e-15 of
#: the value, a CSV written with 10 significant digits (rcatool simulate's) up to 2e-10;
#: 1e-8 of the value's scale is above both and far below any compression deviation.
KNOT_TOL = 1e-8
#: A regular grid shows the archive's straight segments only when at most this fraction
#: of its samples are knots: an export coarser than the archive (a 1-s or 5-s grid of a
#: 0.1-s scan) makes 98-100 % of its samples knots, and its "knots" are no archived
#: points, so the deviation is not identifiable; the scan grid of a tag archived often
#: (deviation ~ noise) has fewer (measured on the hist exports and tests/test_compression.py).
MAX_KNOT_FRACTION = 0.9


@njit(cache=True)
def _door(t, y, dev, strict, keep):
    """Mark in ``keep`` the points the swinging door archives (see :func:`swinging_door`)."""
    n = t.shape[0]
    keep[0] = True
    keep[n - 1] = True
    a = 0
    upper = np.inf
    lower = -np.inf
    for i in range(1, n):
        dt = t[i] - t[a]
        up = (y[i] + dev - y[a]) / dt
        lo = (y[i] - dev - y[a]) / dt
        if strict:
            s = (y[i] - y[a]) / dt
            closed = s > upper or s < lower
        else:
            closed = max(lower, lo) > min(upper, up)
        if closed:
            a = i - 1
            keep[a] = True
            dt = t[i] - t[a]
            up = (y[i] + dev - y[a]) / dt
            lo = (y[i] - dev - y[a]) / dt
            upper = np.inf
            lower = -np.inf
        upper = min(upper, up)
        lower = max(lower, lo)


@njit(cache=True)
def _exception(t, y, dev, max_s, keep):
    """Mark in ``keep`` the points the exception test passes (see :func:`exception_filter`)."""
    n = t.shape[0]
    keep[0] = True
    keep[n - 1] = True
    last = y[0]
    t_last = t[0]
    for i in range(1, n):
        if abs(y[i] - last) > dev or t[i] - t_last >= max_s:
            keep[i] = True
            keep[i - 1] = True
            last = y[i]
            t_last = t[i]


def _checked(t, y, deviation: float, what: str):
    t = np.ascontiguousarray(t, dtype=np.float64)
    y = np.ascontiguousarray(y, dtype=np.float64)
    if t.ndim != 1 or t.shape != y.shape:
        raise ValueError(f"t and y must be 1-D arrays of one length, got {t.shape} and {y.shape}")
    if not (np.isfinite(t).all() and np.isfinite(y).all()):
        raise ValueError("t and y must be finite (drop missing samples first)")
    if t.size > 1 and not np.all(np.diff(t) > 0):
        raise ValueError("t must be strictly increasing")
    if not (np.isfinite(deviation) and deviation >= 0):
        raise ValueError(f"{what} must be a finite number >= 0, got {deviation!r}")
    return t, y


def exception_filter(t, y, deviation: float, max_interval: float = np.inf) -> np.ndarray:
    """Indices of the samples a PI-style exception test passes on to compression.

    A sample passes when ``|y_i - y_e| > deviation`` (``y_e`` the last value that
    passed on its own) or when ``max_interval`` [s] has elapsed since then; the
    sample just before a passing one passes too (it ends the flat stretch), and
    the first and last samples always pass. Every dropped sample lies within
    ``deviation`` of the last passed value.

    Parameters
    ----------
    t : array [s], strictly increasing; y : array [unit of the tag]
    deviation : float [unit of y], >= 0 (PI ``ExcDev``)
    max_interval : float [s] (PI ``ExcMax``; default none)
    """
    t, y = _checked(t, y, deviation, "the exception deviation")
    if t.size == 0:
        return np.zeros(0, np.int64)
    keep = np.zeros(t.size, np.bool_)
    _exception(t, y, float(deviation), float(max_interval), keep)
    return np.flatnonzero(keep)


def swinging_door(t, y, deviation: float, *, exception: float = 0.0,
                  strict: bool = True) -> np.ndarray:
    """Indices of the points a swinging-door historian archives.

    From the last archived point ``(t_a, y_a)`` each later sample ``j`` bounds
    the slopes of a line that stays within ``deviation`` of it:

        L_j = (y_j - d - y_a) / (t_j - t_a)  <=  s  <=  U_j = (y_j + d - y_a) / (t_j - t_a)

    The door is the interval ``[L, U] = [max_j L_j, min_j U_j]`` over the samples
    since ``t_a`` (Bristol 1990: two doors hinged at ``y_a +- d`` that only
    close). When sample ``i`` arrives:

    * ``strict=True`` (default): if the slope of the line from the archived point
      to sample ``i`` itself, ``(y_i - y_a) / (t_i - t_a)``, lies outside the door
      of the samples before it, sample ``i - 1`` is archived and becomes the new
      hinge. Hence the guarantee: **linear interpolation between consecutive
      archived points reproduces every original sample within** ``deviation``
      (each one lies within ``d`` of every line whose slope is in its door);
    * ``strict=False``: the textbook test, archive ``i - 1`` when the door
      including sample ``i``'s own bounds closes (``L > U``). It keeps at most
      as many points (the door closing implies the slope test fails), but a
      kept point's line need not pass within ``d`` of the samples before it:
      the interpolation error can reach about ``2 d``.

    The first and last samples are always archived. ``exception > 0`` applies
    :func:`exception_filter` first (PI ``ExcDev``, in the unit of ``y``);
    interpolation then reproduces the samples within ``deviation + 2 exception``
    (a dropped sample lies within ``exception`` of the value that passed before
    it, and so does the next one to pass). PI's ``CompMax`` (archive at least
    every so often; 8 h by default) is not modelled.

    Parameters
    ----------
    t : array [s], strictly increasing
    y : array [unit of the tag], finite
    deviation : float [unit of y], >= 0 (PI ``CompDev``)

    Returns
    -------
    ndarray of int64: sorted indices into ``t`` of the archived points.
    """
    t, y = _checked(t, y, deviation, "the compression deviation")
    if t.size <= 2:
        return np.arange(t.size, dtype=np.int64)
    idx = np.arange(t.size) if exception <= 0 else exception_filter(t, y, exception)
    keep = np.zeros(idx.size, np.bool_)
    _door(t[idx], y[idx], float(deviation), bool(strict), keep)
    return idx[keep].astype(np.int64)


def interpolated_export(t_arch, y_arch, grid, hold: bool = False) -> np.ndarray:
    """Values of an archived tag on ``grid`` [s], as a historian's interpolated export.

    ``hold=False`` (temperatures and other analog tags): linear interpolation
    between the archived points, the trend the door was built for; NaN before
    the first and after the last archived point (no data there).
    ``hold=True`` (step tags: PI's ``Step`` attribute, used for commands and
    set-points that change in steps): the last archived value at or before each
    grid time, held after the last point; NaN before the first.
    """
    t_arch = np.asarray(t_arch, dtype=np.float64)
    y_arch = np.asarray(y_arch, dtype=np.float64)
    grid = np.asarray(grid, dtype=np.float64)
    out = np.full(grid.shape, np.nan)
    if t_arch.size == 0:
        return out
    j = np.searchsorted(t_arch, grid, side="right") - 1
    if hold:
        ok = j >= 0
        out[ok] = y_arch[j[ok]]
        return out
    inside = (grid >= t_arch[0]) & (grid <= t_arch[-1])
    out[inside] = np.interp(grid[inside], t_arch, y_arch)
    return out


@dataclass(frozen=True)
class DeviationEstimate:
    """What an archive says about the compression deviation behind it.

    ``value`` [unit of the tag]: the estimate (NaN when not identifiable);
    ``evidence``: how many exact constraints it rests on; ``scan_s`` [s]: the scan
    period assumed; ``identifiable``: at least ``min_evidence`` constraints.
    """

    value: float
    evidence: int
    scan_s: float
    identifiable: bool


def _level_tol(y: np.ndarray) -> float:
    """A difference of the tag's values still taken for zero: KNOT_TOL of its scale."""
    return KNOT_TOL * max(float(np.max(np.abs(y))), 1.0)


def _knots(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Indices of the samples of a regular, linearly interpolated export that are not on
    the line through their neighbours (second difference above :data:`KNOT_TOL` of the
    tag's scale), plus the end points: the archived points, when the archive's scan
    period is the export's."""
    d2 = np.abs(y[2:] - 2.0 * y[1:-1] + y[:-2])
    inner = np.flatnonzero(d2 > _level_tol(y)) + 1
    return np.r_[0, inner, y.size - 1]


def _stepwise(t: np.ndarray, y: np.ndarray, scan: float) -> bool:
    """Whether the points show a tag that only jumps: every segment longer than one scan
    is level (a set command, a held export). The jumps then bound the deviation only as
    any step does, which a raw stepwise tag shows just the same: no evidence of
    compression at all (a compressed analogue tag's long segments slope)."""
    long = np.diff(t) > scan * (1.0 + 1e-6)
    return bool(long.any()) and bool(np.all(np.abs(np.diff(y)[long]) <= _level_tol(y)))


def _constraints(t: np.ndarray, y: np.ndarray, scan: float, factor: float) -> np.ndarray:
    """Exact upper bounds of the deviation [unit of y] found in archived points (see
    :func:`estimate_deviation`)."""
    adj = np.abs(np.diff(t) - scan) <= 1e-6 * scan
    rr = y[1:-1] - 0.5 * (y[:-2] + y[2:])           # valid where both steps are one scan
    tri = adj[:-1] & adj[1:]
    i = np.flatnonzero(adj[:-1] & ~adj[1:])         # a = i, b = i + 1 one scan apart, c later
    extrapolated = 2.0 * y[i + 1] - y[i]
    on_line = y[i + 1] + (y[i + 2] - y[i + 1]) * scan / (t[i + 2] - t[i + 1])
    return np.r_[np.abs(rr[tri]) / factor, np.abs(on_line - extrapolated)]


def estimate_deviation(t, y, *, scan: float | None = None, strict: bool = True,
                       min_evidence: int = 5) -> DeviationEstimate:
    """Estimate the swinging-door deviation of a compressed tag from its archive alone.

    ``t, y``: the archived points (irregular times) or a regular interpolated
    export of them (then only its knots are used: samples off the line through
    their neighbours). ``scan`` [s]: the historian's scan period (default the
    smallest time step). ``strict``: which door made the archive
    (:func:`swinging_door`).

    The estimator rests on the only archiving decisions the archive shows in
    full, those between points one scan apart (the hidden samples that closed
    every other door are lost):

    * three consecutive archived points ``a, b, c`` one scan apart: ``b`` was kept
      because the line ``a -> c`` missed ``b`` by more than the deviation ``d``:
      ``|y_b - (y_a + y_c) / 2| > d`` (strict door), ``> 1.5 d`` (textbook door:
      the door of ``b`` and ``c`` from ``a`` closes);
    * ``a, b`` one scan apart, ``c`` later: the sample after ``b`` lay off the
      extrapolated line ``2 y_b - y_a`` by more than ``2 d`` and within ``d`` of the
      line ``b -> c``, so ``|y_b + (y_c - y_b) scan / (t_c - t_b) - (2 y_b - y_a)| > d``
      (either door: the textbook one's ``3 d`` and ``2 d`` give the same bound).

    Each is an exact upper bound of ``d``; the estimate is the smallest,
    which approaches ``d`` from above as the constraints multiply. It needs a
    tag archived often, i.e. noise comparable to the deviation: on 10-Hz
    temperatures with 0.01 degC white noise, deviations of 0.01 and 0.02 degC
    are found never below and at most 7 % above with the strict door; with
    the textbook door, which keeps fewer points one scan apart, at most 4 %
    above at 0.01 degC and up to 63 % above at 0.02 degC (300-s logs, six
    seeds; tests/test_compression.py). A deviation several
    times the noise leaves the segments long and their ends hidden, and the
    archive alone cannot tell it from a smaller one on quieter data: with fewer
    than ``min_evidence`` constraints the estimate is NaN (``identifiable``
    False). A regular export coarser than the scan hides the knots between its
    samples and is not identifiable either: give ``scan`` (no two of its samples
    are then one scan apart, and the estimate is NaN); its knots are archived
    points only when the export period is the scan period (a grid more than
    MAX_KNOT_FRACTION of whose samples are knots shows none: NaN). An exception test
    before the door (``swinging_door(exception=...)``) voids the constraints. A tag
    whose long segments are all level (a stepped command, a held export) shows its
    steps, not a compression: NaN as well (:func:`_stepwise`).
    """
    t, y = _checked(t, y, 0.0, "the deviation")
    if t.size >= 3:
        steps = np.diff(t)
        if np.allclose(steps, steps[0], rtol=1e-6, atol=0.0):
            keep = _knots(t, y)
            if keep.size > MAX_KNOT_FRACTION * t.size:
                return DeviationEstimate(np.nan, 0, float(steps[0]), False)
            t, y = t[keep], y[keep]
    if t.size < 3:
        return DeviationEstimate(np.nan, 0, np.nan, False)
    scan = float(np.min(np.diff(t))) if scan is None else float(scan)
    if _stepwise(t, y, scan):
        return DeviationEstimate(np.nan, 0, scan, False)
    bounds = _constraints(t, y, scan, 1.0 if strict else 1.5)
    ok = bounds.size >= min_evidence
    return DeviationEstimate(float(bounds.min()) if ok else np.nan, int(bounds.size), scan, ok)
