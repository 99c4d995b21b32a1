"""Diagnosis of plants off their nominal model: calibrate, then no false alarms.

The true plants are drawn by :func:`rcatool.model.simulate.mismatched_plant` in the
calibration issue's ranges (hA and each Cv -5..+5 %, inlets -0.5..+0.5 degC,
sensor lag 0.3-1.5 s), with the inlet temperatures wandering (up to 0.3 degC,
slowest period 900 s, unlogged) and 0.01 degC resolution. The plant is
calibrated on a separate 15-minute healthy log, as a user would
(``rcatool calibrate healthy.parquet -o plant.toml``), then later logs are
diagnosed with it (``--plant plant.toml``). Seeds are not the scorecard's.
"""

from __future__ import annotations

import json

import jsonschema
import numpy as np
import pytest

from rcatool.engine.calibrate import calibrate
from rcatool.engine.api import diagnose
from rcatool.report.json import load_schema
from rcatool.model.simulate import FaultSpec, Scenario, mismatched_plant, simulate, wandering_inlet
from verdicts import assert_no_change_found

SCHEMA = load_schema()


def _log(true, scen, wander_seed):
    n = int(round(scen.duration * scen.rate)) + 1
    rng = np.random.default_rng(wander_seed)
    inlet = wandering_inlet(n, 1.0 / scen.rate, true.process.Tpi, true.process.Tui,
                            float(rng.uniform(0.1, 0.3)), 900.0, rng)
    return simulate(scen, true, inlet=inlet)


def _calibrated(seed):
    true, _ = mismatched_plant(None, 500 + seed)
    healthy = Scenario(name="healthy", duration=900.0, noise=0.03, excitation="prbs",
                       resolution=0.01, seed=900 + seed)
    return true, calibrate(_log(true, healthy, 40 + seed).log).plant


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 3])
@pytest.mark.parametrize("excitation", ["constant", "steps", "prbs"])
def test_healthy_mismatched_plant_raises_no_alarm(seed, excitation):
    true, plant = _calibrated(seed)
    scen = Scenario(name="later", duration=600.0, noise=0.02 + 0.01 * seed,
                    excitation=excitation, resolution=0.01, seed=seed)
    d = diagnose(_log(true, scen, 70 + seed).log, plant)
    jsonschema.validate(json.loads(json.dumps(d.to_report())), SCHEMA)
    for v in d.valves:
        assert_no_change_found(v)
    assert not any("baseline" in w and "faulty" in w for w in d.warnings), d.warnings
    assert d.settings.drift_model == "inlet"        # inlets not logged: wander is tracked


@pytest.mark.slow
@pytest.mark.parametrize("seed,valve,cause,rel", [
    (1, "process", "pressure_drop", -0.3),
    (2, "utility", "spring_stiffness", 0.3),
    (3, "utility", "pneumatic_leak", -0.08),
    (4, "process", "pneumatic_leak", 0.08),
])
def test_fault_on_mismatched_plant_is_found(seed, valve, cause, rel):
    true, plant = _calibrated(seed)
    v = true.valve(valve)
    nominal = {"pressure_drop": v.dP, "spring_stiffness": v.k, "pneumatic_leak": v.pc_nominal}
    fault = FaultSpec(valve, cause, 300.0, rel * nominal[cause])
    scen = Scenario(name="later", duration=600.0, noise=0.03, excitation="steps",
                    resolution=0.01, seed=seed, faults=(fault,))
    d = diagnose(_log(true, scen, 80 + seed).log, plant)
    got = d.valve(valve)
    assert got.status == "faulty", got.notes
    assert 299.0 <= got.detection.time_s <= 310.0, got.detection
    rc = got.root_cause
    assert rc.cause == cause or cause in rc.ambiguous_with, rc
    if rc.cause == cause:
        assert rc.estimated_change == pytest.approx(fault.change, rel=0.25)
    # the other valve: no change found (undetermined only where its moves could not show a
    # doubling of friction with the promised power)
    assert_no_change_found(d.valve("utility" if valve == "process" else "process"))


def test_self_calibration_is_reported():
    """Default diagnose on a lagging sensor: the baseline fit applies the lag and says so."""
    from rcatool.report.content import calibration_text
    from rcatool.report.text import summary_text
    true, _ = mismatched_plant(None, 31, hA=None, cv=None, inlet=None, tau=(1.0, 1.2))
    scen = Scenario(name="lag", duration=400.0, noise=0.02, excitation="prbs", seed=31)
    d = diagnose(simulate(scen, true).log)
    rep = json.loads(json.dumps(d.to_report()))
    jsonschema.validate(rep, SCHEMA)
    cal = rep["calibration"]
    assert cal["source"] == "baseline self-calibration"
    assert "sensor_tau" in cal["applied"]
    tau = next(p for p in cal["parameters"] if p["name"] == "sensor_tau")
    assert tau["applied"] and abs(tau["value"] - true.process.sensor_tau) <= 3 * tau["std"] + 0.02
    assert d.plant.process.sensor_tau == tau["value"]
    assert "sensor_tau" in calibration_text(cal)
    assert summary_text(rep).splitlines()[1].startswith("model: baseline self-calibration applied")
    for v in d.valves:
        assert v.status == "healthy", (v.valve, v.detection, v.notes)
    off = diagnose(simulate(scen, true).log, calibrate=False).to_report()["calibration"]
    assert off["source"] == "none (nominal plant)"


