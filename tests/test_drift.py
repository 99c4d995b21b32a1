"""Slow-drift tracker (rcatool.signal.drift): hand-derived responses, resumability, NaN handling.

Brown's double exponential smoothing forecasts one block ahead; its forecast
error on block means has the transfer function

    E(z) / M(z) = (1 - z^-1)^2 / (1 - b z^-1)^2,     b = 1 - a = exp(-1 block / tau),

(substitute s1, s2 into the forecast ``2 s1 - s2 + a/(1-a) (s1 - s2)``), so a
constant and a ramp leave no error in steady state, a step of size S leaves S
on the first block after it, and a sinusoid of angular frequency w leaves
``|H(e^{i w})|`` times its block-mean amplitude.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from rcatool.signal.drift import new_trend_state, remove_trend, trend_chunk

DT = 0.1
WINDOW = 120.0          # tau = 20 s
TAU = 20.0


def _block_means(x):
    return x[: x.size // 10 * 10].reshape(-1, 10).mean(axis=1)


def test_constant_and_ramp_leave_no_error():
    t = np.arange(40_000) * DT
    for x in (np.full(t.size, 3.7), 0.5 - 2e-3 * t):
        out = remove_trend(x, DT, WINDOW)
        assert np.all(np.isfinite(out))
        # block means: no error; within a block a ramp leaves +-slope * 0.45 s
        assert np.max(np.abs(_block_means(out)[int(30 * TAU):])) < 1e-9
        assert np.max(np.abs(out[t > 30 * TAU])) < 2e-3 * 0.45 + 1e-9


def test_step_is_seen_whole_then_absorbed():
    n = 30_000
    x = np.zeros(n)
    k = 12_000                      # a block boundary
    x[k:] = 0.25
    out = remove_trend(x, DT, WINDOW)
    assert np.all(out[:k] == 0.0)
    assert np.allclose(out[k:k + 10], 0.25)           # the forecast made before the step
    b = np.exp(-1.0 / TAU)
    # block error sequence: impulse response of (1 - z^-1)^2 / (1 - b z^-1)^2 on a step
    # = (1 - z^-1) / (1 - b z^-1)^2 applied to an impulse: h[j] = b^j (1 + j) - b^(j-1) j
    blocks = _block_means(out[k:])[:200]
    j = np.arange(200)
    expected = 0.25 * (b ** j * (1 + j) - np.where(j > 0, b ** (j - 1.0) * j, 0.0))
    assert np.allclose(blocks, expected, atol=1e-12)
    assert abs(blocks[int(8 * TAU):]).max() < 0.05 * 0.25


@pytest.mark.parametrize("period", [240.0, 600.0, 900.0])
def test_sinusoid_error_is_the_transfer_function(period):
    t = np.arange(60_000) * DT
    w = 2 * np.pi / period
    x = 0.3 * np.sin(w * t)
    out = remove_trend(x, DT, WINDOW)
    blocks = _block_means(out)[int(10 * TAU):]
    amp = np.sqrt(2.0) * blocks.std()
    b = np.exp(-1.0 / TAU)
    z = np.exp(-1j * w * 1.0)
    H = abs((1 - z) ** 2 / (1 - b * z) ** 2)
    mean_amp = 0.3 * abs(np.sinc(w / (2 * np.pi)))     # amplitude of 1-s block means
    assert amp == pytest.approx(H * mean_amp, rel=0.03)
    # and far below what a 120-s running median of the same wander leaves
    med = np.sqrt(2.0) * _block_means(x - _running_median_level(x))[int(10 * TAU):].std()
    assert amp < 0.6 * med


def _running_median_level(x, window=120):
    """Level of a trailing 120-s median of 1-s block means (the tracker it replaced)."""
    m = _block_means(x)
    lev = np.array([np.median(m[max(0, k - window):k]) if k else m[0] for k in range(m.size)])
    return np.repeat(lev, 10)[: x.size]


def test_any_chunking_gives_the_same_output():
    rng = np.random.default_rng(3)
    x = rng.normal(size=9_000) + np.sin(np.arange(9_000) / 400.0)
    x[500:530] = np.nan
    x[2000:2100] = np.nan                               # whole blocks missing
    st = new_trend_state(1.0, TAU)
    ref = np.empty_like(x)
    trend_chunk(x, ref, 10, st)
    for cuts in ([3, 4567], [1, 2, 3, 999, 8999], list(range(0, 9_000, 777))):
        st = new_trend_state(1.0, TAU)
        out = np.empty_like(x)
        edges = [0, *sorted(set(cuts) - {0}), x.size]
        for a, b in zip(edges[:-1], edges[1:]):
            trend_chunk(x[a:b], out[a:b], 10, st)
        assert np.array_equal(out, ref, equal_nan=True)


def test_nan_samples_and_head_of_record():
    x = np.full(1_000, 2.0)
    x[:25] = np.nan                                     # first two blocks empty or partial
    x[400:420] = np.nan
    out = remove_trend(x, DT, WINDOW)
    assert np.all(np.isnan(out[:25]))
    assert np.allclose(out[25:400], 0.0) and np.allclose(out[420:], 0.0)
    y = np.arange(50, dtype=float)                     # before the first forecast: its level
    out = remove_trend(y, DT, WINDOW)
    assert np.allclose(out[:10], y[:10] - 4.5)


def test_window_zero_is_identity():
    x = np.linspace(0, 1, 300)
    assert np.array_equal(remove_trend(x, DT, 0.0), x)
    from rcatool.signal.drift import remove_inlet_drift
    assert np.array_equal(remove_inlet_drift(x, np.ones(300), DT, 0.0), x)


def test_inlet_tracker_in_chunks_equals_the_whole_record():
    from rcatool.signal.drift import InletTracker, remove_inlet_drift
    rng = np.random.default_rng(9)
    n = 5000
    s = _flow_like_sensitivity(n, rng)
    e = (0.2 + 0.001 * np.arange(n) * DT) * s + rng.normal(0, 0.01, n)
    e[700:730] = np.nan
    whole = remove_inlet_drift(e, s, DT, WINDOW)
    tr = InletTracker(10, DT, WINDOW / 6.0)
    parts = [tr.chunk(e[a:a + 777], s[a:a + 777]) for a in range(0, n, 777)]
    assert np.array_equal(np.concatenate(parts), whole, equal_nan=True)


def _flow_like_sensitivity(n, rng):
    """A sensitivity that steps with a random step command every 20 s [K/K]."""
    levels = rng.uniform(0.4, 0.8, size=n // 200 + 1)
    return np.repeat(levels, 200)[:n]


def test_inlet_offset_is_removed_exactly_where_a_trend_tracker_leaves_the_steps():
    from rcatool.signal.drift import remove_inlet_drift
    rng = np.random.default_rng(3)
    n = 12000
    s = _flow_like_sensitivity(n, rng)
    t = np.arange(n) * DT
    d = 0.3 + 0.2 * t / t[-1]                  # an inlet offset drifting 0.3 -> 0.5 K
    e = d * s
    out = remove_inlet_drift(e, s, DT, WINDOW)
    # a linear offset is what the type-2 tracker forecasts without error, and
    # forecast(d s) / forecast(s) is d wherever s holds still: after the
    # start-up (a few tau), the residual is zero to the ramp's curvature,
    # step included
    late = slice(int(5 * TAU / DT), None)
    assert np.max(np.abs(out[late])) < 2e-3
    # a trend tracker of e alone leaves d times each step of s in the residual
    plain = remove_trend(e, DT, WINDOW)
    assert np.max(np.abs(plain[late])) > 0.3 * 0.1      # steps of s are >= ~0.1 somewhere


def test_inlet_tracker_with_constant_sensitivity_is_the_trend_tracker():
    from rcatool.signal.drift import remove_inlet_drift
    rng = np.random.default_rng(4)
    e = np.cumsum(rng.normal(0, 0.01, 3000))
    out = remove_inlet_drift(e, np.full(e.size, 0.6), DT, WINDOW)
    ref = remove_trend(e, DT, WINDOW)
    # e - (f_e / 0.6) 0.6 = e - f_e (the samples before the first forecast differ:
    # remove_trend fills them with the first forecast, this one leaves e there)
    k = 10
    assert np.allclose(out[k:], ref[k:], atol=1e-12)


def test_inlet_tracker_leaves_blind_readings_and_nan_alone():
    from rcatool.signal.drift import remove_inlet_drift
    e = np.linspace(0.0, 1.0, 600)
    e[100:120] = np.nan
    out = remove_inlet_drift(e, np.zeros(600), DT, WINDOW)     # reading blind to the inlet
    assert np.array_equal(np.isnan(out), np.isnan(e))
    assert np.allclose(out[np.isfinite(e)], e[np.isfinite(e)])


def test_auto_drift_model_per_log():
    from rcatool.diagnosis.chain import resolve_drift_modes
    from rcatool.diagnosis.settings import DiagnoseSettings
    from rcatool.errors import ConfigError
    assert resolve_drift_modes("auto", True).name == "level"
    assert resolve_drift_modes("auto", False) == resolve_drift_modes("inlet", False)
    assert resolve_drift_modes("inlet", False).temperature == "inlet"
    assert resolve_drift_modes("inlet", False).flow == "trend"
    assert resolve_drift_modes("trend", True).temperature == "trend"
    with pytest.raises(ConfigError, match="expected one of"):
        DiagnoseSettings(drift_model="median")


def _cusum_decides(out: np.ndarray, h: float) -> bool:
    """Whether a one-sided CUSUM (clip 4, reference 0.5, as the detectors') on ``out``
    (noise-normalised) passes ``h``."""
    from rcatool.diagnosis.detection import CUSUM_CLIP, CUSUM_KAPPA
    g = 0.0
    for x in out:
        g = max(0.0, g + min(x, CUSUM_CLIP) - CUSUM_KAPPA)
        if g > h:
            return True
    return False


@pytest.mark.parametrize("dt", [5.0, 10.0])
def test_tracker_leaves_a_step_for_the_detectors_at_slow_sampling(dt):
    """At 5-10 s sampling the tracker's memory spans MIN_MEMORY_SAMPLES samples, so a
    4-sigma step stays in the tracked residual long enough for the CUSUM to decide on it;
    with the 10-Hz time constant (20 s, 2-4 samples) it is absorbed first."""
    from rcatool.diagnosis.detection import CUSUM_KAPPA, siegmund_h
    from rcatool.signal.drift import MIN_MEMORY_SAMPLES, TAU_PER_WINDOW, tracker_tau
    h = siegmund_h(CUSUM_KAPPA, 1e4)
    n0 = int(1200.0 / dt)
    x = np.zeros(2 * n0)
    x[n0:] = 4.0
    tau = tracker_tau(120.0, dt)
    assert tau == pytest.approx(MIN_MEMORY_SAMPLES * dt)
    for t, decided in ((tau, True), (120.0 / TAU_PER_WINDOW, False)):
        out = np.empty_like(x)
        trend_chunk(x, out, 1, new_trend_state(dt, t))
        assert _cusum_decides(out[n0:], h) == decided, (dt, t)


def test_tracker_time_constant_is_the_drift_windows_at_fast_sampling():
    from rcatool.signal.drift import TAU_PER_WINDOW, tracker_tau
    for dt in (0.1, 0.5, 1.0):
        assert tracker_tau(120.0, dt) == 120.0 / TAU_PER_WINDOW


@pytest.mark.parametrize("dt", [0.1, 1.0, 5.0, 10.0])
def test_cusum_is_tuned_to_the_smallest_step_the_tracker_leaves_it_to_decide(dt):
    """decidable_kappa: a noise-free step of the tuned whitened size 2 kappa, passed through
    the trend tracker, takes the CUSUM past h; 10 % smaller, it does not (below the
    CUSUM_CLIP / 2 cap, reached at 5-10 s). With no tracker (a persistent step) the
    reference stays CUSUM_KAPPA."""
    from rcatool.diagnosis.detection import (CUSUM_CLIP, CUSUM_KAPPA, decidable_kappa,
                                             siegmund_h)
    from rcatool.signal.drift import tracker_tau
    block_n = max(1, int(round(1.0 / dt)))
    tau = tracker_tau(120.0, dt)
    n0, n = 4 * block_n, int(10 * tau / dt)
    unit = np.concatenate([np.zeros(n0), np.ones(n)])
    out = np.empty_like(unit)
    trend_chunk(unit, out, block_n, new_trend_state(block_n * dt, tau))
    step = out[n0:]
    arl0 = 3600.0 / dt / 1.25e-4
    kappa = decidable_kappa(step, arl0)
    h = siegmund_h(kappa, arl0)
    assert CUSUM_KAPPA <= kappa <= CUSUM_CLIP / 2
    if kappa < CUSUM_CLIP / 2:
        for size, decided in ((1.01, True), (0.9, False)):
            g = 0.0
            hit = False
            for x in size * 2 * kappa * step:
                g = max(0.0, g + min(x, CUSUM_CLIP) - kappa)
                hit |= g > h
            assert hit == decided, (dt, size, kappa)
    assert decidable_kappa(np.ones(n), arl0) == CUSUM_KAPPA
    assert decidable_kappa(None, arl0) == CUSUM_KAPPA
    if dt >= 1.0:
        assert kappa > 2 * CUSUM_KAPPA      # a step is absorbed within a few samples


def test_cusum_runs_a_second_reference_for_steps_when_the_tracker_is_short():
    """fit_cusum: with a tracker that absorbs a step within a few samples (5-s sampling)
    the rule keeps CUSUM_KAPPA for repeated misfits and adds the decidable reference for
    steps, each on half the rate (Siegmund h of twice the run length); with a persistent
    step (no tracker, or the 10-Hz level tracker) one reference of CUSUM_KAPPA on the
    whole rate."""
    from rcatool.diagnosis.detection import (CUSUM_KAPPA, KAPPA_SPACING, decidable_kappa,
                                             fit_cusum, siegmund_h)
    from rcatool.signal.drift import tracker_tau
    rng = np.random.default_rng(3)
    base = rng.normal(0.0, 0.05, 2000)
    dt, rate = 5.0, 2.5e-4
    tau = tracker_tau(120.0, dt)
    unit = np.concatenate([np.zeros(4), np.ones(int(10 * tau / dt))])
    out = np.empty_like(unit)
    trend_chunk(unit, out, 1, new_trend_state(dt, tau))
    arl0 = 3600.0 / dt / (rate / 2)
    m = fit_cusum(base, dt, 1e-6, rate, out[4:])
    kd = decidable_kappa(out[4:], arl0)
    assert kd >= KAPPA_SPACING * CUSUM_KAPPA
    assert [r[0] for r in m.references] == [CUSUM_KAPPA, kd]
    assert m.h == pytest.approx(siegmund_h(CUSUM_KAPPA, 2 * arl0))
    assert m.step_h == pytest.approx(siegmund_h(kd, 2 * arl0))
    assert m.step_shift == pytest.approx(m.min_shift * kd / CUSUM_KAPPA)
    one = fit_cusum(base, dt, 1e-6, rate, np.ones(1000))
    assert [r[0] for r in one.references] == [CUSUM_KAPPA]
    assert one.h == pytest.approx(siegmund_h(CUSUM_KAPPA, arl0))
    assert one.step_shift == one.min_shift


@pytest.mark.parametrize("n", [25, 2500])
def test_cusum_keeps_the_scatter_it_bounds_and_the_samples_it_came_from(n):
    """fit_cusum on white noise of std 0.05 without AR terms: ``spread`` is the estimate
    (within its sampling error), ``n`` the samples, and ``bound`` (here ``sigma_w``) their
    99 % upper bound ``spread * sqrt((n - 1) / chi2_0.01(n - 1))``: 1.46 times at 25
    samples, ~1.03 at 2500 (what a report names as a bound from few baseline samples)."""
    from rcatool.diagnosis.detection import chi2_ppf, fit_cusum
    rng = np.random.default_rng(11)
    m = fit_cusum(rng.normal(0.0, 0.05, n), 5.0, 1e-6, 2.5e-4)
    assert m.n == n - len(m.phi)
    k = m.n
    assert m.bound == pytest.approx(m.spread * math.sqrt((k - 1) / chi2_ppf(0.01, k - 1)))
    assert m.sigma_w == m.bound               # the floor (1e-6) does not bind here
    assert abs(m.spread - 0.05) <= 4.0 * 0.05 / math.sqrt(k)
    assert (m.bound / m.spread > 1.4) == (n == 25)
