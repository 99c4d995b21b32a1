"""Read a long record in chunks: Parquet record batches or CSV blocks, one or many files.

Each chunk goes through the same reader as a whole log (:func:`rcatool.io.reader.read_log`
on a frame: column mapping, units, time parsing, grid, quality checks), and
is placed on the record's time axis: seconds since the record's first
sample. Consecutive files (``--concat``) are one record; a jump in time
between chunks larger than the sampling period starts a new segment (the
engine restarts its states there, as at a gap inside one chunk).

A long (historian ``tag, time, value[, quality]``) file is streamed too: its
blocks of rows are pivoted onto the time grid by
:class:`rcatool.io.longstream.LongStream`, which carries the partial last time
step and each tag's last samples across block edges, so the chunks equal the
whole-file read. Its rows must be in time order.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import math
import os
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from rcatool.jit import njit
from rcatool.errors import InputError
from rcatool.io.columns import resolve_columns
from rcatool.io.context import ReadContext
from rcatool.io.logdata import LogData
from rcatool.io.longstream import LongPiece, LongStream
from rcatool.io.reader import read_log
from rcatool.io.sniff import format_of
from rcatool.io.units import PLAUSIBLE_DEGC
from rcatool.io.logconfig import LogConfig

__all__ = ["Chunk", "RecordReader", "count_rows"]

#: Default rows per chunk (about 14 h at 10 Hz; ~150 MB of working arrays).
DEFAULT_CHUNK_ROWS = 500_000


@dataclass
class Chunk:
    """One chunk of the record, on the record's time axis.

    ``start_s`` is the time of the chunk's first sample [s since the record's
    first sample]; ``log`` the chunk as read (its own ``time_s`` starts at 0);
    ``new_segment`` is True when the chunk does not continue the previous one
    (first chunk, a time gap, or a new file that does not join up).
    """

    start_s: float
    log: LogData
    new_segment: bool
    path: str
    first_row: int


@dataclass
class RecordReader:
    """Iterate over the chunks of one record made of ``paths`` (in order).

    Attributes filled while reading: ``t0`` (timestamp of the first sample or
    None), ``dt`` [s], ``rows`` read, ``sha256`` per file, ``warnings``
    (deduplicated reader notes, with the file and row where they first occurred),
    ``gaps`` [(from_s, to_s)] between chunks, ``units_from_headers`` (signal ->
    unit read from the column headers of the first chunk).

    Text timestamps in a detected locale style (:mod:`rcatool.io.stampformats`)
    are read in the format decided on the first chunk for every later chunk
    (``config.time_format`` is set to it): a later chunk never flips the order
    of day and month; its cells that do not fit are unreadable cells.
    """

    paths: list[str]
    config: LogConfig
    pc_limits: dict
    tz: str | None = None
    chunk_rows: int = DEFAULT_CHUNK_ROWS
    t0: pd.Timestamp | None = None
    dt: float | None = None
    rows: int = 0
    sha256: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    gaps: list = field(default_factory=list)
    units_from_headers: dict = field(default_factory=dict)
    _seen: set = field(default_factory=set)
    _first_time: float | None = None
    _next_s: float | None = None
    _sources: dict | None = None
    _time_col: str | None = None

    def total_rows(self) -> int | None:
        """Rows of the record when cheap to know (Parquet metadata), else None."""
        return count_rows(self.paths)

    def __iter__(self) -> Iterator[Chunk]:
        # the files are hashed in a thread while their chunks are read and analysed
        # (hashlib releases the GIL): the hash is not on the way to the first chunk
        hashes = _Hasher(self.paths)
        try:
            for path in self.paths:
                tables = _merge_small(_frames(path, self.chunk_rows, self.config))
                first = next(tables, None)
                if first is None:
                    continue
                tables = itertools.chain([first], tables)
                if self._is_long(path, first):
                    yield from self._long_chunks(path, tables)
                    continue
                row = 0
                for table in tables:
                    if table.num_rows == 0:
                        continue
                    yield self._chunk(path, row, table)
                    row += table.num_rows
            self.sha256.update(hashes.result())
        finally:
            hashes.cancel()

    def _is_long(self, path: str, table: pa.Table) -> bool:
        """True when the file is in the long layout (configured, or found in its header)."""
        if self.config.layout != "auto":
            return self.config.layout == "long"
        ctx = ReadContext(self.config, path, format_of(path))
        return resolve_columns(ctx, [str(n) for n in table.column_names])[0] == "long"

    def _long_chunks(self, path: str, tables) -> Iterator[Chunk]:
        """The chunks of a long-layout file, pivoted block by block (rcatool.io.longstream)."""
        cfg = self.config if self.tz is None else dataclasses.replace(self.config, tz=self.tz)
        stream = LongStream(cfg, path, format_of(path), self.pc_limits)
        row, held = 1, None
        for table in itertools.chain(tables, [None]):
            if held is not None:
                for piece in stream.feed(held, row, last=table is None):
                    yield self._long_chunk(path, row - 1, piece)
                row += held.num_rows
            held = table

    def _long_chunk(self, path: str, row: int, piece: LongPiece) -> Chunk:
        log = piece.log
        if log.t0 is not None:
            if self.t0 is None:
                self.t0 = log.t0
            start = float((log.t0 - self.t0).total_seconds())
        else:
            if self._first_time is None:
                self._first_time = piece.first_time
            start = piece.first_time - self._first_time
        return self._accept(path, row, log.rows, log, start)

    def _chunk(self, path: str, row: int, table: pa.Table) -> Chunk:
        fast = self._fast(table)
        if fast is not None:
            log, start = fast
            if abs(start - self._next_s) <= 0.5 * self.dt:
                self.rows += log.rows
                self._next_s = start + len(log) * self.dt
                return Chunk(start_s=start, log=log, new_segment=False, path=path,
                             first_row=row)
        # a gap, or anything but a clean chunk: the full reader (on a DataFrame)
        return self._chunk_slow(path, row, table.to_pandas())

    def _fast(self, table: pa.Table):
        """A clean chunk continuing the record, converted without the full reader.

        Taken only when the first chunk was read in canonical units with numeric
        times and this one has the same columns, a uniform time step equal to the
        record's, no missing or non-numeric value, temperatures inside
        PLAUSIBLE_DEGC and commands inside their valve limits; anything else goes
        through :func:`rcatool.io.reader.read_log` (repairs, warnings, exact messages).
        Read from the Arrow table directly (numeric columns without a copy; a
        DataFrame is built only for the full reader). Returns (LogData, start_s)
        or None.
        """
        src = self._sources
        if src is None or self._next_s is None:
            return None
        try:
            t = _column(table, self._time_col)
            cols = {k: _column(table, c) for k, c in src.items()}
        except KeyError:
            return None
        if t.dtype.kind not in "fi" or any(v.dtype.kind not in "fi" for v in cols.values()):
            return None
        n = t.size
        if n < 2:
            return None
        # one pass per column (rcatool.diagnosis.kernels): the same checks as
        # isfinite(t).all() and abs(diff(t) - dt).max() <= tolerance on the times,
        # isfinite, min and max on the values
        scale = 1e-3 if self.config.time_unit == "ms" else 1.0
        t0, t1 = float(t[0]) * scale, float(t[-1]) * scale
        if not step_deviation(t, scale, self.dt) <= 1e-6 * self.dt + 1e-9 * abs(t1):
            return None
        sig = {}
        for k, v in cols.items():
            lo, hi = self.pc_limits.get(k, PLAUSIBLE_DEGC)
            out = np.empty(n)
            if not copy_checked(v, out, float(lo), float(hi)):
                return None
            sig[k] = out
        start = t0 - self._first_time
        log = LogData(path=None, sha256=None, rows=n, time_s=np.arange(n) * self.dt, t0=None,
                      dt=self.dt, signals=sig, segments=[(0, n)], sources=dict(src))
        return log, start

    def _remember(self, log: LogData, frame: pd.DataFrame):
        """After the first chunk: may later chunks take the fast path?"""
        cfg = self.config
        if self._sources is not None or log.t0 is not None or cfg.units or cfg.percent_span \
                or cfg.layout == "long" or cfg.dt_s is not None or log.units_from_headers:
            return
        col = self._time_column(frame)
        if col is None or not set(log.sources.values()) <= set(frame.columns):
            return
        self._time_col = col
        self._sources = {k: v for k, v in log.sources.items() if k in log.signals}

    def _adopt(self, log: LogData) -> None:
        """Keep what the first chunk decided: its detected time format, its header units."""
        if log.time_format is not None and self.config.time_format is None:
            self.config = dataclasses.replace(self.config, time_format=log.time_format)
        if not self.units_from_headers and log.units_from_headers:
            self.units_from_headers = dict(log.units_from_headers)

    def _time_column(self, frame):
        col = self.config.time_column
        if col in frame.columns:
            return col
        return next((c for c in frame.columns if str(c).lower() == col.lower()), None)

    def _chunk_slow(self, path: str, row: int, frame: pd.DataFrame) -> Chunk:
        try:
            log = read_log(frame, self.config, pc_limits=self.pc_limits, tz=self.tz)
        except InputError as exc:
            where = f"in rows {row + 1}-{row + len(frame)}: " if exc.row is None and row else ""
            raise InputError(where + exc.reason, path=path, column=exc.column,
                             row=None if exc.row is None else exc.row + row) from None
        chunk = self._accept(path, row, len(frame), log, None, frame)
        self._remember(log, frame)
        return chunk

    def _accept(self, path: str, row: int, n_rows: int, log: LogData, start: float | None,
                frame: pd.DataFrame | None = None) -> Chunk:
        """Place a chunk read by a full reader on the record axis (gaps, period check)."""
        self._adopt(log)
        self.rows += log.rows
        for w in log.warnings:
            key = w.split(":")[0][:60]
            if key not in self._seen and len(self._seen) < 50:
                self._seen.add(key)
                self.warnings.append(f"{Path(path).name}, from row {row + 1}: {w}")
        if self.dt is None:
            self.dt = log.dt
        elif abs(log.dt - self.dt) > 1e-9 * self.dt:
            raise InputError(f"rows {row + 1}-{row + n_rows}: sampling period "
                             f"{log.dt:g} s differs from the record's {self.dt:g} s "
                             "(a streamed record needs one period; resample it first)",
                             path=path)
        if start is None:
            start = self._start_s(log, frame)
        new = self._next_s is None or abs(start - self._next_s) > 0.5 * self.dt
        if new and self._next_s is not None:
            if start < self._next_s - 0.5 * self.dt:
                raise InputError(f"row {row + 1}: time {start:g} s goes back before the "
                                 f"previous chunk's end {self._next_s - self.dt:g} s (files "
                                 "out of order or overlapping?)", path=path)
            self.gaps.append((self._next_s - self.dt, start))
        self._next_s = start + len(log) * self.dt
        return Chunk(start_s=start, log=log, new_segment=new, path=path, first_row=row)

    def _start_s(self, log: LogData, frame: pd.DataFrame) -> float:
        """Time of the chunk's first grid sample on the record axis [s]."""
        if log.t0 is not None:
            if self.t0 is None:
                self.t0 = log.t0
            return float((log.t0 - self.t0).total_seconds())
        col = self._time_column(frame)
        first = float(pd.to_numeric(frame[col], errors="coerce").dropna().iloc[0]) if col else 0.0
        if self.config.time_unit == "ms":
            first /= 1000.0
        if self._first_time is None:
            self._first_time = first
        return first - self._first_time


