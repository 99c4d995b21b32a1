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

Real valves (model notes §7), as the simulator has them:

* the flow goes through the valve's inherent characteristic,
  ``F = g X_full f(X / X_full)`` (:func:`rcatool.model.actuator.travel_flow`, with the
  kernel scalars ``X_full, code, R`` of :func:`rcatool.model.actuator.characteristic_args`;
  ``code = 0`` is ``F = g X`` exactly);
* a valve with dry friction (``Fs > 0``) is stepped by the Karnopp model
  (:func:`rcatool.model.friction.karnopp_substep`: linear part exact, friction force frozen
  over each sub-step), and the replay carries the stem's stuck flag; a start state needs
  one, :func:`rcatool.model.friction.initially_stuck` is the rule the diagnosis uses (a
  stem at rest, ``|X'| < v_eps``, starts stuck). ``Fs = 0`` takes the plain ZOH step, the
  same arithmetic as the frictionless valve, bit for bit.

Fault trajectory: the parameter of cause ``cause`` (0 mu, 1 dP, 2 pc, 3 k, 4 Fc,
catalog order; a stiction change ``dFc`` moves Fs in its healthy ratio to Fc,
:func:`rcatool.model.friction.faulty_friction`, and gives a frictionless valve dry friction)
changes by ``delta * clip((t - t_on)/T_r, 0, 1)`` from sample
``k_on`` (``ramp_n = T_r/dt``; 0 = abrupt), evaluated at each sub-step's
midpoint for the dynamics and at the sample for the output equation.
"""

from __future__ import annotations

import math

import numpy as np

from rcatool.jit import njit
from rcatool.model.actuator import command_between, stem_step, travel_flow, zoh_closed_form
from rcatool.model.friction import faulty_friction, karnopp_substep

__all__ = ["replay_temperature", "advance_period", "replay_plant", "VPAR_COLUMNS",
           "COMMAND_TIMINGS", "CONTROLLER_SCAN_S", "command_ramps"]

#: How a logged command behaves between its samples (DiagnoseSettings.command_timing).
COMMAND_TIMINGS = ("auto", "held", "ramp")
#: A log sampled slower than this [s] was not recorded on the controller's clock (control
#: modules execute every 0.1-0.5 s; historians export at 1 s and slower), so its commands
#: changed at unknown times between samples.
CONTROLLER_SCAN_S = 0.5


def command_ramps(timing: str, dt: float) -> bool:
    """Whether the replays take a command ``timing`` (:data:`COMMAND_TIMINGS`) at sample
    period ``dt`` [s] as a straight line between its samples rather than held.

    ``held``: the command changes at its sample and holds (a log on the controller's
    clock; the simulator's ZOH). ``ramp``: the sample is the tag's value then, after a
    change at an unknown time within the period before it (a historian's step export or
    any slower logger): with that time uniform, the expected command over the period is
    the straight line between the two samples, unbiased, where holding delays every move
    by dt / 2 on average (on the simulator with moves off the grid, the held command's rms
    replay error is 2-3 times the line's at 1-10 s: tests/test_command_timing.py).
    ``auto``: ``ramp`` when ``dt > CONTROLLER_SCAN_S``.
    """
    if timing == "auto":
        return dt > CONTROLLER_SCAN_S
    return timing == "ramp"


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
def _substep(T, S, x1, x2, st, u, c, A, Ah, o0, om, o1, Tin, V, a_hx, tau, h, k, Aa, X_full,
             code, R, Fc, Fs, v_eps):
    """One sub-step h [s]: valve state (x1, x2, stuck flag st) by its exact ZOH response to
    the command u [Pa], with Karnopp dry friction when ``Fs > 0``
    (:func:`rcatool.model.friction.karnopp_substep`; ``A``, ``Ah``:
    :func:`rcatool.model.actuator.stem_step` for h, ``zoh_closed_form`` for h/2; ``k`` [N/m], ``Aa`` [m^2],
    ``Fc``, ``Fs`` [N], ``v_eps`` [model units/s]); flow through the characteristic
    ``travel_flow(X, c, X_full, code, R)`` [m^3/s] at the start, middle and end (``c`` the
    flow gain ``Cv sqrt(dP/sg)``), fluid T and sensor S [degC] by RK4 (:func:`_rk4_fluid`)
    with the other fluid at o0, om, o1 [degC]. Returns (T, S, x1, x2, st) at the end."""
    f0 = travel_flow(x1, c, X_full, code, R)
    nx1, nx2, nst, xm = karnopp_substep(x1, x2, st, u, Fc, Fs, k, Aa, A, Ah, v_eps)
    fmid = travel_flow(xm, c, X_full, code, R)
    f1 = travel_flow(nx1, c, X_full, code, R)
    T, S = _rk4_fluid(T, S, f0, fmid, f1, o0, om, o1, Tin, V, a_hx, tau, h)
    return T, S, nx1, nx2, nst


@njit(cache=True)
def replay_temperature(cause, m, mu0, k0, Aa, c0, dP0, X_full, code, R, Fc, Fs, v_eps, dt, nsub,
                       pc, ramp, x1, x2, stuck, delta, k_on, ramp_n, T0, Tm0, T_other, dT_other,
                       T_in, V, a_hx, tau):
    """Replay valve + one fluid temperature; returns (F, T, Tm, X', X, stuck) at the samples.

    Parameters (SI): valve ``m, mu0, k0, Aa``, nominal flow gain ``c0`` and
    pressure drop ``dP0``; the characteristic ``X_full`` [model units], ``code``, ``R``
    (:func:`rcatool.model.actuator.characteristic_args`) and the dry friction ``Fc``,
    ``Fs`` [N], ``v_eps`` [model units/s] (:func:`rcatool.model.friction.friction_args`;
    ``Fs = 0``: none); ``dt`` sample period [s]; ``pc`` command [Pa], held over each
    period or, with ``ramp``, the straight line to the next sample's (the expected path
    of a command that changed at an unknown time within the period: :func:`command_ramps`);
    ``x1, x2`` valve state and ``stuck`` its stuck flag at the first sample; ``T0``, ``Tm0``
    fluid and sensor temperature at the first sample [degC]; ``T_other`` the other fluid's
    temperature per sample [degC] and ``dT_other`` its rate [K/s] (cubic
    Hermite interpolation within a period); ``T_in`` this fluid's inlet temperature per
    sample [degC]; ``V`` fluid volume [m^3]; ``a_hx`` heat-exchange rate (a or
    b of eq. 11) [1/s]; ``tau`` sensor time constant [s] (0 = none).

    The returned travel X [model units] and stuck flag at each sample (before its step)
    restart the replay there exactly (the fits restart a faulty replay at its onset).
    """
    n = pc.shape[0]
    F = np.empty(n)
    Tf = np.empty(n)
    Tm = np.empty(n)
    Vs = np.empty(n)
    Xs = np.empty(n)
    Ss = np.empty(n, dtype=np.bool_)
    h = dt / nsub
    T = T0
    S = Tm0 if tau > 0.0 else T0
    st = stuck
    mu = mu0
    kk = k0
    A = stem_step(m, mu, kk, Aa, h)
    Ah = zoh_closed_form(m, mu, kk, Aa, 0.5 * h)
    ratio = Fs / Fc if Fc > 0.0 else 1.0   # friction_ratio: what a stiction change keeps
    for i in range(n):
        fo = _frac(i - k_on, ramp_n) if i >= k_on else 0.0
        c = c0
        if cause == 1:
            r = 1.0 + delta * fo / dP0
            c = c0 * math.sqrt(r) if r > 0.0 else 0.0
        F[i] = travel_flow(x1, c, X_full, code, R)
        Tf[i] = T
        Tm[i] = S
        Vs[i] = x2
        Xs[i] = x1
        Ss[i] = st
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
            u = command_between(pc[i], pc[i + 1], (s + 0.5) / nsub) if ramp else pc[i]
            nmu = mu0
            nk = k0
            cg = c0
            fc, fs = Fc, Fs
            if cause == 0:
                nmu = mu0 + delta * fm
            elif cause == 3:
                nk = k0 + delta * fm
            elif cause == 2:
                u = u + delta * fm
            elif cause == 1:
                r = 1.0 + delta * fm / dP0
                cg = c0 * math.sqrt(r) if r > 0.0 else 0.0
            elif cause == 4 and fm > 0.0:
                fc, fs = faulty_friction(Fc, Fs, ratio, delta * fm)
            if nmu != mu or nk != kk:
                mu = nmu
                kk = nk
                A = stem_step(m, mu, kk, Aa, h)
                Ah = zoh_closed_form(m, mu, kk, Aa, 0.5 * h)
            o0 = _hermite(To0, Do0, To1, Do1, dt, s / nsub)
            om = _hermite(To0, Do0, To1, Do1, dt, (s + 0.5) / nsub)
            o1 = _hermite(To0, Do0, To1, Do1, dt, (s + 1.0) / nsub)
            T, S, x1, x2, st = _substep(T, S, x1, x2, st, u, cg, A, Ah, o0, om, o1, Tin, V, a_hx,
                                        tau, h, kk, Aa, X_full, code, R, fc, fs, v_eps)
    return F, Tf, Tm, Vs, Xs, Ss


@njit(cache=True, inline="always")
def advance_period(T, S, x1, x2, st, u, u1, c0, A, Ah, To0, Do0, To1, Do1, Tin, V, a_hx, tau,
                   dt, nsub, linear, k, Aa, X_full, code, R, Fc, Fs, v_eps):
    """One sample period of valve + fluid, without fault; returns (T, S, x1, x2, st) at its end.

    The valve state (x1, x2) and stuck flag ``st`` follow the command [Pa] going in a
    straight line from ``u`` at the period's start to ``u1`` at its end (``u1 = u``: held),
    each sub-step holding its midpoint value, by exact ZOH sub-steps (``A``, ``Ah``:
    :func:`rcatool.model.actuator.stem_step` for the sub-step, ``zoh_closed_form`` for its
    half), with Karnopp dry friction when ``Fs > 0`` (``k`` [N/m],
    ``Aa`` [m^2], ``Fc``, ``Fs`` [N], ``v_eps`` [model units/s]; ``Fs = 0`` is the plain ZOH
    step, bit for bit); the flow is ``travel_flow(x1, c0, X_full, code, R)`` [m^3/s] (the
    characteristic, model notes §7; ``code = 0``: ``c0 x1``); the fluid temperature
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
        us = command_between(u, u1, wm)
        T, S, x1, x2, st = _substep(T, S, x1, x2, st, us, c0, A, Ah, o0, om, o1, Tin, V, a_hx,
                                    tau, h, k, Aa, X_full, code, R, Fc, Fs, v_eps)
    return T, S, x1, x2, st


@njit(cache=True)
def _coupled_rhs(Tp, Tu, Sp, Su, Fp, Fu, Tpi, Tui, Vp, Vu, a, b, tau):
    """eq. 11 for both fluids plus first-order sensors; returns the four rates."""
    dTp = Fp / Vp * (Tpi - Tp) + a * (Tu - Tp)
    dTu = Fu / Vu * (Tui - Tu) + b * (Tp - Tu)
    if tau > 0.0:
        return dTp, dTu, (Tp - Sp) / tau, (Tu - Su) / tau
    return dTp, dTu, dTp, dTu


#: Columns of :func:`replay_plant`'s valve table ``vpar`` (one row per valve).
VPAR_COLUMNS = ("m", "mu", "k", "Aa", "flow_gain", "X_full", "code", "R", "Fc", "Fs", "v_eps")


@njit(cache=True)
def replay_plant(vpar, dt, nsub, pc, ramp, tin, x0, T0, Vp, Vu, a, b, tau):
    """Replay both valves and both (coupled) fluid temperatures from the commands, no fault.

    The full-plant output-error model of :mod:`rcatool.engine.calibrate`: unlike
    :func:`replay_temperature` neither fluid's measured temperature is an
    input. Same integration as :mod:`rcatool.model.simulate`: per sample ``nsub``
    sub-steps, each valve advanced exactly (ZOH, command held over the
    sample; Karnopp dry friction when its ``Fs > 0``, :func:`karnopp_substep`), RK4 on
    Tp, Tu and the sensor states with the flows through each valve's characteristic
    (:func:`travel_flow`) at the sub-step's start, middle and end.

    Parameters (SI, temperatures degC): ``vpar`` (2, 11) per valve
    ``[m, mu, k, Aa, flow_gain, X_full, code, R, Fc, Fs, v_eps]`` (:data:`VPAR_COLUMNS`:
    kg, N s/m, N/m, m^2, m^3/s per unit travel, model units, characteristic code, -, N, N,
    model units/s); ``dt`` sample period [s]; ``pc`` (n, 2)
    commands [Pa] (with ``ramp`` each goes in a straight line to the next sample's over a
    period, as in :func:`replay_temperature`); ``tin`` (n, 2) inlet temperatures Tpi, Tui
    per sample;
    ``x0`` = [X1, X1', X2, X2', stuck1, stuck2] (stuck flags 0 or 1) and ``T0`` = [Tp, Tu,
    Tpm, Tum] at the first sample; ``Vp, Vu`` [m^3]; ``a, b`` heat-exchange rates of eq. 11
    [1/s]; ``tau`` sensor time constant [s] (0 = ideal sensor; keep ``dt/nsub``
    below about ``2.5 tau``, RK4's stability limit).

    Returns
    -------
    ndarray (n, 2)
        Sensor readings Tpm, Tum at the samples [degC].
    """
    n = pc.shape[0]
    out = np.empty((n, 2))
    h = dt / nsub
    A1 = stem_step(vpar[0, 0], vpar[0, 1], vpar[0, 2], vpar[0, 3], h)
    H1 = zoh_closed_form(vpar[0, 0], vpar[0, 1], vpar[0, 2], vpar[0, 3], 0.5 * h)
    A2 = stem_step(vpar[1, 0], vpar[1, 1], vpar[1, 2], vpar[1, 3], h)
    H2 = zoh_closed_form(vpar[1, 0], vpar[1, 1], vpar[1, 2], vpar[1, 3], 0.5 * h)
    g1 = vpar[0, 4]
    g2 = vpar[1, 4]
    k1v, aa1, xf1, cd1, r1, fc1, fs1, ve1 = (vpar[0, 2], vpar[0, 3], vpar[0, 5],
                                              int(vpar[0, 6]), vpar[0, 7], vpar[0, 8],
                                              vpar[0, 9], vpar[0, 10])
    k2v, aa2, xf2, cd2, r2, fc2, fs2, ve2 = (vpar[1, 2], vpar[1, 3], vpar[1, 5],
                                              int(vpar[1, 6]), vpar[1, 7], vpar[1, 8],
                                              vpar[1, 9], vpar[1, 10])
    x1, v1, x2, v2 = x0[0], x0[1], x0[2], x0[3]
    st1 = x0[4] != 0.0
    st2 = x0[5] != 0.0
    Tp, Tu, Sp, Su = T0[0], T0[1], T0[2], T0[3]
    if tau <= 0.0:
        Sp = Tp
        Su = Tu
    for i in range(n):
        out[i, 0] = Sp
        out[i, 1] = Su
        if i == n - 1:
            break
        Tpi = tin[i, 0]
        Tui = tin[i, 1]
        for s in range(nsub):
            w = (s + 0.5) / nsub
            u1 = command_between(pc[i, 0], pc[i + 1, 0], w) if ramp else pc[i, 0]
            u2 = command_between(pc[i, 1], pc[i + 1, 1], w) if ramp else pc[i, 1]
            f10 = travel_flow(x1, g1, xf1, cd1, r1)
            f20 = travel_flow(x2, g2, xf2, cd2, r2)
            nx1, nv1, st1, xm1 = karnopp_substep(x1, v1, st1, u1, fc1, fs1, k1v, aa1, A1, H1, ve1)
            nx2, nv2, st2, xm2 = karnopp_substep(x2, v2, st2, u2, fc2, fs2, k2v, aa2, A2, H2, ve2)
            f1m = travel_flow(xm1, g1, xf1, cd1, r1)
            f2m = travel_flow(xm2, g2, xf2, cd2, r2)
            f1e = travel_flow(nx1, g1, xf1, cd1, r1)
            f2e = travel_flow(nx2, g2, xf2, cd2, r2)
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
