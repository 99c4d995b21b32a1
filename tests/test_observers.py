"""Observer banks, detection rules and the isolation fit's building blocks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rcatool.model.actuator import simulate_valve
from rcatool.diagnosis.detection import (CUSUM_CLIP, DetectionSettings, cusum_chunk, filtered,
                                         fit_cusum, fit_flow_thresholds, median_chunk, siegmund_h)
from rcatool.model.faults import CAUSE_IDS
from rcatool.signal.noise import fit_ar, whitened
from rcatool.diagnosis.observers import design_observer, run_detection_observer, run_rca_bank
from rcatool.model.plant import default_plant
from rcatool.model.simulate import make_command

PLANT = default_plant()
DT = 0.1


@pytest.mark.parametrize("name", ["process", "utility"])
@pytest.mark.parametrize("speedup", [1.0, 2.0, 4.0])
def test_observer_design_is_stable_with_lyapunov_certificate(name, speedup):
    d = design_observer(PLANT.valve(name), DT, speedup=speedup)
    assert np.all(np.abs(d.poles) < 1)
    # slow pole placed at speedup x the valve's slow pole (-4.08 1/s)
    assert d.poles_ct.max() == pytest.approx(-4.0815 * speedup, rel=1e-3)
    assert np.all(np.linalg.eigvalsh(d.P) > 0)
    assert np.allclose(d.P, d.P.T)


def test_residual_dc_fraction_matches_a_simulated_bias():
    v = PLANT.valve("process")
    d = design_observer(v, DT)
    pc = np.full(3000, v.pc_nominal)
    _, F = simulate_valve(pc, DT, v)
    bias = 0.1 * v.flow_nominal
    Fh, _, _ = run_detection_observer(d, pc, F + bias)
    r = (F + bias - Fh)[-1]
    assert r / bias == pytest.approx(d.residual_dc_fraction, rel=1e-6)
    assert 0 < d.residual_dc_fraction < 1


@pytest.mark.parametrize("name", ["process", "utility"])
@pytest.mark.parametrize("cause,rel", [("stem_friction", 1.0), ("pressure_drop", 0.3),
                                       ("pneumatic_leak", 0.08), ("spring_stiffness", -0.25)])
def test_matched_rca_observer_converges_to_the_true_change(name, cause, rel):
    assert_matched_observer_converges(PLANT.valve(name), cause, rel)


def assert_matched_observer_converges(v, cause: str, rel: float) -> None:
    """Valve ``v`` under +-10 % PRBS with ``cause``'s parameter changed by ``rel`` of its
    nominal value from the start: the RCA bank's observer of that cause adapts to the change
    within 5 % and tracks the flow best over the last 50 s (model notes §4)."""
    n = 3000
    pc = make_command("prbs", v.pc_nominal, 0.1, 5.0, n, DT, np.random.default_rng(1))
    nominal = {"stem_friction": v.mu, "pressure_drop": v.dP, "pneumatic_leak": v.pc_nominal,
               "spring_stiffness": v.k}[cause]
    kw = {"stem_friction": "dmu", "pressure_drop": "ddP", "pneumatic_leak": "dpc",
          "spring_stiffness": "dk"}[cause]
    change = rel * nominal
    _, F = simulate_valve(pc, DT, v, **{kw: change})
    bank = run_rca_bank(design_observer(v, DT), pc, F, 0)
    i = CAUSE_IDS.index(cause)
    assert bank.v_hat[i, -1] == pytest.approx(change, rel=0.05)
    rms = np.sqrt(np.mean(bank.residual(F)[:, -500:] ** 2, axis=1))
    # the matched observer tracks the data best (model notes §4)
    assert np.argmin(rms) == i


def white_residual(n, sigma, seed):
    return sigma * np.random.default_rng(seed).standard_normal(n)


def _median_state(th):
    sc = th.scales
    w = max(x.window_n for x in sc)
    return (np.array([x.center for x in sc]), np.array([x.threshold for x in sc]),
            np.array([x.window_n for x in sc], dtype=np.int64),
            np.zeros((len(sc), w), dtype=np.int64), np.zeros((len(sc), 5), dtype=np.int64),
            np.zeros(len(sc), dtype=np.int64))


def detect(e, th, begin, persist=2, chunk=None):
    """The flow rules (median scales, then CUSUM) from sample ``begin``: earliest alarm
    index or None, fed in chunks of ``chunk`` samples."""
    c, t, w, ring, counts, run = _median_state(th)
    m = th.cusum
    st, hist = np.zeros(5), np.zeros(max(1, len(m.phi)))
    x = np.ascontiguousarray(e[begin:])
    step = chunk or x.size
    best = None
    for a in range(0, x.size, step):
        j, i = median_chunk(x[a:a + step], c, t, w, persist, ring, counts, run)
        if j >= 0:
            best = a + i + begin
            break
    for a in range(0, x.size, step):
        i, _ = cusum_chunk(x[a:a + step], m.center, m.phi, m.sigma_w, m.kappa, CUSUM_CLIP, m.h,
                           st, hist)
        if i >= 0:
            k = a + i + begin
            best = k if best is None else min(best, k)
            break
    return best


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_no_alarm_on_an_hour_of_healthy_white_residual(seed):
    e = white_residual(36000, 1e-8, seed)
    th = fit_flow_thresholds(e[:3000], 0, DT, floor=1e-12)
    assert detect(e, th, 3000) is None


def test_a_single_spike_is_not_an_alarm_but_a_step_is():
    e = white_residual(6000, 1e-8, 7)
    th = fit_flow_thresholds(e[:3000], 0, DT, floor=1e-12)
    spiked = e.copy()
    spiked[4000] = 1e-6  # 100 sigma, one sample
    assert detect(spiked, th, 3000) is None
    stepped = e.copy()
    stepped[4000:] += 1e-7
    alarm = detect(stepped, th, 3000)
    assert alarm is not None and 4000 <= alarm <= 4010


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_median_rule_is_the_running_median_beyond_its_threshold(seed):
    """median_chunk's exceedance counts give the samples where the trailing running median
    (:func:`filtered`) lies beyond its threshold, for odd windows without missing samples,
    in any chunking; with missing samples, where more than half the window is valid."""
    rng = np.random.default_rng(seed)
    n = 4000
    e = np.cumsum(rng.normal(0, 1.0, n)) * 0.05 + rng.normal(0, 1.0, n)
    for w, thr in ((3, 1.5), (11, 1.0), (51, 0.8)):
        med = filtered(e, w)
        beyond = np.nan_to_num(np.abs(med), nan=0.0) > thr
        first = next((i for i in range(1, n) if beyond[i] and beyond[i - 1]), None)
        for chunk in (n, 997, 13):
            state = (np.array([0.0]), np.array([thr]), np.array([w], dtype=np.int64),
                     np.zeros((1, w), dtype=np.int64), np.zeros((1, 5), dtype=np.int64),
                     np.zeros(1, dtype=np.int64))
            got = None
            for a in range(0, n, chunk):
                j, i = median_chunk(e[a:a + chunk], *state[:3], 2, *state[3:])
                if j >= 0:
                    got = a + i
                    break
            assert got == (None if first is None else first - 1), (w, chunk)
    x = np.zeros(30)
    x[10:30] = 5.0
    x[12:17] = np.nan                                   # 5 of a 9-window missing at 16
    st = (np.array([0.0]), np.array([1.0]), np.array([9], dtype=np.int64),
          np.zeros((1, 9), dtype=np.int64), np.zeros((1, 5), dtype=np.int64),
          np.zeros(1, dtype=np.int64))
    j, i = median_chunk(x, *st[:3], 1, *st[3:])
    # the window ending at sample k holds k-8..k and needs >= 5 valid samples, more
    # than half of them beyond: k = 20 holds 12..20 (valid 17..20: 4, too few); k = 21
    # holds 13..21 (valid 17..21: 5, all beyond)
    assert (j, i) == (0, 21)


def test_cusum_catches_a_small_persistent_shift_the_medians_miss():
    e = white_residual(20000, 1.0, 11)
    model = fit_cusum(e[:3000], DT, 1e-9, 1e-3)
    e[10000:] += 0.7  # 0.7 sigma: far below any median threshold
    st, hist = np.zeros(5), np.zeros(max(1, len(model.phi)))
    i, z = cusum_chunk(e[3000:], model.center, model.phi, model.sigma_w, model.kappa,
                       CUSUM_CLIP, model.h, st, hist)
    assert 10000 <= i + 3000 <= 11000
    assert z + 3000 >= 9900  # the CUSUM's onset estimate is near the change


def test_siegmund_interval_grows_with_the_run_length():
    h1, h2 = siegmund_h(0.5, 1e4), siegmund_h(0.5, 1e8)
    assert 0 < h1 < h2
    # h solves Siegmund's ARL0 = (exp(2 k b) - 2 k b - 1) / (2 k^2), b = h + 1.166
    for kappa, arl0 in ((0.5, 1e4), (0.25, 3.6e7), (1.0, 1e3)):
        b = siegmund_h(kappa, arl0) + 1.166
        arl = (math.exp(2 * kappa * b) - 2 * kappa * b - 1) / (2 * kappa ** 2)
        assert arl == pytest.approx(arl0, rel=1e-9)


def test_trailing_median_is_causal_and_spike_proof():
    e = np.zeros(50)
    e[20] = 100.0
    f = filtered(e, 3)
    assert np.nanmax(np.abs(f)) == 0.0
    e[30:] = 1.0
    f = filtered(e, 3)
    assert f[30] == 0.0 and f[31] == 1.0  # needs 2 of 3 samples, never looks ahead


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fit_ar_recovers_ar2_coefficients_and_whitens(seed):
    from scipy.signal import lfilter
    w = np.random.default_rng(seed).standard_normal(20000)
    x = lfilter([1.0], [1.0, -1.5, 0.6], w)
    phi = fit_ar(x)
    assert phi[:2] == pytest.approx([1.5, -0.6], abs=0.03)
    ww, ok = whitened(x, phi)
    assert np.std(ww[ok]) == pytest.approx(1.0, rel=0.03)
    assert abs(np.corrcoef(ww[ok][1:], ww[ok][:-1])[0, 1]) < 0.03


def test_detection_settings_budget_is_respected_in_thresholds():
    e = white_residual(6000, 1.0, 3)
    loose = fit_flow_thresholds(e[:3000], 0, DT, 1e-12, DetectionSettings(false_alarm_rate_per_h=1.0))
    strict = fit_flow_thresholds(e[:3000], 0, DT, 1e-12,
                                 DetectionSettings(false_alarm_rate_per_h=1e-4))
    for a, b in zip(loose.scales, strict.scales):
        assert b.threshold >= a.threshold
    assert strict.cusum.h > loose.cusum.h
