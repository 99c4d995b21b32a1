"""Dry stem friction (Karnopp model, model notes §7) and the simulated stiction fault.

Hand-derived expectations: a stem at rest at travel X0 breaks away when the net
actuator force ``|Aa u - k X0|`` exceeds Fs; sliding quasi-statically it lags the
frictionless travel by Fc / k (so a command reversal must cover a dead band of
travel 2 Fc / k before it moves); breaking away from Fs it jumps by (Fs - Fc) / k.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest
from numpy.testing import assert_allclose

from rcatool.errors import ConfigError
from rcatool.model.actuator import simulate_valve
from rcatool.model.check import check_plant, format_check
from rcatool.model.faults import CAUSE_IDS, change_bounds, get_cause
from rcatool.model.friction import (coulomb_from_dead_band, dead_band_percent, faulty_friction,
                                    friction_ratio, friction_travel, simulate_valve_friction,
                                    stick_slip_jump_percent, velocity_window)
from rcatool.model.plant import default_plant
from rcatool.model.simulate import FaultSpec, Scenario, parse_fault, simulate, simulate_chunks

PLANT = default_plant()
V1 = PLANT.valve("process")
AA, K = 0.029, 6089.0


def _valve(Fc, Fs=None):
    return dataclasses.replace(V1, coulomb_friction=Fc, static_friction=Fs)


# --------------------------------------------------------------------------- helpers

def test_dead_band_percent_and_inverse():
    v = _valve(100.0)
    # 2 Fc / k over X_full = Aa pc_max / k: 200 Fc / (Aa pc_max) = 2e4 / (0.029 * 2.4e6) %
    assert dead_band_percent(v) == pytest.approx(2e4 / (0.029 * 2.4e6), rel=1e-14)
    assert coulomb_from_dead_band(v, dead_band_percent(v)) == pytest.approx(100.0, rel=1e-14)
    assert dead_band_percent(v, dFc=-300.0) == 0.0
    assert stick_slip_jump_percent(_valve(100.0, 160.0)) == pytest.approx(
        100 * 60.0 / K / v.travel_full, rel=1e-14)
    assert velocity_window(v) == pytest.approx(1e-6 * v.travel_full)
    with pytest.raises(ConfigError, match="must be >= 0"):
        coulomb_from_dead_band(v, -1.0)


@pytest.mark.parametrize("Fc, Fs, dFc, want", [
    (100.0, 150.0, 50.0, (150.0, 225.0)),     # Fs keeps its ratio 1.5 to Fc
    (0.0, 0.0, 80.0, (80.0, 80.0)),           # frictionless valve: ratio 1
    (0.0, 50.0, 80.0, (80.0, 130.0)),         # Fc = 0: ratio 1 on top of the static friction
    (100.0, 150.0, -200.0, (0.0, 0.0)),       # a repair beyond the healthy friction floors at 0
])
def test_stiction_fault_rule(Fc, Fs, dFc, want):
    ratio = Fs / Fc if Fc > 0 else 1.0
    assert faulty_friction(Fc, Fs, ratio, dFc) == pytest.approx(want)
    assert friction_ratio(_valve(Fc, Fs)) == ratio


# --------------------------------------------------------------------------- single valve

def test_frictionless_kernel_is_bit_identical_to_the_linear_valve():
    rng = np.random.default_rng(11)
    pc = 1.2e6 * (1 + 0.1 * rng.standard_normal(3000))
    for dt in (0.01, 0.1):
        X0, F0 = simulate_valve(pc, dt, V1, x0=(5.6, 0.01))
        state = np.array([5.6, 0.01, 0.0])
        X, F, stuck = simulate_valve_friction(pc, dt, V1, state=state, substep_s=dt)
        assert np.array_equal(X, X0) and np.array_equal(F, F0) and not stuck.any()


def test_slow_ramp_stem_holds_until_the_force_exceeds_static_friction():
    v = _valve(100.0, 150.0)
    dt, rate = 0.01, 200.0                       # command ramp 200 Pa/s
    pc0 = 1.2e6
    pc = pc0 + rate * dt * np.arange(6000)
    X, _, stuck = simulate_valve_friction(pc, dt, v)
    X0 = AA * pc0 / K                            # stuck at the frictionless travel
    first = int(np.argmax(X != X0))
    # breakaway when Aa pc - k X0 > Fs: pc > pc0 + Fs / Aa, i.e. after Fs / (Aa rate) s
    t_break = 150.0 / (AA * rate)
    assert first * dt == pytest.approx(t_break, abs=2 * dt)
    assert np.all(X[:first] == X0) and stuck[:first].all()
    force = AA * pc[:first] - K * X0
    assert force.max() <= 150.0 + AA * rate * dt
    # afterwards it slides, lagging the frictionless travel by Fc / k (+ the viscous mu X' / k)
    lag = AA * pc[-1] / K - X[-1]
    assert lag == pytest.approx((100.0 + V1.mu * AA * rate / K) / K, rel=1e-3)


@pytest.mark.parametrize("Fc, Fs", [(100.0, 160.0), (300.0, 600.0), (50.0, 50.0)])
def test_stick_slip_jump(Fc, Fs):
    """From rest, a command just beyond breakaway makes the stem jump by (Fs - Fc) / k."""
    v = _valve(Fc, Fs)
    dt = 0.01
    pc0 = 1.2e6
    X0 = AA * pc0 / K
    pc = np.full(1500, pc0)
    pc[100:] = pc0 + (Fs + 0.5) / AA             # |F_a| = Fs + 0.5 N > Fs
    X, _, stuck = simulate_valve_friction(pc, dt, v)
    jump = X[-1] - X0
    # the stem creeps to its slip equilibrium with the slow pole p = -4.08 1/s and sticks when
    # its speed falls below v_eps: at most v_eps / |p| short of it (friction module doc)
    assert jump == pytest.approx((Fs + 0.5 - Fc) / K, abs=velocity_window(v) / 4.0)
    assert jump <= (Fs + 0.5 - Fc) / K
    assert stuck[-1] and not stuck[101:110].all()


def _triangle(center, amp, period, n, dt, phase):
    t = np.arange(n) * dt
    s = ((t + phase) / period) % 1.0
    return center + amp * (4 * np.abs(s - 0.5) - 1)


def _resting_widths(pc, stuck):
    """Command change [Pa] over each interval the stem rests between two slides."""
    s = stuck.astype(int)
    starts = np.nonzero(np.diff(s) == 1)[0] + 1
    ends = np.nonzero(np.diff(s) == -1)[0] + 1
    return np.array([abs(pc[e] - pc[st]) for st in starts for e in ends[ends > st][:1]])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_dead_band_from_a_triangle_sweep(seed):
    """A slow triangle command (Fs = Fc, no stick-slip): at each reversal the stem rests
    while the command covers 2 Fc / Aa, a dead band of travel 2 Fc / k; the two sliding
    branches of the hysteresis loop are 2 Fc / k (+ the viscous 2 mu X' / k) apart."""
    rng = np.random.default_rng(seed)
    Fc = float(rng.uniform(30.0, 300.0))
    v = _valve(Fc)
    band_pc = 2 * Fc / AA                        # command dead band [Pa]
    amp = band_pc * rng.uniform(1.5, 4.0)        # several amplitudes, beyond the dead band
    dt, rate = 0.1, 100.0                        # [s], [Pa/s]
    period = 4 * amp / rate
    n = int(2.2 * period / dt)
    pc = _triangle(1.2e6, amp, period, n, dt, phase=rng.uniform(0, period))
    X, _, stuck = simulate_valve_friction(pc, dt, v, substep_s=0.002)
    widths = _resting_widths(pc, stuck)
    assert widths.size >= 2
    dead_travel = AA * widths / K                # the command's travel equivalent Aa pc / k
    assert_allclose(dead_travel, 2 * Fc / K, rtol=0.005)
    assert 100 * dead_travel.mean() / v.travel_full == pytest.approx(dead_band_percent(v),
                                                                     rel=0.005)
    # hysteresis: sliding up X = Aa pc / k - (Fc + mu V) / k, down + (Fc + mu V) / k
    Xcmd = AA * pc / K
    up = ~stuck & (np.gradient(pc) > 0)
    down = ~stuck & (np.gradient(pc) < 0)
    sep = np.median(X[down] - Xcmd[down]) - np.median(X[up] - Xcmd[up])
    assert sep == pytest.approx(2 * (Fc + V1.mu * AA * rate / K) / K, rel=0.005)


def test_friction_kernel_chunked_equals_one_shot():
    v = _valve(150.0, 250.0)
    rng = np.random.default_rng(5)
    # moves around the dead band: some swallowed, some not, reversals
    pc = 1.2e6 + np.repeat(rng.normal(0, 8000.0, 200), 25)
    args = (0.1, 20, v.m, v.mu, v.k, v.Aa, 150.0, 250.0, velocity_window(v))
    whole_state = np.array([AA * 1.2e6 / K, 0.0, 1.0])
    Xw, sw = friction_travel(pc, *args, whole_state)
    state = np.array([AA * 1.2e6 / K, 0.0, 1.0])
    parts = [friction_travel(pc[a:b], *args, state) for a, b in
             ((0, 1), (1, 777), (777, 1234), (1234, 5000))]
    assert np.array_equal(np.concatenate([p[0] for p in parts]), Xw)
    assert np.array_equal(np.concatenate([p[1] for p in parts]), sw)
    assert np.array_equal(state, whole_state)
    assert 0.05 < sw.mean() < 0.95             # both sticking and sliding happened


# --------------------------------------------------------------------------- in the simulator

def test_simulator_with_friction_chunked_equals_one_shot():
    plant = PLANT.replace_valve(dataclasses.replace(PLANT.valve("utility"), coulomb_friction=80.0,
                                                    static_friction=120.0))
    sc = Scenario(duration=300.0, excitation="prbs", excitation_amp=0.02, seed=3,
                  faults=(FaultSpec("process", "stiction", 100.05, 200.0, 50.0),))
    runs = {}
    for c in (400, 1111, 5000):
        logs, truths = zip(*simulate_chunks(sc, plant, chunk_rows=c))
        runs[c] = (pd.concat(logs), pd.concat(truths))
    for c in (400, 1111):
        pd.testing.assert_frame_equal(runs[c][0], runs[5000][0], check_exact=True)
        pd.testing.assert_frame_equal(runs[c][1], runs[5000][1], check_exact=True)
    log, truth = runs[5000]
    one = simulate(sc, plant, commands=log[["pc1", "pc2"]].to_numpy())
    for col in ("X1", "X2", "Fp", "Fu", "Tp_sensor", "stuck1", "stuck2"):
        assert np.array_equal(one.truth[col].to_numpy(), truth[col].to_numpy()), col
    assert truth.stuck2.mean() > 0.3 and not truth.stuck1[truth.time < 100].any()
    assert 0.05 < truth.stuck1[truth.time > 160].mean() < 0.95


def test_stiction_fault_widens_the_dead_band_in_the_simulator():
    """A stiction fault of dFc [N] on a frictionless valve: reversals then need 2 dFc / Aa."""
    dFc = 250.0
    dt = 0.1
    amp = 2.5 * 2 * dFc / AA
    period = 4 * amp / 100.0
    n = int(2.3 * period / dt)
    pc1 = _triangle(1.2e6, amp, period, n, dt, phase=0.1 * period)
    sc = Scenario(duration=(n - 1) * dt, faults=(FaultSpec("process", "stiction", 0.0, dFc),))
    sim = simulate(sc, commands=np.column_stack([pc1, np.full(n, 1e6)]))
    widths = _resting_widths(pc1, sim.truth.stuck1.to_numpy())
    assert widths.size >= 2
    assert_allclose(AA * widths / K, 2 * dFc / K, rtol=0.01)
    assert not sim.truth.stuck2.any()


def test_frictionless_truth_has_no_stuck_columns():
    assert "stuck1" not in simulate(Scenario(duration=2.0)).truth.columns


def test_stiction_is_the_fifth_cause_with_a_scale_where_fc_is_zero():
    assert CAUSE_IDS == ("stem_friction", "pressure_drop", "pneumatic_leak", "spring_stiffness",
                         "stiction")
    c = get_cause("stiction")
    assert (c.parameter, c.unit, c.needs_moving_command) == ("Fc", "N", True)
    # the frictionless data-sheet valve: Fc = 0, so the scale is the Fc of a 1 % dead band,
    # k X_full / 200 (hand-derived: X_full = Aa pc_max / k, so Fc = Aa pc_max / 200)
    v = PLANT.valve("utility")
    lo, hi, scale = change_bounds(v)["stiction"]
    assert lo == 0.0 and scale == pytest.approx(v.Aa * v.pc_max / 200.0)
    assert hi == pytest.approx(40.0 * scale)
    w = dataclasses.replace(v, coulomb_friction=3 * scale, static_friction=4 * scale)
    lo, hi, s3 = change_bounds(w)["stiction"]
    assert (lo, s3) == (-3 * scale, 3 * scale) and hi == pytest.approx(37 * scale)
    f = parse_fault("utility:stiction:60:150:30")
    assert f.to_dict() == {"valve": "utility", "cause": "stiction", "parameter": "Fc", "unit": "N",
                           "t0_s": 60.0, "change": 150.0, "ramp_s": 30.0}
    with pytest.raises(ConfigError, match=r"did you mean 'stiction'"):
        parse_fault("utility:stictoin:60:150")


# --------------------------------------------------------------------------- plant check

def test_plant_check_reports_the_dead_band_and_swallowed_moves():
    v = dataclasses.replace(PLANT.valve("utility"), coulomb_friction=200.0, static_friction=300.0)
    plant = PLANT.replace_valve(v)
    db = 100 * 2 * 200.0 / (AA * 2.0e6)          # 0.69 % of travel
    # +-0.3 % of the nominal command asks for 2 * 0.003 * 1e6 / 2e6 = 0.3 % of travel < db
    chk = check_plant(plant, excitation_amp=0.003)
    a = chk.actuators["utility"]
    assert a["dead_band_percent"] == pytest.approx(db, rel=1e-12)
    assert a["stick_slip_jump_percent"] == pytest.approx(100 * 100.0 / (AA * 2.0e6), rel=1e-12)
    assert a["move_percent"] == pytest.approx(0.3, rel=1e-12) and a["move_reaching_stem"] == 0.0
    assert any("every such move is swallowed" in w for w in chk.warnings)
    assert chk.to_dict()["actuators"]["process"]["dead_band_percent"] == 0.0
    text = format_check(chk)
    assert "dead band 0.69 % of travel" in text and "WARNING: utility valve" in text
    # +-1 % asks for 1 % of travel: 69 % swallowed, said; +-10 %: no warning
    assert any("swallows 69%" in w for w in check_plant(plant, excitation_amp=0.01).warnings)
    assert check_plant(plant).warnings == []
    big = PLANT.replace_valve(dataclasses.replace(v, coulomb_friction=400.0, static_friction=400.0))
    assert any("exceeds the < 1 %" in w for w in check_plant(big).warnings)


def test_plant_check_separates_stiction_only_where_the_command_moves():
    """Stiction's signature (every move stops short by Fc / k, in its direction) is nothing
    under a constant command and, under PRBS moves, shares little with viscous friction or
    the flow-gain causes (measured unexplained 0.89-0.98 of it, limit 0.1)."""
    chk = check_plant(PLANT)
    for valve in ("process", "utility"):
        d = chk.distinguishability[valve]
        assert d["constant"]["visible"]["stiction"] is False
        assert d["prbs"]["visible"]["stiction"] is True
        pairs = {tuple(p["causes"]): p for p in d["prbs"]["pairs"] if "stiction" in p["causes"]}
        assert len(pairs) == 4
        assert all(p["distinguishable"] and p["unexplained"] > 0.5 for p in pairs.values())


def test_move_test_counts_only_the_moves_since_the_valve_settled():
    """What a healthy verdict rests on is the moves after the baseline or the last repair
    (``since``): earlier moves examined a valve that has since changed; and of those, the
    moves after a change's onset (the evidence of the j-th to the last move)."""
    from rcatool.diagnosis.decision import reference_change
    from rcatool.diagnosis.movetest import DEAD_ZONE_FRACTION, MoveTest
    v = default_plant().valve("process")
    mt = MoveTest(v, 0.1, np.zeros(0), 0.01, 1.0, 4, 1e-3, 0.1, 0.0,
                  stiction_step=reference_change(v, "stiction", 0.01))
    assert mt.stiction_step == pytest.approx(coulomb_from_dead_band(v, 3.0))
    assert mt.friction_shown(v.mu)[0].size == 0 and mt.stiction_evidence()[1].size == 0
    mt.spread = 2.0
    mt.examined = {900: (2e-3, 8.0), 100: (1e-3, 40.0), 1500: (3e-3, 4.0)}
    m, lam = mt.stiction_evidence(0)
    assert list(m) == [100, 900, 1500]
    assert_allclose(lam, [52.0 / 4.0, 12.0 / 4.0, 4.0 / 4.0])
    m, lam = mt.stiction_evidence(900)
    assert list(m) == [900, 1500]
    assert_allclose(lam, [12.0 / 4.0, 1.0])
    assert mt.stiction_evidence(1501)[0].size == 0
    assert mt.friction_shown(v.mu, 1501)[0].size == 0
    # the expected CUSUM increments of a doubling grow with the moves after its onset (each
    # move's signature here makes a doubling one standard deviation of its score)
    mt.spread = 1.0
    norm = mt.sigma_w / ((1.0 - DEAD_ZONE_FRACTION) * v.mu)
    mt.examined = {m: (norm, 0.0) for m in range(0, 10000, 100)}
    m, shown = mt.friction_shown(v.mu, 0)
    assert shown[0] and not shown[-1]
    assert not mt.friction_shown(v.mu, 9900)[1].any()


def test_an_alarm_keeps_only_the_moves_any_chunking_has_scored_by_then():
    """Another rule alarms at global sample g: a move counts as examined before it only
    when its whole response window (window_n samples from the move) ends by g, because a
    chunk may end right after g, and the moves after g are scored again once the alarm is
    judged. With a 3-s window at 0.1 s (30 samples) and g = 1000, the moves at 900 and 970
    stay (windows end at 930 and 1000), the ones at 971 and 1200 go."""
    from rcatool.diagnosis.movetest import MoveTest
    v = default_plant().valve("process")
    mt = MoveTest(v, 0.1, np.zeros(0), 0.01, 1.0, 4, 1e-3, 0.1, 0.0)
    assert mt.window_n == 30
    mt.examined = {m: (1e-3, 1.0) for m in (900, 970, 971, 1200)}
    mt.moves = {m: 0.5 for m in (900, 970, 971, 1200)}
    mt.forget_from(1000)
    assert sorted(mt.examined) == [900, 970] and sorted(mt.moves) == [900, 970]


@pytest.mark.parametrize("z", [0.3, 0.6, 1.0, 1.5, 2.0])
def test_friction_is_examined_only_with_the_power_the_rule_promises(z):
    """``friction_shown`` asks the expected sum of one of the move test's CUSUMs under a
    doubling to clear its decision interval by z_0.95 times its standard deviation over
    the k moves after its onset, not merely to reach it (an expected sum of h is crossed
    only about half the time). k moves each of which a doubling makes z standard
    deviations: the clipped CUSUM's increments have mean min(z, clip) - kappa and unit
    variance, the likelihood-ratio one's (d = c = z) mean z^2 / 2 and variance z^2."""
    import math
    from rcatool.diagnosis.detection import CUSUM_KAPPA, norm_isf
    from rcatool.diagnosis.movetest import DEAD_ZONE_FRACTION, MoveTest
    v = default_plant().valve("process")
    sigma_w = 0.01
    mt = MoveTest(v, 0.1, np.zeros(0), sigma_w, 1.0, 4, 1e-3, 0.1, 0.0)
    # the signature norm that makes a doubling's expected score z (module doc of movetest)
    norm = z * sigma_w / ((1.0 - DEAD_ZONE_FRACTION) * v.mu)
    n = 40
    mt.examined = {100 * k: (norm, 0.0) for k in range(n)}
    _, shown = mt.friction_shown(v.mu)
    z95 = norm_isf(0.05)
    h_clip, h_ratio = mt.hs
    for j in range(n):
        k = n - j
        clipped = k * (z - CUSUM_KAPPA) - z95 * math.sqrt(k) >= h_clip
        ratio = k * z * z / 2 - z95 * z * math.sqrt(k) >= h_ratio
        assert shown[j] == (clipped or ratio), j
    # by hand (h = 6.04 and 8.47 here, the CUSUMs at 0.9 and 0.1 of the budget): all 40
    # moves of z = 0.6 give 4.0 - 10.4 (clipped, not shown) and 7.2 - 6.2 = 1.0 (ratio,
    # not); of z = 1, 20 - 10.4 = 9.6 >= 6.04 (clipped, shown) and >= 8.47 (ratio)
    assert mt.hs == pytest.approx([6.04, 8.47], abs=0.01)
    assert shown[0] == (z >= 1.0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_move_cusums_keep_their_false_alarm_budget_and_power(seed):
    """The move test's CUSUMs over moves of unequal signal-to-noise ratio (each move's
    doubling reference d drawn over 0.1-5 standard deviations, as an operator's steps and a
    controller's small moves give), each side at half the rule's budget and each CUSUM at
    its share of that (MOVE_CUSUMS, as MoveTest sets them): healthy (scores N(0, 1)), their mean run length is at least the
    ARL0 the rule is set for (Siegmund's approximation; the likelihood-ratio one's
    minimised over d,
    :func:`rcatool.diagnosis.detection.llr_cusum_h`); under a doubling (scores N(d, 1)),
    small moves (d 0.1-1) that ``friction_shown``'s criterion calls enough for the
    likelihood-ratio CUSUM cross it at least POWER of the time (a CUSUM started at 0 is
    never below the sum)."""
    from rcatool.diagnosis.detection import (CUSUM_CLIP, CUSUM_KAPPA, POWER, llr_cusum_h,
                                             norm_isf, siegmund_h)
    from rcatool.diagnosis.movetest import MOVE_CUSUMS, move_cusum

    def fresh():
        return np.array([[0.0, 0.0, -1.0, -1.0]] * 2)

    rng = np.random.default_rng(seed)
    arl0 = 200.0
    hs = np.array([siegmund_h(CUSUM_KAPPA, 2 * arl0 / MOVE_CUSUMS["clipped"]),
                   llr_cusum_h(2 * arl0 / MOVE_CUSUMS["likelihood_ratio"])])
    runs = []
    for _ in range(300):
        st, n = fresh(), 0
        while True:
            d = rng.uniform(0.1, 5.0, 500)
            k, _ = move_cusum(rng.normal(0.0, 1.0, 500), d, np.arange(500), CUSUM_CLIP,
                              CUSUM_KAPPA, hs, st)
            if k >= 0:
                runs.append(n + k + 1)
                break
            n += 500
    assert np.mean(runs) >= 0.85 * arl0, np.mean(runs)   # 300 runs: the mean's error ~6 %
    only_ratio = np.array([np.inf, llr_cusum_h(arl0)])
    crossed, trials = 0, 400
    for _ in range(trials):
        d = rng.uniform(0.1, 1.0, 400)
        # the fewest moves that the criterion calls enough
        mean, var = np.cumsum(0.5 * d * d), np.cumsum(d * d)
        k = int(np.argmax(mean - norm_isf(1.0 - POWER) * np.sqrt(var) >= only_ratio[1])) + 1
        hit, _ = move_cusum(rng.normal(d[:k], 1.0), d[:k], np.arange(k), CUSUM_CLIP,
                            CUSUM_KAPPA, only_ratio, fresh())
        crossed += hit >= 0
    assert crossed / trials >= POWER - 0.03, crossed / trials


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_travel_does_not_depend_on_the_substep(seed):
    """A controller's small moves with reversals (a random walk of the command, 0.15 % of
    nominal per 0.1-s sample) through a 0.9 % dead band, Fs = 1.07 Fc: the stops inside a
    step are located in closed form, so 100-ms, 50-ms and 10-ms sub-steps give the 2-ms
    travel to round-off (sticking where the step left the stem instead made a 100-ms replay
    lag as if its dead band were 14 % wider)."""
    rng = np.random.default_rng(seed)
    v = PLANT.valve("utility")
    fc = coulomb_from_dead_band(v, 0.9)
    v = dataclasses.replace(v, coulomb_friction=fc, static_friction=1.07 * fc)
    pc = v.pc_nominal * (1.0 + np.cumsum(rng.normal(0.0, 0.0015, 6000)))
    X0, _, stuck0 = simulate_valve_friction(pc, 0.1, v, substep_s=0.002)
    assert 0.2 < stuck0.mean() < 0.95            # it sticks and slips, both
    for h in (0.1, 0.05, 0.01):
        X, _, _ = simulate_valve_friction(pc, 0.1, v, substep_s=h)
        assert np.abs(X - X0).max() < 1e-9 * v.travel_full, h


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_local_level_removed_before_each_move_inflates_the_scores_as_derived(seed):
    """Healthy scores of the move test are N(0, 1) on a white residual scored as it is
    (``pre_n = 0``: the tracker took the drift out). Subtracting the median of the
    ``pre_n`` samples before each move adds that median's error ``L`` to every sample of
    the window; a friction signature keeps one sign there, so ``L`` enters the score
    times ``sum(s) / ||s||`` and ``Var z = 1 + Var(L) / sigma^2 (sum s)^2 / ||s||^2``,
    with ``Var(L) ~ (pi / 2) sigma^2 / pre_n`` for a median of white Gaussian noise (the
    window's samples and the median's are disjoint, so independent). The derivation checked
    on a 4-s sensor lag (the real family's thermowells), 400 moves per seed: the
    inflation is about 4, the scatter the baseline's moves showed before the tracked
    residual was scored as it is."""
    from rcatool.diagnosis.movetest import move_scores
    from rcatool.model.actuator import characteristic_args, flow_gain, steady_travel
    from rcatool.model.friction import friction_args
    v, proc = V1, PLANT.process
    dt, window_n, pre_n, sigma, tau, gap = 0.1, 30, 10, 0.02, 4.0, 60
    rng = np.random.default_rng(seed)
    n_moves = 400
    n = gap * (n_moves + 1)
    pc = np.full(n, v.pc_nominal)
    moves = np.arange(1, n_moves + 1, dtype=np.int64) * gap
    for j, m in enumerate(moves):                          # up and down in turn
        pc[m:] = v.pc_nominal * (1.0 + (-1) ** j * rng.uniform(0.03, 0.10))
    X = np.zeros((n, 2))
    X[:, 0] = steady_travel(np.r_[pc[0], pc[:-1]], v)       # at rest before each move
    T0 = np.full(n, 50.0)
    To, Tin = np.full(n, 30.0), np.full(n, proc.Tpi)
    X_full, code, R = characteristic_args(v)
    Fc, Fs, v_eps = friction_args(v)

    def scores(e_T, pre):
        return move_scores(moves, pc, X, T0, T0, To, Tin, e_T, v.m, v.mu, v.k, v.Aa,
                           flow_gain(v), v.dP, X_full, code, R, Fc, Fs, v_eps, dt, 1, False,
                           proc.Vp, proc.a, tau, np.zeros(0), window_n, pre, 0.05 * v.mu,
                           sigma, 0.0)

    z_one = scores(np.ones(n), 0)[0]                       # sum(s) = z sigma ||s||
    share = (z_one * sigma) ** 2                           # (sum s)^2 / ||s||^2
    assert np.all(np.isfinite(share)) and share.mean() > 0.5 * window_n   # one sign
    e = rng.normal(0.0, sigma, n)
    z0 = scores(e, 0)[0]
    z10 = scores(e, pre_n)[0]
    assert np.std(z0) == pytest.approx(1.0, abs=0.12)
    # the medians' own variance, ~(pi / 2) sigma^2 / pre_n (1.38 / pre_n at pre_n = 10)
    var_L = np.var([np.median(e[m - pre_n:m]) for m in moves])
    assert var_L / sigma ** 2 == pytest.approx(1.38 / pre_n, rel=0.3)
    want = 1.0 + var_L / sigma ** 2 * share.mean()
    assert np.var(z10) == pytest.approx(want, rel=0.15)
