"""Read a reactor temperature log into a canonical, uniformly sampled record.

Entry point: :func:`read_log`. Supported inputs are ``.csv``, ``.csv.gz`` and
``.parquet`` files in the *wide* layout (one column per signal) or the *long*
historian layout (``tag, time, value[, quality]``), and pandas DataFrames in
the wide layout. Columns are mapped onto the canonical names ``time``, ``Tp``,
``Tu``, ``pc1``, ``pc2`` (required), ``Tpi``, ``Tui`` (optional) by a
:class:`~rcatool.io.logconfig.LogConfig`; values are converted to degC and Pa.

Repairs (each reported in :attr:`LogData.warnings`, with count and first row)
and refusals (:class:`~rcatool.errors.InputError`) are listed in the
docstring of :func:`read_log`.
"""

from __future__ import annotations

import codecs
import csv
import dataclasses
import difflib
import gzip
import hashlib
import os
import re
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from rcatool.errors import ConfigError, InputError
from rcatool.io.logconfig import (COMMANDS, OPTIONAL_SIGNALS, REQUIRED_SIGNALS,
                               SIGNALS, TEMPERATURES, LogConfig,
                               parse_log_table)
from rcatool.io.units import PLAUSIBLE_DEGC, suggest_unit, to_degc, to_pa

__all__ = ["LogData", "read_log", "LogConfig"]

#: Largest timestamp jitter [fraction of dt] still snapped onto the grid.
JITTER_TOL = 0.1
#: A grid longer than this many times the sample count means a bad timestamp.
_GRID_POINTS_MAX_FACTOR = 100
_HEAD_BYTES = 256 * 1024
_MAGIC = [
    (b"\x89PNG", "a PNG image"), (b"\xff\xd8\xff", "a JPEG image"),
    (b"GIF8", "a GIF image"), (b"%PDF", "a PDF document"),
    (b"PK\x03\x04", "a ZIP archive (an .xlsx workbook?)"),
    (b"\xd0\xcf\x11\xe0", "an OLE document (an .xls workbook?)"),
    (b"SQLite format 3", "an SQLite database"), (b"PAR1", "a Parquet file"),
    (b"\x1f\x8b", "gzip-compressed data"), (b"BZh", "bzip2-compressed data"),
    (b"\xfd7zXZ", "xz-compressed data"),
]
_NUM_RX = r"^[-+]?((\d+\.?\d*|\.\d+)([eE][-+]?\d+)?|(?i:inf|infinity|nan))$"
_ZONE_RX = r"(Z|[+-]\d\d(:?\d\d)?)$"
_CONTROL_RX = re.compile(r"[\x00-\x08\x0b\x0c\x0e-\x1f]")


# =========================================================================
# Result
# =========================================================================
@dataclass
class LogData:
    """A canonical, uniformly sampled log record.

    Attributes
    ----------
    path : str or None
        The file read (None for a DataFrame).
    sha256 : str or None
        SHA-256 of the file bytes (hex), None for a DataFrame.
    rows : int
        Data rows in the source (header excluded; long layout: all rows).
    time_s : numpy.ndarray
        Time [s] since the first sample, float64, uniform grid ``k * dt``.
    t0 : pandas.Timestamp or None
        Time-zone-aware timestamp of ``time_s == 0``; None when the log has
        plain numeric times.
    dt : float
        Sampling period [s].
    signals : dict of str to numpy.ndarray
        Canonical name -> float64 values in degC (temperatures) or Pa
        (commands), same length as `time_s`; NaN marks a missing sample.
        Always ``Tp``, ``Tu``, ``pc1``, ``pc2``; ``Tpi``/``Tui`` if present.
    warnings : list of str
        Every repair the reader made, with counts and first row.
    gaps : list of (float, float)
        ``(from_s, to_s)`` [s] of sampling gaps longer than the gap limit;
        samples strictly inside are NaN.
    segments : list of (int, int)
        Index ranges ``[start, stop)`` of contiguous data between gaps.
    resampled : bool
        True when irregular samples were interpolated onto the grid.
    sources : dict of str to str
        Canonical name -> source column or tag actually used.
    offset_s : float
        Time [s] of ``time_s[0]`` since the first sample of the original
        record (non-zero for :meth:`segment` results).
    """

    path: str | None
    sha256: str | None
    rows: int
    time_s: np.ndarray
    t0: pd.Timestamp | None
    dt: float
    signals: dict[str, np.ndarray]
    warnings: list[str] = field(default_factory=list)
    gaps: list[tuple[float, float]] = field(default_factory=list)
    segments: list[tuple[int, int]] = field(default_factory=list)
    resampled: bool = False
    sources: dict[str, str] = field(default_factory=dict)
    offset_s: float = 0.0

    def __len__(self) -> int:
        return len(self.time_s)

    def to_frame(self) -> pd.DataFrame:
        """Return a DataFrame with column ``time`` [s] and the signals.

        The index is :meth:`timestamps` when the log has timestamps (named
        ``timestamp``), else a RangeIndex.
        """
        frame = pd.DataFrame({"time": self.time_s, **self.signals})
        stamps = self.timestamps()
        if stamps is not None:
            frame.index = stamps
        return frame

    def timestamps(self) -> pd.DatetimeIndex | None:
        """Return the tz-aware timestamp of every sample, or None."""
        if self.t0 is None:
            return None
        ns = np.rint(self.time_s * 1e9).astype(np.int64)
        return pd.DatetimeIndex(self.t0 + pd.to_timedelta(ns, unit="ns"),
                                name="timestamp")

    def segment(self, i: int) -> LogData:
        """Return segment `i` (see :attr:`segments`) as its own LogData.

        Its `time_s` restarts at 0, `t0` and `offset_s` are shifted.
        """
        start, stop = self.segments[i]
        shift = float(self.time_s[start]) if stop > start else 0.0
        t0 = None if self.t0 is None else \
            self.t0 + pd.Timedelta(int(round(shift * 1e9)), unit="ns")
        return dataclasses.replace(
            self, time_s=self.time_s[start:stop] - shift, t0=t0,
            signals={k: v[start:stop].copy() for k, v in self.signals.items()},
            warnings=list(self.warnings), gaps=[],
            segments=[(0, stop - start)], offset_s=self.offset_s + shift)


# =========================================================================
# Reading context: file label, row numbering, warnings
# =========================================================================
@dataclass
class _Ctx:
    cfg: LogConfig
    path: str | None
    kind: str                      # "csv", "csv.gz", "parquet", "frame"
    warnings: list[str] = field(default_factory=list)
    rows_total: int = 0

    def where(self, row: int | None) -> str:
        """'row R (line L)' for messages; row counts data rows from 1."""
        if row is None:
            return "an unknown row"
        if self.kind in ("csv", "csv.gz"):
            return f"row {row} (line {row + 1 + self.cfg.skip_rows})"
        return f"row {row}"

    def error(self, message: str, column: str | None = None,
              row: int | None = None) -> InputError:
        return InputError(message, path=self.path, column=column, row=row)

    def warn(self, message: str) -> None:
        self.warnings.append(message)


@dataclass
class _Table:
    """Selected source columns (pyarrow) in file order."""

    columns: dict[str, pa.ChunkedArray]   # role -> array
    sources: dict[str, str]               # role -> source column name
    layout: str                           # "wide" or "long"
    row_of: np.ndarray                    # data row number of each row


