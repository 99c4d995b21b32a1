"""The batch overview's plain data: one :class:`UnitView` per unit of work.

A batch unit (a log, or a window of one) is known to the overview page
through two plain-dict sources, both built from the unit's
:meth:`rcatool.diagnosis.result.Diagnosis.to_report` dict by the batch runner:

- its summary rows, one per valve (the columns of
  :data:`rcatool.engine.batch.SUMMARY_COLUMNS`): verdict, cause, size, times;
- its *overview* (:func:`unit_overview`, kept in the unit record
  ``units/<unit>.json``): the fault episodes with onset, end and size trend,
  and the full data-quality warnings.

:func:`build_units` joins the two into frozen views, with each input's path
relative to the batch's input root and its hive partition values, so the
page code never touches a report or an HTML file.
"""

from __future__ import annotations

import datetime as _dt
import math
import os
import re
from dataclasses import dataclass

__all__ = ["EpisodeView", "ValveView", "UnitView", "unit_overview", "build_units", "unit_status",
           "decimate", "relative_input", "partition_time", "epoch_of", "TREND_POINTS", "VALVES"]

#: Size estimates kept per episode in the unit record (first, last and evenly spaced between).
TREND_POINTS = 24
#: The valves, in the order the page shows them.
VALVES = ("process", "utility")


# =========================================================================== from the report

def unit_overview(report: dict) -> dict:
    """What the overview page needs of a unit's report beyond its summary rows (JSON-able).

    ``{"episodes": [...], "warnings": [...]}``: every fault episode, compacted
    (onset, end, size with its 1-sigma, confidence and at most
    :data:`TREND_POINTS` size estimates ``[time_s, change]``), and the
    data-quality warnings as a list (the summary rows join them into one text).
    """
    episodes = [_compact_episode(e) for e in report.get("episodes") or []]
    warnings = [str(w) for w in (report.get("data_quality") or {}).get("warnings") or []]
    return {"episodes": episodes, "warnings": warnings}


def _compact_episode(e: dict) -> dict:
    trend = [p for p in e.get("trend") or [] if _finite(p.get("estimated_change"))]
    return {"valve": e.get("valve"), "cause": e.get("cause"), "kind": e.get("kind") or "abrupt",
            "status": e.get("status") or "active",
            "onset_s": _num(e.get("onset_s")), "onset_at": e.get("onset_at"),
            "end_s": _num(e.get("end_s")), "end_at": e.get("end_at"),
            "estimated_change": _num(e.get("estimated_change")),
            "change_std": _num(e.get("change_std")),
            "relative_change": _num(e.get("relative_change")), "unit": e.get("unit") or "",
            "confidence": _num(e.get("confidence")),
            "ambiguous_with": list(e.get("ambiguous_with") or []),
            "trend": [[float(p["time_s"]), float(p["estimated_change"])]
                      for p in decimate(trend, TREND_POINTS)]}


def decimate(items: list, n: int) -> list:
    """At most ``n`` items: the first, the last and evenly spaced ones between."""
    if len(items) <= n:
        return list(items)
    idx = sorted({round(i * (len(items) - 1) / (n - 1)) for i in range(n)})
    return [items[i] for i in idx]


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _num(x) -> float | None:
    return float(x) if _finite(x) else None


# =========================================================================== views

@dataclass(frozen=True)
class EpisodeView:
    """One fault episode as one unit reported it (times in the unit's log seconds [s]).

    ``end_s`` is None while the episode is still active at the unit's end;
    ``trend`` holds ``(time_s, estimated_change)`` pairs [s, ``unit``].
    """

    valve: str
    cause: str | None
    kind: str
    active: bool
    onset_s: float
    end_s: float | None
    estimated_change: float | None
    change_std: float | None
    relative_change: float | None
    unit: str
    confidence: float | None
    ambiguous_with: tuple[str, ...] = ()
    trend: tuple[tuple[float, float], ...] = ()
    onset_at: str | None = None
    end_at: str | None = None


@dataclass(frozen=True)
class ValveView:
    """One valve's verdict in one unit (its summary row): the state at the unit's end."""

    valve: str
    status: str
    cause: str | None = None
    estimated_change: float | None = None
    change_std: float | None = None
    relative_change: float | None = None
    unit: str = ""
    confidence: float | None = None
    onset_s: float | None = None
    onset_at: str | None = None
    detection_s: float | None = None
    detection_at: str | None = None
    ambiguous_with: tuple[str, ...] = ()
    action: str | None = None


