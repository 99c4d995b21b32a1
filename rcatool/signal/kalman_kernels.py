"""Numba kernels of :mod:`rcatool.signal.derivative` (private).

Kalman filter and Rauch-Tung-Striebel smoother for a linear time-invariant
state-space model with a *scalar* measurement of the first state component::

    x[k+1] = F x[k] + w[k],   w ~ N(0, Q)
    y[k]   = x[k, 0] + v[k],  v ~ N(0, r)

Every kernel works in a 3-state layout (the 2-state model is padded with
zeros, which is exact) with hand-unrolled scalar arithmetic: generic small
matrix loops are ~30x slower in numba.

The kernels switch between an exact time-varying (TV) recursion and a
steady-state (SS) recursion with precomputed constant gains. The switch
TV -> SS is made when the predicted covariance agrees with the steady-state
(DARE) solution to a relative tolerance ``tol`` (entry ``(i, j)`` compared with
``tol * sqrt(Pss[i, i] Pss[j, j])``); a missing measurement while in SS
mode switches back to TV. Passing a steady state full of NaN disables the SS
mode (pure exact TV recursion).

Only the filtered covariances of TV samples are stored (in a growing buffer
``pbuf``, indexed by ``tvi[k] >= 0``); ``tvi[k] == -1`` means that the
filtered covariance of sample ``k`` is the steady-state one. The backward
pass needs nothing else because every smoother quantity at ``k`` is a
function of the filtered covariance at ``k``.

References: Bar-Shalom, Li, Kirubarajan (2001), *Estimation with Applications
to Tracking and Navigation*, Wiley, ch. 5 (Kalman filter, Joseph form) and
ch. 8 (smoothing); Rauch, Tung, Striebel (1965), AIAA J. 3(8), 1445-1450.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_LOG2PI = float(np.log(2.0 * np.pi))




# ---------------------------------------------------------------------------
# Scalar building blocks. All kernels work on a 3-state layout; the 2-state
# (cv) model is embedded with zero third row/column of F - I, Q, P (exact:
# every added term is an exact zero). A symmetric covariance is a 6-tuple
# (p00, p01, p02, p11, p12, p22); F is unit upper triangular with entries
# fa = F[0,1], fb = F[0,2], fc = F[1,2].
# ---------------------------------------------------------------------------

@njit(cache=True)
def _pred_cov(p, fa, fb, fc, q):
    """F P F' + Q for symmetric P (6-tuple)."""
    f00, f01, f02, f11, f12, f22 = p
    g00 = f00 + fa * f01 + fb * f02
    g01 = f01 + fa * f11 + fb * f12
    g02 = f02 + fa * f12 + fb * f22
    g11 = f11 + fc * f12
    g12 = f12 + fc * f22
    g22 = f22
    return (g00 + fa * g01 + fb * g02 + q[0],
            g01 + fc * g02 + q[1],
            g02 + q[2],
            g11 + fc * g12 + q[3],
            g12 + q[4],
            g22 + q[5])


@njit(cache=True)
def _joseph(p, r):
    """Measurement update of the covariance, H = e0', Joseph form.

    Pf = (I-KH) P (I-KH)' + r K K',  K = P H'/S, S = P00 + r; with
    M = (I-KH)P = P - K P[0,:]:  Pf = M - M[:,0] K' + r K K' (symmetrised).
    Returns (Pf, k0, k1, k2, S)."""
    p00, p01, p02, p11, p12, p22 = p
    S = p00 + r
    si = 1.0 / S
    k0 = p00 * si
    k1 = p01 * si
    k2 = p02 * si
    m00 = p00 - k0 * p00
    m01 = p01 - k0 * p01
    m02 = p02 - k0 * p02
    m10 = p01 - k1 * p00
    m11 = p11 - k1 * p01
    m12 = p12 - k1 * p02
    m20 = p02 - k2 * p00
    m21 = p12 - k2 * p01
    m22 = p22 - k2 * p02
    a00 = m00 - m00 * k0 + k0 * r * k0
    a01 = 0.5 * ((m01 - m00 * k1 + k0 * r * k1) + (m10 - m10 * k0 + k1 * r * k0))
    a02 = 0.5 * ((m02 - m00 * k2 + k0 * r * k2) + (m20 - m20 * k0 + k2 * r * k0))
    a11 = m11 - m10 * k1 + k1 * r * k1
    a12 = 0.5 * ((m12 - m10 * k2 + k1 * r * k2) + (m21 - m20 * k1 + k2 * r * k1))
    a22 = m22 - m20 * k2 + k2 * r * k2
    return (a00, a01, a02, a11, a12, a22), k0, k1, k2, S


