"""The batch overview's timeline: per valve a status strip and its fault episodes (inline SVG).

The strip is decimated to at most :data:`BUCKETS` time buckets per valve;
in each bucket the worst status wins (a seen fault, then an error, a
carried fault, undetermined, healthy; no unit at all is "no data"), and
consecutive buckets won by the same unit and status are one cell, a link to
that unit's report. So the figure stays a few hundred elements for any
number of units. Episodes are bars from onset to repair (or to the last
unit that carried them, hatched where no unit saw them), with their size
trend drawn inside when it grows; bars closer than a pixel are drawn as
one bar that says how many episodes it holds.
"""

from __future__ import annotations

import datetime as _dt
import html
import math
from dataclasses import dataclass
from urllib.parse import quote

from rcatool.model.faults import CAUSES
from rcatool.report.batch_data import decimate
from rcatool.report.batch_history import Axis, Chain, Segment
from rcatool.report.format import fmt_pct, fmt_quantity
from rcatool.report.palette import CAUSE_COLOURS, STATUS_COLOURS, cause_colour

__all__ = ["BUCKETS", "Cell", "strip_cells", "render_timeline", "legend_html", "href",
           "chain_title", "size_text"]

#: Time buckets of a strip (about its width in pixels).
BUCKETS = 480
WIDTH = 1000           # SVG user units (px at 100 %)
LEFT = 150             # label column [px]
RIGHT = 8              # right margin [px]
LANE_H = 18            # one episode lane [px]
STRIP_H = 16           # the status strip [px]
GAP = 14               # between valves [px]
AXIS_H = 22            # the time axis' labels [px]
MAX_LANES = 3          # episode lanes per valve (overlapping episodes of different causes)
TREND_VERTICES = 200   # at most this many points of a size-trend line

_RANK = {"no data": 0, "healthy": 1, "undetermined": 2, "carried": 3, "error": 4, "faulty": 5}


def href(report: str) -> str:
    """A report path as a relative URL (attribute-escaped)."""
    return html.escape(quote(report, safe="/=+"))


@dataclass(frozen=True)
class Cell:
    """Buckets ``[b0, b1)`` of a strip with one status, one cause and one unit to open."""

    b0: int
    b1: int
    status: str
    cause: str | None
    carried: bool
    segment: Segment | None


def strip_cells(segments: list[Segment], lo: float, hi: float,
                buckets: int = BUCKETS) -> list[Cell]:
    """The strip's cells: per bucket the worst status (ties: the longest, then the latest unit)."""
    width = (hi - lo) / buckets
    best: list[tuple | None] = [None] * buckets
    for s in segments:
        if s.x1 < lo or s.x0 > hi:
            continue
        rank = _RANK["carried" if s.carried else s.status]
        i0 = min(max(int((s.x0 - lo) / width), 0), buckets - 1)
        i1 = min(max(int(math.ceil((s.x1 - lo) / width)), i0 + 1), buckets)
        for i in range(i0, i1):
            b_lo = lo + i * width
            cover = min(s.x1, b_lo + width) - max(s.x0, b_lo)
            key = (rank, cover, s.x0)
            cur = best[i]
            if cur is None or key > cur[0]:
                best[i] = (key, s)
    cells: list[Cell] = []
    for i, item in enumerate(best):
        seg = item[1] if item else None
        status = seg.status if seg else "no data"
        cause = seg.cause if seg else None
        carried = bool(seg and seg.carried)
        uid = seg.unit.id if seg else None
        if cells:
            c = cells[-1]
            same_unit = (c.segment.unit.id if c.segment else None) == uid
            if c.status == status and c.cause == cause and c.carried == carried and same_unit:
                cells[-1] = Cell(c.b0, i + 1, status, cause, carried, c.segment)
                continue
        cells.append(Cell(i, i + 1, status, cause, carried, seg))
    return cells


# =========================================================================== drawing

def _px(x: float, axis: Axis) -> float:
    return LEFT + (x - axis.lo) / (axis.hi - axis.lo) * (WIDTH - LEFT - RIGHT)


def _carry_fill(cause: str | None) -> str:
    """The hatch pattern of a carried fault of this cause (defined in :func:`_defs`)."""
    return f"url(#carry-{cause if cause in CAUSE_COLOURS else 'unknown'})"


