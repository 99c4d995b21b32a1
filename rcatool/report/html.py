"""``report.html``: one self-contained page that opens offline.

No external resource of any kind (no CDN, font, script or stylesheet link):
the CSS is inline and the figures are inline SVG. Every string that comes from
the data (file paths, notes, cause texts, the plant TOML) is escaped.

Stable hooks for tests and tooling: ``<article id="verdict-<valve>" class="verdict
<status>">`` per valve, ``<figure id="fig-...">`` per figure (ids from
:mod:`rcatool.report.figures`), ``<section id="episodes">`` with
``<table id="episodes-table">`` (one ``<tr class="episode active|ended">`` per
episode) and ``<section id="episode-<n>">`` per episode with a trend or figures,
``<section id="reproducibility">``.
"""

from __future__ import annotations

from html import escape

from rcatool.report.content import (EPISODE_HEAD, TREND_HEAD, episode_views, group_figures,
                                    header_facts, reproducibility, valve_views)

__all__ = ["render_html", "CSS"]

CSS = """
:root {
  --ink: #1d2733; --muted: #5b6675; --line: #dfe4ea; --bg: #f4f6f9; --card: #ffffff;
  --accent: #0b5fa5;
  --ok: #1e7d45; --ok-bg: #e9f6ee; --ok-line: #9fd3b3;
  --bad: #b42318; --bad-bg: #fdeeec; --bad-line: #f1a39b;
  --amb: #a05a00; --amb-bg: #fff5e2; --amb-line: #f2c77a;
}
* { box-sizing: border-box; }
html { -webkit-text-size-adjust: 100%; }
body { margin: 0; background: var(--bg); color: var(--ink);
  font: 15px/1.5 system-ui, -apple-system, "Segoe UI", Roboto, "Helvetica Neue", Arial,
        "DejaVu Sans", sans-serif; }
code, pre, .mono { font-family: ui-monospace, SFMono-Regular, Menlo, Consolas,
        "DejaVu Sans Mono", monospace; font-size: 12.5px; }
.wrap { max-width: 1120px; margin: 0 auto; padding: 0 24px; }
header.masthead { background: #17212d; color: #e9eef4; padding: 22px 0 18px; }
header.masthead .brand { font-size: 12px; letter-spacing: .12em; text-transform: uppercase;
  color: #9fb3c8; }
header.masthead h1 { margin: 4px 0 10px; font-size: 26px; font-weight: 650; }
header.masthead dl { display: grid; grid-template-columns: max-content 1fr; gap: 2px 16px;
  margin: 0; font-size: 13.5px; }
header.masthead dt { color: #9fb3c8; }
header.masthead dd { margin: 0; word-break: break-all; }
nav.toc { margin: 18px 0 0; font-size: 13.5px; color: var(--muted); }
nav.toc a { color: var(--accent); text-decoration: none; margin-right: 14px; }
nav.toc a:hover { text-decoration: underline; }
main { padding: 20px 0 40px; }
h2 { font-size: 20px; margin: 34px 0 12px; font-weight: 650; }
h3 { font-size: 16px; margin: 22px 0 8px; font-weight: 650; }
.verdicts { display: grid; grid-template-columns: repeat(auto-fit, minmax(440px, 1fr));
  gap: 18px; margin-top: 4px; }
.verdict { background: var(--card); border: 1px solid var(--line); border-radius: 10px;
  border-top-width: 6px; padding: 16px 20px 18px; box-shadow: 0 1px 2px rgba(16,24,40,.06); }
.verdict.healthy { border-top-color: var(--ok); }
.verdict.faulty { border-top-color: var(--bad); }
.verdict.undetermined { border-top-color: var(--amb); }
.verdict-head { display: flex; align-items: center; gap: 12px; }
.verdict-head h2 { margin: 0; font-size: 18px; }
.badge { display: inline-block; font-weight: 700; font-size: 12px; letter-spacing: .08em;
  padding: 3px 10px; border-radius: 999px; border: 1px solid; }
.healthy .badge { color: var(--ok); background: var(--ok-bg); border-color: var(--ok-line); }
.faulty .badge { color: var(--bad); background: var(--bad-bg); border-color: var(--bad-line); }
.undetermined .badge { color: var(--amb); background: var(--amb-bg);
  border-color: var(--amb-line); }
.headline { font-size: 19px; font-weight: 650; margin: 12px 0 2px; }
.healthy .headline { color: var(--ok); }
.faulty .headline { color: var(--bad); }
.undetermined .headline { color: var(--amb); }
.size { font-size: 16px; margin: 0 0 10px; font-variant-numeric: tabular-nums; }
.description { color: var(--muted); margin: 0 0 10px; font-size: 14px; }
dl.facts { display: grid; grid-template-columns: max-content 1fr; gap: 4px 14px; margin: 8px 0;
  font-size: 14px; }
dl.facts dt { color: var(--muted); }
dl.facts dd { margin: 0; font-variant-numeric: tabular-nums; }
.callout { border-radius: 8px; padding: 10px 14px; margin: 12px 0 0; font-size: 14px; }
.callout strong { display: block; font-size: 12px; letter-spacing: .06em;
  text-transform: uppercase; margin-bottom: 2px; }
.callout.action { background: #eef4fb; border: 1px solid #c8dbef; }
.callout.action strong { color: var(--accent); }
.callout.ambiguity { background: var(--amb-bg); border: 1px solid var(--amb-line); }
.callout.ambiguity strong { color: var(--amb); }
.callout.notes { background: #f6f7f9; border: 1px solid var(--line); }
.callout ul { margin: 4px 0 0; padding-left: 18px; }
section.panel { background: var(--card); border: 1px solid var(--line); border-radius: 10px;
  padding: 4px 22px 18px; margin-top: 22px; }
figure { margin: 16px 0 8px; }
figure .plot svg { width: 100%; height: auto; display: block; }
figcaption { font-size: 13px; color: var(--muted); margin-top: 4px; }
figcaption strong { color: var(--ink); }
table { border-collapse: collapse; width: 100%; font-size: 13.5px; margin: 6px 0 10px;
  font-variant-numeric: tabular-nums; }
th, td { text-align: left; padding: 6px 10px; border-bottom: 1px solid var(--line);
  vertical-align: top; }
th { font-weight: 600; color: var(--muted); background: #f8f9fb; }
tr.best td { font-weight: 600; }
.scroll { overflow-x: auto; }
#episodes-table { font-size: 13px; }
#episodes-table th, #episodes-table td { padding: 6px 6px; }
#episodes-table .nw { white-space: nowrap; }
#episodes-table .ts { font-size: 12px; color: var(--muted); }
tr.episode.active td.end { color: var(--bad); font-weight: 600; }
.episode-detail { border-top: 1px solid var(--line); margin-top: 14px; }
td.mono, dd.mono { word-break: break-all; }
details { border: 1px solid var(--line); border-radius: 8px; padding: 8px 12px; margin: 10px 0; }
details summary { cursor: pointer; font-weight: 600; }
pre { background: #f6f8fa; border-radius: 6px; padding: 10px 12px; overflow-x: auto;
  margin: 8px 0 0; }
.muted { color: var(--muted); }
footer { color: var(--muted); font-size: 12.5px; padding: 18px 24px 36px; }
@media print {
  body { background: #fff; font-size: 12px; }
  header.masthead { background: #fff; color: var(--ink); border-bottom: 2px solid var(--ink); }
  header.masthead dt, header.masthead .brand { color: var(--muted); }
  nav.toc { display: none; }
  section.panel, .verdict { box-shadow: none; break-inside: avoid-page; }
  figure { break-inside: avoid; }
  details { border: none; padding: 0; }
}
"""


