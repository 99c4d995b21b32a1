"""The slow-drift detector: a CUSUM on block means of the raw temperature residual.

Incipient faults that grow over hours to days move the output-error residual
``e_T`` [K] more slowly than the drift trackers of the fast rules follow
(:mod:`rcatool.signal.drift`), so the fast rules never see them. This rule
takes the *raw* residual (no drift tracking), averages it over blocks of
``block_s`` (30 s), and runs the two-sided CUSUM of
:mod:`rcatool.diagnosis.detection` on the block means, calibrated on the
baseline's blocks (robust spread with the 99 % tolerance factor, at least a
``SLOW_FLOOR_K`` shift) for the rule's share of the false-alarm budget.

It cannot tell a slowly wandering unlogged inlet from a valve drift; the
decision rule's inlet nuisance does (:mod:`rcatool.diagnosis.decision`).
After a confirmed change the valve's model is new, and so is the level its
residual sits at: the detector learns it again on its first blocks, as on the
baseline. When the rule dismisses its alarm, every sample of its window has been
examined and explained (by the nuisances, or as a change too small to matter), up to
the level the window ended at, so the detector re-centres there
(:meth:`SlowDetector.recentre` on the window's last ``FIT_AFTER_S``, the data after
the alarm): only a further drift is new evidence. Without that it would re-fire on the
same explained offset every few blocks; and a centre taken from the blocks before the
alarm would lie half-way back along a drift, leaving the detector half the explained
excursion in hand.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from rcatool.diagnosis.detection import CUSUM_CLIP, Alarm, chi2_ppf, cusum_chunk, siegmund_h
from rcatool.signal.noise import robust_spread

__all__ = ["SlowModel", "SlowDetector", "fit_slow", "SLOW_FLOOR_K", "SLOW_MIN_BLOCKS"]

#: Smallest block-mean shift the slow detector is tuned to [K].
SLOW_FLOOR_K = 0.005
#: Fewest baseline blocks that calibrate the slow detector.
SLOW_MIN_BLOCKS = 20
#: Reference value of the slow CUSUM (half the standardised shift it is tuned to).
SLOW_KAPPA = 0.5


@dataclass(frozen=True)
class SlowModel:
    """The slow detector's calibration: block length [samples], centre and spread [K], h."""

    block_n: int
    center: float
    sigma: float
    kappa: float
    h: float

    @property
    def min_shift(self) -> float:
        """Persistent block-mean shift the rule is tuned to [K]."""
        return 2 * self.kappa * self.sigma


def _block_means(x: np.ndarray, bn: int) -> np.ndarray:
    nbk = x.size // bn
    if nbk == 0:
        return np.zeros(0)
    blk = x[: nbk * bn].reshape(nbk, bn)
    fin = np.isfinite(blk)
    cnt = fin.sum(axis=1)
    tot = np.where(fin, blk, 0.0).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(cnt * 2 >= bn, tot / np.maximum(cnt, 1), np.nan)


def fit_slow(raw: np.ndarray, dt: float, block_s: float, rate_per_h: float,
             floor_K: float = 0.0) -> SlowModel | None:
    """Calibrate the slow detector on the baseline's raw residual ``raw`` [K]; None when the
    baseline holds fewer than SLOW_MIN_BLOCKS blocks of ``block_s`` [s]. The shift it is
    tuned to is at least SLOW_FLOOR_K and ``floor_K`` [K] (a bounded error's allowance,
    :data:`rcatool.diagnosis.detection.COMPRESSION_ALLOWANCE`)."""
    bn = max(1, int(round(block_s / dt)))
    blocks = _block_means(raw, bn)
    blocks = blocks[np.isfinite(blocks)]
    if blocks.size < SLOW_MIN_BLOCKS:
        return None
    center = float(np.median(blocks))
    n = blocks.size
    sigma = max(robust_spread(blocks), 0.5 * float(np.std(blocks)))
    sigma *= math.sqrt((n - 1) / chi2_ppf(0.01, n - 1))
    sigma = max(sigma, max(SLOW_FLOOR_K, floor_K) / (2 * SLOW_KAPPA))
    h = siegmund_h(SLOW_KAPPA, (3600.0 / block_s) / (rate_per_h / 2.0))
    return SlowModel(block_n=bn, center=center, sigma=sigma, kappa=SLOW_KAPPA, h=h)