@njit(cache=True)
def _close6(p, s, t):
    """|p - s| <= t entry-wise (False if any is NaN)."""
    return ((abs(p[0] - s[0]) <= t[0]) and (abs(p[3] - s[3]) <= t[3])
            and (abs(p[5] - s[5]) <= t[5]) and (abs(p[1] - s[1]) <= t[1])
            and (abs(p[2] - s[2]) <= t[2]) and (abs(p[4] - s[4]) <= t[4]))


@njit(cache=True)
def _sym6(P):
    """(3, 3) array -> 6-tuple (upper triangle)."""
    return (P[0, 0], P[0, 1], P[0, 2], P[1, 1], P[1, 2], P[2, 2])


@njit(cache=True)
def _tol6(s, tol):
    """Entry-wise absolute tolerance tol*sqrt(S_ii S_jj) (zero-variance
    entries, i.e. the unused third state of cv, get tolerance 0)."""
    d0 = s[0]
    d1 = s[3]
    d2 = s[5]
    return (tol * np.sqrt(d0 * d0), tol * np.sqrt(d0 * d1), tol * np.sqrt(d0 * d2),
            tol * np.sqrt(d1 * d1), tol * np.sqrt(d1 * d2), tol * np.sqrt(d2 * d2))


@njit(cache=True)
def _store6(buf, i, p):
    buf[i, 0, 0] = p[0]
    buf[i, 0, 1] = p[1]
    buf[i, 1, 0] = p[1]
    buf[i, 0, 2] = p[2]
    buf[i, 2, 0] = p[2]
    buf[i, 1, 1] = p[3]
    buf[i, 1, 2] = p[4]
    buf[i, 2, 1] = p[4]
    buf[i, 2, 2] = p[5]


@njit(cache=True)
def forward_kernel(y, miss, n, F, Q, r, x0, P0, Pp_ss, K_ss, S_ss, tol,
                   n_skip, n_upd0, store, xf, tvi, pbuf_cap):
    """Forward Kalman filter (exact TV recursion + SS recursion).

    Parameters
    ----------
    y : float64[N]          measurements (values at missing samples ignored)
    miss : bool[N]          True = no measurement (predict only)
    n : int                 number of states (2 = cv, 3 = ca)
    F, Q : float64[3, 3]    transition (unit upper triangular) and
                            process-noise covariance, 3-state layout
    r : float               measurement-noise variance
    x0, P0 : float64[3], float64[3, 3]
        prior mean/covariance of the state at sample 0 (x[0|-1], P[0|-1]).
    Pp_ss, K_ss, S_ss : steady-state prior covariance [3, 3], gain [3],
                        innovation variance (NaN: no steady state).
    tol : float             relative convergence tolerance for TV -> SS.
    n_skip : int            innovations with running update count < n_skip
                            are excluded from the log-likelihood.
    n_upd0 : int            updates already done before this chunk.
    store : bool            write xf, tvi and the covariance buffer.
    xf : float64[N, n]      output filtered means (shape (0, n) if not store)
    tvi : int32[N]          output covariance index (-1 = steady state)
    pbuf_cap : int          initial capacity of the covariance buffer.

    Returns
    -------
    xp : float64[3], Pp : float64[3, 3]
        prior mean/covariance for the sample after the chunk
    loglik : float          innovation log-likelihood of this chunk
    n_upd : int             total update count (n_upd0 + updates here)
    pbuf : float64[M, 3, 3] filtered covariances of the TV samples
    n_tv : int              M
    """
    N = y.shape[0]
    fa = F[0, 1]
    fb = F[0, 2]
    fc = F[1, 2]
    q6 = _sym6(Q)
    s6 = _sym6(Pp_ss)
    t6 = _tol6(s6, tol)
    P = _sym6(P0)
    x0_ = x0[0]
    x1_ = x0[1]
    x2_ = x0[2]
    xp = np.empty(3)
    if store:
        pbuf = np.empty((max(pbuf_cap, 1), 3, 3))
    else:
        pbuf = np.empty((1, 3, 3))
    n_tv = 0
    sprod = 1.0
    ll_log = 0.0
    ll_q = 0.0
    ll_n = 0
    ss_sum = 0.0
    ss_cnt = 0
    n_upd = n_upd0
    ss = _close6(P, s6, t6)
    if ss:
        P = s6
    k = 0
    while k < N:
        if ss:
            xp[0] = x0_
            xp[1] = x1_
            xp[2] = x2_
            k, n_upd, a, c = _ss_forward(y, miss, k, n, fa, fb, fc, K_ss, xp,
                                         n_upd, n_skip, store, xf, tvi)
            x0_ = xp[0]
            x1_ = xp[1]
            x2_ = xp[2]
            ss_sum += a
            ss_cnt += c
            if k >= N:
                break
            ss = False          # missing sample: leave the steady state
            P = s6
        # ---- exact time-varying step at sample k ----
        if miss[k]:
            Pf = P
            a0 = x0_
            a1 = x1_
            a2 = x2_
        else:
            Pf, k0, k1, k2, S = _joseph(P, r)
            v = y[k] - x0_
            a0 = x0_ + k0 * v
            a1 = x1_ + k1 * v
            a2 = x2_ + k2 * v
            if n_upd >= n_skip:
                # log S accumulated as a product (one log per ~1e150 range)
                sprod *= S
                ll_q += v * v / S
                ll_n += 1
                if not (1e-150 < sprod < 1e150):
                    ll_log += np.log(sprod)
                    sprod = 1.0
            n_upd += 1
        if store:
            xf[k, 0] = a0
            xf[k, 1] = a1
            if n == 3:
                xf[k, 2] = a2
            if n_tv >= pbuf.shape[0]:
                nb = np.empty((2 * pbuf.shape[0], 3, 3))
                nb[:n_tv] = pbuf[:n_tv]
                pbuf = nb
            _store6(pbuf, n_tv, Pf)
            tvi[k] = n_tv
            n_tv += 1
        x0_ = a0 + fa * a1 + fb * a2
        x1_ = a1 + fc * a2
        x2_ = a2
        P = _pred_cov(Pf, fa, fb, fc, q6)
        if _close6(P, s6, t6):
            ss = True
            P = s6
        k += 1
    ll = -0.5 * (ll_n * _LOG2PI + ll_log + np.log(sprod) + ll_q)
    if ss_cnt > 0:
        ll += -0.5 * (ss_cnt * (_LOG2PI + np.log(S_ss)) + ss_sum / S_ss)
    xp[0] = x0_
    xp[1] = x1_
    xp[2] = x2_
    Pout = np.empty((1, 3, 3))
    _store6(Pout, 0, P)
    return xp, Pout[0], ll, n_upd, pbuf[:n_tv], n_tv