# =========================================================================
# Public entry point
# =========================================================================
def read_log(source, config: LogConfig | None = None, *,
             pc_limits: dict[str, tuple[float, float]] | None = None,
             tz: str | None = None) -> LogData:
    """Read a log file (or a wide DataFrame) into a canonical :class:`LogData`.

    Parameters
    ----------
    source : str, os.PathLike or pandas.DataFrame
        A ``.csv``, ``.csv.gz`` or ``.parquet`` file, or a DataFrame (wide
        layout; the time may also be its index, named like the time column;
        or long layout).
    config : LogConfig or dict, optional
        Column mapping, units, layout and repair limits (a dict is parsed as
        a ``[log]`` table); defaults apply.
    pc_limits : dict of str to (float, float), optional
        Valve command range ``{"pc1": (lo, hi), "pc2": (lo, hi)}`` [Pa].
        Commands outside it by at most ``config.clip_margin`` of the span
        are clipped onto it (warning); further out they are invalid values
        (set missing if sporadic, refused otherwise).
    tz : str, optional
        Time zone of naive timestamps; overrides ``config.tz``. Default UTC.

    Returns
    -------
    LogData

    Raises
    ------
    InputError
        The file is unreadable or not a valid log; the message names the
        file, the column, the first offending row and what was expected.
    ConfigError
        `pc_limits` or `tz` is invalid.

    Notes
    -----
    Repairs, reported in ``warnings`` (a "bad value" is text in a numeric
    column such as ``I/O Timeout``, an empty cell, NaN/inf, a bad quality
    flag, an implausible temperature or a command far outside `pc_limits`):

    * bad values of a signal, at most ``max_bad_fraction`` (5 %) of its
      samples -> missing (NaN); more -> refused (optional signals ``Tpi``,
      ``Tui`` are dropped instead, unless mapped explicitly);
    * unreadable times, at most ``max_bad_fraction`` of rows -> rows dropped;
    * CSV lines with a wrong field count (e.g. a cut last line), at most
      ``max_bad_fraction`` of lines -> skipped;
    * out-of-order rows -> sorted (stable);
    * duplicate timestamps -> identical rows dropped; conflicting rows: the
      first in file order is kept;
    * irregular sampling -> resampled onto a uniform grid at the median
      interval (or ``dt_s``): linear interpolation for temperatures,
      previous-value hold for commands (``resampled=True``);
    * timestamp jitter up to 10 % of dt -> snapped onto the grid;
    * gaps longer than ``max_gap_s`` (default ``max(5 s, 20 dt)``) -> not
      interpolated; NaN inside, listed in ``gaps``, split into ``segments``.
    """
    if isinstance(config, dict):
        config = parse_log_table(config)
    cfg = config if config is not None else LogConfig()
    if tz is not None:
        cfg = dataclasses.replace(cfg, tz=tz)
    limits = _check_limits(pc_limits)
    if isinstance(source, pd.DataFrame):
        ctx = _Ctx(cfg, None, "frame")
        table = _load_frame(ctx, source)
        sha = None
    elif isinstance(source, (str, os.PathLike)):
        path = str(source)
        ctx = _Ctx(cfg, path, _format_of(path))
        table = _load_file(ctx)
        sha = _sha256(ctx)
    else:
        raise InputError(f"expected a file path or a pandas DataFrame, got "
                         f"{type(source).__name__}")
    return _build(ctx, table, limits, sha)


def _check_limits(pc_limits) -> dict[str, tuple[float, float]]:
    if pc_limits is None:
        return {}
    out = {}
    for name, lim in dict(pc_limits).items():
        if name not in COMMANDS:
            raise ConfigError(f"pc_limits: unknown command {name!r}; "
                              f"allowed: {', '.join(COMMANDS)}")
        try:
            lo, hi = (float(v) for v in lim)
        except (TypeError, ValueError):
            raise ConfigError(f"pc_limits[{name!r}] = {lim!r}: expected "
                              "(low, high) in Pa") from None
        if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
            raise ConfigError(f"pc_limits[{name!r}] = {lim!r}: expected "
                              "finite low < high in Pa")
        out[name] = (lo, hi)
    return out


