"""Calibration of what a data sheet does not say about real valves (model notes §7): the
healthy dry-friction dead band of each valve, and whether the declared characteristic fits.

Ground truth: the simulator's plant (``real_plant`` of tests/test_diagnosis_real_valves.py);
several seeds each.
"""

from __future__ import annotations

import pytest

from rcatool.engine.calibrate import calibrate
from rcatool.model.friction import dead_band_percent
from rcatool.model.plant import default_plant
from rcatool.model.simulate import Scenario, simulate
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
