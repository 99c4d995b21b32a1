"""The fault-injecting simulator: accuracy vs an independent solver, noise, excitation, files.

Accuracy is checked against :func:`reference.reference_solution` (solve_ivp on
the same equations, piecewise between command samples and fault events), never
against stored outputs of the simulator itself.
"""

from __future__ import annotations

import dataclasses
import gzip
import json
import math
import re

import numpy as np
import pandas as pd
import pytest
from numpy.testing import assert_allclose

from rcatool.errors import ConfigError
from rcatool.model.plant import default_plant
from rcatool.model.simulate import (AR2_COEFFS, DEFAULT_START, EXCITATIONS, SCENARIOS, FaultSpec,
                              Scenario, command_chunk, make_command, make_noise, parse_fault,
                              scenario_preset, simulate, simulate_chunks, truth_paths,
                              write_simulation)

from reference import max_temperature_error, reference_solution

#: the issue's accuracy requirement [degC]
TOL = 1e-6
LOG_COLUMNS = ["time", "Tp", "Tu", "pc1", "pc2"]


def _reference_for(sim, **kw):
    return reference_solution(sim.plant, sim.scenario.faults, sim.log[["pc1", "pc2"]].to_numpy(),
                              1.0 / sim.scenario.rate, **kw)


# =========================================================================== accuracy

@pytest.mark.slow
def test_case_a_matches_reference(case_a):
    sim, ref = case_a
    assert sim.meta["substep_s"] == pytest.approx(0.002)
    assert max_temperature_error(sim.log, ref) < TOL
    assert max_temperature_error(sim.truth.rename(columns={"Tp_true": "Tp", "Tu_true": "Tu"}),
                                 ref) < TOL
    # valve travels and flows: exact ZOH steps, so far tighter
    assert_allclose(sim.truth.X1, ref.X1, rtol=1e-10)
    assert_allclose(sim.truth.X2, ref.X2, rtol=1e-10)
    assert_allclose(sim.truth.Fp, ref.Fp, rtol=1e-10)
    assert_allclose(sim.truth.Fu, ref.Fu, rtol=1e-10)
    # the faults did something (the comparison is not between two flat lines)
    assert np.ptp(ref.Tp) > 1.0 and np.ptp(ref.Tu) > 0.1


def test_case_a_two_step_sizes(case_a):
    """The issue: error < 1e-6 degC against a converged reference, at two step sizes."""
    sim2, ref = case_a
    sim1 = simulate(scenario_preset("case-a", substep_s=0.001))
    assert sim1.meta["substeps"] == 100 and sim2.meta["substeps"] == 50
    e2 = max_temperature_error(sim2.log, ref)
    e1 = max_temperature_error(sim1.log, ref)
    assert e2 < TOL and e1 < TOL
    assert max_temperature_error(sim1.log, _as_ref(sim2.log)) < TOL
    # RK4 on the process: halving h shrinks the error (about 16x; allow for the
    # reference's own error floor)
    assert e1 < 0.5 * e2 or e1 < 1e-9


def _as_ref(log):
    class _R:
        Tp = log["Tp"].to_numpy()
        Tu = log["Tu"].to_numpy()
    return _R()


def test_reference_is_converged(case_a):
    """Two different solvers (Radau for the fixture, LSODA here) at rtol 1e-11 agree far
    below the tolerance."""
    sim, ref = case_a
    lsoda = _reference_for(sim, method="LSODA")
    assert max_temperature_error(pd.DataFrame({"Tp": lsoda.Tp, "Tu": lsoda.Tu}), ref) < 1e-8