@dataclass(frozen=True)
class UnitView:
    """One unit of a batch as the overview page shows it.

    Attributes
    ----------
    id : str
        The unit's name (``reports/<id>/``, ``units/<id>.json``).
    input : str
        Its input file, relative to the batch's input root (POSIX separators).
    order : int
        Index of its input in the batch (inputs in discovery order).
    partitions : tuple of (str, str)
        Hive partition keys and values of the input's path.
    window : int or None
        Window index, None for a whole log.
    status : str
        ``faulty``, ``error``, ``undetermined`` or ``healthy`` (worst valve).
    valves : tuple of ValveView
        The valves' verdicts (empty for a unit that could not be read).
    start_s, end_s : float or None
        First and last sample analysed [s, the log's own seconds].
    start_at : str or None
        ISO timestamp of ``start_s`` when the log has timestamps.
    episodes : tuple of EpisodeView
    warnings : tuple of str
    error, error_kind : str
        The reader's or the diagnosis' message and its kind (``input``,
        ``config``, ``internal``, ``crash``); empty when it ran.
    report : str
        The unit's main report, relative to the batch output directory ('' if none).
    """

    id: str
    input: str
    order: int
    partitions: tuple[tuple[str, str], ...]
    window: int | None
    status: str
    valves: tuple[ValveView, ...]
    start_s: float | None
    end_s: float | None
    start_at: str | None
    episodes: tuple[EpisodeView, ...]
    warnings: tuple[str, ...]
    error: str
    error_kind: str
    report: str

    def valve(self, name: str) -> ValveView | None:
        """The verdict of valve ``name``, None when the unit has none (an unreadable input)."""
        return next((v for v in self.valves if v.valve == name), None)

    @property
    def partition_text(self) -> str:
        return "/".join(f"{k}={v}" for k, v in self.partitions)


def relative_input(path: str, root: str | None) -> str:
    """``path`` relative to ``root`` with POSIX separators; never an absolute path."""
    p = os.path.abspath(path)
    if root:
        try:
            rel = os.path.relpath(p, root)
        except ValueError:  # another drive
            rel = None
        if rel is not None and not rel.startswith(".."):
            return rel.replace(os.sep, "/")
    return path.replace(os.sep, "/") if not os.path.isabs(path) else os.path.basename(p)


def _relative_text(text: str, root: str | None) -> str:
    """A message with the batch root's absolute prefix taken off the paths it names."""
    if not root or not text:
        return text
    return text.replace(root.rstrip(os.sep) + os.sep, "")


def unit_status(rows: list[dict]) -> str:
    """A unit's status from its valves' rows, the worst of: error, faulty, undetermined, healthy."""
    st = {r.get("status") for r in rows}
    for s in ("error", "faulty", "undetermined"):
        if s in st:
            return s
    return "healthy"


def _valve_view(r: dict) -> ValveView:
    amb = r.get("ambiguous_with") or ""
    return ValveView(
        valve=r["valve"], status=r.get("status") or "undetermined", cause=r.get("cause") or None,
        estimated_change=_num(r.get("estimated_change")), change_std=_num(r.get("change_std")),
        relative_change=_num(r.get("relative_change")), unit=r.get("unit_of_change") or "",
        confidence=_num(r.get("confidence")), onset_s=_num(r.get("onset_s")),
        onset_at=r.get("onset_at") or None, detection_s=_num(r.get("detection_time_s")),
        detection_at=r.get("detection_at") or None,
        ambiguous_with=tuple(a for a in str(amb).split(";") if a),
        action=r.get("action") or None)


def _episode_view(e: dict) -> EpisodeView | None:
    onset = _num(e.get("onset_s"))
    if onset is None or not e.get("valve"):
        return None
    end = _num(e.get("end_s"))
    return EpisodeView(
        valve=e["valve"], cause=e.get("cause") or None, kind=e.get("kind") or "abrupt",
        active=e.get("status") != "ended" or end is None, onset_s=onset,
        end_s=end if e.get("status") == "ended" else None,
        estimated_change=_num(e.get("estimated_change")), change_std=_num(e.get("change_std")),
        relative_change=_num(e.get("relative_change")), unit=e.get("unit") or "",
        confidence=_num(e.get("confidence")),
        ambiguous_with=tuple(e.get("ambiguous_with") or ()),
        trend=tuple((float(t), float(c)) for t, c in e.get("trend") or ()
                    if _finite(t) and _finite(c)),
        onset_at=e.get("onset_at") or None, end_at=e.get("end_at") or None)


