"""What the human-readable reports say, as plain strings; Markdown and HTML only lay it out.

Everything is derived from the :class:`rcatool.diagnosis.result.Diagnosis` and its JSON
report dict, and every number goes through :mod:`rcatool.report.format`, so
the Markdown, the HTML and the terminal summary write units one way.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field

from rcatool.model.faults import CAUSES
from rcatool.report.format import (STATUS_WORDS, fmt_cause_size, fmt_change_std,
                                   fmt_duration, fmt_flow, fmt_in_unit, fmt_number, fmt_pct,
                                   fmt_quantity, fmt_time)

__all__ = ["ValveView", "valve_views", "EpisodeView", "episode_views", "EPISODE_HEAD",
           "TREND_HEAD", "reproducibility",
           "header_facts", "cause_nominal", "humanize", "rule_text", "STATUS_HEADLINES"]

STATUS_HEADLINES = {"healthy": "No fault detected", "faulty": "Fault detected",
                    "undetermined": "The data cannot decide"}


@dataclass
class ValveView:
    """One valve's verdict and evidence, as display strings."""

    valve: str
    status: str
    status_word: str
    headline: str
    size: str | None = None
    facts: list[tuple[str, str]] = field(default_factory=list)
    description: str | None = None
    ambiguity: str | None = None
    action: str | None = None
    notes: list[str] = field(default_factory=list)
    candidates: list[dict[str, str]] = field(default_factory=list)
    thresholds: list[dict[str, str]] = field(default_factory=list)
    threshold_notes: list[str] = field(default_factory=list)

    @property
    def title(self) -> str:
        return f"{self.valve.capitalize()} valve"


def group_figures(figures) -> tuple[dict, dict]:
    """Figures by valve (key None: record-wide) and by episode number, in their order."""
    by_valve: dict = {}
    by_episode: dict = {}
    for f in figures:
        if getattr(f, "episode", None) is not None:
            by_episode.setdefault(f.episode, []).append(f)
        else:
            by_valve.setdefault(f.valve, []).append(f)
    return by_valve, by_episode


def cause_nominal(plant, valve: str, parameter: str) -> float | None:
    """Nominal value of a valve parameter (``mu``, ``dP``, ``pc``, ``k``) in SI units."""
    v = plant.valve(valve)
    attr = {"pc": "pc_nominal"}.get(parameter, parameter)
    val = getattr(v, attr, None)
    return float(val) if val is not None else None


_CAUSE_RE = re.compile(r"\b(" + "|".join(CAUSES) + r")\b")


def humanize(text: str | None) -> str | None:
    """Cause ids in engine notes (``pneumatic_leak``) written as their plain names."""
    if text is None:
        return None
    return _CAUSE_RE.sub(lambda m: re.sub(r"\s*\(.*?\)", "", CAUSES[m.group(1)].title), text)


def rule_text(det: dict) -> str:
    """Which detection rule fired, in words."""
    rule = det.get("rule")
    if rule == "median":
        return f"flow residual, running median over {det.get('scale_s') or 0:.3g} s"
    if rule == "cusum":
        return "flow residual, CUSUM (small persistent shift or drift)"
    if rule == "output_error":
        return "temperature residual of the nominal-model replay, CUSUM"
    if rule == "move_test":
        return "valve-movement test (response to command changes)"
    return str(rule)


def _cap(s: str) -> str:
    return s[:1].upper() + s[1:] if s else s


def _onset_text(rc: dict) -> str:
    text = fmt_time(rc.get("onset_s"), rc.get("onset_at"))
    ramp = rc.get("ramp_s")
    if ramp:
        text += f", developing over {ramp:.0f} s (incipient)"
    elif ramp is not None:
        text += ", abrupt"
    return text


