"""Chunkable per-sample kernels of the streaming diagnosis (numba, GIL released).

Every kernel takes its complete state as arrays and updates them in place, so
a record processed in chunks of any size gives the same numbers as one call
over the whole record (the equivalence :mod:`rcatool.engine.engine` relies on).

``valve_chunk`` runs one valve's detection chain sample by sample:

* detection observer (eq. 14 of Zhang et al. 2017): ``x[n+1] = Ad x[n] + Bd pc[n]
  + L (F~[n] - F^[n])``, with ``F^ = f_c(x1)`` the flow through the valve's
  characteristic (``travel_flow(x1, c0, X_full, code, R)``, model notes §7; ``c0 x1``
  for the linear valve) and L designed on the characteristic's local slope at the
  operating point (:func:`rcatool.diagnosis.observers.design_observer`);
* matched flow: the fluid heat balance (eq. 11, one row) integrated over each
  period with the valve reset to the observer's state (exact ZOH sub-steps of the
  command, held or ramping to the next sample: :func:`rcatool.model.replay.command_ramps`,
  RK4 on the temperature and sensor), read through the same steady-state
  Kalman filter, sensor inverse and inversion ``F = V (dT - a_hx (T_o - T)) /
  (T_in - T)`` as the log (model.md sec. 5); residual ``e = F~ - F_matched``
  [m^3/s]. The observer and this matched replay are frictionless even on a valve with
  dry friction: they are a detector, and what their residual raises is judged by the
  decision rule, whose output-error replays model the dry friction
  (:mod:`rcatool.model.replay`). The cost: with a dead band beyond a healthy valve's
  the flow residual fires at many command moves (measured with 3 % under +-10 % steps),
  and each alarm takes a fit to dismiss;
* output-error replay: the valve model run open loop from the commands and the
  same heat balance, with the characteristic and, when the valve has it, the Karnopp
  dry friction (stuck flag carried in the state); residual ``e_T = T_measured -
  T_replay`` [K];
* the replayed reading's sensitivity to the inlet temperature ``s = dT_replay /
  dT_in`` [K/K]: the balance is linear in ``T_in`` for a given flow, so ``s`` obeys
  ``s' = F/V (1 - s) - a_hx s`` (and the sensor's first-order lag), integrated
  exactly over each period with the period's mean open-loop flow (what an
  unlogged inlet's offset ``d`` adds to ``e_T`` is ``d s``: :mod:`rcatool.signal.drift`);
* (``drift_chunk``) slow-drift tracking of both residuals: minus the running
  median of the last ``nb`` 1-s block means (blocks completed before the sample).

The other fluid's temperature is linearly interpolated within a period (its
readings at both ends), so a sample's outputs need no later sample.
"""

from __future__ import annotations


import math

import numpy as np

from rcatool.jit import njit
from rcatool.model.actuator import stem_step, travel_flow, zoh_closed_form
from rcatool.model.replay import advance_period

# layout of the parameter vector P of valve_chunk
P_M, P_MU, P_K, P_AA, P_C0, P_PCOFF = 0, 1, 2, 3, 4, 5
P_AD = 6          # Ad00 Ad01 Ad10 Ad11
P_BD = 10         # Bd0 Bd1
P_L = 12          # L0 L1
P_V, P_AHX, P_TAU, P_DT, P_NSUB = 14, 15, 16, 17, 18
P_KF_ORDER = 19   # 2 or 3
P_KF_F = 20       # 9 entries, row-major 3x3
P_KF_K = 29       # 3 entries
P_XFULL, P_CODE, P_R = 32, 33, 34   # characteristic: full travel, kernel code, rangeability
P_FC, P_FS, P_VEPS = 35, 36, 37     # dry friction of the open-loop replay (Fs = 0: none)
P_RAMP = 38       # 1: the replays' command ramps between samples (replay.command_ramps)
P_SIZE = 39

