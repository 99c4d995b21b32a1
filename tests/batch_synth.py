"""Synthetic batch units (summary rows and unit overviews) with known episodes, for the page tests.

No diagnosis runs: the rows and overviews have the shape
:func:`rcatool.engine.batch.run_unit` gives them, so the overview page can be
tested deterministically and fast, whatever the engine concludes.
"""

from __future__ import annotations

import datetime as dt

from rcatool.engine.batch import SUMMARY_COLUMNS
from rcatool.model.faults import CAUSES

DAY = 86400.0
T0 = dt.datetime(2026, 3, 1, tzinfo=dt.timezone.utc)
#: Nominal value of each cause's parameter [its unit] (the default plant's, rounded).
NOMINAL = {"pressure_drop": 60e3, "pneumatic_leak": 1e6, "spring_stiffness": 6000.0,
           "stem_friction": 1000.0}


def stamp(t0: dt.datetime | None, t_s: float | None) -> str | None:
    if t0 is None or t_s is None:
        return None
    return (t0 + dt.timedelta(seconds=t_s)).isoformat()


def episode(valve: str, cause: str, onset_s: float, change: float, *, end_s: float | None = None,
            std: float = 100.0, trend=None, kind: str = "abrupt", t0=None,
            confidence: float = 0.99) -> dict:
    """A unit overview's episode (as :func:`rcatool.report.batch_data.unit_overview` keeps it)."""
    c = CAUSES[cause]
    return {"valve": valve, "cause": cause, "kind": kind,
            "status": "ended" if end_s is not None else "active",
            "onset_s": onset_s, "onset_at": stamp(t0, onset_s), "end_s": end_s,
            "end_at": stamp(t0, end_s), "estimated_change": change, "change_std": std,
            "relative_change": change / NOMINAL[cause],
            "unit": c.unit, "confidence": confidence, "ambiguous_with": [],
            "trend": trend if trend is not None else [[onset_s + 1.0, change]]}


def unit(uid: str, path: str, *, t0: dt.datetime | None = None, start_s: float = 0.0,
         end_s: float = DAY - 0.1, partitions: str = "", window: int | None = None,
         faulty: dict | None = None, episodes=(), warnings=(), error: str = "",
         error_kind: str = "") -> tuple[list[dict], dict]:
    """One unit: (summary rows, overview). ``faulty`` maps a valve to its (cause, change) verdict."""
    faulty = faulty or {}
    base = {c: None for c in SUMMARY_COLUMNS}
    base.update(input=path, input_name=uid, unit=uid, partitions=partitions, window=window,
                error=error, error_kind=error_kind, warnings_count=len(warnings),
                warnings=" | ".join(warnings), ambiguous_with="", report="")
    if error_kind and not faulty and start_s is None:
        return [dict(base, status="error")], {"episodes": [], "warnings": list(warnings)}
    rows = []
    for valve in ("process", "utility"):
        r = dict(base, valve=valve, window_start_s=start_s, window_end_s=end_s,
                 window_start_at=stamp(t0, start_s), window_end_at=stamp(t0, end_s),
                 report=f"reports/{uid}/report.html", status="healthy")
        if valve in faulty:
            cause, change = faulty[valve]
            r.update(status="faulty", cause=cause, parameter=CAUSES[cause].parameter,
                     estimated_change=change, unit_of_change=CAUSES[cause].unit,
                     confidence=0.99, change_std=100.0, action=CAUSES[cause].action)
        rows.append(r)
    return rows, {"episodes": list(episodes), "warnings": list(warnings)}


def month_batch(root: str = "/data/plant") -> tuple[list[dict], dict]:
    """make_month's three episodes over three daily files (times as ``make_month --days 3``).

    Day 1: process pressure_drop -20 kPa from 07:12, repaired 14:24. Day 2:
    utility pneumatic_leak from 01:12, a ramp growing to -150 kPa by 08:24,
    held. Day 3: process spring_stiffness -1800 N/m from 06:00; the utility
    leak is in day 3's baseline, so day 3 calls the utility valve healthy.
    """
    rows, ovs = [], {}
    days = [
        dict(episodes=[episode("process", "pressure_drop", 25920.0, -20e3, end_s=51840.0)]),
        dict(faulty={"utility": ("pneumatic_leak", -150e3)},
             episodes=[episode("utility", "pneumatic_leak", 4320.0, -150e3, kind="incipient",
                               trend=[[4400.0 + 1800.0 * k, -150e3 * min(1.0, (k + 1) / 14)]
                                      for k in range(20)])]),
        dict(faulty={"process": ("spring_stiffness", -1800.0)},
             episodes=[episode("process", "spring_stiffness", 21600.0, -1800.0, std=2.0)],
             warnings=["calibration: hA 17 % above nominal - nominal value too low?"]),
    ]
    for k, spec in enumerate(days):
        t0 = T0 + dt.timedelta(days=k)
        for e in spec.get("episodes", []):
            for key in ("onset", "end"):
                e[f"{key}_at"] = stamp(t0, e[f"{key}_s"])
        date = f"{t0:%Y-%m-%d}"
        uid = f"date={date}__part-0.parquet"
        r, ov = unit(uid, f"{root}/date={date}/part-0.parquet", t0=t0,
                     partitions=f"date={date}", **spec)
        rows += r
        ovs[uid] = ov
    return rows, ovs
