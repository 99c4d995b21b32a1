"""Locale-style text timestamps: US and European dates as historians export them.

Plants export timestamps in the style of the PC that wrote the file:
``03/02/2026 08:00:00.000000 AM`` (US, PI-DataLink), ``02.03.2026 08:00:00``
(German), ``02/03/2026 08:00:00`` (UK, French). None of them is ISO 8601, and
the ``/`` styles hide the order of day and month. This module:

* names the family of such formats (:func:`family_of`): a date ``A{sep}B{sep}YYYY``
  (``sep`` ``/`` or ``.``), a time ``H:MM:SS`` with optional fractional seconds,
  24-h or 12-h with ``AM``/``PM``. Each member is a strftime format such as
  ``%m/%d/%Y %I:%M:%S %p``; fractional seconds are accepted with or without
  ``.%f`` in the format;
* decides the order of day and month from the data (:func:`detect_family`):
  a first field above 12 is a day, a second field above 12 is a day, a dot
  separator means day first. If every value reads both ways, or some rows say
  day first and others month first, it refuses (an :class:`InputError` naming
  the column, a value and both readings, and the format to set);
* parses a column in a member format (:func:`parse_family`) with one vectorised
  regular expression and integer arithmetic (about 1 s per million rows; pandas'
  ``to_datetime(format=...)`` takes about 4 s). A cell that does not fit, or an
  impossible date (30 February), is NaT: the caller marks it unreadable.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from rcatool.io.context import ReadContext

__all__ = ["StampFamily", "family_of", "detect_family", "parse_family", "NAT"]

#: The int64 "not a time" sentinel of numpy / pandas.
NAT = np.iinfo(np.int64).min

_RX = (r"^\s*(?P<a>\d{1,2})(?P<sep>[/.])(?P<b>\d{1,2})[/.](?P<y>\d{4})[ T]+"
       r"(?P<H>\d{1,2}):(?P<M>\d{2}):(?P<S>\d{2})(?P<f>\.\d{1,9})?\s*"
       r"(?P<p>[AaPp][Mm])?\s*$")
_DAYS_BEFORE = np.array([0, 31, 59, 90, 120, 151, 181, 212, 243, 273, 304, 334])
_MONTH_DAYS = np.array([31, 28, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31])
_MONTHS = ("January", "February", "March", "April", "May", "June", "July",
           "August", "September", "October", "November", "December")


@dataclass(frozen=True)
class StampFamily:
    """One member of the family: field order, date separator, clock."""

    day_first: bool
    sep: str            # "/" or "."
    twelve_hour: bool   # %I ... %p

    @property
    def format(self) -> str:
        """The strftime format, e.g. ``%m/%d/%Y %I:%M:%S %p``."""
        a, b = ("%d", "%m") if self.day_first else ("%m", "%d")
        clock = "%I:%M:%S %p" if self.twelve_hour else "%H:%M:%S"
        return f"{a}{self.sep}{b}{self.sep}%Y {clock}"


def family_of(fmt: str | None) -> StampFamily | None:
    """The family member a strftime format names (``.%f`` optional), or None."""
    if not fmt:
        return None
    text = fmt.strip().replace("%S.%f", "%S")
    for day_first in (False, True):
        for sep in ("/", "."):
            for twelve in (False, True):
                fam = StampFamily(day_first, sep, twelve)
                if fam.format == text:
                    return fam
    return None


@dataclass
class _Fields:
    """The regular expression's groups of a column, as integer arrays."""

    ok: np.ndarray      # bool: the cell matches the family's shape
    a: np.ndarray
    b: np.ndarray
    year: np.ndarray
    hour: np.ndarray
    minute: np.ndarray
    second: np.ndarray
    frac_ns: np.ndarray
    pm: np.ndarray      # 1 PM, 0 AM, -1 no marker
    dot: np.ndarray     # bool: the date separator is "."


def _fields(arr: pa.ChunkedArray) -> _Fields:
    ex = pc.extract_regex(arr, _RX)
    ok = pc.is_valid(ex).to_numpy(zero_copy_only=False)

    def ints(name):
        col = pc.fill_null(pc.cast(pc.struct_field(ex, name), pa.int64(),
                                   safe=False), 0)
        return col.to_numpy()

    frac = pc.struct_field(ex, "f")
    frac = pc.if_else(pc.equal(frac, ""), None, frac)
    digits = pc.fill_null(pc.subtract(pc.utf8_length(frac), 1), 0).to_numpy()
    frac_int = pc.fill_null(pc.cast(pc.utf8_slice_codeunits(frac, 1), pa.int64(),
                                    safe=False), 0).to_numpy()
    frac_ns = frac_int * 10 ** (9 - np.clip(digits, 0, 9))
    marker = pc.utf8_upper(pc.struct_field(ex, "p"))
    pm = np.where(pc.fill_null(pc.equal(marker, "PM"), False).to_numpy(
        zero_copy_only=False), 1, np.where(pc.fill_null(pc.equal(marker, "AM"), False)
                                           .to_numpy(zero_copy_only=False), 0, -1))
    dot = pc.fill_null(pc.equal(pc.struct_field(ex, "sep"), "."), False).to_numpy(
        zero_copy_only=False)
    return _Fields(ok, ints("a"), ints("b"), ints("y"), ints("H"), ints("M"), ints("S"),
                   frac_ns, pm, dot)


