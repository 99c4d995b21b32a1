"""Diagnosis scorecard: the accuracy matrix of the diagnosis issue over many seeds.

    python benchmarks/scorecard.py --seeds 10 -j 2          # full table (minutes)
    python benchmarks/scorecard.py --seeds 2 --quick        # smoke run

Every log is simulated here (ground truth known), diagnosed with default
settings, and scored:

* detection rate (faulty valve detected after its onset), false alarms per
  hour of log (any valve flagged faulty without a fault, or flagged before
  its onset), median detection delay [s] (from the onset; for stem friction
  from the first command change after the onset), top-1 accuracy (root cause
  = truth), candidate-set accuracy (truth in cause + ambiguous_with), median
  and 95th-percentile size error [% of the true change], and how often the true
  size lies within 2 standard deviations of the estimate (the reported
  ``change_std``; about 95 % when the uncertainty is honest).

Strata: ``case-a`` (noise-free), ``case-b`` (AR(2) 0.05 degC), ``healthy``
(30 min, noise 0-0.1 degC white/AR(2), every excitation), ``moving`` (each
cause on each valve, steps/PRBS +-10 %, noise 0.02-0.05 degC, moderate
sizes), ``constant`` (constant commands, friction excluded), ``incipient``
(linear ramps; detected before the ramp ends counts as detected), and on
mismatched plants (hA, Cv -5..+5 %, inlets -0.5..+0.5 degC wandering up to
0.3 degC, sensor lag 0.3-1.5 s, 0.01 degC resolution): ``mismatch-healthy``
(10-60 min healthy logs, constant/steps/PRBS, diagnosed with the nominal
plant; ``-self`` and ``-cal`` the same logs self-calibrated and with a
calibrated plant, as below), ``mismatch-self`` (the
``moving`` faults, diagnosed with ``--self-calibrate`` on the log's own baseline)
and ``mismatch-cal`` (the same faults, diagnosed with a plant calibrated by
``rcatool.engine.calibrate`` on a separate healthy 15-minute log of the same plant).
The ``real-*`` strata (closed loop, dry friction, stiction, valve characteristics,
thermowell lags; each also ``-cal``) are described in ``benchmarks/real_family.py``,
the ``hist-*`` strata (the same plants through a historian's swinging-door
compression and export: ``hist-1s``, ``hist-5s``, ``hist-10s``, ``hist-long``; each
also ``-cal``) in ``benchmarks/historian_family.py``. The scores of every log are
taken against the 10-Hz truth (onsets, command moves), whatever the log diagnosed.
A ``hist`` stratum's detection leaves out the faults its export cannot show (each
listed below the table: ``historian_family.export_detectable``, a fault that moves no
exported reading by more than two compression deviations); they still count in
"missed reported healthy".
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

# score this checkout's package, not an installed copy of another version
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from rcatool.engine.api import diagnose  # noqa: E402
from rcatool.model.simulate import FaultSpec, Scenario, scenario_preset, simulate  # noqa: E402

import historian_family  # noqa: E402  (benchmarks/ is on the path when this script runs)
import real_family  # noqa: E402
from real_family import PAPER_CAUSES  # noqa: E402

NOISE_KINDS = ("white", "ar2")
EXCITATIONS = ("constant", "steps", "prbs", "sine")


def draw_fault(rng, valve: str, cause: str, t0: float, plant=None) -> FaultSpec:
    """A moderate fault of the diagnosis matrix: dP, k +-20-40 %, leak +-5-10 % pc, mu x2-x3."""
    from rcatool.model.plant import default_plant
    v = (plant or default_plant()).valve(valve)
    sign = rng.choice([-1.0, 1.0])
    if cause == "pressure_drop":
        change = sign * rng.uniform(0.2, 0.4) * v.dP
    elif cause == "spring_stiffness":
        change = sign * rng.uniform(0.2, 0.4) * v.k
    elif cause == "pneumatic_leak":
        change = sign * rng.uniform(0.05, 0.10) * v.pc_nominal
    else:
        change = rng.uniform(1.0, 2.0) * v.mu
    return FaultSpec(valve, cause, t0, float(change))


def cases(stratum: str, seeds: int, quick: bool):
    """Yield (stratum, label, scenario[, options]) items."""
    if stratum.startswith("real-"):
        yield from real_family.cases(stratum, seeds, draw_fault)
        return
    if stratum.startswith("hist-"):
        yield from historian_family.cases(stratum, seeds, draw_fault)
        return
    for seed in range(seeds):
        rng = np.random.default_rng(1000 + seed)
        if stratum.startswith("mismatch-healthy"):
            for ex in ("constant", "steps", "prbs"):
                dur = float(rng.choice([600.0, 1800.0, 3600.0])) if not quick else 600.0
                yield stratum, f"{stratum}/{ex}/{seed}", Scenario(
                    name="mismatch", duration=dur, noise=float(rng.uniform(0.02, 0.05)),
                    excitation=ex, resolution=0.01, seed=seed), \
                    {"mismatch": 7000 + seed, "calibrate_first": stratum.endswith("-cal")}
        elif stratum in ("mismatch-self", "mismatch-cal"):
            for valve in ("process", "utility"):
                for cause in PAPER_CAUSES:
                    ex = ("steps", "prbs")[seed % 2]
                    f = draw_fault(rng, valve, cause, float(rng.uniform(290, 310)))
                    yield stratum, f"{stratum}/{valve}/{cause}/{ex}/{seed}", Scenario(
                        name="mismatch", duration=600.0, noise=float(rng.uniform(0.02, 0.05)),
                        excitation=ex, faults=(f,), resolution=0.01, seed=seed), \
                        {"mismatch": 8000 + seed + (100 if valve == "utility" else 0),
                         "calibrate_first": stratum == "mismatch-cal"}
        if stratum == "case-a" and seed == 0:
            yield stratum, "case-a", scenario_preset("case-a")
        elif stratum == "case-b":
            yield stratum, f"case-b/{seed}", scenario_preset("case-b", seed=seed)
        elif stratum == "healthy":
            dur = 300.0 if quick else 1800.0
            for noise in (0.0, 0.02, 0.05, 0.1):
                for kind in NOISE_KINDS:
                    if noise == 0.0 and kind == "ar2":
                        continue
                    for ex in EXCITATIONS:
                        yield stratum, f"healthy/{ex}/{kind}/{noise}/{seed}", Scenario(
                            name="healthy", duration=dur, noise=noise, noise_kind=kind,
                            excitation=ex, seed=seed)
        elif stratum == "moving":
            for valve in ("process", "utility"):
                for cause in PAPER_CAUSES:
                    ex = ("steps", "prbs")[seed % 2]
                    noise = float(rng.uniform(0.02, 0.05))
                    kind = NOISE_KINDS[int(rng.integers(2))]
                    f = draw_fault(rng, valve, cause, float(rng.uniform(140, 160)))
                    yield stratum, f"moving/{valve}/{cause}/{ex}/{seed}", Scenario(
                        name="moving", duration=300.0, noise=noise, noise_kind=kind,
                        excitation=ex, faults=(f,), seed=seed)
        elif stratum == "constant":
            for valve in ("process", "utility"):
                for cause in ("pressure_drop", "pneumatic_leak", "spring_stiffness"):
                    noise = float(rng.uniform(0.02, 0.05))
                    f = draw_fault(rng, valve, cause, float(rng.uniform(100, 120)))
                    yield stratum, f"constant/{valve}/{cause}/{seed}", Scenario(
                        name="constant", duration=240.0, noise=noise, excitation="constant",
                        faults=(f,), seed=seed)
        elif stratum == "incipient":
            for valve in ("process", "utility"):
                for cause in ("pressure_drop", "pneumatic_leak", "spring_stiffness"):
                    noise = float(rng.uniform(0.02, 0.05))
                    f = draw_fault(rng, valve, cause, 100.0)
                    f = dataclasses.replace(f, ramp_s=float(rng.uniform(60, 120)))
                    yield stratum, f"incipient/{valve}/{cause}/{seed}", Scenario(
                        name="incipient", duration=300.0, noise=noise, excitation="steps",
                        faults=(f,), seed=seed)


def first_move_after(pc: np.ndarray, t: np.ndarray, t0: float) -> float:
    """Time of the first command change at or after t0 [s] (friction's visibility)."""
    k = int(np.searchsorted(t, t0))
    d = np.flatnonzero(np.abs(np.diff(pc[k:])) > 0)
    return float(t[k + d[0] + 1]) if d.size else math.inf


def _mismatched(scen, seed):
    """True plant and wandering inlet of a mismatched-plant case."""
    from rcatool.model.simulate import mismatched_plant, wandering_inlet
    plant, _ = mismatched_plant(None, seed)
    rng = np.random.default_rng(seed)
    n = int(round(scen.duration * scen.rate)) + 1
    inlet = wandering_inlet(n, 1.0 / scen.rate, plant.process.Tpi, plant.process.Tui,
                            float(rng.uniform(0.0, 0.3)), 900.0, rng)
    return plant, inlet


#: Diagnosis options of every run (set from the command line; worker processes
#: get them with each item).
OPTIONS = {"self_calibrate": True, "drift_model": "auto"}


def score_one(item):
    stratum, label, scen = item[:3]
    opts = item[3] if len(item) > 3 else {}
    plant_used = None
    log = None
    if "historian" in opts:
        sim, plant_used, log = historian_family.simulate_case(scen, opts)
    elif "real" in opts:
        sim, plant_used, _ = real_family.simulate_case(scen, opts)
    elif "mismatch" in opts:
        true_plant, inlet = _mismatched(scen, opts["mismatch"])
        sim = simulate(scen, true_plant, inlet=inlet)
        if opts.get("calibrate_first"):
            from rcatool.engine.calibrate import calibrate
            healthy = dataclasses.replace(scen, faults=(), duration=900.0, seed=scen.seed + 50)
            h_plant, h_inlet = _mismatched(healthy, opts["mismatch"])
            plant_used = calibrate(simulate(healthy, true_plant, inlet=h_inlet).log).plant
    else:
        sim = simulate(scen)
    t0 = time.perf_counter()
    cal = stratum.endswith("-self") or (OPTIONS["self_calibrate"] and not stratum.endswith("-cal")
                                        and stratum != "mismatch-healthy")
    d = diagnose(sim.log if log is None else log, plant_used, calibrate=cal,
                 drift_model=OPTIONS["drift_model"])
    cpu = time.perf_counter() - t0
    rows = []
    faults = {f.valve: f for f in scen.faults}
    t = sim.log["time"].to_numpy()
    for v in d.valves:
        f = faults.get(v.valve)
        row = {"stratum": stratum, "label": label, "valve": v.valve, "status": v.status,
               "duration_h": scen.duration / 3600.0, "cpu_s": cpu}
        det = v.detection.time_s if v.detection else None
        row["undetermined"] = v.status == "undetermined"
        if f is None:
            row["false_alarm"] = v.status == "faulty"
        else:
            start = f.t0
            if f.cause in ("stem_friction", "stiction"):
                pc = sim.log["pc1" if v.valve == "process" else "pc2"].to_numpy()
                start = first_move_after(pc, t, f.t0)
            if not math.isfinite(start):
                continue  # friction with no command move after onset: invisible by design
            row["false_alarm"] = det is not None and det < f.t0 - 1.0
            if "historian" in opts:
                row["export_detectable"], row["signature_K"] = \
                    historian_family.export_detectable(sim, opts, f.t0)
            deadline = f.t0 + f.ramp_s if f.ramp_s > 0 else math.inf
            row["detected"] = det is not None and det >= f.t0 - 1.0 and det <= deadline
            # the worst error: a fault the tool could see, reported healthy
            row["missed_healthy"] = v.status == "healthy"
            row["delay_s"] = det - start if det is not None else None
            if scen.excitation == "constant" and f.cause == "stem_friction":
                continue
            rc = v.root_cause
            row["top1"] = rc is not None and rc.cause == f.cause
            row["in_set"] = rc is not None and (rc.cause == f.cause or f.cause in rc.ambiguous_with)
            row["confidence"] = rc.confidence if rc else None
            if rc is not None and rc.cause == f.cause:
                row["size_err_pct"] = 100.0 * abs(rc.estimated_change - f.change) / abs(f.change)
                if rc.change_std and np.isfinite(rc.change_std):
                    row["size_within_2sd"] = abs(rc.estimated_change - f.change) <= 2.0 * rc.change_std
        rows.append(row)
    return rows


def _score_with(opts_item):
    opts, item = opts_item
    OPTIONS.update(opts)
    return score_one(item)


def summarise(rows):
    out = []
    order = ["case-a", "case-b", "healthy", "moving", "constant", "incipient",
             "mismatch-healthy", "mismatch-healthy-self", "mismatch-healthy-cal",
             "mismatch-self", "mismatch-cal"] + [
                 s + c for s in (*real_family.STRATA, *historian_family.STRATA)
                 for c in ("", "-cal")]
    strata = sorted({r["stratum"] for r in rows},
                    key=lambda s: order.index(s) if s in order else 99)
    for s in strata:
        rs = [r for r in rows if r["stratum"] == s]
        faulty = [r for r in rs if "detected" in r]
        # detection counts the faults the data could show (historian_family.export_detectable)
        visible = [r for r in faulty if r.get("export_detectable", True)]
        hours = sum(r["duration_h"] for r in rs) / 2.0  # two valves share a log
        fa = sum(bool(r.get("false_alarm")) for r in rs)
        delays = [r["delay_s"] for r in faulty if r.get("detected")]
        top = [r["top1"] for r in faulty if "top1" in r and r.get("detected")]
        inset = [r["in_set"] for r in faulty if "in_set" in r and r.get("detected")]
        sizes = [r["size_err_pct"] for r in faulty if r.get("size_err_pct") is not None]
        covered = [r["size_within_2sd"] for r in faulty if "size_within_2sd" in r]
        out.append({
            "stratum": s, "valve-runs": len(rs),
            "detection": f"{np.mean([r['detected'] for r in visible]):.1%}" if visible else "-",
            "false alarms/h": f"{fa / hours:.2f}" if hours else "-",
            "median delay s": f"{np.median(delays):.2f}" if delays else "-",
            "top-1": f"{np.mean(top):.1%}" if top else "-",
            "in set": f"{np.mean(inset):.1%}" if inset else "-",
            "size err median %": f"{np.median(sizes):.1f}" if sizes else "-",
            "size err p95 %": f"{np.percentile(sizes, 95):.1f}" if sizes else "-",
            "size within 2 sd": f"{np.mean(covered):.0%}" if covered else "-",
            "missed reported healthy": (str(sum(bool(r.get("missed_healthy")) for r in faulty))
                                        if faulty else "-"),
            "undetermined": f"{np.mean([bool(r.get('undetermined')) for r in rs]):.1%}",
        })
    return out


def print_hidden(rows):
    """The faults an export leaves undetectable (left out of its stratum's detection), by
    stratum: how many, which, and whether the tool still saw them."""
    hidden = [r for r in rows if r.get("export_detectable") is False]
    for s in sorted({r["stratum"] for r in hidden}):
        rs = [r for r in hidden if r["stratum"] == s]
        n = sum(1 for r in rows if r["stratum"] == s and "detected" in r)
        print(f"# {s}: {len(rs)} of {n} faults move no exported reading by more than "
              f"{historian_family.OVERLAP_DEVIATIONS:g} compression deviations (not in its "
              f"detection; detected anyway: {sum(r['detected'] for r in rs)}; reported healthy: "
              f"{sum(bool(r.get('missed_healthy')) for r in rs)}):")
        for r in rs:
            print(f"#   {r['label']} {r['valve']}: signature {r['signature_K']:.3f} degC")


def print_table(summary):
    cols = list(summary[0])
    print("| " + " | ".join(cols) + " |")
    print("|" + "|".join("---" for _ in cols) + "|")
    for row in summary:
        print("| " + " | ".join(str(row[c]) for c in cols) + " |")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("-j", "--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--quick", action="store_true", help="5-minute healthy logs instead of 30")
    ap.add_argument("--strata", default="case-a,case-b,healthy,moving,constant,incipient")
    ap.add_argument("--failures", action="store_true", help="list the runs that missed")
    ap.add_argument("--no-self-calibrate", dest="self_calibrate", action="store_false",
                    help="diagnose the exact-plant strata without the default baseline "
                         "self-calibration")
    ap.add_argument("--drift-model", default="auto", choices=("auto", "trend", "level"))
    args = ap.parse_args(argv)
    opts = {"self_calibrate": args.self_calibrate, "drift_model": args.drift_model}
    items = [(opts, it) for s in args.strata.split(",") for it in cases(s, args.seeds, args.quick)]
    t0 = time.time()
    rows = []
    with ProcessPoolExecutor(args.jobs) as ex:
        for r in ex.map(_score_with, items, chunksize=1):
            rows.extend(r)
    wall = time.time() - t0
    print(f"# rcatool scorecard: {len(items)} logs, seeds={args.seeds}, quick={args.quick}, "
          f"self_calibrate={args.self_calibrate}, drift_model={args.drift_model}, "
          f"{wall:.0f} s wall, {sum(r['cpu_s'] for r in rows) / 2:.0f} s diagnosis CPU")
    print_table(summarise(rows))
    print_hidden(rows)
    if args.failures:
        for r in rows:
            bad = r.get("false_alarm") or r.get("undetermined") or \
                  (("detected" in r) and not r["detected"]) or \
                  (("in_set" in r) and not r["in_set"]) or (("top1" in r) and not r["top1"])
            if bad:
                print(r, file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