def _dl(rows, cls="facts") -> str:
    items = "".join(f"<dt>{escape(k)}</dt><dd>{escape(v)}</dd>" for k, v in rows)
    return f'<dl class="{cls}">{items}</dl>'


def _table(head: list[str], rows: list[list[str]], row_classes=None, mono_cols=()) -> str:
    th = "".join(f"<th>{escape(h)}</th>" for h in head)
    body = []
    for i, r in enumerate(rows):
        cls = f' class="{row_classes[i]}"' if row_classes and row_classes[i] else ""
        tds = "".join(f'<td class="mono">{escape(c)}</td>' if j in mono_cols
                      else f"<td>{escape(c)}</td>" for j, c in enumerate(r))
        body.append(f"<tr{cls}>{tds}</tr>")
    return f"<table><thead><tr>{th}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def _figure(f) -> str:
    return (f'<figure id="{escape(f.id)}" class="figure">'
            f'<div class="plot">{f.svg}</div>'
            f"<figcaption><strong>{escape(f.title)}.</strong> {escape(f.caption)}</figcaption>"
            "</figure>")


def _verdict(v) -> str:
    parts = [f'<article id="verdict-{escape(v.valve)}" class="verdict {escape(v.status)}" '
             f'data-status="{escape(v.status)}">',
             '<div class="verdict-head">'
             f'<span class="badge">{escape(v.status_word)}</span>'
             f"<h2>{escape(v.title)}</h2></div>",
             f'<p class="headline">{escape(v.headline)}</p>']
    if v.size:
        parts.append(f'<p class="size">{escape(v.size)}</p>')
    if v.description:
        parts.append(f'<p class="description">{escape(v.description)}</p>')
    if v.facts:
        parts.append(_dl(v.facts))
    if v.ambiguity is not None:
        parts.append('<div class="callout ambiguity"><strong>Ambiguity</strong>'
                     f"{escape(v.ambiguity)}</div>")
    if v.action:
        parts.append('<div class="callout action"><strong>Recommended action</strong>'
                     f"{escape(v.action)}</div>")
    if v.notes:
        items = "".join(f"<li>{escape(n)}</li>" for n in v.notes)
        parts.append(f'<div class="callout notes"><strong>Notes</strong><ul>{items}</ul></div>')
    parts.append("</article>")
    return "".join(parts)


