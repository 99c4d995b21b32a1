"""Output-error replay of one valve and its fluid temperature (model notes §6).

Each valve is judged on its own temperature: the valve (eq. 12, exact ZOH) is
driven by the logged command under a hypothesised parameter change, its flow
feeds the fluid's heat balance (eq. 11) with the *other* fluid's temperature
taken from the log (smoothed, cubic-Hermite interpolated within a sample
period from its smoothed value and rate) as
a known input, and an optional first-order sensor turns the fluid temperature
into the reading. No derivative of noisy data is involved.

Integration as in :mod:`rcatool.model.simulate`: exact valve sub-steps, RK4 on the
temperatures with the exact sub-step flows, ``nsub`` sub-steps per sample.

Fault trajectory: the parameter of cause ``cause`` (0 mu, 1 dP, 2 pc, 3 k,
catalog order) changes by ``delta * clip((t - t_on)/T_r, 0, 1)`` from sample
``k_on`` (``ramp_n = T_r/dt``; 0 = abrupt), evaluated at each sub-step's
midpoint for the dynamics and at the sample for the output equation.
"""

from __future__ import annotations

import math

import numpy as np

from rcatool.jit import njit
from rcatool.model.actuator import zoh_closed_form

__all__ = ["replay_temperature", "advance_period", "replay_plant"]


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


@njit(cache=True, inline="always")
def _substep(T, S, x1, x2, u, c, A, Ah, o0, om, o1, Tin, V, a_hx, tau, h):
    """One sub-step h [s]: valve state (x1, x2) by its exact ZOH response to the command
    u [Pa] (``A``, ``Ah``: :func:`rcatool.model.actuator.zoh_closed_form` for h and h/2),
    flow ``c x1`` [m^3/s] at the start, middle and end, fluid T and sensor S [degC]
    by RK4 (:func:`_rk4_fluid`) with the other fluid at o0, om, o1 [degC].
    Returns (T, S, x1, x2) at the end of the step."""
    f0 = c * x1
    fmid = c * (Ah[0] * x1 + Ah[1] * x2 + Ah[4] * u)
    nx1 = A[0] * x1 + A[1] * x2 + A[4] * u
    nx2 = A[2] * x1 + A[3] * x2 + A[5] * u
    f1 = c * nx1
    T, S = _rk4_fluid(T, S, f0, fmid, f1, o0, om, o1, Tin, V, a_hx, tau, h)
    return T, S, nx1, nx2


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
            o0 = _hermite(To0, Do0, To1, Do1, dt, s / nsub)
            om = _hermite(To0, Do0, To1, Do1, dt, (s + 0.5) / nsub)
            o1 = _hermite(To0, Do0, To1, Do1, dt, (s + 1.0) / nsub)
            T, S, x1, x2 = _substep(T, S, x1, x2, u, cg, A, Ah, o0, om, o1, Tin, V, a_hx, tau, h)
    return F, Tf, Tm, Vs


@njit(cache=True, inline="always")
def advance_period(T, S, x1, x2, u, c0, A, Ah, To0, Do0, To1, Do1, Tin, V, a_hx, tau, dt, nsub,
                   linear):
    """One sample period of valve + fluid, without fault; returns (T, S, x1, x2) at its end.

    The valve state (x1, x2) follows the constant command ``u`` [Pa] by exact ZOH
    sub-steps (``A``, ``Ah``: :func:`rcatool.model.actuator.zoh_closed_form` for the
    sub-step and its half), the flow is ``c0 x1`` [m^3/s]; the fluid temperature
    T and sensor S [degC] by RK4 (:func:`_rk4_fluid`, eq. 11 of Zhang et al. 2017,
    one row). The other fluid's temperature within the period is the cubic
    Hermite interpolant of its values To0, To1 [degC] and rates Do0, Do1 [K/s] at
    both ends, or with ``linear`` the straight line between the values (rates
    unused; the streaming kernels' choice: it needs no later sample and costs a
    third less there). ``nsub`` sub-steps of dt/nsub.
    """
    h = dt / nsub
    for s in range(nsub):
        w0, wm, w1 = s / nsub, (s + 0.5) / nsub, (s + 1.0) / nsub
        if linear:
            o0 = To0 + w0 * (To1 - To0)
            om = To0 + wm * (To1 - To0)
            o1 = To0 + w1 * (To1 - To0)
        else:
            o0 = _hermite(To0, Do0, To1, Do1, dt, w0)
            om = _hermite(To0, Do0, To1, Do1, dt, wm)
            o1 = _hermite(To0, Do0, To1, Do1, dt, w1)
        T, S, x1, x2 = _substep(T, S, x1, x2, u, c0, A, Ah, o0, om, o1, Tin, V, a_hx, tau, h)
    return T, S, x1, x2


@njit(cache=True)
def _coupled_rhs(Tp, Tu, Sp, Su, Fp, Fu, Tpi, Tui, Vp, Vu, a, b, tau):
    """eq. 11 for both fluids plus first-order sensors; returns the four rates."""
    dTp = Fp / Vp * (Tpi - Tp) + a * (Tu - Tp)
    dTu = Fu / Vu * (Tui - Tu) + b * (Tp - Tu)
    if tau > 0.0:
        return dTp, dTu, (Tp - Sp) / tau, (Tu - Su) / tau
    return dTp, dTu, dTp, dTu


