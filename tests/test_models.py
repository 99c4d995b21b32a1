"""Process inverse, exact valve discretisation, valve response to each fault cause, catalog.

References are independent: scipy's matrix exponential for the ZOH
discretisation, hand-written formulas of the model notes (model.md §1-3) for
steady states and fault effects.
"""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest
from numpy.testing import assert_allclose

from rcatool.model.actuator import (flow_gain, simulate_valve, steady_travel, valve_flow,
                              valve_poles, valve_state_space, zoh_closed_form, zoh_expm)
from rcatool.errors import ConfigError
from rcatool.model.faults import CAUSE_IDS, CAUSES, get_cause
from rcatool.model.plant import default_plant
from rcatool.model.process import (DEFAULT_MIN_DRIVE_K, decoupling_matrix, process_jacobian,
                             process_rhs, reconstruct_flows, sensor_inverse, steady_state)
from rcatool.model.simulate import FaultSpec, Scenario, simulate

PLANT = default_plant()
PROC = PLANT.process
V1 = PLANT.valve("process")
V2 = PLANT.valve("utility")


# =========================================================================== process (eq. 11)

def test_process_rhs_is_eq_11():
    Tp, Tu, Fp, Fu = 30.0, 18.0, 5e-6, 4e-5
    a = 214.8 / (1000 * 4180 * 2.685e-5)
    b = 214.8 / (1000 * 4180 * 1.141e-4)
    dTp, dTu = process_rhs(Tp, Tu, Fp, Fu, PROC)
    assert_allclose(dTp, Fp / 2.685e-5 * (76.0 - Tp) + a * (Tu - Tp), rtol=1e-14)
    assert_allclose(dTu, Fu / 1.141e-4 * (15.6 - Tu) + b * (Tp - Tu), rtol=1e-14)


def test_steady_state_has_zero_derivative():
    Tp, Tu = steady_state(V1.flow_nominal, V2.flow_nominal, PROC)
    dTp, dTu = process_rhs(Tp, Tu, V1.flow_nominal, V2.flow_nominal, PROC)
    assert abs(dTp) < 1e-12 and abs(dTu) < 1e-12


def test_process_poles_match_model_notes():
    Tp, Tu = steady_state(V1.flow_nominal, V2.flow_nominal, PROC)
    ev = np.sort(np.linalg.eigvals(process_jacobian(Tp, Tu, V1.flow_nominal, V2.flow_nominal,
                                                    PROC)).real)
    assert_allclose(ev, [-2.56, -0.326], atol=5e-3)  # model notes §2


def test_decoupling_matrix():
    D = decoupling_matrix(30.0, 20.0, PROC)
    assert_allclose(D, np.diag([(76.0 - 30.0) / 2.685e-5, (15.6 - 20.0) / 1.141e-4]), rtol=1e-15)


def _random_operating_points(rng, n):
    Tp = rng.uniform(20.0, 70.0, n)
    Tu = rng.uniform(17.0, 60.0, n)
    Fp = rng.uniform(0.05, 3.0, n) * 4.17e-6
    Fu = rng.uniform(0.05, 3.0, n) * 4.22e-5
    return Tp, Tu, Fp, Fu


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
def test_reconstruct_flows_inverts_exact_derivatives(seed):
    rng = np.random.default_rng(seed)
    Tp, Tu, Fp, Fu = _random_operating_points(rng, 2000)
    dTp, dTu = process_rhs(Tp, Tu, Fp, Fu, PROC)
    rec = reconstruct_flows(Tp, Tu, dTp, dTu, PROC)
    assert rec.ok_p.all() and rec.ok_u.all()
    assert_allclose(rec.Fp, Fp, rtol=1e-9)
    assert_allclose(rec.Fu, Fu, rtol=1e-9)
    assert_allclose(rec.drive_p, 76.0 - Tp, rtol=1e-15)
    assert_allclose(rec.drive_u, 15.6 - Tu, rtol=1e-15)


