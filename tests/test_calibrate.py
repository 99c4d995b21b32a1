"""Plant calibration (rcatool.engine.calibrate) on simulated mismatched plants.

Every true plant is drawn by :func:`rcatool.model.simulate.mismatched_plant` in the
ranges of the calibration issue (hA and each Cv -5..+5 %, inlets -0.5..+0.5
degC, sensor lag 0.3-1.5 s); logs are 10-15 min at 10 Hz with noise 0.02-0.05
degC, PRBS or step excitation, white or AR(2) noise, some quantised to 0.01
degC, some with wandering inlets.

Tolerances (justified by the reported 1-sigma, see the module doc of
rcatool.engine.calibrate): on such logs the reported std of hA is 0.1-2.5 %, of the
flow gains 0.2-3 %, of Tui 0.01-0.3 K, of sensor_tau 0.002-0.04 s; over 20
seeds (PRBS/steps, white/AR(2), 0.02-0.05 degC, with and without wander) every
error was within 1.5 sigma. The tests ask for |error| <= 3 sigma AND an
absolute bound (hA, Cv within 3 %; sensor_tau within 0.1 s; Tui within
0.1 degC without wander, 0.3 degC of the record mean with a 0.5 degC wander).
Tpi is physically weakly determined (the process fluid's heat input is
Fp (Tpi - Tp), and Tp moves by only a few % of the 50 K drive, so Tpi and the
process valve's gain are correlated by ~0.98: std 0.25-1.5 K): it must be
either within 3 sigma or reported as held with a reason.
"""

from __future__ import annotations

import hashlib
import math
import tomllib
from datetime import datetime

import numpy as np
import pytest

from rcatool.engine.calibrate import Calibration, calibrate, self_calibrate
from rcatool.errors import ConfigError
from rcatool.model.friction import dead_band_percent, friction_ratio
from rcatool.model.plant import default_plant, load_plant
from rcatool.model.simulate import (FaultSpec, Scenario, mismatched_plant, simulate, wandering_inlet,
                              write_simulation)

NOM = default_plant()
RELATIVE = ("hA", "Cv_process", "Cv_utility")


def _truth(true, sim) -> dict:
    return {"hA": true.process.hA, "Cv_process": true.valves[0].Cv,
            "Cv_utility": true.valves[1].Cv, "Tpi": float(sim.truth["Tpi"].mean()),
            "Tui": float(sim.truth["Tui"].mean()), "sensor_tau": true.process.sensor_tau,
            "pc_offset_process": true.valves[0].pc_offset,
            "pc_offset_utility": true.valves[1].pc_offset,
            "dead_band_process": dead_band_percent(true.valves[0]),
            "dead_band_utility": dead_band_percent(true.valves[1]),
            "friction_ratio_process": friction_ratio(true.valves[0]),
            "friction_ratio_utility": friction_ratio(true.valves[1])}


def _sim(seed, *, excitation="prbs", noise=0.03, kind="white", resolution=0.0, duration=600.0,
         wander=0.0, plant_kw=None, faults=()):
    true, info = mismatched_plant(NOM, seed, **(plant_kw or {}))
    sc = Scenario(duration=duration, rate=10.0, noise=noise, noise_kind=kind,
                  excitation=excitation, seed=seed, resolution=resolution, faults=faults)
    n = int(round(duration * 10)) + 1
    inlet = None
    if wander:
        inlet = wandering_inlet(n, 0.1, true.process.Tpi, true.process.Tui, wander, 400.0, seed)
    return true, info, simulate(sc, true, inlet=inlet)


# ----------------------------------------------------------------------------- simulator options

def test_mismatched_plant_ranges_and_determinism():
    for seed in range(8):
        true, info = mismatched_plant(NOM, seed)
        assert -0.05 <= info["hA_rel"] <= 0.05
        assert true.process.hA == pytest.approx(NOM.process.hA * (1 + info["hA_rel"]))
        for v, v0 in zip(true.valves, NOM.valves):
            rel = info["cv_rel"][v.name]
            assert -0.05 <= rel <= 0.05
            assert v.Cv == pytest.approx(v0.Cv * (1 + rel))
            assert v.dP == v0.dP and v.k == v0.k
        for k in ("Tpi", "Tui"):
            assert abs(info["inlet_offset"][k]) <= 0.5
            assert getattr(true.process, k) == pytest.approx(getattr(NOM.process, k)
                                                             + info["inlet_offset"][k])
        assert 0.3 <= true.process.sensor_tau <= 1.5
    assert mismatched_plant(NOM, 3)[1] == mismatched_plant(NOM, 3)[1]
    same, info = mismatched_plant(NOM, np.random.default_rng(1), hA=None, cv=None, inlet=None,
                                  tau=None)
    assert same.process == NOM.process and same.valves == NOM.valves


