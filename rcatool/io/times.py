"""Time parsing: a time column into seconds since an origin timestamp.

The column may hold float seconds (or milliseconds), text numbers, ISO 8601
or formatted text timestamps (naive or with offsets), or Arrow timestamps.
Text in a given ``time_format`` is parsed in that format; without one, ISO
8601 is tried, then the US and European styles of
:mod:`rcatool.io.stampformats` (whose day/month order is decided from the
data, or refused when the data cannot decide it).
Naive timestamps are placed in the configured time zone; unreadable cells
are NaN and marked, for the record builder to drop and report.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc

from rcatool.io.context import ReadContext, first_line
from rcatool.io.convert import (NUM_RX, is_number, is_text, plain, to_float,
                                to_numpy)
from rcatool.io.stampformats import NAT, detect_family, family_of, parse_family

__all__ = ["Times", "parse_time"]

_ZONE_RX = r"(Z|[+-]\d\d(:?\d\d)?)$"


@dataclass
class Times:
    """Parsed times: seconds since an origin, and the unreadable text cells."""

    seconds: np.ndarray        # float64 [s] since `origin`, NaN if bad
    origin: pd.Timestamp | None  # tz-aware origin for timestamps
    text_bad: np.ndarray       # bool: unreadable non-empty cell
    format: str | None = None  # strftime format text was read in (given or detected)
    ns: np.ndarray | None = None  # int64 UTC ns of timestamps (NaT sentinel); None for numbers


def parse_time(ctx: ReadContext, arr: pa.ChunkedArray, column: str = "time",
               row_of: np.ndarray | None = None) -> Times:
    """Parse a time column (numbers, text or Arrow timestamps).

    ``column`` (the source column's name) and ``row_of`` (the data row of each
    cell) only serve the messages of a refused day/month order.
    """
    arr = plain(arr)
    typ = arr.type
    if pa.types.is_timestamp(typ) or pa.types.is_date(typ):
        return _time_from_stamps(ctx, arr)
    if is_number(typ) or pa.types.is_null(typ):
        return _time_from_numbers(ctx, arr)
    if is_text(typ):
        return _time_from_text(ctx, arr, column, row_of)
    raise ctx.error(f"time column has type {typ}; expected float seconds or "
                    "timestamps", column="time")


def _time_from_numbers(ctx: ReadContext, arr: pa.ChunkedArray,
                       values: np.ndarray | None = None,
                       text_bad: np.ndarray | None = None) -> Times:
    if values is None:
        values = to_numpy(arr)
    values = values * (1e-3 if ctx.cfg.time_unit == "ms" else 1.0)
    values[~np.isfinite(values)] = np.nan
    if text_bad is None:
        text_bad = np.zeros(len(values), bool)
    return Times(values, None, text_bad)


def _time_from_text(ctx: ReadContext, arr: pa.ChunkedArray, column: str,
                    row_of) -> Times:
    if ctx.cfg.time_format is None and _looks_numeric(ctx, arr):
        values, empty, text = to_float(ctx, arr, "time")
        numeric = int(np.count_nonzero(~empty & ~text))
        if numeric and numeric >= np.count_nonzero(~empty) / 2:
            return _time_from_numbers(ctx, arr, values, text)
    ns, tzinfo, fmt = _text_to_ns(ctx, arr, column, row_of)
    empty = arr.is_null().to_numpy(zero_copy_only=False)
    times = _times_from_ns(ctx, ns, tzinfo, (ns == _NAT) & ~empty)
    times.format = fmt
    return times


_NAT = NAT


def _looks_numeric(ctx: ReadContext, arr: pa.ChunkedArray) -> bool:
    """True when most of the first 200 non-empty cells are numbers."""
    sample = pc.drop_null(arr).slice(0, 200)
    if ctx.cfg.decimal == ",":
        sample = pc.replace_substring(sample, ",", ".")
    if len(sample) == 0:
        return True
    ok = pc.match_substring_regex(pc.utf8_trim_whitespace(sample), NUM_RX)
    return (pc.sum(pc.cast(ok, pa.int64())).as_py() or 0) >= len(sample) / 2


def _text_to_ns(ctx: ReadContext, arr: pa.ChunkedArray, column: str, row_of):
    """Parse text timestamps -> (int64 ns with NaT sentinel, tz or None, format).

    The format is the one given, the locale style detected, or None (ISO 8601).
    """
    fmt = ctx.cfg.time_format
    family = family_of(fmt)
    if family is not None:
        return parse_family(arr, family), None, fmt
    if fmt is None:
        for typ in (pa.timestamp("ns"), pa.timestamp("ns", "UTC")):
            try:
                stamps = pc.cast(arr, typ)
            except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
                continue
            return _stamps_to_ns(stamps), _text_zone(arr, typ.tz), None
        found = detect_family(ctx, arr, column, row_of)
        if found is not None:
            return found[1], None, found[0].format
    obj = arr.to_numpy(zero_copy_only=False)
    aware = fmt is None and _mostly_zoned(arr)
    try:
        parsed = pd.to_datetime(obj, format=fmt or "ISO8601", errors="coerce",
                                utc=aware)
    except (ValueError, TypeError):
        parsed = pd.to_datetime(obj, format=fmt or "ISO8601", errors="coerce",
                                utc=True)
    index = pd.DatetimeIndex(parsed)
    tzinfo = _text_zone(arr, "UTC") if index.tz is not None else None
    return index.as_unit("ns").asi8.copy(), tzinfo, fmt


def _mostly_zoned(arr: pa.ChunkedArray) -> bool:
    zoned = pc.match_substring_regex(pc.utf8_trim_whitespace(arr), _ZONE_RX)
    hits = pc.sum(pc.cast(zoned, pa.int64())).as_py() or 0
    return hits > (len(arr) - arr.null_count) / 2


def _text_zone(arr: pa.ChunkedArray, tz: str | None):
    """Zone of the first zoned text timestamp (e.g. +01:00), or None."""
    if tz is None:
        return None
    first = pc.drop_null(arr)
    for value in first.slice(0, 50).to_pylist():
        try:
            stamp = pd.Timestamp(value.strip())
        except (ValueError, TypeError):
            continue
        if stamp.tz is not None:
            return stamp.tz
    return "UTC"


def _stamps_to_ns(stamps: pa.ChunkedArray) -> np.ndarray:
    ints = pc.fill_null(stamps.cast(pa.int64()), _NAT)
    return ints.to_numpy().copy()


def _time_from_stamps(ctx: ReadContext, arr: pa.ChunkedArray) -> Times:
    tz = getattr(arr.type, "tz", None)
    try:
        stamps = arr.cast(pa.timestamp("ns", tz))
    except pa.ArrowInvalid as exc:
        raise ctx.error(f"timestamps out of range ({first_line(exc)})",
                        column="time") from None
    return _times_from_ns(ctx, _stamps_to_ns(stamps), tz,
                          np.zeros(len(arr), bool))


def _times_from_ns(ctx: ReadContext, ns: np.ndarray, tzinfo,
                   text_bad) -> Times:
    """UTC-localise naive ns and express them as seconds since an origin."""
    valid = ns != _NAT
    if tzinfo is None:
        ns, tzinfo = _localize(ctx, ns, valid)
    seconds = np.full(len(ns), np.nan)
    if not valid.any():
        return Times(seconds, None, text_bad)
    origin_ns = int(ns[valid].min())
    seconds[valid] = (ns[valid] - origin_ns) / 1e9
    origin = pd.Timestamp(origin_ns, unit="ns", tz="UTC").tz_convert(tzinfo)
    return Times(seconds, origin, text_bad, ns=ns)


def _localize(ctx: ReadContext, ns: np.ndarray, valid: np.ndarray):
    tz = ctx.cfg.tz or "UTC"
    if tz == "UTC" or not valid.any():
        return ns, "UTC"
    local = pd.DatetimeIndex(ns[valid].astype("datetime64[ns]"))
    try:
        utc = local.tz_localize(tz, ambiguous="infer", nonexistent="raise")
    except Exception as exc:  # pytz/zoneinfo raise several types
        raise ctx.error(f"naive timestamps cannot be placed in time zone "
                        f"{tz!r} ({first_line(exc)}); export them in UTC or "
                        "with UTC offsets", column="time") from None
    out = ns.copy()
    out[valid] = utc.as_unit("ns").asi8
    return out, tz
