"""Terminal summary: one block per valve, readable in five seconds.

Colour only on a terminal, and never when ``NO_COLOR`` is set (no-color.org).
"""

from __future__ import annotations

import os

from rcatool.model.faults import CAUSES
from rcatool.report.format import STATUS_WORDS, fmt_cause_size, fmt_pct, fmt_time

__all__ = ["summary_text", "use_colour"]

_COLOURS = {"healthy": "32", "faulty": "31", "undetermined": "33"}


def use_colour(stream) -> bool:
    """True when ``stream`` is a TTY and ``NO_COLOR`` is unset or empty."""
    if os.environ.get("NO_COLOR"):
        return False
    return bool(getattr(stream, "isatty", lambda: False)())


def _paint(text: str, status: str, colour: bool) -> str:
    return f"\033[1;{_COLOURS[status]}m{text}\033[0m" if colour else text


def summary_text(report: dict, *, colour: bool = False) -> str:
    """The terminal summary of a JSON report (``Diagnosis.to_report()``)."""
    src = report["source"]
    lines = [f"rcatool {report['tool_version']}: {src['path']} ({src['rows']} rows, "
             f"{src['t_start_s']:.1f}-{src['t_end_s']:.1f} s at "
             f"{1.0 / src['sample_period_s']:.3g} Hz)"]
    cal = report.get("calibration") or {}
    if cal.get("applied") or cal.get("source") == "plant file":
        from rcatool.report.content import calibration_text
        lines.append("model: " + calibration_text(cal))
    for v in report["valves"]:
        head = f"{v['valve'].upper():<8} valve  " + _paint(f"{STATUS_WORDS[v['status']]:<13}",
                                                           v["status"], colour)
        rc, det = v.get("root_cause"), v.get("detection")
        if v["status"] == "healthy":
            ended = [e for e in report.get("episodes", [])
                     if e["valve"] == v["valve"] and e["status"] == "ended"]
            lines.append(head + (f"no active fault ({len(ended)} earlier episode(s) ended)"
                                 if ended else "no fault detected"))
            continue
        if v["status"] == "undetermined":
            stretches = [u for u in report.get("undetermined") or [] if u["valve"] == v["valve"]]
            if stretches:
                lines.append(head + "the data cannot say for part of the record:")
                for u in stretches:
                    lines.append(" " * 22 + f"{fmt_time(u['from_s'], u.get('from_at'))} to "
                                 f"{fmt_time(u['to_s'], u.get('to_at'))}: {u['reason']}")
            else:
                lines.append(head + "the data cannot say: " + "; ".join(
                    v.get("notes") or ["see report"]))
            continue
        if rc is None:
            lines.append(head + "fault detected, cause not narrowed down")
        else:
            cause = CAUSES[rc["cause"]]
            lines.append(head + f"{cause.title}: {fmt_cause_size(rc)}")
        pad = " " * 22
        when = []
        if rc is not None:
            when.append(f"onset {fmt_time(rc['onset_s'], rc.get('onset_at'))}"
                        + (f" (ramp {rc['ramp_s']:.0f} s)" if rc.get("ramp_s") else ""))
        if det is not None:
            when.append(f"detected {fmt_time(det['time_s'], det.get('at'))}")
        if rc is not None:
            when.append(f"confidence {fmt_pct(rc['confidence'])}")
        lines.append(pad + ", ".join(when))
        if rc is not None and rc["ambiguous_with"]:
            lines.append(pad + "could also be: " + ", ".join(
                CAUSES[c].title for c in rc["ambiguous_with"]))
            if rc.get("explanation"):
                lines.append(pad + rc["explanation"])
        if rc is not None:
            lines.append(pad + "action: " + CAUSES[rc["cause"]].action)
    lines.extend(_episode_lines(report))
    warns = report["data_quality"]["warnings"]
    if warns:
        lines.append(f"data quality: {len(warns)} note(s); see the report (--json) for all")
        for w in warns[:3]:
            lines.append("  - " + w)
    return "\n".join(lines)


def _episode_lines(report: dict) -> list[str]:
    """The fault history, when it says more than the verdicts (ended or repeated episodes)."""
    eps = report.get("episodes") or []
    per_valve: dict = {}
    for e in eps:
        per_valve[e["valve"]] = per_valve.get(e["valve"], 0) + 1
    if not any(e.get("status") == "ended" for e in eps) and max(per_valve.values(), default=0) < 2:
        return []
    out = [f"episodes: {len(eps)} in the record"]
    for i, e in enumerate(eps, start=1):
        end = ("still active" if e.get("end_s") is None
               else f"ended {fmt_time(e['end_s'], e.get('end_at'))}")
        size = fmt_cause_size(e, with_std=True)
        out.append(f"  {i}. {e['valve']} valve, {CAUSES[e['cause']].title} ({e.get('kind')}): "
                   f"onset {fmt_time(e['onset_s'], e.get('onset_at'))}, {end}, {size}")
    return out