def test_wandering_inlet_is_slow_bounded_and_centred():
    n, dt = 6001, 0.1
    w = wandering_inlet(n, dt, 76.0, 15.6, 0.5, 300.0, 7)
    assert w.shape == (n, 2)
    assert np.allclose(w.mean(axis=0), [76.0, 15.6])
    assert np.allclose(np.abs(w - w.mean(axis=0)).max(axis=0), 0.5)
    # slow: the largest change per sample is far below what the process follows
    assert np.abs(np.diff(w, axis=0)).max() < 0.5 * 2 * np.pi * dt / (0.31 * 0.8 * 300) * 2
    assert not np.allclose(w[:, 0] - 76.0, w[:, 1] - 15.6)   # independent wander
    assert np.array_equal(w, wandering_inlet(n, dt, 76.0, 15.6, 0.5, 300.0, 7))
    with pytest.raises(ConfigError):
        wandering_inlet(10, 0.1, 76.0, 15.6, -1.0, 300.0, 0)


# ----------------------------------------------------------------------------- accuracy

CASES = [
    # id, seed, excitation, noise, kind, resolution, duration, wander
    ("prbs-white-quantised", 4, "prbs", 0.035, "white", 0.01, 600.0, 0.0),
    ("steps-ar2-quantised", 3, "steps", 0.02, "ar2", 0.01, 600.0, 0.0),
    ("steps-ar2", 7, "steps", 0.035, "ar2", 0.0, 900.0, 0.0),
    ("prbs-ar2-wander", 10, "prbs", 0.035, "ar2", 0.01, 900.0, 0.5),
]


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_calibration_recovers_mismatched_plant(case):
    _, seed, exc, noise, kind, res, dur, wander = case
    true, _, sim = _sim(seed, excitation=exc, noise=noise, kind=kind, resolution=res,
                        duration=dur, wander=wander)
    cal = calibrate(sim.log, NOM)
    assert isinstance(cal, Calibration)
    truth = _truth(true, sim)
    for p in cal.parameters:
        name, err = p["name"], p["value"] - truth[p["name"]]
        if name.startswith("pc_offset_"):
            # the true plant has none: fitted near zero, or not identifiable on this log
            if p["fitted"]:
                assert abs(err) <= 3 * p["std"], (p, truth[name])
                assert abs(err) < 0.02 * NOM.valve(name[10:]).pc_nominal, p
            else:
                assert p["status"] == "held" and p["value"] == 0.0
            continue
        if name.startswith("friction_ratio_"):
            # Fs / Fc of a frictionless valve: no band to break away from, held at nominal
            assert not p["fitted"] and p["value"] == p["nominal"] == 1.0, p
            continue
        if name == "Tpi" or name.startswith("dead_band_"):
            # Tpi, and the dead band of these frictionless valves: fitted within 3 sigma of
            # the truth, or not identifiable and held at nominal
            if p["fitted"]:
                assert abs(err) <= 3 * p["std"], (p, truth[name])
            else:
                assert p["status"] == "held" and "not identifiable" in p["reason"]
                assert p["value"] == p["nominal"]
            continue
        if p["conditional"]:
            # an effective value: fitted with a held dead band's prior uncertainty counted
            # (measured on the PRBS log with wander: Cv_process conditional on it)
            assert p["fitted"] and "dead_band_" in p["reason"], p
        else:
            assert p["fitted"] and p["identifiable"] and p["status"] == "fitted", p
        assert p["std"] > 0
        assert abs(err) <= 3 * p["std"], (p, truth[name])
        if name in RELATIVE:
            assert abs(err) / truth[name] < 0.03, (p, truth[name])
            assert p["drift_pct"] == pytest.approx(100 * (p["value"] / p["nominal"] - 1))
        elif name == "sensor_tau":
            assert abs(err) < 0.1, p
        elif name == "Tui":
            assert abs(err) < (0.3 if wander else 0.1), p
    # the calibrated plant carries the fitted values
    assert cal.plant.process.hA == cal.parameter("hA")["value"]
    assert cal.plant.valves[1].Cv == cal.parameter("Cv_utility")["value"]
    assert cal.plant.valves[0].dP == NOM.valves[0].dP
    # noise model: level near the truth without wander, colour found for AR(2) noise
    for fluid in ("Tp", "Tu"):
        nz = cal.noise[fluid]
        assert nz["std"] < nz["rms_nominal"]
        if not wander:
            assert nz["std"] == pytest.approx(math.hypot(noise, res / math.sqrt(12)), rel=0.2)
        if kind == "ar2":
            assert len(nz["ar"]) >= 2 and nz["innovation_std"] < 0.8 * nz["std"]
    assert not cal.drift_warnings
    text = cal.summary_text()
    for name in ("hA", "Cv_process", "Cv_utility", "Tpi", "Tui", "sensor_tau", "Tp:", "Tu:"):
        assert name in text


