"""Slow-drift tracking of the detection residuals: a causal local-linear-trend predictor.

An unlogged inlet temperature that wanders by a few tenths of a degree over
minutes, slow fouling, a sensor that ages: none is a valve fault, yet each
moves the residuals of an otherwise calibrated model. Because the process is
fast (time constants 0.4 s and 3 s, model.md sec. 1) the residual follows such
an input quasi-statically, ``e_drift(t) ~ g * dT_in(t)``: a smooth curve with
periods of minutes, whereas an abrupt valve fault moves the residual within
seconds.

The tracker predicts the residual's smooth part from its past and the
detectors judge ``e - prediction``. It runs on 1-s block means (a single
spike moves one block mean by a tenth of itself) with Brown's linear
(double) exponential smoothing (Brown 1963, *Smoothing, forecasting and
prediction*, ch. 7; Montgomery, Jennings & Kulahci 2015, sec. 4.3):

    s1 <- a m + (1 - a) s1,      s2 <- a s1 + (1 - a) s2,
    level = 2 s1 - s2,           slope = a / (1 - a) (s1 - s2)   [per block],

with ``a = 1 - exp(-1 block / tau)``. The level used for the samples of block k
is the one-block-ahead forecast ``level + slope`` from the blocks completed
before it (blocks with no finite sample extrapolate further). Being a
type-2 predictor it follows a ramp without lag: a wander
``A sin(w t)`` leaves an error of order ``A (w tau)^2``, against ``A w T``
for a level (median) tracker of window T -- for the inlet wander of model
mismatch (amplitude 0.3 degC, periods down to ~4 min) three to four times
smaller at the same memory (measured on the mismatched-plant scorecard logs:
largest 10-s mean of the utility output-error residual 0.045-0.080 K with a
120-s running median, 0.009-0.023 K with this tracker at ``tau`` = 20 s).
The price: a step is absorbed within a few ``tau`` (the detectors must fire
before), and a ramp fault is followed too, so only its onset transient
(about ``slope * tau``) stays in the residual; drifts slower than that are by
design not detections here (the slow-drift detector,
:mod:`rcatool.diagnosis.slowdrift`, and calibration report them).
"""

from __future__ import annotations

import math

import numpy as np

from rcatool.jit import njit

__all__ = ["TREND_STATE", "new_trend_state", "trend_chunk", "remove_trend",
           "remove_inlet_drift", "InletTracker", "inlet_chunk", "TAU_PER_WINDOW", "tracker_tau",
           "MIN_MEMORY_SAMPLES"]

#: The smoothing time constant is the drift window divided by this: a 120-s
#: window gives tau = 20 s, whose forecast error on the mismatch scorecard's
#: inlet wander is that of a 60-s trailing linear fit.
TAU_PER_WINDOW = 6.0
#: ... but it spans at least this many samples: the tracker absorbs a step within a few
#: samples of ``tau``, and the detectors' CUSUM (increments clipped at 4 sigma) must
#: decide on it before. With 8 samples a 4-sigma step is decided in 2 samples, by a
#: CUSUM tuned to it (``rcatool.diagnosis.detection.decidable_kappa``); with 4 (tau =
#: 20 s at 5-s sampling) no step below the clip is ever decided. At 10 Hz to 1 s
#: sampling the drift window's tau is longer and this never binds.
MIN_MEMORY_SAMPLES = 8


def tracker_tau(window_s: float, dt: float) -> float:
    """The trackers' smoothing time constant [s] for a drift window ``window_s`` [s] at
    sample period ``dt`` [s]: ``max(window_s / TAU_PER_WINDOW, MIN_MEMORY_SAMPLES dt)``."""
    return max(window_s / TAU_PER_WINDOW, MIN_MEMORY_SAMPLES * dt)

# state layout: samples in the open block, their sum, finite samples, s1, s2,
# started (0/1), blocks since the last update (>= 1), smoothing weight a
T_CNT, T_SUM, T_NUM, T_S1, T_S2, T_HAVE, T_AGE, T_A = range(8)
TREND_STATE = 8


def new_trend_state(block_s: float, tau_s: float) -> np.ndarray:
    """A fresh tracker state for blocks of ``block_s`` [s] and time constant ``tau_s`` [s]."""
    st = np.zeros(TREND_STATE)
    st[T_AGE] = 1.0
    st[T_A] = 1.0 - math.exp(-block_s / tau_s)
    return st


@njit(cache=True)
def trend_chunk(x, out, block_n, st):
    """``out[i] = x[i] - forecast``, block by block; ``st`` (see module) updated in place.

    Before the first block completes the forecast is NaN (``out`` NaN). NaN
    samples are ignored in the block means. Resumable: any split of ``x`` into
    consecutive chunks gives the same ``out``. ``out`` may be ``x`` itself.
    """
    a = st[T_A]
    c = int(st[T_CNT])
    tot = st[T_SUM]
    m = int(st[T_NUM])
    s1 = st[T_S1]
    s2 = st[T_S2]
    have = st[T_HAVE] > 0.5
    age = st[T_AGE]
    if have:
        pred = 2.0 * s1 - s2 + a / (1.0 - a) * (s1 - s2) * age
    else:
        pred = np.nan
    for i in range(x.shape[0]):
        v = x[i]
        out[i] = v - pred
        if v == v:
            tot += v
            m += 1
        c += 1
        if c < block_n:
            continue
        if m > 0:
            mean = tot / m
            if have:
                s1 = a * mean + (1.0 - a) * s1
                s2 = a * s1 + (1.0 - a) * s2
            else:
                s1 = mean
                s2 = mean
                have = True
            age = 1.0
        elif have:
            age += 1.0
        if have:
            pred = 2.0 * s1 - s2 + a / (1.0 - a) * (s1 - s2) * age
        c = 0
        tot = 0.0
        m = 0
    st[T_CNT] = c
    st[T_SUM] = tot
    st[T_NUM] = m
    st[T_S1] = s1
    st[T_S2] = s2
    st[T_HAVE] = 1.0 if have else 0.0
    st[T_AGE] = age