def test_move_test_dead_zone_is_a_soft_threshold_on_the_friction_estimate():
    from rcatool.diagnosis.movetest import beyond_model_accuracy
    sigma_w = 0.02                                     # [K]
    norms = np.array([0.001, 0.001, 0.0002, 0.0002, np.nan])   # [K per N s/m]
    # estimates z sigma_w / norm [N s/m]: 100, -40, 300, -300, (none)
    z = np.array([5.0, -2.0, 3.0, -3.0, 1.0])
    got = beyond_model_accuracy(z, norms, sigma_w, 75.0)
    # hand: shrink by 75 N s/m, back to z = est norm / sigma_w
    assert got[0] == pytest.approx(25.0 * 0.001 / sigma_w)      # 1.25
    assert got[1] == 0.0                                         # within the dead zone
    assert got[2] == pytest.approx(225.0 * 0.0002 / sigma_w)     # 2.25
    assert got[3] == pytest.approx(-2.25)
    assert np.isnan(got[4])


def _inlet_offset_fits(fault=None, seed=11, window=(1000, 2400), det=2300):
    """No-change and change fits of the utility valve, with and without the inlet nuisance,
    on a nominal plant whose utility inlet sits 0.4 degC above the plant file's value
    (unlogged). The context is the simulator's truth (temperatures and valve
    state), so only the inlet is wrong. Returns (G without, G with the nuisance,
    the fits with it) [chi-square units, kappa = 1]."""
    import dataclasses
    from rcatool.diagnosis.fits import FitProblem, fit_window
    from truth_context import utility_truth_context
    from rcatool.diagnosis.nuisance import NuisancePrior
    from rcatool.model.plant import default_plant
    nominal = default_plant()
    true = dataclasses.replace(nominal, process=dataclasses.replace(
        nominal.process, Tui=nominal.process.Tui + 0.4))
    scen = Scenario(name="offset", duration=300.0, noise=0.02, excitation="steps",
                    seed=seed, faults=() if fault is None else (fault,))
    sim = simulate(scen, true)
    a, b = window
    ctx, x0 = utility_truth_context(sim, nominal.process, a)
    pc = sim.log["pc2"].to_numpy()
    valve = nominal.valve("utility")
    inlet_only = NuisancePrior(hA=1e-9, Cv=1e-9, inlet=0.5, wander=0.3, sensor_tau=1e-9,
                               source="test")
    out = []
    for prior in (None, inlet_only):
        prob = FitProblem(valve, pc, ctx, x0, np.zeros(0), 0.02, a, b, prior)
        fits = fit_window(prob, (1, b - a - 20), det - a, max_ramp_s=0.0)
        out.append((fits.J0 - min(c.J for c in fits.candidates), fits))
    return out[0][0], out[1][0], out[1][1]


@pytest.mark.slow
@pytest.mark.parametrize("seed", [11, 12, 13])
def test_inlet_nuisance_absorbs_an_inlet_offset_but_not_a_fault(seed):
    """An unlogged inlet offset scales the response to every move with the flow; with the
    inlet nuisance no change remains -- while a real fault in the same window still
    stands out, at the right onset."""
    from rcatool.diagnosis.decision import confirm_threshold
    eta = confirm_threshold(4 * 140.0)
    plain, inlet, _ = _inlet_offset_fits(seed=seed)
    assert inlet < eta < plain
    from rcatool.model.plant import default_plant
    fault = FaultSpec("utility", "pressure_drop", 180.0, -0.2 * default_plant().valve("utility").dP)
    _, faulty, fits = _inlet_offset_fits(fault, seed=seed)
    assert faulty > 10 * eta
    best = min(fits.candidates, key=lambda c: c.J)
    assert best.cause in ("pressure_drop", "spring_stiffness", "pneumatic_leak")
    assert abs(best.onset_index - 1800) <= 10


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2])
def test_two_faults_are_both_found_beyond_the_coupling(seed):
    """The second fault moves the operating point, where an hA known only roughly misfits
    the other fluid: the hA nuisance of every fit keeps that apart from a change, and a
    real second fault still stands out."""
    from rcatool.model.plant import default_plant
    p = default_plant()
    f1 = FaultSpec("process", "pressure_drop", 150.0, -0.3 * p.valve("process").dP)
    f2 = FaultSpec("utility", "pneumatic_leak", 320.0, -0.08 * p.valve("utility").pc_nominal)
    scen = Scenario(name="double", duration=480.0, noise=0.03, excitation="steps",
                    seed=seed, faults=(f1, f2))
    d = diagnose(simulate(scen).log)
    jsonschema.validate(json.loads(json.dumps(d.to_report())), SCHEMA)
    for f in (f1, f2):
        got = d.valve(f.valve)
        assert got.status == "faulty", (f, got.notes)
        assert f.t0 - 1.0 <= got.detection.time_s <= f.t0 + 10.0, got.detection
        rc = got.root_cause
        assert rc.cause == f.cause or f.cause in rc.ambiguous_with, rc
