"""Output-error replay of one valve and its fluid temperature (model notes §6).

Each valve is judged on its own temperature: the valve (eq. 12, exact ZOH) is
driven by the logged command under a hypothesised parameter change, its flow
feeds the fluid's heat balance (eq. 11) with the *other* fluid's temperature
taken from the log (smoothed, cubic-Hermite interpolated within a sample
period from its smoothed value and rate) as
a known input, and an optional first-order sensor turns the fluid temperature
into the reading. No derivative of noisy data is involved.

Integration as in :mod:`rcatool.simulate`: exact valve sub-steps, RK4 on the
temperatures with the exact sub-step flows, ``nsub`` sub-steps per sample.

Fault trajectory: the parameter of cause ``cause`` (0 mu, 1 dP, 2 pc, 3 k,
catalog order) changes by ``delta * clip((t - t_on)/T_r, 0, 1)`` from sample
``k_on`` (``ramp_n = T_r/dt``; 0 = abrupt), evaluated at each sub-step's
midpoint for the dynamics and at the sample for the output equation.
"""

from __future__ import annotations

import math

import numpy as np

from rcatool._jit import njit
from rcatool.actuator import zoh_closed_form

__all__ = ["replay_temperature", "smooth_given_flow"]


@njit(cache=True)
def _frac(t_rel, ramp_n):
    if t_rel < 0.0:
        return 0.0
    if ramp_n <= 0.0:
        return 1.0
    return min(1.0, t_rel / ramp_n)


@njit(cache=True)
def _hermite(y0, d0, y1, d1, dt, w):
    """Cubic Hermite interpolation at fraction w of a period dt from values and rates."""
    w2 = w * w
    w3 = w2 * w
    return ((2 * w3 - 3 * w2 + 1) * y0 + (w3 - 2 * w2 + w) * dt * d0
            + (-2 * w3 + 3 * w2) * y1 + (w3 - w2) * dt * d1)


@njit(cache=True)
def _rk4_fluid(T, S, f0, fmid, f1, o0, om, o1, Tin, V, a_hx, tau, h):
    """One RK4 step of ``T' = F/V (Tin - T) + a_hx (T_other - T)``, ``tau S' = T - S``.

    Stage flows f0, fmid, f1 and other-fluid temperatures o0, om, o1 at the
    step's start, middle and end. Returns the new (T, S); S = T when tau = 0.
    """
    k1 = f0 / V * (Tin - T) + a_hx * (o0 - T)
    l1 = (T - S) / tau if tau > 0.0 else 0.0
    Tb = T + 0.5 * h * k1
    Sb = S + 0.5 * h * l1
    k2 = fmid / V * (Tin - Tb) + a_hx * (om - Tb)
    l2 = (Tb - Sb) / tau if tau > 0.0 else 0.0
    Tc = T + 0.5 * h * k2
    Sc = S + 0.5 * h * l2
    k3 = fmid / V * (Tin - Tc) + a_hx * (om - Tc)
    l3 = (Tc - Sc) / tau if tau > 0.0 else 0.0
    Td = T + h * k3
    Sd = S + h * l3
    k4 = f1 / V * (Tin - Td) + a_hx * (o1 - Td)
    l4 = (Td - Sd) / tau if tau > 0.0 else 0.0
    Tn = T + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    Sn = S + h / 6.0 * (l1 + 2.0 * l2 + 2.0 * l3 + l4)
    return Tn, (Sn if tau > 0.0 else Tn)


