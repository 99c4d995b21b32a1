"""The batch overview's work list: the valves still faulty at the end of the batch, and what to do.

A valve is on the list when one of its fault episodes (:class:`rcatool.report.batch_history.Chain`)
is still open at the end: no unit reported it ended. One row per open
episode, grouped by valve: cause, latest size and 1-sigma, onset, size
trend, confidence and the cause's maintenance action (the text the unit's
report gives, :attr:`rcatool.model.faults.Cause.action`), and which unit saw
it last.
"""

from __future__ import annotations

import html
from dataclasses import dataclass

from rcatool.model.faults import CAUSES
from rcatool.report.batch_history import Axis, Chain, Placed, latest_units
from rcatool.report.batch_timeline import href, size_text
from rcatool.report.format import fmt_quantity
from rcatool.report.palette import cause_colour

__all__ = ["WorkItem", "work_list", "render_work_list", "UNNARROWED_ACTION"]

#: What to do when the cause could not be narrowed.
UNNARROWED_ACTION = ("Open the report: the candidate causes are ranked there; a step test on "
                     "this valve (a few +-10 % command steps) would separate them.")


@dataclass(frozen=True)
class WorkItem:
    """One open fault episode of a valve: a work order to write.

    ``size`` texts carry their unit; ``since`` is the onset as a person reads
    it; ``last_seen`` says which unit saw the fault last and, when later logs
    did not see it (it was in their baseline), how many carried it.
    """

    valve: str
    cause: str | None
    cause_title: str
    size: str
    since: str
    trend: str
    confidence: float | None
    ambiguous_with: tuple[str, ...]
    action: str
    last_seen: str
    report: str
    growing: bool
    onset_x: float


def _action(c: Chain) -> str:
    if c.cause in CAUSES:
        v = c.last_unit.valve(c.valve)
        if v is not None and v.cause == c.cause and v.action:
            return v.action       # as the unit's report states it
        return CAUSES[c.cause].action
    return UNNARROWED_ACTION


def _since(c: Chain, axis: Axis) -> str:
    if axis.kind == "time":
        return axis.label(c.x_start)
    return f"{axis.label(c.x_start)}, {c.first.onset_s:.1f} s"


def _trend(c: Chain) -> str:
    e = c.latest
    logs = f", over {c.pieces} logs" if c.pieces > 1 else ""
    if c.growing:
        return (f"growing: {fmt_quantity(c.trend[0][1], e.unit, signed=True)} → "
                f"{fmt_quantity(c.trend[-1][1], e.unit, signed=True)} "
                f"({len(c.trend)} estimates{logs})")
    if e.kind == "incipient":
        return f"incipient (drift), not growing{logs}"
    return ("steady" + logs) if len(c.trend) > 1 else "one estimate"


def _last_seen(c: Chain, axis: Axis, latest: set[str]) -> str:
    u = c.last_unit
    where = u.input + (f" window #{u.window}" if u.window is not None else "")
    if u.id in latest:
        return f"in the latest log ({where})"
    n = len({unit.id for a, _, unit in c.carried if a >= c.x_seen})   # after the last sighting
    text = f"last seen in {where}"
    if axis.kind == "order":
        return text + " (the inputs have no times: no later log is known to follow it)"
    if n:
        text += (f"; the {n} later unit(s) did not see it (their baselines held the fault) "
                 "and none saw it end")
    return text


def work_list(valves: list[str], chains: dict[str, list[Chain]], placed: list[Placed],
              axis: Axis) -> list[WorkItem]:
    """The open fault episodes at the end of the batch: by valve, then oldest onset first."""
    items = []
    for v in valves:
        latest = {p.unit.id for p in latest_units(placed, v)}
        for c in sorted((c for c in chains.get(v, []) if c.open), key=lambda c: c.x_start):
            e = c.latest
            size = size_text(c.size, e.unit, c.relative)
            if e.change_std is not None:
                size += f" ± {fmt_quantity(e.change_std, e.unit)} (1σ)"
            items.append(WorkItem(
                valve=v, cause=c.cause,
                cause_title=CAUSES[c.cause].title if c.cause in CAUSES else "cause not narrowed",
                size=size, since=_since(c, axis), trend=_trend(c), confidence=e.confidence,
                ambiguous_with=e.ambiguous_with, action=_action(c),
                last_seen=_last_seen(c, axis, latest), report=c.last_unit.report,
                growing=c.growing, onset_x=c.x_start))
    return items


def render_work_list(items: list[WorkItem]) -> str:
    """The work list as an HTML table (or a sentence when no valve is faulty at the end)."""
    if not items:
        return ('<p class="ok" id="worklist-empty">No valve is faulty at the end of this batch: '
                "every fault episode found was seen to end.</p>")
    per_valve: dict[str, int] = {}
    for it in items:
        per_valve[it.valve] = per_valve.get(it.valve, 0) + 1
    rows = []
    done: set[str] = set()
    for it in items:
        cause = html.escape(it.cause or "not narrowed")
        amb = (f'<br><small>or {html.escape(", ".join(it.ambiguous_with))}</small>'
               if it.ambiguous_with else "")
        conf = "" if it.confidence is None else f"{it.confidence:.2f}"
        rep = f'<br><a href="{href(it.report)}">report</a>' if it.report else ""
        valve_cell = ""
        if it.valve not in done:
            done.add(it.valve)
            valve_cell = (f'<td class="valve" rowspan="{per_valve[it.valve]}">'
                          f"<b>{it.valve.capitalize()}</b></td>")
        rows.append(
            f'<tr class="work" data-valve="{it.valve}" data-cause="{html.escape(it.cause or "")}">'
            f"{valve_cell}"
            f'<td><i class="sw" style="background:{cause_colour(it.cause)}"></i>{cause}'
            f"<br><small>{html.escape(it.cause_title)}</small>{amb}</td>"
            f'<td>{html.escape(it.size)}</td><td class="nw">{html.escape(it.since)}</td>'
            f"<td>{html.escape(it.trend)}</td><td>{conf}</td>"
            f"<td>{html.escape(it.action)}</td>"
            f"<td><small>{html.escape(it.last_seen)}</small>{rep}</td></tr>")
    head = "".join(f"<th>{h}</th>" for h in ("Valve", "Cause", "Size now", "Since",
                                              "Trend", "Confidence", "Maintenance action",
                                              "Evidence"))
    return (f'<table id="worklist"><thead><tr>{head}</tr></thead><tbody>{"".join(rows)}'
            "</tbody></table>")
