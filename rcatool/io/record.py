"""Building the record: loaded columns into aligned signals, then a LogData.

Wide layout: one time column for all signals. Long (historian) layout: one
row per tag and sample, pivoted onto the union of the tags' times. In both,
rows with unreadable times are dropped, rows are sorted and duplicate
timestamps removed (each reported); every signal is cleaned by
:mod:`rcatool.io.clean` and the result put on a uniform grid by
:mod:`rcatool.io.grid`.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from rcatool.errors import InputError
from rcatool.io.clean import clean_signal
from rcatool.io.columns import closest_names
from rcatool.io.context import ReadContext, SourceTable
from rcatool.io.convert import is_text, plain, top_values
from rcatool.io.grid import Aligned, to_grid
from rcatool.io.logconfig import REQUIRED_SIGNALS, SIGNALS
from rcatool.io.logdata import LogData
from rcatool.io.times import Times, parse_time

__all__ = ["build_record", "read_times", "long_tags", "long_sources",
           "long_series", "mapped_rows", "union_series"]


def build_record(ctx: ReadContext, table: SourceTable, limits,
                 sha: str | None) -> LogData:
    """The canonical, uniformly sampled LogData of the loaded columns."""
    if ctx.rows_total == 0:
        raise ctx.error("file has a header but no data rows" if ctx.kind !=
                        "frame" else "DataFrame has no rows")
    if table.layout == "wide":
        aligned = _wide(ctx, table, limits)
    else:
        aligned = _long(ctx, table, limits)
    grid = to_grid(ctx, aligned)
    sources = {k: v for k, v in table.sources.items() if k in SIGNALS
               or k == "time"}
    return LogData(path=ctx.path, sha256=sha, rows=ctx.rows_total,
                   warnings=ctx.warnings, sources=sources,
                   time_format=ctx.time_format,
                   units_from_headers=dict(ctx.header_units), **grid)


def _valid_times(ctx: ReadContext, times: Times, row_of: np.ndarray,
                 raw: pa.ChunkedArray) -> np.ndarray:
    """Mask of rows with a usable time; refuse if too many are unusable."""
    ok = np.isfinite(times.seconds)
    bad = ~ok
    n_bad = int(np.count_nonzero(bad))
    if n_bad == 0:
        return ok
    n = len(ok)
    first = int(row_of[np.argmax(bad)])
    examples = top_values(raw, bad & times.text_bad) if \
        times.text_bad.any() else "empty or non-finite"
    what = (f"{n_bad} of {n} time value(s) cannot be read ({examples}); first "
            f"at {ctx.where(first)}")
    if n_bad > ctx.cfg.max_bad_fraction * n:
        fmt = ctx.time_format or ctx.cfg.time_format
        raise ctx.error(f"{what}; expected float seconds (time_unit "
                        f"{ctx.cfg.time_unit!r}) or ISO 8601 timestamps"
                        + ("" if fmt is None else f" in format {fmt!r}"),
                        column="time", row=first)
    ctx.warn(f"time: {what}; these rows were dropped")
    return ok


# -- wide ---------------------------------------------------------------------
def read_times(ctx: ReadContext, table: SourceTable) -> Times:
    """The parsed time column; a detected text format is noted in `ctx`."""
    times = parse_time(ctx, table.columns["time"], table.sources["time"],
                       table.row_of)
    if times.format is not None and ctx.cfg.time_format is None:
        ctx.warn(f"time: text timestamps read in format {times.format!r} "
                 "(detected; set [log] time_format to read them otherwise)")
    ctx.time_format = times.format
    return times


def _wide(ctx: ReadContext, table: SourceTable, limits) -> Aligned:
    times = read_times(ctx, table)
    ok = _valid_times(ctx, times, table.row_of, table.columns["time"])
    rows = table.row_of[ok]
    t = times.seconds[ok]
    values = {}
    for name in SIGNALS:
        if name in table.columns:
            v = clean_signal(ctx, name, table.sources[name],
                             table.columns[name], ok, rows, limits)
            if v is not None:
                values[name] = v
    t, values, rows = _sort_rows(ctx, t, values, rows, "")
    t, values = _dedup(ctx, t, values, rows, "")
    return Aligned(t, values, None, times.origin)


def _sort_rows(ctx: ReadContext, t, values, rows, label: str):
    steps = np.diff(t)
    if not (steps < 0).any():
        return t, values, rows
    late = np.zeros(len(t), bool)
    late[1:] = t[1:] < np.maximum.accumulate(t)[:-1]
    first = int(rows[np.argmax(late)])
    ctx.warn(f"{label}{int(late.sum())} row(s) out of time order (first at "
             f"{ctx.where(first)}); rows were sorted by time")
    order = np.argsort(t, kind="stable")
    return t[order], {k: v[order] for k, v in values.items()}, rows[order]


def _dedup(ctx: ReadContext, t, values, rows, label: str):
    dup = np.zeros(len(t), bool)
    dup[1:] = t[1:] == t[:-1]
    if not dup.any():
        return t, values
    keep_idx = np.flatnonzero(~dup)
    owner = keep_idx[np.searchsorted(keep_idx, np.arange(len(t)),
                                     side="right") - 1]
    same = np.ones(len(t), bool)
    for v in values.values():
        a, b = v, v[owner]
        same &= (a == b) | (np.isnan(a) & np.isnan(b))
    conflict = dup & ~same
    n_same = int(np.count_nonzero(dup & same))
    if n_same:
        ctx.warn(f"{label}{n_same} duplicate row(s) with identical timestamp "
                 f"and values dropped (first at "
                 f"{ctx.where(int(rows[np.argmax(dup & same)]))})")
    if conflict.any():
        ctx.warn(f"{label}{int(conflict.sum())} row(s) repeat a timestamp with "
                 f"different values (first at "
                 f"{ctx.where(int(rows[np.argmax(conflict)]))}); the first row "
                 "in file order was kept")
    return t[~dup], {k: v[~dup] for k, v in values.items()}


# -- long ---------------------------------------------------------------------
def _long(ctx: ReadContext, table: SourceTable, limits) -> Aligned:
    tags = long_tags(table)
    wanted = long_sources(ctx, tags)
    times = read_times(ctx, table)
    series = long_series(ctx, table, limits, tags, wanted, times)
    return union_series(series, times.origin)


def long_tags(table: SourceTable) -> pa.ChunkedArray:
    """The tag column of a long-layout table as stripped text."""
    tags = plain(table.columns["tag"])
    if not is_text(tags.type):
        tags = tags.cast(pa.string())
    return pc.utf8_trim_whitespace(tags)


def mapped_rows(tags: pa.ChunkedArray, wanted: dict[str, str]) -> np.ndarray:
    """Mask of the rows whose tag is one of the `wanted` (signal -> tag) tags."""
    return pc.fill_null(pc.is_in(tags, pa.array(list(wanted.values()))),
                        False).to_numpy(zero_copy_only=False)


def long_series(ctx: ReadContext, table: SourceTable, limits,
                tags: pa.ChunkedArray, wanted: dict[str, str],
                times: Times) -> dict:
    """Per signal, its cleaned samples ``(t, values)`` sorted by time, duplicates dropped.

    Rows with unreadable times are dropped (refused beyond max_bad_fraction),
    bad quality flags set missing; ``t`` is ``times.seconds`` of the rows kept.
    """
    mapped = mapped_rows(tags, wanted)
    ok = _valid_times(ctx, _sub_times(times, mapped), table.row_of[mapped],
                      table.columns["time"].filter(pa.array(mapped))).copy()
    ok_full = np.zeros(len(mapped), bool)
    ok_full[mapped] = ok
    bad_q = _bad_quality(table.columns.get("quality"), ctx.cfg.good_quality)
    series = {}
    for name, tag in wanted.items():
        sel = ok_full & pc.fill_null(pc.equal(tags, tag), False).to_numpy(
            zero_copy_only=False)
        s = _long_series(ctx, name, tag, table, sel, times, bad_q, limits)
        if s is not None:
            series[name] = s
    return series


def _sub_times(times: Times, mask: np.ndarray) -> Times:
    return Times(times.seconds[mask], times.origin, times.text_bad[mask])


def long_sources(ctx: ReadContext, tags: pa.ChunkedArray,
                 require: bool = True) -> dict[str, str]:
    """Signal -> tag of every signal whose tag the table has.

    A required (or explicitly mapped) signal whose tag is absent is refused,
    naming the closest tags, unless ``require`` is False.
    """
    available = [t for t in pc.unique(tags).to_pylist() if t is not None]
    wanted, missing = {}, []
    for name in SIGNALS:
        tag = ctx.cfg.source_of(name)
        if tag in available:
            wanted[name] = tag
        elif name in REQUIRED_SIGNALS or name in ctx.cfg.mapping:
            missing.append((name, tag))
    if missing and require:
        raise _missing_tags(ctx, missing, available, set(wanted.values()))
    unused = len(available) - len(wanted)
    if unused:
        ctx.warn(f"ignored {unused} tag(s) not mapped onto a signal")
    return wanted


def _missing_tags(ctx: ReadContext, missing, available, used) -> InputError:
    parts, hints = [], []
    for name, tag in missing:
        parts.append(repr(tag) if tag == name else f"{name!r} (tag {tag!r})")
        close = closest_names(tag, available, used)
        if close:
            hints.append(f"{tag!r} -> " + " or ".join(map(repr, close)))
    shown = ", ".join(map(repr, sorted(available)[:20]))
    msg = (f"missing tag(s) {', '.join(parts)} in the tag column; the file "
           f"has tag(s): {shown or '(none)'}.")
    if hints:
        msg += " Closest: " + "; ".join(hints) + "."
    msg += " Map tags with [log.mapping] or --map NAME=TAG."
    return ctx.error(msg, column=missing[0][0])


def _bad_quality(quality: pa.ChunkedArray | None, good) -> np.ndarray | None:
    """True where the quality flag is present and not in `good`."""
    if quality is None:
        return None
    q = plain(quality)
    if not is_text(q.type):
        q = q.cast(pa.string())
    q = pc.utf8_lower(pc.utf8_trim_whitespace(q))
    q = pc.replace_substring_regex(q, r"^(\d+)\.0*$", r"\1")
    good_set = pa.array([str(g).strip().lower() for g in good] + [""])
    is_good = pc.fill_null(pc.is_in(q, good_set), True)
    return ~is_good.to_numpy(zero_copy_only=False)


def _long_series(ctx, name, tag, table, sel, times, bad_q, limits):
    rows = table.row_of[sel]
    quality = None if bad_q is None else bad_q[sel]
    v = clean_signal(ctx, name, tag, table.columns["value"], sel, rows,
                     limits, quality)
    if v is None:
        return None
    t = times.seconds[sel]
    label = f"{name} (tag {tag!r}): "
    t, values, rows = _sort_rows(ctx, t, {name: v}, rows, label)
    t, values = _dedup(ctx, t, values, rows, label)
    return t, values[name]


def union_series(series: dict, origin) -> Aligned:
    """The signals' samples on the union of their times (NaN where not sampled)."""
    if not series:
        return Aligned(np.zeros(0), {}, {}, origin)
    t = np.unique(np.concatenate([s[0] for s in series.values()]))
    values, present = {}, {}
    for name, (ts, vs) in series.items():
        idx = np.searchsorted(t, ts)
        out = np.full(len(t), np.nan)
        out[idx] = vs
        mask = np.zeros(len(t), bool)
        mask[idx] = True
        values[name], present[name] = out, mask
    return Aligned(t, values, present, origin)