def remove_trend(e: np.ndarray, dt: float, window_s: float) -> np.ndarray:
    """``e`` minus the tracker's forecast (module doc), for a whole record; ``window_s`` [s].

    Blocks of 1 s; ``tau = tracker_tau(window_s, dt)``. The samples before the
    first forecast (the first block with data) use that forecast, i.e. that
    block's mean, so the output starts at ``e``'s own level rather than NaN. ``window_s <= 0`` returns ``e`` unchanged.
    """
    e = np.ascontiguousarray(e, dtype=float)
    if window_s <= 0 or e.size == 0:
        return e.copy()
    blk = max(1, int(round(1.0 / dt)))
    st = new_trend_state(blk * dt, tracker_tau(window_s, dt))
    out = np.empty_like(e)
    trend_chunk(e, out, blk, st)
    first = np.flatnonzero(np.isfinite(out))
    if first.size and first[0] > 0:
        # before the first forecast: the first forecast (that block's mean)
        level = e[first[0]] - out[first[0]]
        out[:first[0]] = e[:first[0]] - level
    return out


class InletTracker:
    """The inlet tracker of :func:`remove_inlet_drift`, fed chunk by chunk (resumable).

    Two trend trackers of blocks of ``block_n`` samples and time constant
    ``tau_s`` [s] (sample period ``dt`` [s]), one on the residual ``e`` and one
    on the sensitivity ``s`` (masked where ``e`` is missing, so both see the
    same blocks).
    """

    def __init__(self, block_n: int, dt: float, tau_s: float):
        self.block_n = block_n
        self.st_e = new_trend_state(block_n * dt, tau_s)
        self.st_s = new_trend_state(block_n * dt, tau_s)

    def chunk(self, e: np.ndarray, s: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """``e - d s`` for the next samples (see :func:`remove_inlet_drift`), into ``out``
        when given (it may be ``e`` itself)."""
        e = np.ascontiguousarray(e, dtype=float)
        s = np.ascontiguousarray(s, dtype=float)
        out = np.empty_like(e) if out is None else out
        inlet_chunk(e, s, self.block_n, self.st_e, self.st_s, out)
        return out


#: Below this forecast sensitivity [K/K] the reading does not see the inlet.
MIN_SENSITIVITY = 1e-3


@njit(cache=True)
def inlet_chunk(e, s, block_n, st_e, st_s, out):
    """One chunk of :class:`InletTracker` in place: ``out = e - d s`` with ``d = forecast(e)
    / forecast(s)`` (:func:`remove_inlet_drift`); ``s`` is masked where ``e`` is missing,
    so both trackers (states ``st_e``, ``st_s``) see the same blocks; ``e`` is returned
    unchanged where the forecast sensitivity is not finite or below MIN_SENSITIVITY.
    ``out`` may be ``e``."""
    n = e.shape[0]
    sm = np.empty(n)
    for i in range(n):
        sm[i] = s[i] if math.isfinite(e[i]) else np.nan
    re = np.empty(n)
    rs = np.empty(n)
    trend_chunk(e, re, block_n, st_e)
    trend_chunk(sm, rs, block_n, st_s)
    for i in range(n):
        fs = sm[i] - rs[i]
        if math.isfinite(fs) and abs(fs) >= MIN_SENSITIVITY:
            out[i] = e[i] - (e[i] - re[i]) / fs * sm[i]
        else:
            out[i] = e[i]


def remove_inlet_drift(e: np.ndarray, s: np.ndarray, dt: float, window_s: float) -> np.ndarray:
    """``e`` minus the effect of a slowly wandering inlet-temperature offset [K].

    An inlet temperature off by ``d(t)`` [K] adds ``d(t) s(t)`` to the output-
    error residual ``e`` (measured minus replayed reading), where ``s`` is the
    replayed reading's sensitivity to the inlet [K/K] (the own-fluid balance,
    model.md eq. 11, is linear in the inlet temperature, so ``s`` is exact for a
    constant offset and quasi-static for a slow one). ``s`` follows the flow:
    at every command move the offset changes the response by ``d`` times the
    step of ``s``, which a tracker of ``e`` alone leaves in the residual (a
    gain misfit that looks like a valve change). Here the offset is tracked as

        d(t) = forecast(e)(t) / forecast(s)(t)

    with the causal trend tracker of :func:`remove_trend` on both (the same
    blocks, those where ``e`` is finite; 1-s blocks, ``tau = tracker_tau(window_s,
    dt)``), and ``e - d s`` is returned. For a constant ``s`` it
    equals :func:`remove_trend` after the first block; where ``forecast(s)`` is
    near zero (below MIN_SENSITIVITY: the reading does not see the inlet) ``e``
    is returned unchanged. :class:`InletTracker` is the same, chunk by chunk.
    """
    e = np.ascontiguousarray(e, dtype=float)
    if window_s <= 0 or e.size == 0:
        return e.copy()
    blk = max(1, int(round(1.0 / dt)))
    return InletTracker(blk, dt, tracker_tau(window_s, dt)).chunk(e, s)
