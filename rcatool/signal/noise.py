"""Noise models of residuals: AR whitening, AR fits, robust spread.

The residuals rcatool judges (model minus measurement) carry coloured noise:
an AR model fitted on a healthy stretch whitens them, so that sums of squares
become Gaussian log-likelihoods (model.md sec. 6).
"""

from __future__ import annotations

import math

import numpy as np

from rcatool.jit import njit

__all__ = ["whitened", "fit_ar", "robust_spread", "MAX_AR_ORDER", "MAD_TO_SIGMA",
           "MIN_NOISE_SAMPLES"]

#: Largest AR order tried for the whitening model.
MAX_AR_ORDER = 12
#: The fewest samples a noise level or AR noise model is estimated from, whatever the
#: sample period (a count, not a duration: at 10 s sampling it is 200 s of data, at 0.1 s
#: 2 s). Below it the 99 % tolerance factor of a spread estimate,
#: ``sqrt((n-1)/chi2_0.01(n-1))``, exceeds 1.6 and a threshold set on it says little.
MIN_NOISE_SAMPLES = 20
#: The median absolute deviation of a Gaussian sample times this is its standard
#: deviation (1 / Phi^-1(3/4); Hampel 1974).
MAD_TO_SIGMA = 1.4826


def robust_spread(x) -> float:
    """Robust standard deviation of the finite values of ``x``: MAD_TO_SIGMA x the median
    absolute deviation from the median [unit of x]; 0.0 when there are none.

    Unlike the sample std it ignores a minority of outliers (spikes, a step
    inside the stretch), which is why every threshold is set from it.
    """
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return 0.0
    return MAD_TO_SIGMA * float(np.median(np.abs(x - np.median(x))))


@njit(cache=True)
def whitened(r, phi):
    """AR-whitened residual ``w[n] = r[n] - sum_k phi_k r[n-k]`` and its validity mask.

    A sample is valid when it and its ``len(phi)`` lags are finite; invalid
    samples get w = 0. The first ``len(phi)`` samples are invalid.
    """
    p = phi.shape[0]
    n = r.shape[0]
    w = np.zeros(n)
    ok = np.zeros(n, dtype=np.bool_)
    for i in range(p, n):
        v = r[i]
        good = np.isfinite(v)
        for k in range(p):
            rk = r[i - 1 - k]
            if not np.isfinite(rk):
                good = False
                break
            v -= phi[k] * rk
        if good:
            w[i] = v
            ok[i] = True
    return w, ok


#: fit_ar uses at most the last this many samples.
MAX_AR_SAMPLES = 12000


def fit_ar(r: np.ndarray, max_order: int = MAX_AR_ORDER) -> np.ndarray:
    """AR coefficients phi of a residual by least squares, order chosen by BIC.

    ``r[n] = sum_k phi_k r[n-k] + w[n]`` (Box & Jenkins 1976, §7.2); NaN samples
    are dropped with their lags. Returns an empty array for white residuals and
    whenever the fitted filter would not be minimum phase.
    """
    r = np.asarray(r, dtype=float)
    if r.size > MAX_AR_SAMPLES:   # plenty for <= 20 coefficients; keeps long baselines cheap
        r = r[-MAX_AR_SAMPLES:]
    if not np.isfinite(r).any():
        return np.zeros(0)
    r = r - np.nanmean(r)
    best_bic, best = math.inf, np.zeros(0)
    for p in range(0, max_order + 1):
        if p == 0:
            res = r[np.isfinite(r)]
            phi = np.zeros(0)
        else:
            X = np.column_stack([r[p - k - 1: len(r) - k - 1] for k in range(p)])
            y = r[p:]
            ok = np.isfinite(y) & np.all(np.isfinite(X), axis=1)
            if ok.sum() < 10 * p:
                break
            Xo, yo = X[ok], y[ok]
            try:   # normal equations: ~10x faster than an SVD on long baselines
                phi = np.linalg.solve(Xo.T @ Xo, Xo.T @ yo)
            except np.linalg.LinAlgError:
                phi, *_ = np.linalg.lstsq(Xo, yo, rcond=None)
            res = yo - Xo @ phi
        ssr, cnt = float(res @ res), res.size
        if cnt == 0 or ssr <= 0:
            break
        bic = cnt * math.log(ssr / cnt) + p * math.log(cnt)
        if bic < best_bic:
            best_bic, best = bic, phi
    if best.size:
        roots = np.roots(np.concatenate([[1.0], -best]))
        if np.any(np.abs(roots) >= 1.0):
            best = np.zeros(0)
    return np.ascontiguousarray(best, dtype=float)


