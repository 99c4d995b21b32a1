"""Acceptance of the diagnosis on simulator logs (the diagnosis issue's matrix, in small).

Every log is made here by the simulator, so the ground truth is known; several
seeds per case. The full matrix over many seeds is benchmarks/scorecard.py.
"""

from __future__ import annotations

import json

import jsonschema
import pytest

import rcatool
from rcatool.model.faults import CAUSE_IDS
from rcatool.model.plant import default_plant
from rcatool.report.json import load_schema
from rcatool.model.simulate import FaultSpec, Scenario, scenario_preset, simulate
from verdicts import FRICTION_NOT_EXAMINED, STICTION_NOT_EXAMINED, assert_no_change_found

SCHEMA = load_schema()


def run(scen):
    sim = simulate(scen)
    d = rcatool.diagnose(sim.log)
    jsonschema.validate(json.loads(json.dumps(d.to_report())), SCHEMA)
    return sim, d


# --------------------------------------------------------------------------- paper cases

def test_case_a_noise_free_both_faults_named_with_sizes():
    sim, d = run(scenario_preset("case-a"))
    truth = {f.valve: f for f in sim.scenario.faults}
    expect = {"process": "pressure_drop", "utility": "spring_stiffness"}
    for v in d.valves:
        f = truth[v.valve]
        assert v.status == "faulty"
        assert 0 <= v.detection.time_s - f.t0 <= 1.0, "paper: 0.1 s and 0.2 s"
        assert v.root_cause.cause == expect[v.valve]
        assert v.root_cause.ambiguous_with == ()
        assert v.root_cause.estimated_change == pytest.approx(f.change, rel=0.05)
        assert v.root_cause.onset_s == pytest.approx(f.t0, abs=0.2)
        assert v.root_cause.confidence > 0.9


@pytest.mark.parametrize("seed", [0, pytest.param(1, marks=pytest.mark.slow), pytest.param(2, marks=pytest.mark.slow)])
def test_case_b_ar2_noise_detected_within_5s_truth_in_candidates(seed):
    sim, d = run(scenario_preset("case-b", seed=seed))
    for f in sim.scenario.faults:
        v = d.valve(f.valve)
        assert v.status == "faulty"
        assert 0 <= v.detection.time_s - f.t0 <= 5.0
        rc = v.root_cause
        assert f.cause == rc.cause or f.cause in rc.ambiguous_with


# --------------------------------------------------------------------------- healthy

@pytest.mark.slow
@pytest.mark.parametrize("excitation,kind,noise,seed", [
    ("constant", "white", 0.1, 3), ("steps", "ar2", 0.05, 4), ("prbs", "white", 0.02, 5),
    ("sine", "ar2", 0.1, 6), ("steps", "white", 0.0, 7),
])
def test_healthy_30_min_logs_raise_no_alarm(excitation, kind, noise, seed):
    sim, d = run(Scenario(duration=1800.0, noise=noise, noise_kind=kind, excitation=excitation,
                          seed=seed))
    for v in d.valves:
        assert_no_change_found(v)
    if excitation in ("steps", "prbs") and noise <= 0.02:
        # moves that examine friction with the promised power (at 0.05 degC AR(2) noise
        # 68 steps of the utility valve do not), quiet enough for the promised resolution
        assert not any(why.startswith(FRICTION_NOT_EXAMINED)
                       for v in d.valves for _, _, why in v.undetermined)
        assert [v.status for v in d.valves] == ["healthy", "healthy"]


# --------------------------------------------------------------------------- moving commands

#: The paper's four causes, on the paper's frictionless valves (stiction on real valves:
#: tests/test_diagnosis_real_valves.py).
PAPER_CAUSES = tuple(c for c in CAUSE_IDS if c != "stiction")
SIZES = {"pressure_drop": ("dP", 0.3), "spring_stiffness": ("k", -0.3),
         "pneumatic_leak": ("pc_nominal", 0.08), "stem_friction": ("mu", 1.5)}


