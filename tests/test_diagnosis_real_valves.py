"""The diagnosis on real valves: an inherent characteristic and dry friction (model notes §7).

The plants here declare the plant-file keys ``characteristic`` and ``coulomb_friction``
(the simulator's valves, :mod:`rcatool.model.simulate`); the diagnosis is given the same
plant. Where a plant has a nonlinear characteristic its ``Cv`` is set so that the nominal
flow is the paper's (a valve sized for its operating point; the default ``Cv`` is that of
the linear valve with the same full-open flow, which an equal-percentage valve passes only
``R^-0.5`` = 14 % of at half travel).

Expected values: the simulator's noise-free truth (same model, finer or equal integration
step), hand-derived formulas of the model notes, and, for the end-to-end tests, the
injected faults.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from rcatool.diagnosis.chain import ValveChain, initial_travel
from rcatool.diagnosis.decision import material_change
from rcatool.diagnosis.fits import FluidContext, window_start_state
from rcatool.diagnosis.observers import design_observer
from rcatool.model.actuator import (characteristic_args, flow_gain, flow_travel, travel_flow,
                                    valve_flow, valve_flow_slope)
from rcatool.model.faults import CAUSE_IDS, steady_flow_fraction
from rcatool.model.friction import (coulomb_from_dead_band, friction_args, initially_stuck,
                                    simulate_valve_friction)
from rcatool.model.plant import default_plant, plant_from_table, plant_to_toml
from rcatool.model.replay import replay_plant
from rcatool.model.simulate import FaultSpec, Scenario, make_command, simulate

BASE = default_plant()
DT = 0.1
NONLINEAR = ("equal_percentage", "quick_opening")
#: The simulator's sub-steps per sample at 10 Hz (2 ms); the replays below use the same.
NSUB = 50


def real_plant(characteristic: str | None = None, dead_band: float | None = None):
    """The pilot with both valves of ``characteristic`` (Cv scaled to keep the paper's nominal
    flow) and a dry-friction dead band of ``dead_band`` % of travel (Fc from
    :func:`coulomb_from_dead_band`, Fs = Fc)."""
    table = {}
    for v in BASE.valves:
        t = {}
        if characteristic and characteristic != "linear":
            t["characteristic"] = characteristic
            raw = plant_from_table({"valves": {v.name: dict(t)}}).valve(v.name)
            t["Cv"] = v.Cv * v.flow_nominal / raw.flow_nominal
        if dead_band is not None:
            t["coulomb_friction"] = coulomb_from_dead_band(v, dead_band)
        table[v.name] = t
    return plant_from_table({"valves": table})


def _linear_frictionless(valve):
    return dataclasses.replace(valve, characteristic="linear", coulomb_friction=0.0,
                               static_friction=0.0)


def _context(sim, j: int, valve):
    """The fits' replay context of valve j of a noise-free simulation, with the other fluid's
    true temperature and its exact rate (eq. 11) as the input; (ctx, acting command, start
    state of the simulator: at rest, stuck)."""
    tr = sim.truth
    proc = sim.plant.process
    own, oth = ("Tp", "Tu") if j == 0 else ("Tu", "Tp")
    To = tr[oth + "_true"].to_numpy()
    T = tr[own + "_true"].to_numpy()
    if j == 0:   # the utility fluid's rate (eq. 11, second row)
        dTo = tr["Fu"].to_numpy() / proc.Vu * (proc.Tui - To) + proc.b * (T - To)
    else:
        dTo = tr["Fp"].to_numpy() / proc.Vp * (proc.Tpi - To) + proc.a * (T - To)
    n = len(tr)
    ctx = FluidContext(T_meas=T, T0=T, Tm0=T, T_other=np.ascontiguousarray(To),
                       dT_other=np.ascontiguousarray(dTo),
                       T_in=np.full(n, proc.Tpi if j == 0 else proc.Tui),
                       V=proc.Vp if j == 0 else proc.Vu, a_hx=proc.a if j == 0 else proc.b,
                       tau=0.0, nsub=NSUB, dt=DT)
    pc = np.ascontiguousarray(sim.log[valve.command_column].to_numpy() + valve.pc_offset)
    return ctx, pc, (float(tr[f"X{j + 1}"].iloc[0]), 0.0, True)


def _replay_truth(sim, j: int, valve, *, cause: int = 0, delta: float = 0.0, onset: int = 0):
    """Replay valve j of a noise-free simulation (:func:`_context`): (F, T, Tm, X', X, stuck)."""
    ctx, pc, x0 = _context(sim, j, valve)
    return ctx.replay_states(valve, pc, x0, 0, len(pc), cause, delta, onset)


# ------------------------------------------------------------------ characteristic, model layer

@pytest.mark.parametrize("char", ["linear", *NONLINEAR])
def test_flow_travel_inverts_the_characteristic(char):
    v = real_plant(char).valve("process")
    X_full, code, R = characteristic_args(v)
    g = flow_gain(v)
    for x in (0.05, 0.3, 0.5, 0.77, 0.99):
        X = x * X_full
        assert flow_travel(travel_flow(X, g, X_full, code, R), g, X_full, code, R) == \
            pytest.approx(X, rel=1e-12)
    # the linear valve is the paper's F / (Cv sqrt(dP/sg)), bit for bit
    if char == "linear":
        assert flow_travel(4.17e-6, g, X_full, code, R) == 4.17e-6 / g


def test_a_spring_fault_model_keeps_the_nominal_full_travel():
    """X_full = Aa pc_max / k with the *nominal* k (model notes §7): the chain's model of a
    spring fault has another k and the same characteristic scale, not written to plant files."""
    v = real_plant("equal_percentage").valve("utility")
    chain = ValveChain(1, v, BASE.process, DT, {"model": "cv", "q": 1e-4, "r": 1e-4}, 0.1, 2.0,
                       _drift_modes(), 10, 60.0)
    dev = {c: 0.0 for c in CAUSE_IDS}
    dev["spring_stiffness"] = 1500.0
    m = chain.model_for(dev)
    assert m.k == v.k + 1500.0
    assert m.travel_full == v.travel_full == pytest.approx(v.Aa * v.pc_max / v.k, rel=1e-15)
    assert dataclasses.replace(m, Cv=2 * m.Cv).travel_full == v.travel_full
    assert "x_full" not in plant_to_toml(BASE.replace_valve(m))


def _drift_modes():
    from rcatool.diagnosis.chain import resolve_drift_modes
    return resolve_drift_modes("level", True)


@pytest.mark.parametrize("char", NONLINEAR)
def test_steady_flow_fraction_goes_through_the_characteristic(char):
    """Leak and spring move the travel; the flow follows f (hand-derived: equal percentage
    F'/F = R^(dx), quick opening sqrt(x'/x)); materiality inverts it."""
    v = real_plant(char).valve("process")
    X_full, R = v.travel_full, v.rangeability
    x0 = v.travel_nominal / X_full
    dpc = 0.05 * v.pc_nominal
    x1 = x0 + v.Aa * dpc / v.k / X_full
    want = R ** (x1 - x0) - 1 if char == "equal_percentage" else math.sqrt(x1 / x0) - 1
    assert steady_flow_fraction(v, "pneumatic_leak", dpc) == pytest.approx(want, rel=1e-12)
    dk = 0.2 * v.k
    x2 = x0 * v.k / (v.k + dk)
    want = abs((R ** (x2 - x0) if char == "equal_percentage" else math.sqrt(x2 / x0)) - 1)
    assert steady_flow_fraction(v, "spring_stiffness", dk) == pytest.approx(want, rel=1e-12)
    for cause in ("pneumatic_leak", "spring_stiffness", "pressure_drop"):
        d = material_change(v, cause, 0.02)
        assert steady_flow_fraction(v, cause, d) == pytest.approx(0.02, rel=1e-9)


# ------------------------------------------------------------------ replays against the simulator

@pytest.mark.parametrize("char", ["linear", *NONLINEAR])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_replay_with_characteristic_reproduces_the_simulator(char, seed):
    """Noise-free, moving commands and a spring fault (whose model keeps X_full): the replay's
    flow is the simulator's bit for bit (same arithmetic), its temperature within the Hermite
    interpolation of the other fluid's input (measured 1-4e-6 K); a linear model of the same
    valve misfits by kelvins."""
    plant = real_plant(char)
    faults = (FaultSpec("utility", "spring_stiffness", 60.0, 1500.0),)
    sim = simulate(Scenario(duration=120.0, noise=0.0, excitation="steps", seed=seed,
                            faults=faults), plant)
    for j, v in enumerate(plant.valves):
        cause, delta = (3, 1500.0) if j == 1 else (0, 0.0)
        F, T, Tm, _, X, _ = _replay_truth(sim, j, v, cause=cause, delta=delta, onset=600)
        own = ("Tp", "Tu")[j]
        assert_allclose(F, sim.truth[("Fp", "Fu")[j]], rtol=1e-12, atol=0)
        assert_allclose(X, sim.truth[f"X{j + 1}"], rtol=1e-12, atol=0)
        assert np.max(np.abs(Tm - sim.truth[own + "_sensor"])) < 2e-5
        if char != "linear":
            _, _, Tlin, _, _, _ = _replay_truth(sim, j, _linear_frictionless(v), cause=cause,
                                                delta=delta, onset=600)
            assert np.max(np.abs(Tlin - sim.truth[own + "_sensor"])) > 0.1


@pytest.mark.parametrize("dead_band", [0.5, 3.0])
@pytest.mark.parametrize("char", ["linear", "equal_percentage"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_replay_with_dry_friction_reproduces_the_simulator(dead_band, char, seed):
    """Karnopp dry friction in the replay: the same travels and stuck flags as the simulator,
    the temperature within 2e-5 K (measured 1-3e-6 K); a frictionless replay misfits by the
    dead band's flow error (measured 0.013-0.12 K)."""
    plant = real_plant(char, dead_band)
    sim = simulate(Scenario(duration=120.0, noise=0.0, excitation="steps", seed=seed), plant)
    for j, v in enumerate(plant.valves):
        F, T, Tm, _, X, stuck = _replay_truth(sim, j, v)
        own = ("Tp", "Tu")[j]
        assert_allclose(X, sim.truth[f"X{j + 1}"], rtol=1e-12, atol=0)
        assert np.array_equal(stuck, sim.truth[f"stuck{j + 1}"].to_numpy())
        assert 0.05 < stuck.mean() < 0.95          # the stem does stick, and moves
        assert np.max(np.abs(Tm - sim.truth[own + "_sensor"])) < 2e-5
        no_friction = dataclasses.replace(v, coulomb_friction=0.0, static_friction=0.0)
        _, _, Tf, _, _, _ = _replay_truth(sim, j, no_friction)
        assert np.max(np.abs(Tf - sim.truth[own + "_sensor"])) > 5e-3


@pytest.mark.parametrize("dead_band", [None, 0.5])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_replay_of_a_stiction_fault_reproduces_the_simulator(dead_band, seed):
    """Cause 4 of the replay (a change of Fc, Fs in its healthy ratio) on a frictionless and a
    healthy-friction valve: the simulator's travel and stuck flags after a fault to a 4 %
    dead band at 60 s, the temperature within 2e-5 K; the replay without the change misfits."""
    plant = real_plant("linear", dead_band)
    v = plant.valve("utility")
    dFc = coulomb_from_dead_band(v, 4.0) - v.coulomb_friction
    sim = simulate(Scenario(duration=120.0, noise=0.0, excitation="steps", seed=seed,
                            faults=(FaultSpec("utility", "stiction", 60.0, dFc),)), plant)
    F, T, Tm, _, X, stuck = _replay_truth(sim, 1, v, cause=4, delta=dFc, onset=600)
    assert_allclose(X, sim.truth["X2"], rtol=1e-12, atol=0)
    # from the onset on (before it a frictionless stem's flag means nothing)
    assert np.array_equal(stuck[600:], sim.truth["stuck2"].to_numpy()[600:])
    assert 0.05 < stuck[600:].mean() < 0.95
    assert np.max(np.abs(Tm - sim.truth["Tu_sensor"])) < 2e-5
    _, _, T0, _, _, _ = _replay_truth(sim, 1, v)
    assert np.max(np.abs(T0 - sim.truth["Tu_sensor"])) > 1e-2


def test_replay_restarts_exactly_from_its_own_state():
    """The fits restart a faulty replay at its onset from the nominal replay's travel, rate and
    stuck flag there: the continuation is the same, bit for bit."""
    plant = real_plant("equal_percentage", 1.0)
    sim = simulate(Scenario(duration=60.0, noise=0.0, excitation="prbs", seed=4), plant)
    v = plant.valve("process")
    ctx, pc, x0 = _context(sim, 0, v)
    n = len(pc)
    F, T, Tm, V, X, stuck = ctx.replay_states(v, pc, x0, 0, n)
    for k in (37, 251, 400):
        F2, T2, Tm2, V2, X2, s2 = ctx.replay_states(v, pc, (X[k], V[k], stuck[k]), k, n,
                                                    fluid0=(T[k], Tm[k]))
        assert np.array_equal(X2, X[k:]) and np.array_equal(s2, stuck[k:])
        assert np.array_equal(Tm2, Tm[k:])


@pytest.mark.parametrize("char, dead_band", [("linear", None), ("equal_percentage", None),
                                             ("quick_opening", 0.5), ("linear", 3.0)])
def test_coupled_replay_of_calibration_is_the_simulator(char, dead_band):
    """replay_plant (calibration's output-error model) integrates as the simulator does: the
    same readings to round-off, characteristic and dry friction included."""
    plant = real_plant(char, dead_band)
    sim = simulate(Scenario(duration=60.0, noise=0.0, excitation="prbs", seed=3), plant)
    tr = sim.truth
    proc = plant.process
    vpar = np.array([[v.m, v.mu, v.k, v.Aa, flow_gain(v), *characteristic_args(v),
                      *friction_args(v)] for v in plant.valves])
    x0 = np.array([tr.X1[0], 0.0, tr.X2[0], 0.0, *(float(initially_stuck(v, 0.0))
                                                    for v in plant.valves)])
    T0 = np.array([tr.Tp_true[0], tr.Tu_true[0], tr.Tp_true[0], tr.Tu_true[0]])
    out = replay_plant(vpar, DT, NSUB, np.ascontiguousarray(sim.log[["pc1", "pc2"]].to_numpy()),
                       False, np.tile([proc.Tpi, proc.Tui], (len(tr), 1)), x0, T0, proc.Vp, proc.Vu,
                       proc.a, proc.b, 0.0)
    assert_allclose(out[:, 0], tr.Tp_sensor, atol=1e-10, rtol=0)
    assert_allclose(out[:, 1], tr.Tu_sensor, atol=1e-10, rtol=0)


def test_window_start_state_follows_the_command_history_through_the_dead_band():
    """A window of a valve with dry friction starts from its model replayed over the commands
    before it: after a breakaway the start no longer depends on the (observer's) guess."""
    v = dataclasses.replace(BASE.valve("process"), static_friction=None,
                            coulomb_friction=coulomb_from_dead_band(BASE.valve("process"), 2.0))
    n = 400
    pc = make_command("steps", v.pc_nominal, 0.1, 10.0, n, DT, np.random.default_rng(0))
    X, _, stuck = simulate_valve_friction(pc, DT, v, substep_s=DT)
    wrong = np.column_stack([X + 0.01 * v.travel_full, np.full(n, 0.3)])   # off in the band
    a = 350
    Xs, Vs, st = window_start_state(v, pc[:a + 1], wrong[:a + 1], DT, 1)
    # (two slides from different starts converge exponentially and stick within one
    # velocity window of each other)
    assert Xs == pytest.approx(X[a], rel=1e-6) and st == bool(stuck[a])
    assert abs(wrong[a, 0] - X[a]) > 0.005 * v.travel_full
    # frictionless: the observer's state, as it was
    v0 = BASE.valve("process")
    assert window_start_state(v0, pc[:a + 1], wrong[:a + 1], DT, 1) == (wrong[a, 0], wrong[a, 1])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_change_there_before_the_window_replays_from_the_state_it_left(seed):
    """A -40 kPa pneumatic leak since 5 s on the utility valve with the friction month
    plant's dry friction (Fc = 116 N, Fs = 1.2 Fc), +-10 % steps every 60 s (the stem
    rests stuck between them), and a fit of the leak present over the whole window
    [200 s, 380 s) on the leak-free model, started at -20 kPa (as a growing episode's
    update is). The leak was there over the commands before the window, so its
    hypothesis replays from the state that valve is left in (its own preroll,
    ``start_of(valve, shift)``). Replayed from the leak-free model's start instead, the
    fit was -13, -23 and -25 kPa, worse than no change on every seed (measured); from
    its own start it is within 10 % of -40 kPa and better than no change."""
    from truth_context import friction_month_utility, utility_truth_context
    from rcatool.diagnosis.fits import FitProblem, fit_quasi_static
    from rcatool.diagnosis.nuisance import NuisancePrior
    v, plant = friction_month_utility(BASE)
    sim = simulate(Scenario(name="leak", duration=400.0, noise=0.02, excitation="steps",
                            excitation_amp=0.1, excitation_period=60.0, seed=seed,
                            faults=(FaultSpec("utility", "pneumatic_leak", 5.0, -40e3),)),
                   plant)
    a, b = 2000, 3800
    ctx, _ = utility_truth_context(sim, BASE.process, a)
    x = sim.truth["X2"].to_numpy()
    X = np.column_stack([x, np.gradient(x, DT)])
    pc = sim.log["pc2"].to_numpy() + v.pc_offset

    def start_of(valve, shift=0.0):
        return window_start_state(valve, pc[:a + 1] + shift, X[:a + 1], DT, 1)

    prior = NuisancePrior(hA=0.05, Cv=0.05, inlet=0.5, wander=0.3, sensor_tau=0.5,
                          source="test", pc_offset=0.01)
    prob = FitProblem(v, pc, ctx, start_of(v), np.zeros(0), 0.02, a, b, prior,
                      start_of=start_of)
    fits = fit_quasi_static(prob, starts={"pneumatic_leak": -20e3})
    leak = fits.candidates[CAUSE_IDS.index("pneumatic_leak")]
    assert abs(leak.delta + 40e3) <= 4e3, leak.delta
    assert leak.J < fits.J0


@pytest.mark.parametrize("up", [True, False])
def test_window_start_state_remembers_a_move_minutes_before_the_window(up):
    """An operator's step 250 s before the window, then a constant command: the stem rests
    on the side of its band the step left it on, ``X = (Aa u - sign Fc) / k`` (stuck once
    the Coulomb force balances the actuator's, model notes sec. 7; in travel units
    X = force / k), however the observer guessed it; a start only a minute back, with no
    move in it, could not know which side."""
    v = dataclasses.replace(BASE.valve("process"), static_friction=None,
                            coulomb_friction=coulomb_from_dead_band(BASE.valve("process"), 1.0))
    n = 4000                                   # 400 s at 0.1 s
    u0 = v.pc_nominal
    u1 = u0 * (1.05 if up else 0.95)
    pc = np.where(np.arange(n) < 1500, u0, u1)             # the step at 150 s
    guess = np.column_stack([np.full(n, v.Aa * u1 / v.k), np.zeros(n)])   # band centre
    Xs, Vs, st = window_start_state(v, pc, guess, DT, 1)
    side = 1.0 if up else -1.0
    assert Xs == pytest.approx((v.Aa * u1 - side * v.coulomb_friction) / v.k, rel=1e-6)
    assert abs(Vs) * 1.0 < 1e-6 * v.travel_full            # at rest: < 1e-6 of travel per s


# ------------------------------------------------------------------ observers

@pytest.mark.parametrize("char", NONLINEAR)
@pytest.mark.parametrize("name", ["process", "utility"])
def test_observer_is_designed_on_the_local_slope(char, name):
    v = real_plant(char).valve(name)
    d = design_observer(v, DT)
    assert d.slope == pytest.approx(float(valve_flow_slope(v.travel_nominal, v)), rel=1e-12)
    assert np.all(np.abs(d.poles) < 1)
    assert d.poles_ct.max() == pytest.approx(-4.0815 * 2.0, rel=1e-3)
    F = float(valve_flow(v.travel_nominal, v))
    assert initial_travel(v, np.array([v.pc_nominal]), np.full(10, F), DT)[0] == \
        pytest.approx(v.travel_nominal, rel=1e-12)


@pytest.mark.parametrize("char", NONLINEAR)
@pytest.mark.parametrize("cause,rel", [("stem_friction", 1.0), ("pressure_drop", 0.3),
                                       ("pneumatic_leak", 0.08), ("spring_stiffness", -0.25)])
def test_matched_rca_observer_converges_through_the_characteristic(char, cause, rel):
    """As tests/test_observers.py's linear case: the adaptive observer of the true cause
    converges to its size with the flow through the characteristic."""
    from test_observers import assert_matched_observer_converges
    assert_matched_observer_converges(real_plant(char).valve("process"), cause, rel)


# ------------------------------------------------------------------ end to end

def _diagnose_under_steps(plant, f: FaultSpec, seed: int):
    """``plant`` with fault ``f`` over 300 s of +-10 % steps, noise 0.02 degC, diagnosed with
    the same plant: (diagnosis, the faulty valve's verdict, the other valve's)."""
    import rcatool
    sim = simulate(Scenario(duration=300.0, noise=0.02, excitation="steps", seed=seed,
                            faults=(f,)), plant)
    d = rcatool.diagnose(sim.log, plant)
    got = {v.valve: v for v in d.valves}
    return d, got[f.valve], got["utility" if f.valve == "process" else "process"]


def _fault(rng, plant, valve: str, cause: str) -> FaultSpec:
    """The scorecard's moderate faults: dP, k +-20-40 %, leak +-5-10 % pc, mu +100-200 %,
    stiction to a dead band of 3-6 % of travel."""
    v = plant.valve(valve)
    sign = rng.choice([-1.0, 1.0])
    change = {"pressure_drop": sign * rng.uniform(0.2, 0.4) * v.dP,
              "spring_stiffness": sign * rng.uniform(0.2, 0.4) * v.k,
              "pneumatic_leak": sign * rng.uniform(0.05, 0.10) * v.pc_nominal,
              "stem_friction": rng.uniform(1.0, 2.0) * v.mu,
              "stiction": coulomb_from_dead_band(v, rng.uniform(3.0, 6.0))
              - v.coulomb_friction}[cause]
    return FaultSpec(valve, cause, 150.0, float(change))


@pytest.mark.slow
@pytest.mark.parametrize("char", NONLINEAR)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_healthy_nonlinear_valves_raise_no_alarm(char, seed):
    import rcatool
    plant = real_plant(char)
    sim = simulate(Scenario(duration=300.0, noise=0.02, excitation="steps", seed=seed), plant)
    d = rcatool.diagnose(sim.log, plant)
    assert [v.status for v in d.valves if v.status == "faulty"] == []


@pytest.mark.slow
@pytest.mark.parametrize("char", NONLINEAR)
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("valve", ["process", "utility"])
def test_faults_of_nonlinear_valves_are_found_named_and_sized(char, seed, valve):
    """Each cause on the valve under +-10 % steps (noise 0.02 degC, onset 150 s of 300 s):
    detected after its onset, the true cause named or in the candidate set, the other valve not
    flagged; the true cause's size within 10 % for dP, leak and k (measured at most 7.2 %) and
    within 3.5 reported sigma for friction (measured at most 3.2 sigma: +13 % +- 4 % on an
    equal-percentage utility valve since stiction is a rival cause; 1.9 sigma before)."""
    plant = real_plant(char)
    rng = np.random.default_rng(100 + seed)
    drawn = [_fault(rng, plant, vn, c) for vn in ("process", "utility") for c in CAUSE_IDS]
    for f in (f for f in drawn if f.valve == valve):
        cause = f.cause
        d, res, other = _diagnose_under_steps(plant, f, seed)
        where = f"{char} {valve} {cause} {f.change:+.4g} seed {seed}"
        assert res.status == "faulty", where
        assert other.status != "faulty", where
        assert res.detection.time_s >= f.t0 - 1.0, where
        rc = res.root_cause
        assert rc.cause == cause or cause in rc.ambiguous_with, where
        cand = next(c for c in res.candidates if c.cause == cause)
        err = abs(cand.estimated_change - f.change)
        if cause == "stem_friction":
            assert rc.cause == cause and err <= 3.5 * rc.change_std, where
        else:
            assert err <= 0.10 * abs(f.change), where


@pytest.mark.slow
@pytest.mark.parametrize("char,dead_band", [("linear", 0.5), ("equal_percentage", None)])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_stiction_is_found_named_and_sized(char, dead_band, seed):
    """Stiction (the dead band grows to 3-6 % of travel at 150 s of 300 s, +-10 % steps, noise
    0.02 degC), on a valve with a healthy 0.5 % dead band or none: detected after the onset,
    named stiction with no rival, the other valve not flagged, Fc within 5 % (measured at
    most 2.0 % over 24 such logs), and the report gives the dead band before and after."""
    from rcatool.model.friction import dead_band_percent
    plant = real_plant(char, dead_band)
    rng = np.random.default_rng(200 + seed)
    for valve in ("process", "utility"):
        f = _fault(rng, plant, valve, "stiction")
        d, res, other = _diagnose_under_steps(plant, f, seed)
        where = f"{char} {valve} {f.change:+.4g} N seed {seed}"
        assert res.status == "faulty" and other.status != "faulty", where
        assert res.detection.time_s >= f.t0, where
        rc = res.root_cause
        assert (rc.cause, rc.ambiguous_with) == ("stiction", ()), where
        assert abs(rc.estimated_change - f.change) <= 0.05 * f.change, where
        v = plant.valve(valve)
        assert rc.dead_band_pct == pytest.approx(
            (dead_band_percent(v), dead_band_percent(v, dFc=rc.estimated_change)))
        out = d.to_report()["valves"][0 if valve == "process" else 1]["root_cause"]
        assert out["parameter"] == "Fc" and out["dead_band_pct"] > 3.0 * 0.95


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_healthy_valves_with_a_half_percent_dead_band_raise_no_alarm(seed):
    """A healthy valve's dry friction (dead band 0.5 % of travel, Fc from
    coulomb_from_dead_band), open loop, moving commands: no valve flagged."""
    import rcatool
    plant = real_plant("linear", 0.5)
    sim = simulate(Scenario(duration=300.0, noise=0.02, excitation="steps", seed=seed), plant)
    d = rcatool.diagnose(sim.log, plant)
    assert [v.valve for v in d.valves if v.status == "faulty"] == []


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_real_valves_give_the_same_verdicts_for_any_chunking():
    """The open-loop replay's stuck flag is carried across chunks like the rest of the chain's
    state: chunks of 1 000 and 7 777 rows and one chunk give the same verdicts (the
    equivalence criterion of tests/test_engine.py)."""
    from rcatool.engine.api import StreamSettings, diagnose_log_streamed
    from rcatool.engine.logs import load_log
    from test_engine import _verdicts
    plant = real_plant("equal_percentage", 1.0)
    f = FaultSpec("process", "spring_stiffness", 400.0, 0.3 * plant.valve("process").k)
    log = load_log(simulate(Scenario(duration=900.0, noise=0.03, excitation="prbs", seed=45,
                                     faults=(f,)), plant).log, plant)
    ref = _verdicts(diagnose_log_streamed(log, plant))
    assert ref[0][0][1] == "faulty"
    for rows in (1000, 7777):
        assert _verdicts(diagnose_log_streamed(log, plant,
                                               stream=StreamSettings(chunk_rows=rows))) == ref


@pytest.mark.slow
def test_a_friction_left_unexamined_says_how_much_the_moves_scatter():
    """Where no tracker has taken the drift out of the residual the move test reads
    (``drift_model = "trend"``), a local median is removed before each move, and behind a
    4-s thermowell its error makes the baseline's scores scatter beyond the noise model
    (1.2-3.9 times on 5 of these 6 valve-logs, docs/decision.md): every move's evidence
    is discounted by that, and a valve left unexamined for friction says so, with the
    factor, on its reason (a spread within the noise model, 1, is not mentioned). With the
    default inlet tracker the residual is scored as it is, and the same logs scatter as
    the noise model says. Healthy 10-min logs of +-10 % steps, noise 0.03 degC, seeds 0-2."""
    import re

    import rcatool
    true = real_plant("linear", 0.5)
    true = dataclasses.replace(true, process=dataclasses.replace(true.process, sensor_tau=4.0))

    def said(drift_model):
        out = []
        for seed in range(3):
            sim = simulate(Scenario(duration=600.0, noise=0.03, excitation="steps", seed=seed),
                           true)
            for v in rcatool.diagnose(sim.log, true, drift_model=drift_model).valves:
                for note in v.notes:
                    if note.startswith(("stem friction not examined", "stiction not examined")):
                        m = re.search(r"the baseline's moves scattered ([0-9.]+) times as much "
                                      r"as the noise model says, and every move's evidence is "
                                      r"discounted by that", note)
                        if m is not None:
                            out.append((seed, v.valve, float(m.group(1))))
        return out

    # both causes' reasons of a valve carry it: at least 3 valve-logs, every factor above 1
    local = said("trend")
    assert len({(s, v) for s, v, _ in local}) >= 3 and min(x for *_, x in local) > 1.0, local
    tracked = said("auto")
    assert len({(s, v) for s, v, _ in tracked}) <= 1 and max(
        (x for *_, x in tracked), default=1.0) < 1.5, tracked


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_growing_dead_band_under_pi_control_is_named_stiction(seed):
    """The PI-controlled utility valve's dead band grows from 0.5 % to 3-6 % of travel along a
    150-s ramp (onset 300 s of 600 s; set-point step at 120 s, operator steps of the process
    valve, noise 0.03 degC), diagnosed with the plant without its dry friction (a data sheet
    says nothing of it): the valve is flagged before the ramp ends and stiction is named or
    in the candidate set. Stick-slip makes the fit objective piecewise in Fc
    (fits.SEARCHED_CAUSES); fitted by slopes from a 0.3-N step, the stiction fit stayed at
    no change and a pneumatic leak took the window."""
    import rcatool
    true = real_plant("linear", 0.5)
    declared = real_plant("linear")
    rng = np.random.default_rng(300 + seed)
    u = true.valve("utility")
    dFc = coulomb_from_dead_band(u, float(rng.uniform(3.0, 6.0))) - u.coulomb_friction
    p1 = true.valve("process").pc_nominal
    steps = tuple((t, p1 * (1.0 + float(rng.choice([-1.0, 1.0]) * rng.uniform(0.03, 0.08))))
                  for t in np.arange(40.0, 600.0, float(rng.uniform(60.0, 120.0))))
    sc = Scenario(duration=600.0, noise=0.03, seed=seed, controller="pi",
                  setpoint=((120.0, 24.3),), operator_steps=steps,
                  faults=(FaultSpec("utility", "stiction", 300.0, float(dFc), 150.0),))
    sim = simulate(sc, true)
    d = rcatool.diagnose(sim.log, declared)
    res = next(v for v in d.valves if v.valve == "utility")
    where = f"seed {seed}: dFc {dFc:.0f} N, {res.status}"
    assert res.status == "faulty", where
    assert 300.0 <= res.detection.time_s <= 450.0, where
    rc = res.root_cause
    assert rc.cause == "stiction" or "stiction" in rc.ambiguous_with, (where, rc.cause)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 4])
def test_a_healthy_band_the_model_lacks_does_not_pull_a_stiction_onset_before_the_fault(seed):
    """The operator-stepped process valve (PI loop on the utility valve, set-point step at
    120 s, noise 0.03 degC) has a healthy 0.5 % dead band the declared plant lacks, and its
    band grows abruptly to 3-6 % of travel at 300 s of 600 s. A step before the fault
    misfits the frictionless model, and one stiction change fitted from before that step
    explains it and the fault after it: without ``decision.later_on_a_healthy_band`` the
    valve was flagged at 291.7 s (seed 1) and 266.9 s (seed 4), before its fault, and seed
    0's was named a pressure drop (measured). Refitted on top of the healthy band that the
    stretch before the alarm shows, the change is placed after the alarm: the valve is
    flagged after its fault, with stiction named. The model has no band, so the change
    is reported on top of the healthy band the data before it show (``healthy_base``:
    0.46 +- 0.05 % on seed 0 for the true 0.5 %; on seeds 1 and 4 none beyond the model's
    own by eta_1, 0 +- 0.5 %), and a note says so."""
    import rcatool
    true = real_plant("linear", 0.5)
    declared = real_plant("linear")
    rng = np.random.default_rng(400 + seed)
    p = true.valve("process")
    dFc = coulomb_from_dead_band(p, float(rng.uniform(3.0, 6.0))) - p.coulomb_friction
    steps = tuple((t, p.pc_nominal * (1.0 + float(rng.choice([-1.0, 1.0])
                                                  * rng.uniform(0.03, 0.08))))
                  for t in np.arange(40.0, 600.0, float(rng.uniform(30.0, 60.0))))
    sc = Scenario(duration=600.0, noise=0.03, seed=seed, controller="pi",
                  setpoint=((120.0, 24.3),), operator_steps=steps,
                  faults=(FaultSpec("process", "stiction", 300.0, float(dFc)),))
    res = rcatool.diagnose(simulate(sc, true).log, declared).valve("process")
    where = f"seed {seed}: dFc {dFc:.0f} N, {res.status}"
    assert res.status == "faulty", where
    assert res.detection.time_s >= 300.0, (where, res.detection.time_s)
    rc = res.root_cause
    assert rc.cause == "stiction" or "stiction" in rc.ambiguous_with, (where, rc.cause)
    if rc.cause == "stiction":
        assert 0.0 <= rc.dead_band_pct[0] <= 1.0 < rc.dead_band_pct[1], (where, rc.dead_band_pct)
        assert any("healthy dead band" in n or "no healthy band" in n for n in res.notes), \
            res.notes


@pytest.mark.slow
def test_an_episode_a_step_back_shows_to_be_stiction_is_re_identified():
    """The closed-loop, operator-stepped process valves of the scorecard's ``real-stiction``
    stratum (benchmarks/real_family.py, seeds 0-2: a plant off its data sheet with healthy
    dead bands and unlogged wandering inlets; the band grows abruptly by 832-1483 N near
    300 s), diagnosed with their true plant. Under one operator step a grown band, a leak,
    a spring and a pressure drop each explain the step's travel: seed 1's first window put
    all four within 1.0 of each other and named the leak. After the step back the leak
    needs a change of the opposite sign, the band none, so the episode is re-identified as
    stiction (``rcatool.engine.review.reidentified``; without it, stiction was top-1 on 1
    of 3 seeds).
    Every seed: faulty, stiction top-1 or in the set, no episode ended; top-1 on >= 2 of 3,
    and a stiction named is sized within 3 sigma of the injected change."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import real_family
    from rcatool.engine.api import diagnose
    items = [it for it in real_family.cases("real-stiction", 3, None)
             if "closed/process/stiction" in it[1]]
    named = 0
    for _, label, scen, opts in items:
        plant, inlet, _ = real_family.true_inputs(scen, opts)
        d = diagnose(simulate(scen, plant, inlet=inlet).log, plant, calibrate=False)
        res, truth = d.valve("process"), scen.faults[0].change
        rc = res.root_cause
        where = f"{label}: {res.status}, {rc.cause if rc else None}, truth {truth:.0f} N"
        assert res.status == "faulty", where
        assert rc.cause == "stiction" or "stiction" in rc.ambiguous_with, where
        assert all(e.end_s is None for e in d.episodes), (where, d.episodes)
        if rc.cause == "stiction":
            named += 1
            assert abs(rc.estimated_change - truth) <= 3.0 * rc.change_std, \
                (where, rc.estimated_change, rc.change_std)
    assert named >= 2, named
