"""The decision rule and its nuisance model, against hand-derived values (docs/decision.md)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rcatool.diagnosis.decision import (ALPHA, MIN_FRICTION_FRACTION, CHECKS, confirm_threshold,
                                        decide, healthy_band_reach, immaterial, material_change,
                                        rank_threshold)
from rcatool.diagnosis.fits import CandidateFit, WindowFits
from rcatool.diagnosis.nuisance import NuisanceTransform
from rcatool.model.faults import CAUSE_IDS, steady_flow_fraction
from rcatool.model.plant import default_plant

VALVE = default_plant().valve("process")


def test_thresholds_are_chi_square_quantiles():
    # chi2(1) upper quantile = (Phi^-1(1 - p/2))^2; p = 1e-3 -> 3.2905^2
    assert rank_threshold() == pytest.approx(3.290527 ** 2, rel=1e-6)
    # Bonferroni: M = 720 hypotheses -> p = 1e-3/720 = 1.389e-6 -> z = 4.826593
    assert confirm_threshold(720) == pytest.approx(4.826593 ** 2, rel=1e-6)
    assert confirm_threshold(0.5) == rank_threshold()      # never below one hypothesis
    assert ALPHA == 1e-3


def test_material_change_inverts_the_steady_flow_fraction():
    f = 0.005
    for cause in ("pressure_drop", "pneumatic_leak", "spring_stiffness"):
        d = material_change(VALVE, cause, f)
        assert steady_flow_fraction(VALVE, cause, d) == pytest.approx(f, rel=1e-9)
    assert material_change(VALVE, "stem_friction", f) == MIN_FRICTION_FRACTION * VALVE.mu
    # hand values: dP (1.005^2 - 1) = 0.010025 dP; k (1/0.995 - 1) = 0.0050251 k
    assert material_change(VALVE, "pressure_drop", f) == pytest.approx(0.010025 * VALVE.dP)
    assert material_change(VALVE, "spring_stiffness", f) == pytest.approx(0.00502513 * VALVE.k)


def test_stiction_matters_beyond_what_a_healthy_dead_band_can_look_like():
    # a 1 % dead band is Fc1 = k X_full / 200 = Aa pc_max / 200 (X_full = Aa pc_max / k),
    # hand-derived from 2 Fc / k = 1 % of X_full
    fc1 = VALVE.Aa * VALVE.pc_max / 200.0
    # frictionless model (band unidentified): a healthy 1 % band's first reversal is fitted
    # as up to 2 D_h - 0 = 2 %, so the change that matters takes the band to 2 %
    assert healthy_band_reach(VALVE) == pytest.approx(2.0)
    assert material_change(VALVE, "stiction", 0.005) == pytest.approx(2.0 * fc1)
    assert immaterial(VALVE, _fit("stiction", 0.6 * fc1, 0.0), 0.005)      # 0.6 %: healthy
    assert immaterial(VALVE, _fit("stiction", 1.9 * fc1, 0.0), 0.005)      # 1.9 %: can be
    assert not immaterial(VALVE, _fit("stiction", 3.0 * fc1, 0.0), 0.005)  # 3 %: stiction
    # a model with a calibrated 0.6 % band: up to 2 - 0.6 = 1.4 %, so +0.8 % matters
    cal = dataclasses.replace(VALVE, coulomb_friction=0.6 * fc1, static_friction=0.6 * fc1)
    assert healthy_band_reach(cal) == pytest.approx(1.4)
    assert material_change(cal, "stiction", 0.005) == pytest.approx(0.8 * fc1)
    assert immaterial(cal, _fit("stiction", 0.7 * fc1, 0.0), 0.005)
    assert not immaterial(cal, _fit("stiction", 0.9 * fc1, 0.0), 0.005)
    sticky = dataclasses.replace(VALVE, coulomb_friction=2 * fc1, static_friction=2 * fc1)
    # already beyond the healthy band: a tenth of its Fc matters
    assert healthy_band_reach(sticky) == pytest.approx(1.0)
    assert material_change(sticky, "stiction", 0.005) == pytest.approx(0.2 * fc1)


def _fit(cause, delta, J, onset=500, curvature=1.0, ramp=0.0):
    return CandidateFit(cause=cause, delta=delta, onset_index=onset, ramp_s=ramp, J=J, n=1000,
                        curvature=curvature, residual_rms=0.02)


def _fits(Js, deltas=None, onsets=None, curvature=1.0, J0=1400.0, n=1000):
    deltas = deltas or {}
    onsets = onsets or {}
    # a cause the test leaves out of Js is given no evidence (J = J0)
    cands = tuple(_fit(c, deltas.get(c, 0.1 * VALVE.dP), Js.get(c, J0), onsets.get(c, 500),
                       curvature) for c in CAUSE_IDS)
    return WindowFits(candidates=cands, ramps=(None,) * len(CAUSE_IDS), J0=J0, n=n,
                      window=(0, 1200),
                      commands_moved=True, problem=None)


def test_confirmed_with_the_candidate_set_and_posterior_confidence():
    eta = confirm_threshold(len(CAUSE_IDS) * 100)
    Js = {"stem_friction": 1390.0, "pressure_drop": 990.0, "pneumatic_leak": 995.0,
          "spring_stiffness": 1100.0}
    v = decide(_fits(Js), VALVE, 600, 100, 0.005)
    assert v.kind == "confirmed" and v.best.cause == "pressure_drop"
    assert v.inflation == 1.0                       # J_best / n < 1
    assert v.statistic == pytest.approx(1400.0 - 990.0)
    assert v.threshold == pytest.approx(eta)
    # the leak is 5 < eta_1 = 10.83 behind: not ruled out; the spring is 110 behind
    assert v.ambiguous_with == ("pneumatic_leak",)
    # posterior weights exp(-J/2): pressure_drop vs leak = 1 : exp(-2.5)
    assert v.confidence == pytest.approx(1 / (1 + math.exp(-2.5)), rel=1e-9)
    assert [c.cause for c in v.candidates][:2] == ["pressure_drop", "pneumatic_leak"]


def test_variance_inflation_when_the_best_fit_leaves_more_than_noise():
    # J_best / n = 2: every likelihood ratio is halved
    Js = {"stem_friction": 2390.0, "pressure_drop": 2000.0, "pneumatic_leak": 2015.0,
          "spring_stiffness": 2100.0}
    v = decide(_fits(Js, J0=2400.0), VALVE, 600, 100, 0.005)
    assert v.inflation == pytest.approx(2.0)
    assert v.statistic == pytest.approx(200.0)
    # 15 / 2 = 7.5 < 10.83: still a rival
    assert "pneumatic_leak" in v.ambiguous_with
    assert v.delta_std(v.best) == pytest.approx(math.sqrt(2.0))   # curvature 1, kappa 2


def test_dismissed_only_with_power_else_undetermined():
    from rcatool.diagnosis.decision import POWER, required_evidence
    from rcatool.diagnosis.detection import norm_isf
    Js = {c: 995.0 for c in CAUSE_IDS}
    eta = confirm_threshold(len(CAUSE_IDS) * 100)
    # confirmed with probability POWER when sqrt(lambda) = sqrt(eta) + z_POWER
    assert required_evidence(eta) == pytest.approx((math.sqrt(eta) + norm_isf(1 - POWER)) ** 2)
    assert POWER == 0.95 and norm_isf(0.05) == pytest.approx(1.644854, rel=1e-6)
    # a reference change of 0.010025 dP = 601.5 Pa gives 601.5^2 c of evidence at curvature c
    strong = decide(_fits(Js, J0=1000.0, curvature=1.0), VALVE, 600, 100, 0.005)
    assert strong.kind == "dismissed" and strong.power > required_evidence(eta)
    # the weakest cause bounds the claim: with one curvature for all, the smallest reference
    # (the spring: k (1/0.995 - 1) = 30.6 N/m; friction's is a doubling, 1500 N s/m)
    ref2 = min(material_change(VALVE, c, 0.005) ** 2 for c in CAUSE_IDS
               if c not in ("stem_friction", "stiction"))
    assert ref2 == pytest.approx(material_change(VALVE, "spring_stiffness", 0.005) ** 2)
    edge = required_evidence(eta) / ref2
    weak = decide(_fits(Js, J0=1000.0, curvature=0.9 * edge), VALVE, 600, 100, 0.005)
    # "weak": the engine judges a longer window, and calls the stretch undetermined when
    # it cannot widen it
    assert weak.kind == "weak" and eta < weak.power < required_evidence(eta)
    assert "cannot tell" in weak.reason


class _BandProblem:
    """A stand-in fit problem whose change of each cause shows only beyond a dead band:
    ``w(Delta) = (|Delta| - band)+ sign(Delta) s`` after the onset, ``s`` = ``a`` per sample
    (so its linearisation at Delta = 0 sees nothing where the band is not zero)."""

    def __init__(self, bands, a=1.0, n=1200):
        self.a, self.b, self.bands, self.amp = 0, n, bands, a
        self.ctx = type("Ctx", (), {"dt": 0.1})()
        self.bounds = {c: (-1e9, 1e9, 1.0) for c in CAUSE_IDS}
        self.steps = {c: 1e-3 for c in CAUSE_IDS}

    def correlation_factor(self, fit, block_n):
        return 1.0

    def objective_all_along(self, valve):
        return self.J_best + 1e3        # no healthy dead band explains this window

    def distance(self, ci, delta, onset, ramp_n, delta_b=0.0, onset_b=0):
        d = self.wres(ci, delta, onset, ramp_n)[0] - self.wres(ci, delta_b, onset_b, ramp_n)[0]
        return float(d @ d)

    def distance_without(self, ci, delta, onset):
        return {}                       # no nuisances

    def wres(self, ci, delta, onset, ramp_n, stop=None):
        w = np.zeros(self.b)
        shown = max(0.0, abs(delta) - self.bands.get(CAUSE_IDS[ci], 0.0))
        w[max(onset, 0):] = math.copysign(shown, delta) * self.amp
        return w, np.ones(self.b, dtype=bool)


def test_power_is_the_evidence_of_the_replayed_reference_change():
    # a spring change shows only beyond half its reference size (a stem stuck in its dead
    # band absorbs the rest): the evidence of the reference change is (ref/2)^2 a^2 (n - k)
    # for an onset at k (the earliest of the evidence's onsets, the alarm here), a quarter of
    # its linearisation ref^2 a^2 (n - k); the spring is then the weakest cause and bounds
    # the power, and the window is not dismissed though the linearisation would be
    from rcatool.diagnosis.decision import reference_change, required_evidence
    eta = confirm_threshold(len(CAUSE_IDS) * 100)
    ref = reference_change(VALVE, "spring_stiffness", 0.005)
    n, alarm = 1200, 600
    amp = math.sqrt(2.0 * required_evidence(eta) / (ref ** 2 * (n - alarm)))  # linear: 2x
    Js = {c: 995.0 for c in CAUSE_IDS}
    fits = dataclasses.replace(_fits(Js, J0=1000.0), problem=_BandProblem(
        {"spring_stiffness": 0.5 * ref}, a=amp, n=n))
    # (the other causes' references, in their own units, are far larger than the spring's)
    v = decide(fits, VALVE, alarm, 100, 0.005)
    assert v.power == pytest.approx(0.25 * ref ** 2 * amp ** 2 * (n - alarm), rel=1e-9)
    assert v.power == pytest.approx(0.5 * required_evidence(eta), rel=1e-9)
    assert v.kind == "weak"
    # without the band the same window has twice the evidence it needs: dismissed
    fits = dataclasses.replace(fits, problem=_BandProblem({}, a=amp, n=n))
    v = decide(fits, VALVE, alarm, 100, 0.005)
    assert v.kind == "dismissed" and v.power == pytest.approx(2.0 * required_evidence(eta))


def test_named_checks_later_and_immaterial():
    Js = {"stem_friction": 1390.0, "pressure_drop": 990.0, "pneumatic_leak": 1200.0,
          "spring_stiffness": 1100.0}
    later = decide(_fits(Js, onsets={"pressure_drop": 900}), VALVE, 600, 100, 0.005)
    assert later.kind == "later" and "after the alarm" in later.reason
    tiny = decide(_fits(Js, deltas={"pressure_drop": 0.001 * VALVE.dP}), VALVE, 600, 100, 0.005)
    assert tiny.kind == "dismissed" and "accuracy" in tiny.reason
    assert immaterial(VALVE, _fit("stem_friction", 0.05 * VALVE.mu, 0.0), 0.005)
    assert not immaterial(VALVE, _fit("stem_friction", 0.2 * VALVE.mu, 0.0), 0.005)
    assert [name for name, _ in CHECKS] == ["started_after_alarm", "later_on_a_healthy_band",
                                            "too_little_before",
                                            "not_a_change_point", "immaterial", "healthy_band",
                                            "without_power"]
    assert all(why for _, why in CHECKS)


def test_nuisance_transform_is_the_marginal_likelihood():
    """||T r||^2 = r' (I + B P B')^-1 r (Woodbury), the projection as P grows, the
    identity as P shrinks."""
    rng = np.random.default_rng(1)
    n, q = 300, 3
    S = rng.normal(size=(n, q))
    P = np.diag([0.5, 2.0, 0.1]) ** 2
    sigma = 0.7
    T = NuisanceTransform(S, P, np.zeros(0), sigma)
    r = rng.normal(size=n)
    ok = np.ones(n, dtype=bool)
    B = S / sigma
    J = float(r @ np.linalg.solve(np.eye(n) + B @ P @ B.T, r))
    w = T.apply(r, ok)
    assert float(w @ w) == pytest.approx(J, rel=1e-9)
    # = min over nu of ||r - B nu||^2 + nu' P^-1 nu at nu = (B'B + P^-1)^-1 B'r
    nu = np.linalg.solve(B.T @ B + np.linalg.inv(P), B.T @ r)
    assert J == pytest.approx(float((r - B @ nu) @ (r - B @ nu) + nu @ np.linalg.solve(P, nu)),
                              rel=1e-9)
    assert np.allclose(T.estimate(r, ok), nu)
    wide = NuisanceTransform(S, P * 1e12, np.zeros(0), sigma).apply(r, ok)
    proj = r - B @ np.linalg.lstsq(B, r, rcond=None)[0]
    assert np.allclose(wide, proj, atol=1e-5)
    narrow = NuisanceTransform(S, P * 1e-14, np.zeros(0), sigma).apply(r, ok)
    assert np.allclose(narrow, r, atol=1e-6)


def test_evidence_with_a_nuisance_left_out_is_that_of_the_other_columns():
    """``NuisanceTransform.evidence``: with every column, ``d' (I + B P B')^-1 d`` (the
    squared norm of the transform); without a group, the transform built from the other
    columns and their prior block; without every group (no columns left), ``d'd``."""
    rng = np.random.default_rng(3)
    n = 200
    S = rng.normal(size=(n, 4))
    P = np.diag([0.3, 1.5, 0.2, 0.8]) ** 2
    P[2, 3] = P[3, 2] = 0.5 * math.sqrt(P[2, 2] * P[3, 3])
    groups = ("hA", "Cv", "inlet", "inlet")
    sigma = 0.5
    T = NuisanceTransform(S, P, np.zeros(0), sigma, groups)
    d = rng.normal(size=n)
    ok = np.ones(n, dtype=bool)
    full = T.apply(d, ok)
    assert T.evidence(d, ok) == pytest.approx(float(full @ full), rel=1e-9)
    for g, keep in (("inlet", [0, 1]), ("hA", [1, 2, 3])):
        sub = NuisanceTransform(S[:, keep], P[np.ix_(keep, keep)], np.zeros(0), sigma)
        w = sub.apply(d, ok)
        assert T.evidence(d, ok, without=g) == pytest.approx(float(w @ w), rel=1e-9)
        # taking a nuisance as exact can only add evidence
        assert T.evidence(d, ok, without=g) >= T.evidence(d, ok) - 1e-9
    only = NuisanceTransform(S[:, :1], P[:1, :1], np.zeros(0), sigma, ("hA",))
    assert only.evidence(d, ok, without="hA") == pytest.approx(float(d @ d), rel=1e-12)
    with pytest.raises(ValueError):        # unnamed columns: nothing to leave out
        NuisanceTransform(S, P, np.zeros(0), sigma).evidence(d, ok, without="hA")


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_change_s_evidence_without_each_nuisance_brackets_its_evidence(seed):
    """``FitProblem.distance_without`` on a 180-s window with an unlogged inlet (prior 0.5
    K, wander 0.3 K): with all nuisances the change's evidence is :meth:`distance`'s; each
    nuisance taken as exact adds to it, and all of them exact adds most."""
    v, fits = _band_window(seed, 0.0, fault=False)
    prob = fits.problem
    ci = CAUSE_IDS.index("pneumatic_leak")
    delta = -0.02 * v.pc_nominal
    ev = prob.distance_without(ci, delta, 900)
    base = prob.distance(ci, delta, 900, 0.0)
    assert set(ev) == {"hA", "Cv", "sensor_tau", "pc_offset", "inlet", "every"}
    for g, e in ev.items():
        assert base - 1e-6 * base <= e <= ev["every"] + 1e-6 * ev["every"], (g, e, base)
    assert ev["every"] > base


