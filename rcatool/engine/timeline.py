"""The whole-record timeline of a long record: per-bucket min/mean/max, streamed.

Bounded in size whatever the record's length (about ``buckets`` buckets of a
round length), it is what the report draws for a record never held in memory.
"""

from __future__ import annotations

import math

import numpy as np

from rcatool.diagnosis.result import Timeline

__all__ = ["Envelope", "nice_step"]


class Envelope:
    """Per-bucket min/mean/max of a few series, streamed (the report's timeline)."""

    def __init__(self, step_s: float, names):
        self.step = step_s
        self.names = list(names)
        self.idx: list[np.ndarray] = []
        self.stats = {k: [] for k in self.names}

    def add(self, t: np.ndarray, series: dict, stride: int = 1):
        """Add samples; with ``stride`` > 1 every stride-th one (a figure's envelope)."""
        if stride > 1:
            t = t[::stride]
            series = {k: v[::stride] for k, v in series.items()}
        b = np.floor(t / self.step).astype(np.int64)
        if b.size == 0:
            return
        starts = np.flatnonzero(np.r_[True, b[1:] != b[:-1]])
        self.idx.append(b[starts])
        for k in self.names:
            x = series[k]
            fin = np.isfinite(x)
            xs = np.where(fin, x, 0.0)
            cnt = np.add.reduceat(fin.astype(np.int64), starts)
            tot = np.add.reduceat(xs, starts)
            lo = np.minimum.reduceat(np.where(fin, x, np.inf), starts)
            hi = np.maximum.reduceat(np.where(fin, x, -np.inf), starts)
            self.stats[k].append((cnt, tot, lo, hi))

    def timeline(self) -> Timeline:
        if not self.idx:
            return Timeline(time_s=np.zeros(0), step_s=self.step, series={})
        idx = np.concatenate(self.idx)
        uniq, inv = np.unique(idx, return_inverse=True)
        series = {}
        for k in self.names:
            cnt, tot, lo, hi = (np.concatenate(p) for p in zip(*self.stats[k]))
            c = np.bincount(inv, cnt, len(uniq))
            s = np.bincount(inv, tot, len(uniq))
            mn = np.full(len(uniq), np.inf)
            mx = np.full(len(uniq), -np.inf)
            np.minimum.at(mn, inv, lo)
            np.maximum.at(mx, inv, hi)
            with np.errstate(invalid="ignore", divide="ignore"):
                mean = np.where(c > 0, s / np.maximum(c, 1), np.nan)
            mn[~np.isfinite(mn)] = np.nan
            mx[~np.isfinite(mx)] = np.nan
            series[k] = (mn, mean, mx)
        return Timeline(time_s=uniq * self.step, step_s=self.step, series=series)



def nice_step(total_s: float, buckets: int) -> float:
    raw = max(1.0, total_s / max(buckets, 1))
    for s in (1, 2, 5, 10, 15, 30, 60, 120, 300, 600, 900, 1800, 3600, 7200, 10800, 21600,
              43200, 86400):
        if s >= raw:
            return float(s)
    return 86400.0 * math.ceil(raw / 86400.0)