@pytest.mark.parametrize("seed", [10, 11, 12])
def test_reconstruct_flows_with_measured_inlet_temperatures(seed):
    rng = np.random.default_rng(seed)
    Tp, Tu, Fp, Fu = _random_operating_points(rng, 2000)
    Tpi = rng.uniform(72.0, 95.0, Tp.size)
    Tui = rng.uniform(5.0, 16.0, Tp.size)
    dTp, dTu = process_rhs(Tp, Tu, Fp, Fu, PROC, Tpi=Tpi, Tui=Tui)
    rec = reconstruct_flows(Tp, Tu, dTp, dTu, PROC, Tpi=Tpi, Tui=Tui)
    assert rec.ok_p.all() and rec.ok_u.all()
    assert_allclose(rec.Fp, Fp, rtol=1e-9)
    assert_allclose(rec.Fu, Fu, rtol=1e-9)
    # the plant's constant inlet temperatures would give wrong flows here
    wrong = reconstruct_flows(Tp, Tu, dTp, dTu, PROC)
    assert np.nanmax(np.abs(wrong.Fp / Fp - 1)) > 1e-3


def test_reconstruct_flows_flags_ill_conditioned_samples():
    Tp = np.array([30.0, 76.0 - 0.3, 76.0, 30.0, 30.0, 76.0 - 2.0])
    Tu = np.array([20.0, 20.0, 20.0, 15.6 + 0.1, 15.6, 20.0])
    dTp, dTu = process_rhs(Tp, Tu, 4e-6, 4e-5, PROC)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no division warnings, even at drive = 0
        rec = reconstruct_flows(Tp, Tu, dTp, dTu, PROC)
    assert DEFAULT_MIN_DRIVE_K == 0.5
    assert rec.ok_p.tolist() == [True, False, False, True, True, True]
    assert rec.ok_u.tolist() == [True, True, True, False, False, True]
    assert np.isnan(rec.Fp[~rec.ok_p]).all() and np.isnan(rec.Fu[~rec.ok_u]).all()
    assert_allclose(rec.Fp[rec.ok_p], 4e-6, rtol=1e-9)
    assert_allclose(rec.Fu[rec.ok_u], 4e-5, rtol=1e-9)
    # a stricter min_drive flags the sample 2 K from the inlet temperature too
    strict = reconstruct_flows(Tp, Tu, dTp, dTu, PROC, min_drive=2.5)
    assert not strict.ok_p[5] and rec.ok_p[5]


def test_reconstruct_flows_plausibility_bounds():
    Tp = np.full(3, 30.0)
    Tu = np.full(3, 20.0)
    Fp = np.array([4e-6, 9e-6, -1e-6])
    dTp, dTu = process_rhs(Tp, Tu, Fp, 4e-5, PROC)
    rec = reconstruct_flows(Tp, Tu, dTp, dTu, PROC, max_flow=(8e-6, 8e-5))
    assert rec.ok_p.tolist() == [True, False, False]  # above the bound / below -5 % of it
    assert rec.ok_u.all()


def test_sensor_inverse():
    T, dT = sensor_inverse(np.array([20.0]), np.array([0.5]), np.array([-0.1]), 2.0)
    assert_allclose(T, 21.0) and assert_allclose(dT, 0.3)
    T0, dT0 = sensor_inverse([20.0], [0.5], None, 0.0)
    assert_allclose(T0, 20.0) and assert_allclose(dT0, 0.5)
    with pytest.raises(ValueError, match="second derivative"):
        sensor_inverse([20.0], [0.5], None, 1.0)


# =========================================================================== valve (eq. 12)

def test_valve_poles_match_model_notes():
    p = valve_poles(V1)
    # roots of m s^2 + mu s + k, by hand
    disc = math.sqrt(1500.0 ** 2 - 4 * 2.0 * 6089.0)
    want = [(-1500.0 + disc) / 4.0, (-1500.0 - disc) / 4.0]
    assert_allclose(p.real, want, rtol=1e-12)
    assert round(p[0].real, 2) == -4.08 and round(p[1].real, 1) == -745.9


def test_valve_state_space():
    A, B, C = valve_state_space(V1, dmu=100.0, dk=-89.0, ddP=40e3)
    assert_allclose(A, [[0, 1], [-6000.0 / 2, -1600.0 / 2]])
    assert_allclose(B, [[0], [0.029 / 2]])
    assert_allclose(C, [[V1.Cv * math.sqrt(100e3), 0]], rtol=1e-15)
    assert flow_gain(V1, ddP=-60e3) == 0.0 and flow_gain(V1, ddP=-70e3) == 0.0


MU_CRIT = 2.0 * math.sqrt(6089.0 * 2.0)  # critical damping of the nominal valve