def _fill(status: str, cause: str | None, carried: bool) -> str:
    if status == "faulty":
        return _carry_fill(cause) if carried else cause_colour(cause)
    if status == "no data":
        return "url(#nodata)"
    return STATUS_COLOURS.get(status, STATUS_COLOURS["no data"])


def _cell_title(c: Cell, axis: Axis, x0: float, x1: float) -> str:
    if c.segment is None:
        return f"no data, {axis.label(x0)} to {axis.label(x1)}"
    u = c.segment.unit
    what = c.status
    if c.status == "faulty":
        what = f"faulty: {c.cause or 'cause not narrowed'}"
        if c.carried:
            what += " (carried: this log's baseline already held it)"
    where = u.input + (f" window #{u.window}" if u.window is not None else "")
    return f"{where}: {what} ({axis.label(x0)} to {axis.label(x1)})"


def _defs() -> str:
    pats = [('<pattern id="nodata" width="6" height="6" patternUnits="userSpaceOnUse" '
             'patternTransform="rotate(45)"><rect width="6" height="6" fill="#fff"/>'
             '<line x1="0" y1="0" x2="0" y2="6" stroke="#c8cdd2" stroke-width="2"/></pattern>')]
    for cid, col in list(CAUSE_COLOURS.items()) + [("unknown", cause_colour(None))]:
        pats.append(f'<pattern id="carry-{cid}" width="6" height="6" patternUnits="userSpaceOnUse" '
                    f'patternTransform="rotate(45)"><rect width="6" height="6" fill="#fff"/>'
                    f'<line x1="0" y1="0" x2="0" y2="6" stroke="{col}" stroke-width="3.2"/>'
                    "</pattern>")
    return "<defs>" + "".join(pats) + "</defs>"


def _strip_svg(cells: list[Cell], axis: Axis, y: float, buckets: int) -> list[str]:
    out = []
    span = axis.hi - axis.lo
    for c in cells:
        x0 = axis.lo + span * c.b0 / buckets
        x1 = axis.lo + span * c.b1 / buckets
        px0, px1 = _px(x0, axis), _px(x1, axis)
        rect = (f'<rect x="{px0:.1f}" y="{y:.1f}" width="{max(px1 - px0, 0.6):.1f}" '
                f'height="{STRIP_H}" fill="{_fill(c.status, c.cause, c.carried)}" '
                f'data-status="{html.escape(c.status)}">'
                f"<title>{html.escape(_cell_title(c, axis, x0, x1))}</title></rect>")
        rep = c.segment.unit.report if c.segment else ""
        out.append(f'<a href="{href(rep)}" class="cell">{rect}</a>' if rep else rect)
    return out


def size_text(value: float | None, unit: str, rel: float | None = None) -> str:
    """A change with its unit and, when known, relative to nominal: ``-20 kPa (-33 %)``."""
    if value is None:
        return "size n/a"
    text = fmt_quantity(value, unit, signed=True)
    if rel is not None and math.isfinite(rel):
        text += f" ({fmt_pct(rel, signed=True)})"
    return text


def chain_title(c: Chain, axis: Axis) -> str:
    """One episode in words (tooltip and work list)."""
    e = c.latest
    cause = CAUSES[c.cause].title if c.cause in CAUSES else "cause not narrowed"
    parts = [f"{c.valve} valve: {cause}", f"since {axis.label(c.x_start)}"]
    if c.returned:
        parts.append(f"back to nominal at {axis.label(c.x_seen)} (a later log's opposite change)")
    elif c.ended:
        parts.append(f"repaired at {axis.label(c.x_seen)}")
    elif c.x_last > c.x_seen:
        parts.append(f"last seen {axis.label(c.x_seen)}, carried to {axis.label(c.x_last)}")
    size = size_text(c.size, e.unit, c.relative)
    if e.change_std is not None:
        size += f" ± {fmt_quantity(e.change_std, e.unit)} (1σ)"
    parts.append(f"size {size}")
    if c.growing:
        parts.append(f"growing from {fmt_quantity(c.trend[0][1], e.unit, signed=True)}")
    if c.pieces > 1:
        parts.append(f"size composed over {c.pieces} logs, each against its own baseline")
    if c.sightings > 1:
        parts.append(f"seen by {c.sightings} units")
    return "; ".join(parts)


@dataclass(frozen=True)
class _Bar:
    chains: tuple[Chain, ...]
    px0: float
    px1: float
    lane: int


