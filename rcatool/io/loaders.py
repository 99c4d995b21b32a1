"""Loaders: a log file or a DataFrame into its mapped source columns.

The file is sniffed first (:mod:`rcatool.io.sniff`); Parquet files and
DataFrames are read here, CSV text by :mod:`rcatool.io.csvload`. Only the
mapped columns are read; their values are converted later
(:mod:`rcatool.io.convert`, :mod:`rcatool.io.times`).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from rcatool.io.columns import resolve_columns
from rcatool.io.context import ReadContext, SourceTable, first_line
from rcatool.io.csvload import load_csv
from rcatool.io.sniff import check_magic, read_head

__all__ = ["load_file", "load_frame"]


def load_file(ctx: ReadContext) -> SourceTable:
    """Read the mapped columns of a log file whose content matches its name."""
    head = read_head(ctx)
    check_magic(ctx, head)
    if ctx.kind == "parquet":
        return _load_parquet(ctx)
    return load_csv(ctx)


def _load_parquet(ctx: ReadContext) -> SourceTable:
    try:
        pfile = pq.ParquetFile(ctx.path)
        names = list(pfile.schema_arrow.names)
    except (pa.ArrowException, OSError, ValueError) as exc:
        raise ctx.error("not a readable Parquet file (truncated or corrupt: "
                        f"{first_line(exc)})") from None
    layout, found = resolve_columns(ctx, names)
    try:
        table = pfile.read(columns=list(dict.fromkeys(found.values())))
    except (pa.ArrowException, OSError, ValueError) as exc:
        raise ctx.error("Parquet data cannot be read (truncated or corrupt: "
                        f"{first_line(exc)})") from None
    cols = {role: table.column(name) for role, name in found.items()}
    for role, col in cols.items():
        _validate_text(ctx, role, col)
    ctx.rows_total = table.num_rows
    return SourceTable(cols, found, layout, np.arange(1, table.num_rows + 1))


def _validate_text(ctx: ReadContext, role: str, col: pa.ChunkedArray) -> None:
    """Parquet does not check UTF-8 on read: do it, to fail cleanly."""
    typ = _plain_type(col.type)
    if not (pa.types.is_string(typ) or pa.types.is_large_string(typ)):
        return
    try:
        col.validate(full=True)
    except pa.ArrowInvalid as exc:
        raise ctx.error(f"invalid text data (corrupt file?): "
                        f"{first_line(exc)}", column=role) from None


def _plain_type(typ: pa.DataType) -> pa.DataType:
    return typ.value_type if pa.types.is_dictionary(typ) else typ


def load_frame(ctx: ReadContext, frame: pd.DataFrame) -> SourceTable:
    """Take the mapped columns of a DataFrame (the time may be its index)."""
    time_name = ctx.cfg.time_source
    if time_name not in frame.columns and frame.index.name == time_name:
        frame = frame.reset_index()
    names = [str(c) for c in frame.columns]
    layout, found = resolve_columns(ctx, names)
    by_name = dict(zip(names, frame.columns))
    cols = {role: _series_to_arrow(ctx, frame[by_name[name]], role)
            for role, name in found.items()}
    ctx.rows_total = len(frame)
    return SourceTable(cols, found, layout, np.arange(1, len(frame) + 1))


def _series_to_arrow(ctx: ReadContext, series: pd.Series,
                     role: str) -> pa.ChunkedArray:
    try:
        if pd.api.types.is_object_dtype(series.dtype):
            arr = pa.array(series.astype("string"), from_pandas=True)
        else:
            arr = pa.array(series, from_pandas=True)
    except (pa.ArrowException, TypeError, ValueError) as exc:
        raise ctx.error(f"cannot convert column: {first_line(exc)}",
                        column=role) from None
    return pa.chunked_array([arr])
