"""Units written in column headers: ``TI-101.PV [degF]``, ``Tp (kPa)``, ``Tu_K``.

Historian exports often put a signal's unit in its column name. This module
splits such a header into its name and unit, so that a column is still found
under its bare name (a mapping ``Tp = "TI-101.PV"`` finds ``TI-101.PV [degF]``,
the canonical ``Tp`` finds ``Tp [degC]``), and takes the unit of every signal
whose unit ``[log] units`` does not give. Only units that
:mod:`rcatool.io.units` knows are recognised (its one table of spellings): a
header such as ``Flow (m3/h)`` or ``time_s`` is a plain name. An explicit
``[log] units`` entry wins; a header that says otherwise is warned about.
"""

from __future__ import annotations

import dataclasses
import re

from rcatool.io.context import ReadContext
from rcatool.io.logconfig import SIGNALS, TEMPERATURES
from rcatool.io.units import PRESSURE_UNITS, TEMPERATURE_UNITS, normalize_unit

__all__ = ["split_unit", "match_decorated", "take_header_units"]

_BRACKETED = re.compile(r"^(?P<name>.*?\S)\s*[\[(]\s*(?P<unit>[^\[\]()]+?)\s*[\])]\s*$")
_SUFFIXED = re.compile(r"^(?P<name>.*?[^_\s])_(?P<unit>[A-Za-z%]+)\s*$")


def split_unit(header: str) -> tuple[str, str] | None:
    """``(name, canonical unit)`` of a header that ends in a known unit, else None.

    ``"TI-101.PV [degF]"`` -> ``("TI-101.PV", "degF")``; ``"Tp (kPa)"`` ->
    ``("Tp", "kPa")``; ``"pc1_pct"`` -> ``("pc1", "%")``.
    """
    for rx in (_BRACKETED, _SUFFIXED):
        m = rx.match(str(header))
        if m:
            unit = normalize_unit(m.group("unit"))
            if unit is not None:
                return m.group("name").strip(), unit
    return None


def match_decorated(wanted: str, names: list[str]) -> str | None:
    """The one header whose name without its unit is `wanted` (exact, then caseless)."""
    bare = {n: split_unit(n) for n in names}
    bare = {n: s[0] for n, s in bare.items() if s is not None}
    key = wanted.strip()
    exact = [n for n, b in bare.items() if b == key]
    if len(exact) == 1:
        return exact[0]
    caseless = [n for n, b in bare.items() if b.lower() == key.lower()]
    return caseless[0] if len(caseless) == 1 else None


def take_header_units(ctx: ReadContext, found: dict[str, str]) -> None:
    """Adopt the header units of the signals in `found` (role -> header) into ``ctx.cfg``.

    Records what was taken in ``ctx.header_units``; warns about a header unit
    of the wrong kind (a pressure on a temperature) or one that contradicts
    ``[log] units``. A header in ``%`` needs a command span: refused without one.
    """
    cfg = ctx.cfg
    taken = {}
    for role, header in found.items():
        parsed = split_unit(header) if role in SIGNALS else None
        if parsed is None:
            continue
        unit = parsed[1]
        kind = "temperature" if role in TEMPERATURES else "pressure"
        allowed = TEMPERATURE_UNITS if role in TEMPERATURES else PRESSURE_UNITS
        if unit not in allowed:
            ctx.warn(f"{role} ({header!r}): the header's unit {unit!r} is not a {kind} "
                     "unit; ignored")
        elif role in cfg.units:
            if cfg.units[role] != unit:
                ctx.warn(f"{role} ({header!r}): [log] units gives {cfg.units[role]!r} but "
                         f"the header says {unit!r}; read as {cfg.units[role]!r}")
        elif unit == "%" and role not in cfg.percent_span:
            raise ctx.error(f"the header says the command is in % of its span; set "
                            f"[log.percent_span] {role} = [p0_Pa, p100_Pa] (or "
                            f"[log.units] {role} for another unit)", column=header)
        else:
            taken[role] = unit
    if taken:
        ctx.cfg = dataclasses.replace(cfg, units={**cfg.units, **taken})
        ctx.header_units = taken
