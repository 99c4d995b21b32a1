"""The batch overview page ``DIR/index.html``: every unit of a batch with its verdicts.

Reads only the summary rows (plain dicts, the columns of
:data:`rcatool.engine.batch.SUMMARY_COLUMNS`); self-contained, opens offline.
"""

from __future__ import annotations

import datetime as _dt
import html
import math
from pathlib import Path
from urllib.parse import quote

from rcatool.version import __version__
from rcatool.atomic import atomic_write_text

__all__ = ["write_index", "unit_status"]


def unit_status(rows: list[dict]) -> str:
    """A unit's status from its valves' rows: error, else faulty, else undetermined, else healthy."""
    st = {r.get("status") for r in rows}
    for s in ("error", "faulty", "undetermined"):
        if s in st:
            return s
    return "healthy"


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


_RANK = {"faulty": 0, "error": 1, "undetermined": 2, "healthy": 3}
_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:2em;color:#222}
h1{font-size:1.5em}table{border-collapse:collapse;width:100%;font-size:.92em}
th,td{border-bottom:1px solid #ddd;padding:.35em .5em;text-align:left;vertical-align:top}
th{background:#f4f4f4}tr.faulty td:first-child{border-left:4px solid #c0392b}
tr.error td:first-child{border-left:4px solid #7f3fbf}
tr.undetermined td:first-child{border-left:4px solid #d68910}
tr.healthy td:first-child{border-left:4px solid #229954}
.st{font-weight:600}.st-faulty{color:#c0392b}.st-error{color:#7f3fbf}
.st-undetermined{color:#b9770e}.st-healthy{color:#1e8449}.small{color:#666;font-size:.85em}
code{font-size:.9em}.counts span{margin-right:1.5em}
"""


def _fmt(x, digits=4) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return ""
    return f"{x:.{digits}g}"


def _verdict_html(r: dict) -> str:
    st = r.get("status") or ""
    parts = [f'<span class="st st-{html.escape(st)}">{html.escape(st)}</span>']
    if r.get("cause"):
        ch = r.get("estimated_change")
        rel = r.get("relative_change")
        txt = html.escape(r["cause"])
        if ch is not None:
            txt += f" {_fmt(ch)} {html.escape(r.get('unit_of_change') or '')}"
        if rel is not None:
            txt += f" ({rel * 100:+.1f} %)"
        parts.append(txt)
    if r.get("detection_time_s") is not None:
        at = f" ({html.escape(r['detection_at'])})" if r.get("detection_at") else ""
        parts.append(f'<span class="small">detected {r["detection_time_s"]:.1f} s{at}</span>')
    if r.get("confidence") is not None:
        parts.append(f'<span class="small">confidence {r["confidence"]:.2f}</span>')
    if r.get("ambiguous_with"):
        parts.append(f'<span class="small">or {html.escape(r["ambiguous_with"].replace(";", ", "))}'
                     "</span>")
    return "<br>".join(parts)


def write_index(rows: list[dict], out: Path, path, *, skipped: int = 0, window=None) -> None:
    """DIR/index.html: every unit with its verdicts and a relative link to its report."""
    units: dict[str, list[dict]] = {}
    for r in rows:
        units.setdefault(r["unit"], []).append(r)
    order = sorted(units, key=lambda u: (_RANK[unit_status(units[u])], units[u][0]["input"],
                                         units[u][0].get("window") or 0))
    counts = {s: 0 for s in _RANK}
    for u in units:
        counts[unit_status(units[u])] += 1
    valves = [v for v in ("process", "utility")
              if any(r.get("valve") == v for r in rows)] or ["process", "utility"]
    head = ["Input", "Window"] + [f"{v.capitalize()} valve" for v in valves] + \
        ["Data quality", "Report"]
    body = []
    for u in order:
        rs = units[u]
        r0 = rs[0]
        st = unit_status(rs)
        name = html.escape(r0["input"])
        part = f'<br><span class="small">{html.escape(r0["partitions"])}</span>' \
            if r0.get("partitions") else ""
        if r0.get("window") is not None and r0.get("window_start_s") is not None:
            wtxt = f"#{r0['window']}: {r0['window_start_s']:.0f}-{r0['window_end_s']:.0f} s"
            if r0.get("window_start_at"):
                wtxt += f'<br><span class="small">{html.escape(r0["window_start_at"])}</span>'
        elif r0.get("window") is not None:
            wtxt = f"#{r0['window']}"
        else:
            wtxt = "whole log"
        cells = [f"{name}{part}", wtxt]
        if st == "error" and not r0.get("valve"):
            cells.append(f'<td colspan="{len(valves)}"><span class="st st-error">error</span>: '
                         f'{html.escape(r0.get("error") or "")}</td>')
        else:
            by_valve = {r.get("valve"): r for r in rs}
            for v in valves:
                cells.append(_verdict_html(by_valve[v]) if v in by_valve else "")
        nw = r0.get("warnings_count") or 0
        dq = f'{nw} warning(s)<br><span class="small">{html.escape(r0.get("warnings") or "")}' \
             "</span>" if nw else ""
        if r0.get("error") and r0.get("valve"):
            dq += f'<br><span class="st-error">{html.escape(r0["error"])}</span>'
        cells.append(dq)
        rep = r0.get("report") or ""
        cells.append(f'<a href="{html.escape(quote(rep, safe="/=+"))}">report</a>' if rep else "")
        tds = "".join(c if c.startswith("<td") else f"<td>{c}</td>" for c in cells)
        body.append(f'<tr class="{st}">{tds}</tr>')
    errors = [units[u][0] for u in order if unit_status(units[u]) == "error"]
    err_html = ""
    if errors:
        items = "".join(f"<li><code>{html.escape(r['input'])}</code>"
                        f"{'' if r.get('window') is None else ' window #' + str(r['window'])}: "
                        f"{html.escape(r.get('error') or '')}</li>" for r in errors)
        err_html = f"<h2>Errors ({len(errors)})</h2><ul>{items}</ul>"
    wnote = ""
    if window:
        wnote = (f"<p class=\"small\">Windows of {window['length_s']:g} s overlapping by "
                 f"{window['overlap_s']:g} s; each judged against its own first "
                 f"{window['baseline_s']:g} s as baseline (an input is faulty if any window is)."
                 "</p>")
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>rcatool batch: {len(units)} unit(s)</title><style>{_CSS}</style></head>
<body><h1>rcatool batch summary</h1>
<p class="counts"><span>{len(units)} unit(s)</span><span class="st-faulty">{counts['faulty']} faulty</span>
<span class="st-error">{counts['error']} error(s)</span>
<span class="st-undetermined">{counts['undetermined']} undetermined</span>
<span class="st-healthy">{counts['healthy']} healthy</span></p>
<p class="small">rcatool {html.escape(__version__)} &middot; {html.escape(_now())}
{f'&middot; {skipped} unit(s) from an earlier run (--resume)' if skipped else ''}
&middot; <a href="summary.csv">summary.csv</a> &middot; <a href="summary.parquet">summary.parquet</a></p>
{wnote}
<table><thead><tr>{''.join(f'<th>{h}</th>' for h in head)}</tr></thead>
<tbody>
{chr(10).join(body)}
</tbody></table>
{err_html}
</body></html>
"""
    atomic_write_text(path, page)