def _sha256(ctx: _Ctx) -> str:
    digest = hashlib.sha256()
    try:
        with open(ctx.path, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                digest.update(block)
    except OSError as exc:
        raise ctx.error(f"cannot read file: {exc.strerror or exc}") from None
    return digest.hexdigest()


# =========================================================================
# File format and content sniffing
# =========================================================================
def _format_of(path: str) -> str:
    name = Path(path).name.lower()
    p = Path(path)
    if not p.exists():
        raise InputError("file not found", path=path)
    if p.is_dir():
        raise InputError("is a directory, expected a log file", path=path)
    for suffix, kind in ((".csv.gz", "csv.gz"), (".csv", "csv"),
                         (".parquet", "parquet"), (".pq", "parquet")):
        if name.endswith(suffix):
            return kind
    ext = "".join(p.suffixes[-2:]) or "(none)"
    raise InputError(f"unknown file extension {ext!r}; supported: .csv, "
                     ".csv.gz, .parquet (export spreadsheets as CSV)",
                     path=path)


def _read_head(ctx: _Ctx) -> bytes:
    try:
        with open(ctx.path, "rb") as fh:
            head = fh.read(_HEAD_BYTES)
    except OSError as exc:
        raise ctx.error(f"cannot read file: {exc.strerror or exc}") from None
    if not head:
        raise ctx.error("file is empty (0 bytes); expected a log with a "
                        "header and data rows")
    return head


def _magic_name(head: bytes) -> str | None:
    for magic, what in _MAGIC:
        if head.startswith(magic):
            return what
    return None


def _check_magic(ctx: _Ctx, head: bytes) -> None:
    what = _magic_name(head)
    expected = {"csv": None, "csv.gz": "gzip-compressed data",
                "parquet": "a Parquet file"}[ctx.kind]
    if what == expected:
        return
    label = {"csv": "a CSV text file", "csv.gz": "a gzip-compressed CSV",
             "parquet": "a Parquet file"}[ctx.kind]
    if what is not None:
        raise ctx.error(f"file content is {what}, not {label} as its "
                        "extension says")
    if expected is not None:
        raise ctx.error(f"file content is not {label} (magic bytes missing); "
                        "the file is corrupt or misnamed")


# =========================================================================
# Column resolution (shared by CSV, Parquet and DataFrame)
# =========================================================================
def _match(wanted: str, names: list[str]) -> str | None:
    """Find `wanted` among `names`: exact, then stripped, then caseless."""
    if wanted in names:
        return wanted
    stripped = [n for n in names if n.strip() == wanted.strip()]
    if len(stripped) == 1:
        return stripped[0]
    caseless = [n for n in names if n.strip().lower() == wanted.strip().lower()]
    return caseless[0] if len(caseless) == 1 else None


def _resolve(ctx: _Ctx, names: list[str]) -> tuple[str, dict[str, str]]:
    """Choose the layout and map roles onto source column names."""
    cfg = ctx.cfg
    layout = cfg.layout
    if layout == "auto":
        layout = _auto_layout(cfg, names)
    if layout == "wide":
        roles = {"time": cfg.time_source}
        roles.update({s: cfg.source_of(s) for s in REQUIRED_SIGNALS})
        optional = {s: cfg.source_of(s) for s in OPTIONAL_SIGNALS}
    else:
        roles = {"tag": cfg.tag_column, "time": cfg.time_source,
                 "value": cfg.value_column}
        optional = {"quality": cfg.quality_column}
    found, missing = _find_roles(roles, names)
    for role, src in optional.items():
        hit = _match(src, names)
        if hit is not None:
            found[role] = hit
        elif role in cfg.mapping:
            missing[role] = src
    if missing:
        raise _missing_error(ctx, missing, names, layout, set(found.values()))
    _check_duplicates(ctx, found, names)
    return layout, found


def _auto_layout(cfg: LogConfig, names: list[str]) -> str:
    wide = [cfg.time_source] + [cfg.source_of(s) for s in REQUIRED_SIGNALS]
    if all(_match(w, names) is not None for w in wide):
        return "wide"
    long_ = (cfg.tag_column, cfg.value_column, cfg.time_source)
    if all(_match(w, names) is not None for w in long_):
        return "long"
    return "wide"


def _find_roles(roles: dict[str, str], names: list[str]):
    found, missing = {}, {}
    for role, src in roles.items():
        hit = _match(src, names)
        if hit is None:
            missing[role] = src
        else:
            found[role] = hit
    return found, missing


def _closest(word: str, names: list[str], used: set[str]) -> list[str]:
    """Up to 3 names like `word` (difflib, then prefix), not already used."""
    free = [n for n in names if n not in used]
    close = difflib.get_close_matches(word, free, n=2, cutoff=0.4)
    close += [n for n in free if n.lower().startswith(word.lower())
              and n not in close][:1]
    return close


def _missing_error(ctx: _Ctx, missing: dict[str, str], names: list[str],
                   layout: str, used: set[str]) -> InputError:
    parts, hints = [], []
    for role, src in missing.items():
        parts.append(repr(src) if role == src else f"{role!r} (looked for "
                     f"{src!r})")
        close = _closest(src, names, used)
        if close:
            hints.append(f"{src!r} -> " + " or ".join(map(repr, close)))
    shown = ", ".join(map(repr, names[:20])) + (" ..." if len(names) > 20
                                               else "")
    msg = (f"missing column(s) {', '.join(parts)} ({layout} layout). "
           f"The file has column(s): {shown or '(none)'}.")
    if hints:
        msg += " Closest names: " + "; ".join(hints) + "."
    if len(names) == 1 and any(d in names[0] for d in ",;\t|"):
        msg += " Only one column was found: is the delimiter right?"
    if layout == "wide" and {"tag", "value"} <= {n.lower() for n in names}:
        msg += " This looks like the long historian layout: set layout = 'long'."
    msg += " Map columns with [log.mapping] or --map NAME=COLUMN."
    return ctx.error(msg, column=next(iter(missing)))


def _check_duplicates(ctx: _Ctx, found: dict[str, str], names: list[str]):
    for role, name in found.items():
        count = names.count(name)
        if count > 1:
            raise ctx.error(f"column {name!r} appears {count} times in the "
                            "header; expected unique column names",
                            column=role)


# =========================================================================
# Loaders
# =========================================================================
def _load_file(ctx: _Ctx) -> _Table:
    head = _read_head(ctx)
    _check_magic(ctx, head)
    if ctx.kind == "parquet":
        return _load_parquet(ctx)
    return _load_csv(ctx)


def _load_parquet(ctx: _Ctx) -> _Table:
    try:
        pfile = pq.ParquetFile(ctx.path)
        names = list(pfile.schema_arrow.names)
    except (pa.ArrowException, OSError, ValueError) as exc:
        raise ctx.error("not a readable Parquet file (truncated or corrupt: "
                        f"{_first_line(exc)})") from None
    layout, found = _resolve(ctx, names)
    try:
        table = pfile.read(columns=list(dict.fromkeys(found.values())))
    except (pa.ArrowException, OSError, ValueError) as exc:
        raise ctx.error("Parquet data cannot be read (truncated or corrupt: "
                        f"{_first_line(exc)})") from None
    cols = {role: table.column(name) for role, name in found.items()}
    for role, col in cols.items():
        _validate_text(ctx, role, col)
    ctx.rows_total = table.num_rows
    return _Table(cols, found, layout, np.arange(1, table.num_rows + 1))


def _validate_text(ctx: _Ctx, role: str, col: pa.ChunkedArray) -> None:
    """Parquet does not check UTF-8 on read: do it, to fail cleanly."""
    typ = _plain_type(col.type)
    if not (pa.types.is_string(typ) or pa.types.is_large_string(typ)):
        return
    try:
        col.validate(full=True)
    except pa.ArrowInvalid as exc:
        raise ctx.error(f"invalid text data (corrupt file?): "
                        f"{_first_line(exc)}", column=role) from None


def _plain_type(typ: pa.DataType) -> pa.DataType:
    return typ.value_type if pa.types.is_dictionary(typ) else typ


def _load_frame(ctx: _Ctx, frame: pd.DataFrame) -> _Table:
    time_name = ctx.cfg.time_source
    if time_name not in frame.columns and frame.index.name == time_name:
        frame = frame.reset_index()
    names = [str(c) for c in frame.columns]
    layout, found = _resolve(ctx, names)
    by_name = dict(zip(names, frame.columns))
    cols = {role: _series_to_arrow(ctx, frame[by_name[name]], role)
            for role, name in found.items()}
    ctx.rows_total = len(frame)
    return _Table(cols, found, layout, np.arange(1, len(frame) + 1))


def _series_to_arrow(ctx: _Ctx, series: pd.Series, role: str) -> pa.ChunkedArray:
    try:
        if pd.api.types.is_object_dtype(series.dtype):
            arr = pa.array(series.astype("string"), from_pandas=True)
        else:
            arr = pa.array(series, from_pandas=True)
    except (pa.ArrowException, TypeError, ValueError) as exc:
        raise ctx.error(f"cannot convert column: {_first_line(exc)}",
                        column=role) from None
    return pa.chunked_array([arr])


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0][:300] if text else type(exc).__name__


# -- CSV ------------------------------------------------------------------
def _load_csv(ctx: _Ctx) -> _Table:
    text, encoding = _csv_head_text(ctx)
    names, delimiter = _csv_header(ctx, text)
    layout, found = _resolve(ctx, names)
    numeric = _float_candidates(ctx, found, text, names, delimiter)
    table, bad_lines = _csv_read(ctx, names, list(dict.fromkeys(
        found.values())), numeric, encoding, delimiter)
    row_of = _csv_row_numbers(ctx, table.num_rows, bad_lines)
    cols = {role: table.column(name) for role, name in found.items()}
    return _Table(cols, found, layout, row_of)


def _float_candidates(ctx: _Ctx, found: dict[str, str], text: str,
                      names: list[str], delimiter: str) -> set[str]:
    """Columns first read as float64 (less memory than text)."""
    if ctx.cfg.decimal != ".":
        return set()
    out = {name for role, name in found.items() if role in SIGNALS
           or role == "value"}
    if "time" in found and _head_numeric(ctx, text, names.index(found["time"]),
                                         delimiter):
        out.add(found["time"])
    return out


def _head_numeric(ctx: _Ctx, text: str, col: int, delimiter: str) -> bool:
    lines = text.splitlines()[ctx.cfg.skip_rows + 1: ctx.cfg.skip_rows + 21]
    cells = [row[col] for row in csv.reader(lines, delimiter=delimiter)
             if len(row) > col and row[col].strip()]
    ok = 0
    for cell in cells:
        try:
            float(cell)
            ok += 1
        except ValueError:
            pass
    return bool(cells) and ok >= len(cells) / 2