class _Imitated:
    """A stand-in fit problem whose reference change has the evidence ``ev`` (per nuisance
    taken as exact, ``every``: all) at any onset."""

    def __init__(self, ev):
        from rcatool.diagnosis.nuisance import NuisancePrior
        self.ev, self.a, self.b = ev, 0, 1000
        self.prior = NuisancePrior(hA=0.05, Cv=0.05, inlet=0.5, wander=0.3, sensor_tau=0.5,
                                   source="data sheet", inlet_tag="Tui")

    def distance_without(self, ci, delta, onset):
        return dict(self.ev)


@pytest.mark.parametrize("ev, says", [
    ({"hA": 2.0, "Cv": 3.0, "inlet": 40.0, "every": 45.0}, "log Tui to tell them apart"),
    ({"hA": 30.0, "Cv": 3.0, "inlet": 4.0, "every": 45.0}, "the heat-transfer coefficient hA"),
    ({"hA": 9.0, "Cv": 8.0, "inlet": 4.0, "every": 45.0}, "together would look the same"),
    ({"hA": 2.0, "Cv": 3.0, "inlet": 4.0, "every": 5.0}, "within the noise"),
])
def test_what_hides_a_change_is_the_nuisance_whose_removal_would_show_it(ev, says):
    """``imitated_by`` with 20 chi-square units needed: the nuisance whose removal alone
    brings the evidence there is named (with the inlet to log, or the calibration that
    narrows a constant); the two largest when only all together do; the noise when even
    an exact model falls short."""
    from rcatool.diagnosis.decision import imitated_by
    fits = WindowFits(candidates=(), ramps=(), J0=0.0, n=1000, window=(0, 1000),
                      commands_moved=True, problem=_Imitated(ev))
    why = imitated_by(fits, 0, 1.0, [100, 500], 20.0)
    assert says in why, why
    if "together" in why:
        assert "hA" in why and "Cv" in why and "inlet" not in why


