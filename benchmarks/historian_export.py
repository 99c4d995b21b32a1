"""Historian exports of simulated logs: what a plant's archive hands over, not the 10-Hz log.

    python benchmarks/historian_export.py --out DIR --layout wide --period 1 --deviation 0.02 \\
        --seed 0 [--faulty pneumatic_leak utility] [--closed-loop] [--format parquet|csv]

A plant historian (OSIsoft PI and its peers) scans each tag (here at the
simulator's 10 Hz), keeps only the points its swinging door archives
(``rcatool.signal.compression.swinging_door``; Bristol 1990) with a deviation
per tag, and exports either

* ``wide``: the archived points interpolated onto a regular grid of ``--period``
  seconds (1, 5 or 10 s typical), linear for the temperatures and previous-value
  hold for the commands (PI "step" tags), in the canonical wide layout
  ``time, Tp, Tu, pc1, pc2``; or
* ``long``: the archived points themselves at their irregular times, in the long
  historian layout ``tag, time, value, quality`` (tags ``Tp``, ``Tu``, ``pc1``,
  ``pc2``, quality ``Good``), which ``rcatool diagnose`` reads (and today
  resamples onto a uniform grid).

Deviations: ``--deviation`` [degC] for both temperatures (0.01-0.05 degC
typical, model notes sec. 7), ``--command-deviation`` [% of the valve's
command span pc_max - pc_min] for pc1, pc2 (default 0.2 %). The plant is the
``real`` family's (``benchmarks/real_family.py``: off its data sheet, healthy dry
friction, unlogged wandering inlets; ``--closed-loop``: PI on Tp with set-point
steps and operator moves of pc1). Each export is written with its ground truth
beside it, as ``rcatool simulate`` does (``F.truth.json``, with a ``historian``
block: layout, period, deviations, archived points per tag; ``F.truth.parquet``,
the 10-Hz truth).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from pathlib import Path

import numpy as np
import pandas as pd

# export with this checkout's package, not an installed copy of another version
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from rcatool.model.faults import CAUSE_IDS  # noqa: E402
from rcatool.model.simulate import Scenario, write_simulation  # noqa: E402
from rcatool.signal.compression import interpolated_export, swinging_door  # noqa: E402

import real_family  # noqa: E402  (benchmarks/ is on the path when this script runs)

TEMPERATURES = ("Tp", "Tu")
COMMANDS = ("pc1", "pc2")
#: Command compression deviation [% of the valve's span pc_max - pc_min].
COMMAND_DEVIATION_PCT = 0.2


@dataclasses.dataclass(frozen=True)
class Historian:
    """How the archive compresses and exports: ``layout`` ``wide`` | ``long``, grid
    ``period_s`` [s] (wide only), temperature ``deviation`` [degC], command deviation
    ``command_pct`` [% of span], ``strict`` door (``swinging_door``)."""

    layout: str = "wide"
    period_s: float = 1.0
    deviation: float = 0.02
    command_pct: float = COMMAND_DEVIATION_PCT
    strict: bool = True

    def __post_init__(self):
        if self.layout not in ("wide", "long"):
            raise ValueError(f"layout {self.layout!r}: expected 'wide' or 'long'")
        if not self.period_s > 0 or not self.deviation >= 0 or not self.command_pct >= 0:
            raise ValueError("period_s must be > 0 s and the deviations >= 0")


def archive(log: pd.DataFrame, plant, hist: Historian) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per tag, the archived (time [s], value) points of a canonical 10-Hz log."""
    t = log["time"].to_numpy(dtype=float)
    out = {}
    for tag in TEMPERATURES + COMMANDS:
        y = log[tag].to_numpy(dtype=float)
        if tag in COMMANDS:
            v = plant.valves[COMMANDS.index(tag)]
            dev = hist.command_pct / 100.0 * (v.pc_max - v.pc_min)
        else:
            dev = hist.deviation
        k = swinging_door(t, y, dev, strict=hist.strict)
        out[tag] = (t[k], y[k])
    return out


def export_frame(points: dict, hist: Historian, duration: float) -> pd.DataFrame:
    """The exported table of archived ``points`` (see the module doc for the layouts)."""
    if hist.layout == "long":
        parts = [pd.DataFrame({"tag": tag, "time": tt, "value": yy, "quality": "Good"})
                 for tag, (tt, yy) in points.items()]
        return pd.concat(parts, ignore_index=True).sort_values(["time", "tag"], kind="stable") \
            .reset_index(drop=True)
    grid = np.arange(0.0, duration + 1e-9, hist.period_s)
    cols = {"time": grid}
    for tag, (tt, yy) in points.items():
        cols[tag] = interpolated_export(tt, yy, grid, hold=tag in COMMANDS)
    return pd.DataFrame(cols)


def export_simulation(sim, hist: Historian, plant=None) -> pd.DataFrame:
    """The historian export of a simulation's log (``plant`` gives the command spans;
    default the simulated plant)."""
    return export_frame(archive(sim.log, plant or sim.plant, hist), hist, sim.scenario.duration)


