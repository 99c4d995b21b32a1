"""Signal front end against the simulator's truth: smoothed Tp/Tu -> Fp~, Fu~.

The healthy, guard and logged-inlet tests go through
:func:`rcatool.engine.api.diagnose` (the library path the CLI uses: reader ->
Kalman estimator tuned on the baseline -> noise re-estimation from the
baseline -> whole-record smoothing -> reconstruction) and read
``d.front.Fp`` / ``d.front.Fu``, the smoothed reconstructed flows, against the
true flows of :func:`rcatool.model.simulate.simulate`. Logs with a fault would
make diagnose run the fits too, so the step tests use :func:`front_flows`, the
same chain (:func:`rcatool.signal.derivative.estimate` on the baseline ->
:func:`rcatool.signal.derivative.kalman_smooth` of the record ->
:func:`rcatool.model.process.reconstruct_flows`) called directly;
``test_front_flows_is_the_diagnose_front_end`` pins it to diagnose's output.

Conditions of the accuracy claims (the issue's acceptance criteria): 10 Hz,
white measurement noise of 0.05 degC on Tp and Tu, the default (nominal)
plant, several seeds. The healthy logs use the ``healthy`` preset's step
excitation (both commands step every 20 s, +-5..10 %), the hardest of the
healthy cases for a smoother because every step is a kink in the flow; a
constant-command log is checked as well.
"""

from __future__ import annotations

import textwrap

import numpy as np
import pytest

from rcatool.signal.derivative import estimate
from rcatool.engine.api import DiagnoseSettings, diagnose
from rcatool.model.plant import default_plant, load_plant
from rcatool.model.process import DEFAULT_MIN_DRIVE_K, reconstruct_flows
from rcatool.model.simulate import FaultSpec, Scenario, scenario_preset, simulate

PLANT = default_plant()
NOMINAL = {"Fp": PLANT.valves[0].flow_nominal, "Fu": PLANT.valves[1].flow_nominal}
NOISE = 0.05          # degC, white
SEEDS = (0, 1, 2, 3, 4)
STARTUP_S = 5.0       # start-up transient of the smoother left out
STEP = 1.35           # flow ratio of the step test


class _Front:
    """The two smoothed flows, shaped like ``Diagnosis.front``."""

    def __init__(self, Fp, Fu):
        self.Fp, self.Fu = Fp, Fu


def front_flows(log, plant=PLANT, Tpi=None, Tui=None) -> _Front:
    """diagnose's front end on a canonical, gap-free frame: the estimator tuned on the
    default baseline (the first 25 %), the whole record smoothed with it ->
    reconstruct_flows.

    Same estimator settings (:class:`DiagnoseSettings` defaults), conditioning
    guard and plausibility bounds as :func:`rcatool.engine.api.diagnose` (without
    its optional noise re-estimation from the baseline residual, which white
    noise does not trigger: checked by the test below).
    """
    from rcatool.signal.derivative import kalman_smooth
    dt = float(log["time"].iloc[1] - log["time"].iloc[0])
    s = DiagnoseSettings()
    kw = dict(model=s.estimator_model, q=s.estimator_q, r=s.estimator_r,
              min_bandwidth=s.estimator_min_bandwidth)
    nb = int(round(max(0.25 * (len(log) - 1) * dt, 10.0) / dt))
    xs = {}
    for k in ("Tp", "Tu"):
        y = log[k].to_numpy()
        e = estimate(y[:nb], dt, **kw)
        xs[k], _ = kalman_smooth(y, dt, e.model, e.q, e.r)
    rec = reconstruct_flows(xs["Tp"][:, 0], xs["Tu"][:, 0], xs["Tp"][:, 1], xs["Tu"][:, 1],
                            plant.process, Tpi, Tui, min_drive=DEFAULT_MIN_DRIVE_K,
                            max_flow=tuple(20.0 * v.flow_nominal for v in plant.valves))
    return _Front(rec.Fp, rec.Fu)


def _err_std(d, sim, name: str, skip_s: float = STARTUP_S) -> float:
    """Std of (reconstructed - true) flow [fraction of nominal], after the start-up."""
    k = int(round(skip_s * sim.scenario.rate))
    est = getattr(d.front, name)[k:]
    true = sim.truth[name].to_numpy()[k:]
    assert np.isfinite(est).all(), f"{name}: reconstruction has NaN on a healthy log"
    return float(np.std(est - true)) / NOMINAL[name]


# --------------------------------------------------------------------------- helper


@pytest.mark.parametrize("fault", [False, True])
def test_front_flows_is_the_diagnose_front_end(fault):
    faults = (_step_fault("utility", 70.0),) if fault else ()
    sim = simulate(Scenario(duration=100.0, noise=NOISE, excitation="steps", seed=1,
                            faults=faults))
    d = diagnose(sim.log)
    for fluid in ("Tp", "Tu"):
        assert d.front.estimator[0][fluid]["r_source"] == "differences"
    f = front_flows(sim.log)
    np.testing.assert_allclose(f.Fp, d.front.Fp, rtol=1e-12, atol=0)
    np.testing.assert_allclose(f.Fu, d.front.Fu, rtol=1e-12, atol=0)