class _Problem:
    """A stand-in fit problem whose objective for a change starting at ``onset`` is
    ``J_best + slope * max(0, onset - best_onset)`` (what started_after_alarm asks)."""

    def __init__(self, best_onset, J_best, slope, n=1200):
        self.a, self.b = 0, n
        self.best_onset, self.J_best, self.slope = best_onset, J_best, slope
        self.calls = []

    def fit_delta(self, ci, onset, ramp_n, stop=None, start=None):
        self.calls.append((ci, onset, ramp_n))
        return start, self.J_best + self.slope * max(0, onset - self.best_onset), 1000, 1.0


@pytest.mark.parametrize("slope, later", [(0.01, True), (1.0, False)])
def test_started_after_alarm_when_the_data_cannot_place_the_change_before_it(slope, later):
    from rcatool.diagnosis.decision import ONSET_RESOLUTION_S, started_after_alarm
    dt = 0.1
    alarm = 600
    best = _fit("pneumatic_leak", 5e4, 900.0, onset=590, ramp=90.0)
    prob = _Problem(590, 900.0, slope)
    fits = WindowFits(candidates=(best,), ramps=(None,), J0=2000.0, n=1000, window=(0, 1200),
                      commands_moved=True, problem=prob)
    why = started_after_alarm(fits, best, alarm, dt, 1.0, rank_threshold())
    # the same ramp starting one onset resolution after the alarm: J rises by slope * 20
    late = alarm + int(round(ONSET_RESOLUTION_S / dt))
    assert prob.calls == [(CAUSE_IDS.index("pneumatic_leak"), late, 900.0)]
    assert bool(why) is later
    assert (slope * (late - 590) < rank_threshold()) is later