def _valve_detail(v, figs) -> str:
    parts = [f'<section class="panel valve-detail" id="valve-{escape(v.valve)}">',
             f"<h2>{escape(v.title)}: evidence</h2>"]
    if v.candidates:
        parts.append("<h3>Candidate causes (output-error fits)</h3>")
        parts.append(_table(
            ["Cause", "Estimated change", "Fit RMS", "Weight", "Onset", "Ramp"],
            [[c["cause"], c["size"], c["fit"], c["weight"], c["onset"], c["ramp"]]
             for c in v.candidates],
            row_classes=["best" if "(root cause)" in c["cause"] else "" for c in v.candidates]))
        parts.append('<p class="muted">Weight: posterior probability of each cause from the '
                     "fits' Bayesian information criterion (equal prior weights).</p>")
    if v.thresholds:
        parts.append("<h3>Detection thresholds (from the healthy baseline)</h3>")
        parts.append(_table(["Rule", "Threshold", "Baseline centre", "Calibration"],
                            [[r["rule"], r["threshold"], r["center"], r["detail"]]
                             for r in v.thresholds]))
    if v.threshold_notes:
        parts.append('<p class="muted">' + escape("; ".join(v.threshold_notes)) + "</p>")
    parts.extend(_figure(f) for f in figs)
    parts.append("</section>")
    return "".join(parts)


def _time_cell(text: str) -> str:
    """``80.2 s (timestamp)``: the seconds, then the timestamp (broken only after its date)."""
    sec, sep, ts = text.partition(" (")
    if not sep:
        return escape(text)
    date, t, clock = ts.partition("T")
    ts_html = (f'<span class="nw">({escape(date)}{t}</span><wbr><span class="nw">'
               f"{escape(clock)}</span>" if t else f'<span class="nw">({escape(ts)}</span>')
    return f'<span class="nw">{escape(sec)}</span><br><span class="ts">{ts_html}</span>'


def _size_cell(text: str) -> str:
    """The size, then its uncertainty; each quantity kept on one line."""
    main, sep, std = text.partition(", \u00b1 ")
    value, paren, rel = main.partition(" (")
    out = f'<span class="nw">{escape(value)}</span>'
    if paren:
        out += f' <span class="nw">({escape(rel)}</span>'
    if sep:
        out += f'<br><span class="nw">\u00b1 {escape(std)}</span>'
    return out


def _episodes_table(episodes) -> str:
    th = "".join(f"<th>{escape(h)}</th>" for h in EPISODE_HEAD)
    body = []
    for e in episodes:
        c = e.row()
        cells = [escape(c[0]), escape(c[1]), escape(c[2]), escape(c[3]), _time_cell(c[4]),
                 _time_cell(c[5]), _time_cell(c[6]), _size_cell(c[7]), escape(c[8]),
                 escape(c[9])]
        tds = "".join(f'<td class="end">{x}</td>' if j == 6 else f"<td>{x}</td>"
                      for j, x in enumerate(cells))
        body.append(f'<tr class="episode {escape(e.status)}" id="{escape(e.anchor)}-row">'
                    f"{tds}</tr>")
    return ('<div class="scroll"><table id="episodes-table"><thead><tr>' + th
            + f"</tr></thead><tbody>{''.join(body)}</tbody></table></div>")


