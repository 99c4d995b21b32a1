"""Tests of rcatool.signal.derivative (Kalman/RTS derivative estimator)."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter, rts_smoother

import rcatool.signal.derivative as deriv
from rcatool.signal.derivative import (estimate, estimate_noise_variance, kalman_filter,
                                kalman_loglik, kalman_smooth, kinematic_model)
from rcatool.errors import ConfigError, InputError

DT = 0.1
SEEDS = [0, 1, 2]


def _filterpy(y, dt, model, q, r, x0, P0):
    """Reference: filterpy KalmanFilter (update then predict) + rts_smoother.

    x0, P0 are the prior of sample 0, so every step is update(z) then
    predict(); missing samples use update(None) (predict only).
    """
    F, Q = kinematic_model(model, dt, q)
    n = F.shape[0]
    kf = KalmanFilter(dim_x=n, dim_z=1)
    kf.F, kf.Q = F, Q
    kf.H = np.eye(1, n)
    kf.R = np.array([[r]])
    kf.x = np.array(x0, float).reshape(n, 1)
    kf.P = np.array(P0, float)
    N = len(y)
    xs = np.empty((N, n))
    Ps = np.empty((N, n, n))
    ll = 0.0
    for k, z in enumerate(y):
        if np.isnan(z):
            kf.update(None)
        else:
            kf.update(np.array([[z]]))
            ll += kf.log_likelihood
        xs[k] = kf.x[:, 0]
        Ps[k] = kf.P
        kf.predict()
    xsm, Psm, _, _ = rts_smoother(xs, Ps, [F] * N, [Q] * N)
    return xsm, Psm, ll


def _signal(n, seed, sigma=0.05, period=60.0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * DT
    w = 2 * np.pi / period
    y0 = 20.0 + np.sin(w * t) + 0.3 * np.sin(0.37 * w * t + 1.0)
    dy = w * np.cos(w * t) + 0.3 * 0.37 * w * np.cos(0.37 * w * t + 1.0)
    return t, y0 + sigma * rng.standard_normal(n), y0, dy


# ---------------------------------------------------------------------------
# agreement with filterpy
# ---------------------------------------------------------------------------

def _filterpy_cases():
    """Every combination; the fast tier keeps two that cover each value once."""
    fast = {("cv", False, -6.0), ("ca", True, 0.0)}
    for model in ("cv", "ca"):
        for with_missing in (False, True):
            for lam in (-6.0, 0.0):
                case = (model, with_missing, lam)
                yield case if case in fast else pytest.param(*case, marks=pytest.mark.slow)


@pytest.mark.parametrize("model, with_missing, log10_lambda", list(_filterpy_cases()))
def test_matches_filterpy(model, with_missing, log10_lambda):
    N = 1500
    _, y, _, _ = _signal(N, 7)
    rng = np.random.default_rng(11)
    if with_missing:
        y[:3] = np.nan                     # NaN at the start
        y[rng.random(N) < 0.03] = np.nan   # isolated gaps
        y[700:760] = np.nan                # a run
    n = 2 if model == "cv" else 3
    r = 0.05 ** 2
    q = r / DT ** (2 * n - 1) * 10 ** log10_lambda
    x0 = np.array([19.0, 0.2, 0.01][:n])
    P0 = np.diag([4.0, 1.0, 0.25][:n])
    xs, pdiag = kalman_smooth(y, DT, model, q, r, x0=x0, P0=P0)
    xr, Pr, llr = _filterpy(y, DT, model, q, r, x0, P0)
    # whole record, start-up transient included
    assert np.max(np.abs(xs[:, 0] - xr[:, 0])) <= 1e-9 * np.ptp(xr[:, 0])
    assert np.max(np.abs(xs[:, 1] - xr[:, 1])) <= 1e-9 * np.max(np.abs(xr[:, 1]))
    if n == 3:
        assert np.max(np.abs(xs[:, 2] - xr[:, 2])) <= 1e-8 * np.max(np.abs(xr[:, 2]))
    dr = np.diagonal(Pr, axis1=1, axis2=2)
    np.testing.assert_allclose(pdiag[:, :2], dr[:, :2], rtol=1e-6)
    ll = kalman_loglik(y, DT, model, q, r, x0=x0, P0=P0, n_skip=0)
    assert ll == pytest.approx(llr, rel=1e-10, abs=1e-8)


@pytest.mark.parametrize("model", ["cv", "ca"])
def test_default_init_matches_filterpy(model):
    N = 1000
    _, y, _, _ = _signal(N, 3)
    n = 2 if model == "cv" else 3
    r = 0.05 ** 2
    q = r / DT ** (2 * n - 1) * 1e-5
    x0, P0 = deriv.default_initial_state(y, DT, model, r)
    xs, _ = kalman_smooth(y, DT, model, q, r)
    xr, _, _ = _filterpy(y, DT, model, q, r, x0, P0)
    assert np.max(np.abs(xs[:, 0] - xr[:, 0])) <= 1e-9 * np.ptp(xr[:, 0])
    assert np.max(np.abs(xs[:, 1] - xr[:, 1])) <= 1e-9 * np.max(np.abs(xr[:, 1]))


@pytest.mark.parametrize("model", ["cv", "ca"])
def test_steady_state_switch_equals_exact_recursion(model, monkeypatch):
    """Steady-state shortcut == exact time-varying recursion everywhere."""
    N = 20000
    _, y, _, _ = _signal(N, 5)
    y[np.random.default_rng(1).random(N) < 0.002] = np.nan
    n = 2 if model == "cv" else 3
    r = 0.05 ** 2
    for lg in (-10.0, -4.0, 2.0):
        q = r / DT ** (2 * n - 1) * 10 ** lg
        xs, pd = kalman_smooth(y, DT, model, q, r)
        with monkeypatch.context() as m:
            nan = deriv.steady_state(*kinematic_model(model, DT, q), r)._replace(
                S=float("nan"))
            m.setattr(deriv, "steady_state", lambda F, Q, r_: nan)
            xt, pt = kalman_smooth(y, DT, model, q, r)
        scale = np.max(np.abs(xt), axis=0)
        assert np.all(np.max(np.abs(xs - xt), axis=0) <= 1e-11 * scale)
        np.testing.assert_allclose(pd, pt, rtol=1e-9)


@pytest.mark.parametrize("model", ["cv", "ca"])
def test_chunked_filter_equals_whole(model):
    N = 5000
    _, y, _, _ = _signal(N, 2)
    y[1234:1300] = np.nan
    n = 2 if model == "cv" else 3
    r = 0.05 ** 2
    q = r / DT ** (2 * n - 1) * 1e-4
    x0, P0 = deriv.default_initial_state(y, DT, model, r)
    whole = kalman_filter(y, DT, model, q, r, x0=x0, P0=P0, n_skip=3)
    parts, ll, xk, Pk, nu = [], 0.0, x0, P0, 0
    for a, b in [(0, 1000), (1000, 1250), (1250, 5000)]:
        res = kalman_filter(y[a:b], DT, model, q, r, x0=xk, P0=Pk, n_skip=3,
                            n_updates0=nu)
        parts.append(res.x_filt)
        ll += res.loglik
        xk, Pk, nu = res.x_next, res.P_next, res.n_updates
    np.testing.assert_allclose(np.vstack(parts), whole.x_filt, rtol=0, atol=1e-10)
    assert ll == pytest.approx(whole.loglik, rel=1e-12)
    assert nu == whole.n_updates


# ---------------------------------------------------------------------------
# accuracy
# ---------------------------------------------------------------------------

def _best_local_slope_rmse(sigma, dt, amp, w):
    r"""RMS error of the best symmetric least-squares slope for A sin(w t).

    Slope over 2L+1 samples: ŷ' = sum_k k y_{t+k} / (dt sum k^2), k=-L..L.
    Noise variance sigma^2 / (dt^2 sum k^2); for A sin(w t) the estimate is
    A w cos(w t) g with g = sum k sin(k w dt) / (w dt sum k^2), so the bias has
    RMS A w |1 - g| / sqrt(2). Returns the minimum over L of the total RMS
    error -- an oracle-tuned classical estimator the tuned smoother should
    not do worse than.
    """
    th = w * dt
    k = np.arange(1, 20001, dtype=float)
    s2 = 2 * np.cumsum(k * k)                      # sum_{-L..L} k^2
    g = 2 * np.cumsum(k * np.sin(k * th)) / (th * s2)
    mse = sigma ** 2 / (dt ** 2 * s2) + (amp * w * (1 - g)) ** 2 / 2
    return float(np.sqrt(mse.min()))


@pytest.mark.parametrize("seed", SEEDS)
def test_rate_accuracy_noisy_sine(seed):
    N, sigma, amp, period = 12000, 0.05, 1.0, 120.0
    rng = np.random.default_rng(seed)
    t = np.arange(N) * DT
    w = 2 * np.pi / period
    y = 20 + amp * np.sin(w * t) + sigma * rng.standard_normal(N)
    est = estimate(y, DT)
    err = est.rate - amp * w * np.cos(w * t)
    interior = slice(300, N - 300)
    rmse = np.sqrt(np.mean(err[interior] ** 2))
    bound = _best_local_slope_rmse(sigma, DT, amp, w)
    # the likelihood-tuned smoother is at least as good as the oracle window
    assert rmse < bound, (rmse, bound)
    # and far better than the raw central difference sigma / (sqrt(2) dt)
    assert rmse < 0.02 * sigma / (np.sqrt(2) * DT)
    # whole record (ends included) still accurate
    assert np.sqrt(np.mean(err ** 2)) < 2 * bound
    # posterior std is a calibrated error scale (within a factor 2)
    ratio = rmse / np.sqrt(np.mean(est.rate_std[interior] ** 2))
    assert 0.5 < ratio < 2.0
    assert np.all(np.isfinite(est.value)) and np.all(np.isfinite(est.rate_std))


@pytest.mark.parametrize("model", ["auto", "cv", "ca"])
def test_noise_free_rate_exact(model):
    N = 6000
    t = np.arange(N) * DT
    w = 2 * np.pi / 100.0
    y = 50.0 + 2.0 * np.sin(w * t)
    est = estimate(y, DT, model=model)
    dy = 2.0 * w * np.cos(w * t)
    assert np.max(np.abs(est.rate - dy)) < 1e-3 * 2.0 * w
    assert np.max(np.abs(est.value - y)) < 1e-6
    assert np.all(np.isfinite(est.rate_std))


@pytest.mark.parametrize("seed", SEEDS)
def test_noise_variance_estimate(seed):
    for sigma in (0.01, 0.05, 0.1):
        _, y, _, _ = _signal(20000, seed, sigma=sigma)
        r = estimate_noise_variance(y)
        assert abs(r / sigma ** 2 - 1) < 0.15, (sigma, r)


def test_noise_variance_ignores_missing_and_steps():
    _, y, _, _ = _signal(20000, 4, sigma=0.05)
    y[5000:] += 3.0                       # a step
    y[100:200] = np.nan
    m = np.zeros(y.size, bool)
    m[9000:9100] = True
    y[9000:9100] = 1e6                    # garbage under the mask
    r = estimate_noise_variance(y, missing=m)
    assert abs(r / 0.05 ** 2 - 1) < 0.15


@pytest.mark.parametrize("seed", SEEDS)
def test_likelihood_q_beats_mistuned_q(seed):
    t, y, _, dy = _signal(8000, seed, sigma=0.05)
    est = estimate(y, DT)
    rms = lambda rate: np.sqrt(np.mean((rate - dy) ** 2))
    e_ml = rms(est.rate)
    for f in (1e-3, 1e3):
        xs, _ = kalman_smooth(y, DT, est.model, est.q * f, est.r)
        assert e_ml < rms(xs[:, 1]), f
    # the chosen q is (close to) the maximum of the likelihood
    ll = est.loglik
    for f in (0.5, 2.0):
        assert kalman_loglik(y, DT, est.model, est.q * f, est.r) <= ll + 1e-6


def test_model_selection_by_likelihood():
    """Data simulated from a model are attributed to that model."""
    rng = np.random.default_rng(0)
    N, r = 20000, 1e-4
    # cv: integrated random walk with large q -> cv is the right model
    acc = rng.standard_normal(N) * np.sqrt(1e-2 / DT)
    v = np.cumsum(acc) * DT
    y = np.cumsum(v) * DT + np.sqrt(r) * rng.standard_normal(N)
    assert estimate(y, DT, r=r).model == "cv"
    # ca: integrated twice a random walk
    jerk = rng.standard_normal(N) * np.sqrt(1e-2 / DT)
    a = np.cumsum(jerk) * DT
    y = np.cumsum(np.cumsum(a) * DT) * DT + np.sqrt(r) * rng.standard_normal(N)
    assert estimate(y, DT, r=r).model == "ca"


# ---------------------------------------------------------------------------
# edge cases
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("c", [0.0, 3.0, -273.15])
def test_constant_signal(c):
    y = np.full(500, c)
    est = estimate(y, DT)
    assert np.allclose(est.value, c, atol=1e-9)
    assert np.max(np.abs(est.rate)) < 1e-9
    assert est.r > 0 and np.isfinite(est.loglik)
    assert np.all(np.isfinite(est.rate_std))


def test_quantised_staircase_floor():
    t = np.arange(5000) * DT
    y = np.round(20 + 0.01 * t, 2)         # logged with 2 decimals
    est = estimate(y, DT)
    assert est.r == pytest.approx(0.01 ** 2 / 12, rel=1e-6)
    assert abs(np.median(est.rate) - 0.01) < 1e-3


def test_nan_runs_and_start():
    t, y, y0, dy = _signal(6000, 1)
    y[:50] = np.nan
    y[2000:2300] = np.nan
    y[4000] = np.nan
    missing = np.zeros(y.size, bool)
    missing[5000:5010] = True
    est = estimate(y, DT, missing=missing)
    for a in (est.value, est.rate, est.rate_std):
        assert np.all(np.isfinite(a))
    # the posterior std grows inside the gap
    assert est.rate_std[2150] > 3 * est.rate_std[1000]
    # NaN via the mask and via NaN values are the same thing
    y2 = y.copy()
    y2[5000:5010] = np.nan
    est2 = estimate(y2, DT, model=est.model, q=est.q, r=est.r)
    np.testing.assert_array_equal(est.rate, est2.rate)


def test_too_few_samples():
    with pytest.raises(InputError, match="too few samples"):
        estimate(np.arange(5.0), DT)
    y = np.full(100, np.nan)
    y[:4] = 1.0
    with pytest.raises(InputError, match="too few samples"):
        estimate(y, DT)


def test_minimum_length_ok():
    y = 1.0 + 0.1 * np.arange(10.0)
    est = estimate(y, DT)
    assert np.allclose(est.rate, 1.0, atol=1e-6)


def test_bad_arguments():
    y = np.zeros(100)
    with pytest.raises(ConfigError):
        estimate(y, DT, model="xx")
    with pytest.raises(ConfigError):
        estimate(y, 0.0)
    with pytest.raises(ConfigError):
        estimate(y, DT, q=1.0)            # q needs a model
    with pytest.raises(ConfigError):
        kalman_smooth(y, DT, "cv", 1.0, 0.0)
    with pytest.raises(ConfigError):
        estimate(y, DT, missing=np.zeros(3, bool))
    with pytest.raises(InputError):
        estimate(np.zeros((10, 2)), DT)


def test_result_fields():
    _, y, _, _ = _signal(2000, 0)
    est = estimate(y, DT, model="cv")
    assert est.model == "cv" and est.accel is None and est.dt == DT
    est = estimate(y, DT, model="ca")
    assert est.model == "ca" and est.accel is not None
    assert est.value.shape == est.rate.shape == est.rate_std.shape == (2000,)
