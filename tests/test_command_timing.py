"""The logged commands between samples: held on the controller's clock, a ramp when slower.

Ground truth: the simulator at 10 Hz with operator moves at times unrelated to any export
grid, read back every 1, 5 and 10 s as a historian's step export does (each command the
last value at or before the grid time). Replaying those samples with the command held
delays every move by half a period on average; the straight line between samples is the
expected path of a change at an unknown time within the period.
"""

from __future__ import annotations

import numpy as np
import pytest

from rcatool.diagnosis.settings import DiagnoseSettings
from rcatool.errors import ConfigError
from rcatool.model.actuator import characteristic_args, flow_gain
from rcatool.model.friction import friction_args
from rcatool.model.plant import default_plant
from rcatool.model.replay import CONTROLLER_SCAN_S, command_ramps, replay_plant
from rcatool.model.simulate import Scenario, simulate


def _operator_moves(rng, pc_nominal: float, duration: float) -> tuple:
    """Moves of 3-10 % of the nominal command every 20-60 s, at times off any grid."""
    t, steps = 20.0 + rng.uniform(0.0, 1.0), []
    while t < duration - 20.0:
        steps.append((float(t), pc_nominal * (1.0 + rng.choice([-1.0, 1.0])
                                              * rng.uniform(0.03, 0.10))))
        t += rng.uniform(20.0, 60.0)
    return tuple(steps)


def _replay_error(sim, plant, period: float, ramp: bool) -> np.ndarray:
    """Replayed minus true process reading at the export's samples [K]."""
    k = int(round(period * sim.scenario.rate))
    idx = np.arange(0, len(sim.log), k)
    tr = sim.truth
    proc = plant.process
    vpar = np.array([[v.m, v.mu, v.k, v.Aa, flow_gain(v), *characteristic_args(v),
                      *friction_args(v)] for v in plant.valves])
    x0 = np.array([tr.X1[0], 0.0, tr.X2[0], 0.0, 0.0, 0.0])
    T0 = np.array([tr.Tp_true[0], tr.Tu_true[0], tr.Tp_sensor[0], tr.Tu_sensor[0]])
    pc = np.ascontiguousarray(sim.log[["pc1", "pc2"]].to_numpy()[idx])
    out = replay_plant(vpar, period, int(round(period / 0.1)), pc, ramp,
                       np.tile([proc.Tpi, proc.Tui], (idx.size, 1)), x0, T0, proc.Vp, proc.Vu,
                       proc.a, proc.b, proc.sensor_tau)
    return out[:, 0] - tr.Tp_sensor.to_numpy()[idx]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_ramped_command_replays_a_slow_export_closer_than_a_held_one(seed):
    """Measured: the ramp's rms error is 0.40-0.59 of the held command's at 1 s, 0.34-0.51 at
    5 s and 0.24-0.34 at 10 s (seeds 0-2); the bound leaves room for other seeds."""
    plant = default_plant()
    rng = np.random.default_rng(seed)
    moves = _operator_moves(rng, plant.valves[0].pc_nominal, 600.0)
    sim = simulate(Scenario(duration=600.0, noise=0.0, excitation="constant",
                            operator_steps=moves, seed=seed), plant)
    for period in (1.0, 5.0, 10.0):
        held = np.sqrt(np.mean(_replay_error(sim, plant, period, False) ** 2))
        ramp = np.sqrt(np.mean(_replay_error(sim, plant, period, True) ** 2))
        assert ramp < 0.7 * held, (period, ramp, held)


def test_a_constant_command_replays_the_same_held_or_ramped():
    plant = default_plant()
    sim = simulate(Scenario(duration=60.0, noise=0.0, excitation="constant", seed=1), plant)
    a = _replay_error(sim, plant, 5.0, False)
    b = _replay_error(sim, plant, 5.0, True)
    assert np.array_equal(a, b)


def test_auto_timing_ramps_only_slower_than_a_controller_scan():
    assert not command_ramps("auto", 0.1)
    assert not command_ramps("auto", CONTROLLER_SCAN_S)
    assert command_ramps("auto", 1.0)
    assert command_ramps("ramp", 0.1) and not command_ramps("held", 10.0)
    assert DiagnoseSettings().ramps(5.0) and not DiagnoseSettings(command_timing="held").ramps(5.0)


def test_an_unknown_command_timing_is_refused():
    with pytest.raises(ConfigError, match="command timing"):
        DiagnoseSettings(command_timing="zoh")