#: A batch shorter than this is joined to the one before it (the reader needs
#: a minimum number of rows to check a chunk).
MIN_CHUNK_ROWS = 1000


def _column(table: pa.Table, name: str) -> np.ndarray:
    """Column ``name`` of an Arrow table as a NumPy array (nulls as NaN); KeyError if
    the table has no column of that name (or more than one)."""
    i = table.schema.get_field_index(name)
    if i < 0:
        raise KeyError(name)
    return table.column(i).to_numpy()


def _merge_small(tables):
    """Join Arrow tables shorter than MIN_CHUNK_ROWS to their predecessor."""
    held = None
    for f in tables:
        if held is None:
            held = f
        elif f.num_rows < MIN_CHUNK_ROWS:
            held = pa.concat_tables([held, f])
        else:
            yield held
            held = f
    if held is not None:
        yield held


def count_rows(paths) -> int | None:
    """Total data rows of Parquet files from their metadata (None if any is not Parquet)."""
    total = 0
    for p in paths:
        if not os.path.exists(p):
            raise InputError("file not found", path=str(p))
        if not str(p).lower().endswith((".parquet", ".pq")):
            return None
        try:
            total += pq.ParquetFile(p).metadata.num_rows
        except (OSError, pa.ArrowInvalid) as exc:
            raise InputError(f"cannot read Parquet metadata: {exc}", path=str(p)) from None
    return total


