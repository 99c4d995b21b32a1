"""The scorecard's ``real`` family: plants as they run, not as the paper draws them.

Every case is simulated on a "true" plant near the declared one:

* hA and each Cv off their data sheet by -5..+5 %, inlet temperatures off their
  design values by -0.5..+0.5 degC and wandering (not logged) by up to 0.3 degC;
* healthy dry friction on both valves: a dead band of 0.3-1 % of travel with
  Fs / Fc of 1-1.5 (Karnopp, model notes sec. 7);
* thermowell lags of 1-5 s (the ``real-lag`` stratum) or 0.3-1.5 s;
* the declared characteristic (``real-char``: equal-percentage, R = 50, or quick
  opening; Cv sized for the same nominal flow as the linear valve);
* closed loop (``real-healthy``, ``real-closed``, half of ``real-stiction``): a PI
  controller holds the measured Tp with the utility valve, with set-point steps of
  0.3-0.8 K, while an operator moves the process valve by 3-10 % every 1-3 min.

The declared plant (what the plant file says) has the characteristic but no
friction and the data-sheet constants. Strata: ``real-healthy`` (1-h healthy
logs), ``real-closed`` (each cause on each valve in closed loop), ``real-stiction``
(the dead band grows to 3-8 %, abrupt or ramped over 120-240 s, open and closed
loop), ``real-char`` (each cause under each non-linear characteristic, open loop),
``real-lag`` (each cause, lag 1-5 s, open loop). Each is diagnosed with the log's
own self-calibration only, and with ``-cal``: after ``rcatool.engine.calibrate`` on
a separate 30-minute healthy log of the same plant and loop.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from rcatool.model.actuator import valve_flow
from rcatool.model.faults import CAUSE_IDS
from rcatool.model.friction import coulomb_from_dead_band
from rcatool.model.plant import default_plant
from rcatool.model.process import steady_state
from rcatool.model.simulate import (FaultSpec, Scenario, mismatched_plant, simulate,
                                    wandering_inlet)

#: The paper's four causes (mu, dP, pc, k), which the strata other than ``real-stiction``
#: inject; stiction has its own stratum (and leaving it out here keeps their draws, hence
#: their figures, comparable with scorecards from before it was a diagnosed cause).
PAPER_CAUSES = tuple(c for c in CAUSE_IDS if c != "stiction")
STRATA = ("real-healthy", "real-closed", "real-stiction", "real-char", "real-lag")
#: Healthy dead band [% of travel] and Fs / Fc of the true valves.
DEAD_BAND_PCT = (0.3, 1.0)
STATIC_RATIO = (1.0, 1.5)
#: A stiction fault's dead band [% of travel].
STICTION_PCT = (3.0, 8.0)
FAULTY_S = 600.0
HEALTHY_S = 3600.0
CALIBRATION_S = 1800.0


def declared_plant(characteristic: str = "linear"):
    """The plant file: data-sheet constants, both valves with ``characteristic``, Cv sized
    so that the nominal command gives the linear valve's nominal flow, no friction."""
    base = default_plant()
    valves = []
    for v in base.valves:
        w = dataclasses.replace(v, characteristic=characteristic)
        if characteristic != "linear":
            w = dataclasses.replace(w, Cv=w.Cv * v.flow_nominal / w.flow_nominal)
        valves.append(w)
    return dataclasses.replace(base, valves=tuple(valves))


def true_plant(seed: int, characteristic: str, lag: tuple[float, float]):
    """The plant as it runs (module doc) around the declared one."""
    rng = np.random.default_rng(seed)
    plant, _ = mismatched_plant(declared_plant(characteristic), rng, tau=lag)
    valves = []
    for v in plant.valves:
        fc = coulomb_from_dead_band(v, float(rng.uniform(*DEAD_BAND_PCT)))
        valves.append(dataclasses.replace(v, coulomb_friction=fc,
                                          static_friction=fc * float(rng.uniform(*STATIC_RATIO))))
    return dataclasses.replace(plant, valves=tuple(valves))


def loop_fields(rng, plant, duration: float) -> dict:
    """Closed-loop fields of a Scenario: PI on Tp, set-point steps, operator moves on pc1."""
    proc = plant.process
    fp, fu = (float(valve_flow(v.travel_nominal, v)) for v in plant.valves)
    tp0, _ = steady_state(fp, fu, proc)
    sp, t = [], float(rng.uniform(300.0, 600.0))
    while t < duration - 120.0:
        sp.append((t, tp0 + float(rng.choice([-1.0, 1.0]) * rng.uniform(0.3, 0.8))))
        t += float(rng.uniform(600.0, 1200.0))
    v1 = plant.valves[0]
    steps, t = [], float(rng.uniform(30.0, 90.0))
    while t < duration:
        steps.append((t, v1.pc_nominal * (1.0 + float(rng.choice([-1.0, 1.0])
                                                       * rng.uniform(0.03, 0.10)))))
        t += float(rng.uniform(60.0, 180.0))
    return {"controller": "pi", "setpoint": tuple(sp), "operator_steps": tuple(steps),
            "excitation": "constant"}


def _stiction(rng, plant, valve: str, t0: float, ramp_s: float) -> FaultSpec:
    v = plant.valve(valve)
    target = coulomb_from_dead_band(v, float(rng.uniform(*STICTION_PCT)))
    return FaultSpec(valve, "stiction", t0, float(target - v.coulomb_friction), ramp_s)


