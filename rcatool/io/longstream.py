"""Streaming the long (historian) layout: ``tag, time, value[, quality]`` rows in blocks.

A long export holds one row per tag and sample. The whole-file reader
(:mod:`rcatool.io.record`) pivots all rows at once; this module does the same
block by block, in bounded memory, with the same semantics, so that a
streamed record equals the whole-file one:

* each block is cleaned like the whole file (units, bad values and quality
  flags, duplicates per tag) by the same functions;
* the rows of the block's last time step are held back and read with the next
  block, so a time step is never split between blocks;
* the sampling period, the gap limit and whether the union of the tags' times
  is a uniform grid (placed as it is) or irregular (resampled: commands hold
  their previous value, temperatures are interpolated linearly, as
  :mod:`rcatool.io.grid`) are decided on the first block (set ``dt_s`` to
  force the period);
* when resampling, each tag's last samples are carried over, and a grid
  point is emitted only once every temperature has a sample at or after it
  (or its segment has ended), so interpolation never sees a block edge.

The rows must be in time order (as historians export them): a time that goes
back is refused with the row, since sorting needs the whole file (read it
whole, ``--no-stream``, or sort it first). If a uniformly sampled record
turns irregular after the first block, the rest is resampled (warned: a
whole-file read would resample all of it). The tags are those of the first
block: a required signal's tag must appear in it, and an optional signal
(``Tpi``, ``Tui``) is read when its tag does.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
import pyarrow as pa

from rcatool.io.columns import resolve_columns
from rcatool.io.context import ReadContext, SourceTable
from rcatool.io.grid import (JITTER_TOL, RESAMPLE_EPS, fit_grid, gap_limit,
                             hold_previous, interp_linear, round_dt)
from rcatool.io.logconfig import COMMANDS, REQUIRED_SIGNALS, LogConfig
from rcatool.io.logdata import LogData
from rcatool.io.record import (long_series, long_sources, long_tags, mapped_rows,
                               read_times)
from rcatool.io.times import Times

__all__ = ["LongPiece", "LongStream"]


@dataclass
class LongPiece:
    """One contiguous stretch of the grid: ``log`` starts at grid index ``k0``.

    ``first_time`` is the source time of grid index 0 of the file (float
    seconds for numeric times; for timestamps ``log.t0`` is set instead).
    """

    k0: int
    log: LogData
    first_time: float


@dataclass
class LongStream:
    """The grid of one long-layout file, built from its rows block by block."""

    cfg: LogConfig
    path: str
    kind: str
    limits: dict
    dt: float | None = None
    resample: bool = False
    warnings: list = field(default_factory=list)
    _held: pa.Table | None = None
    _held_row: int = 1
    _rows_pending: int = 0
    _wanted: dict | None = None
    _origin_ns: int | None = None     # timestamps: ns of the first sample
    _origin: pd.Timestamp | None = None
    _first: float | None = None       # numeric times: the first sample's time
    _max_gap: float = 0.0
    _k_next: int = 0                  # next grid index to emit
    _u_last: float | None = None      # last union time read [s since the first]
    _buf: dict = field(default_factory=dict)   # signal -> (x, y) carried samples
    _time_format: str | None = None
    _header_units: dict = field(default_factory=dict)

    # ------------------------------------------------------------------ input
    def feed(self, table: pa.Table, first_row: int, last: bool) -> list[LongPiece]:
        """Read one block of rows (data rows from ``first_row``, counted from 1)."""
        if self._held is not None:
            table = pa.concat_tables([self._held, table]) if table.num_rows else self._held
            first_row = self._held_row
            self._held = None
        if table.num_rows == 0:
            return []
        ctx = ReadContext(self.cfg, self.path, self.kind)
        ctx.time_format = self._time_format
        src = self._source(ctx, table, first_row)
        tags = long_tags(src)
        if self._wanted is None:   # the first block names the tags (refused if one is missing)
            self._wanted = long_sources(ctx, tags)
        times = read_times(ctx, src)
        if self._time_format is None and times.format is not None:
            self.cfg = _with_format(self.cfg, times.format)
        self._time_format = times.format or self._time_format
        t = self._record_axis(times)
        mapped = mapped_rows(tags, self._wanted)
        cut = table.num_rows if last else self._cut(t, mapped)
        if cut < table.num_rows:
            self._held = table.slice(cut)
            self._held_row = first_row + cut
        if cut == 0:
            return []
        self._check_order(ctx, t[:cut], mapped[:cut], src.row_of[:cut])
        part = _head(src, cut)
        sub = Times(t[:cut], self._origin, times.text_bad[:cut])
        ctx.rows_total = cut
        series = long_series(ctx, part, self.limits, tags.slice(0, cut), self._wanted, sub)
        self._rows_pending += cut
        self.warnings.extend(ctx.warnings)
        self._header_units = self._header_units or dict(ctx.header_units)
        return self._grid(ctx, series, last)

    def _source(self, ctx: ReadContext, table: pa.Table, first_row: int) -> SourceTable:
        names = [str(n) for n in table.column_names]
        layout, found = resolve_columns(ctx, names)
        if layout != "long":
            raise ctx.error("expected the long layout (tag, time, value) in every block")
        cols = {role: table.column(names.index(name)) for role, name in found.items()}
        return SourceTable(cols, found, "long", np.arange(first_row, first_row + table.num_rows))

    def _record_axis(self, times: Times) -> np.ndarray:
        """Seconds since the file's first sample, computed as the whole-file reader does."""
        if times.ns is not None:
            ok = times.ns != np.iinfo(np.int64).min
            if self._origin_ns is None and ok.any():
                self._origin_ns = int(times.ns[ok].min())
                self._origin = times.origin
            t = np.full(len(times.ns), np.nan)
            if self._origin_ns is not None:
                t[ok] = (times.ns[ok] - self._origin_ns) / 1e9
            return t
        t = times.seconds
        if self._first is None and np.isfinite(t).any():
            self._first = float(t[np.isfinite(t)][0])
        return t - (self._first if self._first is not None else 0.0)

    @staticmethod
    def _cut(t: np.ndarray, mapped: np.ndarray) -> int:
        """Rows before the block's last time step (held back for the next block)."""
        ok = mapped & np.isfinite(t)
        if not ok.any():
            return len(t)
        last = np.max(t[ok])
        return int(np.argmax(ok & (t == last)))

    def _check_order(self, ctx: ReadContext, t, mapped, rows) -> None:
        ok = mapped & np.isfinite(t)
        tt = t[ok]
        prev = -np.inf if self._u_last is None else self._u_last
        back = np.flatnonzero(tt < np.maximum.accumulate(np.r_[prev, tt])[:-1])
        if back.size:
            row = int(rows[ok][back[0]])
            raise ctx.error("rows are not in time order (the time goes back here); a "
                            "long-layout file is read in chunks only when its rows are "
                            "sorted by time: sort it, or read it whole (--no-stream)",
                            column="time", row=row)

    # ------------------------------------------------------------------- grid
    def _grid(self, ctx: ReadContext, series: dict, last: bool) -> list[LongPiece]:
        names = [n for n in self._wanted if n in series] or list(series)
        union = np.unique(np.concatenate([series[n][0] for n in names])) \
            if names else np.zeros(0)
        if union.size == 0:
            return []
        if self.dt is None:
            self._decide(ctx, union)
        prev = union[:0] if self._u_last is None else np.r_[self._u_last]
        steps = np.diff(np.r_[prev, union])
        if not self.resample and not self._regular(union, steps):
            self.resample = True
            ctx.warn(f"sampling turns irregular at t = {union[0]:g} s: resampled onto the "
                     f"{self.dt:g} s grid from there (a whole-file read, --no-stream, "
                     "resamples all of the record)")
            self.warnings.append(ctx.warnings[-1])
        pieces = self._resampled(series, union, last) if self.resample \
            else self._placed(series, union)
        self._u_last = float(union[-1])
        return pieces

    def _decide(self, ctx: ReadContext, union: np.ndarray) -> None:
        """Period, gap limit and grid kind from the first block (as to_grid on a file)."""
        steps = np.diff(union)
        dt0 = self.cfg.dt_s or (float(np.median(steps)) if steps.size else 1.0)
        self._max_gap = gap_limit(ctx, dt0)
        inside = steps <= self._max_gap
        dt, k, _ = fit_grid(union, steps, dt0, inside, self.cfg.dt_s is not None) \
            if steps.size else (dt0, None, None)
        self.resample = k is None
        self.dt = round_dt(dt0) if self.resample else dt

    def _regular(self, union, steps) -> bool:
        periods = np.maximum(np.rint(steps / self.dt), 1.0)
        k = np.rint(union / self.dt)
        return bool(np.all((periods == 1) | (steps > self._max_gap))
                    and np.all(np.abs(union - k * self.dt) <= JITTER_TOL * self.dt))

    def _segments(self, union: np.ndarray) -> tuple[list[int], set[int]]:
        """Bounds of the union's stretches between gaps, and which of them start a segment."""
        starts = set((np.flatnonzero(np.diff(union) > self._max_gap) + 1).tolist())
        if self._u_last is None or union[0] - self._u_last > self._max_gap:
            starts.add(0)
        return sorted({0, len(union)} | starts), starts

    def _placed(self, series, union) -> list[LongPiece]:
        """Uniform samples: every union time is a grid point, values as sampled."""
        k = np.rint(union / self.dt).astype(np.int64)
        bounds, _ = self._segments(union)
        for name, (x, y) in series.items():
            if x.size:
                self._buf[name] = (x[-1:], y[-1:])   # the carry, should resampling begin
        pieces = []
        for a, b in zip(bounds[:-1], bounds[1:]):
            ks = k[a:b]
            out = {}
            for name in self._names(series):
                vals = np.full(int(ks[-1] - ks[0]) + 1, np.nan)
                if name in series:
                    x, y = series[name]
                    sel = (x >= union[a]) & (x <= union[b - 1])
                    vals[np.rint(x[sel] / self.dt).astype(np.int64) - ks[0]] = y[sel]
                out[name] = vals
            pieces.append(self._piece(int(ks[0]), out))
        self._k_next = int(k[-1]) + 1
        return pieces

    def _resampled(self, series, union, last) -> list[LongPiece]:
        """Irregular samples: hold / interpolate onto the grid, carrying samples over."""
        pieces = []
        bounds, starts = self._segments(union)
        for a, b in zip(bounds[:-1], bounds[1:]):
            seg = union[a:b]
            if a in starts:
                self._buf = {}
                self._k_next = int(np.ceil(seg[0] / self.dt - RESAMPLE_EPS))
            for name, (x, y) in series.items():
                sel = (x >= seg[0]) & (x <= seg[-1])
                bx, by = self._buf.get(name, (x[:0], y[:0]))
                self._buf[name] = (np.r_[bx, x[sel]], np.r_[by, y[sel]])
            closed = b < len(union) or last
            limit = self._limit(seg[-1], closed)
            if limit >= self._k_next:
                pieces.append(self._emit(limit))
        return pieces

    def _limit(self, u_end: float, closed: bool) -> int:
        """Last grid index whose value no later row can change."""
        limit = int(np.floor(u_end / self.dt + RESAMPLE_EPS))
        if closed:
            return limit
        for name, (x, _) in self._buf.items():
            if name not in COMMANDS and x.size:
                limit = min(limit, int(np.floor(x[-1] / self.dt + RESAMPLE_EPS)))
        return limit

    def _emit(self, limit: int) -> LongPiece:
        ks = np.arange(self._k_next, limit + 1)
        grid = ks * self.dt
        out = {}
        for name in self._names(self._buf):
            x, y = self._buf.get(name, (np.zeros(0), np.zeros(0)))
            fill = hold_previous if name in COMMANDS else interp_linear
            out[name] = fill(x, y, grid)
            keep = max(int(np.searchsorted(x, grid[-1], side="right")) - 1, 0)
            self._buf[name] = (x[keep:], y[keep:])
        piece = self._piece(int(ks[0]), out)
        self._k_next = limit + 1
        return piece

    def _names(self, have) -> list[str]:
        """Signals of every piece: the required ones and the optional ones seen first."""
        return [n for n in self._wanted if n in REQUIRED_SIGNALS or n in have]

    def _piece(self, k0: int, signals: dict) -> LongPiece:
        n = len(next(iter(signals.values())))
        t0 = None
        if self._origin is not None:
            t0 = self._origin + pd.Timedelta(int(round(k0 * self.dt * 1e9)), unit="ns")
        log = LogData(path=None, sha256=None, rows=self._rows_pending,
                      time_s=np.arange(n) * self.dt, t0=t0, dt=self.dt, signals=signals,
                      warnings=list(self.warnings), segments=[(0, n)],
                      resampled=self.resample, sources=dict(self._wanted),
                      time_format=self._time_format,
                      units_from_headers=dict(self._header_units))
        self._rows_pending = 0
        self.warnings = []
        return LongPiece(k0, log, (self._first or 0.0) + k0 * self.dt)


def _head(src: SourceTable, n: int) -> SourceTable:
    return SourceTable({k: v.slice(0, n) for k, v in src.columns.items()}, src.sources,
                       src.layout, src.row_of[:n])


def _with_format(cfg: LogConfig, fmt: str) -> LogConfig:
    return dataclasses.replace(cfg, time_format=fmt)