# --------------------------------------------------------------------------- healthy

@pytest.mark.parametrize("seed", SEEDS)
def test_healthy_step_excitation_flow_error(seed):
    """Healthy log, moving commands: std error <= 1 % (Fp) and <= 2 % (Fu) of nominal."""
    sim = simulate(scenario_preset("healthy", duration=120.0, noise=NOISE, noise_kind="white",
                                   seed=seed))
    d = diagnose(sim.log)
    ep, eu = _err_std(d, sim, "Fp"), _err_std(d, sim, "Fu")
    # measured (seeds 0-4): Fp 0.75-0.83 %, Fu 1.11-1.24 %
    assert ep <= 0.01, f"seed {seed}: Fp error std {ep:.2%} of nominal"
    assert eu <= 0.02, f"seed {seed}: Fu error std {eu:.2%} of nominal"
    # and no bias worth the name
    k = int(STARTUP_S * 10)
    for name in ("Fp", "Fu"):
        bias = np.mean(getattr(d.front, name)[k:] - sim.truth[name].to_numpy()[k:])
        assert abs(bias) < 0.005 * NOMINAL[name], (name, bias)


@pytest.mark.parametrize("seed", SEEDS[:3])
def test_healthy_constant_commands_flow_error(seed):
    sim = simulate(Scenario(duration=120.0, noise=NOISE, seed=seed))
    d = diagnose(sim.log)
    assert _err_std(d, sim, "Fp") <= 0.01
    assert _err_std(d, sim, "Fu") <= 0.02


# --------------------------------------------------------------------------- flow step

def _step_fault(valve: str, t0: float) -> FaultSpec:
    """A pressure-drop fault giving an abrupt flow step of STEP: sqrt((dP+ddP)/dP) = STEP."""
    dP = PLANT.valve(valve).dP
    return FaultSpec(valve, "pressure_drop", t0, (STEP ** 2 - 1.0) * dP)


@pytest.mark.parametrize("valve,name,excitation", [
    ("process", "Fp", "steps"), ("utility", "Fu", "constant"),
    pytest.param("process", "Fp", "constant", marks=pytest.mark.slow),
    pytest.param("utility", "Fu", "steps", marks=pytest.mark.slow)])
def test_flow_step_tracked_within_one_second(valve, name, excitation):
    """After a 35 % flow step the reconstruction is within 5 % of the new value 1 s later.

    Onset at 70 s, between the excitation's command steps (process 65/85 s,
    utility 55/75 s), so [t0 + 1 s, t0 + 3 s] holds only the fault.
    """
    t0 = 70.0
    for seed in SEEDS[:4]:
        sim = simulate(Scenario(duration=100.0, noise=NOISE, excitation=excitation, seed=seed,
                                faults=(_step_fault(valve, t0),)))
        true = sim.truth[name].to_numpy()
        k0 = int(round(t0 * 10))
        assert true[k0 + 5] / true[k0 - 5] == pytest.approx(STEP, rel=1e-6)
        d = front_flows(sim.log)
        est = getattr(d, name)
        k1 = k0 + 10
        rel = abs(est[k1] - true[k1]) / true[k1]
        assert rel <= 0.05, f"seed {seed}: {rel:.1%} off 1 s after the step"
        win = slice(k1, k0 + 31)
        worst = np.max(np.abs(est[win] - true[win]) / true[win])
        # measured: <= 1.6 % (process), <= 1.7 % (utility) over seeds 0-3
        assert worst <= 0.05, f"seed {seed}: {worst:.1%} off within 1-3 s after the step"
        # the other fluid's flow is not dragged along by the step
        other = "Fu" if name == "Fp" else "Fp"
        oe = np.abs(getattr(d, other)[win] - sim.truth[other].to_numpy()[win])
        assert np.max(oe) <= 0.05 * NOMINAL[other]


# --------------------------------------------------------------------------- conditioning guard

def _assert_undetermined_by_guard(vd):
    assert vd.status == "undetermined"
    assert vd.detection is None and vd.root_cause is None and vd.candidates == ()
    assert any("ill-conditioned" in n for n in vd.notes), vd.notes


def test_guard_plant_inlet_close_to_operating_temperature(tmp_path):
    """A plant file whose Tpi is 0.2 K from the operating Tp: process undetermined, no numbers."""
    sim = simulate(Scenario(duration=60.0, noise=NOISE, seed=0))
    tp = float(sim.log["Tp"].median())
    path = tmp_path / "plant.toml"
    path.write_text(f"[process]\nTpi = {tp + 0.2:.3f}\n")
    plant = load_plant(path)
    d = diagnose(sim.log, plant)
    _assert_undetermined_by_guard(d.valve("process"))
    assert np.isnan(d.front.Fp[50:]).mean() > 0.9
    # the utility side is unaffected and still reconstructed (its status may only be
    # undetermined for friction, which a constant command cannot show)
    assert not any("ill-conditioned" in n for n in d.valve("utility").notes)
    assert d.valve("utility").status != "faulty"
    assert _err_std(d, sim, "Fu") <= 0.02
    rep = d.to_report()
    pv = next(v for v in rep["valves"] if v["valve"] == "process")
    assert pv["status"] == "undetermined"
    assert any("ill-conditioned" in w for w in rep["data_quality"]["warnings"])