def write_export(sim, hist: Historian, path: str | Path, plant=None) -> list[Path]:
    """Write the export of ``sim`` to ``path`` (.parquet, .csv, .csv.gz) and its truth
    beside it (``rcatool simulate``'s files, plus a ``historian`` block in the JSON)."""
    points = archive(sim.log, plant or sim.plant, hist)
    frame = export_frame(points, hist, sim.scenario.duration)
    meta = dict(sim.meta, historian={
        **dataclasses.asdict(hist), "scan_s": 1.0 / sim.scenario.rate,
        "door": "strict" if hist.strict else "textbook",
        "archived_points": {tag: int(tt.size) for tag, (tt, _) in points.items()},
        "reference": "Bristol (1990), Swinging door trending: adaptive trend recording?, ISA"})
    return write_simulation(dataclasses.replace(sim, log=frame, meta=meta), path)


#: Period of the open-loop step tests [s]. Not a divisor of any export period: a plant's
#: moves keep no time with the historian's export grid, and with the simulator's default
#: 20 s (first steps at 5 and 15 s) every move of a 1-s or 5-s export fell on a grid time,
#: where a held command is exact by construction and no real export is.
OPEN_LOOP_PERIOD_S = 20.37


def historian_case(seed: int, duration: float, *, closed_loop: bool, noise: float = 0.02,
                   fault: tuple[str, str] | None = None, draw_fault=None,
                   calibrate_first: bool = False, plant_seed: int | None = None):
    """(scenario, options) of one log on a ``real``-family plant (``real_family.simulate_case``
    options, so a scorecard item can rebuild it): ``fault`` = (cause, valve) drawn by
    ``draw_fault(rng, valve, cause, t0, plant)`` (the scorecard's) at 290-310 s."""
    rng = np.random.default_rng(seed)
    opts = {"real": 20000 + seed if plant_seed is None else plant_seed, "char": "linear",
            "lag": (0.3, 1.5), "calibrate_first": calibrate_first}
    plant = real_family.true_plant(opts["real"], opts["char"], opts["lag"])
    extra = real_family.loop_fields(rng, plant, duration) if closed_loop else \
        {"excitation": "steps", "excitation_period": OPEN_LOOP_PERIOD_S}
    faults = ()
    if fault is not None:
        cause, valve = fault
        faults = (draw_fault(rng, valve, cause, float(rng.uniform(290.0, 310.0)), plant),)
    scen = Scenario(name="historian", duration=duration, noise=noise, resolution=0.01, seed=seed,
                    faults=faults, **extra)
    return scen, opts


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True, help="output directory")
    ap.add_argument("--layout", choices=("wide", "long"), default="wide")
    ap.add_argument("--period", type=float, default=1.0, help="wide export grid [s]")
    ap.add_argument("--deviation", type=float, default=0.02, help="temperature deviation [degC]")
    ap.add_argument("--command-deviation", type=float, default=COMMAND_DEVIATION_PCT,
                    help="command deviation [%% of the command span]")
    ap.add_argument("--door", choices=("strict", "textbook"), default="strict",
                    help="strict: interpolation within the deviation; textbook: PI's test "
                         "(within twice the deviation)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--duration", type=float, default=600.0, help="log length [s]")
    ap.add_argument("--noise", type=float, default=0.02, help="temperature noise std [degC]")
    ap.add_argument("--closed-loop", action="store_true")
    ap.add_argument("--faulty", nargs=2, metavar=("CAUSE", "VALVE"), default=None,
                    help=f"inject a moderate fault at ~300 s; CAUSE in {', '.join(CAUSE_IDS)}, "
                         "VALVE process|utility")
    ap.add_argument("--format", choices=("parquet", "csv"), default="parquet")
    args = ap.parse_args(argv)
    hist = Historian(args.layout, args.period, args.deviation, args.command_deviation,
                     args.door == "strict")
    if args.faulty and (args.faulty[0] not in CAUSE_IDS
                        or args.faulty[1] not in ("process", "utility")):
        ap.error(f"--faulty {' '.join(args.faulty)}: unknown cause or valve")
    from scorecard import draw_fault  # the scorecard's moderate faults (imports this family)
    scen, opts = historian_case(args.seed, args.duration, closed_loop=args.closed_loop,
                                noise=args.noise, fault=tuple(args.faulty) if args.faulty else None,
                                draw_fault=draw_fault)
    sim, _, declared = real_family.simulate_case(scen, opts)
    kind = f"{args.faulty[1]}-{args.faulty[0]}" if args.faulty else "healthy"
    period = f"{args.period:g}s" if args.layout == "wide" else "long"
    name = f"hist-{period}-{kind}-{args.seed}.{args.format}"
    paths = write_export(sim, hist, Path(args.out) / name, declared)
    print(f"wrote {paths[0]}; truth: {paths[1]}, {paths[2]}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