def valve_views(d, report: dict) -> list[ValveView]:
    """One :class:`ValveView` per valve, in report order (process first)."""
    out = []
    t_end = report["source"]["t_end_s"]
    episodes = report.get("episodes") or []
    for rv in report["valves"]:
        name, status = rv["valve"], rv["status"]
        view = ValveView(valve=name, status=status, status_word=STATUS_WORDS[status],
                         headline=STATUS_HEADLINES[status],
                         notes=[humanize(n) for n in rv.get("notes") or []])
        mine = [e for e in episodes if e.get("valve") == name]
        ended = [e for e in mine if e.get("status") == "ended"]
        det, rc = rv.get("detection"), rv.get("root_cause")
        nominal_flow = d.plant.valve(name).flow_nominal
        if rc is not None:
            cause = CAUSES[rc["cause"]]
            view.headline = _cap(cause.title)
            view.size = fmt_cause_size(rc)
            size = fmt_cause_size(rc, with_std=True)
            view.facts.append(("Root cause", _cap(cause.title)))
            view.facts.append(("Fault size", size))
            view.facts.append(("Parameter", f"{rc['parameter']}: "
                               f"{fmt_quantity(rc['nominal'], rc['unit'])} nominal \u2192 "
                               f"{fmt_quantity(rc['nominal'] + rc['estimated_change'], rc['unit'])}"
                               " now"))
            view.facts.append(("Onset", _onset_text(rc)))
            view.description = cause.description
            view.action = rc.get("action") or cause.action
            if rc["ambiguous_with"]:
                view.ambiguity = humanize(rc.get("explanation") or "")
        elif status == "faulty":
            view.headline = "Fault detected, cause not narrowed down"
        if det is not None:
            view.facts.append(("Detected", fmt_time(det["time_s"], det.get("at"))))
            if rc is not None and rc.get("isolation_time_s") is not None:
                view.facts.append(("Cause isolated", fmt_time(rc["isolation_time_s"],
                                                              d.timestamp(rc["isolation_time_s"]))))
            unit = det.get("unit") or "m^3/s"
            rel = (f" ({fmt_pct(det['peak_residual'] / nominal_flow)} of nominal flow)"
                   if unit == "m^3/s" and det.get("peak_residual") is not None else "")
            view.facts.append(("Detection evidence",
                               f"residual peak {fmt_in_unit(det.get('peak_residual'), unit)}{rel} "
                               f"vs threshold {fmt_in_unit(det.get('threshold'), unit)}; "
                               f"rule: {rule_text(det)}"))
        if rc is not None:
            view.facts.append(("Confidence", fmt_pct(rc["confidence"])))
            view.facts.append(("Could also be", ", ".join(_cap(CAUSES[c].title)
                                                          for c in rc["ambiguous_with"])
                               if rc["ambiguous_with"] else "nothing else: the other causes "
                               "are ruled out"))
        if len(mine) > 1 or ended:
            view.facts.append(("Episodes", _episode_count(mine, ended)))
        if status == "healthy":
            b = report.get("baseline") or {}
            view.facts.append(("Monitored", f"{fmt_time(b.get('to_s'))} to {fmt_time(t_end)}, "
                               "after the healthy baseline"))
            if ended:
                last = max(ended, key=lambda e: e["end_s"])
                view.headline = "No active fault at the end of the record"
                view.facts.append(("Evidence", "the last fault episode ended at "
                                   f"{fmt_time(last['end_s'], last.get('end_at'))}; no fault "
                                   "detected after it"))
            else:
                view.facts.append(("Evidence", "the detection residual stayed inside its "
                                   "thresholds on every time scale"))
        if status == "undetermined" and not view.notes:
            view.notes.append("see the data-quality notes")
        view.candidates = _candidates(d, name, rv)
        view.thresholds, view.threshold_notes = _thresholds(d, name)
        out.append(view)
    return out


def _episode_count(mine: list[dict], ended: list[dict]) -> str:
    n, k = len(mine), len(ended)
    parts = [f"{k} ended"] if k else []
    if n - k:
        parts.append(f"{n - k} still active")
    return (f"{n} fault episode{'s' if n != 1 else ''} in the record "
            f"({', '.join(parts)}); see Episodes")


@dataclass
class EpisodeView:
    """One fault episode (``report["episodes"][number - 1]``), as display strings."""

    number: int
    valve: str
    status: str            # "active" or "ended"
    cause: str
    kind: str
    onset: str
    detection: str
    end: str
    size: str
    confidence: str
    ambiguous: str
    rule: str
    trend: list[dict[str, str]] = field(default_factory=list)

    @property
    def title(self) -> str:
        cause = self.cause[:1].lower() + self.cause[1:]
        return f"Episode {self.number}: {self.valve} valve, {cause}"

    @property
    def anchor(self) -> str:
        return f"episode-{self.number}"

    def row(self) -> list[str]:
        """The cells of the episodes table (see :data:`EPISODE_HEAD`)."""
        return [str(self.number), self.valve, self.cause, self.kind, self.onset, self.detection,
                self.end, self.size, self.confidence, self.ambiguous]


#: Column heads of the episodes table, in :meth:`EpisodeView.row` order.
EPISODE_HEAD = ["#", "Valve", "Cause", "Kind", "Onset", "Detected", "Ended", "Size",
                "Confidence", "Could also be"]