def test_guard_logged_inlet_within_min_drive():
    """A logged Tui within min_drive of Tu: utility undetermined with the reason in its notes."""
    sim = simulate(Scenario(duration=60.0, noise=NOISE, seed=1))
    log = sim.log.copy()
    log["Tui"] = sim.truth["Tu_true"] - 0.4 * DEFAULT_MIN_DRIVE_K
    d = diagnose(log)
    _assert_undetermined_by_guard(d.valve("utility"))
    assert not any("ill-conditioned" in n for n in d.valve("process").notes)
    assert d.valve("process").status != "faulty"
    assert _err_std(d, sim, "Fp") <= 0.01


def test_guard_is_per_sample_not_global():
    """Drive below min_drive on a short stretch only: that stretch is NaN, the rest reconstructed."""
    sim = simulate(Scenario(duration=60.0, noise=NOISE, seed=2))
    log = sim.log.copy()
    tpi = np.full(len(log), PLANT.process.Tpi)
    bad = slice(300, 330)
    tpi[bad] = sim.truth["Tp_true"].to_numpy()[bad] + 0.1
    log["Tpi"] = tpi
    d = diagnose(log)
    assert np.isnan(d.front.Fp[bad]).all()
    good = np.r_[50:290, 340:len(log)]
    err = d.front.Fp[good] - sim.truth["Fp"].to_numpy()[good]
    assert np.isfinite(err).all() and np.std(err) <= 0.01 * NOMINAL["Fp"]
    # the logged inlet is nonsense there (50 K below its value, with no response of Tp):
    # the process valve is not faulty, and at most the stretch from there is not judged
    proc = d.valve("process")
    assert proc.status != "faulty"
    assert all(28.0 <= a <= 33.0 for a, _, _ in proc.undetermined), proc.undetermined


# --------------------------------------------------------------------------- logged inlets

def _shifted_inlet_sim(seed: int):
    """True inlets off the plant constants and moving: Tpi 78 +- 2, Tui 14.6 +- 1 degC."""
    scen = Scenario(duration=120.0, noise=NOISE, seed=seed)
    n = int(round(scen.duration * scen.rate)) + 1
    t = np.arange(n) / scen.rate
    inlet = np.column_stack([78.0 + 2.0 * np.sin(2 * np.pi * t / 90.0),
                             14.6 + 1.0 * np.cos(2 * np.pi * t / 70.0)])
    return simulate(scen, PLANT, inlet=inlet), inlet


@pytest.mark.parametrize("seed", [SEEDS[0], *(pytest.param(s, marks=pytest.mark.slow)
                                             for s in SEEDS[1:3])])
def test_logged_inlet_temperatures_are_used(seed, tmp_path):
    sim, inlet = _shifted_inlet_sim(seed)
    log = sim.log.assign(Tpi=inlet[:, 0], Tui=inlet[:, 1])
    path = tmp_path / "inlets.csv"
    log.to_csv(path, index=False, float_format="%.10g")
    d = diagnose(str(path))
    assert d.log.sources.get("Tpi") == "Tpi" and d.log.sources.get("Tui") == "Tui"
    assert _err_std(d, sim, "Fp") <= 0.01
    assert _err_std(d, sim, "Fu") <= 0.02
    k = int(STARTUP_S * 10)
    for name in ("Fp", "Fu"):
        bias = np.mean(getattr(d.front, name)[k:] - sim.truth[name].to_numpy()[k:])
        assert abs(bias) < 0.005 * NOMINAL[name], (name, bias)
    # without the columns the plant constants (76, 15.6 degC) are used: biased
    d0 = front_flows(sim.log)
    for name, least in (("Fp", 0.03), ("Fu", 0.15)):
        err = getattr(d0, name)[k:] - sim.truth[name].to_numpy()[k:]
        assert np.sqrt(np.nanmean(err ** 2)) > least * NOMINAL[name], name


def test_logged_inlets_mapped_from_other_tags(tmp_path):
    """Inlet columns under historian names, mapped through the plant's [log] table."""
    sim, inlet = _shifted_inlet_sim(3)
    log = sim.log.assign(**{"TI-100.PV": inlet[:, 0], "TI-200.PV": inlet[:, 1]})
    path = tmp_path / "inlets.parquet"
    log.to_parquet(path, index=False)
    plant_file = tmp_path / "plant.toml"
    plant_file.write_text(textwrap.dedent("""
        [log.mapping]
        Tpi = "TI-100.PV"
        Tui = "TI-200.PV"
        """))
    d = diagnose(str(path), str(plant_file))
    assert _err_std(d, sim, "Fp") <= 0.01
    assert _err_std(d, sim, "Fu") <= 0.02