@pytest.mark.parametrize("scenario", [
    Scenario(name="steps", duration=40.0, excitation="steps", excitation_period=7.0,
             faults=(FaultSpec("process", "stem_friction", 12.0, 1500.0),
                     FaultSpec("utility", "pneumatic_leak", 20.0, 1e5))),
    Scenario(name="prbs", duration=30.0, excitation="prbs", excitation_period=2.0, seed=4,
             faults=(FaultSpec("process", "spring_stiffness", 10.0, -800.0),
                     FaultSpec("utility", "pressure_drop", 15.0, -1e5))),
    Scenario(name="ramps", duration=40.0, excitation="steps", excitation_period=6.0,
             faults=(FaultSpec("utility", "spring_stiffness", 5.0, 1000.0, 20.0),
                     FaultSpec("process", "pressure_drop", 8.0, 3e4, 25.0))),
    Scenario(name="ramp-from-start", duration=20.0, rate=20.0,
             faults=(FaultSpec("process", "pneumatic_leak", -5.0, -1e5, 10.0),)),
], ids=lambda s: s.name)
def test_moving_command_and_ramp_match_reference(scenario):
    sim = simulate(scenario)
    ref = _reference_for(sim)
    assert max_temperature_error(sim.log, ref) < TOL
    assert_allclose(sim.truth.Fp, ref.Fp, rtol=1e-6)
    assert_allclose(sim.truth.Fu, ref.Fu, rtol=1e-6)


def test_fault_onset_off_the_substep_grid_snaps_to_it():
    """Documented: an abrupt fault starts on the sub-step grid (resolution h).

    An onset at 80.0005 s acts from 80.000 s in the simulator (the nearest grid
    point): it matches a reference with the onset there, not one with the exact
    onset (which differs by ~1e-3 degC for this 50 kPa step).
    """
    fault = FaultSpec("process", "pressure_drop", 80.0005, 5e4)
    sim = simulate(scenario_preset("case-a", faults=(fault,), duration=90.0))
    pcs = sim.log[["pc1", "pc2"]].to_numpy()
    snapped = reference_solution(sim.plant, (FaultSpec("process", "pressure_drop", 80.0, 5e4),),
                                 pcs, 0.1)
    exact = reference_solution(sim.plant, (fault,), pcs, 0.1)
    assert max_temperature_error(sim.log, snapped) < TOL
    assert max_temperature_error(sim.log, exact) > 1e-4


def test_noise_free_log_is_the_true_temperature():
    sim = simulate(Scenario(duration=5.0))
    assert_allclose(sim.log.Tp, sim.truth.Tp_true, rtol=0, atol=0)
    assert_allclose(sim.log.Tu, sim.truth.Tu_true, rtol=0, atol=0)
    # healthy, constant command: the nominal steady state throughout (model notes §2)
    assert_allclose(sim.log.Tp, 24.81196, atol=5e-6)
    assert_allclose(sim.log.Tu, 20.65815, atol=5e-6)


def test_plant_mismatch_and_explicit_commands():
    """A non-default true plant and explicit commands are used as given."""
    import dataclasses
    base = default_plant()
    plant = base.replace_valve(dataclasses.replace(base.valve("utility"), k=6500.0))
    n = 201
    cmd = np.column_stack([np.repeat([1.1e6, 1.25e6, 1.3e6, 1.15e6], 51)[:n], np.full(n, 0.95e6)])
    sim = simulate(Scenario(duration=20.0), plant, commands=cmd)
    assert_allclose(sim.log[["pc1", "pc2"]].to_numpy(), cmd)
    ref = reference_solution(plant, (), cmd, 0.1)
    assert max_temperature_error(sim.log, ref) < TOL
    with pytest.raises(ConfigError, match=r"commands must have shape \(201, 2\)"):
        simulate(Scenario(duration=20.0), commands=cmd[:-1])


# =========================================================================== noise

def _noise(kind, seed, std=0.05, duration=3000.0):
    # the noise does not depend on the integration step: use one sub-step per sample
    sim = simulate(Scenario(duration=duration, noise=std, noise_kind=kind, seed=seed,
                            substep_s=0.1))
    return ((sim.log.Tp - sim.truth.Tp_sensor).to_numpy(),
            (sim.log.Tu - sim.truth.Tu_sensor).to_numpy())


