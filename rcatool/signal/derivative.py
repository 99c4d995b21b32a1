r"""Kalman-filter/RTS-smoother estimation of a signal and its time derivatives.

The logged temperatures are modelled as samples of a kinematic random process
observed in white noise (Bar-Shalom, Li, Kirubarajan 2001, *Estimation with
Applications to Tracking and Navigation*, Wiley, sec. 6.2 "continuous white
noise" kinematic models):

``"cv"`` (constant velocity, white-noise acceleration), state
:math:`x = [y, \dot y]`, :math:`\ddot y = w(t)`, :math:`E[w(t)w(s)] = q\,\delta(t-s)`:

.. math::

    F = \begin{bmatrix}1 & \Delta\\ 0 & 1\end{bmatrix},\qquad
    Q = q\begin{bmatrix}\Delta^3/3 & \Delta^2/2\\ \Delta^2/2 & \Delta\end{bmatrix}

with :math:`q` in [unit^2/s^3];

``"ca"`` (constant acceleration, white-noise jerk), state
:math:`x = [y, \dot y, \ddot y]`, :math:`\dddot y = w(t)`:

.. math::

    F = \begin{bmatrix}1 & \Delta & \Delta^2/2\\ 0 & 1 & \Delta\\ 0&0&1\end{bmatrix},\qquad
    Q = q\begin{bmatrix}\Delta^5/20 & \Delta^4/8 & \Delta^3/6\\
                        \Delta^4/8 & \Delta^3/3 & \Delta^2/2\\
                        \Delta^3/6 & \Delta^2/2 & \Delta\end{bmatrix}

with :math:`q` in [unit^2/s^5]. Both are the *exact* discretisations at the
sample period :math:`\Delta` [s]. The measurement is
:math:`y_k = x_{k,0} + v_k`, :math:`v_k \sim N(0, r)`, :math:`r` in [unit^2].

Algorithm: forward Kalman filter (Joseph-form covariance update) followed by
the Rauch-Tung-Striebel smoother (Rauch, Tung, Striebel 1965, "Maximum
likelihood estimates of linear dynamic systems", AIAA J. 3(8)). Because the
model is time invariant, the covariances converge; the kernels
(:mod:`rcatool.signal.kalman_kernels`) run the exact time-varying recursion over the
start-up transient (and after every missing sample) and switch to the
constant steady-state gains (discrete algebraic Riccati equation, solved by
structured doubling with :func:`scipy.linalg.solve_discrete_are` as the
fallback, polished to the fixed point of the
kernels' own recursion) once the predicted covariance agrees with the
steady-state one to a relative tolerance of :data:`CONVERGENCE_TOL` (1e-13),
loosened to the rounding level ``64 eps / (1 - rho^2)`` of the recursion
when its closed-loop spectral radius rho is close to 1 (the exact
time-varying recursion cannot be more accurate than that). The backward pass
likewise uses the constant RTS gain wherever the forward covariance is the
steady one, and a constant smoothed covariance once it has converged. The
switch changes the estimates by less than 1e-11 of the signal scale (tested).

Noise variance :math:`r` comes from a robust (median-based) scale of the
high-order differences of the data (:func:`estimate_noise_variance`); the
process-noise density :math:`q` maximises the prediction-error
(innovation) log-likelihood (Harvey 1989, *Forecasting, Structural Time
Series Models and the Kalman Filter*, CUP, sec. 3.4)

.. math::

    \log L(q) = -\tfrac12 \sum_{k \ge k_0} \left[\log(2\pi S_k) + \nu_k^2/S_k\right]

where :math:`\nu_k` is the innovation and :math:`S_k` its variance; the first
:data:`LOGLIK_SKIP` updated samples (which only serve to pin down the
initial state) are excluded, which approximates the diffuse likelihood and
makes the values of the cv and ca models comparable (``model="auto"``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import math

import numpy as np
import scipy.linalg

from rcatool.errors import ConfigError, InputError
from rcatool.signal import kalman_kernels as _kk
from rcatool.signal.noise import robust_spread

__all__ = [
    "DerivativeEstimate", "FilterResult", "estimate", "estimate_noise_variance",
    "noise_floor", "kinematic_model", "default_initial_state", "steady_state",
    "kalman_filter", "kalman_smooth", "kalman_loglik", "MIN_SAMPLES",
    "CONVERGENCE_TOL", "LOGLIK_SKIP",
]

#: Fewest valid (non-missing) samples :func:`estimate` accepts.
MIN_SAMPLES = 10
#: Relative tolerance for the switch time-varying -> steady-state recursion.
CONVERGENCE_TOL = 1e-13
#: Maximum number of fixed-point iterations polishing the DARE / Stein
#: solutions (see :func:`rcatool.signal.kalman_kernels.steady_state_kernel`).
POLISH_MAXIT = 2000
#: Largest final relative change of the polished steady state for it to be
#: used (otherwise the exact time-varying recursion runs throughout).
POLISH_ACCEPT = 1e-12
#: Number of first updates left out of the log-likelihood (the ca state has 3
#: components; the same number is used for cv so the two are comparable).
LOGLIK_SKIP = 3
#: Relative floor of the measurement-noise standard deviation, times the
#: signal magnitude max(|y|) (see :func:`noise_floor`).
REL_NOISE_FLOOR = 1e-9
#: Search range of the dimensionless process-noise ratio
#: lambda = q dt^(2n-1) / r (log10 bounds) used by :func:`estimate`.
LOG10_LAMBDA_BOUNDS = (-20.0, 8.0)
#: The coarse q grid of :func:`estimate` uses at most this many leading
#: samples (the final Brent refinement always uses the whole record).
TUNE_GRID_MAX_SAMPLES = 200_000

_MODELS = {"cv": 2, "ca": 3}


# ---------------------------------------------------------------------------
# model
# ---------------------------------------------------------------------------

def _check_model(model: str) -> int:
    if model not in _MODELS:
        raise ConfigError(f"model={model!r}: must be 'cv' or 'ca'")
    return _MODELS[model]


def _check_dt(dt) -> float:
    dt = float(dt)
    if not (np.isfinite(dt) and dt > 0):
        raise ConfigError(f"dt={dt!r}: must be a positive finite number [s]")
    return dt


def kinematic_model(model: str, dt: float, q: float) -> tuple[np.ndarray, np.ndarray]:
    r"""Exactly discretised kinematic model (Bar-Shalom et al. 2001, sec. 6.2).

    Parameters
    ----------
    model : {"cv", "ca"}
        ``"cv"``: state [y, y'], white-noise acceleration;
        ``"ca"``: state [y, y', y''], white-noise jerk.
    dt : float
        Sample period :math:`\Delta` [s].
    q : float
        Continuous process-noise spectral density [unit^2/s^3] (cv) or
        [unit^2/s^5] (ca).

    Returns
    -------
    F : ndarray (n, n)
        Transition matrix :math:`F = e^{A\Delta}` (A the nilpotent shift).
    Q : ndarray (n, n)
        :math:`Q = q\int_0^\Delta e^{A s} b b' e^{A' s} ds`, e.g. for cv
        :math:`q[[\Delta^3/3, \Delta^2/2], [\Delta^2/2, \Delta]]`.
    """
    n = _check_model(model)
    dt = _check_dt(dt)
    if n == 2:
        F = np.array([[1.0, dt], [0.0, 1.0]])
        Qu = np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
    else:
        F = np.array([[1.0, dt, dt**2 / 2], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
        Qu = np.array([[dt**5 / 20, dt**4 / 8, dt**3 / 6],
                       [dt**4 / 8, dt**3 / 3, dt**2 / 2],
                       [dt**3 / 6, dt**2 / 2, dt]])
    return F, float(q) * Qu


class SteadyState(NamedTuple):
    """Steady-state quantities of filter and smoother (NaN if unavailable).

    Attributes: ``Pp`` prior covariance P[k|k-1], ``Pf`` filtered covariance
    P[k|k], ``K`` Kalman gain, ``S`` innovation variance [unit^2], ``C`` RTS
    gain, ``Ps`` smoothed covariance P[k|N] far from both record ends.
    """

    Pp: np.ndarray
    Pf: np.ndarray
    K: np.ndarray
    S: float
    C: np.ndarray
    Ps: np.ndarray


#: Largest number of doubling steps of :func:`_dare_doubling`.
DOUBLING_MAXIT = 100


#: Largest relative Riccati residual of the doubling solution kept without
#: also trying :func:`scipy.linalg.solve_discrete_are` (the better one is used).
DOUBLING_ACCEPT = 1e-12


def _riccati_residual(P: np.ndarray, F: np.ndarray, Q: np.ndarray, r: float) -> float:
    """max_ij |R(P)_ij - P_ij| / sqrt(P_ii P_jj), R the Riccati map of y = x[0] + v."""
    S = P[0, 0] + r
    Pn = F @ (P - np.outer(P[:, 0], P[0, :]) / S) @ F.T + Q
    d = np.sqrt(np.abs(np.outer(np.diag(P), np.diag(P))))
    with np.errstate(all="ignore"):
        out = np.max(np.abs(Pn - P) / np.where(d > 0, d, 1.0))
    return float(out) if np.isfinite(out) else float("inf")


def _dare_doubling(F: np.ndarray, Q: np.ndarray, r: float) -> np.ndarray | None:
    r"""Prior covariance of the filter DARE by the structured doubling algorithm.

    Solves :math:`P = F P F' - F P H'(HPH'+r)^{-1} H P F' + Q`, H = [1, 0, (0)],
    with the iteration of Chu, Fan & Lin (2005, "A structure-preserving
    doubling algorithm for continuous-time algebraic Riccati equations",
    Linear Algebra Appl. 396; discrete form, their eq. 2.5) on the dual
    (control) form with :math:`A_0 = F'`, :math:`G_0 = H'H/r`, :math:`H_0 = Q`::

        W = I + G_k H_k
        A_{k+1} = A_k W^{-1} A_k
        G_{k+1} = G_k + A_k W^{-1} G_k A_k'
        H_{k+1} = H_k + A_k' H_k W^{-1} A_k      -> P

    The error contracts with the squared closed-loop spectral radius per
    step (rho^(2^k)), so even rho = 1 - 1e-9 takes ~35 steps of tiny
    matrix products. Used instead of :func:`scipy.linalg.solve_discrete_are`
    (QZ-based) because that one is 20-40x slower on these 2x2 / 3x3 problems,
    worst when the machine is busy (its LAPACK triangular solves wait on
    the BLAS thread pool), and it is called at every likelihood evaluation
    of the q search; its Riccati residual is also about 10x larger here.

    Returns None when the iteration does not converge to a finite result
    (the caller then falls back to scipy).
    """
    n = F.shape[0]
    A = np.array(F.T, dtype=float)
    G = np.zeros((n, n))
    G[0, 0] = 1.0 / r
    Hk = np.array(Q, dtype=float)
    eye = np.eye(n)
    for _ in range(DOUBLING_MAXIT):
        W = eye + G @ Hk
        try:
            WA = np.linalg.solve(W, A)
            WG = np.linalg.solve(W, G)
        except np.linalg.LinAlgError:
            return None
        Hn = Hk + A.T @ Hk @ WA
        G = G + A @ WG @ A.T
        A = A @ WA
        Hn = 0.5 * (Hn + Hn.T)
        G = 0.5 * (G + G.T)
        scale = np.max(np.abs(Hn))
        if not (np.all(np.isfinite(Hn)) and scale > 0):
            return None
        change = np.max(np.abs(Hn - Hk)) / scale
        Hk = Hn
        if change <= 4 * np.finfo(float).eps:
            return Hk
    return None


def steady_state(F: np.ndarray, Q: np.ndarray, r: float) -> SteadyState:
    r"""Steady-state Kalman filter and RTS smoother for y = x[0] + v.

    The prior covariance :math:`P` solves the discrete algebraic Riccati
    equation :math:`P = F P F' - F P H'(HPH'+r)^{-1} H P F' + Q`
    (structured doubling, :func:`_dare_doubling`; if that fails,
    :func:`scipy.linalg.solve_discrete_are` with ``a=F'``, ``b=H'``);
    then :math:`S = P_{00} + r`, :math:`K = P H'/S`,
    :math:`P_f = (I-KH)P(I-KH)' + rKK'`, :math:`C = P_f F' P^{-1}`, and the
    smoothed covariance solves the Stein equation
    :math:`P_s = C P_s C' + P_f - C P C'`
    (:func:`scipy.linalg.solve_discrete_lyapunov`).

    If the Riccati solver fails or returns a non-finite / indefinite result
    all entries are NaN; the kernels then use the exact time-varying
    recursion throughout (slower, still exact).
    """
    n = F.shape[0]
    H = np.zeros((n, 1))
    H[0, 0] = 1.0
    nan = SteadyState(np.full((n, n), np.nan), np.full((n, n), np.nan),
                      np.full(n, np.nan), float("nan"), np.full((n, n), np.nan),
                      np.full((n, n), np.nan))
    try:
        with np.errstate(all="ignore"):
            P = _dare_doubling(F, Q, r)
            if P is None or _riccati_residual(P, F, Q, r) > DOUBLING_ACCEPT:
                Pq = scipy.linalg.solve_discrete_are(F.T, H, Q, np.array([[r]]))
                if P is None or _riccati_residual(Pq, F, Q, r) < \
                        _riccati_residual(P, F, Q, r):
                    P = Pq
            P = 0.5 * (P + P.T)
            if not np.all(np.isfinite(P)) or np.any(np.linalg.eigvalsh(P) <= 0):
                return nan
            S = P[0, 0] + r
            K = P[:, 0] / S
            A = np.eye(n) - np.outer(K, H[:, 0])
            Pf = A @ P @ A.T + r * np.outer(K, K)
            Pf = 0.5 * (Pf + Pf.T)
            C = np.linalg.solve(P, F @ Pf).T
            Ps = scipy.linalg.solve_discrete_lyapunov(C, Pf - C @ P @ C.T)
            Ps = 0.5 * (Ps + Ps.T)
    except (np.linalg.LinAlgError, ValueError):
        return nan
    if not (np.all(np.isfinite(Ps)) and np.all(np.isfinite(C))):
        return nan
    return SteadyState(P, Pf, K, float(S), C, Ps)


# ---------------------------------------------------------------------------
# data helpers
# ---------------------------------------------------------------------------

def _prepare(y, missing) -> tuple[np.ndarray, np.ndarray]:
    """Return (y as contiguous float64, boolean missing mask = NaN | missing).

    Values of y at missing samples are never read by the kernels.
    """
    y = np.ascontiguousarray(y, dtype=np.float64)
    if y.ndim != 1:
        raise InputError(f"y must be one-dimensional, got shape {y.shape}")
    miss = ~np.isfinite(y)
    if missing is not None:
        m = np.asarray(missing, dtype=bool)
        if m.shape != y.shape:
            raise ConfigError(f"missing has shape {m.shape}, y has {y.shape}")
        miss |= m
    return y, miss


def _valid(y, missing) -> np.ndarray:
    y = np.asarray(y, dtype=np.float64)
    ok = np.isfinite(y)
    if missing is not None:
        ok &= ~np.asarray(missing, dtype=bool)
    return ok


def estimate_noise_variance(y: np.ndarray, *, order: int = 4,
                            missing: np.ndarray | None = None) -> float:
    r"""Robust estimate of the white measurement-noise variance r [unit^2].

    The ``order``-th difference :math:`d_k = \nabla^m y_k` annihilates a
    polynomial of degree < m and attenuates a smooth signal by
    :math:`(\omega\Delta)^m`, while white noise of variance r gives
    :math:`\mathrm{var}(d) = \binom{2m}{m} r`. With the Gaussian-consistent
    median absolute deviation (robust to steps and outliers)

    .. math::

        \hat r = \left(\frac{\mathrm{median}|d_k - \mathrm{median}(d)|}
                 {0.67449}\right)^2 \Big/ \binom{2m}{m}.

    Differences that touch a missing sample (NaN or ``missing``) are dropped.
    For coloured noise this measures the noise near the Nyquist frequency.
    No floor is applied (see :func:`noise_floor`); returns 0 for
    noise-free smooth or quantised staircase data and NaN if fewer than
    ``order + 1`` valid samples exist.

    Parameters
    ----------
    y : ndarray (N,)
        Samples [unit].
    order : int
        Difference order m (default 4: var factor 70).
    missing : ndarray of bool (N,), optional
        True where the sample is missing.
    """
    order = int(order)
    if order < 1:
        raise ConfigError(f"order={order}: must be >= 1")
    y = np.asarray(y, dtype=np.float64)
    if missing is not None:
        y = np.where(np.asarray(missing, dtype=bool), np.nan, y)
    d = np.diff(y, order)
    d = d[np.isfinite(d)]
    if d.size == 0:
        return float("nan")
    sd = robust_spread(d)
    return float(sd * sd / math.comb(2 * order, order))


def _quantisation_step(yv: np.ndarray) -> float:
    """Grid step of quantised data (0.0 if the data do not look quantised)."""
    d = np.abs(np.diff(yv))
    d = d[d > 0]
    if d.size < 10:
        return 0.0
    step = float(np.min(d))
    if step <= 0:
        return 0.0
    ratio = d / step
    frac = np.abs(ratio - np.round(ratio))
    if np.mean(frac < 1e-6) >= 0.99 and np.median(ratio) < 1e6:
        return step
    return 0.0


def noise_floor(y: np.ndarray, *, missing: np.ndarray | None = None) -> float:
    r"""Smallest measurement-noise variance used [unit^2].

    .. math::

        r_{min} = \max\left(\delta^2/12,\;(10^{-9}\,\max|y|)^2\right)

    where :math:`\delta` is the quantisation step if the samples lie on a
    regular grid (e.g. a log written with 3 decimals; uniform-quantisation
    noise variance :math:`\delta^2/12`), else 0. The relative term
    (:data:`REL_NOISE_FLOOR` times the magnitude, about 1e7 float64 ulps)
    keeps exactly noise-free simulated data well conditioned; an all-zero
    signal uses max|y| = 1 [unit].
    """
    y = np.asarray(y, dtype=np.float64)
    yv = y[_valid(y, missing)]
    if yv.size == 0:
        return REL_NOISE_FLOOR ** 2
    mag = float(np.max(np.abs(yv)))
    if not mag > 0:
        mag = 1.0
    step = _quantisation_step(yv)
    return max(step * step / 12.0, (REL_NOISE_FLOOR * mag) ** 2)


def default_initial_state(y: np.ndarray, dt: float, model: str, r: float, *,
                          missing: np.ndarray | None = None
                          ) -> tuple[np.ndarray, np.ndarray]:
    r"""Default prior x[0|-1], P[0|-1] from the first samples.

    x0: straight line fitted (least squares) to the first up to 10 valid
    samples, evaluated at sample 0 (value [unit], slope [unit/s]);
    acceleration 0 (ca). P0 is large but finite:

    .. math::

        P_0 = \mathrm{diag}\left(s^2,\;(s/\tau)^2,\;(s/\tau^2)^2\right),\quad
        s = \max(\mathrm{ptp}(y), 100\sqrt r),\quad \tau = 10\Delta

    i.e. the value may be off by the full range of the record and the
    derivatives by that range per 10 samples (per 100 sample^2).
    """
    n = _check_model(model)
    dt = _check_dt(dt)
    y, miss = _prepare(y, missing)
    x0 = np.zeros(n)
    first = np.flatnonzero(~miss[:1000])[:10]
    if first.size < 10:
        first = np.flatnonzero(~miss)[:10]
    if first.size == 0:
        raise InputError("no valid samples")
    t = first * dt
    yy = y[first]
    if first.size >= 2:
        slope, icept = np.polyfit(t, yy, 1)
        x0[0] = icept
        x0[1] = slope
    else:
        x0[0] = yy[0]
    lo, hi, _ = _kk.valid_range(y, miss)
    s = max(float(hi - lo), 100.0 * np.sqrt(max(r, 0.0)))
    if not s > 0:
        s = 1.0
    tau = 10.0 * dt
    P0 = np.diag([s**2, (s / tau) ** 2, (s / tau**2) ** 2][:n])
    return x0, P0


# ---------------------------------------------------------------------------
# fast filter / smoother
# ---------------------------------------------------------------------------

class FilterResult(NamedTuple):
    """Output of :func:`kalman_filter`.

    Attributes
    ----------
    x_filt : ndarray (N, n) or None
        Filtered means x[k|k].
    x_next, P_next : ndarray (n,), (n, n)
        Prior x[N|N-1], P[N|N-1] for the first sample after the chunk (pass
        them as ``x0``, ``P0`` of the next chunk).
    loglik : float
        Innovation log-likelihood of this chunk.
    n_updates : int
        Number of measurement updates so far (including ``n_updates0``).
    """

    x_filt: np.ndarray | None
    x_next: np.ndarray
    P_next: np.ndarray
    loglik: float
    n_updates: int


def _params(y, dt, model, q, r, x0, P0, missing):
    n = _check_model(model)
    dt = _check_dt(dt)
    q = float(q)
    r = float(r)
    if not (np.isfinite(q) and q >= 0):
        raise ConfigError(f"q={q!r}: must be finite and >= 0")
    if not (np.isfinite(r) and r > 0):
        raise ConfigError(f"r={r!r}: must be finite and > 0")
    yc, miss = _prepare(y, missing)
    if yc.size == 0:
        raise InputError("too few samples: y is empty")
    if x0 is None or P0 is None:
        dx0, dP0 = default_initial_state(yc, dt, model, r, missing=miss)
        x0 = dx0 if x0 is None else x0
        P0 = dP0 if P0 is None else P0
    x0 = np.array(x0, dtype=np.float64).reshape(-1)
    P0 = np.array(P0, dtype=np.float64)
    if x0.shape != (n,) or P0.shape != (n, n):
        raise ConfigError(f"x0/P0 must have shapes ({n},), ({n}, {n}); "
                          f"got {x0.shape}, {P0.shape}")
    P0 = 0.5 * (P0 + P0.T)
    F, Q = kinematic_model(model, dt, q)
    return yc, miss, n, r, x0, P0, _Kernel(F, Q, r, x0, P0)


def _rounding_tol(A) -> float:
    r"""Switch tolerance for a covariance recursion contracting with A.

    The covariance error obeys :math:`\delta P_{k+1} = A\,\delta P_k A'`, so
    floating-point rounding (relative :math:`\epsilon` per step) keeps even
    the exact recursion only within about
    :math:`\epsilon / (1 - \rho(A)^2)` of the fixed point. The tolerance
    is ``max(CONVERGENCE_TOL, 64 eps / (1 - rho^2))``: switching there is as
    exact as continuing the time-varying recursion.
    """
    with np.errstate(all="ignore"):
        rho = float(np.max(np.abs(np.linalg.eigvals(A))))
    gap = 1.0 - rho * rho
    if not (np.isfinite(gap) and gap > 0):
        return CONVERGENCE_TOL
    return max(CONVERGENCE_TOL, 64.0 * np.finfo(float).eps / gap)


def _pad(a, shape):
    out = np.zeros(shape)
    out[tuple(slice(0, s) for s in a.shape)] = a
    return out


#: Steady-state solutions by (F, Q, r): a streamed record filters chunk after chunk
#: with the same model, and the Riccati solve would otherwise be repeated each time.
_SS_CACHE: dict = {}


class _Kernel:
    """Model matrices, steady state and prior padded to the 3-state layout."""

    def __init__(self, F, Q, r, x0, P0):
        n = F.shape[0]
        key = (F.tobytes(), Q.tobytes(), float(r))
        ss = _SS_CACHE.get(key)
        if ss is None:
            ss = steady_state(F, Q, r)
            if len(_SS_CACHE) > 256:
                _SS_CACHE.clear()
            _SS_CACHE[key] = ss
        self.n = n
        self.r = float(r)
        self.F = _pad(F, (3, 3)) + np.diag([0.0] * n + [1.0] * (3 - n))
        self.Q = _pad(Q, (3, 3))
        self.x0 = _pad(x0, (3,))
        self.P0 = _pad(P0, (3, 3))
        self.ss = ss
        if np.isfinite(ss.S):
            Pp, Pf, K, S, C, Ps, dpp, dps = _kk.steady_state_kernel(
                n, self.F, self.Q, self.r, _pad(ss.Pp, (3, 3)),
                _pad(ss.Ps, (3, 3)), POLISH_MAXIT)
            ok = (np.isfinite(S) and dpp <= POLISH_ACCEPT
                  and np.all(np.isfinite(C)))
            if not ok:
                Pp = Pp * np.nan
            if not (ok and dps <= POLISH_ACCEPT):
                Ps = Ps * np.nan
        else:
            Pp, Pf, K, S, C, Ps = (np.full((3, 3), np.nan), np.full((3, 3), np.nan),
                                   np.full(3, np.nan), np.nan,
                                   np.full((3, 3), np.nan), np.full((3, 3), np.nan))
        self.Pp, self.Pf, self.K, self.S, self.C, self.Ps = Pp, Pf, K, float(S), C, Ps
        self.tol_f = self.tol_b = CONVERGENCE_TOL
        if np.isfinite(S):
            nn = n
            Acl = self.F[:nn, :nn] @ (np.eye(nn) - np.outer(K[:nn], np.eye(nn)[0]))
            self.tol_f = _rounding_tol(Acl)
            self.tol_b = _rounding_tol(C[:nn, :nn])

    def forward(self, yc, miss, *, store, n_skip=0, n_upd0=0):
        N = yc.size
        xf = np.empty((N if store else 0, self.n))
        tvi = np.empty(N if store else 0, dtype=np.int32)
        xn, Pn, ll, nu, pbuf, _ = _kk.forward_kernel(
            yc, miss, self.n, self.F, self.Q, self.r, self.x0, self.P0,
            self.Pp, self.K, self.S, self.tol_f, int(n_skip), int(n_upd0),
            bool(store), xf, tvi, 256)
        return xf, tvi, pbuf, xn[:self.n].copy(), Pn[:self.n, :self.n].copy(), \
            float(ll), int(nu)

    def backward(self, xs, tvi, pbuf):
        N = xs.shape[0]
        P_last = pbuf[tvi[-1]] if tvi[-1] >= 0 else self.Pf
        pdiag = np.empty((N, self.n))
        _kk.backward_kernel(xs, tvi, pbuf, self.n, self.F, self.Q, self.Pf,
                            self.Pp, self.C, self.Ps, self.tol_b,
                            np.ascontiguousarray(P_last), pdiag)
        return pdiag


def kalman_filter(y: np.ndarray, dt: float, model: str, q: float, r: float, *,
                  x0=None, P0=None, missing=None, store: bool = True,
                  n_skip: int = 0, n_updates0: int = 0) -> FilterResult:
    r"""Forward Kalman filter with fixed q, r (chunkable).

    Recursion (Bar-Shalom et al. 2001, sec. 5.2), H = [1, 0, (0)]:

    .. math::

        \nu_k = y_k - x_{k|k-1,0},\; S_k = P_{k|k-1,00} + r,\;
        K_k = P_{k|k-1}H'/S_k,\\
        x_{k|k} = x_{k|k-1} + K_k\nu_k,\;
        P_{k|k} = (I-K_kH)P_{k|k-1}(I-K_kH)' + rK_kK_k',\\
        x_{k+1|k} = F x_{k|k},\; P_{k+1|k} = F P_{k|k} F' + Q.

    Missing samples (NaN in ``y`` or ``missing`` True) are predicted only.
    ``x0``, ``P0`` are x[0|-1], P[0|-1] (default :func:`default_initial_state`);
    to filter a long log chunk by chunk, pass the returned ``x_next``,
    ``P_next`` and ``n_updates`` as ``x0``, ``P0``, ``n_updates0`` of the
    next call. The log-likelihood excludes updates whose running count is
    below ``n_skip``.
    """
    yc, miss, n, r, x0, P0, ker = _params(y, dt, model, q, r, x0, P0, missing)
    xf, _, _, xn, Pn, ll, nu = ker.forward(yc, miss, store=store, n_skip=n_skip,
                                           n_upd0=n_updates0)
    return FilterResult(xf if store else None, xn, Pn, ll, nu)


def kalman_loglik(y: np.ndarray, dt: float, model: str, q: float, r: float, *,
                  x0=None, P0=None, missing=None, n_skip: int = LOGLIK_SKIP) -> float:
    """Innovation log-likelihood (Harvey 1989, sec. 3.4) for fixed q, r.

    Forward pass only, nothing stored; see :func:`kalman_filter`.
    """
    return kalman_filter(y, dt, model, q, r, x0=x0, P0=P0, missing=missing,
                         store=False, n_skip=n_skip).loglik


def _smooth(y, dt, model, q, r, x0, P0, missing, n_skip=LOGLIK_SKIP):
    yc, miss, n, r, x0, P0, ker = _params(y, dt, model, q, r, x0, P0, missing)
    xs, tvi, pbuf, _, _, ll, _ = ker.forward(yc, miss, store=True, n_skip=n_skip)
    pdiag = ker.backward(xs, tvi, pbuf)
    return xs, pdiag, ll


def kalman_smooth(y: np.ndarray, dt: float, model: str, q: float, r: float, *,
                  x0=None, P0=None, missing=None) -> tuple[np.ndarray, np.ndarray]:
    r"""Kalman filter + Rauch-Tung-Striebel smoother with fixed q, r (fast path).

    Forward pass as :func:`kalman_filter`; backward pass (Rauch, Tung,
    Striebel 1965):

    .. math::

        C_k = P_{k|k} F' P_{k+1|k}^{-1},\quad
        x_{k|N} = x_{k|k} + C_k (x_{k+1|N} - F x_{k|k}),\\
        P_{k|N} = P_{k|k} + C_k (P_{k+1|N} - P_{k+1|k}) C_k'.

    Exact time-varying recursion over the start-up transient, after each
    missing sample and at the end of the record; constant steady-state gains
    elsewhere (see module docstring).

    Parameters
    ----------
    y : ndarray (N,)
        Uniformly sampled measurements [unit]; NaN = missing.
    dt : float
        Sample period [s].
    model : {"cv", "ca"}
    q : float
        Process-noise density [unit^2/s^3] (cv) / [unit^2/s^5] (ca).
    r : float
        Measurement-noise variance [unit^2], > 0.
    x0, P0 : ndarray (n,), (n, n), optional
        Prior of the state at sample 0 (x[0|-1], P[0|-1]); default
        :func:`default_initial_state`.
    missing : ndarray of bool (N,), optional
        True = no measurement at that sample (in addition to NaN).

    Returns
    -------
    xs : ndarray (N, n)
        Smoothed states [y, y' (, y'')] in [unit, unit/s (, unit/s^2)].
    P_diag : ndarray (N, n)
        Diagonal of the smoothed covariance P[k|N] (steady-state value
        where converged).
    """
    xs, pdiag, _ = _smooth(y, dt, model, q, r, x0, P0, missing)
    return xs, pdiag


# ---------------------------------------------------------------------------
# tuned estimate
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class DerivativeEstimate:
    """Smoothed signal and derivatives (see :func:`estimate`).

    Attributes
    ----------
    value : ndarray (N,)
        Smoothed signal [unit of y].
    rate : ndarray (N,)
        Smoothed first derivative [unit/s].
    accel : ndarray (N,) or None
        Smoothed second derivative [unit/s^2] (ca model; None for cv).
    rate_std : ndarray (N,)
        Posterior std of the rate [unit/s] from the smoothed covariance.
    model : str
        "cv" or "ca".
    q : float
        Process-noise spectral density [unit^2/s^3 (cv), unit^2/s^5 (ca)].
    r : float
        Measurement-noise variance [unit^2].
    loglik : float
        Innovation log-likelihood at (q, r) (first LOGLIK_SKIP updates left out).
    dt : float
        Sample period [s].
    """

    value: np.ndarray
    rate: np.ndarray
    accel: np.ndarray | None
    rate_std: np.ndarray
    model: str
    q: float
    r: float
    loglik: float
    dt: float


def _tune_q(yc, miss, dt, model, r, x0, P0, tol_log10=0.02, min_bandwidth=None):
    """Maximise the log-likelihood over log10(lambda), lambda = q dt^(2n-1)/r.

    ``min_bandwidth`` [rad/s] bounds lambda below by ``(omega dt)^(2n)``: the
    steady-state filter of a kinematic model of order n with white noise of
    density q on the n-th derivative and measurement density r dt has natural
    frequency ``omega = (q / (r dt))^(1/(2n))`` (Bar-Shalom et al. 2001, §6.5).

    Coarse grid (step 2 decades over LOG10_LAMBDA_BOUNDS) evaluated on the
    first TUNE_GRID_MAX_SAMPLES samples only (small lambdas keep the filter
    in its slow time-varying transient over the whole record), followed by
    a bounded Brent search on the *full* record within +-2 decades of the
    best grid point.
    """
    n = _MODELS[model]
    qscale = r / dt ** (2 * n - 1)
    cache = {}

    def loglik(lg, yy, mm):
        q = qscale * 10.0 ** lg
        F, Q = kinematic_model(model, dt, q)
        ll = _Kernel(F, Q, r, x0, P0).forward(yy, mm, store=False,
                                              n_skip=LOGLIK_SKIP)[5]
        return -ll if np.isfinite(ll) else np.inf

    def negll(lg):
        lg = float(lg)
        if lg not in cache:
            cache[lg] = loglik(lg, yc, miss)
        return cache[lg]

    lo, hi = LOG10_LAMBDA_BOUNDS
    if min_bandwidth:
        lo = max(lo, min(hi - 1.0, 2 * n * math.log10(min_bandwidth * dt)))
    grid = np.arange(lo, hi + 1e-9, 2.0)
    m = TUNE_GRID_MAX_SAMPLES
    if yc.size > m and np.count_nonzero(~miss[:m]) >= MIN_SAMPLES:
        vals = [loglik(float(g), yc[:m], miss[:m]) for g in grid]
    else:
        vals = [negll(g) for g in grid]
    i = int(np.argmin(vals))
    a, b = max(lo, grid[i] - 2.0), min(hi, grid[i] + 2.0)
    import scipy.optimize   # only here: the import costs a diagnosis ~0.3 s of start-up

    scipy.optimize.minimize_scalar(negll, bounds=(a, b), method="bounded",
                                         options={"xatol": tol_log10})
    best = min(cache, key=cache.get)
    return qscale * 10.0 ** best, -cache[best]


def estimate(y: np.ndarray, dt: float, *, model: str = "auto", q: float | None = None,
             r: float | None = None, missing: np.ndarray | None = None,
             min_bandwidth: float | None = None
             ) -> DerivativeEstimate:
    r"""Smoothed value, rate (and acceleration) of a uniformly sampled signal.

    1. :math:`r` = :func:`estimate_noise_variance` (order 4), raised to
       :func:`noise_floor` (unless given).
    2. For each candidate model (cv and ca for ``model="auto"``), unless
       ``q`` is given, :math:`q` maximises the innovation log-likelihood
       (Harvey 1989) over the dimensionless ratio
       :math:`\lambda = q\Delta^{2n-1}/r \in [10^{-20}, 10^{8}]` (grid of
       2 decades on the first :data:`TUNE_GRID_MAX_SAMPLES` samples, then
       bounded Brent on log10 lambda to 0.02 decades on the whole record,
       within +-2 decades of the best grid point). Each evaluation is one
       forward pass of the fast filter (steady-state innovation variance
       after the transient).
    3. The model with the larger log-likelihood is kept (both have one
       tuned parameter, so no penalty term is needed) and smoothed with
       :func:`kalman_smooth`.

    Parameters
    ----------
    y : ndarray (N,)
        Samples [unit]; NaN = missing.
    dt : float
        Sample period [s].
    model : {"auto", "cv", "ca"}
    q : float, optional
        Process-noise density (fixes q; with ``model="auto"`` the same
        numerical q would mean different units, so a model must be chosen).
    r : float, optional
        Measurement-noise variance [unit^2].
    missing : ndarray of bool (N,), optional
        True where the sample is missing (in addition to NaN).
    min_bandwidth : float, optional
        Lowest steady-state filter bandwidth [rad/s] the q search may choose
        (see :func:`_tune_q`). A record with no movement would otherwise pick
        q -> 0, a straight line that cannot follow a later change.

    Raises
    ------
    InputError
        Fewer than :data:`MIN_SAMPLES` valid samples, or y not 1-D.
    ConfigError
        Bad model, dt, q or r.
    """
    if model not in ("auto", "cv", "ca"):
        raise ConfigError(f"model={model!r}: must be 'auto', 'cv' or 'ca'")
    dt = _check_dt(dt)
    if q is not None and model == "auto":
        raise ConfigError("q given with model='auto': choose model 'cv' or 'ca'")
    yarr = np.asarray(y, dtype=np.float64)
    if yarr.ndim != 1:
        raise InputError(f"y must be one-dimensional, got shape {yarr.shape}")
    if missing is not None and np.shape(missing) != yarr.shape:
        raise ConfigError(f"missing has shape {np.shape(missing)}, y has {yarr.shape}")
    ok = _valid(yarr, missing)
    n_ok = int(ok.sum())
    if n_ok < MIN_SAMPLES:
        raise InputError(f"too few samples: {n_ok} valid, need at least {MIN_SAMPLES}")
    if r is None:
        r_est = estimate_noise_variance(yarr, missing=missing)
        floor = noise_floor(yarr, missing=missing)
        r = max(r_est, floor) if np.isfinite(r_est) else floor
    r = float(r)
    if not (np.isfinite(r) and r > 0):
        raise ConfigError(f"r={r!r}: must be finite and > 0")
    yc, miss = _prepare(yarr, missing)
    models = ["cv", "ca"] if model == "auto" else [model]
    best = None
    for m in models:
        x0, P0 = default_initial_state(yarr, dt, m, r, missing=missing)
        if q is None:
            qm, ll = _tune_q(yc, miss, dt, m, r, x0, P0, min_bandwidth=min_bandwidth)
        else:
            qm = float(q)
            ll = None
        if best is None or (ll is not None and ll > best[2]):
            best = (m, qm, ll if ll is not None else -np.inf, x0, P0)
    m, qm, _, x0, P0 = best
    xs, pdiag, ll = _smooth(yc, dt, m, qm, r, x0, P0, miss)
    return DerivativeEstimate(
        value=xs[:, 0].copy(), rate=xs[:, 1].copy(),
        accel=xs[:, 2].copy() if m == "ca" else None,
        rate_std=np.sqrt(np.maximum(pdiag[:, 1], 0.0)),
        model=m, q=float(qm), r=r, loglik=ll, dt=dt)