class SlowDetector:
    """The slow CUSUM over block means, fed sample ranges of the raw residual (resumable).

    Blocks are counted from the last :meth:`reset`, so the result does not
    depend on how the samples arrive.
    """

    def __init__(self, model: SlowModel):
        self.model = model
        self.learning: list[float] | None = None
        self.reset()

    def reset(self, relearn: bool = False) -> None:
        """A fresh CUSUM from the next sample. ``relearn``: the valve's model changed, so
        the residual's level under it is learned again, like the baseline's, on the
        first SLOW_MIN_BLOCKS blocks before the CUSUM watches (a level left by a model
        that is right up to its operating point is not a new drift)."""
        self.st = np.zeros(5)
        self.hist = np.zeros(1)
        self.acc = [0.0, 0, 0]          # sum, finite count, samples of the open block
        if relearn:
            self.learning = []

    def recentre(self, raw: np.ndarray) -> None:
        """Take the block-mean level of ``raw`` [K] (the examined evidence of a dismissed
        alarm) as the centre; keep the centre when ``raw`` holds no complete block."""
        self._centre_on(_block_means(raw, self.model.block_n))

    def _centre_on(self, blocks) -> None:
        """The median of the finite block means ``blocks`` [K] becomes the centre (as on
        the baseline, :func:`fit_slow`); none: the centre stays."""
        blocks = np.asarray(blocks, dtype=float)
        blocks = blocks[np.isfinite(blocks)]
        if blocks.size:
            self.model = replace(self.model, center=float(np.median(blocks)))

    def scan(self, raw: np.ndarray, g0: int) -> Alarm | None:
        """Feed the next samples ``raw`` (the first at global index ``g0``)."""
        m = self.model
        bn = m.block_n
        acc = self.acc
        means, ends = [], []
        i = 0
        n = raw.size
        if acc[2]:
            take = min(bn - acc[2], n)
            seg = raw[:take]
            fin = np.isfinite(seg)
            acc[0] += float(seg[fin].sum())
            acc[1] += int(fin.sum())
            acc[2] += take
            i = take
            if acc[2] < bn:
                return None
            means.append(acc[0] / acc[1] if acc[1] * 2 >= bn else np.nan)
            ends.append(i)
        nfull = (n - i) // bn
        if nfull:
            means.extend(_block_means(raw[i:i + nfull * bn], bn))
            ends.extend(i + bn * (np.arange(nfull) + 1))
            i += nfull * bn
        rest = raw[i:]
        fin = np.isfinite(rest)
        acc[:] = [float(rest[fin].sum()), int(fin.sum()), n - i]
        if self.learning is not None and means:
            take = SLOW_MIN_BLOCKS - len(self.learning)
            self.learning.extend(means[:take])
            means, ends = means[take:], ends[take:]
            if len(self.learning) >= SLOW_MIN_BLOCKS:
                self._centre_on(self.learning)
                m = self.model
                self.learning = None
        if not means:
            return None
        k, z = cusum_chunk(np.asarray(means, dtype=float), m.center, np.zeros(0), m.sigma,
                           m.kappa, CUSUM_CLIP, m.h, self.st, self.hist)
        if k < 0:
            return None
        end = g0 + int(ends[k])
        onset = end - bn * (k - z + 1)        # first block after the last zero
        return Alarm(index=end - 1, alarm_index=end - 1, rule="slow_drift",
                     threshold=m.min_shift, unit="K", onset_index=onset)