#: Column heads of an episode's trend table.
TREND_HEAD = ["Estimated at", "Size since nominal"]


def episode_views(d, report: dict) -> list[EpisodeView]:
    """One :class:`EpisodeView` per entry of ``report["episodes"]``, in report (onset) order."""
    out = []
    for i, e in enumerate(report.get("episodes") or [], start=1):
        cause = CAUSES[e["cause"]]
        nominal = e.get("nominal")
        if nominal is None:
            nominal = cause_nominal(d.plant, e["valve"], e["parameter"])
        ramp = e.get("ramp_s") or 0.0
        kind = e.get("kind") or ("incipient" if ramp else "abrupt")
        if kind == "incipient" and ramp:
            kind = f"incipient (ramp {ramp:.0f} s)"
        active = e.get("status") == "active" or e.get("end_s") is None
        amb = e.get("ambiguous_with") or []
        out.append(EpisodeView(
            number=i, valve=e["valve"], status="active" if active else "ended",
            cause=_cap(cause.title), kind=kind,
            onset=fmt_time(e.get("onset_s"), e.get("onset_at")),
            detection=fmt_time(e.get("detection_s"), e.get("detection_at")),
            end="still active" if active else fmt_time(e.get("end_s"), e.get("end_at")),
            size=fmt_cause_size({**e, "nominal": nominal}, with_std=True),
            confidence=fmt_pct(e.get("confidence")),
            ambiguous=", ".join(_cap(CAUSES[c].title) for c in amb) if amb else "none",
            rule=rule_text({"rule": e.get("rule")}) if e.get("rule") else "n/a",
            trend=[{"time": fmt_time(p.get("time_s"), p.get("at")),
                    "size": fmt_change_std(p["estimated_change"], p.get("change_std"), nominal,
                                           e["unit"])}
                   for p in e.get("trend") or []]))
    return out


def _candidates(d, valve: str, rv: dict) -> list[dict[str, str]]:
    rows = []
    best = (rv.get("root_cause") or {}).get("cause")
    for c in rv.get("candidates") or []:
        cause = CAUSES[c["cause"]]
        nominal = cause_nominal(d.plant, valve, cause.parameter)
        change = c.get("estimated_change")
        size = "n/a" if change is None else fmt_cause_size(
            {"estimated_change": change, "nominal": nominal, "unit": cause.unit})
        ramp = c.get("ramp_s")
        rows.append({
            "cause": _cap(cause.title) + (" (root cause)" if c["cause"] == best else ""),
            "id": c["cause"],
            "size": size,
            "fit": _rms(c.get("residual_rms")),
            "weight": fmt_pct(c.get("score")),
            "onset": fmt_time(c.get("onset_s")),
            "ramp": "abrupt" if not ramp else f"{ramp:.0f} s",
        })
    return rows


def _rms(x) -> str:
    """RMS of an output-error fit's temperature residual [K]."""
    if x is None or not math.isfinite(x):
        return "n/a"
    return fmt_quantity(x, "K")


def _thresholds(d, valve: str) -> tuple[list[dict[str, str]], list[str]]:
    tr = (d.traces or {}).get(valve)
    base = getattr(tr, "threshold", None) if tr is not None else None
    if base is None:    # a streamed record keeps no traces: the valve carries its baseline
        base = getattr(d.valve(valve), "baseline", None)
    if base is None:
        if getattr(d, "timeline", None) is not None:
            return [], ["no threshold recorded for this valve by the streamed analysis"]
        return [], ["no threshold: the baseline could not be calibrated"]
    rows = []
    for sc in getattr(base, "scales", ()) or ():
        rows.append({"rule": f"running median {sc.window_s:.3g} s",
                     "threshold": fmt_flow(sc.threshold),
                     "center": fmt_flow(getattr(sc, "center", 0.0), signed=True),
                     "detail": f"z = {fmt_number(getattr(sc, 'z', None), 3)}, "
                               f"k_tol = {fmt_number(getattr(sc, 'k_tol', None), 3)}"})
    cu = getattr(base, "cusum", None)
    if cu is not None:
        refs = getattr(cu, "references", [(cu.kappa, cu.h, None)])
        rows.append({"rule": "CUSUM",
                     "threshold": ", ".join(f"h = {fmt_number(h, 4)}" for _, h, _ in refs),
                     "center": fmt_flow(cu.center, signed=True),
                     "detail": "kappa = " + ", ".join(fmt_number(k, 3) for k, _, _ in refs)
                               + f", sigma_w = {fmt_flow(cu.sigma_w)}, AR order {len(cu.phi)}"})
    notes = list(getattr(base, "notes", ()) or ())
    floor = getattr(base, "floor", None)
    if floor is not None:
        notes.insert(0, f"model-accuracy floor {fmt_flow(floor)}, residual correlation time "
                        f"{fmt_time(getattr(base, 'corr_time_s', None))}")
    return rows, notes