ZOH_CASES = [
    ("nominal", 2.0, 1500.0, 6089.0, 0.029),
    ("double friction", 2.0, 3000.0, 6089.0, 0.029),
    ("stiffer spring", 2.0, 1500.0, 7089.0, 0.029),
    ("weaker spring", 2.0, 1500.0, 4089.0, 0.029),
    ("light stem", 0.5, 1200.0, 5000.0, 0.03),
    ("complex poles, mu small", 2.0, 10.0, 6089.0, 0.029),
    ("complex poles, mu 100", 2.0, 100.0, 6089.0, 0.029),
    ("undamped", 2.0, 0.0, 6089.0, 0.029),
    ("double pole", 2.0, MU_CRIT, 6089.0, 0.029),
    ("near-double +1e-12", 2.0, MU_CRIT * (1 + 1e-12), 6089.0, 0.029),
    ("near-double +1e-9", 2.0, MU_CRIT * (1 + 1e-9), 6089.0, 0.029),
    ("near-double +1e-6", 2.0, MU_CRIT * (1 + 1e-6), 6089.0, 0.029),
    ("near-double -1e-12", 2.0, MU_CRIT * (1 - 1e-12), 6089.0, 0.029),
    ("near-double -1e-8", 2.0, MU_CRIT * (1 - 1e-8), 6089.0, 0.029),
    ("near-double +1e-3", 2.0, MU_CRIT * (1 + 1e-3), 6089.0, 0.029),
]


@pytest.mark.parametrize("h", [1e-4, 1e-3, 2e-3, 1e-2, 0.1])
@pytest.mark.parametrize("case", ZOH_CASES, ids=[c[0] for c in ZOH_CASES])
def test_zoh_closed_form_equals_matrix_exponential(case, h):
    _, m, mu, k, Aa = case
    A = np.array([[0.0, 1.0], [-k / m, -mu / m]])
    B = np.array([[0.0], [Aa / m]])
    Ad, Bd = zoh_expm(A, B, h)
    got = np.array(zoh_closed_form(m, mu, k, Aa, h))
    want = np.concatenate([Ad.ravel(), Bd.ravel()])
    # each entry to 1e-12 relative to its natural scale (Ad ~ [[1, 1/w], [w, 1]],
    # Bd ~ [g/w^2, g/w], w = sqrt(k/m), g = Aa/m) or to itself, whichever is larger
    w, g = math.sqrt(k / m), Aa / m
    scale = np.array([1.0, 1.0 / w, w, 1.0, g / w ** 2, g / w])
    err = np.abs(got - want) / (np.abs(want) + scale)
    assert err.max() < 1e-12, (err, got, want)


def test_zoh_expm_is_the_augmented_exponential():
    """Sanity of the reference itself: Bd = integral_0^h exp(A s) ds B (adaptive quadrature)."""
    import scipy.linalg
    from scipy.integrate import quad_vec
    A, B, _ = valve_state_space(V1)
    h = 0.01
    Ad, Bd = zoh_expm(A, B, h)
    integral, _ = quad_vec(lambda si: (scipy.linalg.expm(A * si) @ B).ravel(), 0.0, h,
                           epsrel=1e-13)
    assert_allclose(Bd.ravel(), integral, rtol=1e-10)
    assert_allclose(Ad, scipy.linalg.expm(A * h), rtol=1e-14)


def test_simulate_valve_reaches_steady_state():
    dt = 0.01
    pc = np.full(1001, 1.2e6)
    X, F = simulate_valve(pc, dt, V1, x0=(0.0, 0.0))
    assert X[0] == 0.0
    assert_allclose(X[-1], 0.029 * 1.2e6 / 6089.0, rtol=1e-12)
    assert_allclose(F[-1], 4.17e-6, rtol=1e-12)
    assert np.all(np.diff(X) >= 0)  # overdamped: no overshoot
    # from the default initial state (the steady state of pc[0]) nothing moves
    X2, F2 = simulate_valve(np.full(100, 1.0e6), dt, V2)
    assert_allclose(X2, 0.029 * 1.0e6 / 6089.0, rtol=1e-13)
    assert_allclose(F2, 4.22e-5, rtol=1e-13)
    assert_allclose(steady_travel(1.2e6, V1, dk=100.0, dpc=1e4), 0.029 * 1.21e6 / 6189.0)
    assert_allclose(valve_flow(2.0, V1, ddP=40e3), 2.0 * V1.Cv * math.sqrt(100e3))