@njit(cache=True)
def replay_plant(vpar, dt, nsub, pc, tin, x0, T0, Vp, Vu, a, b, tau):
    """Replay both valves and both (coupled) fluid temperatures from the commands, no fault.

    The full-plant output-error model of :mod:`rcatool.engine.calibrate`: unlike
    :func:`replay_temperature` neither fluid's measured temperature is an
    input. Same integration as :mod:`rcatool.model.simulate`: per sample ``nsub``
    sub-steps, each valve advanced exactly (ZOH, command held over the
    sample), RK4 on Tp, Tu and the sensor states with the exact flows at the
    sub-step's start, middle and end.

    Parameters (SI, temperatures degC): ``vpar`` (2, 5) per valve
    ``[m, mu, k, Aa, flow_gain]``; ``dt`` sample period [s]; ``pc`` (n, 2)
    commands [Pa]; ``tin`` (n, 2) inlet temperatures Tpi, Tui per sample;
    ``x0`` = [X1, X1', X2, X2'] and ``T0`` = [Tp, Tu, Tpm, Tum] at the first
    sample; ``Vp, Vu`` [m^3]; ``a, b`` heat-exchange rates of eq. 11 [1/s];
    ``tau`` sensor time constant [s] (0 = ideal sensor; keep ``dt/nsub``
    below about ``2.5 tau``, RK4's stability limit).

    Returns
    -------
    ndarray (n, 2)
        Sensor readings Tpm, Tum at the samples [degC].
    """
    n = pc.shape[0]
    out = np.empty((n, 2))
    h = dt / nsub
    A1 = zoh_closed_form(vpar[0, 0], vpar[0, 1], vpar[0, 2], vpar[0, 3], h)
    H1 = zoh_closed_form(vpar[0, 0], vpar[0, 1], vpar[0, 2], vpar[0, 3], 0.5 * h)
    A2 = zoh_closed_form(vpar[1, 0], vpar[1, 1], vpar[1, 2], vpar[1, 3], h)
    H2 = zoh_closed_form(vpar[1, 0], vpar[1, 1], vpar[1, 2], vpar[1, 3], 0.5 * h)
    g1 = vpar[0, 4]
    g2 = vpar[1, 4]
    x1, v1, x2, v2 = x0[0], x0[1], x0[2], x0[3]
    Tp, Tu, Sp, Su = T0[0], T0[1], T0[2], T0[3]
    if tau <= 0.0:
        Sp = Tp
        Su = Tu
    for i in range(n):
        out[i, 0] = Sp
        out[i, 1] = Su
        if i == n - 1:
            break
        u1 = pc[i, 0]
        u2 = pc[i, 1]
        Tpi = tin[i, 0]
        Tui = tin[i, 1]
        for s in range(nsub):
            f10 = g1 * x1
            f20 = g2 * x2
            f1m = g1 * (H1[0] * x1 + H1[1] * v1 + H1[4] * u1)
            f2m = g2 * (H2[0] * x2 + H2[1] * v2 + H2[4] * u2)
            nx1 = A1[0] * x1 + A1[1] * v1 + A1[4] * u1
            nv1 = A1[2] * x1 + A1[3] * v1 + A1[5] * u1
            nx2 = A2[0] * x2 + A2[1] * v2 + A2[4] * u2
            nv2 = A2[2] * x2 + A2[3] * v2 + A2[5] * u2
            f1e = g1 * nx1
            f2e = g2 * nx2
            k1p, k1u, l1p, l1u = _coupled_rhs(Tp, Tu, Sp, Su, f10, f20, Tpi, Tui, Vp, Vu, a, b, tau)
            k2p, k2u, l2p, l2u = _coupled_rhs(Tp + 0.5 * h * k1p, Tu + 0.5 * h * k1u,
                                              Sp + 0.5 * h * l1p, Su + 0.5 * h * l1u,
                                              f1m, f2m, Tpi, Tui, Vp, Vu, a, b, tau)
            k3p, k3u, l3p, l3u = _coupled_rhs(Tp + 0.5 * h * k2p, Tu + 0.5 * h * k2u,
                                              Sp + 0.5 * h * l2p, Su + 0.5 * h * l2u,
                                              f1m, f2m, Tpi, Tui, Vp, Vu, a, b, tau)
            k4p, k4u, l4p, l4u = _coupled_rhs(Tp + h * k3p, Tu + h * k3u, Sp + h * l3p,
                                              Su + h * l3u, f1e, f2e, Tpi, Tui, Vp, Vu, a, b, tau)
            Tp += h / 6.0 * (k1p + 2.0 * k2p + 2.0 * k3p + k4p)
            Tu += h / 6.0 * (k1u + 2.0 * k2u + 2.0 * k3u + k4u)
            Sp += h / 6.0 * (l1p + 2.0 * l2p + 2.0 * l3p + l4p)
            Su += h / 6.0 * (l1u + 2.0 * l2u + 2.0 * l3u + l4u)
            x1, v1, x2, v2 = nx1, nv1, nx2, nv2
    return out