def header_facts(d, report: dict) -> list[tuple[str, str]]:
    src = report["source"]
    span = src["t_end_s"] - src["t_start_s"]
    length = f" ({fmt_duration(span)})" if span >= 7200.0 else ""
    rows = [("Log file", src["path"]),
            ("Record", f"{src['rows']} rows, {fmt_time(src['t_start_s'])} to "
                       f"{fmt_time(src['t_end_s'])}{length}, sampled every "
                       f"{fmt_quantity(src['sample_period_s'], 's')}")]
    if src.get("t_start_at"):
        rows.append(("Starts at", src["t_start_at"]))
    if report.get("data_quality", {}).get("commands_between_samples") == "ramp":
        rows.append(("Commands", "taken as a straight line between samples: each changed at "
                                 "an unknown time within its sample period "
                                 "(--command-timing)"))
    rows.append(("Plant", report["plant"]["name"]))
    b = report.get("baseline")
    if b:
        rows.append(("Healthy baseline", f"{fmt_time(b['from_s'])} to {fmt_time(b['to_s'])}"))
    tl = getattr(d, "timeline", None)
    if tl is not None:
        rows.append(("Analysis", "streamed (the record was never held in memory whole); "
                     f"record figures show min, mean and max per "
                     f"{fmt_quantity(float(tl.step_s), 's')} bucket"))
    eps = report.get("episodes") or []
    if eps:
        n_active = sum(1 for e in eps if e.get("status") == "active")
        rows.append(("Fault episodes", f"{len(eps)} ({n_active} still active at the end)"))
    return rows


def reproducibility(d, report: dict) -> dict:
    """Everything needed to reproduce the run: versions, input, plant, settings."""
    from rcatool.model.plant import plant_to_toml
    src = report["source"]
    est_rows = []
    for i, seg in enumerate(report.get("estimator") or []):
        for sig, e in (seg or {}).items():
            if not isinstance(e, dict):
                continue
            segment = e.get("segment")
            est_rows.append({"segment": (f"{segment[0]}-{segment[1]}" if segment else str(i)),
                             "signal": sig, "model": str(e.get("model")),
                             "q": fmt_number(e.get("q"), 4), "r": fmt_number(e.get("r"), 4),
                             "r_source": str(e.get("r_source", ""))})
    b = report.get("baseline") or {}
    facts = [("Tool", f"rcatool {report['tool_version']} (report schema {report['schema']})"),
             ("Input file", src["path"]),
             ("Input sha256", src["sha256"]),
             ("Plant", report["plant"]["name"]),
             ("Plant config sha256", report["plant"]["config_sha256"]),
             ("Baseline window", f"{fmt_time(b.get('from_s'))} to {fmt_time(b.get('to_s'))}"),
             ("Model calibration", calibration_text(report.get("calibration") or {}))]
    return {"facts": facts, "plant_toml": plant_to_toml(d.plant),
            "settings_json": json.dumps(report.get("settings") or {}, indent=2),
            "estimator": est_rows,
            "warnings": [humanize(w) for w in report["data_quality"]["warnings"]],
            "gaps": [f"{fmt_time(g['from_s'])} to {fmt_time(g['to_s'])}"
                     for g in report["data_quality"].get("gaps") or []]}


def calibration_text(cal: dict) -> str:
    """One line on the model the diagnosis used: nominal, a plant file, or self-calibrated."""
    src = cal.get("source", "none")
    if src != "baseline self-calibration":
        return src
    applied = [p for p in cal.get("parameters", []) if p.get("applied")]
    if not applied:
        return ("baseline self-calibration: nominal model kept (every fitted value within "
                "3 sigma or the model's accuracy of nominal)")
    parts = []
    for p in applied:
        unit = p.get("unit") or ""
        drift = p["value"] - p["nominal"]
        pct = f" ({p['drift_pct']:+.1f} %)" if p.get("drift_pct") is not None and \
            p["name"] not in ("Tpi", "Tui", "sensor_tau") else ""
        parts.append(f"{p['name']} {fmt_number(p['value'], 4)} {unit}, {drift:+.3g} from "
                     f"nominal{pct}")
    return "baseline self-calibration applied: " + "; ".join(parts)
