"""What a slow log's output-error residual is made of, on the true plant.

    python benchmarks/timing_budget.py                 # seeds 0-2, periods 1, 5, 10 s
    python benchmarks/timing_budget.py --seeds 1 --periods 5

A healthy 30-min log of a ``real``-family plant (``benchmarks/real_family.py``; dry
friction, sensor lag 0.3-1.5 s, inlets wandering but logged here, so that no inlet
is unknown) is simulated at 10 Hz under open-loop steps and in closed loop, and read
every ``period`` seconds as an export does (each command the last value at or before
the sample). The whole plant is replayed from commands on the 10-Hz grid with the true
constants (:func:`rcatool.model.simulate.simulate_readings`, the calibration's model),
and its residual at the export's samples measured [K, rms over both readings, start-up
left out]:

* ``noise``: replayed from the 10-Hz commands (the sensor noise alone);
* ``ramp``: from the exported commands, each in a straight line between samples (the
  path ``--command-timing ramp`` takes), the moves' unknown times included;
* ``timed``: the same after each move's time within its period is estimated from the
  readings: a nuisance per move, ``f`` uniform on [0, 1], linearised about the period's
  middle by replays with the move a step at ``f = 0.4`` and ``0.6``, ridge regression
  with the uniform's variance 1/12 and the noise's (what a diagnosis estimating them
  could reach; the rms counts the ridge's effective parameters off the samples);
* ``chain``: the detection chain's raw ``e_T`` on the export (``rcatool.diagnose``,
  true plant, ramped commands: one fluid replayed, the other's reading an input taken
  in a straight line within each period), rms over the record.

``ramp`` over ``noise`` is what the sample period costs, ``timed`` what estimating the
moves' times would recover, and ``chain`` against ``ramp`` what the other fluid's
unknown path within a period adds to a single-fluid replay.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

import real_family

from rcatool.model.simulate import Scenario, simulate, simulate_readings, wandering_inlet

DURATION_S = 1800.0
BURN_S = 20.0
#: Sub-steps of a 10-Hz replay (the simulator's 20 ms).
SUBSTEPS = 5


def _healthy(seed: int, closed: bool):
    """(true plant, 10-Hz simulation, its log with the true inlets as Tpi/Tui columns)."""
    plant = real_family.true_plant(7000 + seed, "linear", (0.3, 1.5))
    rng = np.random.default_rng(7100 + seed)
    extra = real_family.loop_fields(rng, plant, DURATION_S) if closed else {"excitation": "steps"}
    scen = Scenario(duration=DURATION_S, noise=0.02, seed=seed, **extra)
    n = int(round(DURATION_S * scen.rate)) + 1
    inlet = wandering_inlet(n, 1.0 / scen.rate, plant.process.Tpi, plant.process.Tui, 0.2, 900.0,
                            rng)
    sim = simulate(scen, plant, inlet=inlet)
    log = sim.log.copy()
    log["Tpi"], log["Tui"] = inlet[:, 0], inlet[:, 1]
    return plant, sim, log


def _rms(r: np.ndarray) -> float:
    r = r[np.isfinite(r)]
    return float(np.sqrt(np.mean(r * r))) if r.size else float("nan")


def budget(seed: int, period: float, closed: bool) -> dict:
    """The residual budget of one healthy log read every ``period`` [s]: ``noise``,
    ``ramp``, ``timed``, ``chain`` (rms [K], module doc) and ``moves`` (the export's
    command moves)."""
    plant, sim, log = _healthy(seed, closed)
    tr = sim.truth
    state = np.array([tr["X1"].iloc[0], 0.0, tr["X2"].iloc[0], 0.0, tr["Tp_true"].iloc[0],
                      tr["Tu_true"].iloc[0], tr["Tp_sensor"].iloc[0], tr["Tu_sensor"].iloc[0]])
    inlet = log[["Tpi", "Tui"]].to_numpy()
    pc10 = log[["pc1", "pc2"]].to_numpy(dtype=float)
    n = len(log)
    step = int(round(period * 10))
    idx = np.arange(0, n, step)
    burn = int(round(BURN_S / period))
    meas = log[["Tp", "Tu"]].to_numpy()[idx]

    def replay(pc_fine):
        return simulate_readings(plant, pc_fine, inlet, 0.1, SUBSTEPS, state)[idx]

    out = {"noise": _rms((meas - replay(pc10))[burn:])}
    pc_s = pc10[idx]
    t = np.arange(n) * 0.1
    ramp = np.column_stack([np.interp(t, t[idx], pc_s[:, j]) for j in range(2)])
    out["ramp"] = _rms((meas - replay(ramp))[burn:])
    # each move a step at f of its period on the 10-Hz grid; f estimated per move
    moves = [k for k in range(1, len(idx)) if np.any(pc_s[k] != pc_s[k - 1])]

    def path(f):
        pc = np.repeat(pc_s, step, axis=0)[:n].copy()
        for k, fk in zip(moves, f):
            a = idx[k - 1]
            c = a + int(round(fk * step))
            pc[a + 1:idx[k] + 1] = pc_s[k - 1]
            pc[c + 1:idx[k] + 1] = pc_s[k]
        return pc

    f0 = np.full(len(moves), 0.5)
    r = meas - replay(path(f0))
    G = np.empty((len(idx), 2, len(moves)))
    for i in range(len(moves)):
        hi, lo = f0.copy(), f0.copy()
        hi[i], lo[i] = 0.6, 0.4
        G[:, :, i] = (replay(path(hi)) - replay(path(lo))) / 0.2
    s2 = max(out["noise"], 1e-4) ** 2
    A = G[burn:].reshape(-1, len(moves))
    b = r[burn:].reshape(-1)
    lam = 12.0 * s2
    f = np.linalg.solve(A.T @ A + lam * np.eye(len(moves)), A.T @ b)
    # rms with the ridge's effective parameters taken off the samples (an unbiased
    # variance: with one parameter per move, a 10-s export has ~1 per sample and fluid)
    e = np.linalg.eigvalsh(A.T @ A)
    dof = float(np.sum(e / (e + lam)))
    res = (r - np.einsum("nji,i->nj", G, f))[burn:]
    m = np.count_nonzero(np.isfinite(res))
    out["timed"] = _rms(res) * np.sqrt(m / max(m - dof, 1.0))
    out["moves"] = len(moves)
    out["chain"] = _chain_rms(log.drop(columns=["Tpi", "Tui"]).iloc[idx].reset_index(drop=True)
                              .assign(Tpi=inlet[idx, 0], Tui=inlet[idx, 1]), plant)
    return out


def _chain_rms(exp, plant) -> float:
    """Rms [K] of the detection chain's raw e_T (each valve's about its median) on the
    export ``exp`` diagnosed with ``plant``, ramped commands and no self-calibration."""
    import rcatool.engine.api as api
    from rcatool.diagnosis.settings import DiagnoseSettings
    engines = []

    class Recording(api.Engine):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            engines.append(self)

    old = api.Engine
    api.Engine = Recording
    try:
        api.diagnose(exp, plant, settings=DiagnoseSettings(command_timing="ramp", calibrate=False))
    finally:
        api.Engine = old
    parts = []
    for ch in engines[-1].channels:
        x = np.asarray(ch.hist.a["eTr:" + ch.name][ch.warm_n:ch.hist.n])
        parts.append(x - np.nanmedian(x))
    return _rms(np.concatenate(parts))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--periods", default="1,5,10")
    a = ap.parse_args(argv)
    print("| period s | loop | moves | noise K | ramp K | timed K | chain K |")
    print("|---|---|---|---|---|---|---|")
    for period in (float(p) for p in a.periods.split(",")):
        for closed in (False, True):
            for seed in range(a.seeds):
                b = budget(seed, period, closed)
                print(f"| {period:g} | {'closed' if closed else 'open'} | {b['moves']} | "
                      f"{b['noise']:.3f} | {b['ramp']:.3f} | {b['timed']:.3f} | "
                      f"{b['chain']:.3f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