def test_a_calibration_records_its_command_timing_and_a_diagnosis_warns_when_it_differs():
    """rcatool calibrate with auto: a 1-s export stays ramped, the simulator's own 1-s log
    (its moves at the samples) is calibrated again with held commands, with the warning
    (measured on seeds 4-6: all three); a diagnosis with auto follows the calibration, one
    told the other path warns."""
    from rcatool.engine.api import diagnose
    from rcatool.engine.calibrate import calibrate
    plant = default_plant()
    log = _export(4, 1.0)
    cal = calibrate(log, plant)
    assert {w["commands"] for w in cal.windows} == {"ramp"}          # 1 s > a controller scan
    same = diagnose(log, cal.plant)
    assert not any("replayed the commands" in w for w in same.warnings)
    other = diagnose(log, cal.plant, settings=DiagnoseSettings(command_timing="held"))
    assert any("replayed the commands as ramp" in w for w in other.warnings)
    clock = simulate(Scenario(duration=400.0, noise=0.02, excitation="steps", rate=1.0,
                              seed=4), plant).log
    cal = calibrate(clock, plant)
    assert {w["commands"] for w in cal.windows} == {"held"}
    assert any("commands taken as held" in w for w in cal.warnings)


def test_the_timing_scale_weighs_a_sample_by_the_reading_change_over_its_period():
    """V_k = (y_k - y_(k-1))^2 / 12: a reading that moves 0.12 K in a period has a timing
    variance of 0.0012 K^2, so at sigma = 0.01 K the sample weighs
    0.01 / sqrt(0.0001 + 0.0012) = 0.2774 of a quiet one."""
    from rcatool.diagnosis.fits import timing_scale
    s = timing_scale(np.array([20.0, 20.12, 20.12, 20.10]), 0.01)
    assert s == pytest.approx([1.0, 0.01 / np.sqrt(1e-4 + 0.0012), 1.0,
                               0.01 / np.sqrt(1e-4 + 0.0004 / 12)], rel=1e-9)


def _export(seed: int, period: float, duration: float = 600.0):
    """A step export every ``period`` [s] of a 10-Hz simulation whose operator moves fall
    off the export grid (each command the last value at or before the grid time)."""
    plant = default_plant()
    moves = _operator_moves(np.random.default_rng(seed), plant.valves[0].pc_nominal, duration)
    sim = simulate(Scenario(duration=duration, noise=0.02, excitation="constant",
                            operator_steps=moves, seed=seed), plant)
    return sim.log.iloc[::int(round(period * sim.scenario.rate))].reset_index(drop=True)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_auto_takes_a_slow_log_on_the_controllers_clock_as_held_and_an_export_as_a_ramp(seed):
    """rcatool.diagnosis.command_timing: the simulator's own 1-s log changes its commands at
    the samples (the readings have not responded at the first sample of a move: measured
    on seeds 0-3, 29 baseline moves each, all taken as held, with the warning); a 1-s and a
    5-s export of moves off the grid stay ramped; a 10-Hz log is held without a test."""
    from rcatool.engine.api import diagnose
    clock = simulate(Scenario(duration=1200.0, noise=0.02, excitation="steps", rate=1.0,
                              seed=seed), default_plant()).log
    rep = diagnose(clock).to_report()
    assert rep["data_quality"]["commands_between_samples"] == "held"
    assert any("commands taken as held" in w for w in rep["data_quality"]["warnings"])
    for period in (1.0, 5.0):
        rep = diagnose(_export(seed, period)).to_report()
        assert rep["data_quality"]["commands_between_samples"] == "ramp", period
        assert not any("commands taken as held" in w for w in rep["data_quality"]["warnings"])
    fast = simulate(Scenario(duration=200.0, noise=0.02, excitation="steps", seed=seed),
                    default_plant()).log
    assert diagnose(fast).to_report()["data_quality"]["commands_between_samples"] == "held"


@pytest.mark.parametrize("seed", [0, 1])
def test_a_baseline_taken_as_held_is_checked_again_with_held_commands(seed):
    """A 1-s log on the controller's clock with a leak (-200 kPa) at 600 s, inside the
    default baseline of 900 s: once the commands are taken as held, the baseline's
    change-point check and calibration are redone with them (not kept from the ramp's
    pass), so the record carries one verdict on the baseline, the held one: shortened
    before the leak (measured 595-597 s), which is then found at its onset."""
    from rcatool.engine.api import diagnose
    from rcatool.model.simulate import FaultSpec
    sim = simulate(Scenario(duration=3600.0, noise=0.02, excitation="steps", rate=1.0, seed=seed,
                            faults=(FaultSpec("process", "pneumatic_leak", 600.0, -2.0e5),)),
                   default_plant())
    rep = diagnose(sim.log).to_report()
    warn = rep["data_quality"]["warnings"]
    assert rep["data_quality"]["commands_between_samples"] == "held"
    assert [w for w in warn if "commands taken as held" in w] == [warn[0]]
    assert sum("the default baseline looked faulty" in w for w in warn) == 1
    assert 590.0 <= rep["baseline"]["to_s"] < 600.0
    v = next(v for v in rep["valves"] if v["valve"] == "process")
    assert v["status"] == "faulty" and v["root_cause"]["cause"] == "pneumatic_leak"
    assert 600.0 <= v["detection"]["time_s"] <= 610.0