def test_simulate_valve_matches_expm_recursion():
    rng = np.random.default_rng(3)
    dt = 0.05
    pc = 1.2e6 * (1 + 0.1 * rng.standard_normal(200))
    X, _ = simulate_valve(pc, dt, V1, x0=(5.0, 1.0), dmu=300.0, dk=-500.0, dpc=2e4)
    A, B, _ = valve_state_space(V1, dmu=300.0, dk=-500.0)
    Ad, Bd = zoh_expm(A, B, dt)
    x = np.array([5.0, 1.0])
    ref = []
    for u in pc:
        ref.append(x[0])
        x = Ad @ x + Bd.ravel() * (u + 2e4)
    assert_allclose(X, ref, rtol=1e-11)


# --------------------------------------------------------------------------- fault effects

DT = 0.01
N = 1001            # 10 s
PC1 = np.full(N, 1.2e6)
X0 = (0.029 * 1.2e6 / 6089.0, 0.0)   # nominal steady state: the fault starts at t = 0
F_NOM = 4.17e-6


def _faulted(**kw):
    return simulate_valve(PC1, DT, V1, x0=X0, **kw)[1]


@pytest.mark.parametrize("dmu", [1500.0, -1000.0, 15000.0])
def test_stem_friction_has_no_effect_under_constant_command(dmu):
    assert_allclose(_faulted(dmu=dmu), F_NOM, rtol=1e-13)


@pytest.mark.parametrize("ddP", [50e3, -20e3])
def test_pressure_drop_changes_flow_at_once(ddP):
    F = _faulted(ddP=ddP)
    factor = math.sqrt((60e3 + ddP) / 60e3)
    assert_allclose(F[0], F_NOM * factor, rtol=1e-13)  # first sample after onset
    assert_allclose(F, F_NOM * factor, rtol=1e-13)     # and no dynamics


def _assert_second_order_approach(F, F_end):
    change = F - F_NOM
    total = F_end - F_NOM
    assert abs(change[0]) < 1e-12 * F_NOM             # not at once
    frac_01 = change[10] / total                         # 0.1 s after onset
    assert 0.05 < frac_01 < 0.6
    assert 0.9 < change[100] / total < 1.0               # 1 s: mostly there (0.25 s pole)
    assert_allclose(F[-1], F_end, rtol=1e-8)             # steady state after 10 s
    assert np.all(np.diff(change) * np.sign(total) >= -1e-20)  # monotone, no overshoot


def _assert_starts_with_zero_slope(**kw):
    """Second order: the travel rate is continuous at onset, so the change grows ~ t^2."""
    dt = 1e-4
    F = simulate_valve(np.full(3, 1.2e6), dt, V1, x0=X0, **kw)[1] - F_NOM
    assert F[0] == 0.0
    assert F[2] / F[1] > 3.5   # t^2 law gives 4 (first order would give ~2)


@pytest.mark.parametrize("dpc", [1e5, -1.5e5])
def test_pneumatic_leak_second_order_to_offset_steady_state(dpc):
    F = _faulted(dpc=dpc)
    _assert_second_order_approach(F, V1.flow_gain * 0.029 * (1.2e6 + dpc) / 6089.0)
    _assert_starts_with_zero_slope(dpc=dpc)


@pytest.mark.parametrize("dk", [1000.0, -1500.0])
def test_spring_stiffness_second_order_to_new_gain(dk):
    F = _faulted(dk=dk)
    _assert_second_order_approach(F, V1.flow_gain * 0.029 * 1.2e6 / (6089.0 + dk))
    _assert_starts_with_zero_slope(dk=dk)


def test_fault_onset_in_full_simulation():
    """Onset at t0 = 5 s in simulate(): dP shows in the sample at t0, leak / spring do not."""
    faults = (FaultSpec("process", "pressure_drop", 5.0, 50e3),
              FaultSpec("utility", "pneumatic_leak", 5.0, 1e5))
    tr = simulate(Scenario(duration=10.0, faults=faults)).truth
    i0 = 50
    assert tr.time[i0] == 5.0
    assert_allclose(tr.Fp[:i0], 4.17e-6, rtol=1e-12)
    assert_allclose(tr.Fp[i0:], 4.17e-6 * math.sqrt(110e3 / 60e3), rtol=1e-12)
    assert_allclose(tr.Fu[: i0 + 1], 4.22e-5, rtol=1e-12)
    assert 4.22e-5 < tr.Fu[i0 + 1] < 4.22e-5 * 1.05
    assert_allclose(tr.Fu.iloc[-1], 4.22e-5 * 1.1e6 / 1.0e6, rtol=1e-7)


