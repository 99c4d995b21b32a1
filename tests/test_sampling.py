"""Historian data: sample periods of 0.1-10 s and compressed archives (issue 15 items 1-2)."""

from __future__ import annotations


import pytest

import rcatool
from rcatool.diagnosis.baseline import default_baseline_s
from rcatool.diagnosis.detection import COMPRESSION_ALLOWANCE, compression_floor
from rcatool.diagnosis.settings import DiagnoseSettings
from rcatool.errors import ConfigError
from rcatool.io.logconfig import parse_log_table
from rcatool.model.actuator import substeps
from rcatool.model.check import check_plant, format_check
from rcatool.model.plant import default_plant
from rcatool.model.simulate import FaultSpec, Scenario, simulate
from rcatool.signal.noise import MIN_NOISE_SAMPLES


@pytest.mark.parametrize("dt", [0.1, 0.25, 0.5, 1.0, 2.0, 5.0, 10.0])
def test_substeps_keep_the_fine_grid_at_every_sample_period(dt):
    n = substeps(dt, 0.1)
    assert 0.05 < dt / n <= 0.1 + 1e-12


@pytest.mark.parametrize("dt", [0.1, 1.0, 5.0, 10.0])
def test_default_baseline_holds_enough_samples(dt):
    b = default_baseline_s(600.0, dt)
    assert b / dt >= MIN_NOISE_SAMPLES
    assert b >= 0.25 * 600.0


def test_plant_check_sample_period_derives_what_is_lost():
    fine = check_plant(default_plant())
    assert fine.sampling == {}
    for T in (1.0, 5.0, 10.0):
        chk = check_plant(default_plant(), sample_period_s=T)
        for name, s in chk.sampling.items():
            lost = {tuple(p["causes"]) for p in s["lost"] if p["excitation"] == "constant"}
            assert ("pressure_drop", "pneumatic_leak") in lost
            assert s["friction_below_one_sample"]
        assert f"Sampled every {T:g} s" in format_check(chk)
    chk = check_plant(default_plant(), sample_period_s=0.1)
    assert all(not s["lost"] and not s["friction_below_one_sample"]
               for s in chk.sampling.values())
    with pytest.raises(ConfigError):
        check_plant(default_plant(), sample_period_s=0.0)


def test_what_a_sample_period_loses_keeps_the_causes_in_each_others_candidate_set():
    from rcatool.diagnosis.decision import _unsampled_rivals
    from rcatool.model.check import lost_to_sampling
    plant = default_plant()
    assert lost_to_sampling(plant, "process", 0.1) == {"constant": frozenset(),
                                                        "moving": frozenset()}
    lost = lost_to_sampling(plant, "utility", 1.0)
    chk = check_plant(plant, sample_period_s=1.0).sampling["utility"]["lost"]
    assert lost["moving"] == {frozenset(p["causes"]) for p in chk if p["excitation"] == "prbs"}
    assert frozenset({"pressure_drop", "spring_stiffness"}) in lost["moving"]
    assert _unsampled_rivals("spring_stiffness", lost, True) == {"pressure_drop"}
    assert _unsampled_rivals("pressure_drop", lost, False) == {"pneumatic_leak",
                                                                "spring_stiffness"}
    assert _unsampled_rivals("stem_friction", lost, True) == set()
    assert _unsampled_rivals("pressure_drop", None, True) == set()


def test_log_compression_deviation_is_validated_and_converted():
    cfg = parse_log_table({"units": {"Tp": "degF", "pc1": "%"},
                           "percent_span": {"pc1": [0.0, 2.0e6]},
                           "compression_deviation": {"Tp": 0.09, "Tu": 0.02, "pc1": 0.5}})
    can = cfg.compression_canonical()
    assert can["Tp"] == pytest.approx(0.05)
    assert can["Tu"] == pytest.approx(0.02)
    assert can["pc1"] == pytest.approx(1.0e4)
    assert parse_log_table(cfg.to_table()) == cfg
    for bad in ({"Tq": 0.1}, {"Tp": -0.1}, {"Tp": "x"}):
        with pytest.raises(ConfigError, match="compression_deviation"):
            parse_log_table({"compression_deviation": bad})


def test_compression_floor_is_an_allowance_not_a_variance():
    shift, frac = compression_floor(0.02, 4.0)
    assert shift == pytest.approx(COMPRESSION_ALLOWANCE * 0.02)
    assert frac == pytest.approx(shift / 4.0)
    assert compression_floor(0.0, 4.0) == (0.0, 0.0)


#: The simulator's own logs change each command at a sample and hold it (it is the
#: controller's clock), so these diagnoses take the commands as held; a historian's
#: export of the same plant is the hist family's (benchmarks/historian_family.py).
HELD = DiagnoseSettings(command_timing="held")


def _scenario(dt, seed, faults=(), duration=900.0):
    return Scenario(name="sampling", duration=duration, rate=1.0 / dt, noise=0.02,
                    excitation="steps", excitation_period=20.0, seed=seed, faults=faults)


@pytest.mark.slow
@pytest.mark.parametrize("dt", [1.0, 5.0, 10.0])
def test_healthy_logs_raise_no_alarm_at_coarse_sampling(dt):
    for seed in (1, 2, 3):
        d = rcatool.diagnose(simulate(_scenario(dt, seed)).log, settings=HELD)
        assert not d.any_fault, (dt, seed, [v.notes for v in d.valves])
        assert not d.episodes


@pytest.mark.slow
@pytest.mark.parametrize("dt", [5.0, 10.0])
@pytest.mark.parametrize("valve,cause,change", [("utility", "pressure_drop", -1.8e5),
                                                ("process", "pneumatic_leak", -2.0e5),
                                                ("utility", "spring_stiffness", 1800.0)])
def test_large_faults_at_coarse_sampling_are_found_or_undetermined(dt, valve, cause, change):
    """A large fault (dP -30 %, leak -17 %, spring +30 %) under 20-s steps, onset 400 s of
    900 s: found in both seeds at 5 and 10 s (measured on seeds 1-3: all found; at 10 s
    the fit windows reach back to hold MIN_NOISE_SAMPLES samples, and the CUSUMs decide
    a step before the drift tracker absorbs it)."""
    for seed in (1, 2):
        sim = simulate(_scenario(dt, seed, (FaultSpec(valve, cause, 400.0, change),),
                                 duration=900.0))
        v = rcatool.diagnose(sim.log, settings=HELD).valve(valve)
        assert v.status == "faulty", (dt, seed, v.notes)