def _csv_head_bytes(ctx: _Ctx) -> bytes:
    if ctx.kind == "csv":
        return _read_head(ctx)
    try:
        with gzip.open(ctx.path, "rb") as fh:
            return fh.read(_HEAD_BYTES)
    except EOFError:
        raise ctx.error("gzip stream is truncated (the file was cut short); "
                        "copy or export it again") from None
    except (OSError, zlib.error) as exc:
        raise ctx.error(f"cannot decompress gzip data: {_first_line(exc)}") \
            from None


def _csv_head_text(ctx: _Ctx) -> tuple[str, str]:
    """Decode the start of the CSV; return (text, pyarrow encoding)."""
    raw = _csv_head_bytes(ctx)
    whole = len(raw) < _HEAD_BYTES
    if not raw.strip():
        raise ctx.error("file has no header and no data (only whitespace)")
    if raw.startswith((codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE)):
        return _decode(ctx, raw, "utf-16", final=whole), "utf-16"
    if raw.startswith(codecs.BOM_UTF8):
        raw = raw[len(codecs.BOM_UTF8):]
    what = _magic_name(raw) if ctx.kind == "csv.gz" else None
    if what is not None or b"\x00" in raw:
        raise ctx.error(f"content is {what or 'binary data'}, not CSV text")
    try:
        text = _decode(ctx, raw, "utf-8", strict=True, final=whole)
        encoding = "utf8"
    except UnicodeDecodeError:
        text, encoding = _decode(ctx, raw, "cp1252", final=whole), "cp1252"
    _check_text(ctx, text)
    return text, encoding


def _decode(ctx: _Ctx, raw: bytes, encoding: str, strict: bool = False,
            final: bool = False) -> str:
    decoder = codecs.getincrementaldecoder(encoding)()
    try:
        return decoder.decode(raw, final=final)
    except UnicodeDecodeError:
        if strict:
            raise
        raise ctx.error("content is binary data (not decodable text), not "
                        "CSV") from None