def _acf(x, lag):
    x = x - x.mean()
    return float(np.dot(x[:-lag], x[lag:]) / np.dot(x, x))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_white_noise_level(seed):
    ep, eu = _noise("white", seed)
    for e in (ep, eu):
        assert e.std() == pytest.approx(0.05, rel=0.03)
        assert abs(e.mean()) < 4 * 0.05 / math.sqrt(e.size)
        assert abs(_acf(e, 1)) < 0.03
    assert abs(np.corrcoef(ep, eu)[0, 1]) < 0.03  # independent channels


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_ar2_noise_level_and_colour(seed):
    a1, a2 = AR2_COEFFS
    assert (a1, a2) == (1.5, -0.6)
    rho1 = a1 / (1 - a2)            # Yule-Walker
    rho2 = a1 * rho1 + a2
    ep, eu = _noise("ar2", seed)
    for e in (ep, eu):
        assert e.std() == pytest.approx(0.05, rel=0.05)
        assert _acf(e, 1) == pytest.approx(rho1, abs=0.01)
        assert _acf(e, 2) == pytest.approx(rho2, abs=0.02)
    assert abs(np.corrcoef(ep, eu)[0, 1]) < 0.1


def test_make_noise_direct():
    rng = np.random.default_rng(7)
    assert not make_noise(100, 0.0, "ar2", rng).any()
    e = make_noise(200_000, 0.2, "ar2", rng)
    assert e.std() == pytest.approx(0.2, rel=0.03)
    # stationary from the first sample (burn-in): the first block has the full level
    blocks = np.stack([make_noise(50, 1.0, "ar2", np.random.default_rng(s))[:5]
                       for s in range(2000)])
    assert blocks.std() == pytest.approx(1.0, rel=0.06)


def test_noise_depends_on_seed_only():
    a = simulate(Scenario(duration=10.0, noise=0.02, seed=3))
    b = simulate(Scenario(duration=10.0, noise=0.02, seed=3))
    c = simulate(Scenario(duration=10.0, noise=0.02, seed=4))
    pd.testing.assert_frame_equal(a.log, b.log)
    assert not np.allclose(a.log.Tp, c.log.Tp)


def test_quantisation():
    sim = simulate(Scenario(duration=20.0, noise=0.05, resolution=0.01, seed=1))
    q = sim.log[["Tp", "Tu"]].to_numpy() / 0.01
    assert_allclose(q, np.round(q), atol=1e-6)


# =========================================================================== excitation

@pytest.mark.parametrize("kind", list(EXCITATIONS))
@pytest.mark.parametrize("amp", [0.05, 0.1, 0.3])
def test_excitation_within_bounds_and_moving(kind, amp):
    rng = np.random.default_rng(11)
    nominal = 1.2e6
    pc = make_command(kind, nominal, amp, EXCITATIONS[kind] or 10.0, 3001, 0.1, rng, phase=2.5)
    assert pc.shape == (3001,)
    assert np.all(pc >= nominal * (1 - amp) - 1e-6) and np.all(pc <= nominal * (1 + amp) + 1e-6)
    if kind == "constant":
        assert np.all(pc == nominal)
    else:
        assert np.ptp(pc) > nominal * amp  # really moves, on both sides of nominal
        assert pc.max() > nominal and pc.min() < nominal
    after = np.arange(3001) * 0.1 >= 2.5   # the first switch is at the phase
    if kind == "prbs":
        assert np.all(pc[~after] == nominal)
        assert_allclose(np.unique(pc[after]), nominal * np.array([1 - amp, 1 + amp]))
    if kind == "steps":
        u = pc / nominal - 1
        assert np.all(u[~after] == 0)          # before the first step
        moved = u[after]
        assert np.all(np.abs(moved) >= amp / 2 - 1e-12)
        assert np.all(np.abs(moved) <= amp + 1e-12)
    if kind == "sine":
        assert pc.max() == pytest.approx(nominal * (1 + amp), rel=1e-3)


@pytest.mark.parametrize("kind", ["steps", "prbs", "sine"])
def test_simulated_commands_differ_between_valves(kind):
    sim = simulate(Scenario(duration=120.0, excitation=kind, excitation_amp=0.1, seed=2,
                            substep_s=0.1))
    u1 = sim.log.pc1 / 1.2e6 - 1
    u2 = sim.log.pc2 / 1.0e6 - 1
    for u in (u1, u2):
        assert u.abs().max() <= 0.1 + 1e-12 and np.ptp(u) > 0.1
    assert np.mean(np.abs(u1 - u2) > 1e-3) > 0.2
    assert sim.scenario.period == EXCITATIONS[kind]


def test_constant_excitation_is_nominal():
    sim = simulate(Scenario(duration=10.0, excitation="constant"))
    assert (sim.log.pc1 == 1.2e6).all() and (sim.log.pc2 == 1.0e6).all()