@pytest.mark.slow
@pytest.mark.parametrize("seed,noise", [(21, 0.0), (22, 0.03), (23, 0.03)])
def test_ideal_sensor_is_fitted_as_one(seed, noise):
    """A plant whose sensors have no lag: tau may reach 0, so hA and Cv are not biased.

    (With tau bounded below at the smallest replayed lag, 0.05 s, the fit put
    hA and Cv ~2 % off -- 10 sigma -- to mimic a lag that was not there.) The
    process valve's Cv is known to about 2 % here: the inlets may wander (the
    calibration's wander nuisance), and Tpi trades against Cv_process.
    """
    true, _, sim = _sim(seed, excitation="steps", noise=noise, plant_kw={"tau": None})
    assert true.process.sensor_tau == 0.0
    cal = calibrate(sim.log, NOM)
    truth = _truth(true, sim)
    tau = cal.parameter("sensor_tau")
    assert tau["value"] < 0.02 + 3 * tau["std"], tau
    for name in RELATIVE:
        p = cal.parameter(name)
        err = p["value"] / truth[name] - 1
        if noise == 0.0:
            assert abs(err) < 1e-4, p               # noise-free: the model is the simulator's
        else:
            assert abs(p["value"] - truth[name]) <= 3 * p["std"] and abs(err) < 0.02, p
    assert cal.plant.process.sensor_tau == 0.0      # below 0.05 s a plant file has an ideal sensor


@pytest.mark.slow
def test_constant_commands_report_collinear_parameters_not_identifiable():
    true, _, sim = _sim(21, excitation="constant", noise=0.03, duration=600.0)
    cal = calibrate(sim.log, NOM)
    by = {p["name"]: p for p in cal.parameters}
    # one steady state: nothing is identified on its own
    assert not any(p["identifiable"] for p in cal.parameters), cal.summary_text()
    assert by["sensor_tau"]["status"] == "held"
    assert by["sensor_tau"]["value"] == NOM.process.sensor_tau
    held = [p for p in cal.parameters if p["status"] == "held"]
    assert len(held) >= 3
    for p in held:
        assert "not identifiable" in p["reason"] and p["value"] == p["nominal"]
    # at most two effective values (two steady-state numbers), none wild
    eff = [p for p in cal.parameters if p["fitted"]]
    assert len(eff) <= 2
    for p in eff:
        assert p["status"] == "conditional" and "effective" in p["reason"]
        if p["name"] in RELATIVE:
            assert abs(p["value"] / p["nominal"] - 1) < 0.15, p
        else:
            assert abs(p["value"] - p["nominal"]) < 2.0, p
    assert any("constant" in w for w in cal.warnings)
    assert not cal.drift_warnings
    # the effective values do make the model consistent with the steady state
    for fluid in ("Tp", "Tu"):
        assert cal.noise[fluid]["std"] < 0.05 < cal.noise[fluid]["rms_nominal"]


# ----------------------------------------------------------------------------- files, provenance

@pytest.fixture(scope="module")
def file_calibration(tmp_path_factory):
    """A healthy-then-faulty log on file, calibrated on its healthy window only."""
    tmp = tmp_path_factory.mktemp("cal")
    fault = FaultSpec("process", "pressure_drop", 450.0, -20e3)
    true, _, sim = _sim(5, excitation="steps", noise=0.03, resolution=0.01, duration=600.0,
                        faults=(fault,))
    path = tmp / "healthy_then_fault.csv"
    write_simulation(sim, path)
    cal = calibrate(path, NOM, windows=[(0.0, 440.0)])
    return cal, path, true, sim, tmp


