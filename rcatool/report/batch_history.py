"""A plant's history from a batch: units on one time axis, each valve's fault episodes across units.

Time axis (:func:`place_units`)
    Each unit is placed by its log's timestamps; without them by its input's
    hive partition values (``date=2026-03-01``, ``.../hour=05``: the file is
    taken to start at its partition's start); when neither dates every unit,
    by input order (one slot per input, its windows within it by their
    seconds). :attr:`Axis.note` says which, for the page.

Episodes across units (:func:`valve_history`)
    Every unit is diagnosed on its own, against its own first part as the
    healthy baseline. A fault still active at the end of one log is part of
    the next log's baseline, so the next log usually calls the valve healthy
    and reports no episode: it cannot see the fault, which does not mean it
    was repaired. So an episode stays *open* until a unit reports it ended
    (the valve returned to nominal); the units after its last sighting carry
    it (shown hatched). An episode of the same valve and cause seen again,
    in the same unit's overlapping window or in a later unit while it is
    open, continues it. A later log measures its change against a baseline
    that already held the fault, so its size adds to the episode's
    (relative changes multiply, :func:`compose`): an incipient fault cut into
    hourly files grows hour by hour, and a later log's opposite change that
    brings the size back near nominal is the repair. A repair between two
    logs, or inside a later log's baseline, is not visible in the data: such
    an episode stays open, and the page says since when it was last seen. On an
    input-order axis the inputs are not known to follow each other: there an
    episode is carried and continued only within its own input (its windows).
"""

from __future__ import annotations

import bisect
import datetime as _dt
import itertools
from dataclasses import dataclass, field

from rcatool.report.batch_data import EpisodeView, UnitView, epoch_of, partition_time

__all__ = ["Axis", "Placed", "Chain", "Segment", "place_units", "valve_history",
           "valve_segments", "latest_units", "compose", "RETURN_FRACTION"]

#: Episodes closer than this fraction of the axis span are the same one seen twice.
JOIN_FRACTION = 0.005


@dataclass(frozen=True)
class Axis:
    """The common axis of a batch's units.

    ``kind`` is ``time`` (x = UTC epoch seconds [s]) or ``order`` (x = input
    index + the fraction of that input's span [-]); ``source`` is
    ``timestamps``, ``partitions`` or ``order``; ``utc_offset_s`` [s] is the
    offset the logs' own timestamps carry (labels are shown in it).
    """

    kind: str
    source: str
    lo: float
    hi: float
    note: str
    utc_offset_s: float = 0.0
    unplaced: int = 0
    slots: tuple[str, ...] = ()

    def label(self, x: float, with_date: bool = True) -> str:
        """A position as a person reads it: a timestamp in the logs' offset, or the input slot."""
        if self.kind == "order":
            i = min(max(int(x), 0), max(len(self.slots) - 1, 0))
            return f"input #{i + 1}" + (f" ({self.slots[i]})" if self.slots else "")
        tz = _dt.timezone(_dt.timedelta(seconds=self.utc_offset_s))
        t = _dt.datetime.fromtimestamp(x, tz)
        return t.strftime("%Y-%m-%d %H:%M" if with_date else "%H:%M") + f" {_tz_name(tz)}"


