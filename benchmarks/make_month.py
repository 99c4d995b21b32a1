"""A long benchmark log (default a month at 10 Hz, 26 M rows) with three injected episodes.

    python benchmarks/make_month.py --days 30 --rate 10 -o /tmp/month/month.parquet
    python benchmarks/make_month.py --days 1 -o /tmp/month/day.parquet     # same structure, short

The record is simulated chunk by chunk (:func:`rcatool.model.simulate.simulate_chunks`)
and written incrementally with ``pyarrow.parquet.ParquetWriter``, one row group
per chunk (``--chunk-rows``, default 1 M rows), so memory stays bounded by the
chunk size; the file is written under a temporary name in the target directory
and renamed into place when complete. Columns: ``time`` [s], ``Tp``, ``Tu``
[degC], ``pc1``, ``pc2`` [Pa], all float64. Commands: steps of +-5-10 % of
nominal every 20 s on both valves (as ``rcatool simulate --excitation steps``),
so the causes can be isolated; white measurement noise (``--noise``, degC). The
commands change at sample times (the simulator is the controller's clock), which
``--command-timing auto`` reads from the baseline of a record slower than 2 Hz
(``rcatool.diagnosis.command_timing``); ``held`` says so outright.

Episodes, at fractions of the duration D (so ``--days 1`` is a scaled copy):

1. process valve, pressure_drop -20 kPa, abrupt at 0.10 D, repaired at 0.20 D
   (a second fault of +20 kPa; the simulator sums active faults);
2. utility valve, pneumatic_leak -150 kPa (2x the scorecard's 5-10 % of the
   nominal command), incipient: a linear ramp from 0.35 D lasting 0.10 D, then
   held to the end;
3. process valve, spring_stiffness -1800 N/m (-30 %, the scorecard's 20-40 %),
   abrupt at 0.75 D, active to the end.

Beside the log, ``F.truth.json``: days, rate_hz, rows, noise, seed, the
episodes (valve, cause, parameter, unit, onset_s, end_s or null, change,
ramp_s, kind) and the raw FaultSpec dicts. At the end it prints rows/s and the
peak RSS (``resource.getrusage``).
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from rcatool.atomic import atomic_path, atomic_write_text
from rcatool.model.faults import CAUSES
from rcatool.model.plant import load_plant
from rcatool.model.simulate import FaultSpec, Scenario, simulate_chunks, truth_paths

COLUMNS = ("time", "Tp", "Tu", "pc1", "pc2")
SCHEMA = pa.schema([(c, pa.float64()) for c in COLUMNS])


def episodes(duration: float) -> tuple[list[dict], list[FaultSpec]]:
    """The three episodes of a record of ``duration`` [s]: (episode dicts, FaultSpecs).

    Onsets are fractions of the duration rounded to whole seconds; ``end_s`` is
    the repair time, or None for a fault still active at the end of the record.
    """
    def at(frac):
        return float(round(frac * duration))
    eps = [  # valve, cause, onset, end, change [SI], ramp [s]
        ("process", "pressure_drop", at(0.10), at(0.20), -20e3, 0.0),
        ("utility", "pneumatic_leak", at(0.35), None, -150e3, at(0.45) - at(0.35)),
        ("process", "spring_stiffness", at(0.75), None, -1800.0, 0.0),
    ]
    out, faults = [], []
    for valve, cause, onset, end, change, ramp in eps:
        c = CAUSES[cause]
        out.append({"valve": valve, "cause": cause, "parameter": c.parameter, "unit": c.unit,
                    "onset_s": onset, "end_s": end, "change": change, "ramp_s": ramp,
                    "kind": "incipient" if ramp > 0 else "abrupt"})
        faults.append(FaultSpec(valve, cause, onset, change, ramp))
        if end is not None:  # the repair: the opposite change (faults add up)
            faults.append(FaultSpec(valve, cause, end, -change, ramp))
    return out, faults


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--days", type=float, default=30.0, help="record length [days]")
    ap.add_argument("--rate", type=float, default=10.0, help="sample rate [Hz]")
    ap.add_argument("-o", "--output", type=Path, required=True, help="log file (.parquet)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--noise", type=float, default=0.02, help="white noise std [degC]")
    ap.add_argument("--plant", type=Path, default=None,
                    help="plant file (.toml) to simulate, e.g. with healthy dry friction "
                         "(default the nominal pilot)")
    ap.add_argument("--chunk-rows", type=int, default=1_000_000,
                    help="rows per simulated chunk = per Parquet row group")
    args = ap.parse_args(argv)
    if not args.output.name.endswith(".parquet"):
        ap.error("--output must be a .parquet file")
    duration = args.days * 86400.0
    eps, faults = episodes(duration)
    scen = Scenario(name="month", duration=duration, rate=args.rate, noise=args.noise,
                    excitation="steps", faults=tuple(faults), seed=args.seed)
    n = int(round(duration * args.rate)) + 1
    t_start = time.perf_counter()
    rows = 0
    with atomic_path(args.output) as tmp:
        with pq.ParquetWriter(tmp, SCHEMA) as writer:
            for log, _ in simulate_chunks(scen, load_plant(args.plant) if args.plant else None,
                                          chunk_rows=args.chunk_rows):
                writer.write_table(pa.Table.from_pandas(log[list(COLUMNS)], schema=SCHEMA,
                                                        preserve_index=False),
                                   row_group_size=len(log))
                rows += len(log)
                el = time.perf_counter() - t_start
                print(f"{rows}/{n} rows  {rows / el:,.0f} rows/s  eta {(n - rows) * el / rows:,.0f} s",
                      file=sys.stderr, flush=True)
    elapsed = time.perf_counter() - t_start
    truth = {"days": args.days, "rate_hz": args.rate, "rows": rows, "noise": args.noise,
             "noise_kind": "white", "seed": args.seed, "excitation": "steps",
             "excitation_amp": scen.excitation_amp, "excitation_period_s": scen.period,
             "log_file": args.output.name, "plant_file": str(args.plant) if args.plant else None,
             "episodes": eps, "faults": [f.to_dict() for f in faults]}
    jpath = truth_paths(args.output)[0]
    atomic_write_text(jpath, json.dumps(truth, indent=2) + "\n")
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux
    print(f"wrote {args.output} ({rows} rows, {args.output.stat().st_size / 2**20:.0f} MiB) "
          f"and {jpath}")
    print(f"{elapsed:.1f} s, {rows / elapsed:,.0f} rows/s ({rows / args.rate / elapsed:,.0f}x real "
          f"time), peak RSS {peak_mb:.0f} MiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