def test_windows_exclude_a_fault(file_calibration):
    cal, _, true, sim, _ = file_calibration
    assert cal.windows == [{"source": 0, "start_s": 0.0, "stop_s": 440.0, "commands": "held"}]
    truth = _truth(true, sim)
    for name in RELATIVE:
        p = cal.parameter(name)
        assert p["identifiable"]
        assert abs(p["value"] - truth[name]) <= max(3 * p["std"], 0.0), p
        assert abs(p["value"] / truth[name] - 1) < 0.03


def test_toml_round_trip_and_provenance(file_calibration):
    cal, path, _, _, tmp = file_calibration
    out = cal.write(tmp / "calibrated.toml")
    text = out.read_text()
    assert text == cal.to_toml()
    back = load_plant(out)
    assert back == cal.plant                     # values and the whole calibration table
    assert back.process.hA == cal.parameter("hA")["value"]
    assert back.valves[0].Cv == cal.parameter("Cv_process")["value"]
    table = tomllib.loads(text)["calibration"]
    assert table["schema"] == "rcatool.calibration/1"
    assert table["sources"][0]["path"].endswith("healthy_then_fault.csv")
    assert table["sources"][0]["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    assert table["windows"] == [{"source": 0, "start_s": 0.0, "stop_s": 440.0, "commands": "held"}]
    stamp = datetime.fromisoformat(table["date"])
    assert stamp.utcoffset().total_seconds() == 0
    from rcatool.version import __version__
    assert table["tool_version"] == __version__
    for p in cal.parameters:
        row = table["parameters"][p["name"]]
        assert row["value"] == p["value"] and row["nominal"] == p["nominal"]
        assert row["identifiable"] == p["identifiable"] and row["status"] == p["status"]
        if p["fitted"]:
            assert row["std"] == p["std"] > 0
        if p["name"] in RELATIVE:
            assert row["drift_pct"] == pytest.approx(p["drift_pct"])
    for fluid in ("Tp", "Tu"):
        assert table["noise"][fluid]["std"] == cal.noise[fluid]["std"]
        assert table["noise"][fluid]["ar"] == cal.noise[fluid]["ar"]
    assert table["drift_warnings"] == cal.drift_warnings


@pytest.mark.slow
def test_calibrated_plant_file_runs_in_diagnose(file_calibration):
    import rcatool
    cal, path, _, _, tmp = file_calibration
    plant_file = cal.write(tmp / "for_diagnose.toml")
    diag = rcatool.diagnose(path, plant=plant_file)
    assert [v.valve for v in diag.valves] == ["process", "utility"]
    assert diag.plant.process.hA == cal.plant.process.hA
    assert diag.plant.calibration == cal.plant.calibration


# ----------------------------------------------------------------------------- logged inlets, drift

def test_logged_inlets_are_inputs_and_drift_is_warned():
    # fouled heat exchanger (hA -15 %), partly blocked process valve (Cv -15 %), wandering
    # inlets that ARE logged
    true, _, sim = _sim(8, excitation="prbs", noise=0.03, duration=600.0, wander=0.5,
                        plant_kw={"hA": (-0.15, -0.15), "cv": (-0.15, -0.15)})
    log = sim.log.assign(Tpi=sim.truth["Tpi"].to_numpy(), Tui=sim.truth["Tui"].to_numpy())
    cal = calibrate(log, NOM)
    truth = _truth(true, sim)
    for name in ("Tpi", "Tui"):
        p = cal.parameter(name)
        assert p["status"] == "logged" and not p["fitted"] and p["value"] == p["nominal"]
    for name in RELATIVE + ("sensor_tau",):
        p = cal.parameter(name)
        assert p["identifiable"], p
        assert abs(p["value"] - truth[name]) <= 3 * p["std"], p
    assert cal.parameter("hA")["drift_pct"] == pytest.approx(-15, abs=2)
    assert any("hA" in w and "fouling?" in w for w in cal.drift_warnings), cal.drift_warnings
    assert any("process valve" in w and "blocked" in w for w in cal.drift_warnings)
    assert cal.plant.calibration["drift_warnings"] == cal.drift_warnings


# ----------------------------------------------------------------------------- self-calibration

def test_self_calibrate_on_a_baseline_window():
    from rcatool.engine.logs import load_log
    true, _, sim = _sim(11, excitation="steps", noise=0.03, resolution=0.01, duration=300.0)
    log = load_log(sim.log, NOM)
    cal = self_calibrate(log, NOM, (0, 750))
    assert cal.windows == [{"source": 0, "start_s": 0.0, "stop_s": 74.9, "commands": "held"}]
    assert cal.plant.calibration["method"].startswith("self-calibration")
    assert cal.plant.calibration["sources"][0]["path"] == "<in-memory data>"
    assert len(cal.plant.calibration["sources"][0]["data_sha256"]) == 64
    truth = _truth(true, sim)
    assert cal.fitted
    for p in cal.parameters:
        if p["identifiable"]:
            assert abs(p["value"] - truth[p["name"]]) <= 4 * p["std"], p
        elif not p["fitted"]:
            assert p["value"] == p["nominal"]
    # a constant-command baseline identifies nothing on its own
    _, _, flat = _sim(12, excitation="constant", noise=0.03, duration=120.0)
    cal2 = self_calibrate(load_log(flat.log, NOM), NOM, (0, 750))
    assert not cal2.identifiable
    assert cal2.parameter("sensor_tau")["status"] == "held"


def test_bad_arguments():
    true, _, sim = _sim(0, excitation="steps", duration=60.0)
    with pytest.raises(ConfigError, match="fit"):
        calibrate(sim.log, NOM, fit=("hA", "friction"))
    with pytest.raises(ConfigError, match="window"):
        calibrate(sim.log, NOM, windows=[(30.0, 10.0)])
    with pytest.raises(ConfigError, match="prior_sd"):
        calibrate(sim.log, NOM, prior_sd={"k": 1.0})
    from rcatool.errors import InputError
    with pytest.raises(InputError, match="no usable window"):
        calibrate(sim.log, NOM, windows=[(0.0, 5.0)])


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_baseline_calibration_fits_the_dead_band_as_a_nuisance(seed):
    """The self-calibration fits the valves' dead bands beside the sensor lag, so that the
    lag does not imitate them (a band delays the response at every reversal as a lag
    does), and does not apply them (BAND_NUISANCE). Closed loop (PI on Tp through the
    utility valve, operator steps of 3-10 % on the process valve every minute), a 0.9 %
    band the plant file does not know, a 1.0 s lag: on a 150-s baseline the lag comes out
    within 0.1 s (measured 0.01-0.05 s; fitted without the bands 1.21-1.62 s), and the
    diagnosed plant keeps the plant file's frictionless valves."""
    import dataclasses
    from rcatool.engine.calibrate import DEFAULT_FIT, self_calibrate
    from rcatool.engine.logs import load_log
    from rcatool.engine.selfcal import BAND_NUISANCE, calibrate_on_baseline
    from rcatool.model.friction import coulomb_from_dead_band
    from rcatool.model.simulate import Scenario, simulate
    band, tau = 0.9, 1.0
    true = dataclasses.replace(NOM, process=dataclasses.replace(NOM.process, sensor_tau=tau),
                               valves=tuple(dataclasses.replace(
                                   v, coulomb_friction=coulomb_from_dead_band(v, band),
                                   static_friction=1.2 * coulomb_from_dead_band(v, band))
                                   for v in NOM.valves))
    rng = np.random.default_rng(seed)
    p0 = NOM.valves[0].pc_nominal
    steps = tuple((float(t), p0 * (1 + rng.choice([-1, 1]) * rng.uniform(0.03, 0.1)))
                  for t in np.arange(30.0, 300.0, 60.0))
    sc = Scenario(duration=300.0, noise=0.03, seed=seed, controller="pi", excitation="constant",
                  operator_steps=steps, resolution=0.01)
    log = load_log(simulate(sc, true).log, NOM)
    bc = calibrate_on_baseline(log, NOM, (0, 1500), True, False, [])
    assert not set(BAND_NUISANCE) & set(bc.applied)
    assert [v.coulomb_friction for v in bc.plant.valves] == [0.0, 0.0]
    p = bc.cal.parameter("dead_band_utility")
    assert p["status"] == "fitted" and abs(p["value"] - band) <= 4 * p["std"]
    lag = bc.cal.parameter("sensor_tau")
    assert "sensor_tau" in bc.applied and abs(lag["value"] - tau) <= 0.1
    without = self_calibrate(log, NOM, (0, 1500), fit=[f for f in DEFAULT_FIT if f not in
                                                       ("dead_band", "friction_ratio")])
    assert without.parameter("sensor_tau")["value"] - tau > 0.15