# =========================================================================== scenarios

def test_presets():
    assert set(SCENARIOS) == {"healthy", "case-a", "case-b"}
    a = scenario_preset("case-a")
    assert a.noise == 0.0 and a.duration == 120.0 and a.rate == 10.0
    assert {(f.valve, f.cause, f.t0, f.change) for f in a.faults} == {
        ("process", "pressure_drop", 80.0, 50e3), ("utility", "spring_stiffness", 60.0, 1000.0)}
    b = scenario_preset("case-b")
    assert b.noise_kind == "ar2" and b.noise > 0
    assert scenario_preset("healthy").faults == ()
    assert scenario_preset("case-a", seed=9).seed == 9
    with pytest.raises(ConfigError, match=r"unknown scenario 'case-c'; expected one of healthy"):
        scenario_preset("case-c")


@pytest.mark.parametrize("kw, pattern", [
    (dict(duration=0), r"duration = 0: must be > 0 s"),
    (dict(rate=-1), r"rate = -1: must be > 0 Hz"),
    (dict(noise=-0.1), r"noise = -0.1: must be >= 0 degC"),
    (dict(excitation_amp=1.0), r"excitation_amp = 1.0: must be in \[0, 1\)"),
    (dict(substep_s=0), r"substep_s = 0: must be > 0 s"),
    (dict(resolution=-1), r"resolution = -1: must be >= 0 degC"),
    (dict(noise_kind="pink"), r"noise kind 'pink': expected 'white' or 'ar2'"),
    (dict(excitation="chirp"), r"excitation 'chirp': expected one of constant, steps"),
    (dict(excitation_period=0.0), r"excitation_period = 0.0: must be > 0 s"),
    (dict(duration=0.1, rate=10), r"fewer than 2 samples"),
])
def test_scenario_validation(kw, pattern):
    with pytest.raises(ConfigError, match=pattern):
        Scenario(**kw)


# =========================================================================== parse_fault

@pytest.mark.parametrize("text, want", [
    ("process:pressure_drop:80:50e3", FaultSpec("process", "pressure_drop", 80.0, 50e3)),
    ("utility:spring_stiffness:60:1000:30",
     FaultSpec("utility", "spring_stiffness", 60.0, 1000.0, 30.0)),
    ("process:pressure_drop:60:-20e3", FaultSpec("process", "pressure_drop", 60.0, -20e3)),
    ("utility:pneumatic_leak:40:0.1e6:0", FaultSpec("utility", "pneumatic_leak", 40.0, 1e5)),
    ("process:stem_friction:12.5:1500", FaultSpec("process", "stem_friction", 12.5, 1500.0)),
])
def test_parse_fault_good(text, want):
    got = parse_fault(text)
    assert got == want
    d = got.to_dict()
    assert (d["t0_s"], d["change"], d["ramp_s"]) == (want.t0, want.change, want.ramp_s)
    assert d["parameter"] in {"mu", "dP", "pc", "k"} and d["unit"]


@pytest.mark.parametrize("text, pattern", [
    ("process:pressure_drop:80", r"expected VALVE:CAUSE:T0:CHANGE\[:RAMP_S\]"),
    ("process:pressure_drop:80:1:2:3", r"expected VALVE:CAUSE:T0:CHANGE"),
    ("", r"expected VALVE:CAUSE:T0:CHANGE"),
    ("process:pressure_drop:soon:50e3", r"T0, CHANGE and RAMP_S must be numbers"),
    ("process:pressure_drop:80:lots", r"must be numbers"),
    ("steam:pressure_drop:80:50e3", r"fault valve 'steam': expected one of process, utility"),
    ("process:leak:80:50e3", r"unknown cause 'leak'"),
    ("process:pressure_drops:80:50e3", r"did you mean 'pressure_drop'"),
    ("process:pressure_drop:80:50e3:-5", r"fault ramp = -5.0 s: must be >= 0"),
    ("process:pressure_drop:nan:50e3", r"fault t0 = nan: expected a finite number"),
    ("process:pressure_drop:80:inf", r"fault change = inf: expected a finite number"),
])
def test_parse_fault_bad(text, pattern):
    with pytest.raises(ConfigError, match=pattern):
        parse_fault(text)


