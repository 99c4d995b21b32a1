"""The batch overview's unit table data, grouped data-quality notes and error list.

The table is not HTML rows: it is one compact JSON document (:func:`table_data`)
in a ``<script type="application/json">`` block, rendered a page at a time by
the page's inline script (:mod:`rcatool.report.batch_assets`), so 10 000 units
cost a few MB and a DOM of one page of rows. Warnings that recur are one
:class:`NoteGroup` ("the same note on 412 units"), with its full text once.
"""

from __future__ import annotations

import html
import json
import re
from dataclasses import dataclass

from rcatool.report.batch_data import UnitView
from rcatool.report.batch_history import Axis, Placed
from rcatool.report.batch_timeline import href, size_text

__all__ = ["NoteGroup", "group_notes", "table_data", "data_script", "render_notes",
           "render_errors", "MAX_PARTITION_VALUES", "MAX_ERRORS_LISTED"]

#: A partition key with more distinct values than this gets no filter menu (search covers it).
MAX_PARTITION_VALUES = 400
#: Errors listed on the page (all are in the table: filter it by status error).
MAX_ERRORS_LISTED = 500
#: Units named under a note group (all are one click away in the table).
NOTE_EXAMPLES = 8

_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


@dataclass(frozen=True)
class NoteGroup:
    """Units that carry the same data-quality note (equal but for its figures when ``varies``)."""

    text: str
    units: tuple[str, ...]
    varies: bool


def group_notes(units: list[UnitView]) -> tuple[list[NoteGroup], dict[str, list[int]]]:
    """The note groups, most frequent first, and each unit's group indices."""
    by_key: dict[str, list] = {}
    for u in units:
        for w in dict.fromkeys(u.warnings):    # a note repeated within a unit counts once
            key = _NUMBER.sub("#", w)
            g = by_key.setdefault(key, [w, [], False])
            if g[1] and g[1][-1] == u.id:
                continue
            g[1].append(u.id)
            g[2] = g[2] or w != g[0]
    groups = sorted(by_key.values(), key=lambda g: (-len(g[1]), g[0]))
    out = [NoteGroup(text=t, units=tuple(ids), varies=varies) for t, ids, varies in groups]
    index: dict[str, list[int]] = {}
    for i, g in enumerate(out):
        for uid in g.units:
            index.setdefault(uid, []).append(i)
    return out, index


def _when(p: Placed | None, axis: Axis) -> str:
    if p is None or p.vague:
        return ""
    u = p.unit
    if axis.kind == "time":
        return f"{axis.label(p.x0)} → {axis.label(p.x1, with_date=(p.x1 - p.x0) >= 86400)}"
    if u.start_s is None:
        return ""
    return f"{u.start_s:.0f}–{u.end_s:.0f} s"


def _verdict(u: UnitView, valve: str) -> list | None:
    v = u.valve(valve)
    if v is None:
        return None
    size = ""
    if v.status == "faulty":
        size = size_text(v.estimated_change, v.unit, v.relative_change) \
            if v.estimated_change is not None else ""
    conf = None if v.confidence is None else round(v.confidence, 2)
    eps = sum(1 for e in u.episodes if e.valve == valve)
    return [v.status, v.cause or "", size, conf, eps]


def table_data(units: list[UnitView], placed: list[Placed], axis: Axis, valves: list[str],
               note_index: dict[str, list[int]]) -> dict:
    """The JSON-able table: valves, partition keys and values, and one compact array per unit.

    A unit is ``[input, partition values, window, when, sort key, status,
    report, note groups, error, error kind, verdicts]``; a verdict is
    ``[status, cause, size, confidence, episodes]`` per valve (null when the
    unit has none).
    """
    keys: list[str] = []
    for u in units:
        for k, _ in u.partitions:
            if k not in keys:
                keys.append(k)
    at = {p.unit.id: p for p in placed}
    rows = []
    values: dict[str, set] = {k: set() for k in keys}
    for u in units:
        parts = dict(u.partitions)
        pv = [parts.get(k, "") for k in keys]
        for k, val in zip(keys, pv):
            if val:
                values[k].add(val)
        p = at.get(u.id)
        sort_x = round(p.x0, 3) if p is not None else None
        rows.append([u.input, pv, u.window, _when(p, axis), sort_x, u.status, u.report,
                     note_index.get(u.id, []), u.error, u.error_kind,
                     [_verdict(u, v) for v in valves]])
    filters = {k: sorted(vals) for k, vals in values.items() if len(vals) <= MAX_PARTITION_VALUES}
    causes = sorted({v.cause for u in units for v in u.valves if v.cause})
    return {"valves": valves, "parts": keys, "partValues": filters, "causes": causes,
            "units": rows}


def data_script(data: dict) -> str:
    """The data as an inert ``<script type="application/json">`` block (no ``<`` inside)."""
    text = json.dumps(data, separators=(",", ":"), ensure_ascii=False, allow_nan=False)
    text = text.replace("<", "\\u003c").replace("\u2028", "\\u2028").replace("\u2029", "\\u2029")
    return f'<script type="application/json" id="batch-data">{text}</script>'


def render_notes(groups: list[NoteGroup], units: list[UnitView]) -> str:
    """The data-quality notes, grouped: count, full text once, a few units, a table filter."""
    if not groups:
        return "<p>No data-quality notes.</p>"
    names = {u.id: u.input + (f" #{u.window}" if u.window is not None else "") for u in units}
    items = []
    for i, g in enumerate(groups):
        n = len(g.units)
        head = ("the same note on " if not g.varies else "the same note, figures varying, on ") + \
            f"{n} unit{'s' if n != 1 else ''}"
        ex = ", ".join(html.escape(names.get(uid, uid)) for uid in g.units[:NOTE_EXAMPLES])
        more = f", … ({n - NOTE_EXAMPLES} more)" if n > NOTE_EXAMPLES else ""
        label = "e.g." if g.varies else "text"
        items.append(
            f'<li class="note"><div class="note-head"><b>{head}</b> '
            f'<button type="button" class="note-filter" data-note="{i}">show in the table</button>'
            f'</div><div class="note-text"><small>{label}:</small> {html.escape(g.text)}</div>'
            f'<details><summary>units</summary><small>{ex}{more}</small></details></li>')
    return f'<ul class="notes">{"".join(items)}</ul>'


def render_errors(units: list[UnitView]) -> str:
    """Every unit that failed: its input, window, the error's kind and the reader's message."""
    errs = [u for u in units if u.status == "error" or u.error_kind]
    if not errs:
        return '<p>No errors: every input was read and diagnosed.</p>'
    items = []
    for u in errs[:MAX_ERRORS_LISTED]:
        where = html.escape(u.input) + (f" window #{u.window}" if u.window is not None else "")
        kind = html.escape(u.error_kind or "error")
        items.append(f'<li><code>{where}</code> <span class="kind">{kind}</span>: '
                     f"{html.escape(u.error)}"
                     + (f' <a href="{href(u.report)}">report</a>' if u.report else "") + "</li>")
    more = ""
    if len(errs) > MAX_ERRORS_LISTED:
        more = (f"<p>… and {len(errs) - MAX_ERRORS_LISTED} more: filter the table by status "
                "error.</p>")
    return f'<ul class="errors">{"".join(items)}</ul>{more}'