@njit(cache=True)
def _ss_forward(y, miss, k, n, fa, fb, fc, K_ss, xp, n_upd, n_skip, store, xf, tvi):
    """Steady-state forward recursion from sample k up to the next missing
    sample (or the end); xp (prior mean) is updated in place.
    Returns (k, n_upd, sum of v^2, number of v^2 terms)."""
    N = y.shape[0]
    ssum = 0.0
    cnt = 0
    k0 = K_ss[0]
    k1 = K_ss[1]
    k2 = K_ss[2]
    p0 = xp[0]
    p1 = xp[1]
    p2 = xp[2]
    if n == 2:
        while k < N and not miss[k]:
            v = y[k] - p0
            if n_upd >= n_skip:
                ssum += v * v
                cnt += 1
            n_upd += 1
            a0 = p0 + k0 * v
            a1 = p1 + k1 * v
            if store:
                xf[k, 0] = a0
                xf[k, 1] = a1
                tvi[k] = -1
            p0 = a0 + fa * a1
            p1 = a1
            k += 1
    else:
        while k < N and not miss[k]:
            v = y[k] - p0
            if n_upd >= n_skip:
                ssum += v * v
                cnt += 1
            n_upd += 1
            a0 = p0 + k0 * v
            a1 = p1 + k1 * v
            a2 = p2 + k2 * v
            if store:
                xf[k, 0] = a0
                xf[k, 1] = a1
                xf[k, 2] = a2
                tvi[k] = -1
            p0 = a0 + fa * a1 + fb * a2
            p1 = a1 + fc * a2
            p2 = a2
            k += 1
    xp[0] = p0
    xp[1] = p1
    xp[2] = p2
    return k, n_upd, ssum, cnt