def moderate_fault(valve_name, cause, t0, sign=1.0):
    from rcatool.model.plant import default_plant
    v = default_plant().valve(valve_name)
    attr, frac = SIZES[cause]
    frac = frac if cause == "stem_friction" else sign * frac
    return FaultSpec(valve_name, cause, t0, frac * getattr(v, attr))


@pytest.mark.slow
@pytest.mark.parametrize("valve", ["process", "utility"])
@pytest.mark.parametrize("cause", PAPER_CAUSES)
def test_moving_commands_each_cause_detected_and_isolated(valve, cause):
    seed = 11 + CAUSE_IDS.index(cause) + (4 if valve == "utility" else 0)
    f = moderate_fault(valve, cause, 150.0, sign=-1.0 if seed % 2 else 1.0)
    scen = Scenario(duration=300.0, noise=0.03, noise_kind="white",
                    excitation="prbs" if seed % 2 else "steps", faults=(f,), seed=seed)
    sim, d = run(scen)
    v = d.valve(valve)
    other = d.valve("utility" if valve == "process" else "process")
    assert other.status == "healthy", "a fault on one valve must not be blamed on the other"
    assert v.status == "faulty"
    assert v.detection.time_s >= f.t0 - 0.5
    rc = v.root_cause
    assert cause == rc.cause or cause in rc.ambiguous_with
    if rc.cause == cause:
        assert rc.estimated_change == pytest.approx(f.change, rel=0.10)
    if not (valve == "utility" and cause in ("pressure_drop", "spring_stiffness")):
        # the utility valve's dP vs k is near the noise floor (model notes §6)
        assert rc.cause == cause


# --------------------------------------------------------------------------- constant commands

@pytest.mark.parametrize("valve,cause,seed", [
    ("process", "pneumatic_leak", 21), ("utility", "pressure_drop", 22),
    ("process", "spring_stiffness", 23), ("utility", "pneumatic_leak", 24),
])
def test_constant_commands_truth_always_in_candidate_set(valve, cause, seed):
    f = moderate_fault(valve, cause, 100.0)
    sim, d = run(Scenario(duration=200.0, noise=0.04, excitation="constant", faults=(f,),
                          seed=seed))
    v = d.valve(valve)
    assert v.status == "faulty"
    rc = v.root_cause
    assert cause == rc.cause or cause in rc.ambiguous_with
    if rc.ambiguous_with:
        assert rc.confidence < 0.95
        assert "step test" in (rc.ambiguous_with and d.to_report()["valves"][
            0 if valve == "process" else 1]["root_cause"]["explanation"])


@pytest.mark.parametrize("seed", [5, 6, 7])
def test_friction_under_constant_command_is_not_reported_healthy(seed):
    """Friction is invisible while the command stands still: the valve was not examined
    for it, so it is undetermined (with the reason and the range), never healthy."""
    f = moderate_fault("process", "stem_friction", 100.0)
    sim, d = run(Scenario(duration=200.0, noise=0.03, excitation="constant", faults=(f,),
                          seed=seed))
    v = d.valve("process")
    assert v.status == "undetermined"
    for why in (FRICTION_NOT_EXAMINED, STICTION_NOT_EXAMINED):
        assert any(why in n for n in v.notes)
        assert any(why in w for _, _, w in v.undetermined)


@pytest.mark.parametrize("seed", [21, 22, 23])
def test_stiction_examined_only_where_the_moves_could_show_it(seed):
    """A healthy valve is examined for stiction by command moves whose responses would show
    a 3 % dead band: the +-10 % steps do; the same log with +-0.05 % steps does not, so that
    valve is undetermined for stiction (with the range), never healthy."""
    for amp, examined in ((0.1, True), (0.0005, False)):
        sim, d = run(Scenario(duration=200.0, noise=0.02, excitation="steps", seed=seed,
                              excitation_amp=amp))
        for v in d.valves:
            said = [w for _, _, w in v.undetermined if w.startswith(STICTION_NOT_EXAMINED)]
            assert (not said) == examined, (amp, v.valve, v.notes)
            if not examined:
                assert v.status == "undetermined"