def _file_sha256(path: str, stop: threading.Event | None = None) -> str | None:
    """SHA-256 of a file (hex); None if ``stop`` is set before it is done."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 22), b""):
            if stop is not None and stop.is_set():
                return None
            h.update(block)
    return h.hexdigest()


class _Hasher:
    """The SHA-256 of files, computed in a background thread (see RecordReader.__iter__)."""

    def __init__(self, paths):
        self._paths = list(paths)
        self._out: dict = {}
        self._exc: BaseException | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._work, name="rcatool-sha256", daemon=True)
        self._thread.start()

    def _work(self):
        try:
            for p in self._paths:
                digest = _file_sha256(p, self._stop)
                if digest is None:
                    return
                self._out[p] = digest
        except BaseException as exc:    # re-raised by result()
            self._exc = exc

    def result(self) -> dict:
        """{path: hex digest} once every file is hashed (raises the thread's error)."""
        self._thread.join()
        if self._exc is not None:
            raise self._exc
        return dict(self._out)

    def cancel(self):
        """Stop hashing (iteration abandoned or failed) and wait for the thread."""
        self._stop.set()
        self._thread.join()


def _frames(path: str, chunk_rows: int, cfg: LogConfig) -> Iterator[pa.Table]:
    """The file's rows as Arrow tables of about ``chunk_rows`` rows."""
    low = path.lower()
    if not os.path.exists(path):
        raise InputError("file not found", path=path)
    try:
        if low.endswith((".parquet", ".pq")):
            # pre_buffer=False: with it, pyarrow keeps every decoded column chunk of the
            # file alive while iterating (measured: +20 B/row, 555 MB at the end of a
            # month of 10 Hz); without it memory stays flat at the same speed
            pf = pq.ParquetFile(path, pre_buffer=False)
            for batch in pf.iter_batches(batch_size=chunk_rows):
                yield pa.Table.from_batches([batch])
            return
        if low.endswith((".csv", ".csv.gz", ".txt")):
            read = pacsv.ReadOptions(block_size=min(max(1 << 20, chunk_rows * 60), 1 << 30),
                                     skip_rows=cfg.skip_rows)
            parse = pacsv.ParseOptions(delimiter=cfg.delimiter or ",")
            conv = pacsv.ConvertOptions(strings_can_be_null=True)
            with pacsv.open_csv(path, read_options=read, parse_options=parse,
                                convert_options=conv) as reader:
                pending = []
                size = 0
                for batch in reader:
                    pending.append(batch)
                    size += batch.num_rows
                    if size >= chunk_rows:
                        yield pa.Table.from_batches(pending)
                        pending, size = [], 0
                if pending:
                    yield pa.Table.from_batches(pending)
            return
    except (pa.ArrowInvalid, OSError) as exc:
        raise InputError(f"cannot read: {str(exc).splitlines()[0]}", path=path) from None
    raise InputError("unsupported file type for streaming (expected .parquet, .csv or .csv.gz)",
                     path=path)


@njit(cache=True)
def copy_checked(v, out, lo, hi):
    """Copy ``v`` into ``out`` (as float); True if every value is finite and in [lo, hi].

    The value checks of a clean chunk (:meth:`rcatool.io.chunks.RecordReader._fast`)
    in one pass instead of four (finite, min, max, copy); stops at the first
    value that fails (``out`` is then incomplete).
    """
    for i in range(v.shape[0]):
        x = float(v[i])
        if not (math.isfinite(x) and x >= lo and x <= hi):
            return False
        out[i] = x
    return True


@njit(cache=True)
def step_deviation(t, scale, dt):
    """Largest deviation ``|(t[i+1] - t[i]) - dt|`` of the times ``t * scale`` from the
    period ``dt``, as NumPy's ``abs(diff(t * scale) - dt).max()``; inf if a time is not
    finite (a chunk with such a time is not clean)."""
    n = t.shape[0]
    prev = float(t[0]) * scale
    if not math.isfinite(prev):
        return math.inf
    dev = 0.0
    for i in range(1, n):
        cur = float(t[i]) * scale
        if not math.isfinite(cur):
            return math.inf
        d = abs((cur - prev) - dt)
        if d > dev:
            dev = d
        prev = cur
    return dev