@njit(cache=True)
def _rts_gain(pf, pp, fa, fb, fc, n):
    """RTS gain C = Pf F' Pp^{-1} (3x3 as a 9-tuple, row major), by
    Cholesky of Pp: C' = Pp^{-1} (F Pf). For n == 2 the third state is
    unused (zero rows/columns) and excluded from the solve."""
    f00, f01, f02, f11, f12, f22 = pf
    # G = F Pf (full)
    g00 = f00 + fa * f01 + fb * f02
    g01 = f01 + fa * f11 + fb * f12
    g02 = f02 + fa * f12 + fb * f22
    g10 = f01 + fc * f02
    g11 = f11 + fc * f12
    g12 = f12 + fc * f22
    g20 = f02
    g21 = f12
    g22 = f22
    p00, p01, p02, p11, p12, p22 = pp
    tiny = 1e-300
    d = p00
    l00 = np.sqrt(d if d > tiny else tiny)
    l10 = p01 / l00
    l20 = p02 / l00
    d = p11 - l10 * l10
    l11 = np.sqrt(d if d > tiny else tiny)
    l21 = (p12 - l20 * l10) / l11
    if n == 3:
        d = p22 - l20 * l20 - l21 * l21
        l22 = np.sqrt(d if d > tiny else tiny)
    else:
        l22 = 1.0
    # column c of X = Pp^{-1} G: forward then back substitution
    z0 = g00 / l00
    z1 = (g10 - l10 * z0) / l11
    z2 = (g20 - l20 * z0 - l21 * z1) / l22
    x20 = z2 / l22
    x10 = (z1 - l21 * x20) / l11
    x00 = (z0 - l10 * x10 - l20 * x20) / l00
    z0 = g01 / l00
    z1 = (g11 - l10 * z0) / l11
    z2 = (g21 - l20 * z0 - l21 * z1) / l22
    x21 = z2 / l22
    x11 = (z1 - l21 * x21) / l11
    x01 = (z0 - l10 * x11 - l20 * x21) / l00
    z0 = g02 / l00
    z1 = (g12 - l10 * z0) / l11
    z2 = (g22 - l20 * z0 - l21 * z1) / l22
    x22 = z2 / l22
    x12 = (z1 - l21 * x22) / l11
    x02 = (z0 - l10 * x12 - l20 * x22) / l00
    # C = X'
    return (x00, x10, x20, x01, x11, x21, x02, x12, x22)


@njit(cache=True)
def _rts_cov(pf, ps, pp, c):
    """Ps_new = Pf + C (Ps - Pp) C' (symmetric, 6-tuple)."""
    d00 = ps[0] - pp[0]
    d01 = ps[1] - pp[1]
    d02 = ps[2] - pp[2]
    d11 = ps[3] - pp[3]
    d12 = ps[4] - pp[4]
    d22 = ps[5] - pp[5]
    c00, c01, c02, c10, c11, c12, c20, c21, c22 = c
    # E = C D
    e00 = c00 * d00 + c01 * d01 + c02 * d02
    e01 = c00 * d01 + c01 * d11 + c02 * d12
    e02 = c00 * d02 + c01 * d12 + c02 * d22
    e10 = c10 * d00 + c11 * d01 + c12 * d02
    e11 = c10 * d01 + c11 * d11 + c12 * d12
    e12 = c10 * d02 + c11 * d12 + c12 * d22
    e20 = c20 * d00 + c21 * d01 + c22 * d02
    e21 = c20 * d01 + c21 * d11 + c22 * d12
    e22 = c20 * d02 + c21 * d12 + c22 * d22
    return (pf[0] + (e00 * c00 + e01 * c01 + e02 * c02),
            pf[1] + (e00 * c10 + e01 * c11 + e02 * c12),
            pf[2] + (e00 * c20 + e01 * c21 + e02 * c22),
            pf[3] + (e10 * c10 + e11 * c11 + e12 * c12),
            pf[4] + (e10 * c20 + e11 * c21 + e12 * c22),
            pf[5] + (e20 * c20 + e21 * c21 + e22 * c22))