# --------------------------------------------------------------------------- incipient

@pytest.mark.parametrize("valve,cause,seed", [
    ("utility", "pneumatic_leak", 32),
    pytest.param("process", "pressure_drop", 31, marks=pytest.mark.slow),
    pytest.param("process", "spring_stiffness", 33, marks=pytest.mark.slow),
])
def test_incipient_ramp_detected_before_it_ends(valve, cause, seed):
    f = moderate_fault(valve, cause, 100.0)
    f = FaultSpec(f.valve, f.cause, f.t0, f.change, ramp_s=90.0)
    sim, d = run(Scenario(duration=300.0, noise=0.03, excitation="steps", faults=(f,), seed=seed))
    v = d.valve(valve)
    assert v.status == "faulty"
    assert f.t0 <= v.detection.time_s <= f.t0 + f.ramp_s
    rc = v.root_cause
    assert cause == rc.cause or cause in rc.ambiguous_with


# --------------------------------------------------------------------------- library & settings

def test_library_call_on_a_frame_returns_plain_summary():
    sim = simulate(scenario_preset("case-a"))
    d = rcatool.diagnose(sim.log, baseline_until_s=50.0)
    s = d.summary()
    assert set(s) == {"process", "utility"}
    assert s["process"]["cause"] == "pressure_drop"
    json.dumps(s)  # plain data
    assert d.to_report()["baseline"]["to_s"] <= 50.0


def test_baseline_until_before_the_log_is_a_config_error():
    from rcatool.errors import ConfigError
    sim = simulate(scenario_preset("case-a"))
    with pytest.raises(ConfigError, match="baseline"):
        rcatool.diagnose(sim.log, baseline_until_s=-5.0)


def test_fault_inside_the_default_baseline_is_not_silently_absorbed():
    import dataclasses
    # 1200 s log: the default baseline (25 %) would hold both of case (b)'s faults
    scen = dataclasses.replace(scenario_preset("case-b", seed=1), duration=1200.0)
    sim, d = run(scen)
    assert any("baseline looked faulty" in w for w in d.warnings)
    assert d.baseline[1] < 40.0
    for f in scen.faults:
        v = d.valve(f.valve)
        assert v.status == "faulty"
        assert f.cause == v.root_cause.cause or f.cause in v.root_cause.ambiguous_with


def _off_sheet_steps(seed, faults=()):
    """A log of a plant whose valves pass 12 % more than their data sheet, with operator
    steps at 60 s (inside the 150-s default baseline) and 300 s."""
    import dataclasses
    from rcatool.model.plant import default_plant
    base = default_plant()
    plant = dataclasses.replace(base, valves=tuple(dataclasses.replace(v, Cv=v.Cv * 1.12)
                                                   for v in base.valves))
    pc1 = plant.valves[0].pc_nominal
    scen = Scenario(duration=600.0, noise=0.02, excitation="constant", resolution=0.01,
                    operator_steps=((60.0, 1.10 * pc1), (300.0, 0.92 * pc1)), seed=seed,
                    faults=faults)
    return simulate(scen, plant).log


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 2, 3])
def test_a_move_on_an_off_sheet_plant_does_not_cut_the_self_calibrated_baseline(seed):
    """The declared model's residual steps at the 60-s move (its Cv is 12 % off), which the
    baseline check takes for a change; the self-calibrated model (the nuisance constants
    fitted on the whole baseline) explains it when the fit applies the process valve's
    Cv, and the baseline then keeps its 150 s. Fitted beside the unknown dead bands, that
    Cv can stay within the 3-sigma rule (seed 0: 3.2 sigma on the fit's own window, not
    applied in the engine's), and the move then cuts the baseline. Either way no valve is
    called faulty."""
    log = _off_sheet_steps(seed)
    declared = rcatool.diagnose(log, calibrate=False)
    assert any("baseline looked faulty" in w for w in declared.warnings)
    assert declared.baseline[1] < 62.0
    d = rcatool.diagnose(log)
    cut = any("baseline looked faulty" in w for w in d.warnings)
    if "Cv_process" in d.extra["calibration"]["applied"]:
        assert not cut, d.warnings
        assert d.baseline[1] == pytest.approx(149.9, abs=0.2)
    else:
        assert cut and d.baseline[1] < 62.0
    assert all(v.status != "faulty" for v in d.valves)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_fault_inside_the_baseline_still_cuts_it_after_self_calibration(seed):
    """The same plant with a -20 % pressure drop at 100 s, inside the baseline: a step no
    constant of the model absorbs, so the self-calibrated check still ends the baseline
    before it and the fault is found."""
    log = _off_sheet_steps(seed, (FaultSpec("process", "pressure_drop", 100.0, -12000.0),))
    d = rcatool.diagnose(log)
    assert any("baseline looked faulty" in w for w in d.warnings), d.warnings
    assert d.baseline[1] < 100.0
    assert d.valve("process").status == "faulty"


