"""The slow-drift detector: its calibration, re-centring on a dismissed level, re-learning
its centre after a model change, and independence of how the samples arrive."""

from __future__ import annotations

import numpy as np
import pytest

from rcatool.diagnosis.slowdrift import SLOW_MIN_BLOCKS, SlowDetector, fit_slow

DT = 0.1
BLOCK_S = 30.0
BN = int(BLOCK_S / DT)
SEEDS = (0, 1, 2)


def _baseline(seed: int, n_blocks: int = 60, sigma: float = 0.02) -> np.ndarray:
    return np.random.default_rng(seed).normal(0.0, sigma, n_blocks * BN)


def _detector(seed: int) -> SlowDetector:
    model = fit_slow(_baseline(seed), DT, BLOCK_S, rate_per_h=0.001)
    assert model is not None and model.block_n == BN
    return SlowDetector(model)


def _first_alarm(det: SlowDetector, x: np.ndarray, g0: int = 0, chunk: int | None = None):
    step = x.size if chunk is None else chunk
    for i in range(0, x.size, step):
        al = det.scan(x[i:i + step], g0 + i)
        if al is not None:
            return al
    return None


def test_too_short_a_baseline_gives_no_detector():
    assert fit_slow(np.zeros((SLOW_MIN_BLOCKS - 1) * BN), DT, BLOCK_S, 0.001) is None


@pytest.mark.parametrize("seed", SEEDS)
def test_an_offset_alarms_and_the_alarm_does_not_depend_on_the_chunking(seed):
    det = _detector(seed)
    shift = 3 * det.model.min_shift
    x = np.random.default_rng(seed + 10).normal(shift, 0.02, 40 * BN)
    whole = _first_alarm(det, x)
    assert whole is not None and whole.rule == "slow_drift"
    for chunk in (BN // 3, 7 * BN + 5):
        det.reset()
        got = _first_alarm(det, x, chunk=chunk)
        assert (got.index, got.onset_index) == (whole.index, whole.onset_index)


@pytest.mark.parametrize("seed", SEEDS)
def test_recentre_takes_the_median_block_level(seed):
    det = _detector(seed)
    level = np.repeat([0.10, 0.12, 0.11, 0.50], BN)     # block means 0.10, 0.12, 0.11, 0.50
    det.recentre(level + 0.0)
    assert det.model.center == pytest.approx(np.median([0.10, 0.12, 0.11, 0.50]))
    # the explained level raises no new alarm; a further drift does
    rng = np.random.default_rng(seed + 20)
    assert _first_alarm(det, rng.normal(det.model.center, 0.02, 40 * BN)) is None
    det.reset()
    far = det.model.center + 3 * det.model.min_shift
    assert _first_alarm(det, rng.normal(far, 0.02, 40 * BN)) is not None


def test_recentre_without_a_whole_block_keeps_the_centre():
    det = _detector(0)
    c = det.model.center
    det.recentre(np.full(BN - 1, 5.0))
    assert det.model.center == c


@pytest.mark.parametrize("seed", SEEDS)
def test_after_a_model_change_the_centre_is_learned_again(seed):
    det = _detector(seed)
    level = 4 * det.model.min_shift            # a level the old centre would alarm on
    rng = np.random.default_rng(seed + 30)
    det.reset(relearn=True)
    x = rng.normal(level, 0.02, (SLOW_MIN_BLOCKS + 40) * BN)
    assert _first_alarm(det, x, chunk=BN * 3 + 7) is None
    assert det.model.center == pytest.approx(level, abs=0.01)
    # learned blocks are not watched; the blocks after them are, against the new centre
    det.reset(relearn=True)
    y = np.concatenate([x[:SLOW_MIN_BLOCKS * BN],
                        rng.normal(level + 3 * det.model.min_shift, 0.02, 40 * BN)])
    al = _first_alarm(det, y)
    assert al is not None and al.index >= SLOW_MIN_BLOCKS * BN
