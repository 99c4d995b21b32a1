"""The result of reading a log: :class:`LogData`, a canonical, uniform record.

Every stage after the reader works on this one structure (signals in degC and
Pa on a uniform time grid, with the reader's repairs, gaps and segments), so
it lives apart from the code that builds it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

__all__ = ["LogData"]


@dataclass
class LogData:
    """A canonical, uniformly sampled log record.

    Attributes
    ----------
    path : str or None
        The file read (None for a DataFrame).
    sha256 : str or None
        SHA-256 of the file bytes (hex), None for a DataFrame.
    rows : int
        Data rows in the source (header excluded; long layout: all rows).
    time_s : numpy.ndarray
        Time [s] since the first sample, float64, uniform grid ``k * dt``.
    t0 : pandas.Timestamp or None
        Time-zone-aware timestamp of ``time_s == 0``; None when the log has
        plain numeric times.
    dt : float
        Sampling period [s].
    signals : dict of str to numpy.ndarray
        Canonical name -> float64 values in degC (temperatures) or Pa
        (commands), same length as `time_s`; NaN marks a missing sample.
        Always ``Tp``, ``Tu``, ``pc1``, ``pc2``; ``Tpi``/``Tui`` if present.
    warnings : list of str
        Every repair the reader made, with counts and first row.
    gaps : list of (float, float)
        ``(from_s, to_s)`` [s] of sampling gaps longer than the gap limit;
        samples strictly inside are NaN.
    segments : list of (int, int)
        Index ranges ``[start, stop)`` of contiguous data between gaps.
    resampled : bool
        True when irregular samples were interpolated onto the grid.
    sources : dict of str to str
        Canonical name -> source column or tag actually used.
    offset_s : float
        Time [s] of ``time_s[0]`` since the first sample of the original
        record (non-zero for :meth:`segment` results).
    time_format : str or None
        The strftime format the text timestamps were read in (the one
        configured, or the locale style detected); None for ISO 8601 text,
        numbers and typed timestamps. A chunked reader keeps it for the
        chunks after the first.
    units_from_headers : dict of str to str
        Signal -> unit read from its column header (``Tp [degF]``), for the
        signals whose unit ``[log] units`` does not give.
    """

    path: str | None
    sha256: str | None
    rows: int
    time_s: np.ndarray
    t0: pd.Timestamp | None
    dt: float
    signals: dict[str, np.ndarray]
    warnings: list[str] = field(default_factory=list)
    gaps: list[tuple[float, float]] = field(default_factory=list)
    segments: list[tuple[int, int]] = field(default_factory=list)
    resampled: bool = False
    sources: dict[str, str] = field(default_factory=dict)
    offset_s: float = 0.0
    time_format: str | None = None
    units_from_headers: dict[str, str] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.time_s)

    def to_frame(self) -> pd.DataFrame:
        """Return a DataFrame with column ``time`` [s] and the signals.

        The index is :meth:`timestamps` when the log has timestamps (named
        ``timestamp``), else a RangeIndex.
        """
        frame = pd.DataFrame({"time": self.time_s, **self.signals})
        stamps = self.timestamps()
        if stamps is not None:
            frame.index = stamps
        return frame

    def timestamps(self) -> pd.DatetimeIndex | None:
        """Return the tz-aware timestamp of every sample, or None."""
        if self.t0 is None:
            return None
        ns = np.rint(self.time_s * 1e9).astype(np.int64)
        return pd.DatetimeIndex(self.t0 + pd.to_timedelta(ns, unit="ns"),
                                name="timestamp")

    def segment(self, i: int) -> LogData:
        """Return segment `i` (see :attr:`segments`) as its own LogData.

        Its `time_s` restarts at 0, `t0` and `offset_s` are shifted.
        """
        start, stop = self.segments[i]
        shift = float(self.time_s[start]) if stop > start else 0.0
        t0 = None if self.t0 is None else \
            self.t0 + pd.Timedelta(int(round(shift * 1e9)), unit="ns")
        return dataclasses.replace(
            self, time_s=self.time_s[start:stop] - shift, t0=t0,
            signals={k: v[start:stop].copy() for k, v in self.signals.items()},
            warnings=list(self.warnings), gaps=[],
            segments=[(0, stop - start)], offset_s=self.offset_s + shift)