@njit(cache=True)
def _ss_backward(xs, tvi, k, n, fa, fb, fc, C, Ps_ss, pdiag):
    """Steady-state backward recursion (constant gain C [3, 3], constant
    smoothed covariance) from sample k down to the first TV sample.
    Returns the new k."""
    c00 = C[0, 0]
    c01 = C[0, 1]
    c10 = C[1, 0]
    c11 = C[1, 1]
    d0 = Ps_ss[0, 0]
    d1 = Ps_ss[1, 1]
    s0 = xs[k + 1, 0]
    s1 = xs[k + 1, 1]
    if n == 2:
        while k >= 0 and tvi[k] < 0:
            a0 = xs[k, 0]
            a1 = xs[k, 1]
            e0 = s0 - (a0 + fa * a1)
            e1 = s1 - a1
            s0 = a0 + (c00 * e0 + c01 * e1)
            s1 = a1 + (c10 * e0 + c11 * e1)
            xs[k, 0] = s0
            xs[k, 1] = s1
            pdiag[k, 0] = d0
            pdiag[k, 1] = d1
            k -= 1
    else:
        c02 = C[0, 2]
        c12 = C[1, 2]
        c20 = C[2, 0]
        c21 = C[2, 1]
        c22 = C[2, 2]
        d2 = Ps_ss[2, 2]
        s2 = xs[k + 1, 2]
        while k >= 0 and tvi[k] < 0:
            a0 = xs[k, 0]
            a1 = xs[k, 1]
            a2 = xs[k, 2]
            e0 = s0 - (a0 + fa * a1 + fb * a2)
            e1 = s1 - (a1 + fc * a2)
            e2 = s2 - a2
            s0 = a0 + (c00 * e0 + c01 * e1 + c02 * e2)
            s1 = a1 + (c10 * e0 + c11 * e1 + c12 * e2)
            s2 = a2 + (c20 * e0 + c21 * e1 + c22 * e2)
            xs[k, 0] = s0
            xs[k, 1] = s1
            xs[k, 2] = s2
            pdiag[k, 0] = d0
            pdiag[k, 1] = d1
            pdiag[k, 2] = d2
            k -= 1
    return k


@njit(cache=True)
def backward_kernel(xs, tvi, pbuf, n, F, Q, Pf_ss, Pp_ss, C_ss, Ps_ss, tol,
                    Ps_last, pdiag):
    """Rauch-Tung-Striebel backward pass, in place on ``xs``.

    On entry ``xs`` [N, n] holds the filtered means x[k|k]; on exit the
    smoothed means x[k|N-1]::

        P[k+1|k] = F P[k|k] F' + Q
        C[k]     = P[k|k] F' P[k+1|k]^{-1}
        x[k|N]   = x[k|k] + C[k] (x[k+1|N] - F x[k|k])
        P[k|N]   = P[k|k] + C[k] (P[k+1|N] - P[k+1|k]) C[k]'

    Where P[k|k] is the steady-state filtered covariance (``tvi[k] == -1``)
    the gain is the constant ``C_ss``; once P[k+1|N] has converged to the
    steady-state smoothed covariance ``Ps_ss`` (same relative tolerance as
    the forward pass) it is kept constant. All matrices in the 3-state
    layout. ``pdiag[k, :n]`` receives diag P[k|N]; ``Ps_last`` is
    P[N-1|N-1]. Returns the smoothed covariance P[0|N] [3, 3].
    """
    N = xs.shape[0]
    fa = F[0, 1]
    fb = F[0, 2]
    fc = F[1, 2]
    q6 = _sym6(Q)
    pf_ss = _sym6(Pf_ss)
    pp_ss = _sym6(Pp_ss)
    ps_ss = _sym6(Ps_ss)
    c_ss = (C_ss[0, 0], C_ss[0, 1], C_ss[0, 2], C_ss[1, 0], C_ss[1, 1],
            C_ss[1, 2], C_ss[2, 0], C_ss[2, 1], C_ss[2, 2])
    t6 = _tol6(ps_ss, tol)
    Ps = _sym6(Ps_last)
    pdiag[N - 1, 0] = Ps[0]
    pdiag[N - 1, 1] = Ps[3]
    if n == 3:
        pdiag[N - 1, 2] = Ps[5]
    bss = False
    k = N - 2
    while k >= 0:
        if bss:
            k = _ss_backward(xs, tvi, k, n, fa, fb, fc, C_ss, Ps_ss, pdiag)
            bss = False
            if k < 0:
                break
            Ps = ps_ss
        j = tvi[k]
        if j < 0:
            c = c_ss
            pp = pp_ss
            pf = pf_ss
        else:
            pf = _sym6(pbuf[j])
            pp = _pred_cov(pf, fa, fb, fc, q6)
            c = _rts_gain(pf, pp, fa, fb, fc, n)
        c00, c01, c02, c10, c11, c12, c20, c21, c22 = c
        a0 = xs[k, 0]
        a1 = xs[k, 1]
        a2 = xs[k, 2] if n == 3 else 0.0
        s0 = xs[k + 1, 0]
        s1 = xs[k + 1, 1]
        s2 = xs[k + 1, 2] if n == 3 else 0.0
        e0 = s0 - (a0 + fa * a1 + fb * a2)
        e1 = s1 - (a1 + fc * a2)
        e2 = s2 - a2
        xs[k, 0] = a0 + (c00 * e0 + c01 * e1 + c02 * e2)
        xs[k, 1] = a1 + (c10 * e0 + c11 * e1 + c12 * e2)
        if n == 3:
            xs[k, 2] = a2 + (c20 * e0 + c21 * e1 + c22 * e2)
        Ps = _rts_cov(pf, Ps, pp, c)
        if j < 0 and _close6(Ps, ps_ss, t6):
            bss = True
            Ps = ps_ss
        pdiag[k, 0] = Ps[0]
        pdiag[k, 1] = Ps[3]
        if n == 3:
            pdiag[k, 2] = Ps[5]
        k -= 1
    out = np.empty((1, 3, 3))
    _store6(out, 0, Ps)
    return out[0]