def test_coarse_detectors_on_a_slow_export_name_the_drift_tracker_and_the_inlet_to_log():
    """On a slow export whose inlets are not logged, what tunes the detectors above the
    promised 5 % is the drift tracker that follows the inlets' wander: it absorbs a step
    within a few samples, so the rule is tuned to steps 3.8-3.9 times what the residual's
    scatter alone allows (measured: the utility valve of seed 0's 5-s export and both
    valves of seed 1's 10-s export, ramped; both valves of both, held). The reason says
    so, with the valve's own inlet to log, and does not blame the model's fit (the scatter
    alone tunes them to 1.3-3 %), whether the commands are ramped or held."""
    from rcatool.engine.api import diagnose
    for seed, period in ((0, 5.0), (1, 10.0)):
        log = _export(seed, period)
        for settings in (DiagnoseSettings(), DiagnoseSettings(command_timing="held")):
            coarse = [(v.valve, n) for v in diagnose(log, settings=settings).valves
                      for n in v.notes if "the detectors are tuned to changes" in n]
            assert coarse, (seed, period, settings.command_timing)
            for valve, n in coarse:
                assert f"absorbs a step within a few samples at this {period:g}-s" in n, n
                assert f"log {'Tpi' if valve == 'process' else 'Tui'}" in n, n
                assert "fits this plant loosely" not in n, n


def test_the_first_response_coefficient_is_zero_without_a_response_and_one_with_it():
    """first_response on hand-made residuals: a held replay whose residual jumps by exactly
    what the ramp adds at each move's first sample gives beta = 1; one that does not move
    there gives 0 (standard error 0 in both: no noise)."""
    from rcatool.diagnosis.command_timing import commands_held, first_response
    plant = default_plant()
    n = 40
    pc = np.full(n, plant.valves[0].pc_nominal)
    pc[10:], pc[25:] = pc[10] * 1.05, pc[10] * 0.97
    signals = {"pc1": pc, "pc2": np.full(n, plant.valves[1].pc_nominal)}
    add = np.zeros(n)
    add[10], add[25] = 0.3, -0.2               # what the ramp's replay adds there [K]
    ramped = {"Tp": (0, np.zeros(n))}
    beta, se, moves = first_response({"Tp": (0, add.copy())}, ramped, signals, plant)
    assert (beta, se, moves) == (pytest.approx(1.0), pytest.approx(0.0, abs=1e-12), 2)
    assert not commands_held(beta, se)
    ramped = {"Tp": (0, -add)}                  # the data sit on the held replay
    beta, se, _ = first_response({"Tp": (0, np.zeros(n))}, ramped, signals, plant)
    assert beta == pytest.approx(0.0, abs=1e-12) and commands_held(beta, se)


def test_the_command_timing_reaches_diagnose_and_calibrate_from_the_cli(tmp_path):
    """--command-timing on the CLI: the report and the calibration say what was used; a
    diagnosis with ``auto`` takes the path the stored calibration took, and one told the
    other path warns."""
    import json

    from click.testing import CliRunner

    from rcatool.cli import cli
    sim = simulate(Scenario(duration=300.0, noise=0.02, excitation="steps", rate=1.0,
                            seed=6), default_plant())
    log = tmp_path / "log.csv"
    sim.log.to_csv(log, index=False)
    runner = CliRunner()
    plant = tmp_path / "plant.toml"
    r = runner.invoke(cli, ["calibrate", str(log), "-o", str(plant), "--command-timing", "held"])
    assert r.exit_code == 0, r.output
    assert 'commands = "held"' in plant.read_text()
    # auto follows the stored calibration's path (the 1-s default would be a ramp)
    r = runner.invoke(cli, ["diagnose", str(log), "--json", "-q", "--plant", str(plant)])
    assert r.exit_code == 0, r.output
    rep = json.loads(r.stdout)
    assert rep["data_quality"]["commands_between_samples"] == "held"
    assert not any("replayed the commands" in w for w in rep["data_quality"]["warnings"])
    # an explicit setting stands, and warns that the calibration took the other path
    r = runner.invoke(cli, ["diagnose", str(log), "--json", "-q", "--plant", str(plant),
                            "--command-timing", "ramp"])
    rep = json.loads(r.stdout)
    assert rep["data_quality"]["commands_between_samples"] == "ramp"
    assert any("replayed the commands as held" in w for w in rep["data_quality"]["warnings"])
    r = runner.invoke(cli, ["diagnose", str(log), "--command-timing", "zoh"])
    assert r.exit_code == 2 and "zoh" in r.output


def test_the_markdown_report_says_when_the_commands_were_ramped(tmp_path):
    from rcatool.engine.api import diagnose
    from rcatool.report.writer import write_reports
    write_reports(diagnose(_export(2, 1.0)), tmp_path, {"md"})
    text = next(tmp_path.rglob("*.md")).read_text()
    assert "straight line between samples" in text
