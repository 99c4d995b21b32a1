"""Move-by-move test for stem friction (the cause that shows only when the command moves).

A change of friction mu leaves the steady state alone and only slows or
speeds the valve's response to command changes (model notes sec. 3), so
persistent-shift detectors see little of it. This rule looks where the
evidence is: after every command move m it takes the output-error residual
``e_T`` (measured reading minus the replay, [K]) over the next ``window_s``
seconds and its linearised friction signature ``s_m`` (the replayed
reading's sensitivity to mu, [K per N s/m], from the valve state at the
move), both whitened with the baseline AR model, and forms the matched
filter score

    z_m = <w(e_T), w(s_m)> / (sigma_w ||w(s_m)||)     ~ N(0, 1) when healthy,

the standardised least-squares estimate of a friction change from that move
alone. Slow drift must not count: where the chain's tracker has taken it out of
``e_T`` (the unlogged inlets' tracker, or the level tracker when they are logged), the
residual is scored as it is; where it has not (the ``trend`` drift model), its level
over the second before the move is removed first (:attr:`MoveTest.tracked`). Two
two-sided CUSUMs over the moves accumulate the evidence of successive moves, and either
alarms (MOVE_CUSUMS: they share the rule's false-alarm budget):

* the **clipped** one, ``g = max(0, g + min(x_m, clip) - kappa)`` per sign, tuned to moves
  that each show a change by about a standard deviation, whatever its size;
* the **likelihood-ratio** one, tuned to a doubling of friction (or its loss): with
  ``d_m`` what a doubling would make move m's score (``||w(s_m)|| mu / sigma_w``, after
  the dead zone), ``g = max(0, g + d_m x_m - d_m^2 / 2)`` (Page's CUSUM for observations
  of unequal signal-to-noise ratio; Basseville & Nikiforov 1993, sec. 2.2): a move weighs
  as much as it shows, so a controller's many small moves add up where the clipped one
  takes nothing from a move showing less than kappa.

``x_m`` is the move's score beyond the model's accuracy (:func:`beyond_model_accuracy`).
The intervals come from Siegmund's approximation for each CUSUM's part of the rule's
share of the false-alarm budget (the likelihood-ratio one whatever the moves' ratios,
:func:`rcatool.diagnosis.detection.llr_cusum_h`), counting at most one test per window
(the most moves an hour can hold). The alarm time is the end of
the window of the move that crossed (the data were complete then). When the
healthy baseline holds enough moves, their scores calibrate the rule's centre
and spread. The test runs move by move as data arrive (:class:`MoveTest`),
so any chunking of the record gives the same moves, scores and alarm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from rcatool.diagnosis.detection import (CUSUM_CLIP, CUSUM_KAPPA, POWER, Alarm, llr_cusum_h,
                                         norm_isf, siegmund_h)
from rcatool.jit import njit
from rcatool.model.actuator import MOVE_FRACTION, characteristic_args, flow_gain
from rcatool.model.friction import friction_args
from rcatool.model.plant import ValveParams
from rcatool.model.replay import replay_temperature
from rcatool.signal.noise import robust_spread, whitened

__all__ = ["MoveTest", "MoveArrays", "move_scores", "command_moves", "beyond_model_accuracy",
           "move_cusum", "WINDOW_S", "MOVE_CUSUMS"]

#: Length of the response window after each move [s] (the valve settles in ~1 s,
#: the process follows within ~1-2 s).
WINDOW_S = 3.0
#: The residual's local level is its median over this long before a move [s] ...
PRE_S = 1.0
#: ... and over at least this many samples (a statistic: the median of n samples has a
#: standard error of ~1.25 sigma / sqrt(n), 0.4 sigma at 10, which every score inherits).
PRE_MIN_N = 10
#: A response window holds at least the move's sample and the next (at 5-10 s sampling
#: the whole response lies within them).
MIN_WINDOW_N = 2
#: Baseline moves needed to calibrate the per-move scores.
MIN_BASELINE_MOVES = 5
#: Per-move friction estimates within this fraction of the nominal friction are
#: model accuracy, not evidence (half the smallest friction change the decision
#: rule calls material).
DEAD_ZONE_FRACTION = 0.05
#: Friction step of the linearised signature, as a fraction of nominal mu.
SIGNATURE_STEP = 0.05
#: The CUSUMs the move test runs over the same scores (module doc) and the share of the
#: rule's false-alarm budget each takes. The budget goes where the interval binds: the
#: clipped CUSUM decides on a few operator steps (each adds at most clip - kappa = 3.5),
#: so its interval sets how many steps a fault needs; the likelihood-ratio one decides on
#: a controller's many small moves, whose expected sum grows by hundreds an hour, so the
#: ~2.3 its interval gains at a tenth of the share costs seconds of them (the clipped
#: one's gains 0.1 at nine tenths).
MOVE_CUSUMS = {"clipped": 0.9, "likelihood_ratio": 0.1}
#: Moves scored per call of :func:`move_scores`: the engine's kept rows are views of one
#: block except where a stretch straddles two, which is then copied; small groups keep
#: those copies short.
MOVE_GROUP = 64


def beyond_model_accuracy(z: np.ndarray, norms: np.ndarray, sigma_w: float,
                          dead: float) -> np.ndarray:
    """Scores with a dead zone of ``dead`` [N s/m] on the per-move friction estimate.

    ``z_m sigma_w / ||w(s_m)||`` is move m's least-squares friction change
    [N s/m]; a calibrated model's small misfit at every move (a sensor lag or
    heat-transfer coefficient known to a percent) gives a steady bias of a few
    percent of the nominal friction, which the standardised score of a large,
    clean move makes many sigma. Shrinking each estimate towards zero by
    ``dead`` (soft threshold) before re-standardising keeps that bias out of
    the CUSUM, while a material fault still adds at least half its evidence.
    """
    scale = np.where(norms > 0, sigma_w / norms, np.nan)      # [N s/m] per unit z
    est = z * scale
    shrunk = np.sign(est) * np.maximum(0.0, np.abs(est) - dead)
    return np.where(np.isfinite(z), shrunk / scale, np.nan)


def command_moves(pc: np.ndarray, nominal: float, last: int, first: int = 1,
                  spacing: int = 1) -> np.ndarray:
    """Indices i >= ``first`` of ``pc`` where it changes by > MOVE_FRACTION of nominal,
    successive moves closer than ``spacing`` samples merged into the first (``last`` is
    the index of the move accepted before this stretch, or -spacing)."""
    return _command_moves(np.ascontiguousarray(pc, dtype=float),
                          MOVE_FRACTION * abs(nominal), int(last), max(int(first), 1),
                          int(spacing))


@njit(cache=True)
def _command_moves(pc, step, last, first, spacing):
    """:func:`command_moves` in one pass: ``|pc[i] - pc[i-1]| > step`` for i >= first,
    a move kept when at least ``spacing`` samples after the last one kept."""
    out = np.empty(max(0, pc.shape[0] - first), dtype=np.int64)
    n = 0
    for i in range(first, pc.shape[0]):
        if abs(pc[i] - pc[i - 1]) > step and i - last >= spacing:
            out[n] = i
            n += 1
            last = i
    return out[:n]


@njit(cache=True)
def move_cusum(x, d, moves, clip, kappa, h, st):
    """The move test's two two-sided CUSUMs over per-move scores ``x`` (module doc),
    resumable: the clipped one (``clip``, ``kappa``, interval ``h[0]``) and the
    likelihood-ratio one for the reference change that would make the scores ``d``
    (interval ``h[1]``).

    ``st`` (2, 4) = per CUSUM [g+, g-, first move of the current g+ run, of the g- run
    (-1: none)], updated in place; moves whose score or reference is not finite are
    skipped. Returns (position in ``x`` of the first score that takes a CUSUM above its
    interval, which CUSUM) with the state left just after it, or (-1, -1).
    """
    for k in range(x.shape[0]):
        xx, dd = x[k], d[k]
        if not (math.isfinite(xx) and math.isfinite(dd)):
            continue
        xc = max(-clip, min(clip, xx))
        half = 0.5 * dd * dd
        up = (xc - kappa, dd * xx - half)
        down = (-xc - kappa, -dd * xx - half)
        for c in range(2):
            gp = max(0.0, st[c, 0] + up[c])
            gm = max(0.0, st[c, 1] + down[c])
            if gp == 0.0:
                st[c, 2] = -1.0
            elif st[c, 2] < 0:
                st[c, 2] = moves[k]
            if gm == 0.0:
                st[c, 3] = -1.0
            elif st[c, 3] < 0:
                st[c, 3] = moves[k]
            st[c, 0], st[c, 1] = gp, gm
        for c in range(2):
            if st[c, 0] > h[c] or st[c, 1] > h[c]:
                return k, c
    return -1, -1


@dataclass(frozen=True)
class MoveArrays:
    """What the scores of a stretch of moves need, over rows [a, b) of the record.

    ``pc`` command [Pa], ``X`` (n, 2) observer valve states, ``T0`` and ``Tm0`` the
    own fluid's (lag-inverted) temperature and reading [degC], ``To`` the other
    fluid's temperature input [degC], ``Tin`` the inlet temperature [degC], ``e_T``
    the output-error residual as the test judges it [K]; ``a`` the global index of
    the first row. A move's friction signature hardly depends on the initial fluid
    state, and both its replays share the other fluid's input, so the engine's
    causal estimates serve.
    """

    a: int
    pc: np.ndarray
    X: np.ndarray
    T0: np.ndarray
    Tm0: np.ndarray
    To: np.ndarray
    Tin: np.ndarray
    e_T: np.ndarray


@njit(cache=True)
def move_scores(moves, pc, X, T0, Tm0, To, Tin, e_T, m_, mu, k, Aa, c0, dP, X_full, code, R,
                Fc, Fs, v_eps, dt, nsub, ramp, V, a_hx, tau, phi, window_n, pre_n, dmu, sigma_w,
                dFc):
    """(z, ||w(s)||, lambda_Fc) of each move (row indices ``moves`` of the arrays; module doc).

    Per move m: the valve + fluid replayed over [m, m + window_n) from the observer's
    state at m, nominal and with friction + ``dmu``
    (:func:`rcatool.model.replay.replay_temperature`, with the valve's characteristic
    ``X_full, code, R`` and dry friction ``Fc, Fs, v_eps``; a valve with dry friction
    starts stuck when the observer's rate is below ``v_eps``,
    :func:`rcatool.model.friction.initially_stuck`; the command held or, with ``ramp``, going
    in a straight line between samples), the other fluid's rate by
    central differences; the signature and the residual (minus its median over the
    ``pre_n`` samples before the move, PRE_S; none when ``pre_n`` is 0) AR-whitened with
    ``phi``. NaN where a move cannot be scored.

    ``lambda_Fc`` is the move's evidence for a stiction change ``dFc`` [N] present from the
    move on, ``||w(T(Fc + dFc) - T(Fc))||^2 / sigma_w^2`` [-] (the replay with Karnopp
    friction raised by ``dFc``, kernel cause 4): dry friction is not smooth (a move inside
    the dead band does not move the stem at all), so the change itself is replayed rather
    than linearised. 0 when ``dFc`` is 0.
    """
    nm = moves.shape[0]
    p = phi.shape[0]
    n = pc.shape[0]
    zs = np.full(nm, np.nan)
    norms = np.full(nm, np.nan)
    evs = np.zeros(nm)
    for j in range(nm):
        m = moves[j]
        b = m + window_n
        if b > n or m - p < 0 or not (np.isfinite(X[m, 0]) and np.isfinite(X[m, 1])):
            continue
        dTo = np.empty(window_n)
        for i in range(window_n):
            r = m + i
            lo = r - 1 if r > 0 else r
            hi = r + 1 if r + 1 < n else r
            dTo[i] = (To[hi] - To[lo]) / ((hi - lo) * dt) if hi > lo else 0.0
        seg_pc = np.ascontiguousarray(pc[m:b])
        seg_To = np.ascontiguousarray(To[m:b])
        seg_in = np.ascontiguousarray(Tin[m:b])
        st0 = Fs > 0.0 and abs(X[m, 1]) < v_eps
        _, _, Tr0, _, _, _ = replay_temperature(0, m_, mu, k, Aa, c0, dP, X_full, code, R, Fc,
                                                Fs, v_eps, dt, nsub, seg_pc, ramp, X[m, 0],
                                                X[m, 1], st0, 0.0, 0, 0.0, T0[m], Tm0[m],
                                                seg_To, dTo, seg_in, V, a_hx, tau)
        _, _, Tr1, _, _, _ = replay_temperature(0, m_, mu, k, Aa, c0, dP, X_full, code, R, Fc,
                                                Fs, v_eps, dt, nsub, seg_pc, ramp, X[m, 0],
                                                X[m, 1], st0, dmu, 0, 0.0, T0[m], Tm0[m],
                                                seg_To, dTo, seg_in, V, a_hx, tau)
        sig = np.zeros(p + window_n)
        for i in range(window_n):
            sig[p + i] = (Tr1[i] - Tr0[i]) / dmu
        if dFc > 0.0:
            _, _, Tr4, _, _, _ = replay_temperature(4, m_, mu, k, Aa, c0, dP, X_full, code, R,
                                                    Fc, Fs, v_eps, dt, nsub, seg_pc, ramp,
                                                    X[m, 0], X[m, 1], st0, dFc, 0, 0.0, T0[m],
                                                    Tm0[m], seg_To, dTo, seg_in, V, a_hx, tau)
            sf = np.zeros(p + window_n)
            for i in range(window_n):
                sf[p + i] = Tr4[i] - Tr0[i]
            wf, okf = whitened(sf, phi)
            ef = 0.0
            for i in range(p + window_n):
                if okf[i]:
                    ef += wf[i] * wf[i]
            evs[j] = ef / (sigma_w * sigma_w)
        pre = e_T[max(0, m - pre_n):m]
        fin = pre[np.isfinite(pre)]
        level = np.median(fin) if fin.size > 0 else 0.0
        ws, oks = whitened(sig, phi)
        we, oke = whitened(np.ascontiguousarray(e_T[m - p:b]) - level, phi)
        ss = 0.0
        se = 0.0
        cnt = 0
        for i in range(p + window_n):
            if oks[i] and oke[i]:
                ss += ws[i] * ws[i]
                se += we[i] * ws[i]
                cnt += 1
        if ss <= 0.0 or cnt < window_n // 2:
            continue
        nrm = np.sqrt(ss)
        zs[j] = se / (sigma_w * nrm)
        norms[j] = nrm
    return zs, norms, evs


@dataclass
class MoveTest:
    """The friction move test of one valve, fed sample ranges as the record arrives.

    ``window(a, b)`` returns the :class:`MoveArrays` of global rows [a, b) (the
    engine reads them from its history). Call :meth:`calibrate` with the
    baseline's moves once, then :meth:`scan` on each new stretch. Every move scored
    after the baseline is kept in ``examined`` with what it could show of the two causes
    that only moves reveal (:meth:`friction_shown`, :meth:`stiction_evidence`).
    """

    valve: ValveParams
    dt: float
    phi: np.ndarray
    sigma_w: float
    rate_per_h: float
    nsub: int           # integration sub-steps per sample of the replays
    V: float            # fluid volume [m^3]
    a_hx: float         # heat-exchange rate of the fluid [1/s]
    tau: float          # sensor lag [s]
    stiction_step: float = 0.0  # the stiction change [N] whose evidence each move records
    ramp: bool = False  # the replays' commands go in a straight line between samples
    #: ``e_T`` has had its drift taken out by the chain's tracker (inlet or level), so no
    #: local level is removed before a move. Removing it again only adds that estimate's
    #: error: a friction signature keeps one sign over the window, so the error of a median
    #: over PRE_S enters the score multiplied by ``sum(w(s)) / ||w(s)||`` (measured: on 1-5 s
    #: sensor lags it made the baseline's scores scatter 1.7-2.5 times the noise model; 1.0
    #: without it).
    tracked: bool = False
    window_s: float = WINDOW_S
    center: float = 0.0
    spread: float = 1.0
    moves: dict = field(default_factory=dict)     # global move index -> its score
    keep_scores: bool = True                        # record every move's score in ``moves``
    # global index -> (||w(s_m)||, lambda_Fc) of every distinct move scored after the baseline
    examined: dict = field(default_factory=dict)
    hs: np.ndarray = field(init=False)
    window_n: int = field(init=False)
    pre_n: int = field(init=False)

    def __post_init__(self):
        self.window_n = max(MIN_WINDOW_N, int(round(self.window_s / self.dt)))
        self.pre_n = 0 if self.tracked else max(PRE_MIN_N, int(round(PRE_S / self.dt)))
        # one test per window at most: the largest number of moves an hour can hold
        arl0 = (3600.0 / (self.window_n * self.dt)) / (self.rate_per_h / 2.0)
        #: the intervals of the clipped and the likelihood-ratio CUSUM, each at its share
        #: of the rule's false-alarm rate (MOVE_CUSUMS)
        self.hs = np.array([siegmund_h(CUSUM_KAPPA, arl0 / MOVE_CUSUMS["clipped"]),
                            llr_cusum_h(arl0 / MOVE_CUSUMS["likelihood_ratio"])])
        self.baseline_stop = 0
        self.reset(0)

    def reset(self, at: int) -> None:
        """Restart the CUSUMs and the move search at global sample ``at``."""
        # per CUSUM of MOVE_CUSUMS: g+, g-, the first move of the g+ and the g- run (-1: none)
        self.st = np.array([[0.0, 0.0, -1.0, -1.0]] * len(MOVE_CUSUMS))
        self.next = at
        self.last = at - self.window_n

    def _scores(self, pc: np.ndarray, g0: int, hi: int, window: Callable) -> tuple:
        """Scores of the moves in [self.next, hi - window) (``pc`` from global g0 to hi;
        ``window(a, b)`` gives the :class:`MoveArrays` of global rows [a, b)): the moves'
        global indices, their scores z, signature norms ||w(s)|| and stiction evidence
        lambda_Fc (four arrays, :func:`move_scores`)."""
        none = (np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0), np.zeros(0))
        first = max(self.next, g0 + 1, len(self.phi) + 1)
        stop = hi - self.window_n
        if stop <= first:
            return none
        rel = command_moves(pc[first - 1 - g0:stop - g0], self.valve.pc_nominal,
                            self.last - (first - 1), 1, self.window_n) + first - 1
        self.next = stop
        if not rel.size:
            return none
        self.last = int(rel[-1])
        v = self.valve
        X_full, code, R = characteristic_args(v)
        Fc, Fs, v_eps = friction_args(v)
        zs, norms, evs = np.empty(rel.size), np.empty(rel.size), np.empty(rel.size)
        # a move's score reads only the rows around it, so the moves are scored in groups,
        # each over the rows its group spans (the same numbers as one call over them all)
        for s0 in range(0, rel.size, MOVE_GROUP):
            grp = rel[s0:s0 + MOVE_GROUP]
            # the rows a move's score reads before it: the whitening's lags, the local level's
            # samples and one for the other fluid's central-difference rate at the move
            arr = window(max(g0, int(grp[0]) - len(self.phi) - max(self.pre_n, 1)),
                         int(grp[-1]) + self.window_n + 2)
            sl = slice(s0, s0 + grp.size)
            zs[sl], norms[sl], evs[sl] = move_scores(
                np.ascontiguousarray(grp - arr.a, dtype=np.int64), arr.pc, arr.X, arr.T0,
                arr.Tm0, arr.To, arr.Tin, arr.e_T, v.m, v.mu, v.k, v.Aa, flow_gain(v), v.dP,
                X_full, code, R, Fc, Fs, v_eps, self.dt, self.nsub, self.ramp, self.V, self.a_hx,
                self.tau, self.phi, self.window_n, self.pre_n, SIGNATURE_STEP * v.mu,
                self.sigma_w, self.stiction_step)
        return rel, zs, norms, evs

    def calibrate(self, pc: np.ndarray, g0: int, stop: int, window: Callable) -> None:
        """Score the baseline's moves up to global sample ``stop`` and, when there are at
        least MIN_BASELINE_MOVES, set the scores' centre and spread from them (a
        systematic per-move misfit of the model is then not taken for friction)."""
        self.baseline_stop = stop
        scored = self._scores(pc, g0, stop, window)
        base = scored[1][np.isfinite(scored[1])]
        if base.size >= MIN_BASELINE_MOVES:
            center = float(np.median(base))
            spread = max(1.0, robust_spread(base))
            # remove the centre only when it is clearly there: a noisy centre
            # estimate would shift every later score by the same error
            if abs(center) < 2.0 * 1.25 * spread / np.sqrt(base.size):
                center = 0.0
            self.center, self.spread = center, spread
        self._pending = scored

    def forget_from(self, g: int) -> None:
        """Drop the scores of the moves whose response windows end after global sample
        ``g``, where another rule alarmed. The record of a stretch that an alarm ends
        holds only what any chunking of the record has scored by then: a move after the
        alarm is scored again once the alarm is judged (under the model that judgement
        leaves), or not at all when the detectors re-arm past it."""
        last = g - self.window_n
        for rec in (self.examined, self.moves):
            # the moves are recorded in time order (a scan starts where the last one, or the
            # re-arm, left off), so the ones to drop are the newest
            late = []
            for m in reversed(rec):
                if m <= last:
                    break
                late.append(m)
            for m in late:
                del rec[m]

    def examined_since(self, since: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(samples, ||w(s_m)||, lambda_Fc) of the moves scored after the baseline from global
        sample ``since`` on, in time order."""
        items = sorted((m, v) for m, v in self.examined.items() if m >= since)
        return (np.array([m for m, _ in items], dtype=np.int64),
                np.array([v[0] for _, v in items], dtype=float),
                np.array([v[1] for _, v in items], dtype=float))

    def shown_by(self, norms: np.ndarray, change: float) -> np.ndarray:
        """What a friction change ``change`` [N s/m] makes each move's score beyond the
        model's accuracy, in its own standard deviations (moves of signature norms
        ``norms``): the change spread-normalised, less the dead zone (as
        :func:`beyond_model_accuracy` treats the score), times ``||w(s_m)|| / sigma_w``; the
        CUSUM's reference ``d_m`` for ``change`` = mu, a doubling."""
        dead = DEAD_ZONE_FRACTION * self.valve.mu
        return max(abs(change) / self.spread - dead, 0.0) * norms / self.sigma_w

    def friction_shown(self, change: float, since: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """(samples, shown) of the moves scored after the baseline from global sample
        ``since`` on: ``shown[j]`` says whether the moves from the j-th to the last could show
        a friction change ``change`` [N s/m] that began just before the j-th, with
        probability POWER by one of the CUSUMs: the expected sum of its increments over those
        moves must reach its interval with the margin their noise needs, ``sum(E incr) -
        z_POWER sd(sum) >= h`` (an expected sum of just ``h`` is crossed half the time; a
        CUSUM started at 0 is never below the sum). With ``c_m`` the change's
        :meth:`shown_by` and ``d_m`` the doubling's, the clipped CUSUM's increments have
        mean ``min(c_m, clip) - kappa`` and unit variance, the likelihood-ratio one's mean
        ``d_m c_m - d_m^2 / 2`` and variance ``d_m^2``. A change begun later than the last
        ``shown`` move has too few moves behind it to be seen: its onset was not
        examined."""
        m, norms, _ = self.examined_since(since)
        if not m.size:
            return m, np.zeros(0, dtype=bool)
        d = self.shown_by(norms, self.valve.mu)
        c = self.shown_by(norms, change)
        z95 = norm_isf(1.0 - POWER)

        def suffix(v):
            return np.cumsum(v[::-1])[::-1]
        clipped = (suffix(np.minimum(c, CUSUM_CLIP) - CUSUM_KAPPA)
                   - z95 * np.sqrt(np.arange(m.size, 0, -1)) >= self.hs[0])
        ratio = suffix(d * c - 0.5 * d * d) - z95 * np.sqrt(suffix(d * d)) >= self.hs[1]
        return m, clipped | ratio

    def stiction_evidence(self, since: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """(samples, lam) of the moves scored after the baseline from global sample ``since``
        on: ``lam[j]`` is the expected evidence [-] the responses to the j-th to the last
        move hold for the stiction change ``stiction_step`` begun just before the j-th (the
        noncentrality of its chi-square(1) test, summed over those moves; the spread the
        baseline's scores showed beyond the noise model inflates the variance)."""
        m, _, evs = self.examined_since(since)
        return m, np.cumsum(evs[::-1])[::-1] / self.spread ** 2

    def scan(self, pc: np.ndarray, g0: int, hi: int, window: Callable) -> Alarm | None:
        """Score the new moves whose windows end by global sample ``hi`` and run the
        CUSUMs over them; the first alarm (its threshold the crossing CUSUM's), or None."""
        ms, zs, nrms, evs = self._scores(pc, g0, hi, window)
        pending = getattr(self, "_pending", None)
        if pending is not None and pending[0].size:
            ms, zs, nrms, evs = (np.concatenate([p, q])
                                 for p, q in zip(pending, (ms, zs, nrms, evs)))
        self._pending = None
        if not ms.size:
            return None
        dead = DEAD_ZONE_FRACTION * self.valve.mu
        with np.errstate(invalid="ignore", divide="ignore"):
            shrunk = beyond_model_accuracy((zs - self.center) / self.spread, nrms,
                                           self.sigma_w, dead)
        k, c = move_cusum(shrunk, self.shown_by(nrms, self.valve.mu), ms, CUSUM_CLIP,
                          CUSUM_KAPPA, self.hs, self.st)
        # the moves up to the alarm are judged; those after it are scored again after the
        # re-arm
        end = ms.size if k < 0 else k + 1
        if self.keep_scores:
            self.moves.update(zip(ms[:end].tolist(), shrunk[:end].tolist()))
        new = (np.isfinite(nrms[:end]) & (nrms[:end] > 0)) & (ms[:end] >= self.baseline_stop)
        for m, nrm, ev in zip(ms[:end][new].tolist(), nrms[:end][new].tolist(),
                              evs[:end][new].tolist()):
            self.examined[m] = (nrm, ev)      # the latest model's score: a re-arm re-scores
        if k < 0:
            return None
        m = int(ms[k])
        gp, _, zp, zm = self.st[c]
        onset = int(zp if gp > self.hs[c] else zm)
        end_i = m + self.window_n - 1
        self.next = min(self.next, m + 1)
        self.last = m
        return Alarm(index=end_i, alarm_index=end_i, rule="move_test",
                     threshold=float(self.hs[c]), unit="-",
                     onset_index=onset if onset >= 0 else m)
