"""The CSV loader: plain or gzip-compressed CSV text into its mapped columns.

Decodes the start of the file (UTF-16 with BOM, UTF-8, else cp1252), refuses
binary, JSON or HTML content, finds the header and delimiter, and reads only
the mapped columns with pyarrow (float64 where possible, text otherwise).
Lines with a wrong field count are skipped and reported, and every kept row
keeps its data row number for messages.
"""

from __future__ import annotations

import codecs
import csv
import gzip
import re
import zlib

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv

from rcatool.errors import InputError
from rcatool.io.columns import resolve_columns
from rcatool.io.context import ReadContext, SourceTable, first_line
from rcatool.io.logconfig import SIGNALS
from rcatool.io.sniff import HEAD_BYTES, magic_name, read_head

__all__ = ["load_csv"]

_CONTROL_RX = re.compile(r"[\x00-\x08\x0b\x0c\x0e-\x1f]")


def load_csv(ctx: ReadContext) -> SourceTable:
    """Read the mapped columns of a CSV (or gzip-compressed CSV) file."""
    text, encoding = _csv_head_text(ctx)
    names, delimiter = _csv_header(ctx, text)
    layout, found = resolve_columns(ctx, names)
    numeric = _float_candidates(ctx, found, text, names, delimiter)
    table, bad_lines = _csv_read(ctx, names, list(dict.fromkeys(
        found.values())), numeric, encoding, delimiter)
    row_of = _csv_row_numbers(ctx, table.num_rows, bad_lines)
    cols = {role: table.column(name) for role, name in found.items()}
    return SourceTable(cols, found, layout, row_of)


def _float_candidates(ctx: ReadContext, found: dict[str, str], text: str,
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


def _head_numeric(ctx: ReadContext, text: str, col: int,
                  delimiter: str) -> bool:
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


def _csv_head_bytes(ctx: ReadContext) -> bytes:
    if ctx.kind == "csv":
        return read_head(ctx)
    try:
        with gzip.open(ctx.path, "rb") as fh:
            return fh.read(HEAD_BYTES)
    except EOFError:
        raise ctx.error("gzip stream is truncated (the file was cut short); "
                        "copy or export it again") from None
    except (OSError, zlib.error) as exc:
        raise ctx.error(f"cannot decompress gzip data: {first_line(exc)}") \
            from None


def _csv_head_text(ctx: ReadContext) -> tuple[str, str]:
    """Decode the start of the CSV; return (text, pyarrow encoding)."""
    raw = _csv_head_bytes(ctx)
    whole = len(raw) < HEAD_BYTES
    if not raw.strip():
        raise ctx.error("file has no header and no data (only whitespace)")
    if raw.startswith((codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE)):
        return _decode(ctx, raw, "utf-16", final=whole), "utf-16"
    if raw.startswith(codecs.BOM_UTF8):
        raw = raw[len(codecs.BOM_UTF8):]
    what = magic_name(raw) if ctx.kind == "csv.gz" else None
    if what is not None or b"\x00" in raw:
        raise ctx.error(f"content is {what or 'binary data'}, not CSV text")
    try:
        text = _decode(ctx, raw, "utf-8", strict=True, final=whole)
        encoding = "utf8"
    except UnicodeDecodeError:
        text, encoding = _decode(ctx, raw, "cp1252", final=whole), "cp1252"
    _check_text(ctx, text)
    return text, encoding


def _decode(ctx: ReadContext, raw: bytes, encoding: str, strict: bool = False,
            final: bool = False) -> str:
    decoder = codecs.getincrementaldecoder(encoding)()
    try:
        return decoder.decode(raw, final=final)
    except UnicodeDecodeError:
        if strict:
            raise
        raise ctx.error("content is binary data (not decodable text), not "
                        "CSV") from None


def _check_text(ctx: ReadContext, text: str) -> None:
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


def _csv_header(ctx: ReadContext, text: str) -> tuple[list[str], str]:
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


def _csv_read(ctx: ReadContext, names: list[str], include: list[str],
              numeric: set[str], encoding: str, delimiter: str,
              threads: bool = True) -> tuple[pa.Table, list]:
    """Read the selected columns; float64 where possible, else text.

    A float64 column holding text (e.g. ``I/O Timeout``) makes pyarrow fail
    naming the column; that column is then re-read as text and converted by
    :func:`rcatool.io.convert.to_float`, which sets the text cells missing.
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


def _csv_read_once(ctx: ReadContext, include, types, encoding, delimiter,
                   threads):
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


def _csv_read_error(ctx: ReadContext, exc: BaseException) -> InputError:
    reason = first_line(exc)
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


def _csv_row_numbers(ctx: ReadContext, n_rows: int,
                     bad_lines: list) -> np.ndarray:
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