def _bars(chains: list[Chain], axis: Axis) -> list[_Bar]:
    """Chains as bars: ones closer than a pixel merged, overlaps on separate lanes."""
    groups: list[list] = []
    for c in chains:
        p0, p1 = _px(c.x_start, axis), _px(c.x_last, axis)
        if groups and groups[-1][0][0].cause == c.cause and p0 <= groups[-1][2] + 1.0:
            g = groups[-1]
            g[0].append(c)
            g[2] = max(g[2], p1)
            continue
        groups.append([[c], p0, p1])
    lanes_end: list[float] = []
    bars = []
    for members, p0, p1 in groups:
        lane = next((i for i, end in enumerate(lanes_end) if p0 >= end + 1.0), None)
        if lane is None:
            lane = len(lanes_end) if len(lanes_end) < MAX_LANES else MAX_LANES - 1
            if lane == len(lanes_end):
                lanes_end.append(p1)
        lanes_end[lane] = max(lanes_end[lane], p1)
        bars.append(_Bar(tuple(members), p0, max(p1, p0 + 2.0), lane))
    return bars


def _bar_svg(b: _Bar, axis: Axis, y: float) -> str:
    c = b.chains[0]
    col = cause_colour(c.cause)
    yb = y + b.lane * LANE_H + 2
    h = LANE_H - 4
    parts = []
    if len(b.chains) == 1:
        seen1 = _px(c.x_seen, axis)
        parts.append(f'<rect x="{b.px0:.1f}" y="{yb:.1f}" width="{max(seen1 - b.px0, 2.0):.1f}" '
                     f'height="{h}" rx="3" fill="{col}"/>')
        if c.x_last > c.x_seen:
            parts.append(f'<rect x="{seen1:.1f}" y="{yb:.1f}" width="{b.px1 - seen1:.1f}" '
                         f'height="{h}" rx="3" fill="{_carry_fill(c.cause)}" '
                         f'stroke="{col}" stroke-width="1"/>')
        if c.ended and seen1 - b.px0 >= 6.0:  # the repair the data showed (on bars wide enough)
            parts.append(f'<rect x="{max(seen1 - 2.5, b.px0):.1f}" y="{yb - 1:.1f}" width="2.5" '
                         f'height="{h + 2}" class="repair"/>')
        if c.growing:
            parts.append(_trend_svg(c, axis, yb, h))
        label = size_text(c.size, c.latest.unit)
        if b.px1 - b.px0 > 7 * len(label) + 16:
            parts.append(f'<text x="{b.px0 + 4:.1f}" y="{yb + h - 4:.1f}" class="barlabel">'
                         f"{html.escape(label)}{' ↗' if c.growing else ''}</text>")
        title = chain_title(c, axis)
    else:
        parts.append(f'<rect x="{b.px0:.1f}" y="{yb:.1f}" width="{b.px1 - b.px0:.1f}" '
                     f'height="{h}" rx="3" fill="{col}" fill-opacity="0.75"/>')
        title = (f"{len(b.chains)} {c.cause or 'unnarrowed'} episodes on the {c.valve} valve, "
                 f"{axis.label(b.chains[0].x_start)} to {axis.label(b.chains[-1].x_last)}")
        if b.px1 - b.px0 > 40:
            parts.append(f'<text x="{b.px0 + 4:.1f}" y="{yb + h - 4:.1f}" class="barlabel">'
                         f"×{len(b.chains)}</text>")
    rep = b.chains[-1].last_unit.report
    body = "".join(parts) + f"<title>{html.escape(title)}</title>"
    kind = "ended" if all(ch.ended for ch in b.chains) else "open"
    inner = (f'<g class="episode {kind}" data-valve="{c.valve}" data-cause="{c.cause or ""}">'
             f"{body}</g>")
    return f'<a href="{href(rep)}">{inner}</a>' if rep else inner


def _trend_svg(c: Chain, axis: Axis, y: float, h: float) -> str:
    pts = decimate(c.trend, TREND_VERTICES)
    top = max(abs(v) for _, v in pts) or 1.0
    xy = " ".join(f"{_px(x, axis):.1f},{y + h - 1 - (h - 2) * abs(v) / top:.1f}" for x, v in pts)
    return f'<polyline points="{xy}" class="trend"/>'