@pytest.mark.parametrize("seed", [11, 12, 13])
def test_a_healthy_verdict_states_the_change_it_could_have_seen(seed):
    """"healthy" covers the changes the detectors were tuned to: the note gives that size,
    never below the model-accuracy floor (0.5 % of the nominal flow), and on the exact
    plant a few per cent at most."""
    import re
    sim, d = run(Scenario(duration=300.0, noise=0.02, excitation="steps", seed=seed))
    for v in d.valves:
        assert v.status == "healthy", (v.valve, v.notes)
        m = [re.search(r"no change of more than ([0-9.]+) % of the nominal flow", n)
             for n in v.notes]
        sizes = [float(x.group(1)) for x in m if x]
        assert len(sizes) == 1, v.notes
        assert 0.5 <= sizes[0] <= 5.0


@pytest.mark.parametrize("seed", [0, 1])
def test_healthy_needs_detectors_finer_than_the_smallest_promised_fault(seed, monkeypatch):
    """The same healthy logs, with the promised resolution set below what the detectors are
    tuned to (a stand-in for a model that fits a plant loosely): undetermined over the
    stretch after the baseline, with the reason; the default (5 %) keeps them healthy."""
    import rcatool.engine.result as R
    assert R.PROMISED_FLOW_FRACTION == 0.05
    monkeypatch.setattr(R, "PROMISED_FLOW_FRACTION", 0.001)
    _, d = run(Scenario(duration=300.0, noise=0.02, excitation="steps", seed=seed))
    for v in d.valves:
        assert v.status == "undetermined", (v.valve, v.notes)
        assert any("fits this plant loosely" in n and "coarser than the 0.1 %" in n
                   and "rcatool calibrate" in n for n in v.notes), v.notes
        (a, b, why), = v.undetermined
        assert b > a > 0.0 and "fits this plant loosely" in why
        # a 10-Hz log: no drift tracker absorbs a step before the rule decides it
        assert "drift tracker" not in why


def _operator_step_log(seed: int, cause: str, change: float):
    """A closed-loop log of the nominal plant (PI on Tp via the utility valve): a process
    valve fault at 300 s under a constant process command, the operator's two steps of it
    (+8 % at 450 s, a further +8 % at 500 s), after the fault's first window (to about
    422 s). Two steps in one direction: a single step's travel a healthy dead band within
    the data sheet's prior also shortens (a 0.35 % band brought the three causes within
    1.4 in J on seed 1); the second step, with no reversal before it, has no band in it."""
    plant = default_plant()
    pc = plant.valve("process").pc_nominal
    sc = Scenario(duration=600.0, noise=0.03, seed=seed, controller="pi",
                  operator_steps=((450.0, pc * 1.08), (500.0, pc * 1.16)),
                  faults=(FaultSpec("process", cause, 300.0, change),))
    return plant, simulate(sc, plant).log


