"""Conversion of source columns into float64 arrays and masks of bad cells.

A signal or time column may hold numbers, text numbers, empty cells or text
such as ``I/O Timeout``; the conversion keeps which cells were empty and
which were text so that the reader can report and repair them.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc

from rcatool.io.context import ReadContext

__all__ = ["NUM_RX", "plain", "is_text", "is_number", "to_numpy", "to_float",
           "top_values"]

#: A number in text: decimal or scientific, or inf / infinity / nan.
NUM_RX = r"^[-+]?((\d+\.?\d*|\.\d+)([eE][-+]?\d+)?|(?i:inf|infinity|nan))$"


def plain(arr: pa.ChunkedArray) -> pa.ChunkedArray:
    """The column with a dictionary encoding decoded to its value type."""
    if pa.types.is_dictionary(arr.type):
        return arr.cast(arr.type.value_type)
    return arr


def is_text(typ: pa.DataType) -> bool:
    """True for an Arrow string type."""
    return pa.types.is_string(typ) or pa.types.is_large_string(typ)


def is_number(typ: pa.DataType) -> bool:
    """True for an Arrow integer, floating, decimal or boolean type."""
    return (pa.types.is_integer(typ) or pa.types.is_floating(typ)
            or pa.types.is_decimal(typ) or pa.types.is_boolean(typ))


def to_numpy(arr: pa.ChunkedArray) -> np.ndarray:
    """float64 array; nulls -> NaN."""
    out = pc.fill_null(arr.cast(pa.float64()), np.nan).to_numpy()
    return out if out.flags.writeable else out.copy()


def to_float(ctx: ReadContext, arr: pa.ChunkedArray, role: str):
    """Convert a column to float64.

    Returns
    -------
    values : numpy.ndarray
        float64, NaN where empty or text.
    empty, text : numpy.ndarray of bool
        Null cells; non-numeric text cells.
    """
    arr = plain(arr)
    n = len(arr)
    if is_number(arr.type) or pa.types.is_null(arr.type):
        empty = arr.is_null().to_numpy(zero_copy_only=False)
        return to_numpy(arr), empty, np.zeros(n, bool)
    if not is_text(arr.type):
        raise ctx.error(f"column has type {arr.type}; expected numbers",
                        column=role)
    if ctx.cfg.decimal == ",":
        arr = pc.replace_substring(arr, ",", ".")
    try:
        values = pc.cast(arr, pa.float64())
        empty = arr.is_null().to_numpy(zero_copy_only=False)
        return to_numpy(values), empty, np.zeros(n, bool)
    except pa.ArrowInvalid:
        return _to_float_slow(arr)


def _to_float_slow(arr: pa.ChunkedArray):
    trimmed = pc.utf8_trim_whitespace(arr)
    trimmed = pc.if_else(pc.equal(trimmed, ""), None, trimmed)
    empty = trimmed.is_null().to_numpy(zero_copy_only=False)
    ok = pc.fill_null(pc.match_substring_regex(trimmed, NUM_RX), False)
    kept = pc.if_else(ok, trimmed, None)
    try:
        values = to_numpy(pc.cast(kept, pa.float64()))
    except pa.ArrowInvalid:  # exotic spelling the regex let through
        values = pd.to_numeric(pd.Series(kept.to_numpy(zero_copy_only=False)),
                               errors="coerce").to_numpy(np.float64)
    text = ~ok.to_numpy(zero_copy_only=False) & ~empty
    values[text] = np.nan
    return values, empty, text


def top_values(arr: pa.ChunkedArray, mask: np.ndarray, k: int = 3) -> str:
    """Most common text values where `mask`, e.g. "'I/O Timeout' x3"."""
    picked = plain(arr).filter(pa.array(mask))
    if not is_text(picked.type):
        picked = picked.cast(pa.string())
    counts = pc.value_counts(picked).to_pylist()
    counts.sort(key=lambda d: -d["counts"])
    shown = [f"{d['values']!r} x{d['counts']}" for d in counts[:k]]
    more = ", ..." if len(counts) > k else ""
    return ", ".join(shown) + more
