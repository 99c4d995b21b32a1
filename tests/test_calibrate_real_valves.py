"""Calibration of what a data sheet does not say about real valves (model notes §7): the
healthy dry-friction dead band of each valve, and whether the declared characteristic fits.

Ground truth: the simulator's plant (``real_plant`` of tests/test_diagnosis_real_valves.py);
several seeds each.
"""

from __future__ import annotations

import pytest

import dataclasses

import numpy as np

from rcatool.engine.calibrate import calibrate
from rcatool.model.friction import coulomb_from_dead_band, dead_band_percent, friction_ratio
from rcatool.model.plant import default_plant
from rcatool.model.simulate import Scenario, simulate, wandering_inlet
from test_diagnosis_real_valves import real_plant


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_calibration_learns_each_valves_dead_band(seed):
    """A 0.6 % dead band on both valves, 10 min of +-10 % steps, the plant file silent (no
    friction): each valve's dead band is fitted within 4 sigma and 0.15 % of travel of the
    truth (measured 0.53-0.56 % +- 0.14 on 30-min logs of the real family), and the plant the
    calibration returns carries it as Coulomb friction."""
    true = real_plant("linear", 0.6)
    sim = simulate(Scenario(duration=600.0, noise=0.03, excitation="steps", seed=seed), true)
    cal = calibrate(sim.log, default_plant())
    for v in true.valves:
        p = cal.parameter(f"dead_band_{v.name}")
        assert p["status"] == "fitted" and p["unit"] == "%"
        err = abs(p["value"] - dead_band_percent(v))
        assert err <= 4 * p["std"] and err <= 0.15, p
        assert dead_band_percent(cal.plant.valve(v.name)) == pytest.approx(p["value"])
    assert not any("dead band" in w for w in cal.drift_warnings)   # a healthy band


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_closed_loop_calibration_learns_dead_band_and_friction_ratio(seed):
    """30 min in closed loop (PI on Tp through the utility valve, two set-point steps,
    operator steps of 3-10 % on the process valve), both inlets unlogged and wandering by
    0.3 K, dead bands 0.5 / 0.8 %, Fs / Fc 1.15 / 1.3. Each band within 0.05 % of travel
    (the wander, fitted as a constant, had put the process band at 1.4-2.6 %; measured now
    0.50-0.53 and 0.78-0.83 %). The utility valve's small controller moves make its
    breakaway jumps visible: its Fs / Fc is fitted by its profile, within 4 sigma and 0.25
    of the truth (measured 1.07-1.23); the process valve's large steps are not and hold it
    at the plant file's 1 (the jump is invisible behind a 3-10 % move)."""
    base = default_plant()
    valves = []
    for v, band, ratio in zip(base.valves, (0.5, 0.8), (1.15, 1.3)):
        fc = coulomb_from_dead_band(v, band)
        valves.append(dataclasses.replace(v, coulomb_friction=fc, static_friction=ratio * fc))
    true = dataclasses.replace(base, valves=tuple(valves))
    dur = 1800.0
    inlet = wandering_inlet(int(dur * 10) + 1, 0.1, true.process.Tpi, true.process.Tui, 0.3,
                            900.0, seed)
    rng = np.random.default_rng(seed)
    p0 = base.valves[0].pc_nominal
    steps = tuple((float(t), p0 * (1 + rng.choice([-1, 1]) * rng.uniform(0.03, 0.1)))
                  for t in np.arange(60.0, dur, 120.0))
    sc = Scenario(duration=dur, noise=0.03, seed=seed, controller="pi", excitation="constant",
                  setpoint=((600.0, 25.2), (1200.0, 24.5)), operator_steps=steps,
                  resolution=0.01)
    cal = calibrate(simulate(sc, true, inlet=inlet).log, base)
    for v in true.valves:
        band = cal.parameter(f"dead_band_{v.name}")
        assert band["status"] == "fitted"
        assert abs(band["value"] - dead_band_percent(v)) <= 0.05, band
    r = cal.parameter("friction_ratio_utility")
    assert r["status"] == "fitted" and r["unit"] == "-"
    err = abs(r["value"] - friction_ratio(true.valves[1]))
    assert err <= 4 * r["std"] and err <= 0.25, r
    assert friction_ratio(cal.plant.valves[1]) == pytest.approx(r["value"])
    assert cal.parameter("friction_ratio_process")["value"] == 1.0


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_calibration_says_when_the_data_contradict_the_characteristic(seed):
    """Equal-percentage valves declared linear: the calibration names the characteristic the
    process valve's gain follows (evidence measured 2310-2330 against 10.83); linear valves
    declared linear, and equal-percentage ones declared so, raise no such finding."""
    sc = Scenario(duration=600.0, noise=0.03, excitation="steps", seed=seed)
    eq = real_plant("equal_percentage")
    cal = calibrate(simulate(sc, eq).log, default_plant())
    said = [w for w in cal.drift_warnings if "flow gain varies with travel" in w]
    assert said and "process valve" in said[0] and "equal-percentage valve" in said[0]
    assert "the plant file says linear" in said[0]
    for true, declared in ((default_plant(), default_plant()), (eq, eq)):
        cal = calibrate(simulate(sc, true).log, declared)
        assert not any("flow gain varies with travel" in w for w in cal.drift_warnings)