@pytest.mark.parametrize("seed", [0, pytest.param(1, marks=pytest.mark.slow),
                                  pytest.param(2, marks=pytest.mark.slow)])
def test_a_move_after_the_first_window_tells_a_leak_from_the_gain_causes(seed):
    """Under a constant command a leak, a pressure drop and a spring end in the same flow
    step (model.md sec. 3): the fault's first window cannot rank them, and on the log cut
    before the operator's steps every one stays in the set (seeds 1 and 2 named another
    cause). A step scales the travel for a spring or a pressure drop and offsets it by
    the same amount for a leak, so the first window extended over the steps
    (``rcatool.engine.review.review``) names the leak, sized within 3 sigma of the
    injected -100 kPa, with a higher confidence than the cut log's (the rivals stay in its
    set: the first window could not rule them out)."""
    plant, log = _operator_step_log(seed, "pneumatic_leak", -100e3)
    cut = rcatool.diagnose(log[log["time"] < 440.0], plant, calibrate=False).valve("process")
    full = rcatool.diagnose(log, plant, calibrate=False).valve("process")
    assert cut.status == full.status == "faulty", (cut.status, full.status)
    c, f = cut.root_cause, full.root_cause
    assert {c.cause, *c.ambiguous_with} == {"pneumatic_leak", "pressure_drop",
                                            "spring_stiffness"}, (c.cause, c.ambiguous_with)
    assert f.cause == "pneumatic_leak", (f.cause, f.ambiguous_with, f.confidence)
    assert abs(f.estimated_change + 100e3) <= 3.0 * f.change_std, (f.estimated_change,
                                                                   f.change_std)
    assert f.confidence > c.confidence, (f.confidence, c.confidence)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_move_after_the_first_window_keeps_a_gain_cause_in_its_set(seed):
    """The same logs with a pressure-drop fault (-12 kPa): the steps scale the travel, as a
    spring would, so the extended window keeps the truth top-1 or in the set, and the leak
    does not lead; the spring may (both scale the flow: only its 0.25-s bandwidth change
    tells them apart, model.md sec. 3). The causes the first window could not rule out
    stay in the set (``rcatool.engine.review.rank_extended``)."""
    plant, log = _operator_step_log(seed, "pressure_drop", -12e3)
    rc = rcatool.diagnose(log, plant, calibrate=False).valve("process").root_cause
    assert rc.cause == "pressure_drop" or "pressure_drop" in rc.ambiguous_with, \
        (rc.cause, rc.ambiguous_with)
    assert rc.cause != "pneumatic_leak", (rc.cause, rc.ambiguous_with)


def _undeclared_band_log(seed: int):
    """(the plant file's frictionless plant, a log of it with a healthy 0.8 % dead band
    on the process valve, Fs / Fc 1.2): closed loop, a process leak of -100 kPa at 300 s
    under a constant command, one +8 % operator step at 450 s."""
    import dataclasses
    from rcatool.model.friction import with_dead_band
    plant = default_plant()
    true = dataclasses.replace(plant, valves=tuple(
        with_dead_band(v, 0.8, 1.2) if v.name == "process" else v for v in plant.valves))
    pc = plant.valve("process").pc_nominal
    sc = Scenario(duration=600.0, noise=0.03, seed=seed, controller="pi",
                  operator_steps=((450.0, pc * 1.08),),
                  faults=(FaultSpec("process", "pneumatic_leak", 300.0, -100e3),))
    return plant, simulate(sc, true).log


@pytest.mark.parametrize("seed", [0, pytest.param(2, marks=pytest.mark.slow),
                                  pytest.param(6, marks=pytest.mark.slow)])