def _compose(f: _Fields, fam: StampFamily) -> np.ndarray:
    """int64 ns since 1970 (naive) of every cell in member `fam`; NAT if not valid."""
    day, month = (f.a, f.b) if fam.day_first else (f.b, f.a)
    leap = (f.year % 4 == 0) & ((f.year % 100 != 0) | (f.year % 400 == 0))
    m0 = np.clip(month - 1, 0, 11)
    month_days = _MONTH_DAYS[m0] + ((m0 == 1) & leap)
    if fam.twelve_hour:
        clock_ok = (f.pm >= 0) & (f.hour >= 1) & (f.hour <= 12)
        hour = f.hour % 12 + 12 * (f.pm == 1)
    else:
        clock_ok = (f.pm < 0) & (f.hour <= 23)
        hour = f.hour
    ok = (f.ok & (f.dot == (fam.sep == ".")) & (month >= 1) & (month <= 12)
          & (day >= 1) & (day <= month_days) & clock_ok & (f.minute <= 59)
          & (f.second <= 59))
    y = f.year - 1
    days = (365 * (f.year - 1970) + (y // 4 - y // 100 + y // 400) - 477
            + _DAYS_BEFORE[m0] + ((m0 >= 2) & leap) + day - 1)
    secs = ((days * 24 + hour) * 60 + f.minute) * 60 + f.second
    ns = secs * 1_000_000_000 + f.frac_ns
    return np.where(ok, ns, NAT)


def parse_family(arr: pa.ChunkedArray, fam: StampFamily) -> np.ndarray:
    """Naive int64 ns of a text column in member `fam` (NAT where unreadable)."""
    return _compose(_fields(arr), fam)


def detect_family(ctx: ReadContext, arr: pa.ChunkedArray, column: str,
                  row_of: np.ndarray | None = None):
    """Recognise a locale-style column and decide its day/month order.

    Returns ``(family, ns)`` (ns as :func:`parse_family`), or None when fewer
    than half the non-empty cells have the family's shape (not this family:
    the caller tries ISO 8601). Raises an InputError when the order cannot be
    decided (every value ambiguous) or the rows contradict one another.
    """
    f = _fields(arr)
    filled = len(arr) - arr.null_count
    if not filled or np.count_nonzero(f.ok) * 2 < filled:
        return None
    twelve = np.count_nonzero(f.ok & (f.pm >= 0)) * 2 > np.count_nonzero(f.ok)
    dot = np.count_nonzero(f.ok & f.dot) * 2 > np.count_nonzero(f.ok)
    sep = "." if dot else "/"
    shape = f.ok & (f.dot == dot) & ((f.pm >= 0) == twelve)
    says_day = shape & ((f.a > 12) | f.dot)
    says_month = shape & (f.b > 12)
    rows = row_of if row_of is not None else np.arange(1, len(arr) + 1)

    def value(i):
        return str(arr[int(i)].as_py()).strip()

    if says_day.any() and says_month.any():
        i, j = int(np.argmax(says_day)), int(np.argmax(says_month))
        why_i = "its first field is above 12" if f.a[i] > 12 else "it uses '.'"
        raise ctx.error(
            f"the rows disagree on the order of day and month: {value(i)!r} "
            f"({ctx.where(int(rows[i]))}) reads only day first ({why_i}), "
            f"{value(j)!r} ({ctx.where(int(rows[j]))}) only month first (its "
            "second field is above 12); set [log] time_format (or --time-format), "
            f"e.g. {StampFamily(True, sep, twelve).format!r}",
            column=column, row=int(rows[min(i, j)]))
    if says_day.any() or says_month.any():
        fam = StampFamily(bool(says_day.any()), sep, twelve)
        return fam, _compose(f, fam)
    differ = shape & (f.a != f.b)
    if not differ.any():  # every date has day == month: both readings agree
        fam = StampFamily(False, sep, twelve)
        return fam, _compose(f, fam)
    i = int(np.argmax(differ))
    us, eu = StampFamily(False, sep, twelve), StampFamily(True, sep, twelve)
    raise ctx.error(
        f"{value(i)!r} reads as {_date_text(f.b[i], f.a[i], f.year[i])} (month "
        f"first) or {_date_text(f.a[i], f.b[i], f.year[i])} (day first), and so "
        "does every other value (no day above 12); set [log] time_format (or "
        f"--time-format), e.g. {us.format!r} or {eu.format!r}",
        column=column, row=int(rows[i]))


def _date_text(day: int, month: int, year: int) -> str:
    return f"{int(day)} {_MONTHS[int(month) - 1]} {int(year)}"