# =========================================================================== files

@pytest.fixture(scope="module")
def short_sim():
    return simulate(Scenario(name="io", duration=10.0, noise=0.02, excitation="prbs",
                             excitation_period=1.0, seed=5,
                             faults=(FaultSpec("process", "pressure_drop", 4.0, 3e4),
                                     FaultSpec("utility", "stem_friction", 6.0, 500.0, 2.0))))


def _read(path):
    name = str(path)
    if name.endswith(".parquet"):
        return pd.read_parquet(path)
    return pd.read_csv(path)


ISO_UTC = re.compile(r"^\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d(\.\d{1,6})?\+00:00$")


@pytest.mark.parametrize("ext", [".parquet", ".csv", ".csv.gz"])
@pytest.mark.parametrize("timestamps", ["seconds", "datetime"])
def test_write_simulation(tmp_path, short_sim, ext, timestamps):
    target = tmp_path / f"run{ext}"
    paths = write_simulation(short_sim, target, timestamps=timestamps)
    jpath, ppath = truth_paths(target)
    assert paths == [target, jpath, ppath]
    assert jpath.name == "run.truth.json" and ppath.name == "run.truth.parquet"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in paths)
    if ext == ".csv.gz":
        assert target.read_bytes()[:2] == b"\x1f\x8b"
        assert gzip.decompress(target.read_bytes()).startswith(b"time,Tp,Tu,pc1,pc2")

    log = _read(target)
    assert list(log.columns) == LOG_COLUMNS
    assert len(log) == len(short_sim.log) == 101
    for col in LOG_COLUMNS[1:]:
        assert_allclose(log[col], short_sim.log[col], rtol=1e-9)
    if timestamps == "seconds":
        assert_allclose(log.time, short_sim.log.time, rtol=0, atol=1e-12)
    else:
        if ext == ".parquet":
            assert isinstance(log.time.dtype, pd.DatetimeTZDtype)
            t = log.time
        else:
            assert all(ISO_UTC.match(s) for s in log.time), log.time[:3].tolist()
            t = pd.to_datetime(log.time, utc=True, format="ISO8601")
        assert t.iloc[0] == pd.Timestamp(DEFAULT_START)
        assert_allclose((t - t.iloc[0]).dt.total_seconds(), short_sim.log.time, atol=1e-6)

    truth = json.loads(jpath.read_text(encoding="utf-8"))
    assert truth["schema"] == "rcatool.truth/1"
    assert truth["log_file"] == target.name
    assert truth["timestamps"] == timestamps
    assert truth["start"] == (DEFAULT_START if timestamps == "datetime" else None)
    assert truth["scenario"]["seed"] == 5
    faults = truth["faults"]
    assert [(f["valve"], f["cause"], f["parameter"], f["t0_s"], f["change"], f["ramp_s"])
            for f in faults] == [("process", "pressure_drop", "dP", 4.0, 3e4, 0.0),
                                 ("utility", "stem_friction", "mu", 6.0, 500.0, 2.0)]
    assert truth["plant"]["valves"]["process"]["dP"] == 60e3

    tp = pd.read_parquet(ppath)
    for col in ("time", "Fp", "Fu", "X1", "X2", "Tp_true", "Tu_true"):
        assert col in tp.columns
    assert_allclose(tp.Fp, short_sim.truth.Fp, rtol=0)
    assert_allclose(tp.X2, short_sim.truth.X2, rtol=0)


def test_write_simulation_custom_start_keeps_offset(tmp_path, short_sim):
    target = tmp_path / "run.csv"
    write_simulation(short_sim, target, timestamps="datetime", start="2025-06-01T12:00:00+02:00")
    log = pd.read_csv(target)
    assert log.time[0] == "2025-06-01T12:00:00+02:00"
    assert log.time[1] == "2025-06-01T12:00:00.100000+02:00"
    # a naive start means UTC
    write_simulation(short_sim, target, timestamps="datetime", start="2025-06-01 00:00:00")
    assert pd.read_csv(target).time[0] == "2025-06-01T00:00:00+00:00"