def _episodes(episodes, by_episode) -> str:
    parts = ['<section class="panel" id="episodes"><h2>Episodes</h2>',
             '<p class="muted">Every fault episode found in the record, in onset order; the '
             "verdicts above describe each valve's state at the end of the record. Size: change "
             "of the cause's parameter since its nominal value.</p>",
             _episodes_table(episodes)]
    for i, e in enumerate(episodes):
        figs = by_episode.get(i, [])
        if len(e.trend) < 2 and not figs:
            continue
        parts.append(f'<section class="episode-detail" id="{escape(e.anchor)}">'
                     f"<h3>{escape(e.title)}</h3>")
        parts.append(_dl([("Detection rule", e.rule), ("Latest size", e.size),
                          ("Ended", e.end)]))
        if len(e.trend) >= 2:
            parts.append("<details><summary>Trend: size re-estimated as the fault grew "
                         f"({len(e.trend)} estimates)</summary>")
            parts.append(_table(TREND_HEAD, [[p["time"], p["size"]] for p in e.trend]))
            parts.append("</details>")
        parts.extend(_figure(f) for f in figs)
        parts.append("</section>")
    parts.append("</section>")
    return "".join(parts)


def _reproducibility(rep) -> str:
    parts = ['<section class="panel" id="reproducibility"><h2>Reproducibility</h2>',
             _dl(rep["facts"], cls="facts mono-values")]
    if rep["estimator"]:
        parts.append("<h3>Derivative estimator (Kalman smoother, fitted per segment)</h3>")
        parts.append(_table(["Segment (samples)", "Signal", "Model", "q", "r", "r from"],
                            [[e["segment"], e["signal"], e["model"], e["q"], e["r"],
                              e["r_source"]] for e in rep["estimator"]]))
    parts.append("<details><summary>All settings (JSON)</summary>"
                 f"<pre>{escape(rep['settings_json'])}</pre></details>")
    parts.append("<details><summary>Plant configuration (TOML, accepted back by --plant)"
                 f"</summary><pre>{escape(rep['plant_toml'])}</pre></details>")
    parts.append("</section>")
    return "".join(parts)


def _data_quality(rep) -> str:
    parts = ['<section class="panel" id="data-quality"><h2>Data quality</h2>']
    if rep["warnings"]:
        parts.append("<ul>" + "".join(f"<li>{escape(w)}</li>" for w in rep["warnings"]) + "</ul>")
    else:
        parts.append("<p>No repairs or warnings: the log was read as is.</p>")
    if rep["gaps"]:
        parts.append("<p>Sampling gaps (not analysed): " + escape(", ".join(rep["gaps"])) + "</p>")
    parts.append("</section>")
    return "".join(parts)


def render_html(d, report: dict, figures) -> str:
    """The complete HTML page of a diagnosis (``figures`` from :func:`make_figures`)."""
    views = valve_views(d, report)
    episodes = episode_views(d, report)
    rep = reproducibility(d, report)
    by_valve, by_episode = group_figures(figures)
    src = report["source"]
    title = f"rcatool diagnosis: {src['path']}"
    toc = ['<a href="#verdicts">Verdicts</a>']
    if episodes:
        toc.append('<a href="#episodes">Episodes</a>')
    toc.append('<a href="#signals">Signals</a>')
    toc += [f'<a href="#valve-{escape(v.valve)}">{escape(v.title)}</a>' for v in views]
    toc += ['<a href="#data-quality">Data quality</a>',
            '<a href="#reproducibility">Reproducibility</a>']
    body = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        '<meta name="generator" content="rcatool ' + escape(report["tool_version"]) + '">',
        f"<title>{escape(title)}</title>",
        f"<style>{CSS}</style></head><body>",
        '<header class="masthead"><div class="wrap">',
        '<div class="brand">rcatool &middot; control-valve root-cause analysis</div>',
        "<h1>Diagnosis report</h1>",
        _dl(header_facts(d, report), cls="meta"),
        "</div></header>",
        '<main class="wrap">',
        f'<nav class="toc">{"".join(toc)}</nav>',
        '<section id="verdicts" class="verdicts">',
        *(_verdict(v) for v in views),
        "</section>",
        _episodes(episodes, by_episode) if episodes else "",
        '<section class="panel" id="signals"><h2>Signals</h2>',
        *(_figure(f) for f in by_valve.get(None, [])),
        "</section>",
        *(_valve_detail(v, by_valve.get(v.valve, [])) for v in views),
        _data_quality(rep),
        _reproducibility(rep),
        "</main>",
        '<footer class="wrap">Generated by rcatool ' + escape(report["tool_version"])
        + " from " + escape(src["path"]) + " (sha256 " + escape(src["sha256"][:12])
        + "&hellip;). Method: Zhang, Li, Cabassud &amp; Dahhou (2017), observer-based "
        "root-cause analysis of control-valve faults.</footer>",
        "</body></html>",
    ]
    return "\n".join(body) + "\n"
