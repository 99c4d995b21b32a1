"""The fits' fast algebra against the direct computation (docs/decision.md, "nuisances").

A change's residual is whitened and has its nuisances taken out by updating the no-change
residual after the onset only, in the coordinates of the nuisance basis
(:class:`rcatool.diagnosis.nuisance.NuisanceBasis`). Expected values: the same residual
whitened whole (:func:`rcatool.signal.noise.whitened`) and transformed by the full
``(I + M M')^(-1/2)`` (here from an SVD, the textbook form), over several seeds, with an
AR whitening model and with missing samples.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rcatool.diagnosis.fits import SEARCH_HALVINGS, SEARCHED_CAUSES, FitProblem, FluidContext
from rcatool.diagnosis.nuisance import NuisanceBasis, NuisancePrior
from rcatool.model.faults import CAUSE_IDS, change_bounds, sensitivity_step
from rcatool.model.friction import coulomb_from_dead_band
from rcatool.model.plant import default_plant
from rcatool.model.simulate import Scenario, simulate
from rcatool.signal.noise import whitened

PRIOR = NuisancePrior(hA=0.05, Cv=0.05, inlet=0.5, wander=0.3, sensor_tau=0.5, source="test",
                      pc_offset=0.01)


def _problem(seed: int, gaps: bool, plant=None, excitation: str = "steps"):
    plant = plant or default_plant()
    sim = simulate(Scenario(name="algebra", duration=90.0, noise=0.02, excitation=excitation,
                            seed=seed), plant)
    tr, dt, proc = sim.truth, 0.1, plant.process
    Tp, Tu = tr["Tp_true"].to_numpy(), tr["Tu_true"].to_numpy()
    y = sim.log["Tu"].to_numpy().copy()
    if gaps:
        y[[300, 301, 555]] = np.nan
    ctx = FluidContext(T_meas=y, T0=Tu, Tm0=Tu, T_other=Tp, dT_other=np.gradient(Tp, dt),
                       T_in=np.full(Tu.size, proc.Tui), V=proc.Vu, a_hx=proc.b, tau=0.0,
                       nsub=1, dt=dt)
    x = tr["X2"].to_numpy()
    a, b = 100, 800
    x0 = (x[a], (x[a + 1] - x[a - 1]) / (2 * dt))
    phi = np.array([0.4, -0.1])
    return FitProblem(plant.valve("utility"), sim.log["pc2"].to_numpy(), ctx, x0, phi, 0.02,
                      a, b, PRIOR), phi


def _direct(prob: FitProblem, phi, ci, delta, onset, ramp_n):
    w, ok = whitened(prob.residual(ci, delta, onset, ramp_n), phi)
    return prob.nuisance.apply(w / prob.sigma, ok), ok


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("gaps", [False, True])
def test_a_change_residual_from_the_no_change_one_is_the_direct_one(seed, gaps):
    prob, phi = _problem(seed, gaps)
    n = prob.b - prob.a
    w0, ok0 = prob.wres(0, 0.0, 0, 0.0)
    for cause, onset, ramp_n in (("pressure_drop", 350, 0.0), ("pneumatic_leak", 1, 0.0),
                                 ("spring_stiffness", n - 30, 0.0), ("stem_friction", 200, 80.0),
                                 ("stiction", 420, 0.0)):
        ci = CAUSE_IDS.index(cause)
        delta = 0.05 * change_bounds(prob.valve)[cause][2]
        w, ok = prob.wres(ci, delta, onset, ramp_n)
        ref, ok_ref = _direct(prob, phi, ci, delta, onset, ramp_n)
        assert np.array_equal(ok, ok_ref) and np.array_equal(ok, ok0)
        np.testing.assert_allclose(w, ref, rtol=0, atol=1e-9 * max(1.0, np.abs(ref).max()))
        # the distance of two hypotheses, in the basis coordinates: the direct norm
        ref0 = _direct(prob, phi, ci, 0.0, onset, ramp_n)[0]
        assert prob.distance(ci, delta, onset, ramp_n) == pytest.approx(
            float((ref - ref0) @ (ref - ref0)), rel=1e-9)
        # the Gauss-Newton objective at a fitted change is the squared norm of its residual
        d, J, cnt, _ = prob.fit_delta(ci, onset, ramp_n)
        wd, okd = _direct(prob, phi, ci, d, onset, ramp_n)
        assert J == pytest.approx(float(wd @ wd), rel=1e-9)
        assert cnt == int(okd.sum())
        if cause in SEARCHED_CAUSES:
            # a dead band's change is screened at its bound and SEARCH_HALVINGS halvings
            # of it (each side the bounds allow), exactly: the best of them, or no change
            lo, hi, _ = change_bounds(prob.valve)[cause]
            sizes = [b * 0.5 ** j for b in (hi, lo) if b != 0.0
                     for j in range(SEARCH_HALVINGS + 1)]
            Js = [float(w0 @ w0)] + [float(r @ r) for r in
                                     (_direct(prob, phi, ci, x, onset, ramp_n)[0]
                                      for x in sizes)]
            J_lin, d_lin = prob.linear_fit(ci, onset, ramp_n)
            assert J_lin == pytest.approx(min(Js), rel=1e-9)
            assert d_lin == ([0.0] + sizes)[int(np.argmin(Js))]
            # ... and its fit is no worse than the best screened size
            assert J <= J_lin * (1 + 1e-12)
            continue
        # the first-order screen: J0 - (g'w0)^2 / g'g with g = dw/dDelta by the signature
        # step (1e-3 of the scale on this frictionless valve)
        h = prob.steps[cause]
        assert h == pytest.approx(1e-3 * change_bounds(prob.valve)[cause][2], rel=1e-12)
        g = (_direct(prob, phi, ci, h, onset, ramp_n)[0] - w0) / h
        J_lin, d_lin = prob.linear_fit(ci, onset, ramp_n)
        assert J_lin == pytest.approx(float(w0 @ w0) - float(g @ w0) ** 2 / float(g @ g),
                                      rel=1e-9)
        assert d_lin == pytest.approx(-float(g @ w0) / float(g @ g), rel=1e-6)
    # the model itself, there all along: the no-change objective; a stiction change there
    # all along: the direct norm of the change from the first sample (a frictionless valve
    # starts from x0 whatever its model)
    from rcatool.model.friction import with_stiction
    assert prob.objective_all_along(prob.valve) == pytest.approx(float(w0 @ w0), rel=1e-9)
    dfc = 0.3 * change_bounds(prob.valve)["stiction"][2]
    ref = _direct(prob, phi, CAUSE_IDS.index("stiction"), dfc, 0, 0.0)[0]
    assert prob.objective_all_along(with_stiction(prob.valve, dfc)) == pytest.approx(
        float(ref @ ref), rel=1e-9)


def _friction_plant(dead_band_percent: float = 0.6, ratio: float = 1.2):
    base = default_plant()
    valves = []
    for v in base.valves:
        Fc = coulomb_from_dead_band(v, dead_band_percent)
        valves.append(dataclasses.replace(v, coulomb_friction=Fc, static_friction=ratio * Fc))
    return dataclasses.replace(base, valves=tuple(valves))


def test_the_signature_step_of_the_force_causes_clears_the_friction_band():
    """Hand-derived: a leak moves the stem's force by Aa dpc, a spring by X dk; the step is
    the change that moves it by Fc + Fs (1e-3 of the scale without friction)."""
    v = _friction_plant().valve("utility")
    band = v.coulomb_friction + v.static_friction
    assert sensitivity_step(v, "pneumatic_leak") == pytest.approx(band / v.Aa, rel=1e-12)
    assert sensitivity_step(v, "spring_stiffness") == pytest.approx(band / v.travel_nominal,
                                                                    rel=1e-12)
    for cause in ("pressure_drop", "stem_friction", "stiction"):
        assert sensitivity_step(v, cause) == pytest.approx(1e-3 * change_bounds(v)[cause][2])
    assert sensitivity_step(default_plant().valve("utility"), "pneumatic_leak") == \
        pytest.approx(1e-3 * default_plant().valve("utility").pc_nominal)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_stuck_stem_hides_a_change_smaller_than_the_signature_step(seed):
    """Under a still command a stem stuck in its dead band does not move for a leak or
    spring change of 1e-3 of the scale: that step sees no signature; the signature step does."""
    prob, _ = _problem(seed, False, _friction_plant(), excitation="constant")
    w0, _ = prob.wres(0, 0.0, 0, 0.0)
    for cause in ("pneumatic_leak", "spring_stiffness"):
        ci = CAUSE_IDS.index(cause)
        small = 1e-3 * change_bounds(prob.valve)[cause][2]
        assert prob.steps[cause] > 10 * small
        for onset in (50, 350, 500):
            ws, _ = prob.wres(ci, small, onset, 0.0)
            wb, _ = prob.wres(ci, prob.steps[cause], onset, 0.0)
            assert float((ws - w0) @ (ws - w0)) == 0.0
            assert float((wb - w0) @ (wb - w0)) > 1.0      # above the whitened noise
            J_lin, d_lin = prob.linear_fit(ci, onset, 0.0)
            assert np.isfinite(d_lin) and J_lin < float(w0 @ w0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_gram_factor_is_the_svd_factor(seed):
    rng = np.random.default_rng(seed)
    n, q = 2000, 9
    M = rng.standard_normal((n, q)) * np.logspace(2, -7, q)   # singular values 1e2 .. 1e-7
    M[[5, 77]] = 0.0                                          # invalid rows carry nothing
    U, s, _ = np.linalg.svd(M, full_matrices=False)
    w = rng.standard_normal(n)
    half = w - U @ ((1.0 - 1.0 / np.sqrt(1.0 + s ** 2)) * (U.T @ w))
    B = NuisanceBasis(M)
    np.testing.assert_allclose(B.taken_out(w), half, rtol=0, atol=1e-12)
    # J = w'(I + M M')^-1 w = ||(I + M M')^-1/2 w||^2 from the q coordinates alone
    z = B.coords(w)
    assert float(w @ w) - float((B.g * z) @ z) == pytest.approx(float(half @ half), rel=1e-12)
    # inner products of two residuals: a' (I + M M')^-1 b (to the rounding of the
    # n x n reference solve, relative to |a| |b|)
    v = rng.standard_normal(n)
    inv = np.linalg.solve(np.eye(n) + M @ M.T, v)
    scale = float(np.linalg.norm(w) * np.linalg.norm(v))
    assert float(w @ v) - float((B.g * z) @ B.coords(v)) == pytest.approx(float(w @ inv),
                                                                        abs=1e-9 * scale)