def build_units(rows: list[dict], overviews: dict | None = None,
                root: str | None = None) -> list[UnitView]:
    """The batch's units from its summary rows and the units' overviews, in batch order.

    ``overviews`` maps a unit id to its :func:`unit_overview` dict (missing or
    None: no episodes, warnings split from the row's joined text). ``root``
    is the directory input paths are shown relative to (default: the common
    directory of the inputs).
    """
    overviews = overviews or {}
    groups: dict[str, list[dict]] = {}
    for r in rows:
        groups.setdefault(r["unit"], []).append(r)
    if root is None:
        dirs = [os.path.dirname(os.path.abspath(rs[0]["input"])) for rs in groups.values()]
        root = os.path.commonpath(dirs) if dirs else None
    order: dict[str, int] = {}
    units = []
    for uid, rs in groups.items():
        r0 = rs[0]
        ov = overviews.get(uid) or {}
        warnings = ov.get("warnings")
        if warnings is None:
            warnings = [w for w in (r0.get("warnings") or "").split(" | ") if w]
        eps = [_episode_view(e) for e in ov.get("episodes") or []]
        parts = tuple((k, v) for k, v in (p.split("=", 1) for p in
                                          (r0.get("partitions") or "").split("/") if "=" in p))
        window = r0.get("window")
        units.append(UnitView(
            id=uid, input=relative_input(r0["input"], root),
            order=order.setdefault(r0["input"], len(order)), partitions=parts,
            window=None if window is None or (isinstance(window, float) and math.isnan(window))
            else int(window),
            status=unit_status(rs), valves=tuple(_valve_view(r) for r in rs if r.get("valve")),
            start_s=_num(r0.get("window_start_s")), end_s=_num(r0.get("window_end_s")),
            start_at=r0.get("window_start_at") or None,
            episodes=tuple(e for e in eps if e is not None),
            warnings=tuple(_relative_text(w, root) for w in warnings),
            error=_relative_text(r0.get("error") or "", root),
            error_kind=r0.get("error_kind") or "",
            report=r0.get("report") or ""))
    return units


# =========================================================================== times

_DATE_RX = re.compile(r"^(\d{4})-(\d{2})(?:-(\d{2}))?(?:[T ](\d{2})(?::(\d{2})(?::(\d{2}))?)?)?"
                      r"(Z|[+-]\d{2}:?\d{2})?$")
_HOUR_KEYS = ("hour", "hh", "hr", "h")


def epoch_of(stamp: str | None) -> float | None:
    """An ISO 8601 timestamp as UTC epoch seconds [s] (naive = UTC); None if unreadable."""
    if not stamp:
        return None
    try:
        t = _dt.datetime.fromisoformat(str(stamp).replace("Z", "+00:00"))
    except ValueError:
        return None
    if t.tzinfo is None:
        t = t.replace(tzinfo=_dt.timezone.utc)
    return t.timestamp()


def partition_time(parts) -> tuple[float, float] | None:
    """(start [UTC epoch s], length [s]) a hive partition names, or None.

    Reads a date-like value (``date=2026-03-01``, ``dt=2026-03-01T05``,
    ``month=2026-03``), with an ``hour=HH`` key refining a date, or the
    ``year=/month=/day=[/hour=]`` layout. The length is the resolution the
    values give (a month, a day, an hour, ...).
    """
    d = {str(k).lower(): str(v) for k, v in parts}
    if "year" in d and "month" in d and d["year"].isdigit() and d["month"].isdigit():
        text = f"{int(d['year']):04d}-{int(d['month']):02d}"
        if d.get("day", "").isdigit():
            text += f"-{int(d['day']):02d}"
    else:
        text = next((v for v in d.values() if _DATE_RX.match(v)), None)
        if text is None:
            return None
    m = _DATE_RX.match(text)
    if not m:
        return None
    year, month, day, hour, minute, sec, tz = m.groups()
    hour_key = next((d[k] for k in _HOUR_KEYS if d.get(k, "").isdigit()), None)
    if hour is None and day is not None and hour_key is not None and int(hour_key) < 24:
        hour = hour_key
    try:
        t = _dt.datetime(int(year), int(month), int(day or 1), int(hour or 0), int(minute or 0),
                         int(sec or 0), tzinfo=_dt.timezone.utc)
    except ValueError:
        return None
    if tz and tz != "Z":
        off = tz.replace(":", "")
        delta = _dt.timedelta(hours=int(off[1:3]), minutes=int(off[3:5]))
        t = t - delta if off[0] == "+" else t + delta
    if day is None:
        nxt = t.replace(year=t.year + (t.month == 12), month=t.month % 12 + 1)
        length = (nxt - t).total_seconds()
    else:
        length = 1.0 if sec else 60.0 if minute else 3600.0 if hour else 86400.0
    return t.timestamp(), length
