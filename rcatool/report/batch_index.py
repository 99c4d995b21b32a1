"""The batch overview page ``DIR/index.html``: a plant's history at a glance.

From top to bottom: the counts; the work list (valves still faulty at the
end, with cause, size, onset, trend, confidence and maintenance action);
the timeline (per valve, status over time and every fault episode, each
cell a link to its unit's report); the unit table (sort, filter, search;
rendered from inline JSON a page at a time); the data-quality notes
grouped by text; the errors, each with the reader's message.

Reads plain dicts only: the summary rows (the columns of
:data:`rcatool.engine.batch.SUMMARY_COLUMNS`) and each unit's overview
(:func:`rcatool.report.batch_data.unit_overview`). Self-contained: inline
style, script and SVG, and a Content-Security-Policy that forbids every
fetch, so it opens offline and nothing leaves the page.
"""

from __future__ import annotations

import datetime as _dt
import html
import os
from pathlib import Path

from rcatool.atomic import atomic_write_text
from rcatool.report.batch_assets import CSP, CSS, PAGE_ROWS, SCRIPT
from rcatool.report.batch_data import VALVES, UnitView, build_units, unit_status
from rcatool.report.batch_history import place_units, valve_history, valve_segments
from rcatool.report.batch_table import (data_script, group_notes, render_errors, render_notes,
                                        table_data)
from rcatool.report.batch_timeline import legend_html, render_timeline, strip_cells
from rcatool.report.batch_worklist import render_work_list, work_list
from rcatool.version import __version__

__all__ = ["write_index", "render_index", "unit_status"]

_STATUSES = ("faulty", "error", "undetermined", "healthy")


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def _counts(units: list[UnitView], n_work: int) -> str:
    n = {s: 0 for s in _STATUSES}
    for u in units:
        n[u.status] += 1
    parts = [f'<span id="count-units"><b>{len(units)}</b>unit{"s" if len(units) != 1 else ""}'
             "</span>",
             f'<span class="c-work"><b>{n_work}</b>valve{"s" if n_work != 1 else ""} '
             "to repair</span>"]
    parts += [f'<span class="c-{s}"><b>{n[s]}</b>{s}</span>' for s in _STATUSES]
    return '<p class="counts">' + "".join(parts) + "</p>"


def _window_note(window) -> str:
    if not window:
        return ""
    return (f"<p class=\"axis-note\">Windows of {window['length_s']:g} s overlapping by "
            f"{window['overlap_s']:g} s; each judged against its own first "
            f"{window['baseline_s']:g} s as baseline.</p>")


def _table_section(valves: list[str]) -> str:
    heads = ['<th data-sort="input">Input</th>', "<th>Partition</th>",
             '<th data-sort="when">When</th>']
    heads += [f'<th data-sort="{i}">{v.capitalize()} valve</th>' for i, v in enumerate(valves)]
    heads += ['<th data-sort="notes">Notes</th>', "<th>Report</th>"]
    status_buttons = "".join(
        f'<button type="button" data-status="{s}"{" class=on" if not s else ""}>'
        f'{s or "all"}</button>' for s in ("",) + _STATUSES)
    return f"""<section id="units-section"><h2>Units</h2>
<noscript><p>The unit table needs JavaScript; every row is in
<a href="summary.csv">summary.csv</a>.</p></noscript>
<div id="table-js" hidden>
<div class="controls">
<span class="seg" id="f-status" role="group" aria-label="status">{status_buttons}</span>
<select id="f-valve" aria-label="valve"></select>
<select id="f-cause" aria-label="cause"></select>
<span id="f-parts"></span>
<input type="search" id="f-q" placeholder="search path, cause, error…" aria-label="search">
<span id="note-chip" hidden><span id="note-chip-text"></span>
<button type="button" id="note-clear" aria-label="clear note filter">×</button></span>
</div>
<div class="pager"><button type="button" id="prev">‹ previous</button>
<span id="page-info"></span><button type="button" id="next">next ›</button>
<span id="table-count" class="small"></span></div>
<table id="units"><thead><tr>{''.join(heads)}</tr></thead><tbody></tbody></table>
<p class="small">{PAGE_ROWS} rows per page; click a column title to sort.</p>
</div></section>"""