def test_write_simulation_rejects_unknown_format(tmp_path, short_sim):
    with pytest.raises(ConfigError, match=r"unknown output format; expected \.parquet, \.csv"):
        write_simulation(short_sim, tmp_path / "run.xlsx")
    assert list(tmp_path.iterdir()) == []  # nothing half-written left behind
    with pytest.raises(ConfigError, match=r"timestamps 'epoch': expected 'seconds' or "
                                          r"'datetime'"):
        write_simulation(short_sim, tmp_path / "run.csv", timestamps="epoch")


# =========================================================================== chunked simulation

#: Faults whose onsets sit on, or straddle, the chunk boundaries of chunk sizes
#: 1000 and 7777 at 10 Hz (samples 1000, 2000, 7777 are t = 100, 200, 777.7 s).
BOUNDARY_FAULTS = (
    FaultSpec("process", "pressure_drop", 100.0, -20e3),           # on a 1000-boundary
    FaultSpec("process", "pressure_drop", 199.95, 20e3),           # repair, mid-sample before one
    FaultSpec("utility", "pneumatic_leak", 777.7, -0.1e6, 250.0),  # ramp from a 7777-boundary...
    FaultSpec("process", "spring_stiffness", 1499.99, -1500.0),    # ...over 3 more boundaries
    FaultSpec("utility", "stem_friction", 1555.4, 2000.0),         # sample 15554 = 2 x 7777
)


def _chunked(scenario, chunk_rows, **kw):
    logs, truths = zip(*simulate_chunks(scenario, chunk_rows=chunk_rows, **kw))
    return pd.concat(logs), pd.concat(truths)


@pytest.fixture(scope="module")
def chunked_runs():
    sc = Scenario(duration=1700.0, excitation="steps", faults=BOUNDARY_FAULTS, seed=5)
    return sc, {c: _chunked(sc, c) for c in (1000, 7777)}


def test_chunked_record_does_not_depend_on_chunk_size(chunked_runs):
    sc, runs = chunked_runs
    (la, ta), (lb, tb) = runs[1000], runs[7777]
    n = 17001
    assert list(la.columns) == LOG_COLUMNS and len(la) == len(lb) == n
    assert list(ta.columns) == list(simulate(Scenario(duration=1.0)).truth.columns)
    assert (la.index == np.arange(n)).all()
    assert_allclose(la.time, np.arange(n) * 0.1, rtol=0, atol=1e-9)
    pd.testing.assert_frame_equal(la[["time", "pc1", "pc2"]], lb[["time", "pc1", "pc2"]])
    for col in ("Tp", "Tu"):
        assert_allclose(la[col], lb[col], rtol=0, atol=1e-12)
    assert_allclose(ta.to_numpy(), tb.to_numpy(), rtol=1e-12, atol=1e-15)
    # the faults did act (the comparison is not between two healthy records)
    healthy = simulate(dataclasses.replace(sc, faults=()), commands=la[["pc1", "pc2"]].to_numpy())
    assert np.abs(la.Tp.to_numpy() - healthy.log.Tp.to_numpy()).max() > 0.5


def test_chunked_record_matches_one_shot_simulate(chunked_runs):
    sc, runs = chunked_runs
    log, truth = runs[7777]
    sim = simulate(sc, commands=log[["pc1", "pc2"]].to_numpy())
    for col in ("Tp", "Tu"):
        assert_allclose(log[col], sim.log[col], rtol=0, atol=1e-9)
    for col in ("Fp", "Fu", "X1", "X2"):
        assert_allclose(truth[col], sim.truth[col], rtol=1e-9, atol=0)
    # the onsets land on the same samples: the truth flows change at the same rows
    onset = int(np.argmax(np.abs(np.diff(truth.Fp.to_numpy()[995:1005])) > 1e-9))
    assert onset == int(np.argmax(np.abs(np.diff(sim.truth.Fp.to_numpy()[995:1005])) > 1e-9))


