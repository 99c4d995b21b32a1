"""The ``[log]`` configuration table: how to read a user's log file.

Example ``[log]`` table (TOML)::

    [log]
    layout = "long"
    time_column = "Timestamp"
    tz = "Europe/Paris"
    time_format = "%d.%m.%Y %H:%M:%S"
    max_gap_s = 10.0
    [log.mapping]
    Tp = "TI-101.PV"
    Tu = "TI-102.PV"
    pc1 = "PY-101.OP"
    pc2 = "PY-102.OP"
    [log.units]
    Tp = "K"
    pc1 = "%"
    pc2 = "kPa"
    [log.percent_span]
    pc1 = [20000.0, 100000.0]
    [log.compression_deviation]
    Tp = 0.02
    pc1 = 0.2

Every key is optional; see :class:`LogConfig` for meanings and defaults.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from dataclasses import dataclass, field
from typing import Any

import pandas as pd

from rcatool.errors import ConfigError
from rcatool.io.units import PRESSURE_UNITS, TEMPERATURE_UNITS, normalize_unit, to_degc, to_pa

__all__ = [
    "SIGNALS", "REQUIRED_SIGNALS", "OPTIONAL_SIGNALS", "TEMPERATURES",
    "COMMANDS", "CANONICAL", "LogConfig", "parse_log_table",
    "parse_map_option",
]

#: Temperature signals [degC].
TEMPERATURES: tuple[str, ...] = ("Tp", "Tu", "Tpi", "Tui")
#: Pneumatic pressure commands [Pa].
COMMANDS: tuple[str, ...] = ("pc1", "pc2")
#: Signals every log must have.
REQUIRED_SIGNALS: tuple[str, ...] = ("Tp", "Tu", "pc1", "pc2")
#: Signals read when present.
OPTIONAL_SIGNALS: tuple[str, ...] = ("Tpi", "Tui")
#: All signals, in output order.
SIGNALS: tuple[str, ...] = REQUIRED_SIGNALS + OPTIONAL_SIGNALS
#: Every canonical column name (``time`` + signals).
CANONICAL: tuple[str, ...] = ("time",) + SIGNALS

_LAYOUTS = ("auto", "wide", "long")
_TIME_UNITS = ("s", "ms")
_DELIMITERS = (",", ";", "\t", "|")


def _hint(word: str, allowed) -> str:
    close = difflib.get_close_matches(str(word), [str(a) for a in allowed],
                                      n=1, cutoff=0.5)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _bad(key: str, value: Any, allowed: str) -> ConfigError:
    return ConfigError(f"[log] {key} = {value!r} is invalid: {allowed}")


def _check_name(key: str, name: Any, allowed) -> None:
    if name not in allowed:
        raise _bad(key, name, "allowed names are "
                   + ", ".join(map(repr, allowed)) + _hint(name, allowed))


def _check_str(key: str, value: Any, optional: bool = False) -> None:
    if optional and value is None:
        return
    if not isinstance(value, str) or not value.strip():
        raise _bad(key, value, "expected a non-empty string")


def _check_number(key: str, value: Any, low: float, high: float,
                  optional: bool = False, low_open: bool = False) -> None:
    if optional and value is None:
        return
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    ok = ok and math.isfinite(value) and low <= value <= high
    ok = ok and not (low_open and value == low)
    if not ok:
        lo = f"> {low}" if low_open else f">= {low}"
        raise _bad(key, value, f"expected a number {lo} and <= {high}")


def _check_tz(key: str, tz: Any) -> None:
    if tz is None:
        return
    _check_str(key, tz)
    try:
        pd.Timestamp("2000-01-01").tz_localize(tz)
    except Exception:  # pytz/zoneinfo raise various types
        raise _bad(key, tz, "expected an IANA time zone such as 'UTC' or "
                   "'Europe/Paris'") from None


@dataclass(frozen=True)
class LogConfig:
    """How to read a log file (the ``[log]`` table).

    Attributes
    ----------
    mapping : dict of str to str
        Canonical name (``time``, ``Tp``, ``Tu``, ``pc1``, ``pc2``, ``Tpi``,
        ``Tui``) -> source column (wide layout) or tag (long layout). Names
        not mapped are looked up under their canonical name. ``time`` here
        overrides `time_column`.
    units : dict of str to str
        Canonical signal -> unit of the source values. Temperatures: ``degC``
        (default), ``K``, ``degF``; commands: ``Pa`` (default), ``kPa``,
        ``bar``, ``MPa``, ``psi``, ``%``.
    percent_span : dict of str to (float, float)
        Command -> ``(p0, p100)`` [Pa], the pressures at 0 % and 100 %;
        required for every command whose unit is ``%``.
    compression_deviation : dict of str to float
        Signal -> the historian's swinging-door compression deviation (PI's
        ``CompDev``), >= 0, in the signal's unit of `units` (``%`` of its span for
        a command in %). Absent: estimated from the data
        (:func:`rcatool.signal.compression.estimate_deviation`) or reported as
        not identifiable.
    time_column : str
        Name of the time column (default ``"time"``).
    time_unit : {"s", "ms"}
        Unit of a numeric time column [s or ms].
    time_format : str, optional
        strftime format of text timestamps when they are not ISO 8601, e.g.
        ``"%m/%d/%Y %I:%M:%S %p"``. Without it ISO 8601 is tried, then the US
        and European styles (``/`` or ``.`` dates, 24-h or AM/PM clock,
        optional fractional seconds) with the day/month order decided from
        the data (refused when every date reads both ways).
    tz : str, optional
        Time zone of naive timestamps (default: UTC). Aware timestamps keep
        their own zone.
    layout : {"auto", "wide", "long"}
        ``wide``: one column per signal; ``long``: historian rows
        ``tag, time, value[, quality]``; ``auto`` decides from the header.
    tag_column, value_column, quality_column : str
        Column names of the long layout (matched case-insensitively).
    good_quality : tuple of str
        Quality values (long layout) meaning "good", compared as stripped,
        case-insensitive text, numeric ``192.0`` == ``192``. Empty quality
        counts as good. Default ``("Good", "192")`` (PI / OPC DA); use
        ``("0",)`` for OPC UA status codes.
    max_gap_s : float, optional
        Sampling intervals longer than this [s] are gaps: not interpolated,
        they split the record into segments. Default ``max(5 s, 20 dt)``.
    dt_s : float, optional
        Force the sampling period of the output grid [s]. Default: the median
        interval of the log.
    max_bad_fraction : float
        Largest fraction of missing/invalid values (text, empty, NaN, inf,
        bad quality, implausible) per signal that is repaired (set missing);
        more is refused. Default 0.05.
    clip_margin : float
        Commands outside ``pc_limits`` by at most this fraction of the span
        are clipped onto the limits (default 0.02).
    min_rows : int
        Fewest usable samples accepted (default 20).
    delimiter : str, optional
        CSV field delimiter; default: sniffed from the header line.
    decimal : {".", ","}
        CSV decimal separator (``","`` needs a delimiter other than ``,``).
    skip_rows : int
        Lines to skip before the CSV header (default 0).
    """

    mapping: dict[str, str] = field(default_factory=dict)
    units: dict[str, str] = field(default_factory=dict)
    percent_span: dict[str, tuple[float, float]] = field(default_factory=dict)
    compression_deviation: dict[str, float] = field(default_factory=dict)
    time_column: str = "time"
    time_unit: str = "s"
    time_format: str | None = None
    tz: str | None = None
    layout: str = "auto"
    tag_column: str = "tag"
    value_column: str = "value"
    quality_column: str = "quality"
    good_quality: tuple[str, ...] = ("Good", "192")
    max_gap_s: float | None = None
    dt_s: float | None = None
    max_bad_fraction: float = 0.05
    clip_margin: float = 0.02
    min_rows: int = 20
    delimiter: str | None = None
    decimal: str = "."
    skip_rows: int = 0

    def __post_init__(self):
        set_ = object.__setattr__
        set_(self, "mapping", dict(self.mapping))
        set_(self, "compression_deviation", dict(self.compression_deviation))
        set_(self, "units", {k: normalize_unit(v) or v
                             for k, v in dict(self.units).items()})
        set_(self, "percent_span", {k: tuple(v) if isinstance(v, (list, tuple))
                                    else v
                                    for k, v in dict(self.percent_span).items()})
        if isinstance(self.good_quality, (list, tuple)):
            set_(self, "good_quality", tuple(self.good_quality))
        self._validate()

    # -- validation -------------------------------------------------------
    def _validate(self) -> None:
        self._validate_mapping()
        self._validate_units()
        self._validate_spans()
        self._validate_compression()
        self._validate_scalars()

    def _validate_mapping(self) -> None:
        for name, source in self.mapping.items():
            _check_name("mapping", name, CANONICAL)
            _check_str(f"mapping.{name}", source)

    def _validate_units(self) -> None:
        for name, unit in self.units.items():
            _check_name("units", name, SIGNALS)
            allowed = TEMPERATURE_UNITS if name in TEMPERATURES \
                else PRESSURE_UNITS
            if unit not in allowed:
                raise _bad(f"units.{name}", unit, "allowed units are "
                           + ", ".join(map(repr, allowed)) + _hint(unit, allowed))
            if unit == "%" and name not in self.percent_span:
                raise _bad(f"units.{name}", unit, "unit '%' needs "
                           f"[log.percent_span] {name} = [p0_Pa, p100_Pa]")

    def _validate_spans(self) -> None:
        for name, span in self.percent_span.items():
            _check_name("percent_span", name, COMMANDS)
            ok = isinstance(span, tuple) and len(span) == 2 and all(
                isinstance(v, (int, float)) and not isinstance(v, bool)
                and math.isfinite(v) for v in span)
            if not ok or span[0] == span[1]:
                raise _bad(f"percent_span.{name}", span, "expected "
                           "[p0, p100] in Pa: two different finite numbers")

    def _validate_compression(self) -> None:
        for name, dev in self.compression_deviation.items():
            _check_name("compression_deviation", name, SIGNALS)
            _check_number(f"compression_deviation.{name}", dev, 0, 1e9)

    def _validate_scalars(self) -> None:
        _check_str("time_column", self.time_column)
        _check_name("time_unit", self.time_unit, _TIME_UNITS)
        _check_str("time_format", self.time_format, optional=True)
        if self.time_format is not None and "%" not in self.time_format:
            raise _bad("time_format", self.time_format, "expected a strftime "
                       "format such as '%m/%d/%Y %I:%M:%S %p' or "
                       "'%d.%m.%Y %H:%M:%S'")
        _check_tz("tz", self.tz)
        _check_name("layout", self.layout, _LAYOUTS)
        for key in ("tag_column", "value_column", "quality_column"):
            _check_str(key, getattr(self, key))
        if not isinstance(self.good_quality, tuple) or not all(
                isinstance(q, (str, int)) and not isinstance(q, bool)
                for q in self.good_quality):
            raise _bad("good_quality", self.good_quality,
                       "expected a list of strings or integers")
        _check_number("max_gap_s", self.max_gap_s, 0, 1e9, True, True)
        _check_number("dt_s", self.dt_s, 0, 1e6, True, True)
        _check_number("max_bad_fraction", self.max_bad_fraction, 0, 1)
        _check_number("clip_margin", self.clip_margin, 0, 1)
        if not isinstance(self.min_rows, int) or isinstance(self.min_rows, bool) \
                or not 2 <= self.min_rows <= 10**9:
            raise _bad("min_rows", self.min_rows, "expected an integer >= 2")
        self._validate_csv()

    def _validate_csv(self) -> None:
        if self.delimiter is not None:
            _check_name("delimiter", self.delimiter, _DELIMITERS)
        _check_name("decimal", self.decimal, (".", ","))
        if self.decimal == "," and self.delimiter in (None, ","):
            raise _bad("decimal", self.decimal, "decimal ',' needs "
                       "delimiter = ';' (or tab or '|')")
        if not isinstance(self.skip_rows, int) or isinstance(self.skip_rows,
                                                             bool) \
                or self.skip_rows < 0:
            raise _bad("skip_rows", self.skip_rows, "expected an integer >= 0")

    # -- helpers ----------------------------------------------------------
    @property
    def time_source(self) -> str:
        """Name of the time column in the file."""
        return self.mapping.get("time", self.time_column)

    def source_of(self, name: str) -> str:
        """Source column/tag of canonical signal `name`."""
        return self.mapping.get(name, name)

    def unit_of(self, name: str) -> str:
        """Unit of signal `name` in the file (canonical unit if not set)."""
        default = "degC" if name in TEMPERATURES else "Pa"
        return self.units.get(name, default)

    def compression_canonical(self) -> dict[str, float]:
        """The configured compression deviations in canonical units: a temperature
        difference [K] (``to_degc(d) - to_degc(0)``: K and degC 1, degF 5/9), a command
        difference [Pa] (``to_pa(d) - to_pa(0)``: a factor, or span / 100 for %)."""
        out = {}
        for name, dev in self.compression_deviation.items():
            unit = self.unit_of(name)
            if name in TEMPERATURES:
                out[name] = float(to_degc(dev, unit) - to_degc(0.0, unit))
            else:
                span = self.percent_span.get(name)
                out[name] = float(to_pa(dev, unit, span) - to_pa(0.0, unit, span))
        return out

    def to_table(self) -> dict:
        """Return the ``[log]`` table (TOML-ready dict; None values omitted).

        ``parse_log_table(cfg.to_table()) == cfg``.
        """
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if value is None:
                continue
            if f.name == "percent_span":
                value = {k: list(v) for k, v in value.items()}
            elif isinstance(value, dict):
                value = dict(value)
            elif isinstance(value, tuple):
                value = list(value)
            out[f.name] = value
        return out


_KEYS = tuple(f.name for f in dataclasses.fields(LogConfig))
_TABLE_KEYS = ("mapping", "units", "percent_span", "compression_deviation")


def parse_log_table(table: dict) -> LogConfig:
    """Validate a ``[log]`` TOML table and build a :class:`LogConfig`.

    Parameters
    ----------
    table : dict
        The ``[log]`` table as parsed by :mod:`tomllib`.

    Returns
    -------
    LogConfig

    Raises
    ------
    ConfigError
        Naming the key, the bad value and what is allowed; unknown keys get
        a "did you mean" hint.
    """
    if not isinstance(table, dict):
        raise _bad("", table, "the [log] section must be a table")
    for key, value in table.items():
        if key not in _KEYS:
            raise ConfigError(f"[log] unknown key {key!r}{_hint(key, _KEYS)}; "
                              "known keys: " + ", ".join(_KEYS))
        if key in _TABLE_KEYS and not isinstance(value, dict):
            raise _bad(key, value, f"expected a table [log.{key}]")
    kwargs = dict(table)
    if "good_quality" in kwargs and isinstance(kwargs["good_quality"], list):
        kwargs["good_quality"] = tuple(kwargs["good_quality"])
    return LogConfig(**kwargs)


def parse_map_option(text: str) -> tuple[str, str]:
    """Parse one ``--map CANONICAL=SOURCE`` option.

    Parameters
    ----------
    text : str
        e.g. ``"Tp=TI-101.PV"``; the source may itself contain ``=``.

    Returns
    -------
    tuple of str
        ``(canonical, source)``.

    Raises
    ------
    ConfigError
        Bad syntax or unknown canonical name.
    """
    if not isinstance(text, str) or "=" not in text:
        raise ConfigError(f"--map {text!r}: expected CANONICAL=SOURCE, "
                          "e.g. --map Tp=TI-101.PV")
    name, source = (part.strip() for part in text.split("=", 1))
    if name not in CANONICAL:
        raise ConfigError(f"--map {text!r}: unknown canonical name {name!r}"
                          f"{_hint(name, CANONICAL)}; allowed: "
                          + ", ".join(CANONICAL))
    if not source:
        raise ConfigError(f"--map {text!r}: empty source column/tag after '='")
    return name, source