def test_the_extended_ranking_takes_a_healthy_band_the_plant_file_does_not_know(
        seed, monkeypatch):
    """The operator-step leak of -100 kPa on a process valve with a healthy 0.8 % dead band
    (Fs / Fc 1.2) that the plant file does not declare. Fitted on the file's frictionless
    valve, every cause carries the band's misfit, and a spring or a pressure drop, which
    scale the travel as a band's stop-short does after the step, beat the leak by 80 or
    more in J (the leak was named a spring on seeds 0 and 2). Each cause maximised over
    the healthy band too, within the data sheet's prior (``decision.fit_at_healthy_band``),
    the leak is within eta_1 of the best in every ranking of its episode, and no cause's
    J is above its fit on the file's valve plus the prior's penalty there (that valve is
    among those tried)."""
    import rcatool.engine.review as review_module
    from rcatool.diagnosis.decision import rank_threshold
    from rcatool.diagnosis.fits import fit_at
    seen = []
    profiled = review_module.fit_at_healthy_band

    def spy(prob, model, changes, starts=None):
        fits = profiled(prob, model, changes, starts)
        seen.append((fits, fit_at(prob, changes, starts)))
        return fits

    monkeypatch.setattr(review_module, "fit_at_healthy_band", spy)
    plant, log = _undeclared_band_log(seed)
    rc = rcatool.diagnose(log, plant, calibrate=False).valve("process").root_cause
    assert rc.cause == "pneumatic_leak" or "pneumatic_leak" in rc.ambiguous_with, \
        (rc.cause, rc.ambiguous_with)
    for fits, plain in seen:
        J = {f.cause: f.J for f in fits.candidates}
        kappa = max(1.0, min(J.values()) / fits.n)
        assert (J["pneumatic_leak"] - min(J.values())) / kappa < rank_threshold(), J
        assert all(J[f.cause] <= f.J + 1e-9 for f in plain.candidates), (J, plain.candidates)
    assert seen, "no ranking of the episode on an extended window"


@pytest.mark.parametrize("seed", [3, pytest.param(5, marks=pytest.mark.slow),
                                  pytest.param(8, marks=pytest.mark.slow)])
def test_a_reidentification_takes_a_healthy_band_the_plant_file_does_not_know(seed):
    """The same undeclared band where the first window names a pressure drop and the
    operator's step raises an alarm before the episode is ranked again: the alarm's window
    asks whether another first-window cause there all along needs no new change
    (``rcatool.engine.review.reidentified``). Fitted on the file's frictionless valve, a
    spring, which scales the travel as the band's stop-short at the step does, took the
    episode with confidence 1.0 and no rival; with the band each cause's nuisance there
    too, the leak stays in the set (the spring may still lead: one step, model.md sec. 7)."""
    plant, log = _undeclared_band_log(seed)
    rc = rcatool.diagnose(log, plant, calibrate=False).valve("process").root_cause
    assert rc.cause == "pneumatic_leak" or "pneumatic_leak" in rc.ambiguous_with, \
        (rc.cause, rc.ambiguous_with, rc.confidence)


def test_an_extension_without_a_move_of_the_command_is_not_ranked(monkeypatch):
    """Under constant commands the causes a review separates end in the same flow step
    (model.md sec. 3): the reviews of an ambiguous episode find no move in their
    extensions and leave its ranking as its first window gave it (a refit would only
    re-draw the noise: on the scorecard's ``constant`` stratum it flipped two top-1s
    whose three causes lay within 0.1 in J)."""
    import rcatool.engine.review as review_mod
    import rcatool.engine.valve as valve_mod
    reviews, ranked = [], []
    review = review_mod.review
    monkeypatch.setattr(valve_mod, "review", lambda ch, r, hi: (reviews.append(r),
                                                                review(ch, r, hi)))
    monkeypatch.setattr(review_mod, "rank_extended", lambda ch, *a: ranked.append(a))
    plant = default_plant()
    f = FaultSpec("process", "pneumatic_leak", 104.0, -77e3)
    log = simulate(Scenario(duration=400.0, noise=0.03, excitation="constant", faults=(f,),
                            seed=7), plant).log
    rc = rcatool.diagnose(log, plant, calibrate=False).valve("process").root_cause
    assert rc.ambiguous_with, (rc.cause, rc.ambiguous_with)
    assert len(reviews) >= 2 and not ranked, (reviews, ranked)