@njit(cache=True)
def replay_temperature(cause, m, mu0, k0, Aa, c0, dP0, dt, nsub, pc, x1, x2, delta, k_on,
                       ramp_n, T0, Tm0, T_other, dT_other, T_in, V, a_hx, tau):
    """Replay valve + one fluid temperature; returns (F, T, Tm, X') at the samples.

    Parameters (SI): valve ``m, mu0, k0, Aa``, nominal flow gain ``c0`` and
    pressure drop ``dP0``; ``dt`` sample period [s]; ``pc`` command [Pa];
    ``x1, x2`` valve state at the first sample; ``T0``, ``Tm0`` fluid and sensor
    temperature at the first sample [degC]; ``T_other`` the other fluid's
    temperature per sample [degC] and ``dT_other`` its rate [K/s] (cubic
    Hermite interpolation within a period); ``T_in`` this fluid's inlet temperature per
    sample [degC]; ``V`` fluid volume [m^3]; ``a_hx`` heat-exchange rate (a or
    b of eq. 11) [1/s]; ``tau`` sensor time constant [s] (0 = none).
    """
    n = pc.shape[0]
    F = np.empty(n)
    Tf = np.empty(n)
    Tm = np.empty(n)
    Vs = np.empty(n)
    h = dt / nsub
    T = T0
    S = Tm0 if tau > 0.0 else T0
    mu = mu0
    kk = k0
    A = zoh_closed_form(m, mu, kk, Aa, h)
    Ah = zoh_closed_form(m, mu, kk, Aa, 0.5 * h)
    for i in range(n):
        fo = _frac(i - k_on, ramp_n) if i >= k_on else 0.0
        c = c0
        if cause == 1:
            r = 1.0 + delta * fo / dP0
            c = c0 * math.sqrt(r) if r > 0.0 else 0.0
        F[i] = c * x1
        Tf[i] = T
        Tm[i] = S
        Vs[i] = x2
        if i == n - 1:
            break
        To0 = T_other[i]
        To1 = T_other[i + 1]
        Do0 = dT_other[i]
        Do1 = dT_other[i + 1]
        Tin = T_in[i]
        for s in range(nsub):
            tm = i + (s + 0.5) / nsub
            fm = _frac(tm - k_on, ramp_n)
            u = pc[i]
            nmu = mu0
            nk = k0
            cg = c0
            if cause == 0:
                nmu = mu0 + delta * fm
            elif cause == 3:
                nk = k0 + delta * fm
            elif cause == 2:
                u = pc[i] + delta * fm
            elif cause == 1:
                r = 1.0 + delta * fm / dP0
                cg = c0 * math.sqrt(r) if r > 0.0 else 0.0
            if nmu != mu or nk != kk:
                mu = nmu
                kk = nk
                A = zoh_closed_form(m, mu, kk, Aa, h)
                Ah = zoh_closed_form(m, mu, kk, Aa, 0.5 * h)
            f0 = cg * x1
            fmid = cg * (Ah[0] * x1 + Ah[1] * x2 + Ah[4] * u)
            nx1 = A[0] * x1 + A[1] * x2 + A[4] * u
            nx2 = A[2] * x1 + A[3] * x2 + A[5] * u
            f1 = cg * nx1
            w0 = s / nsub
            wm = (s + 0.5) / nsub
            w1 = (s + 1.0) / nsub
            o0 = _hermite(To0, Do0, To1, Do1, dt, w0)
            om = _hermite(To0, Do0, To1, Do1, dt, wm)
            o1 = _hermite(To0, Do0, To1, Do1, dt, w1)
            T, S = _rk4_fluid(T, S, f0, fmid, f1, o0, om, o1, Tin, V, a_hx, tau, h)
            x1 = nx1
            x2 = nx2
    return F, Tf, Tm, Vs


@njit(cache=True)
def smooth_given_flow(m, mu0, k0, Aa, c0, dt, nsub, pc, X, T0, Tm0, T_other, dT_other, T_in, V,
                      a_hx, tau):
    """Temperature a given valve-state trajectory would produce (for the matched residual).

    Like :func:`replay_temperature` with no fault, but the valve state is reset
    to ``X[i]`` (e.g. the detection observer's state) at every sample, so the
    flow within each period is the exact ZOH response from that state.
    Returns the sensor reading Tm per sample [degC].
    """
    n = pc.shape[0]
    Tm = np.empty(n)
    h = dt / nsub
    T = T0
    S = Tm0 if tau > 0.0 else T0
    A = zoh_closed_form(m, mu0, k0, Aa, h)
    Ah = zoh_closed_form(m, mu0, k0, Aa, 0.5 * h)
    for i in range(n):
        Tm[i] = S
        if i == n - 1:
            break
        x1 = X[i, 0]
        x2 = X[i, 1]
        To0 = T_other[i]
        To1 = T_other[i + 1]
        Do0 = dT_other[i]
        Do1 = dT_other[i + 1]
        Tin = T_in[i]
        u = pc[i]
        for s in range(nsub):
            f0 = c0 * x1
            fmid = c0 * (Ah[0] * x1 + Ah[1] * x2 + Ah[4] * u)
            nx1 = A[0] * x1 + A[1] * x2 + A[4] * u
            nx2 = A[2] * x1 + A[3] * x2 + A[5] * u
            f1 = c0 * nx1
            o0 = _hermite(To0, Do0, To1, Do1, dt, s / nsub)
            om = _hermite(To0, Do0, To1, Do1, dt, (s + 0.5) / nsub)
            o1 = _hermite(To0, Do0, To1, Do1, dt, (s + 1.0) / nsub)
            T, S = _rk4_fluid(T, S, f0, fmid, f1, o0, om, o1, Tin, V, a_hx, tau, h)
            x1 = nx1
            x2 = nx2
    return Tm