def _ticks(axis: Axis) -> list[tuple[float, str]]:
    if axis.kind == "order":
        n = len(axis.slots) or int(axis.hi - axis.lo)
        step = max(1, int(math.ceil(n / 10)))
        return [(i + 0.5, f"#{i + 1}") for i in range(0, n, step)]
    span = axis.hi - axis.lo
    steps = [60, 300, 900, 1800, 3600, 3 * 3600, 6 * 3600, 12 * 3600, 86400, 2 * 86400,
             7 * 86400, 14 * 86400, 28 * 86400, 91 * 86400, 365 * 86400]
    step = next((s for s in steps if span / s <= 8), steps[-1])
    off = axis.utc_offset_s
    first = math.ceil((axis.lo + off) / step) * step - off
    tz = _dt.timezone(_dt.timedelta(seconds=off))
    fmt = "%Y-%m-%d" if step >= 86400 else ("%m-%d %H:%M" if span > 86400 else "%H:%M")
    out = []
    x = first
    while x <= axis.hi + 1e-6:
        out.append((x, _dt.datetime.fromtimestamp(x, tz).strftime(fmt)))
        x += step
    return out


def render_timeline(axis: Axis, valves: list[str], strips: dict[str, list[Cell]],
                    chains: dict[str, list[Chain]], buckets: int = BUCKETS) -> str:
    """The timeline figure: per valve its episode lanes over its status strip, then the axis."""
    body: list[str] = []
    y = 4.0
    for v in valves:
        bars = _bars(chains.get(v, []), axis)
        lanes = max([b.lane + 1 for b in bars] + [1])
        body.append(f'<g class="valve" data-valve="{v}">')
        y_mid = y + (lanes * LANE_H + 2 + STRIP_H) / 2
        body.append(f'<text x="4" y="{y_mid + 4:.1f}" class="vlabel">{v.capitalize()} valve</text>')
        body.append(f'<text x="{LEFT - 6}" y="{y + LANE_H - 5:.1f}" class="vsub">episodes</text>')
        for b in bars:
            body.append(_bar_svg(b, axis, y))
        y += lanes * LANE_H + 2
        body.append(f'<text x="{LEFT - 6}" y="{y + STRIP_H - 4:.1f}" class="vsub">status</text>')
        body.append('<g class="strip" shape-rendering="crispEdges">')
        body.extend(_strip_svg(strips.get(v, []), axis, y, buckets))
        body.append("</g></g>")
        y += STRIP_H + GAP
    y_axis = y - GAP + 4
    body.append(f'<line x1="{LEFT}" x2="{WIDTH - RIGHT}" y1="{y_axis:.1f}" y2="{y_axis:.1f}" '
                'class="axis"/>')
    grid = []
    for x, text in _ticks(axis):
        px = _px(x, axis)
        if px < LEFT - 0.5 or px > WIDTH - RIGHT + 0.5:
            continue
        grid.append(f'<line x1="{px:.1f}" x2="{px:.1f}" y1="4" y2="{y_axis + 4:.1f}" '
                    'class="grid"/>')
        anchor = "end" if px > WIDTH - RIGHT - 40 else "start" if px < LEFT + 40 else "middle"
        body.append(f'<text x="{px:.1f}" y="{y_axis + 16:.1f}" class="tick" '
                    f'text-anchor="{anchor}">{html.escape(text)}</text>')
    body[:0] = grid     # under the cells and bars
    height = y_axis + AXIS_H
    return (f'<svg id="timeline-svg" viewBox="0 0 {WIDTH} {height:.0f}" width="100%" '
            f'role="img" aria-label="status and fault episodes of each valve over time">'
            f"{_defs()}{''.join(body)}</svg>")


def legend_html(unknown_cause: bool = False) -> str:
    """The timeline's legend: every cause's colour, then the other statuses."""
    items = [f'<span><i style="background:{col}"></i>{html.escape(cid)} '
             f"<small>{html.escape(CAUSES[cid].title)}</small></span>"
             for cid, col in CAUSE_COLOURS.items()]
    if unknown_cause:
        items.append(f'<span><i style="background:{cause_colour(None)}"></i>faulty, cause not '
                     "narrowed</span>")
    items.append('<span><i class="sw-carried"></i>fault carried: not seen, the log\'s baseline '
                 "already held it</span>")
    items.append('<span><i class="sw-repair"></i>repair seen (episode ended)</span>')
    for st in ("healthy", "undetermined", "error"):
        items.append(f'<span><i style="background:{STATUS_COLOURS[st]}"></i>{st}</span>')
    items.append('<span><i class="sw-nodata"></i>no data</span>')
    return '<p class="legend">' + "".join(items) + "</p>"
