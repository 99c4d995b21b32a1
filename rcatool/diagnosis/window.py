"""The replay context of a stretch of a record: what the fits of one valve see.

A valve is judged on its own fluid's reading, with the other fluid's measured
temperature as a known input of the heat balance (model.md sec. 6). That input
is the raw reading (unbiased, where a smoother would lead or lag at every
command step), with missing samples filled from the filter, and with a
lagging sensor shifted by the lag times its rate (the fluid leads its
reading). The own fluid's initial state comes from an RTS smoother run over
the stretch itself, so the context is the same however the record arrived.
"""

from __future__ import annotations

import numpy as np

from rcatool.diagnosis.fits import FluidContext
from rcatool.model.actuator import substeps
from rcatool.model.plant import ProcessParams
from rcatool.model.process import sensor_inverse
from rcatool.signal import derivative

__all__ = ["other_input", "smoothed_other_input", "stretch_context"]


def other_input(raw: np.ndarray, fallback: np.ndarray, rate: np.ndarray, tau: float) -> np.ndarray:
    """The other fluid's temperature as the replay's input [degC]: the raw reading (missing
    samples from ``fallback``), plus ``tau`` [s] times the reading's ``rate`` [K/s]."""
    x = np.where(np.isfinite(raw), raw, fallback)
    if tau > 0:
        x = x + tau * np.nan_to_num(rate)
    return np.ascontiguousarray(x, dtype=float)


def smoothed_other_input(raw: np.ndarray, fallback: np.ndarray, estimator: dict, dt: float,
                         tau: float) -> np.ndarray:
    """:func:`other_input` with the reading's rate from an RTS smoother over the stretch
    itself: a causal rate lags at every command step, and the lag-inverted input with
    it would misfit every move like a slower valve."""
    if tau <= 0:
        return other_input(raw, fallback, np.zeros_like(raw), 0.0)
    y = np.where(np.isfinite(raw), raw, fallback)
    xs, _ = derivative.kalman_smooth(np.ascontiguousarray(y, dtype=float), dt, estimator["model"],
                                     estimator["q"], estimator["r"])
    return other_input(raw, fallback, xs[:, 1], tau)


def stretch_context(j: int, y: np.ndarray, T_other: np.ndarray, T_in: np.ndarray,
                    estimator: dict, process: ProcessParams, dt: float,
                    replay_step_s: float, ramp: bool = False) -> FluidContext:
    """Replay context of valve ``j`` (0 process, 1 utility) over a stretch.

    ``y`` is the own fluid's raw reading [degC], ``T_other`` the other fluid's
    input (:func:`other_input`) and ``T_in`` the inlet temperature [degC];
    ``estimator`` the own fluid's tuned model (``model``, ``q``, ``r``); ``ramp``: the
    commands go in a straight line between samples
    (:func:`rcatool.model.replay.command_ramps`).
    """
    y = np.ascontiguousarray(y, dtype=float)
    xs, _ = derivative.kalman_smooth(y, dt, estimator["model"], estimator["q"], estimator["r"])
    acc = xs[:, 2] if xs.shape[1] > 2 else None
    T, _ = sensor_inverse(xs[:, 0], xs[:, 1], acc, process.sensor_tau)
    To = np.ascontiguousarray(T_other, dtype=float)
    dTo = np.gradient(To, dt) if To.size > 1 else np.zeros_like(To)
    return FluidContext(T_meas=y, T0=np.ascontiguousarray(T), Tm0=np.ascontiguousarray(xs[:, 0]),
                        T_other=To, dT_other=np.ascontiguousarray(dTo),
                        T_in=np.ascontiguousarray(T_in, dtype=float),
                        V=process.Vp if j == 0 else process.Vu,
                        a_hx=process.a if j == 0 else process.b, tau=process.sensor_tau,
                        nsub=substeps(dt, replay_step_s), dt=dt,
                        dTm0=np.ascontiguousarray(xs[:, 1]), ramp=bool(ramp))