@njit(cache=True)
def _maxrel6(a, b, s):
    """max_ij |a_ij - b_ij| / sqrt(s_ii s_jj) over the used entries."""
    d0 = s[0]
    d1 = s[3]
    d2 = s[5]
    sc = (d0, np.sqrt(d0 * d1), np.sqrt(d0 * d2), d1, np.sqrt(d1 * d2), d2)
    m = 0.0
    for i in range(6):
        if sc[i] > 0.0:
            e = abs(a[i] - b[i]) / sc[i]
            if not e <= m:          # also catches NaN
                m = e
    return m


@njit(cache=True)
def steady_state_kernel(n, F, Q, r, Pp0, Ps0, maxit):
    """Polish the steady state so that it is the fixed point of *these*
    kernels' floating-point recursions.

    Starting from the DARE / Stein solutions ``Pp0`` / ``Ps0`` [3, 3] the
    Riccati map P <- F J(P) F' + Q (J = Joseph update) and then the RTS
    covariance map Ps <- Pf + C (Ps - Pp) C' are iterated until the maximum
    relative change (entry (i, j) scaled by sqrt(P_ii P_jj)) stops
    decreasing at the rounding level (<= 1e-15, or no new minimum for 50
    iterations), at most ``maxit`` iterations each. Both maps contract
    with the squared closed-loop spectral radius, so starting from an
    accurate solver result this takes few iterations, and at worst
    ``maxit``.

    Returns (Pp, Pf, K[3], S, C[3, 3], Ps, dPp, dPs) with dPp, dPs the final
    relative changes.
    """
    fa = F[0, 1]
    fb = F[0, 2]
    fc = F[1, 2]
    q6 = _sym6(Q)
    P = _sym6(Pp0)
    best = np.inf
    since = 0
    dpp = np.inf
    for it in range(maxit):
        Pf, k0, k1, k2, S = _joseph(P, r)
        Pn = _pred_cov(Pf, fa, fb, fc, q6)
        dpp = _maxrel6(Pn, P, Pn)
        P = Pn
        if dpp < best:
            best = dpp
            since = 0
        else:
            since += 1
        if dpp <= 1e-15 or since >= 50 or not np.isfinite(dpp):
            break
    Pf, k0, k1, k2, S = _joseph(P, r)
    pp = _pred_cov(Pf, fa, fb, fc, q6)
    c = _rts_gain(Pf, pp, fa, fb, fc, n)
    Ps = _sym6(Ps0)
    best = np.inf
    since = 0
    dps = np.inf
    for it in range(maxit):
        Pn = _rts_cov(Pf, Ps, pp, c)
        dps = _maxrel6(Pn, Ps, Pn)
        Ps = Pn
        if dps < best:
            best = dps
            since = 0
        else:
            since += 1
        if dps <= 1e-15 or since >= 50 or not np.isfinite(dps):
            break
    out = np.empty((4, 3, 3))
    _store6(out, 0, P)
    _store6(out, 1, Pf)
    _store6(out, 2, Ps)
    for i in range(3):
        for j in range(3):
            out[3, i, j] = c[3 * i + j]
    K = np.array([k0, k1, k2])
    return out[0], out[1], K, S, out[3], out[2], dpp, dps


@njit(cache=True)
def valid_range(y, miss):
    """(min, max, count) of y over the samples with miss False."""
    lo = np.inf
    hi = -np.inf
    cnt = 0
    for k in range(y.shape[0]):
        if not miss[k]:
            v = y[k]
            if v < lo:
                lo = v
            if v > hi:
                hi = v
            cnt += 1
    return lo, hi, cnt