def render_index(rows: list[dict], *, skipped: int = 0, window=None, overviews: dict | None = None,
                 root: str | None = None, generated_at: str | None = None) -> str:
    """The overview page's HTML for a batch's summary rows and units' overviews."""
    units = build_units(rows, overviews, root)
    axis, placed = place_units(units)
    valves = [v for v in VALVES if any(u.valve(v) for u in units)] or list(VALVES)
    chains = {v: valve_history(placed, v, axis) for v in valves}
    strips = {v: strip_cells(valve_segments(placed, v, chains[v]), axis.lo, axis.hi)
              for v in valves}
    items = work_list(valves, chains, placed, axis)
    n_valves = len({it.valve for it in items})
    groups, note_index = group_notes(units)
    data = table_data(units, placed, axis, valves, note_index)
    unknown = any(c.cause is None for cs in chains.values() for c in cs)
    n_err = sum(1 for u in units if u.status == "error" or u.error_kind)
    root_name = os.path.basename(root.rstrip(os.sep)) if root else ""
    where = f" under <code>{html.escape(root_name)}/</code>" if root_name else ""
    resumed = f" &middot; {skipped} unit(s) from an earlier run (--resume)" if skipped else ""
    if placed:
        span = f"{html.escape(axis.label(axis.lo))} to {html.escape(axis.label(axis.hi))}"
    else:
        span = "no unit could be placed in time"
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta http-equiv="Content-Security-Policy" content="{CSP}">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>rcatool batch: {len(units)} unit(s), {n_valves} valve(s) to repair</title>
<style>{CSS}</style></head>
<body>
<header><h1>Plant history: {len(units)} unit(s){where}</h1>
<div class="meta">{span} &middot; rcatool {html.escape(__version__)} &middot;
{html.escape(generated_at or _now())}{resumed} &middot;
<a href="summary.csv">summary.csv</a> &middot; <a href="summary.parquet">summary.parquet</a></div>
</header>
<main>
{_counts(units, n_valves)}
<section id="worklist-section"><h2>Work list <span class="count">{n_valves} valve(s) faulty at
the end of the batch, {len(items)} open fault episode(s)</span></h2>
{render_work_list(items)}
</section>
<section id="timeline-section"><h2>Timeline</h2>
<div id="timeline">{render_timeline(axis, valves, strips, chains)}</div>
{legend_html(unknown)}
<p class="axis-note">{html.escape(axis.note)} Each unit is judged against its own first part as
healthy baseline: a fault still active at the end of one log is carried through the later logs
that do not see it, until one sees it end. Click a cell or an episode to open that unit's
report.</p>
{_window_note(window)}
</section>
{_table_section(valves)}
<section id="notes-section"><h2>Data-quality notes <span class="count">{len(groups)} distinct
</span></h2>
{render_notes(groups, units)}
</section>
<section id="errors-section"><h2>Errors <span class="count">({n_err})</span></h2>
{render_errors(units)}
</section>
</main>
{data_script(data)}
<script>{SCRIPT}</script>
</body></html>
"""


def write_index(rows: list[dict], out: Path | None, path, *, skipped: int = 0, window=None,
                overviews: dict | None = None, root: str | None = None) -> None:
    """Write ``DIR/index.html`` (atomically) for a batch; see :func:`render_index`.

    ``out`` is the batch output directory (report links are relative to it,
    as the rows give them); ``overviews`` maps unit ids to their overviews;
    ``root`` is the directory input paths are shown relative to.
    """
    atomic_write_text(path, render_index(rows, skipped=skipped, window=window,
                                         overviews=overviews, root=root))
