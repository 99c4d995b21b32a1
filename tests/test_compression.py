"""Historian compression (rcatool.signal.compression): the swinging door's guarantee,
hand-checked archives, interpolated exports, and the deviation estimator; and that
historian exports (1-s wide, long layout) are read and diagnosed."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from rcatool.signal.compression import (estimate_deviation, exception_filter,
                                        interpolated_export, swinging_door)

SEEDS = (0, 1, 2, 3, 4)


def _signals(seed: int):
    """(name, t [s], y) test signals: random walk, noisy sine with a step, irregular times."""
    rng = np.random.default_rng(seed)
    t = np.arange(3000) * 0.1
    yield "walk", t, np.cumsum(rng.normal(0.0, 0.01, t.size))
    yield "sine+step", t, (24.0 + 0.5 * np.sin(t / 20.0) + 0.3 * (t > 150.0)
                           + rng.normal(0.0, 0.02, t.size))
    ti = np.cumsum(rng.uniform(0.05, 2.0, 1000))
    yield "irregular", ti, np.sin(ti / 30.0) + rng.normal(0.0, 0.05, ti.size)


def _max_error(t, y, k):
    return float(np.max(np.abs(np.interp(t, t[k], y[k]) - y)))


@pytest.mark.parametrize("seed", SEEDS)
def test_interpolation_between_archived_points_is_within_the_deviation(seed):
    for name, t, y in _signals(seed):
        for dev in (0.005, 0.02, 0.1):
            k = swinging_door(t, y, dev)
            assert k[0] == 0 and k[-1] == t.size - 1 and np.all(np.diff(k) > 0)
            assert _max_error(t, y, k) <= dev * (1 + 1e-9) + 1e-12, (name, dev)
            # the textbook door keeps no more points and stays within twice the deviation
            kt = swinging_door(t, y, dev, strict=False)
            assert kt.size <= k.size and _max_error(t, y, kt) <= 2 * dev * (1 + 1e-9), (name, dev)
            # an exception test first: within deviation + 2 x exception
            ke = swinging_door(t, y, dev, exception=dev / 2)
            assert _max_error(t, y, ke) <= 2 * dev * (1 + 1e-9), (name, dev)


def test_a_straight_line_archives_its_two_ends():
    t = np.cumsum(np.r_[0.0, np.random.default_rng(0).uniform(0.1, 3.0, 200)])
    for slope in (0.0, 1e-3, -2.5):
        for strict in (True, False):
            k = swinging_door(t, 3.0 + slope * t, 0.01, strict=strict)
            assert k.tolist() == [0, t.size - 1]


def test_a_step_archives_the_points_around_it():
    t = np.arange(11.0)                        # 1-s scan
    y = np.where(t < 5.0, 0.0, 1.0)            # a 1-unit step at 5 s
    for strict in (True, False):
        # door from (0, 0): slopes within +-0.1/4 at 4 s; (5, 1) leaves it -> keep 4;
        # from 4, the line to (6, 1) misses (5, 1) by 0.5 -> keep 5; then flat to the end
        assert swinging_door(t, y, 0.1, strict=strict).tolist() == [0, 4, 5, 10]


def test_the_textbook_door_can_exceed_the_deviation():
    # from (0, 0): (1, 0) and (2, 0.3) leave the door [0.1, 0.1] open; (3, 10) closes it,
    # so (2, 0.3) is kept and the line 0 -> 2 passes (1, 0) at 0.15 = 1.5 d
    t, y, d = np.arange(4.0), np.array([0.0, 0.0, 0.3, 10.0]), 0.1
    kt = swinging_door(t, y, d, strict=False)
    assert kt.tolist() == [0, 2, 3]
    assert _max_error(t, y, kt) == pytest.approx(1.5 * d)
    k = swinging_door(t, y, d)                 # strict: the line 0 -> 2 misses (1, 0): keep it
    assert k.tolist() == [0, 1, 2, 3]


def test_exception_filter_passes_the_point_before_each_exception():
    t = np.arange(8.0)
    y = np.array([0.0, 0.01, 0.02, 0.5, 0.51, 0.52, 0.53, 0.53])
    assert exception_filter(t, y, 0.1).tolist() == [0, 2, 3, 7]


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="increasing"):
        swinging_door([0.0, 1.0, 1.0], [0.0, 1.0, 2.0], 0.1)
    with pytest.raises(ValueError, match=">= 0"):
        swinging_door([0.0, 1.0], [0.0, 1.0], -0.1)
    with pytest.raises(ValueError, match="finite"):
        swinging_door([0.0, 1.0], [0.0, np.nan], 0.1)


def test_interpolated_export_linear_and_hold():
    ta, ya = np.array([1.0, 3.0, 6.0]), np.array([10.0, 14.0, 8.0])
    grid = np.arange(0.0, 8.0)
    lin = interpolated_export(ta, ya, grid)
    np.testing.assert_allclose(lin[1:7], [10.0, 12.0, 14.0, 12.0, 10.0, 8.0])
    assert np.isnan(lin[0]) and np.isnan(lin[7])          # no data outside the archive
    held = interpolated_export(ta, ya, grid, hold=True)
    np.testing.assert_array_equal(held[1:], [10.0, 10.0, 14.0, 14.0, 14.0, 8.0, 8.0])
    assert np.isnan(held[0])


@pytest.fixture(scope="module")
def temperatures():
    """Tp, Tu of 10-Hz simulated logs (steps, 0.01 degC white noise), three seeds."""
    from rcatool.model.simulate import Scenario, simulate
    out = []
    for seed in (0, 1, 2):
        log = simulate(Scenario(duration=300.0, noise=0.01, excitation="steps", seed=seed)).log
        out += [(log["time"].to_numpy(), log[c].to_numpy()) for c in ("Tp", "Tu")]
    return out


#: (strict door, deviation [degC]) -> largest estimate / true deviation allowed; measured
#: on 300-s logs over seeds 0-5: at most 1.04, 1.07, 1.04 and 1.63 (the textbook door
#: at 0.02 degC keeps only 12-29 triples of points one scan apart)
TOLERANCE = {(True, 0.01): 1.10, (True, 0.02): 1.10, (False, 0.01): 1.10, (False, 0.02): 2.0}


@pytest.mark.parametrize("strict", [True, False])
def test_estimated_deviation_bounds_the_true_one_tightly(temperatures, strict):
    for t, y in temperatures:
        for dev in (0.01, 0.02):
            k = swinging_door(t, y, dev, strict=strict)
            est = estimate_deviation(t[k], y[k], strict=strict)
            assert est.identifiable and est.scan_s == pytest.approx(0.1)
            assert dev * (1 - 1e-9) <= est.value <= dev * TOLERANCE[strict, dev], (dev, est)
            # an interpolated export on the scan grid holds the same archive
            full = estimate_deviation(t, interpolated_export(t[k], y[k], t), strict=strict)
            assert full.value == pytest.approx(est.value, rel=1e-6)


def test_a_deviation_well_above_the_noise_is_not_identifiable(temperatures):
    for t, y in temperatures:
        k = swinging_door(t, y, 0.05)
        est = estimate_deviation(t[k], y[k])
        assert not est.identifiable and np.isnan(est.value)
        # nor is a 1-s export of a 0.1-s scan, whatever the deviation
        k = swinging_door(t, y, 0.01)
        grid = np.arange(0.0, 300.5, 1.0)
        assert not estimate_deviation(grid, interpolated_export(t[k], y[k], grid),
                                      scan=0.1).identifiable


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_stepped_command_shows_no_compression(seed):
    """A raw 10-Hz command that only steps (and a held export of its archive) makes the
    same knots as a compressed tag, bounded by its smallest step: no estimate."""
    from rcatool.model.simulate import Scenario, simulate
    log = simulate(Scenario(duration=300.0, noise=0.01, excitation="steps", seed=seed)).log
    t, pc = log["time"].to_numpy(), log["pc1"].to_numpy()
    assert np.count_nonzero(np.diff(pc)) >= 5           # it does step
    est = estimate_deviation(t, pc)
    assert not est.identifiable and np.isnan(est.value)
    k = swinging_door(t, pc, 4000.0)
    assert not estimate_deviation(t, interpolated_export(t[k], pc[k], t, hold=True)).identifiable
    # the same command with analogue noise on it is a compressed tag again
    rng = np.random.default_rng(seed)
    noisy = pc + rng.normal(0.0, 2000.0, pc.size)
    k = swinging_door(t, noisy, 2000.0)
    assert estimate_deviation(t[k], noisy[k]).identifiable


def _archived(log):
    return {c: swinging_door(log["time"].to_numpy(), log[c].to_numpy(),
                             0.02 if c.startswith("T") else 4000.0) for c in ("Tp", "Tu", "pc1", "pc2")}


@pytest.mark.slow
def test_historian_exports_are_read_and_diagnosed(tmp_path):
    """A 1-s wide export and a long-layout archive of a 10-Hz log (about 10 s)."""
    import rcatool
    from rcatool.model.simulate import FaultSpec, Scenario, simulate
    fault = FaultSpec("process", "pressure_drop", 120.0, -20e3)
    log = simulate(Scenario(duration=240.0, noise=0.02, excitation="steps", seed=3,
                            faults=(fault,))).log
    t = log["time"].to_numpy()
    grid = np.arange(0.0, 240.5, 1.0)
    keep = _archived(log)
    wide = pd.DataFrame({"time": grid, **{
        c: interpolated_export(t[k], log[c].to_numpy()[k], grid, hold=c.startswith("pc"))
        for c, k in keep.items()}})
    long_ = pd.concat([pd.DataFrame({"tag": c, "time": t[k], "value": log[c].to_numpy()[k],
                                     "quality": "Good"}) for c, k in keep.items()])
    wide.to_parquet(tmp_path / "wide.parquet", index=False)
    long_.sort_values("time", kind="stable").to_csv(tmp_path / "long.csv", index=False)
    for name in ("wide.parquet", "long.csv"):
        d = rcatool.diagnose(str(tmp_path / name))
        assert {v.valve for v in d.valves} == {"process", "utility"}
        assert all(v.status in ("healthy", "faulty", "undetermined") for v in d.valves)
