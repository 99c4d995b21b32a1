"""Closed-loop simulation (model notes §7): a PI controller on the measured Tp moves pc2.

Hand-derived expectations: the utility fluid is the cold one, so opening the utility
valve lowers Tp (a lower set-point needs a higher pc2); with a linear valve, a loss of
the utility pressure drop from 0.6 to 0.3 MPa needs sqrt(2) times the travel, hence
the command, to restore the flow and Tp; the controller's output is the incremental
PI law of the logged reading, u_k = clip(u_{k-1} + kp ((e_k - e_{k-1}) + (T/Ti) e_k)).
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from numpy.testing import assert_allclose

from rcatool.cli import cli
from rcatool.errors import ConfigError
from rcatool.model.control import parse_schedule, pi_tuning, schedule_values
from rcatool.model.plant import default_plant
from rcatool.model.simulate import FaultSpec, Scenario, simulate, simulate_chunks

PLANT = default_plant()
TP0 = 24.81196            # nominal steady Tp [degC], model notes §2


def _loop(**kw):
    return Scenario(controller="pi", **kw)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_setpoint_step_settles_on_the_setpoint(seed):
    sim = simulate(_loop(duration=200.0, noise=0.02, seed=seed, setpoint=((50.0, 24.3),)))
    late = sim.truth.time > 120
    assert sim.truth.Tsp[late].eq(24.3).all()
    assert sim.truth.Tp_sensor[late].mean() == pytest.approx(24.3, abs=0.01)
    assert sim.log.Tp[late].mean() == pytest.approx(24.3, abs=0.01)
    # the default set-point before the step is the initial steady Tp
    assert sim.truth.Tsp[sim.truth.time < 50].eq(sim.meta["controller"]["setpoint_default_degC"]).all()
    assert sim.meta["controller"]["setpoint_default_degC"] == pytest.approx(TP0, abs=1e-5)


def test_default_tuning_is_well_damped_and_acts_in_the_right_direction():
    sim = simulate(_loop(duration=120.0, setpoint=((20.0, 24.0),)))
    t = sim.truth.time.to_numpy()
    Tp = sim.truth.Tp_sensor.to_numpy()
    step = 24.0 - TP0
    after = t >= 20
    overshoot = (24.0 - Tp[after].min()) / abs(step)
    assert 0 <= overshoot < 0.05
    outside = np.abs(Tp[after] - 24.0) > 0.02 * abs(step)
    assert t[after][np.nonzero(outside)[0].max()] - 20.0 < 15.0
    # a lower set-point opens the cooling valve: pc2 rises, and settles above nominal
    assert sim.log.pc2[t > 100].mean() > 1.05e6
    tun = pi_tuning(PLANT, 1.0)
    assert tun.process_gain < 0 and tun.kp > 0
    assert sim.meta["controller"]["kp_Pa_per_K"] == tun.kp
    assert sim.meta["controller"]["ti_s"] == tun.ti


def test_controller_output_is_the_pi_law_of_the_logged_reading():
    """The controller sees what is logged: sensor lag, coloured noise and resolution."""
    plant = dataclasses.replace(PLANT, process=dataclasses.replace(PLANT.process, sensor_tau=0.8))
    sc = _loop(duration=60.0, noise=0.05, noise_kind="ar2", resolution=0.01, seed=4,
               controller_period=0.5, kp=3e5, ti=4.0, setpoint=((10.0, 24.6),))
    sim = simulate(sc, plant)
    Tp, pc2, sp = sim.log.Tp.to_numpy(), sim.log.pc2.to_numpy(), sim.truth.Tsp.to_numpy()
    assert np.allclose(Tp / 0.01, np.round(Tp / 0.01), atol=1e-6)      # the quantised reading
    u, e_prev = 1.0e6, None
    want = np.empty_like(pc2)
    for i in range(len(pc2)):
        if i % 5 == 0:                          # 0.5 s at 10 Hz
            e = Tp[i] - sp[i]
            e_prev = e if e_prev is None else e_prev
            u = min(max(u + 3e5 * ((e - e_prev) + (0.5 / 4.0) * e), 0.0), 2.0e6)
            e_prev = e
        want[i] = u
    assert_allclose(pc2, want, rtol=1e-13)
    assert np.ptp(pc2) > 1e4


def test_closed_loop_compensates_a_utility_pressure_drop_loss():
    fault = FaultSpec("utility", "pressure_drop", 100.0, -300e3)
    closed = simulate(_loop(duration=300.0, noise=0.02, seed=1, faults=(fault,)))
    openl = simulate(Scenario(duration=300.0, noise=0.02, seed=1, faults=(fault,)))
    t = closed.log.time
    before, end = t.between(50, 100, inclusive="left"), t > 200
    # open loop the flow loss heats Tp by more than 1 K; closed loop Tp returns
    assert openl.truth.Tp_sensor[end].mean() - TP0 > 1.0
    assert closed.truth.Tp_sensor[end].mean() == pytest.approx(TP0, abs=0.01)
    # ... because the controller opens the valve: the travel, and so pc2, by sqrt(0.6/0.3)
    ratio = closed.log.pc2[end].mean() / closed.log.pc2[before].mean()
    assert ratio == pytest.approx(math.sqrt(2.0), rel=0.01)
    assert closed.truth.Fu[end].mean() == pytest.approx(closed.truth.Fu[before].mean(), rel=0.01)


def test_output_clipped_without_windup():
    """An unreachable set-point holds pc2 at pc_max; when it returns, pc2 leaves the limit
    at the next update (incremental form: no integral wound up beyond the limit)."""
    sim = simulate(_loop(duration=200.0, setpoint=((30.0, 18.0), (130.0, TP0))))
    t, pc2 = sim.log.time, sim.log.pc2
    assert pc2[t.between(40, 130, inclusive="left")].eq(2.0e6).all()
    assert pc2.between(0.0, 2.0e6).all()
    assert (pc2[t.between(130, 131.05)] < 2.0e6).all()
    assert (sim.truth.Tp_sensor[t > 160] - TP0).abs().max() < 0.02


def test_stick_slip_makes_the_loop_hunt():
    """Choudhury, Shah & Thornhill (2008): a sticky valve under PI control cycles."""
    util = PLANT.valve("utility")
    sticky = PLANT.replace_valve(dataclasses.replace(util, coulomb_friction=200.0,
                                                     static_friction=400.0))
    sc = _loop(duration=600.0, noise=0.005, seed=2, setpoint=((60.0, 24.3),))
    runs = {name: simulate(sc, p) for name, p in (("clean", PLANT), ("sticky", sticky))}
    late = runs["clean"].log.time > 200
    ptp = {k: np.ptp(r.truth.Tp_sensor[late]) for k, r in runs.items()}
    assert ptp["sticky"] > 1.8 * ptp["clean"]
    stuck = runs["sticky"].truth.stuck2[late]
    assert 0.5 < stuck.mean() < 1.0             # rests, then slips: a cycle, not a stuck valve
    # the command ramps while the stem rests and the temperature swings slowly (measured:
    # 38 mean crossings in 400 s, a ~20 s cycle, against 105 for the noise-driven clean loop)
    crossings = {}
    for k, r in runs.items():
        x = r.truth.Tp_sensor[late].to_numpy()
        crossings[k] = np.count_nonzero(np.diff(np.sign(x - x.mean())) != 0)
    assert crossings["sticky"] < 0.6 * crossings["clean"]


def test_closed_loop_chunked_equals_one_shot():
    plant = PLANT.replace_valve(dataclasses.replace(PLANT.valve("process"), coulomb_friction=60.0,
                                                    static_friction=90.0))
    sc = _loop(duration=400.0, noise=0.03, seed=7, resolution=0.001,
               setpoint=((100.05, 24.5), (250.0, 24.9)),
               operator_steps=((50.0, 1.3e6), (300.0, 1.1e6)),
               faults=(FaultSpec("utility", "stiction", 150.0, 150.0, 30.0),
                       FaultSpec("utility", "pressure_drop", 199.95, -1e5)))
    runs, noises = {}, {}
    for c in (777, 1000, 4001):
        noises[c] = []
        logs, truths = zip(*simulate_chunks(sc, plant, chunk_rows=c, noise_out=noises[c]))
        runs[c] = (pd.concat(logs), pd.concat(truths))
    for c in (777, 1000):
        pd.testing.assert_frame_equal(runs[c][0], runs[4001][0], check_exact=True)
        pd.testing.assert_frame_equal(runs[c][1], runs[4001][1], check_exact=True)
    log, truth = runs[777]
    one = simulate(sc, plant, commands=log[["pc1", "pc2"]].to_numpy(),
                   noise=np.concatenate(noises[777]))
    pd.testing.assert_frame_equal(one.log, log.reset_index(drop=True), check_exact=True)
    pd.testing.assert_frame_equal(one.truth, truth.reset_index(drop=True), check_exact=True)
    # the schedules acted: operator steps on pc1, the controller moved pc2
    assert log.pc1[log.time.between(60, 290)].eq(1.3e6).all() and log.pc1.iloc[-1] == 1.1e6
    assert np.ptp(log.pc2) > 5e4


def test_closed_loop_uses_the_open_loop_noise_draws():
    base = dict(duration=30.0, noise=0.04, seed=9, excitation="steps")
    openl = simulate(Scenario(**base))
    closed = simulate(_loop(**base))
    assert_allclose((closed.log.Tp - closed.truth.Tp_sensor).to_numpy(),
                    (openl.log.Tp - openl.truth.Tp_sensor).to_numpy(), rtol=0, atol=1e-12)
    # the excitation still drives pc1; pc2 is the controller's
    assert np.array_equal(closed.log.pc1.to_numpy(), openl.log.pc1.to_numpy())
    assert not np.array_equal(closed.log.pc2.to_numpy(), openl.log.pc2.to_numpy())


def test_schedules():
    assert parse_schedule("10:24.5, 60:25", "--setpoint", "degC") == ((10.0, 24.5), (60.0, 25.0))
    assert parse_schedule("24.1", "--setpoint", "degC") == ((0.0, 24.1),)
    assert_allclose(schedule_values(((10.0, 1.0), (20.0, 2.0)), [0, 9.99, 10, 15, 20, 99], 7.0),
                    [7, 7, 1, 1, 2, 2])
    for bad, pattern in (("10:1,5:2", "strictly increasing"), ("a:b", "is not T:VALUE"),
                         ("", "empty"), ("1:2:3", "is not T:VALUE"), ("1:nan", "finite")):
        with pytest.raises(ConfigError, match=pattern):
            parse_schedule(bad, "--setpoint", "degC")


@pytest.mark.parametrize("kw, pattern", [
    (dict(controller="pid"), r"controller 'pid': expected one of none, pi"),
    (dict(setpoint=((0.0, 24.0),)), r"setpoint given without a controller"),
    (dict(controller="pi", kp=-1.0), r"kp = -1\.0: must be > 0 \[Pa/K\].*direct acting"),
    (dict(controller="pi", ti=0.0), r"ti = 0\.0: must be > 0 \[s\]"),
    (dict(controller="pi", controller_period=0.25), r"multiple of the sample period"),
    (dict(controller="pi", setpoint=((5.0, 24.0), (5.0, 25.0))), r"strictly increasing"),
])
def test_scenario_loop_validation(kw, pattern):
    with pytest.raises(ConfigError, match=pattern):
        Scenario(**kw)


def test_operator_step_outside_the_valve_range_is_refused():
    with pytest.raises(ConfigError, match=r"operator step 3000000\.0 Pa at 5\.0 s: outside"):
        simulate(Scenario(duration=10.0, operator_steps=((5.0, 3e6),)))


# --------------------------------------------------------------------------- CLI

def test_cli_closed_loop_with_stiction(tmp_path):
    out = tmp_path / "cl.parquet"
    res = CliRunner().invoke(cli, ["simulate", "--duration", "120", "--noise", "0.02",
                                   "--controller", "pi", "--setpoint", "40:24.4",
                                   "--operator-steps", "20:1.3e6",
                                   "--fault", "utility:stiction:60:150", "-o", str(out)])
    assert res.exit_code == 0, res.output
    assert "closed loop: PI kp = 4.045e+05 Pa/K" in res.output
    truth = json.loads((tmp_path / "cl.truth.json").read_text(encoding="utf-8"))
    scen = truth["scenario"]
    assert scen["controller"] == "pi" and scen["setpoint"] == [[40.0, 24.4]]
    assert scen["operator_steps"] == [[20.0, 1.3e6]] and scen["controller_period"] == 1.0
    assert truth["controller"]["period_samples"] == 10
    assert truth["faults"][0]["cause"] == "stiction" and truth["faults"][0]["unit"] == "N"
    tp = pd.read_parquet(tmp_path / "cl.truth.parquet")
    assert {"Tsp", "stuck1", "stuck2"} <= set(tp.columns)
    log = pd.read_parquet(out)
    assert log.pc1.iloc[-1] == 1.3e6 and np.ptp(log.pc2) > 1e4


@pytest.mark.parametrize("args, message", [
    (["--kp", "3e5"], "needs --controller pi"),
    (["--setpoint", "24"], "needs --controller pi"),
    (["--controller", "pi", "--setpoint", "x:1"], "is not T:VALUE"),
    (["--controller", "pi", "--kp", "-2"], "must be > 0"),
    (["--controller", "pi", "--controller-period", "0.15"], "multiple of the sample period"),
    (["--operator-steps", "5:9e9"], "outside the process valve's range"),
])
def test_cli_loop_errors_exit_2(tmp_path, args, message):
    res = CliRunner().invoke(cli, ["simulate", "--duration", "10", *args,
                                   "-o", str(tmp_path / "x.parquet")])
    assert res.exit_code == 2, res.output
    assert message in res.output and "Traceback" not in res.output