def test_started_after_alarm_by_the_fitted_onset_alone():
    from rcatool.diagnosis.decision import started_after_alarm
    best = _fit("pressure_drop", 1e4, 900.0, onset=650)
    fits = WindowFits(candidates=(best,), ramps=(None,), J0=2000.0, n=1000, window=(0, 1200),
                      commands_moved=True, problem=None)
    assert "after the alarm" in started_after_alarm(fits, best, 600, 0.1, 1.0, rank_threshold())
    assert started_after_alarm(fits, _fit("pressure_drop", 1e4, 900.0, onset=605), 600, 0.1,
                               1.0, rank_threshold()) == ""



class _OnsetProblem:
    """A stand-in fit problem for the change-point checks: the best change's objective is
    ``J_best + slope * |onset - best_onset|`` (``older``: flat for onsets before
    ``best_onset``, as when the data before the onset cannot tell the change from one
    present all along), and the transformed residuals of different onsets differ (the data
    before an onset could tell, had the change started there)."""

    def __init__(self, best_onset, J_best, slope, older, n=1200):
        self.a, self.b = 0, n
        self.best_onset, self.J_best, self.slope, self.older = best_onset, J_best, slope, older
        self.ctx = type("Ctx", (), {"dt": 0.1})()
        self.bounds = {c: (-1e9, 1e9, 1.0) for c in CAUSE_IDS}
        self.steps = {c: 1e-3 for c in CAUSE_IDS}

    def correlation_factor(self, fit, block_n):
        return 1.0

    def fit_delta(self, ci, onset, ramp_n, stop=None, start=None):
        d = onset - self.best_onset
        return start, self.J_best + self.slope * (max(0, d) if self.older else abs(d)), 1000, 1.0

    def objective_all_along(self, valve):
        return self.J_best + 1e3        # no healthy dead band explains this window

    def distance(self, ci, delta, onset, ramp_n, delta_b=0.0, onset_b=0):
        d = self.wres(ci, delta, onset, ramp_n)[0] - self.wres(ci, delta_b, onset_b, ramp_n)[0]
        return float(d @ d)

    def wres(self, ci, delta, onset, ramp_n, stop=None):
        w = np.zeros(self.b)
        w[: max(onset, 0)] = 1.0
        w[max(onset, 0):] += delta
        return w, np.ones(self.b, dtype=bool)


