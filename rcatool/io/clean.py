"""Cleaning one signal: canonical units, and bad values set missing or refused.

A bad value is text in a numeric column, an empty cell, NaN/inf, a bad
quality flag, an implausible temperature or a command far outside the valve
limits. Up to ``max_bad_fraction`` of a signal's samples are set missing and
reported; more is refused (an optional signal is dropped instead), with a
hint when the values look like a unit error.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa

from rcatool.io.context import ReadContext
from rcatool.io.convert import to_float, top_values
from rcatool.io.logconfig import OPTIONAL_SIGNALS, TEMPERATURES
from rcatool.io.units import PLAUSIBLE_DEGC, suggest_unit, to_degc, to_pa

__all__ = ["clean_signal"]


def clean_signal(ctx: ReadContext, name: str, source: str,
                 raw: pa.ChunkedArray, keep: np.ndarray, rows: np.ndarray,
                 limits, bad_quality: np.ndarray | None = None
                 ) -> np.ndarray | None:
    """Convert one signal to canonical units and set bad values missing.

    Returns None for an optional signal that fails validation (dropped).
    """
    values, empty, text = to_float(ctx, raw, name)
    values, empty, text = values[keep], empty[keep], text[keep]
    issues = _Issues(ctx, name, source, rows)
    issues.add("are text, not numbers", text,
               lambda m: top_values(raw.filter(pa.array(keep)), m))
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


def _convert_units(ctx: ReadContext, name: str,
                   values: np.ndarray) -> np.ndarray:
    unit = ctx.cfg.unit_of(name)
    if name in TEMPERATURES:
        return to_degc(values, unit)
    return to_pa(values, unit, ctx.cfg.percent_span.get(name))


class _Issues:
    """Bad-value masks of one signal, turned into warnings or a refusal."""

    def __init__(self, ctx: ReadContext, name: str, source: str,
                 rows: np.ndarray):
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
