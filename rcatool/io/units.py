"""Unit conversion tables of the log reader.

Canonical units are degC for temperatures and Pa for pneumatic pressure
commands. Every conversion here is vectorised over :class:`numpy.ndarray`.

=============  =====================================  ===========================
kind           accepted unit strings (canonical form)  conversion to canonical
=============  =====================================  ===========================
temperature    ``degC``                               x
temperature    ``K``                                  x - 273.15
temperature    ``degF``                               (x - 32) * 5 / 9
pressure       ``Pa``                                 x
pressure       ``kPa``                                x * 1e3
pressure       ``bar``                                x * 1e5
pressure       ``MPa``                                x * 1e6
pressure       ``psi``                                x * 6894.757293168361
pressure       ``%`` (percent of the command span)    p0 + x / 100 * (p100 - p0)
=============  =====================================  ===========================

A few spellings are accepted as aliases (case-insensitive): ``C``, ``°C``,
``celsius``, ``kelvin``, ``F``, ``°F``, ``fahrenheit``, ``percent``, ``pct``.
Column headers that carry a unit (``TI-101.PV [degF]``) are read with the same
table (:mod:`rcatool.io.headers`).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "TEMPERATURE_UNITS", "PRESSURE_UNITS", "PSI_PA", "PLAUSIBLE_DEGC",
    "normalize_unit", "unit_kind", "to_degc", "to_pa", "suggest_unit",
]

#: Temperature units, canonical first.
TEMPERATURE_UNITS: tuple[str, ...] = ("degC", "K", "degF")
#: Pressure units, canonical first; ``%`` needs a command span.
PRESSURE_UNITS: tuple[str, ...] = ("Pa", "kPa", "bar", "MPa", "psi", "%")
#: One pound-force per square inch [Pa].
PSI_PA: float = 6894.757293168361
#: Temperatures outside this range [degC] are physically implausible here.
PLAUSIBLE_DEGC: tuple[float, float] = (-50.0, 400.0)

_PA_FACTOR = {"Pa": 1.0, "kPa": 1e3, "bar": 1e5, "MPa": 1e6, "psi": PSI_PA}
_ALIASES = {
    "degc": "degC", "c": "degC", "°c": "degC", "celsius": "degC",
    "deg c": "degC", "k": "K", "kelvin": "K", "degf": "degF", "f": "degF",
    "°f": "degF", "fahrenheit": "degF", "deg f": "degF", "pa": "Pa",
    "kpa": "kPa", "bar": "bar", "mpa": "MPa", "psi": "psi", "%": "%",
    "percent": "%", "pct": "%",
}


def normalize_unit(unit: str) -> str | None:
    """Return the canonical spelling of `unit`, or None if it is unknown.

    Parameters
    ----------
    unit : str
        A unit string such as ``"K"``, ``"degf"`` or ``"kPa"``.
    """
    if not isinstance(unit, str):
        return None
    return _ALIASES.get(unit.strip().lower())


def unit_kind(unit: str) -> str | None:
    """Return ``"temperature"``, ``"pressure"`` or None for a canonical unit."""
    if unit in TEMPERATURE_UNITS:
        return "temperature"
    if unit in PRESSURE_UNITS:
        return "pressure"
    return None


def to_degc(values: np.ndarray, unit: str) -> np.ndarray:
    """Convert temperatures to degC.

    Parameters
    ----------
    values : numpy.ndarray
        Temperatures [`unit`].
    unit : {"degC", "K", "degF"}
        Unit of `values`.

    Returns
    -------
    numpy.ndarray
        Temperatures [degC], float64 (a new array unless already degC).
    """
    x = np.asarray(values, dtype=np.float64)
    if unit == "degC":
        return x
    if unit == "K":
        return x - 273.15
    if unit == "degF":
        return (x - 32.0) * (5.0 / 9.0)
    raise ValueError(f"not a temperature unit: {unit!r}")


def to_pa(values: np.ndarray, unit: str,
          span: tuple[float, float] | None = None) -> np.ndarray:
    """Convert pressure commands to Pa.

    Parameters
    ----------
    values : numpy.ndarray
        Pressures [`unit`].
    unit : {"Pa", "kPa", "bar", "MPa", "psi", "%"}
        Unit of `values`; ``%`` is percent of the command span.
    span : tuple of float, optional
        ``(p0, p100)`` [Pa]: pressures at 0 % and 100 %; required for ``%``.

    Returns
    -------
    numpy.ndarray
        Pressures [Pa], float64.
    """
    x = np.asarray(values, dtype=np.float64)
    if unit == "%":
        if span is None:
            raise ValueError("unit '%' needs a span (p0, p100) [Pa]")
        p0, p100 = span
        return p0 + x * ((p100 - p0) / 100.0)
    if unit not in _PA_FACTOR:
        raise ValueError(f"not a pressure unit: {unit!r}")
    factor = _PA_FACTOR[unit]
    return x if factor == 1.0 else x * factor


def suggest_unit(raw_median: float, unit: str, accept: tuple[float, float],
                 target: float, span: tuple[float, float] | None = None
                 ) -> str | None:
    """Guess the unit that makes a column plausible ("did you mean K?").

    Parameters
    ----------
    raw_median : float
        Median of the column as read from the file [`unit`].
    unit : str
        The unit the column was declared in.
    accept : tuple of float
        Acceptable range of the converted median [degC or Pa].
    target : float
        Typical value [degC or Pa]; the candidate closest to it wins.
    span : tuple of float, optional
        Command span [Pa] for the ``%`` candidate.

    Returns
    -------
    str or None
        The best other unit, or None if no other unit fits.
    """
    kind = unit_kind(unit)
    if kind is None or not np.isfinite(raw_median):
        return None
    candidates = TEMPERATURE_UNITS if kind == "temperature" else PRESSURE_UNITS
    best, best_dist = None, np.inf
    for cand in candidates:
        if cand == unit or (cand == "%" and span is None):
            continue
        if kind == "temperature":
            value = float(to_degc(np.array([raw_median]), cand)[0])
        else:
            value = float(to_pa(np.array([raw_median]), cand, span)[0])
        if accept[0] <= value <= accept[1] and abs(value - target) < best_dist:
            best, best_dist = cand, abs(value - target)
    return best
