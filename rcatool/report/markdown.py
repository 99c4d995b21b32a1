"""``report.md``: the same content as the HTML page, figures as SVG files beside it.

Figures are referenced relatively (``figures/<id>.svg``) so the report renders
on a code-hosting site once the directory is committed. Text from the data is
escaped for Markdown tables (``|``) and inline use.
"""

from __future__ import annotations

import re

from rcatool.report.content import (EPISODE_HEAD, TREND_HEAD, episode_views, group_figures,
                                    header_facts, reproducibility, valve_views)

__all__ = ["render_markdown", "FIGURE_DIR"]

FIGURE_DIR = "figures"
_STATUS_MARK = {"healthy": "\U0001F7E2", "faulty": "\U0001F534", "undetermined": "\U0001F7E0"}


def _esc(text: str) -> str:
    """Escape Markdown control characters in inline text from the data."""
    text = str(text).replace("\r", " ").replace("\n", " ")
    return re.sub(r"([\\`*_\[\]<>|#])", r"\\\1", text)


def _table(head, rows) -> list[str]:
    out = ["| " + " | ".join(_esc(h) for h in head) + " |",
           "|" + "|".join("---" for _ in head) + "|"]
    out += ["| " + " | ".join(_esc(c) for c in r) + " |" for r in rows]
    return out + [""]


def _facts(rows) -> list[str]:
    return _table(["", ""], rows) if rows else []


def _fence(text: str, lang: str = "") -> list[str]:
    ticks = "```"
    while ticks in text:
        ticks += "`"
    return [ticks + lang, text.rstrip("\n"), ticks, ""]


def _figure(f, fig_dir: str) -> list[str]:
    return [f'<a id="{f.id}"></a>', "",
            f"![{_esc(f.title)}]({fig_dir}/{f.filename})", "",
            f"*{_esc(f.title)}.* {_esc(f.caption)}", ""]


def _episodes(episodes, by_episode, fig_dir: str) -> list[str]:
    """The Episodes section: one table row per episode, then each one's trend and figures."""
    L = ["## Episodes", "",
         "Every fault episode found in the record, in onset order; the verdicts above "
         "describe each valve's state at the end of the record. Size: change of the "
         "cause's parameter since its nominal value.", ""]
    L += _table(EPISODE_HEAD, [e.row() for e in episodes])
    for i, e in enumerate(episodes):
        figs = by_episode.get(i, [])
        if len(e.trend) < 2 and not figs:
            continue
        L += [f'<a id="{e.anchor}"></a>', "", f"### {_esc(e.title)}", ""]
        L += _facts([("Detection rule", e.rule), ("Latest size", e.size), ("Ended", e.end)])
        if len(e.trend) >= 2:
            L += ["**Trend (size re-estimated as the fault grew).**", ""]
            L += _table(TREND_HEAD, [[p["time"], p["size"]] for p in e.trend])
        for f in figs:
            L += _figure(f, fig_dir)
    return L


def render_markdown(d, report: dict, figures, fig_dir: str = FIGURE_DIR) -> str:
    """The Markdown report; ``figures`` are written by the caller to ``fig_dir/<id>.svg``."""
    views = valve_views(d, report)
    episodes = episode_views(d, report)
    rep = reproducibility(d, report)
    by_valve, by_episode = group_figures(figures)
    L = ["# rcatool diagnosis report", ""]
    L += _facts(header_facts(d, report))
    L += ["## Verdicts", ""]
    for v in views:
        L += [f"### {_STATUS_MARK[v.status]} {v.title}: **{v.status_word}**", "",
              f"**{_esc(v.headline)}**" + (f": {_esc(v.size)}" if v.size else ""), ""]
        if v.description:
            L += [_esc(v.description), ""]
        L += _facts(v.facts)
        if v.ambiguity is not None:
            L += [f"> **Ambiguity.** {_esc(v.ambiguity)}", ""]
        if v.action:
            L += [f"> **Recommended action.** {_esc(v.action)}", ""]
        if v.notes:
            L += ["Notes:", ""] + [f"- {_esc(n)}" for n in v.notes] + [""]
    if episodes:
        L += _episodes(episodes, by_episode, fig_dir)
    L += ["## Signals", ""]
    for f in by_valve.get(None, []):
        L += _figure(f, fig_dir)
    for v in views:
        L += [f"## {v.title}: evidence", ""]
        if v.candidates:
            L += ["**Candidate causes (output-error fits).** Weight: posterior probability "
                  "from the fits' Bayesian information criterion.", ""]
            L += _table(["Cause", "Estimated change", "Fit RMS", "Weight", "Onset", "Ramp"],
                        [[c["cause"], c["size"], c["fit"], c["weight"], c["onset"], c["ramp"]]
                         for c in v.candidates])
        if v.thresholds:
            L += ["**Detection thresholds (from the healthy baseline).**", ""]
            L += _table(["Rule", "Threshold", "Baseline centre", "Calibration"],
                        [[r["rule"], r["threshold"], r["center"], r["detail"]]
                         for r in v.thresholds])
        if v.threshold_notes:
            L += [_esc("; ".join(v.threshold_notes)), ""]
        for f in by_valve.get(v.valve, []):
            L += _figure(f, fig_dir)
    L += ["## Data quality", ""]
    if rep["warnings"]:
        L += [f"- {_esc(w)}" for w in rep["warnings"]] + [""]
    else:
        L += ["No repairs or warnings: the log was read as is.", ""]
    if rep["gaps"]:
        L += ["Sampling gaps (not analysed): " + _esc(", ".join(rep["gaps"])), ""]
    L += ["## Reproducibility", ""]
    L += _facts(rep["facts"])
    if rep["estimator"]:
        L += ["**Derivative estimator (Kalman smoother, fitted per segment).**", ""]
        L += _table(["Segment (samples)", "Signal", "Model", "q", "r", "r from"],
                    [[e["segment"], e["signal"], e["model"], e["q"], e["r"], e["r_source"]]
                     for e in rep["estimator"]])
    L += ["**All settings.**", ""] + _fence(rep["settings_json"], "json")
    L += ["**Plant configuration** (TOML, accepted back by `--plant`).", ""]
    L += _fence(rep["plant_toml"], "toml")
    L += [f"*Generated by rcatool {_esc(report['tool_version'])}.*", ""]
    return "\n".join(L)