@pytest.mark.parametrize("older", [True, False])
def test_a_change_as_good_from_the_window_start_widens_the_window(older):
    # G = 1100 >> eta and the change starts before the alarm; when the same change from
    # sample 1 fits as well, it may have begun before the window: the verdict is "older"
    # (the engine judges a window twice as long, undetermined when it cannot), not
    # confirmed; when the data before the onset contradict it (J(1) = 900 + 499), it is
    # confirmed
    best = _fit("pressure_drop", 0.1 * VALVE.dP, 900.0, onset=500)
    cands = tuple(best if c == "pressure_drop" else _fit(c, 0.0, 2000.0) for c in CAUSE_IDS)
    fits = WindowFits(candidates=cands, ramps=(None,) * len(CAUSE_IDS), J0=2000.0, n=1000,
                      window=(0, 1200), commands_moved=True,
                      problem=_OnsetProblem(500, 900.0, 1.0, older))
    v = decide(fits, VALVE, 600, 100, 0.005)
    if older:
        assert v.kind == "older" and "fits the data before its onset as well" in v.reason
    else:
        assert v.kind == "confirmed" and v.best.cause == "pressure_drop"


def _band_window(seed: int, band_percent: float, fault: bool):
    """A 180-s window of the utility valve under +-10 % steps, simulated with a healthy dead
    band of ``band_percent`` (Fs = 1.2 Fc) and judged with the frictionless data-sheet
    model; with ``fault`` a -25 % pressure drop at 100 s."""
    from rcatool.diagnosis.fits import FitProblem, fit_window
    from truth_context import utility_truth_context
    from rcatool.diagnosis.nuisance import NuisancePrior
    from rcatool.model.friction import coulomb_from_dead_band
    from rcatool.model.simulate import FaultSpec, Scenario, simulate
    model = default_plant()
    v = model.valve("utility")
    Fc = coulomb_from_dead_band(v, band_percent)
    true = dataclasses.replace(model, valves=(model.valves[0], dataclasses.replace(
        v, coulomb_friction=Fc, static_friction=1.2 * Fc)))
    faults = (FaultSpec("utility", "pressure_drop", 100.0, -0.25 * v.dP),) if fault else ()
    sim = simulate(Scenario(name="band", duration=200.0, noise=0.02, excitation="steps",
                            seed=seed, faults=faults), true)
    a, b = 100, 1900
    ctx, x0 = utility_truth_context(sim, model.process, a)
    prior = NuisancePrior(hA=0.05, Cv=0.05, inlet=0.5, wander=0.3, sensor_tau=0.5,
                          source="test", pc_offset=0.01)
    prob = FitProblem(v, sim.log["pc2"].to_numpy(), ctx, x0, np.zeros(0), 0.02, a, b, prior)
    return v, fit_window(prob, (10, 1700), 1000, max_ramp_s=100.0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_flow_step_a_healthy_dead_band_explains_is_not_a_fault(seed):
    """With a 0.8 % band the model does not know, the best flow change (a pressure drop,
    significant: G > eta_1) does not beat a band within the healthy reach there all along
    by the threshold eta it must beat no change by (the band is a nuisance of no change):
    the check names it. A -25 % pressure drop on the same valve beats every band."""
    from rcatool.diagnosis.decision import healthy_band
    eta1 = rank_threshold()
    eta = confirm_threshold(len(CAUSE_IDS) * 170.0)
    ci = CAUSE_IDS.index("pressure_drop")
    v, fits = _band_window(seed, 0.8, fault=False)
    pd = fits.candidates[ci]
    assert fits.J0 - pd.J > eta1
    assert "healthy dead band" in healthy_band(fits, v, pd, 1.0, eta)
    v, fits = _band_window(seed, 0.8, fault=True)
    v_fault = decide(fits, v, 1000, 170.0, 0.005)
    assert v_fault.kind == "confirmed"
    assert healthy_band(fits, v, fits.candidates[ci], 1.0, eta) == ""


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_no_change_hypothesis_is_maximised_over_the_healthy_friction(seed):
    """A 0.7 % band (Fs = 1.2 Fc) the model does not know, between the points of a coarse
    grid (the old 0.5, 1, 1.5, 2 %): the search finds it to 0.1 % of travel, and the
    no-change objective there is within 2 chi-square units of the true friction's (the
    ratio grid's 1.25 for the true 1.2), where the coarse grid's best at the model's
    Fs / Fc = 1 is 7-11 units worse (measured)."""
    from rcatool.diagnosis.decision import best_healthy_band
    from rcatool.model.friction import coulomb_from_dead_band
    v, fits = _band_window(seed, 0.7, fault=False)
    prob = fits.problem
    fc = coulomb_from_dead_band(v, 0.7)
    J_true = prob.objective_all_along(dataclasses.replace(v, coulomb_friction=fc,
                                                          static_friction=1.2 * fc))
    J, band, ratio = best_healthy_band(prob, v)
    assert abs(band - 0.7) <= 0.1 and ratio in (1.0, 1.25, 1.5)
    assert J <= J_true + 2.0
    coarse = min(prob.objective_all_along(dataclasses.replace(
        v, coulomb_friction=coulomb_from_dead_band(v, b),
        static_friction=coulomb_from_dead_band(v, b))) for b in (0.5, 1.0, 1.5, 2.0))
    assert coarse - J > 5.0


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_leak_on_a_valve_with_dry_friction_is_named_and_sized(seed):
    """A -20 kPa pneumatic leak on a utility valve with dry friction the plant file declares
    (Fc = 116 N, Fs = 1.2 Fc, the friction month plant's), +-10 % steps every 20 s: the
    objective has a kink at no change there (a stuck stem answers an offset of either
    sign), and the fits, which took their first slope from above only, named a pressure
    drop on seeds 0 and 1 and a spring on seed 2 (measured; the leak, sized -15.4 kPa on
    seed 0, in the candidate set on seed 1 only). Fitted from both sides of no change,
    the leak is named and sized within 10 %."""
    from truth_context import friction_month_utility
    from rcatool import diagnose
    from rcatool.model.simulate import FaultSpec, Scenario, simulate
    _, plant = friction_month_utility(default_plant())
    sim = simulate(Scenario(name="leak", duration=1800.0, noise=0.02, excitation="steps",
                            excitation_amp=0.1, excitation_period=20.0, seed=seed,
                            faults=(FaultSpec("utility", "pneumatic_leak", 600.0, -20e3),)),
                   plant)
    d = diagnose(sim.log, plant, calibrate=False)
    u = d.valve("utility")
    assert u.status == "faulty" and u.root_cause.cause == "pneumatic_leak", u.root_cause
    assert abs(u.root_cause.estimated_change + 20e3) <= 2e3
    assert d.valve("process").status == "healthy"


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_problem_on_another_model_keeps_its_window_data_and_nuisances(seed):
    """``FitProblem.on_model``: the same problem on the same model gives the same objective
    to rounding; cut at ``stop`` it is the window's first ``stop`` samples; on a model with
    the true 0.7 % band the no-change objective falls (measured on seed 0: 1774.5 against
    1874.3 chi-square units on the frictionless model, over 1800 samples)."""
    from rcatool.model.friction import with_dead_band
    v, fits = _band_window(seed, 0.7, fault=False)
    prob = fits.problem
    same = prob.on_model(v)
    assert same.objective_all_along(v) == pytest.approx(prob.objective_all_along(v), rel=1e-12)
    short = prob.on_model(v, 900)
    assert short.b - short.a == 900 and np.array_equal(short.y, prob.y[:900])
    banded = prob.on_model(with_dead_band(v, 0.7, 1.25))
    assert banded.two_sided and not prob.two_sided
    drop = prob.objective_all_along(v) - banded.objective_all_along(banded.valve)
    assert drop > 30.0, drop


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_healthy_band_inside_a_friction_change_is_the_one_before_its_onset(seed):
    """A stiction change fitted at 100 s on a frictionless model, over data whose valve has a
    0.7 % band (Fs = 1.2 Fc) all along: ``healthy_base`` finds that band's Fc (203 N) in
    the 90 s before the onset, within two of its 1-sigma and 0.1 % of travel; the other
    causes, and a model that has a healthy band, have none."""
    from rcatool.diagnosis.decision import healthy_base
    from rcatool.model.friction import coulomb_from_dead_band, with_dead_band
    v, fits = _band_window(seed, 0.7, fault=False)
    prob = fits.problem
    st = _fit("stiction", 500.0, 0.0, onset=900)
    base, sd = healthy_base(prob, v, st, 1.0)
    true = coulomb_from_dead_band(v, 0.7)
    assert abs(base - true) <= max(2.0 * sd, 1e-9) and abs(base - true) <= 0.1 * 290.0, (base, sd)
    assert 0.0 < sd <= 0.5 * true
    assert healthy_base(prob, v, _fit("pressure_drop", -0.1 * v.dP, 0.0, onset=900), 1.0) == (0.0, 0.0)
    banded = with_dead_band(v, 1.0, 1.2)
    assert healthy_base(prob.on_model(banded), banded, st, 1.0) == (0.0, 0.0)


def test_a_profiled_band_under_a_stiction_change_carries_its_1_sigma():
    """``profiled_base``: the band a stiction fit profiled over (``fit_at_healthy_band``) is
    its base, as uncertain as the bands within kappa of the best are wide. Hand values: a
    profile J = 10 + ((D - 0.4) / 0.1)^2 at Fs / Fc = 1 on a 0.05 % grid keeps D = 0.3 ..
    0.5 % within kappa = 1, a half-width of 0.1 % = 0.1 Aa pc_max / 200 N (1 % of travel
    is 2 Fc / k = X_full / 100); a better-fitting point at another ratio takes the ratio
    and its own grid. The flow-gain causes have no base."""
    from types import SimpleNamespace
    from rcatool.diagnosis.decision import profiled_base
    from rcatool.model.friction import with_dead_band
    fc1 = VALVE.Aa * VALVE.pc_max / 200.0
    banded = with_dead_band(VALVE, 0.4, 1.0)
    grid = [(round(0.2 + 0.05 * i, 2), 1.0, 10.0 + ((0.05 * i - 0.2) / 0.1) ** 2)
            for i in range(9)]
    probs = {"stiction": SimpleNamespace(valve=banded),
             "pneumatic_leak": SimpleNamespace(valve=banded)}
    fits = WindowFits((), (), 0.0, 0, (0, 0), True, problems=probs,
                      band_profiles={"stiction": tuple(grid), "pneumatic_leak": tuple(grid)})
    base, sd = profiled_base(fits, "stiction", VALVE, 1.0)
    assert base == pytest.approx(banded.coulomb_friction - VALVE.coulomb_friction, rel=1e-12)
    assert base == pytest.approx(0.4 * fc1, rel=1e-6)
    assert sd == pytest.approx(0.1 * fc1, rel=1e-6)
    # a wider kappa widens it: J <= 14 keeps 0.2 .. 0.6 %
    assert profiled_base(fits, "stiction", VALVE, 4.0)[1] == pytest.approx(0.2 * fc1, rel=1e-6)
    # the best point at Fs / Fc = 1.25, alone on its grid: half the grid's step
    other = dataclasses.replace(fits, band_profiles={"stiction": (*grid, (0.45, 1.25, 9.0))})
    assert profiled_base(other, "stiction", VALVE, 1.0)[1] == pytest.approx(0.025 * fc1, rel=1e-6)
    assert profiled_base(fits, "pneumatic_leak", VALVE, 1.0) == (0.0, 0.0)


def test_the_dead_band_prior_is_a_calibrations_band_else_the_data_sheets():
    """The healthy dead band's prior (``NuisancePrior.dead_band``, ``dead_band_sd``, % of
    travel), which ``fit_at_healthy_band`` profiles each cause within: a band the
    calibration fitted is the prior's mean, its 1-sigma at least the model's stated
    accuracy (0.05 %); a band held at its bound, or no calibration, leaves the mean to the
    model's own band and the data sheet's 0.5 %."""
    from rcatool.diagnosis.nuisance import ACCURACY_SD, nuisance_prior
    from rcatool.model.plant import DATASHEET_SD
    plant = default_plant()
    rows = [{"name": "dead_band_process", "nominal": 0.0, "value": 0.548, "std": 0.181,
             "status": "fitted"},
            {"name": "dead_band_utility", "nominal": 0.0, "value": 0.3, "std": 0.01,
             "status": "conditional"}]
    p = nuisance_prior(plant, 0, False, rows, "test")
    u = nuisance_prior(plant, 1, False, rows, "test")
    assert (p.dead_band, p.dead_band_sd) == (0.548, 0.181)
    assert (u.dead_band, u.dead_band_sd) == (0.3, ACCURACY_SD["dead_band"])
    held = [{"name": "dead_band_process", "nominal": 0.0, "value": 0.0, "std": 0.0,
             "status": "held"}]
    for q in (nuisance_prior(plant, 0, False, held, "test"),
              nuisance_prior(plant, 0, False, None, "data sheet")):
        assert (q.dead_band, q.dead_band_sd) == (None, DATASHEET_SD["dead_band"])