def cases(stratum: str, seeds: int, draw_fault):
    """Yield (stratum, label, scenario, options) items of a ``real`` stratum (``-cal``:
    the same logs, diagnosed with a calibrated plant)."""
    base = stratum[:-4] if stratum.endswith("-cal") else stratum
    cal = stratum.endswith("-cal")
    for seed in range(seeds):
        rng = np.random.default_rng(5000 + seed + 37 * STRATA.index(base))
        noise = float(rng.uniform(0.02, 0.05))
        common = dict(name=base, noise=noise, resolution=0.01, seed=seed)
        if base == "real-healthy":
            for k in range(2):
                ps = 9000 + 10 * seed + k
                plant = true_plant(ps, "linear", (0.3, 1.5))
                scen = Scenario(duration=HEALTHY_S, **common, **loop_fields(rng, plant, HEALTHY_S))
                yield stratum, f"{stratum}/{seed}/{k}", scen, \
                    {"real": ps, "char": "linear", "lag": (0.3, 1.5), "calibrate_first": cal}
            continue
        items = []
        if base == "real-closed":
            for valve in ("process", "utility"):
                for cause in PAPER_CAUSES:
                    items.append(("linear", (0.3, 1.5), True, valve, cause, 0.0))
        elif base == "real-stiction":
            for valve in ("process", "utility"):
                for loop in (False, True):
                    items.append(("linear", (0.3, 1.5), loop, valve, "stiction",
                                  float(rng.uniform(120.0, 240.0)) if loop == (valve == "utility")
                                  else 0.0))
        elif base == "real-char":
            for char in ("equal_percentage", "quick_opening"):
                for i, cause in enumerate(PAPER_CAUSES):
                    items.append((char, (0.3, 1.5), False, ("process", "utility")[(seed + i) % 2],
                                  cause, 0.0))
        elif base == "real-lag":
            for i, cause in enumerate(PAPER_CAUSES):
                items.append(("linear", (1.0, 5.0), False, ("process", "utility")[(seed + i) % 2],
                              cause, 0.0))
        for n, (char, lag, loop, valve, cause, ramp) in enumerate(items):
            ps = 9500 + 100 * STRATA.index(base) + 20 * seed + n
            plant = true_plant(ps, char, lag)
            t0 = float(rng.uniform(290.0, 310.0))
            f = _stiction(rng, plant, valve, t0, ramp) if cause == "stiction" else \
                draw_fault(rng, valve, cause, t0, plant)
            extra = loop_fields(rng, plant, FAULTY_S) if loop else {"excitation": "steps"}
            scen = Scenario(duration=FAULTY_S, faults=(f,), **common, **extra)
            label = f"{stratum}/{char}/{'closed' if loop else 'open'}/{valve}/{cause}/{seed}"
            yield stratum, label, scen, {"real": ps, "char": char, "lag": lag,
                                         "calibrate_first": cal}


def true_inputs(scen: Scenario, opts: dict):
    """(true plant, true inlet temperatures (n, 2) [degC], their wander amplitude [degC]) of
    a real-family item: what the simulator runs on, rebuilt from the item alone."""
    plant = true_plant(opts["real"], opts["char"], opts["lag"])
    n = int(round(scen.duration * scen.rate)) + 1
    rng = np.random.default_rng(opts["real"])
    amp = float(rng.uniform(0.0, 0.3))
    inlet = wandering_inlet(n, 1.0 / scen.rate, plant.process.Tpi, plant.process.Tui, amp, 900.0,
                            rng)
    return plant, inlet, amp


def fault_free_twin(sim, opts: dict):
    """The simulation of ``sim``'s plant without its faults, driven open loop by ``sim``'s
    logged commands (same inlets, same noise draws): its sensor temperatures are what a
    healthy valve would have shown for the commands the log holds, so ``sim``'s minus the
    twin's is the fault's signature as an input-output diagnosis sees it (in closed loop
    the controller's compensation is in the commands, not subtracted)."""
    scen = dataclasses.replace(sim.scenario, faults=(), controller="none", setpoint=(),
                               kp=None, ti=None, operator_steps=())
    plant, inlet, _ = true_inputs(sim.scenario, opts)
    commands = sim.log[["pc1", "pc2"]].to_numpy(dtype=float)
    return simulate(scen, plant, commands=commands, inlet=inlet)


def simulate_case(scen: Scenario, opts: dict, export=None):
    """(simulation, plant to diagnose with or None for the declared one + self-calibration,
    declared plant) of a real-family item.

    ``export``: optional ``f(simulation) -> log`` (a DataFrame or path ``calibrate``
    reads) applied to the separate healthy log before calibrating on it, so that a
    family whose logs reach the diagnosis through another path (a historian export)
    calibrates on what that path delivers too; default the simulated log itself.
    """
    plant, inlet, amp = true_inputs(scen, opts)
    sim = simulate(scen, plant, inlet=inlet)
    declared = declared_plant(opts["char"])
    if not opts.get("calibrate_first"):
        return sim, declared, declared
    from rcatool.engine.calibrate import calibrate
    healthy = dataclasses.replace(scen, faults=(), duration=CALIBRATION_S, seed=scen.seed + 50)
    m = int(round(CALIBRATION_S * scen.rate)) + 1
    h_inlet = wandering_inlet(m, 1.0 / scen.rate, plant.process.Tpi, plant.process.Tui, amp,
                              900.0, np.random.default_rng(opts["real"] + 1))
    h_sim = simulate(healthy, plant, inlet=h_inlet)
    cal = calibrate(h_sim.log if export is None else export(h_sim), declared)
    return sim, cal.plant, declared