# --------------------------------------------------------------------------- moving command

def _step_response(**kw):
    """Travel after a +10 % command step at t = 1 s, from the nominal steady state."""
    pc = np.where(np.arange(N) * DT >= 1.0, 1.32e6, 1.2e6)
    X, F = simulate_valve(pc, DT, V1, x0=X0, **kw)
    return X, F


def test_friction_slows_the_step_response():
    X, _ = _step_response()
    Xf, _ = _step_response(dmu=1500.0)  # doubled friction
    i = 120  # 0.2 s after the step
    assert_allclose([X[100], Xf[100]], X0[0], rtol=1e-12)  # step acts over [1 s, 1.01 s)
    assert Xf[i] - X0[0] < 0.8 * (X[i] - X0[0])
    # same end point: friction is dynamics only
    assert_allclose(Xf[-1], X[-1], rtol=1e-6)
    assert_allclose(X[-1], 0.029 * 1.32e6 / 6089.0, rtol=1e-6)


def test_stiffer_spring_speeds_up_the_normalised_step_response():
    X, _ = _step_response()
    x0k = 0.029 * 1.2e6 / 9089.0   # steady state before the step under the fault
    Xk, _ = simulate_valve(np.where(np.arange(N) * DT >= 1.0, 1.32e6, 1.2e6), DT, V1,
                           x0=(x0k, 0.0), dk=3000.0)
    i = 120
    frac = (X[i] - X[99]) / (X[-1] - X[99])
    frac_k = (Xk[i] - Xk[99]) / (Xk[-1] - Xk[99])
    assert frac_k > frac + 0.05


def test_moving_command_separates_leak_and_pressure_drop():
    """Under a moving command a leak adds a constant flow offset, dP scales the flow."""
    rng = np.random.default_rng(0)
    pc = 1.2e6 * (1 + 0.1 * np.sign(rng.standard_normal(N // 50 + 1))).repeat(50)[:N]
    x0 = (0.029 * pc[0] / 6089.0, 0.0)
    _, F = simulate_valve(pc, DT, V1, x0=x0)
    _, F_leak = simulate_valve(pc, DT, V1, x0=(x0[0] + 0.029 * 5e4 / 6089.0, 0.0), dpc=5e4)
    _, F_dp = simulate_valve(pc, DT, V1, x0=x0, ddP=30e3)
    assert np.ptp(F) > 0.1 * F_NOM
    assert_allclose(F_leak - F, V1.flow_gain * 0.029 * 5e4 / 6089.0, rtol=1e-9)
    assert_allclose(F_dp / F, math.sqrt(90e3 / 60e3), rtol=1e-12)


# =========================================================================== fault catalog

def test_fault_catalog_has_the_five_causes():
    assert CAUSE_IDS == ("stem_friction", "pressure_drop", "pneumatic_leak", "spring_stiffness",
                         "stiction")
    assert {c: CAUSES[c].parameter for c in CAUSE_IDS} == {
        "stem_friction": "mu", "pressure_drop": "dP", "pneumatic_leak": "pc",
        "spring_stiffness": "k", "stiction": "Fc"}
    assert {CAUSES[c].unit for c in CAUSE_IDS} == {"N s/m", "Pa", "N/m", "N"}
    for cid in CAUSE_IDS:
        cause = get_cause(cid)
        assert cause.id == cid
        for name in ("parameter", "unit", "paper_label", "title", "description", "damadics",
                     "effect", "action"):
            assert getattr(cause, name).strip(), (cid, name)
        assert cause.needs_moving_command == (cid in ("stem_friction", "stiction"))
    assert "f17" in CAUSES["pressure_drop"].damadics
    assert "f11" in CAUSES["spring_stiffness"].damadics


def test_get_cause_error_has_a_hint():
    with pytest.raises(ConfigError, match=r"unknown cause 'stem_frictoin' \(did you mean "
                                          r"'stem_friction'\?\); expected one of stem_friction"):
        get_cause("stem_frictoin")
    with pytest.raises(ConfigError, match=r"unknown cause 'xyz'; expected one of stem_friction, "
                                          r"pressure_drop, pneumatic_leak, spring_stiffness"):
        get_cause("xyz")


def test_replacing_a_valve_keeps_the_other():
    stiff = dataclasses.replace(V2, k=7000.0)
    p = PLANT.replace_valve(stiff)
    assert p.valve("utility").k == 7000.0 and p.valve("process") == V1