def _tz_name(tz) -> str:
    off = tz.utcoffset(None).total_seconds()
    if off == 0:
        return "UTC"
    sign = "+" if off > 0 else "-"
    h, m = divmod(int(abs(off)) // 60, 60)
    return f"UTC{sign}{h:02d}:{m:02d}"


@dataclass(frozen=True)
class Placed:
    """A unit on the axis: it covers ``[x0, x1]``; its log second ``t`` is at ``offset + scale t``.

    ``vague``: an unreadable file placed only by its partition's whole span
    (where in that span its data lay is unknown); only placed where no other
    unit covers any of that span (say, a missing day among daily files).
    """

    unit: UnitView
    x0: float
    x1: float
    offset: float
    scale: float
    vague: bool = False

    def x(self, t_s: float) -> float:
        return self.offset + self.scale * t_s


def place_units(units: list[UnitView]) -> tuple[Axis, list[Placed]]:
    """The axis and the placed units (in time order); units that cannot be placed are left out."""
    ran = [u for u in units if u.start_s is not None and u.end_s is not None]
    parts = {u.id: partition_time(u.partitions) for u in units}
    stamped = [u for u in ran if epoch_of(u.start_at) is not None]
    if ran and len(stamped) == len(ran):
        source = "timestamps"
    elif (ran and all(epoch_of(u.start_at) is not None or parts[u.id] for u in ran)) or \
            (not ran and units and all(parts[u.id] for u in units)):
        source = "partitions"
    else:
        source = "order"
    placed = _place_in_order(units) if source == "order" else _place_in_time(units, parts)
    placed.sort(key=lambda p: (p.x0, p.x1, p.unit.order, p.unit.window or 0))
    lo = min((p.x0 for p in placed), default=0.0)
    hi = max((p.x1 for p in placed), default=1.0)
    if hi <= lo:
        hi = lo + 1.0
    unplaced = len(units) - len(placed)
    offset = _common_offset([u.start_at for u in stamped])
    by_part = sum(1 for u in ran if epoch_of(u.start_at) is None)
    if source == "timestamps":
        tz = _dt.timezone(_dt.timedelta(seconds=offset))
        note = f"Time axis: the logs' own timestamps ({_tz_name(tz)})."
    elif source == "partitions":
        note = ("Time axis: the logs' timestamps where they have them, else their hive partition "
                f"values ({by_part} of {len(ran)} logs without timestamps are taken to start at "
                "their partition's start).")
    else:
        n_inputs = len({u.order for u in units})
        note = ("Time axis: input order. Not every log has timestamps or date partition values, "
                f"so each of the {n_inputs} inputs takes one slot (in batch order) and its "
                "windows sit within it by their seconds; slot widths are not durations.")
    if unplaced:
        note += (f" {unplaced} unreadable unit(s) are not on the timeline: they carry no time, "
                 "or only a partition that other units cover (see Errors).")
    slots: tuple[str, ...] = ()
    if source == "order":
        names: dict[int, str] = {}
        for u in units:
            names.setdefault(u.order, u.input)
        slots = tuple(names[i] for i in sorted(names))
    axis = Axis(kind="order" if source == "order" else "time", source=source, lo=lo, hi=hi,
                note=note, utc_offset_s=offset if source != "order" else 0.0,
                unplaced=unplaced, slots=slots)
    return axis, placed


def _common_offset(stamps) -> float:
    offsets = set()
    for s in stamps:
        try:
            t = _dt.datetime.fromisoformat(str(s).replace("Z", "+00:00"))
        except ValueError:
            continue
        offsets.add(t.utcoffset().total_seconds() if t.utcoffset() is not None else 0.0)
        if len(offsets) > 1:
            return 0.0
    return offsets.pop() if offsets else 0.0


def _place_in_time(units: list[UnitView], parts: dict) -> list[Placed]:
    first: dict[int, float] = {}
    for u in units:
        if u.start_s is not None:
            first[u.order] = min(first.get(u.order, u.start_s), u.start_s)
    out: list[Placed] = []
    vague: list[Placed] = []
    for u in units:
        start = epoch_of(u.start_at)
        if start is not None and u.start_s is not None and u.end_s is not None:
            t0 = start - u.start_s
            out.append(Placed(u, start, t0 + u.end_s, t0, 1.0))
            continue
        part = parts[u.id]
        if part is None:
            continue
        p0, length = part
        if u.start_s is not None and u.end_s is not None:
            t0 = p0 - first[u.order]
            out.append(Placed(u, t0 + u.start_s, t0 + u.end_s, t0, 1.0))
        else:  # an unreadable file: its partition's time, when no other unit tells that time
            vague.append(Placed(u, p0, p0 + length, p0, 1.0, vague=True))
    spans = sorted((p.x0, p.x1) for p in out)
    starts = [a for a, _ in spans]
    reach = list(itertools.accumulate((b for _, b in spans), max))
    for p in vague:
        k = bisect.bisect_left(starts, p.x1)          # units starting before its end
        if k == 0 or reach[k - 1] <= p.x0:            # ... none reaching into it
            out.append(p)
    return out


def _place_in_order(units: list[UnitView]) -> list[Placed]:
    span: dict[int, list[float]] = {}
    for u in units:
        if u.start_s is not None and u.end_s is not None:
            a, b = span.get(u.order, [u.start_s, u.end_s])
            span[u.order] = [min(a, u.start_s), max(b, u.end_s)]
    out = []
    for u in units:
        i = float(u.order)
        if u.order in span and u.start_s is not None and u.end_s is not None:
            a, b = span[u.order]
            scale = 1.0 / (b - a) if b > a else 0.0
            offset = i - a * scale
            x0, x1 = offset + scale * u.start_s, offset + scale * u.end_s
            if scale == 0.0:
                x0, x1 = i, i + 1.0
            out.append(Placed(u, x0, x1, offset, scale))
        else:
            out.append(Placed(u, i, i + 1.0, i, 0.0))
    return out


# =========================================================================== episodes

@dataclass
class Chain:
    """One fault episode of one valve across the units that saw or carried it.

    ``x_start`` is the onset, ``x_seen`` the last time a unit saw it (its end
    when repaired), ``x_last`` the end of the last unit it is carried
    through; ``ended`` tells a seen repair at ``x_seen`` (``returned``: by a
    later log's opposite change, see :func:`valve_history`). ``size`` [the
    cause's unit] is the change from nominal composed over the logs that saw
    it (``pieces``), ``trend`` its ``(x, size)`` history; ``latest`` the
    last sighting. ``carried`` lists the ``(x0, x1, unit)`` stretches of
    units that did not see it.
    """

    valve: str
    cause: str | None
    x_start: float
    x_seen: float
    x_last: float
    ended: bool
    latest: EpisodeView
    first_unit: UnitView
    last_unit: UnitView
    first: EpisodeView
    size: float | None = None
    nominal: float | None = None
    prior: float = 0.0
    pieces: int = 1
    returned: bool = False
    trend: list[tuple[float, float]] = field(default_factory=list)
    carried: list[tuple[float, float, UnitView]] = field(default_factory=list)
    returns: list[tuple[str, float]] = field(default_factory=list)
    sightings: int = 1

    @property
    def open(self) -> bool:
        """Not seen ended: the valve is taken to be faulty still."""
        return not self.ended

    @property
    def relative(self) -> float | None:
        """``size`` relative to the nominal value [-]."""
        return self.size / self.nominal if self.size is not None and self.nominal else None

    @property
    def growing(self) -> bool:
        """The size grew over the episode by more than twice its 1-sigma (and 5 %)."""
        if len(self.trend) < 2:
            return False
        a, b = abs(self.trend[0][1]), abs(self.trend[-1][1])
        std = self.latest.change_std or 0.0
        return b - a > max(2.0 * std, 0.05 * max(a, 1e-300))


#: A later log's change that brings the composed size within this fraction of nominal is a repair.
RETURN_FRACTION = 0.25


def _nominal(e: EpisodeView) -> float | None:
    if e.estimated_change and e.relative_change:
        return e.estimated_change / e.relative_change
    return None


def compose(prior: float, change: float, nominal: float | None) -> float:
    """The change from nominal after ``change`` on top of ``prior`` [unit].

    A log's change is relative to its own baseline, which may hold the
    ``prior`` change; relative changes multiply (``(1+a)(1+b)-1``: a flow gain
    ``sqrt(dP)`` or a stiffness scales), so ``-33 %`` then ``+50 %`` is back at
    nominal. Without a nominal value the changes add.
    """
    if nominal:
        return prior + change + prior * change / nominal
    return prior + change


def _synthetic_episode(u: UnitView, valve: str) -> EpisodeView | None:
    """A faulty verdict without an episode list (older records): active from its onset."""
    v = u.valve(valve)
    if v is None or v.status != "faulty":
        return None
    onset = v.onset_s if v.onset_s is not None else v.detection_s
    if onset is None:
        onset = u.start_s if u.start_s is not None else 0.0
    return EpisodeView(valve=valve, cause=v.cause, kind="abrupt", active=True, onset_s=onset,
                       end_s=None, estimated_change=v.estimated_change,
                       change_std=v.change_std, relative_change=v.relative_change,
                       unit=v.unit, confidence=v.confidence, ambiguous_with=v.ambiguous_with,
                       trend=((onset, v.estimated_change),) if v.estimated_change is not None
                       else (), onset_at=v.onset_at)


def _episodes_of(u: UnitView, valve: str) -> list[EpisodeView]:
    eps = sorted((e for e in u.episodes if e.valve == valve), key=lambda e: e.onset_s)
    v = u.valve(valve)
    if v is not None and v.status == "faulty" and not any(e.active for e in eps):
        syn = _synthetic_episode(u, valve)
        if syn is not None:
            eps.append(syn)
    return eps


def valve_history(placed: list[Placed], valve: str, axis: Axis) -> list[Chain]:
    """The valve's fault episodes across the batch, in onset order.

    See the module docstring. A sighting continues a chain in one of two
    ways: a *second view* (a unit that began before the chain was last seen,
    e.g. an overlapping window) replaces the latest sighting's size; a *later
    log* (it began after, so its baseline held the fault) adds its change on
    top (:func:`compose`). A later log's change that brings the composed size
    back within :data:`RETURN_FRACTION` of nominal is the repair: the chain
    ends at its onset, and that sighting is not drawn as a fault.
    """
    tol = JOIN_FRACTION * (axis.hi - axis.lo)
    in_time = axis.kind == "time"
    chains: list[Chain] = []
    for p in placed:
        u = p.unit
        v = u.valve(valve)
        touched: set[int] = set()
        if v is not None:   # a confirmed episode stands whatever else the unit could not judge
            for e in _episodes_of(u, valve):
                xs = p.x(e.onset_s)
                xe = p.x(e.end_s) if e.end_s is not None else p.x1
                c = _match([c for c in chains if in_time or c.last_unit.order == u.order],
                           e.cause, xs, p.x0, tol)
                if c is None:
                    c = Chain(valve=valve, cause=e.cause, x_start=xs, x_seen=xe, x_last=xe,
                              ended=not e.active, latest=e, first_unit=u, last_unit=u, first=e,
                              size=e.estimated_change, nominal=_nominal(e),
                              trend=[(p.x(t), ch) for t, ch in e.trend] or (
                                  [(xs, e.estimated_change)]
                                  if e.estimated_change is not None else []))
                    chains.append(c)
                else:
                    _continue(c, p, e, xs, xe, later=p.x0 >= c.x_seen - tol)
                touched.add(id(c))
        for c in chains:  # open episodes this unit did not see: carried through it
            if c.open and id(c) not in touched and p.x1 > c.x_last and \
                    (in_time or c.last_unit.order == u.order):
                if v is not None:   # an unreadable file saw nothing: its error shows there
                    c.carried.append((max(p.x0, c.x_last), p.x1, u))
                c.x_last = p.x1
    return sorted(chains, key=lambda c: c.x_start)


def _continue(c: Chain, p: Placed, e: EpisodeView, xs: float, xe: float, later: bool) -> None:
    """Add sighting ``e`` (in unit ``p``) to chain ``c``: a later log's change or a second view."""
    _trim_carried(c, xs)
    c.nominal = c.nominal or _nominal(e)
    change = e.estimated_change
    if later and c.open:
        if xs > c.x_last:   # this log's baseline held the fault: carried until it sees it again
            c.carried.append((c.x_last, xs, p.unit))
            c.x_last = xs
        before = c.size
        prior = before if before is not None else 0.0
        after = compose(prior, change, c.nominal) if change is not None else before
        if before and after is not None and abs(after) <= RETURN_FRACTION * abs(before):
            c.ended = c.returned = True          # back near nominal: the repair
            c.x_seen = c.x_last = xs
            c.last_unit = p.unit
            c.returns.append((p.unit.id, e.onset_s))
            c.trend.append((xs, after))
            return
        c.prior, c.pieces = prior, c.pieces + 1
    else:
        prior = c.prior
    if change is not None:
        c.size = compose(prior, change, c.nominal)
    pts = [(p.x(t), compose(prior, ch, c.nominal)) for t, ch in e.trend]
    if not pts and c.size is not None:
        pts = [(xs, c.size)]
    c.trend = _merge_trend(c.trend, pts)
    c.x_start = min(c.x_start, xs)
    c.x_seen = max(c.x_seen, xe)
    c.x_last = max(c.x_last, xe)
    c.ended = not e.active
    c.latest, c.last_unit = e, p.unit
    c.sightings += 1


def _match(chains: list[Chain], cause, xs: float, x0: float, tol: float) -> Chain | None:
    """The chain a sighting continues: an open one of its cause, or an ended one it views again."""
    for c in reversed(chains):
        if c.cause != cause:
            continue
        if c.open or (xs <= c.x_seen + tol and x0 < c.x_seen - tol):
            return c
    return None


def _trim_carried(c: Chain, xs: float) -> None:
    """A carried stretch the chain is seen again in is no longer carried (time-ordered list)."""
    while c.carried and c.carried[-1][1] > xs:
        c.carried.pop()


def _merge_trend(old, new):
    if not new:
        return old
    last = old[-1][0] if old else float("-inf")
    return old + [pt for pt in new if pt[0] > last]


def latest_units(placed: list[Placed], valve: str) -> list[Placed]:
    """The placed units that end last for this valve (several for overlapping windows)."""
    with_valve = [p for p in placed if p.unit.valve(valve) is not None]
    if not with_valve:
        return []
    end = max(p.x1 for p in with_valve)
    return [p for p in with_valve if p.x1 == end]


# =========================================================================== status over time

@dataclass(frozen=True)
class Segment:
    """A stretch ``[x0, x1]`` of one valve's status, from one unit.

    ``carried``: a fault the unit did not see (see :class:`Chain`).
    """

    x0: float
    x1: float
    status: str
    cause: str | None
    unit: UnitView
    carried: bool = False


def valve_segments(placed: list[Placed], valve: str, chains: list[Chain]) -> list[Segment]:
    """Every unit's status stretches for the valve, the episodes in them, the carried parts."""
    returns = {r for c in chains for r in c.returns}
    segs: list[Segment] = []
    for p in placed:
        u = p.unit
        v = u.valve(valve)
        if v is None:
            if u.status == "error":
                segs.append(Segment(p.x0, p.x1, "error", None, u))
            continue
        base = "healthy" if v.status == "faulty" else v.status
        segs.append(Segment(p.x0, p.x1, base, None, u))
        if v.status == "undetermined":
            continue
        for e in _episodes_of(u, valve):
            if (u.id, e.onset_s) in returns:     # a later log's view of the repair
                continue
            xs = max(p.x(e.onset_s), p.x0)
            xe = min(p.x(e.end_s), p.x1) if e.end_s is not None else p.x1
            segs.append(Segment(xs, max(xe, xs), "faulty", e.cause, u))
    for c in chains:
        for a, b, u in c.carried:
            segs.append(Segment(a, b, "faulty", c.cause, u, carried=True))
    return segs