def test_chunked_commands_are_moving_steps_independent_of_chunking():
    dt, amp, nominal = 0.1, 0.1, 1.2e6
    whole = command_chunk("steps", nominal, amp, 20.0, 0, 100_000, dt, seed=1, stream=0, phase=5.0)
    parts = np.concatenate([command_chunk("steps", nominal, amp, 20.0, i0, min(3333, 100_000 - i0),
                                          dt, seed=1, stream=0, phase=5.0)
                            for i0 in range(0, 100_000, 3333)])
    assert np.array_equal(whole, parts)
    u = whole / nominal - 1
    t = np.arange(100_000) * dt
    assert np.all(u[t < 5.0] == 0)
    moved = u[t >= 5.0]
    assert np.all(np.abs(moved) >= amp / 2 - 1e-12) and np.all(np.abs(moved) <= amp + 1e-12)
    assert len(np.unique(moved)) == 500                # 10 000 s / 20 s dwell
    slot_sign = np.where(np.floor((t[t >= 5.0] - 5.0) / 20.0) % 2 == 0, 1, -1)
    assert np.all(np.sign(moved) == slot_sign)         # alternating, as make_command
    other = command_chunk("steps", nominal, amp, 20.0, 0, 100_000, dt, seed=2, stream=0, phase=5.0)
    valve2 = command_chunk("steps", nominal, amp, 20.0, 0, 100_000, dt, seed=1, stream=1, phase=5.0)
    assert not np.allclose(whole, other) and not np.allclose(whole, valve2)
    prbs = command_chunk("prbs", nominal, amp, 5.0, 0, 100_000, dt, seed=1, stream=0)
    assert_allclose(np.unique(prbs), nominal * np.array([1 - amp, 1 + amp]))
    assert np.mean(prbs > nominal) == pytest.approx(0.5, abs=0.05)
    with pytest.raises(ConfigError, match="excitation"):
        command_chunk("chirp", nominal, amp, 5.0, 0, 10, dt, seed=1, stream=0)


@pytest.mark.parametrize("kind", ["white", "ar2"])
def test_chunked_noise_is_continuous_across_chunks(kind):
    sc = Scenario(duration=3000.0, excitation="constant", noise=0.05, noise_kind=kind, seed=2,
                  substep_s=0.1)
    (la, ta), (lb, _) = _chunked(sc, 1000), _chunked(sc, 7777)
    assert_allclose(la[["Tp", "Tu"]].to_numpy(), lb[["Tp", "Tu"]].to_numpy(), rtol=0, atol=1e-12)
    a1, a2 = AR2_COEFFS
    rho1 = a1 / (1 - a2) if kind == "ar2" else 0.0
    for j, col in enumerate(("Tp", "Tu")):
        e = la[col].to_numpy() - ta[col + "_sensor"].to_numpy()
        assert e.std() == pytest.approx(0.05, rel=0.06)
        assert _acf(e, 1) == pytest.approx(rho1, abs=0.03)
        # no break at the chunk boundaries: the chunks concatenate to one
        # uninterrupted make_noise record of that channel's generator
        whole = make_noise(e.size, 0.05, kind, np.random.default_rng([2, 0xE0, j]))
        assert_allclose(e, whole, rtol=0, atol=1e-12)


def test_chunked_inlet_and_quantisation():
    sc = Scenario(duration=200.0, excitation="sine", noise=0.02, resolution=0.01, seed=1,
                  substep_s=0.01)

    def inlet(t):
        return np.column_stack([76.0 + 0.5 * np.sin(t / 30.0), np.full(t.size, 15.6)])
    log, truth = _chunked(sc, 333, inlet_fn=inlet)
    assert_allclose(truth.Tpi, 76.0 + 0.5 * np.sin(truth.time / 30.0))
    sim = simulate(dataclasses.replace(sc, noise=0.0, resolution=0.0),
                   commands=log[["pc1", "pc2"]].to_numpy(), inlet=truth[["Tpi", "Tui"]].to_numpy())
    assert_allclose(truth.Tp_sensor, sim.truth.Tp_sensor, rtol=0, atol=1e-9)
    q = log[["Tp", "Tu"]].to_numpy() / 0.01
    assert_allclose(q, np.round(q), atol=1e-6)
    with pytest.raises(ConfigError, match="inlet_fn"):
        next(simulate_chunks(sc, inlet_fn=lambda t: np.zeros((t.size, 3))))
    with pytest.raises(ConfigError, match="chunk_rows"):
        next(simulate_chunks(sc, chunk_rows=0))
