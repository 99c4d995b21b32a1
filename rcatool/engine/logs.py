"""Reading a log with a plant's settings, and the repairs the engine makes on the way in.

:func:`load_log` reads one log in memory with the plant file's ``[log]`` table
(mapping, units, layout), the command limits of its valves and any
``--map`` overrides. :class:`CommandHold` fills missing command samples with
the last valid one, piece by piece. :func:`compression_deviations` says what
the historian's compression deviation of each tag is, configured or estimated.
"""

from __future__ import annotations

import numpy as np

from rcatool.io.logconfig import LogConfig, parse_log_table
from rcatool.io.logdata import LogData
from rcatool.io.reader import read_log
from rcatool.model.plant import Plant
from rcatool.signal.compression import estimate_deviation

__all__ = ["load_log", "log_config", "CommandHold", "compression_deviations",
           "COMPRESSED_TAGS"]

#: The tags whose compression deviation is reported (canonical units: degC, Pa).
COMPRESSED_TAGS = {"Tp": "degC", "Tu": "degC", "pc1": "Pa", "pc2": "Pa"}


def log_config(plant: Plant, mapping: dict[str, str] | None = None,
               time_format: str | None = None) -> LogConfig:
    """The plant's ``[log]`` settings with ``mapping`` overriding its columns and
    ``time_format`` (``--time-format``) its time format."""
    table = dict(plant.log)
    if mapping:
        table["mapping"] = {**dict(table.get("mapping", {})), **mapping}
    if time_format is not None:
        table["time_format"] = time_format
    return parse_log_table(table) if table else LogConfig()


def load_log(source, plant: Plant, *, mapping: dict[str, str] | None = None,
             tz: str | None = None, time_format: str | None = None) -> LogData:
    """Read a log (path or DataFrame) with the plant's ``[log]`` settings; a LogData is
    returned as it is."""
    if isinstance(source, LogData):
        return source
    limits = {v.command_column: (v.pc_min, v.pc_max) for v in plant.valves}
    return read_log(source, log_config(plant, mapping, time_format), pc_limits=limits,
                    tz=tz)


class CommandHold:
    """Missing command samples hold the last valid command (the valve keeps its last input).

    A valve positioner holds its last setpoint when a historian sample is lost,
    so a zero-order hold is the physical repair. Within a segment only (gaps are
    never bridged); leading missing samples of a segment take its first valid
    one. Temperatures stay missing. :attr:`filled` counts the repairs per column.
    """

    def __init__(self, columns=("pc1", "pc2")):
        self.columns = columns
        self.last: dict[str, float] = {}
        self.filled = {c: 0 for c in columns}

    def piece(self, piece: dict, new_segment: bool) -> dict:
        """``piece`` (column arrays of one stretch of a segment) with commands held."""
        if new_segment:
            self.last = {}
        out = dict(piece)
        for col in self.columns:
            x = np.asarray(piece[col], dtype=float)
            ok = np.isfinite(x)
            if ok.all():
                if x.size:
                    self.last[col] = float(x[-1])
                continue
            idx = np.where(ok, np.arange(x.size), -1)
            np.maximum.accumulate(idx, out=idx)
            prev = self.last.get(col)
            if prev is None:
                first = int(np.argmax(ok)) if ok.any() else -1
                fill = x[first] if first >= 0 else np.nan
            else:
                fill = prev
            y = np.where(idx >= 0, x[np.maximum(idx, 0)], fill)
            self.filled[col] += int((~ok & np.isfinite(y)).sum())
            out[col] = y
            if np.isfinite(y).any():
                self.last[col] = float(y[np.flatnonzero(np.isfinite(y))[-1]])
        return out

    def notes(self) -> list[str]:
        """The repairs, for the report's data-quality warnings."""
        return [f"{c}: {n} missing command sample(s) held at the last valid value"
                for c, n in self.filled.items() if n]


def compression_deviations(plant: Plant, t: np.ndarray, signals: dict) -> dict:
    """Per tag of COMPRESSED_TAGS, its swinging-door compression deviation: ``value`` in
    canonical units (``unit``) and ``source``: ``"config"`` (``[log]
    compression_deviation``), ``"estimated"`` (from the samples ``t`` [s], ``signals`` of
    the baseline, :func:`rcatool.signal.compression.estimate_deviation`, an upper bound
    that tightens as archived points one scan apart multiply) or ``"not identifiable"``
    (value NaN: too few archiving decisions show; the diagnosis then makes no allowance
    for compression). A tag with no samples is left out."""
    given = log_config(plant).compression_canonical()
    out = {}
    for tag, unit in COMPRESSED_TAGS.items():
        if tag in given:
            out[tag] = {"value": given[tag], "unit": unit, "source": "config"}
            continue
        y = np.asarray(signals.get(tag, ()), dtype=float)
        ok = np.isfinite(y)
        if ok.sum() < 3:
            continue
        est = estimate_deviation(np.asarray(t, dtype=float)[ok], y[ok])
        out[tag] = {"value": float(est.value) if est.identifiable else float("nan"),
                    "unit": unit, "source": "estimated" if est.identifiable
                    else "not identifiable"}
    return out
