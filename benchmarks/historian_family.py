"""The scorecard's ``hist`` family: the ``real`` plants, seen through a plant historian.

Every log is simulated at 10 Hz on a ``real``-family plant (``benchmarks/real_family.py``:
off its data sheet, healthy dry friction, unlogged wandering inlets, sensor lag
0.3-1.5 s, 0.01 degC resolution, temperature noise 0.01-0.03 degC), then passed
through a historian (``benchmarks/historian_export.py``): a strict swinging door
per tag (``rcatool.signal.compression``; temperatures 0.01-0.05 degC drawn per
log, commands 0.2 % of the valve's span) and exported as

* ``hist-1s``, ``hist-5s``, ``hist-10s``: the archived points interpolated onto a
  1-, 5- or 10-s grid (linear temperatures, held commands), wide layout;
* ``hist-long``: the archived points themselves (long layout, irregular times),
  which the reader resamples onto a uniform grid.

Each stratum holds, per seed, one 30-min healthy log (closed loop on even
seed + stratum index, else open-loop steps) and each cause on each valve (600 s,
onset 290-310 s, the scorecard's moderate sizes), closed loop for every other
cause, alternating with the seed, else open-loop steps. ``-cal``: the same logs,
diagnosed after ``rcatool.engine.calibrate`` on a separate 30-minute healthy
export of the same plant (``real_family.simulate_case``'s mechanism, fed the
export).
"""

from __future__ import annotations

import math

import numpy as np

import historian_export as hx
import real_family
from real_family import PAPER_CAUSES

#: Stratum -> (layout, export period [s]).
STRATA = {"hist-1s": ("wide", 1.0), "hist-5s": ("wide", 5.0), "hist-10s": ("wide", 10.0),
          "hist-long": ("long", 1.0)}
HEALTHY_S = 1800.0
FAULTY_S = 600.0
#: Temperature compression deviation [degC] and noise [degC] drawn per log.
DEVIATION = (0.01, 0.05)
NOISE = (0.01, 0.03)


def cases(stratum: str, seeds: int, draw_fault):
    """Yield (stratum, label, scenario, options) items of a ``hist`` stratum."""
    base = stratum[:-4] if stratum.endswith("-cal") else stratum
    cal = stratum.endswith("-cal")
    layout, period = STRATA[base]
    index = list(STRATA).index(base)
    for seed in range(seeds):
        rng = np.random.default_rng(30000 + 97 * index + seed)
        runs = [(None, (seed + index) % 2 == 0, HEALTHY_S)]
        runs += [((cause, valve), (i + seed) % 2 == 1, FAULTY_S)
                 for i, cause in enumerate(PAPER_CAUSES) for valve in ("process", "utility")]
        for n, (fault, closed, duration) in enumerate(runs):
            hist = {"layout": layout, "period_s": period,
                    "deviation": float(rng.uniform(*DEVIATION))}
            scen, opts = hx.historian_case(
                1000 * seed + 10 * index + n, duration, closed_loop=closed,
                noise=float(rng.uniform(*NOISE)), fault=fault, draw_fault=draw_fault,
                calibrate_first=cal, plant_seed=40000 + 1000 * index + 50 * seed + n)
            what = "healthy" if fault is None else f"{fault[1]}/{fault[0]}"
            label = (f"{stratum}/{what}/{'closed' if closed else 'open'}/"
                     f"dev{hist['deviation']:.3f}/{seed}")
            yield stratum, label, scen, {**opts, "historian": hist}


def simulate_case(scen, opts: dict):
    """(10-Hz simulation, plant to diagnose with, exported log to diagnose) of a hist item;
    with ``calibrate_first`` the plant is calibrated on an export of a separate healthy log."""
    hist = hx.Historian(**opts["historian"])
    declared = real_family.declared_plant(opts["char"])

    def export(sim):
        return hx.export_simulation(sim, hist, declared)

    sim, plant_used, _ = real_family.simulate_case(scen, opts, export=export)
    return sim, plant_used, export(sim)


#: The two-sided compression bound, in deviations: an export of a healthy log lies within
#: d of its raw samples and an export of a faulty one within d of its own, so the two can
#: show the same points wherever the fault moves a reading by at most 2 d.
OVERLAP_DEVIATIONS = 2.0


def export_detectable(sim, opts: dict, onset_s: float) -> tuple[bool, float]:
    """(whether the export leaves the fault of ``sim`` detectable, its signature [degC]).

    The signature is the largest change the fault makes to a noise-free sensor reading
    (Tp or Tu) after ``onset_s``, against the fault-free twin driven by the same logged
    commands (``real_family.fault_free_twin``), at the times the export samples: the
    export grid of a wide stratum, every scan of the archived points of ``hist-long``.
    Under the bounded compression error |e| <= d of a strict swinging door the healthy
    and the faulty log can give identical exports when the signature stays within
    OVERLAP_DEVIATIONS d at every exported time: no diagnosis that never false-alarms on
    compression error can detect such a fault, whatever it does. A sample period
    coarser than a transient drops the transient from the signature the same way."""
    twin = real_family.fault_free_twin(sim, opts)
    hist = opts["historian"]
    t = sim.truth["time"].to_numpy()
    step = 1 if hist["layout"] == "long" else max(1, int(round(hist["period_s"] * sim.scenario.rate)))
    grid = np.zeros(t.size, dtype=bool)
    grid[::step] = True
    grid &= t >= onset_s
    sig = 0.0
    for tag in ("Tp_sensor", "Tu_sensor"):
        d = sim.truth[tag].to_numpy()[grid] - twin.truth[tag].to_numpy()[grid]
        if d.size:
            sig = max(sig, float(np.max(np.abs(d))))
    return sig > OVERLAP_DEVIATIONS * hist["deviation"] and math.isfinite(sig), sig
