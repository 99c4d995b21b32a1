"""Formatting of numbers with their engineering units, one way everywhere.

Units are written as in the fault catalog: ``Pa`` (shown as kPa or MPa),
``N/m``, ``N s/m``, ``m^3/s``, ``s``, ``degC``.
"""

from __future__ import annotations

import math

__all__ = ["fmt_quantity", "fmt_change", "fmt_change_std", "fmt_cause_size", "fmt_time", "fmt_duration", "fmt_pct",
           "fmt_flow", "fmt_number",
           "fmt_in_unit", "display_unit", "STATUS_WORDS", "FLOW_UNIT", "FLOW_FACTOR"]

STATUS_WORDS = {"healthy": "HEALTHY", "faulty": "FAULTY", "undetermined": "UNDETERMINED"}

#: Flows are shown to people in litres per hour (the JSON report keeps m^3/s).
FLOW_UNIT = "L/h"
FLOW_FACTOR = 3.6e6  # (L/h) per (m^3/s)


def fmt_quantity(value: float, unit: str, *, signed: bool = False, digits: int = 3) -> str:
    """``value`` in ``unit`` with a readable prefix for pressures (Pa -> kPa/MPa)."""
    if value is None or not math.isfinite(value):
        return "n/a"
    sign = "+" if signed and value > 0 else ""
    if unit == "Pa":
        a = abs(value)
        if a >= 1e6:
            return f"{sign}{value / 1e6:.{digits}g} MPa"
        if a >= 1e3:
            return f"{sign}{value / 1e3:.{digits}g} kPa"
        return f"{sign}{value:.{digits}g} Pa"
    if unit in ("m^3/s",):
        return f"{sign}{value:.{digits}g} m^3/s"
    a = abs(value)
    if 1e3 <= a < 1e7:
        return f"{sign}{value:.0f} {unit}"
    return f"{sign}{value:.{digits}g} {unit}"


def fmt_change(change: float, nominal: float, unit: str) -> str:
    """``+50 kPa (+83 % of 60 kPa)``."""
    rel = change / nominal if nominal else float("nan")
    return (f"{fmt_quantity(change, unit, signed=True)} "
            f"({fmt_pct(rel, signed=True)} of {fmt_quantity(nominal, unit)})")


def fmt_change_std(change: float, std: float | None, nominal: float | None, unit: str) -> str:
    """``+50 kPa (+83 % of 60 kPa), ± 1.2 kPa (1σ)`` (no relative part without a nominal)."""
    text = (fmt_change(change, nominal, unit) if nominal
            else fmt_quantity(change, unit, signed=True))
    if std is not None and math.isfinite(std):
        text += f", ± {fmt_quantity(std, unit)} (1σ)"
    return text


def fmt_cause_size(entry: dict, *, with_std: bool = False) -> str:
    """The size of a report's root cause or episode (``estimated_change``, ``nominal``,
    ``unit``, optionally ``change_std``): :func:`fmt_change` (no relative part without a
    nominal: a data sheet's unstated Coulomb friction is 0), with the 1-sigma when
    ``with_std``, and for stiction the dead band it makes, ``+1008 N (dead band 0 % -> 3.4 %
    of travel)``."""
    change, nominal, unit = entry["estimated_change"], entry.get("nominal"), entry["unit"]
    if with_std:
        text = fmt_change_std(change, entry.get("change_std"), nominal, unit)
    elif nominal:
        text = fmt_change(change, nominal, unit)
    else:
        text = fmt_quantity(change, unit, signed=True)
    if entry.get("dead_band_pct") is not None:
        text += (f" (dead band {fmt_number(entry.get('dead_band_nominal_pct') or 0.0, 2)} % \u2192 "
                 f"{fmt_number(entry['dead_band_pct'], 2)} % of travel)")
    return text


def fmt_pct(x: float, *, signed: bool = False) -> str:
    if x is None or not math.isfinite(x):
        return "n/a"
    sign = "+" if signed and x > 0 else ""
    v = 100 * x
    return f"{sign}{v:.0f} %" if abs(v) >= 10 else f"{sign}{v:.1f} %"


def fmt_time(t_s: float | None, at: str | None = None) -> str:
    """``80.2 s`` or ``80.2 s (2026-03-01T00:01:20.200000+00:00)``."""
    if t_s is None:
        return "n/a"
    return f"{t_s:.1f} s" + (f" ({at})" if at else "")


def fmt_duration(seconds: float | None) -> str:
    """A duration in the largest fitting unit: ``45.0 s``, ``30 min``, ``5.2 h``, ``3.47 d``."""
    if seconds is None or not math.isfinite(seconds):
        return "n/a"
    a = abs(seconds)
    for unit, k in (("d", 86400.0), ("h", 3600.0), ("min", 60.0)):
        if a >= 2 * k:
            return f"{seconds / k:.3g} {unit}"
    return f"{seconds:.1f} s"


def fmt_flow(value_m3s: float | None, *, signed: bool = False, digits: int = 3) -> str:
    """A flow given in m^3/s, written in L/h (``15.0 L/h``)."""
    if value_m3s is None or not math.isfinite(value_m3s):
        return "n/a"
    v = value_m3s * FLOW_FACTOR
    sign = "+" if signed and v > 0 else ""
    if v != 0 and abs(v) < 1e-3:
        return f"{sign}{v:.{digits}g} {FLOW_UNIT}"
    return f"{sign}{_fixed(v, digits)} {FLOW_UNIT}"


def _fixed(v: float, digits: int) -> str:
    """``digits`` significant digits without an exponent for ordinary magnitudes."""
    if v == 0:
        return "0"
    decimals = max(0, digits - 1 - int(math.floor(math.log10(abs(v)))))
    return f"{v:.{decimals}f}"


def fmt_number(value: float | None, digits: int = 4) -> str:
    """A plain number with ``digits`` significant digits, ``n/a`` for None/NaN."""
    if value is None:
        return "n/a"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return str(value)
    if not math.isfinite(value):
        return "n/a"
    if isinstance(value, int):
        return str(value)
    return f"{value:.{digits}g}"


def display_unit(unit: str) -> tuple[str, float]:
    """(unit shown on plot axes, factor from the SI value): Pa is shown in kPa."""
    if unit == "Pa":
        return "kPa", 1e-3
    if unit == "m^3/s":
        return FLOW_UNIT, FLOW_FACTOR
    return unit, 1.0


def fmt_in_unit(value: float | None, unit: str, *, signed: bool = False) -> str:
    """A value in its SI ``unit``: flows (m^3/s) in L/h, ``-`` as a plain number."""
    if unit == "m^3/s":
        return fmt_flow(value, signed=signed)
    if unit in ("-", "", None):
        return fmt_number(value, 3)
    return fmt_quantity(value, unit, signed=signed)
