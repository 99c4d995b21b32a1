"""A median-rule threshold covers the excursions of data judged healthy
(``covering_threshold``): after a dismissal the same excursion raises no new alarm,
and a larger one still does."""

from __future__ import annotations

import numpy as np
import pytest

from rcatool.diagnosis.detection import PEAK_MARGIN, covering_threshold, median_chunk

SEEDS = (0, 1, 2)
W = 11          # window [samples]


def _running_median(e: np.ndarray, w: int) -> np.ndarray:
    """Reference: the trailing median of w samples, NaN before the window is full."""
    out = np.full(e.size, np.nan)
    for i in range(w - 1, e.size):
        out[i] = np.median(e[i - w + 1:i + 1])
    return out


def _first_alarm(e: np.ndarray, center: float, thr: float, persist: int = 2) -> int:
    ring = np.zeros((1, W), dtype=np.int64)
    counts = np.zeros((1, 5), dtype=np.int64)
    run = np.zeros(1, dtype=np.int64)
    j, i = median_chunk(np.ascontiguousarray(e), np.array([center]), np.array([thr]),
                        np.array([W], dtype=np.int64), persist, ring, counts, run)
    return i if j >= 0 else -1


def test_a_plateau_is_covered_by_the_margin_times_its_height():
    e = np.zeros(200)
    e[80:120] = 0.5
    assert covering_threshold(0.1, e, 0.0, W) == pytest.approx(PEAK_MARGIN * 0.5)
    # never lowered; nothing finite: unchanged
    assert covering_threshold(1.0, e, 0.0, W) == 1.0
    assert covering_threshold(0.1, np.full(50, np.nan), 0.0, W) == 0.1


@pytest.mark.parametrize("seed", SEEDS)
def test_the_cover_is_the_running_median_s_largest_excursion(seed):
    rng = np.random.default_rng(seed)
    e = rng.normal(0.0, 1.0, 600)
    e[300:340] += 4.0
    center = 0.1
    ref = np.nanmax(np.abs(_running_median(e, W) - center))
    assert covering_threshold(0.0, e, center, W) == pytest.approx(PEAK_MARGIN * ref)


@pytest.mark.parametrize("seed", SEEDS)
def test_a_covered_excursion_no_longer_alarms_and_a_larger_one_does(seed):
    rng = np.random.default_rng(seed)
    e = rng.normal(0.0, 1.0, 800)
    e[400:440] += 5.0
    thr = 3.0
    assert _first_alarm(e, 0.0, thr) >= 400            # the excursion alarms
    raised = covering_threshold(thr, e, 0.0, W)         # ... and is judged healthy
    assert raised > thr
    assert _first_alarm(e, 0.0, raised) == -1           # the same excursion: quiet
    bigger = e.copy()
    bigger[600:640] += 5.0 * PEAK_MARGIN * 1.5
    assert _first_alarm(bigger, 0.0, raised) >= 600     # a larger one still alarms