# layout of the state vector S
S_X1, S_X2 = 0, 1                 # observer
S_MT, S_MS = 2, 3                 # matched replay: fluid, sensor [degC]
S_KF = 4                          # matched Kalman state (3)
S_OX1, S_OX2, S_OT, S_OS = 7, 8, 9, 10   # open-loop replay: valve, fluid, sensor
S_PREV_PC, S_PREV_TO, S_PREV_TIN, S_PREV_X1, S_PREV_X2, S_HAVE = 11, 12, 13, 14, 15, 16
S_SENS, S_SENSM = 17, 18          # inlet sensitivity of the open-loop replay: fluid, sensor [K/K]
S_OSTUCK = 19                     # open-loop replay's stuck flag (dry friction), 0 or 1
S_SIZE = 20

# drift tracker meta columns: [samples in block, ring position, values in ring, level]
D_COUNT, D_POS, D_FILL, D_LEVEL = 0, 1, 2, 3


@njit(cache=True)
def drift_chunk(x, out, blk, ring, srt, meta, block_n, nb):
    """``out[i] = x[i] - level``: the running median of the last ``nb`` block means.

    Blocks of ``block_n`` samples (NaN samples ignored); the level known at
    sample i is that of the blocks completed before it (NaN until one is). The
    median over the blocks keeps the level robust to a spike (it moves one block
    mean); block means instead of block medians halve the cost (measured: 24 to
    ~50 M samples/s). ``blk`` holds the open block's values (length >= block_n),
    ``ring`` the last block means in arrival order, ``srt`` the same sorted,
    ``meta`` = [samples in block, ring position, values in ring, level]; all
    updated in place.
    """
    level = meta[D_LEVEL]
    c = int(meta[D_COUNT])
    pos = int(meta[D_POS])
    fill = int(meta[D_FILL])
    for i in range(x.shape[0]):
        v = x[i]
        out[i] = v - level
        blk[c] = v
        c += 1
        if c < block_n:
            continue
        c = 0
        m = 0
        tot = 0.0
        for q in range(block_n):
            w = blk[q]
            if w == w:
                tot += w
                m += 1
        if m == 0:
            continue
        med = tot / m
        if fill == nb:
            # replace the oldest value in the sorted window: find it by bisection,
            # then shift the values between it and the new one's place by one
            old = ring[pos]
            lo_, hi_ = 0, fill - 1
            while lo_ < hi_:
                mid = (lo_ + hi_) // 2
                if srt[mid] < old:
                    lo_ = mid + 1
                else:
                    hi_ = mid
            j = lo_
            if med >= old:
                while j < fill - 1 and srt[j + 1] < med:
                    srt[j] = srt[j + 1]
                    j += 1
            else:
                while j > 0 and srt[j - 1] > med:
                    srt[j] = srt[j - 1]
                    j -= 1
            srt[j] = med
        else:
            j = fill
            while j > 0 and srt[j - 1] > med:
                srt[j] = srt[j - 1]
                j -= 1
            srt[j] = med
            fill += 1
        ring[pos] = med
        pos = (pos + 1) % nb
        if fill % 2 == 1:
            level = srt[fill // 2]
        else:
            level = 0.5 * (srt[fill // 2 - 1] + srt[fill // 2])
    meta[D_LEVEL] = level
    meta[D_COUNT] = c
    meta[D_POS] = pos
    meta[D_FILL] = fill


@njit(cache=True)
def valve_chunk(P, S, pc, Fc, Tmeas, To, Toc, Tin, out_e, out_eTraw, out_X, out_Fh,
                out_sens):
    """One valve's detection chain over a chunk (see module doc); state updated in place.

    P: parameters (layout P_*: valve ``m, mu, k, Aa``, flow gain ``c0``, command offset,
    observer ``Ad, Bd, L``, fluid ``V, a_hx, tau``, ``dt``, ``nsub``, the Kalman model, the
    characteristic ``X_full, code, R``, the dry friction ``Fc, Fs, v_eps`` and the command's
    path between samples, held or a ramp, for both replays); S: state
    (layout S_*). Inputs per sample: ``pc`` command
    [Pa], ``Fc`` causal reconstructed flow [m^3/s] (NaN = unavailable),
    ``Tmeas`` raw reading of this fluid [degC], ``To`` other fluid's
    temperature [degC] (raw reading, gaps filled), ``Toc`` its causal estimate
    [degC], ``Tin`` this fluid's inlet temperature [degC]. Outputs per sample:
    ``e`` [m^3/s] and ``e_T`` [K] (before drift tracking, see :func:`drift_chunk`),
    observer state X [model units, 1/s], F^ [m^3/s], inlet sensitivity ``s`` [K/K].
    """
    n = pc.shape[0]
    m, mu, kk, Aa, c0, pcoff = P[P_M], P[P_MU], P[P_K], P[P_AA], P[P_C0], P[P_PCOFF]
    V, a_hx, tau, dt = P[P_V], P[P_AHX], P[P_TAU], P[P_DT]
    nsub = int(P[P_NSUB])
    h = dt / nsub
    A = stem_step(m, mu, kk, Aa, h)
    Ah = zoh_closed_form(m, mu, kk, Aa, 0.5 * h)
    order = int(P[P_KF_ORDER])
    Fk = P[P_KF_F:P_KF_F + 9]
    Kk = P[P_KF_K:P_KF_K + 3]
    x1, x2 = S[S_X1], S[S_X2]
    mT, mS = S[S_MT], S[S_MS]
    k0, k1, k2 = S[S_KF], S[S_KF + 1], S[S_KF + 2]
    ox1, ox2, oT, oS = S[S_OX1], S[S_OX2], S[S_OT], S[S_OS]
    have = S[S_HAVE] > 0.5
    ppc, pTo, pTin, px1, px2 = S[S_PREV_PC], S[S_PREV_TO], S[S_PREV_TIN], S[S_PREV_X1], S[S_PREV_X2]
    sens, sensm = S[S_SENS], S[S_SENSM]
    lag = math.exp(-dt / tau) if tau > 0.0 else 0.0
    X_full, code, R = P[P_XFULL], int(P[P_CODE]), P[P_R]
    Fcf, Fsf, veps = P[P_FC], P[P_FS], P[P_VEPS]
    ost = S[S_OSTUCK] != 0.0
    ramp = P[P_RAMP] != 0.0
    for i in range(n):
        to_i = To[i]
        if have:
            ox1_prev = ox1
            # the matched and the open-loop replay over the last period; one sub-step
            # (the default kernel step at 10 Hz) is passed as a literal, so that the
            # sub-step fractions and length are compile-time constants: the same
            # numbers (x/1, 0.5/1 are exact), ~20 % less time for the whole kernel
            # (the matched replay is frictionless, Fs = 0: module doc)
            # the command at the period's end: held, or the next sample's (a ramp)
            u1 = pc[i] if ramp else ppc
            if nsub == 1:
                mT, mS, _a, _b, _c = advance_period(mT, mS, px1, px2, False, ppc, u1, c0, A,
                                                    Ah, pTo, 0.0, to_i, 0.0, pTin, V, a_hx, tau,
                                                    dt, 1, True, kk, Aa, X_full, code, R, 0.0,
                                                    0.0, veps)
                oT, oS, ox1, ox2, ost = advance_period(oT, oS, ox1, ox2, ost, ppc + pcoff,
                                                       u1 + pcoff, c0, A, Ah, pTo, 0.0, to_i,
                                                       0.0, pTin, V, a_hx, tau, dt, 1, True, kk,
                                                       Aa, X_full, code, R, Fcf, Fsf, veps)
            else:
                mT, mS, _a, _b, _c = advance_period(mT, mS, px1, px2, False, ppc, u1, c0, A,
                                                    Ah, pTo, 0.0, to_i, 0.0, pTin, V, a_hx, tau,
                                                    dt, nsub, True, kk, Aa, X_full, code, R,
                                                    0.0, 0.0, veps)
                oT, oS, ox1, ox2, ost = advance_period(oT, oS, ox1, ox2, ost, ppc + pcoff,
                                                       u1 + pcoff, c0, A, Ah, pTo, 0.0, to_i,
                                                       0.0, pTin, V, a_hx, tau, dt, nsub, True,
                                                       kk, Aa, X_full, code, R, Fcf, Fsf, veps)
            # inlet sensitivity over the period: exact for the period's mean flow (through
            # the characteristic at the mean travel)
            g = travel_flow(0.5 * (ox1_prev + ox1), c0, X_full, code, R) / V
            rate = g + a_hx
            if rate > 0.0:
                s_inf = g / rate
                sens = s_inf + (sens - s_inf) * math.exp(-rate * dt)
            sensm = sensm + (1.0 - lag) * (sens - sensm) if tau > 0.0 else sens
            # matched Kalman filter: predict, update with the steady-state gain
            if order == 3:
                p0 = Fk[0] * k0 + Fk[1] * k1 + Fk[2] * k2
                p1 = Fk[4] * k1 + Fk[5] * k2
                p2 = Fk[8] * k2
            else:
                p0 = Fk[0] * k0 + Fk[1] * k1
                p1 = Fk[4] * k1
                p2 = 0.0
            nu = mS - p0
            k0 = p0 + Kk[0] * nu
            k1 = p1 + Kk[1] * nu
            k2 = p2 + Kk[2] * nu
        Fh = travel_flow(x1, c0, X_full, code, R)
        out_Fh[i] = Fh
        out_X[i, 0] = x1
        out_X[i, 1] = x2
        # matched flow through the sensor inverse and the inversion
        Th = k0 + tau * k1
        dTh = k1 + tau * k2
        Fm = V * (dTh - a_hx * (Toc[i] - Th)) / (Tin[i] - Th)
        out_e[i] = Fc[i] - Fm
        out_eTraw[i] = Tmeas[i] - oS
        out_sens[i] = sensm
        # observer update
        ee = Fc[i] - Fh
        if not (ee == ee):
            ee = 0.0
        u = pc[i] + pcoff
        n1 = P[P_AD] * x1 + P[P_AD + 1] * x2 + P[P_BD] * u + P[P_L] * ee
        n2 = P[P_AD + 2] * x1 + P[P_AD + 3] * x2 + P[P_BD + 1] * u + P[P_L + 1] * ee
        ppc, pTo, pTin, px1, px2 = pc[i], to_i, Tin[i], x1, x2
        x1 = n1
        x2 = n2
        have = True
    S[S_X1], S[S_X2] = x1, x2
    S[S_MT], S[S_MS] = mT, mS
    S[S_KF], S[S_KF + 1], S[S_KF + 2] = k0, k1, k2
    S[S_OX1], S[S_OX2], S[S_OT], S[S_OS] = ox1, ox2, oT, oS
    S[S_PREV_PC], S[S_PREV_TO], S[S_PREV_TIN], S[S_PREV_X1], S[S_PREV_X2] = ppc, pTo, pTin, px1, px2
    S[S_HAVE] = 1.0 if have else 0.0
    S[S_SENS], S[S_SENSM] = sens, sensm
    S[S_OSTUCK] = 1.0 if ost else 0.0


@njit(cache=True)
def reconstruct_chunk(Tp, Tu, dTp, dTu, Tpi, Tui, Vp, Vu, a, b, min_drive, fp_max, fu_max,
                      Fp, Fu):
    """:func:`rcatool.model.process.reconstruct_flows` in one pass (same flags), into Fp, Fu.

    ``Fp~ = Vp (dTp - a (Tu - Tp)) / (Tpi - Tp)``, ``Fu~ = Vu (dTu - b (Tp - Tu)) /
    (Tui - Tu)`` (eq. 11 inverted, model.md sec. 5) [m^3/s]; NaN where the drive
    |T_in - T| is below ``min_drive`` [K], the flow is not finite, above its
    bound or below -5 % of it.
    """
    for i in range(Tp.shape[0]):
        dp = Tpi[i] - Tp[i]
        du = Tui[i] - Tu[i]
        f = Vp * (dTp[i] - a * (Tu[i] - Tp[i])) / dp if abs(dp) >= min_drive else np.nan
        Fp[i] = f if (f == f and f <= fp_max and f >= -0.05 * fp_max) else np.nan
        g = Vu * (dTu[i] - b * (Tp[i] - Tu[i])) / du if abs(du) >= min_drive else np.nan
        Fu[i] = g if (g == g and g <= fu_max and g >= -0.05 * fu_max) else np.nan