def _check_text(ctx: _Ctx, text: str) -> None:
    controls = len(_CONTROL_RX.findall(text))
    if controls > max(2, len(text) // 200):
        raise ctx.error("content is binary data (control characters), not "
                        "CSV text")
    start = text.lstrip()[:1]
    if start in ("{", "["):
        raise ctx.error("content looks like JSON, not CSV; expected a header "
                        "line such as 'time,Tp,Tu,pc1,pc2'")
    if start == "<":
        raise ctx.error("content looks like HTML/XML, not CSV")


def _csv_header(ctx: _Ctx, text: str) -> tuple[list[str], str]:
    lines = text.splitlines()
    skip = ctx.cfg.skip_rows
    if len(lines) <= skip or not lines[skip].strip():
        raise ctx.error(f"no header line found at line {skip + 1}; expected "
                        "column names such as 'time,Tp,Tu,pc1,pc2'")
    header = lines[skip]
    delimiter = ctx.cfg.delimiter or max(",;\t|", key=header.count)
    if header.count(delimiter) == 0:
        delimiter = ","
    names = next(csv.reader([header], delimiter=delimiter))
    return names, delimiter


def _csv_read(ctx: _Ctx, names: list[str], include: list[str],
              numeric: set[str], encoding: str, delimiter: str,
              threads: bool = True) -> tuple[pa.Table, list]:
    """Read the selected columns; float64 where possible, else text.

    A float64 column holding text (e.g. ``I/O Timeout``) makes pyarrow fail
    naming the column; that column is then re-read as text and converted by
    :func:`_to_float`, which sets the text cells missing.
    """
    types = {c: pa.float64() if c in numeric else pa.string() for c in include}
    while True:
        try:
            table, bad_lines = _csv_read_once(ctx, include, types, encoding,
                                              delimiter, threads)
        except pa.ArrowInvalid as exc:
            name = _failed_column(exc, names)
            if name is None or types.get(name) == pa.string():
                raise _csv_read_error(ctx, exc) from None
            types[name] = pa.string()
            continue
        if bad_lines and None in bad_lines and threads:
            threads = False
            continue
        return table, bad_lines


def _failed_column(exc: BaseException, names: list[str]) -> str | None:
    match = re.search(r"In CSV column #(\d+):.*?CSV conversion error",
                      str(exc))
    if match and int(match.group(1)) < len(names):
        return names[int(match.group(1))]
    return None


def _csv_read_once(ctx: _Ctx, include, types, encoding, delimiter, threads):
    bad_lines: list = []

    def on_invalid(row) -> str:
        bad_lines.append(row.number)
        return "skip"

    read = pacsv.ReadOptions(skip_rows=ctx.cfg.skip_rows, encoding=encoding,
                             use_threads=threads)
    parse = pacsv.ParseOptions(delimiter=delimiter,
                               invalid_row_handler=on_invalid)
    convert = pacsv.ConvertOptions(
        include_columns=include, column_types=types, null_values=[""],
        strings_can_be_null=True, quoted_strings_can_be_null=True)
    stream = None
    try:
        stream = pa.input_stream(ctx.path, compression="gzip"
                                 if ctx.kind == "csv.gz" else None)
        table = pacsv.read_csv(stream, read_options=read, parse_options=parse,
                               convert_options=convert)
    except pa.ArrowInvalid:
        raise
    except (pa.ArrowException, OSError, ValueError, UnicodeError) as exc:
        raise _csv_read_error(ctx, exc) from None
    finally:
        if stream is not None:
            stream.close()
    return table, bad_lines


def _csv_read_error(ctx: _Ctx, exc: BaseException) -> InputError:
    reason = _first_line(exc)
    if ctx.kind == "csv.gz" and ("runcated" in reason or "gzip" in reason
                                 or isinstance(exc, OSError)):
        return ctx.error(f"gzip data is truncated or corrupt ({reason}); copy "
                         "or export the file again")
    if "Empty CSV" in reason:
        return ctx.error("file has a header but no data rows")
    if "UTF8" in reason or "UTF-8" in reason or isinstance(exc, UnicodeError):
        return ctx.error(f"invalid text encoding ({reason}); expected UTF-8 "
                         "CSV text")
    return ctx.error(f"cannot parse CSV: {reason}")


def _csv_row_numbers(ctx: _Ctx, n_rows: int, bad_lines: list) -> np.ndarray:
    """Data row number of every parsed row, and warn about skipped lines."""
    total = n_rows + len(bad_lines)
    ctx.rows_total = total
    if not bad_lines:
        return np.arange(1, n_rows + 1)
    bad_rows = np.array(sorted(bad_lines), dtype=np.int64) - 1 - \
        ctx.cfg.skip_rows
    first = int(bad_rows[0])
    cut = " (the last line is cut: truncated file?)" if bad_rows[-1] == total \
        else ""
    if len(bad_rows) > ctx.cfg.max_bad_fraction * total:
        raise ctx.error(f"{len(bad_rows)} of {total} lines have the wrong "
                        f"number of fields{cut}; first at "
                        f"{ctx.where(first)}. Is the delimiter right?",
                        row=first)
    ctx.warn(f"skipped {len(bad_rows)} line(s) with the wrong number of "
             f"fields{cut}; first at {ctx.where(first)}")
    return np.setdiff1d(np.arange(1, total + 1), bad_rows)


# =========================================================================
# Conversion of columns
# =========================================================================
def _plain(arr: pa.ChunkedArray) -> pa.ChunkedArray:
    if pa.types.is_dictionary(arr.type):
        return arr.cast(arr.type.value_type)
    return arr


def _is_text(typ: pa.DataType) -> bool:
    return pa.types.is_string(typ) or pa.types.is_large_string(typ)


def _is_number(typ: pa.DataType) -> bool:
    return (pa.types.is_integer(typ) or pa.types.is_floating(typ)
            or pa.types.is_decimal(typ) or pa.types.is_boolean(typ))


def _to_numpy(arr: pa.ChunkedArray) -> np.ndarray:
    """float64 array; nulls -> NaN."""
    out = pc.fill_null(arr.cast(pa.float64()), np.nan).to_numpy()
    return out if out.flags.writeable else out.copy()


def _to_float(ctx: _Ctx, arr: pa.ChunkedArray, role: str):
    """Convert a column to float64.

    Returns
    -------
    values : numpy.ndarray
        float64, NaN where empty or text.
    empty, text : numpy.ndarray of bool
        Null cells; non-numeric text cells.
    """
    arr = _plain(arr)
    n = len(arr)
    if _is_number(arr.type) or pa.types.is_null(arr.type):
        empty = arr.is_null().to_numpy(zero_copy_only=False)
        return _to_numpy(arr), empty, np.zeros(n, bool)
    if not _is_text(arr.type):
        raise ctx.error(f"column has type {arr.type}; expected numbers",
                        column=role)
    if ctx.cfg.decimal == ",":
        arr = pc.replace_substring(arr, ",", ".")
    try:
        values = pc.cast(arr, pa.float64())
        empty = arr.is_null().to_numpy(zero_copy_only=False)
        return _to_numpy(values), empty, np.zeros(n, bool)
    except pa.ArrowInvalid:
        return _to_float_slow(arr)


def _to_float_slow(arr: pa.ChunkedArray):
    trimmed = pc.utf8_trim_whitespace(arr)
    trimmed = pc.if_else(pc.equal(trimmed, ""), None, trimmed)
    empty = trimmed.is_null().to_numpy(zero_copy_only=False)
    ok = pc.fill_null(pc.match_substring_regex(trimmed, _NUM_RX), False)
    kept = pc.if_else(ok, trimmed, None)
    try:
        values = _to_numpy(pc.cast(kept, pa.float64()))
    except pa.ArrowInvalid:  # exotic spelling the regex let through
        values = pd.to_numeric(pd.Series(kept.to_numpy(zero_copy_only=False)),
                               errors="coerce").to_numpy(np.float64)
    text = ~ok.to_numpy(zero_copy_only=False) & ~empty
    values[text] = np.nan
    return values, empty, text


def _top_values(arr: pa.ChunkedArray, mask: np.ndarray, k: int = 3) -> str:
    """Most common text values where `mask`, e.g. "'I/O Timeout' x3"."""
    picked = _plain(arr).filter(pa.array(mask))
    if not _is_text(picked.type):
        picked = picked.cast(pa.string())
    counts = pc.value_counts(picked).to_pylist()
    counts.sort(key=lambda d: -d["counts"])
    shown = [f"{d['values']!r} x{d['counts']}" for d in counts[:k]]
    more = ", ..." if len(counts) > k else ""
    return ", ".join(shown) + more


# -- time ---------------------------------------------------------------------
@dataclass
class _Times:
    seconds: np.ndarray        # float64 [s] since `origin`, NaN if bad
    origin: pd.Timestamp | None  # tz-aware origin for timestamps
    text_bad: np.ndarray       # bool: unreadable non-empty cell


def _parse_time(ctx: _Ctx, arr: pa.ChunkedArray) -> _Times:
    arr = _plain(arr)
    typ = arr.type
    if pa.types.is_timestamp(typ) or pa.types.is_date(typ):
        return _time_from_stamps(ctx, arr)
    if _is_number(typ) or pa.types.is_null(typ):
        return _time_from_numbers(ctx, arr)
    if _is_text(typ):
        return _time_from_text(ctx, arr)
    raise ctx.error(f"time column has type {typ}; expected float seconds or "
                    "timestamps", column="time")


def _time_from_numbers(ctx: _Ctx, arr: pa.ChunkedArray,
                       values: np.ndarray | None = None,
                       text_bad: np.ndarray | None = None) -> _Times:
    if values is None:
        values = _to_numpy(arr)
    values = values * (1e-3 if ctx.cfg.time_unit == "ms" else 1.0)
    values[~np.isfinite(values)] = np.nan
    if text_bad is None:
        text_bad = np.zeros(len(values), bool)
    return _Times(values, None, text_bad)


def _time_from_text(ctx: _Ctx, arr: pa.ChunkedArray) -> _Times:
    if ctx.cfg.time_format is None and _looks_numeric(ctx, arr):
        values, empty, text = _to_float(ctx, arr, "time")
        numeric = int(np.count_nonzero(~empty & ~text))
        if numeric and numeric >= np.count_nonzero(~empty) / 2:
            return _time_from_numbers(ctx, arr, values, text)
    ns, tzinfo = _text_to_ns(ctx, arr)
    empty = arr.is_null().to_numpy(zero_copy_only=False)
    return _times_from_ns(ctx, ns, tzinfo, (ns == _NAT) & ~empty)


_NAT = np.iinfo(np.int64).min


def _looks_numeric(ctx: _Ctx, arr: pa.ChunkedArray) -> bool:
    """True when most of the first 200 non-empty cells are numbers."""
    sample = pc.drop_null(arr).slice(0, 200)
    if ctx.cfg.decimal == ",":
        sample = pc.replace_substring(sample, ",", ".")
    if len(sample) == 0:
        return True
    ok = pc.match_substring_regex(pc.utf8_trim_whitespace(sample), _NUM_RX)
    return (pc.sum(pc.cast(ok, pa.int64())).as_py() or 0) >= len(sample) / 2


def _text_to_ns(ctx: _Ctx, arr: pa.ChunkedArray):
    """Parse text timestamps -> (int64 ns with NaT sentinel, tz or None)."""
    fmt = ctx.cfg.time_format
    if fmt is None:
        for typ in (pa.timestamp("ns"), pa.timestamp("ns", "UTC")):
            try:
                stamps = pc.cast(arr, typ)
            except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
                continue
            return _stamps_to_ns(stamps), _text_zone(arr, typ.tz)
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
    return index.as_unit("ns").asi8.copy(), tzinfo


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


def _time_from_stamps(ctx: _Ctx, arr: pa.ChunkedArray) -> _Times:
    tz = getattr(arr.type, "tz", None)
    try:
        stamps = arr.cast(pa.timestamp("ns", tz))
    except pa.ArrowInvalid as exc:
        raise ctx.error(f"timestamps out of range ({_first_line(exc)})",
                        column="time") from None
    return _times_from_ns(ctx, _stamps_to_ns(stamps), tz,
                          np.zeros(len(arr), bool))


def _times_from_ns(ctx: _Ctx, ns: np.ndarray, tzinfo, text_bad) -> _Times:
    """UTC-localise naive ns and express them as seconds since an origin."""
    valid = ns != _NAT
    if tzinfo is None:
        ns, tzinfo = _localize(ctx, ns, valid)
    seconds = np.full(len(ns), np.nan)
    if not valid.any():
        return _Times(seconds, None, text_bad)
    origin_ns = int(ns[valid].min())
    seconds[valid] = (ns[valid] - origin_ns) / 1e9
    origin = pd.Timestamp(origin_ns, unit="ns", tz="UTC").tz_convert(tzinfo)
    return _Times(seconds, origin, text_bad)


def _localize(ctx: _Ctx, ns: np.ndarray, valid: np.ndarray):
    tz = ctx.cfg.tz or "UTC"
    if tz == "UTC" or not valid.any():
        return ns, "UTC"
    local = pd.DatetimeIndex(ns[valid].astype("datetime64[ns]"))
    try:
        utc = local.tz_localize(tz, ambiguous="infer", nonexistent="raise")
    except Exception as exc:  # pytz/zoneinfo raise several types
        raise ctx.error(f"naive timestamps cannot be placed in time zone "
                        f"{tz!r} ({_first_line(exc)}); export them in UTC or "
                        "with UTC offsets", column="time") from None
    out = ns.copy()
    out[valid] = utc.as_unit("ns").asi8
    return out, tz


# =========================================================================
# Building the record
# =========================================================================
@dataclass
class _Aligned:
    t: np.ndarray                         # float64 [s], sorted, unique
    values: dict[str, np.ndarray]         # signal -> float64
    present: dict[str, np.ndarray] | None  # signal -> sampled here (long)
    origin: pd.Timestamp | None


def _build(ctx: _Ctx, table: _Table, limits, sha: str | None) -> LogData:
    if ctx.rows_total == 0:
        raise ctx.error("file has a header but no data rows" if ctx.kind !=
                        "frame" else "DataFrame has no rows")
    if table.layout == "wide":
        aligned = _wide(ctx, table, limits)
    else:
        aligned = _long(ctx, table, limits)
    grid = _to_grid(ctx, aligned)
    sources = {k: v for k, v in table.sources.items() if k in SIGNALS
               or k == "time"}
    return LogData(path=ctx.path, sha256=sha, rows=ctx.rows_total,
                   warnings=ctx.warnings, sources=sources, **grid)


def _valid_times(ctx: _Ctx, times: _Times, row_of: np.ndarray,
                 raw: pa.ChunkedArray) -> np.ndarray:
    """Mask of rows with a usable time; refuse if too many are unusable."""
    ok = np.isfinite(times.seconds)
    bad = ~ok
    n_bad = int(np.count_nonzero(bad))
    if n_bad == 0:
        return ok
    n = len(ok)
    first = int(row_of[np.argmax(bad)])
    examples = _top_values(raw, bad & times.text_bad) if \
        times.text_bad.any() else "empty or non-finite"
    what = (f"{n_bad} of {n} time value(s) cannot be read ({examples}); first "
            f"at {ctx.where(first)}")
    if n_bad > ctx.cfg.max_bad_fraction * n:
        raise ctx.error(f"{what}; expected float seconds (time_unit "
                        f"{ctx.cfg.time_unit!r}) or ISO 8601 timestamps"
                        + ("" if ctx.cfg.time_format is None else
                           f" in format {ctx.cfg.time_format!r}"),
                        column="time", row=first)
    ctx.warn(f"time: {what}; these rows were dropped")
    return ok


# -- wide ---------------------------------------------------------------------
def _wide(ctx: _Ctx, table: _Table, limits) -> _Aligned:
    times = _parse_time(ctx, table.columns["time"])
    ok = _valid_times(ctx, times, table.row_of, table.columns["time"])
    rows = table.row_of[ok]
    t = times.seconds[ok]
    values = {}
    for name in SIGNALS:
        if name in table.columns:
            v = _clean_signal(ctx, name, table.sources[name],
                              table.columns[name], ok, rows, limits)
            if v is not None:
                values[name] = v
    t, values, rows = _sort_rows(ctx, t, values, rows, "")
    t, values = _dedup(ctx, t, values, rows, "")
    return _Aligned(t, values, None, times.origin)


def _sort_rows(ctx: _Ctx, t, values, rows, label: str):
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


def _dedup(ctx: _Ctx, t, values, rows, label: str):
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
def _long(ctx: _Ctx, table: _Table, limits) -> _Aligned:
    tags = _plain(table.columns["tag"])
    if not _is_text(tags.type):
        tags = tags.cast(pa.string())
    tags = pc.utf8_trim_whitespace(tags)
    wanted = _long_sources(ctx, tags)
    mapped = pc.fill_null(pc.is_in(tags, pa.array(list(wanted.values()))),
                          False).to_numpy(zero_copy_only=False)
    times = _parse_time(ctx, table.columns["time"])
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
    return _union(series, times.origin)


def _sub_times(times: _Times, mask: np.ndarray) -> _Times:
    return _Times(times.seconds[mask], times.origin, times.text_bad[mask])


def _long_sources(ctx: _Ctx, tags: pa.ChunkedArray) -> dict[str, str]:
    available = [t for t in pc.unique(tags).to_pylist() if t is not None]
    wanted, missing = {}, []
    for name in SIGNALS:
        tag = ctx.cfg.source_of(name)
        if tag in available:
            wanted[name] = tag
        elif name in REQUIRED_SIGNALS or name in ctx.cfg.mapping:
            missing.append((name, tag))
    if missing:
        raise _missing_tags(ctx, missing, available, set(wanted.values()))
    unused = len(available) - len(wanted)
    if unused:
        ctx.warn(f"ignored {unused} tag(s) not mapped onto a signal")
    return wanted


def _missing_tags(ctx: _Ctx, missing, available, used) -> InputError:
    parts, hints = [], []
    for name, tag in missing:
        parts.append(repr(tag) if tag == name else f"{name!r} (tag {tag!r})")
        close = _closest(tag, available, used)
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
    q = _plain(quality)
    if not _is_text(q.type):
        q = q.cast(pa.string())
    q = pc.utf8_lower(pc.utf8_trim_whitespace(q))
    q = pc.replace_substring_regex(q, r"^(\d+)\.0*$", r"\1")
    good_set = pa.array([str(g).strip().lower() for g in good] + [""])
    is_good = pc.fill_null(pc.is_in(q, good_set), True)
    return ~is_good.to_numpy(zero_copy_only=False)


def _long_series(ctx, name, tag, table, sel, times, bad_q, limits):
    rows = table.row_of[sel]
    quality = None if bad_q is None else bad_q[sel]
    v = _clean_signal(ctx, name, tag, table.columns["value"], sel, rows,
                      limits, quality)
    if v is None:
        return None
    t = times.seconds[sel]
    label = f"{name} (tag {tag!r}): "
    t, values, rows = _sort_rows(ctx, t, {name: v}, rows, label)
    t, values = _dedup(ctx, t, values, rows, label)
    return t, values[name]


def _union(series: dict, origin) -> _Aligned:
    if not series:
        return _Aligned(np.zeros(0), {}, {}, origin)
    t = np.unique(np.concatenate([s[0] for s in series.values()]))
    values, present = {}, {}
    for name, (ts, vs) in series.items():
        idx = np.searchsorted(t, ts)
        out = np.full(len(t), np.nan)
        out[idx] = vs
        mask = np.zeros(len(t), bool)
        mask[idx] = True
        values[name], present[name] = out, mask
    return _Aligned(t, values, present, origin)


# -- one signal ---------------------------------------------------------------
def _clean_signal(ctx: _Ctx, name: str, source: str, raw: pa.ChunkedArray,
                  keep: np.ndarray, rows: np.ndarray, limits,
                  bad_quality: np.ndarray | None = None) -> np.ndarray | None:
    """Convert one signal to canonical units and set bad values missing.

    Returns None for an optional signal that fails validation (dropped).
    """
    values, empty, text = _to_float(ctx, raw, name)
    values, empty, text = values[keep], empty[keep], text[keep]
    issues = _Issues(ctx, name, source, rows)
    issues.add("are text, not numbers", text,
               lambda m: _top_values(raw.filter(pa.array(keep)), m))
    issues.add("are empty", empty)
    issues.add("are NaN or infinite", ~np.isfinite(values) & ~empty & ~text)
    if bad_quality is not None:
        issues.add("have bad quality flags", bad_quality & np.isfinite(values))
    raw_values = values.copy()
    values = _convert_units(ctx, name, values)
    if name in TEMPERATURES:
        _check_temperature(issues, values, raw_values)
    elif name in limits:
        values = _check_command(issues, values, raw_values, limits[name])
    else:
        _sanity_command(issues, values, raw_values)
    if not issues.accept(optional=name in OPTIONAL_SIGNALS
                         and name not in ctx.cfg.mapping):
        return None
    values[issues.union()] = np.nan
    return values


def _convert_units(ctx: _Ctx, name: str, values: np.ndarray) -> np.ndarray:
    unit = ctx.cfg.unit_of(name)
    if name in TEMPERATURES:
        return to_degc(values, unit)
    return to_pa(values, unit, ctx.cfg.percent_span.get(name))


class _Issues:
    """Bad-value masks of one signal, turned into warnings or a refusal."""

    def __init__(self, ctx: _Ctx, name: str, source: str, rows: np.ndarray):
        self.ctx, self.name, self.rows = ctx, name, rows
        self.label = name if source == name else f"{name} ({source!r})"
        self.items: list[tuple[str, np.ndarray, object]] = []
        self.hint = ""

    def add(self, what: str, mask: np.ndarray, detail=None) -> None:
        mask = mask.copy()
        for _, other, _ in self.items:
            mask &= ~other
        if mask.any():
            self.items.append((what, mask, detail))

    def union(self) -> np.ndarray:
        out = np.zeros(len(self.rows), bool)
        for _, mask, _ in self.items:
            out |= mask
        return out

    def describe(self, what, mask, detail) -> str:
        first = int(self.rows[np.argmax(mask)])
        extra = f": {detail(mask)}" if callable(detail) else ""
        return (f"{int(mask.sum())} value(s) {what}{extra} (first at "
                f"{self.ctx.where(first)})")

    def accept(self, optional: bool) -> bool:
        n = len(self.rows)
        if n == 0:
            return True
        bad = int(self.union().sum())
        limit = self.ctx.cfg.max_bad_fraction
        if bad > limit * n:
            self._refuse(bad, n, limit, optional)
            return False
        for what, mask, detail in self.items:
            self.ctx.warn(f"{self.label}: {self.describe(what, mask, detail)};"
                          " set missing")
        return True

    def _refuse(self, bad: int, n: int, limit: float, optional: bool):
        what, mask, detail = max(self.items, key=lambda it: it[1].sum())
        first = int(self.rows[np.argmax(mask)])
        msg = (f"{bad} of {n} values ({100 * bad / n:.1f} %) are missing or "
               f"invalid; most {self.describe(what, mask, detail)}; at most "
               f"{100 * limit:g} % are repaired (max_bad_fraction){self.hint}")
        if what.startswith("have bad quality"):
            good = ", ".join(map(repr, self.ctx.cfg.good_quality))
            msg += (f"; good quality values are {good}: set [log] "
                    "good_quality for your historian, e.g. ['0'] for OPC UA")
        if optional:
            self.ctx.warn(f"{self.label}: dropped this optional signal: {msg}")
            return
        raise self.ctx.error(msg, column=self.label, row=first)


def _median(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(np.median(x)) if len(x) else float("nan")


def _check_temperature(issues: _Issues, degc: np.ndarray, raw: np.ndarray):
    lo, hi = PLAUSIBLE_DEGC
    bad = np.isfinite(degc) & ((degc < lo) | (degc > hi))
    unit = issues.ctx.cfg.unit_of(issues.name)
    if bad.sum() > issues.ctx.cfg.max_bad_fraction * len(bad):
        guess = suggest_unit(_median(raw), unit, PLAUSIBLE_DEGC, 25.0)
        issues.hint = (f"; values read as {unit} look like a unit error"
                       + (f": did you mean {guess}? (set [log.units] "
                          f"{issues.name} = {guess!r})" if guess else ""))
    issues.add(f"are implausible temperatures (outside {lo:g}..{hi:g} degC "
               f"after conversion from {unit})", bad)
    med = _median(degc)
    if unit == "degC" and 200.0 < med <= hi:
        issues.ctx.warn(f"{issues.label}: median {med:g} degC is unusually "
                        "high; if the column is in kelvin, set [log.units] "
                        f"{issues.name} = 'K'")


def _check_command(issues: _Issues, pa_: np.ndarray, raw: np.ndarray,
                   limit: tuple[float, float]) -> np.ndarray:
    lo, hi = limit
    margin = issues.ctx.cfg.clip_margin * (hi - lo)
    finite = np.isfinite(pa_)
    near = finite & (((pa_ < lo) & (pa_ >= lo - margin))
                     | ((pa_ > hi) & (pa_ <= hi + margin)))
    far = finite & ((pa_ < lo - margin) | (pa_ > hi + margin))
    if near.any():
        first = int(issues.rows[np.argmax(near)])
        issues.ctx.warn(f"{issues.label}: {int(near.sum())} command(s) "
                        f"slightly outside {lo:g}..{hi:g} Pa clipped onto the "
                        f"range (first at {issues.ctx.where(first)})")
        pa_ = np.clip(pa_, lo, hi, where=near, out=pa_.copy())
    if far.sum() > issues.ctx.cfg.max_bad_fraction * len(far):
        unit = issues.ctx.cfg.unit_of(issues.name)
        guess = suggest_unit(_median(raw), unit, (lo, hi), (lo + hi) / 2,
                             issues.ctx.cfg.percent_span.get(issues.name))
        issues.hint = (f"; values read as {unit} (median {_median(raw):g})"
                       + (f": did you mean {guess}? (set [log.units] "
                          f"{issues.name} = {guess!r})" if guess else ""))
    issues.add(f"are outside the valve command range {lo:g}..{hi:g} Pa", far)
    return pa_


def _sanity_command(issues: _Issues, pa_: np.ndarray, raw: np.ndarray) -> None:
    """Without pc_limits: warn when the median is far from typical [Pa]."""
    med = _median(pa_)
    if not np.isfinite(med) or 1e4 <= abs(med) <= 1e8:
        return
    unit = issues.ctx.cfg.unit_of(issues.name)
    guess = suggest_unit(_median(raw), unit, (1e4, 1e8), 1e6)
    issues.ctx.warn(f"{issues.label}: median command {med:g} Pa is far from "
                    "typical valve commands (1e5..1e7 Pa)"
                    + (f"; did you mean {guess}?" if guess else ""))


# =========================================================================
# Uniform grid, gaps, segments, resampling
# =========================================================================
def _to_grid(ctx: _Ctx, al: _Aligned) -> dict:
    n = len(al.t)
    if n < ctx.cfg.min_rows:
        raise ctx.error(f"only {n} usable sample(s) after repairs; at least "
                        f"{ctx.cfg.min_rows} are needed (min_rows)")
    t = al.t - al.t[0]
    origin = None if al.origin is None else \
        al.origin + pd.Timedelta(int(round(al.t[0] * 1e9)), unit="ns")
    steps = np.diff(t)
    dt0 = ctx.cfg.dt_s or float(np.median(steps))
    max_gap = _gap_limit(ctx, dt0)
    gap_at = np.flatnonzero(steps > max_gap)
    starts, ends = np.r_[0, gap_at + 1], np.r_[gap_at, n - 1]
    inside = np.ones(n - 1, bool)
    inside[gap_at] = False
    _check_span(ctx, t, dt0, n)
    dt, k, jitter = _fit_grid(t, steps, dt0, inside, ctx.cfg.dt_s is not None)
    if k is not None:
        signals, segments, size = _place(al, k, starts, ends)
        _warn_jitter(ctx, jitter, dt)
    else:
        dt = _round_dt(dt0)
        signals, segments, size = _resample(al, t, dt, starts, ends)
        _warn_resampled(ctx, steps[inside], dt)
    time_s = np.arange(size, dtype=np.float64) * dt
    gaps = [(float(time_s[a[1] - 1]), float(time_s[b[0]]))
            for a, b in zip(segments[:-1], segments[1:])]
    _warn_gaps(ctx, gaps, max_gap)
    return dict(time_s=time_s, signals=signals, gaps=gaps, segments=segments,
                t0=origin, dt=dt, resampled=k is None)


def _fit_grid(t, steps, dt0, inside, forced: bool):
    """Fit a uniform grid to regular samples.

    Returns ``(dt, k, jitter)`` with grid index `k` of every sample and the
    worst jitter [fraction of dt], or ``(dt0, None, None)`` when the samples
    are irregular (holes or jitter > JITTER_TOL) and must be resampled.
    """
    periods = np.maximum(np.rint(steps / dt0), 1.0)
    if np.any(periods[inside] != 1) or \
            np.any(np.abs(steps - periods * dt0) > JITTER_TOL * dt0):
        return dt0, None, None
    k = np.r_[0.0, np.cumsum(periods)]
    candidates = [dt0] if forced else _nice_periods(t[-1] / k[-1])
    for dt in candidates:
        jitter = float(np.max(np.abs(t - k * dt))) / dt
        if jitter <= JITTER_TOL:
            return dt, k.astype(np.int64), jitter
    return dt0, None, None


def _nice_periods(dt: float) -> list[float]:
    """`dt` rounded to 1..9 significant digits (fewest first), then `dt`."""
    if not np.isfinite(dt) or dt <= 0:
        return [dt]
    out = []
    for digits in range(1, 10):
        value = float(f"{dt:.{digits}g}")
        if value > 0 and value not in out and abs(value - dt) <= 0.01 * dt:
            out.append(value)
    return out + [dt]


def _round_dt(dt: float) -> float:
    rounded = round(dt, 6)
    return rounded if rounded > 0 and abs(rounded - dt) <= 1e-6 * dt + 1e-9 \
        else dt


def _gap_limit(ctx: _Ctx, dt: float) -> float:
    max_gap = ctx.cfg.max_gap_s
    if max_gap is None:
        return max(5.0, 20.0 * dt)
    if max_gap <= dt:
        raise ctx.error(f"the sampling period {dt:g} s is not shorter than "
                        f"max_gap_s = {max_gap:g} s; raise max_gap_s")
    return max_gap


def _check_span(ctx: _Ctx, t, dt, n) -> None:
    points = t[-1] / dt
    if points <= max(_GRID_POINTS_MAX_FACTOR * n, 2_000_000):
        return
    steps = np.diff(t)
    i = int(np.argmax(steps))
    raise ctx.error(f"the log spans {t[-1]:.6g} s with only {n} samples "
                    f"(dt = {dt:g} s): the largest jump is {steps[i]:.6g} s, "
                    f"between sorted samples {i + 1} and {i + 2}; is a "
                    "timestamp wrong?", column="time")


def _place(al: _Aligned, k: np.ndarray, starts, ends):
    """Put on-grid samples at their grid index `k`."""
    size = int(k[-1]) + 1
    signals = {}
    for name, v in al.values.items():
        out = np.full(size, np.nan)
        out[k] = v
        signals[name] = out
    segments = [(int(k[s]), int(k[e]) + 1) for s, e in zip(starts, ends)]
    return signals, segments, size


def _resample(al: _Aligned, t, dt, starts, ends) -> dict:
    eps = 1e-6
    ranges = []
    for s, e in zip(starts, ends):
        lo = int(np.ceil(t[s] / dt - eps))
        hi = int(np.floor(t[e] / dt + eps)) + 1
        if hi > lo:
            ranges.append((s, e, lo, hi))
    size = ranges[-1][3] if ranges else 1
    signals = {name: np.full(size, np.nan) for name in al.values}
    for s, e, lo, hi in ranges:
        grid = np.arange(lo, hi) * dt
        for name, v in al.values.items():
            x, y = t[s:e + 1], v[s:e + 1]
            if al.present is not None:
                m = al.present[name][s:e + 1]
                x, y = x[m], y[m]
            fill = _hold if name in COMMANDS else _linear
            signals[name][lo:hi] = fill(x, y, grid)
    segments = [(lo, hi) for _, _, lo, hi in ranges]
    return signals, segments, size


def _linear(x: np.ndarray, y: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Linear interpolation; NaN outside [x0, xn] and next to NaN samples."""
    out = np.full(len(grid), np.nan)
    if len(x) == 0:
        return out
    j = np.searchsorted(x, grid, side="right") - 1
    exact = (j >= 0) & (x[np.clip(j, 0, None)] == grid)
    out[exact] = y[j[exact]]
    mid = (j >= 0) & (j < len(x) - 1) & ~exact
    jm = j[mid]
    w = (grid[mid] - x[jm]) / (x[jm + 1] - x[jm])
    out[mid] = y[jm] + w * (y[jm + 1] - y[jm])
    return out


def _hold(x: np.ndarray, y: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Previous-value hold; NaN before the first sample."""
    out = np.full(len(grid), np.nan)
    if len(x) == 0:
        return out
    j = np.searchsorted(x, grid, side="right") - 1
    ok = j >= 0
    out[ok] = y[j[ok]]
    return out


def _warn_jitter(ctx: _Ctx, worst: float, dt: float) -> None:
    if worst > 0.01:
        ctx.warn(f"timestamps deviate up to {100 * worst:.1f} % of dt = "
                 f"{dt:g} s from a uniform grid; snapped onto the grid")


def _warn_resampled(ctx: _Ctx, steps: np.ndarray, dt: float) -> None:
    off = int(np.count_nonzero(np.abs(steps - dt) > JITTER_TOL * dt))
    ctx.warn(f"irregular sampling ({off} of {len(steps)} intervals differ "
             f"from dt = {dt:g} s by more than {100 * JITTER_TOL:g} %): "
             f"resampled onto a uniform {dt:g} s grid (linear interpolation "
             "for temperatures, previous-value hold for commands)")


def _warn_gaps(ctx: _Ctx, gaps, max_gap: float) -> None:
    if not gaps:
        return
    longest = max(b - a for a, b in gaps)
    ctx.warn(f"{len(gaps)} gap(s) longer than {max_gap:g} s (longest "
             f"{longest:g} s, first from t = {gaps[0][0]:g} s): not "
             f"interpolated; the record has {len(gaps) + 1} segments")
