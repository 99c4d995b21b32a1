"""Move-by-move test for stem friction (the cause that shows only when the command moves).

A change of friction mu leaves the steady state alone and only slows or
speeds the valve's response to command changes (model notes §3), so
persistent-shift detectors see little of it. This rule looks where the
evidence is: after every command move m it takes the output-error residual
``e_T`` (measured reading minus the nominal replay, [K]) over the next
``window_s`` seconds and its linearised friction signature ``s_m`` (the
replayed reading's sensitivity to mu, [K per N s/m], from the valve state at
the move), both whitened with the baseline AR model, and forms the matched
filter score

    z_m = <w(e_T), w(s_m)> / (sigma_w ||w(s_m)||)     ~ N(0, 1) when healthy,

the standardised least-squares estimate of a friction change from that move
alone (the residual's level over the second before the move is removed first,
so slow drift does not count). A two-sided CUSUM over the moves (``g = max(0, g + |z| - kappa)`` per
sign) accumulates the evidence of successive moves; its decision interval
comes from Siegmund's approximation for the rule's share of the false-alarm
budget, counting one test per move. The alarm time is the end of the window
of the move that crossed (the data were complete then). When the healthy
baseline holds enough moves, their scores calibrate the rule's centre and
spread.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rcatool.diagnosis.detection import CUSUM_CLIP, CUSUM_KAPPA, siegmund_h
from rcatool.diagnosis.fits import FluidContext
from rcatool.signal.noise import whitened
from rcatool.model.plant import ValveParams

__all__ = ["MoveTest", "move_test", "command_moves", "WINDOW_S"]

#: Length of the response window after each move [s] (the valve settles in ~1 s,
#: the process follows within ~1-2 s).
WINDOW_S = 3.0
#: Samples before a move whose median is the residual's local level.
PRE_N = 10
#: Baseline moves needed to calibrate the per-move scores.
MIN_BASELINE_MOVES = 12
#: A command change larger than this fraction of the nominal command is a move.
MOVE_FRACTION = 1e-3
#: Per-move friction estimates within this fraction of the nominal friction are
#: model accuracy, not evidence (half the pipeline's smallest confirmed change,
#: ``MIN_FRICTION_FRACTION``).
DEAD_ZONE_FRACTION = 0.05


def _beyond_model_accuracy(z: np.ndarray, norms: np.ndarray, sigma_w: float,
                           dead: float) -> np.ndarray:
    """Scores with a dead zone of ``dead`` [N s/m] on the per-move friction estimate.

    ``z_m sigma_w / ||w(s_m)||`` is move m's least-squares friction change
    [N s/m]; a calibrated model's small misfit at every move (a sensor lag or
    heat-transfer coefficient known to a percent) gives a steady bias of a few
    percent of the nominal friction, which the standardised score of a large,
    clean move makes many sigma. Shrinking each estimate towards zero by
    ``dead`` (soft threshold) before re-standardising keeps that bias out of
    the CUSUM, while a fault of the size the pipeline confirms (at least twice
    ``dead``) still adds at least half its evidence.
    """
    scale = np.where(norms > 0, sigma_w / norms, np.nan)      # [N s/m] per unit z
    est = z * scale
    shrunk = np.sign(est) * np.maximum(0.0, np.abs(est) - dead)
    return np.where(np.isfinite(z), shrunk / scale, np.nan)


@dataclass(frozen=True)
class MoveTest:
    """Outcome of :func:`move_test` for one valve."""

    moves: np.ndarray        # sample indices of the command moves tested
    z: np.ndarray            # matched-filter score per move [-]
    h: float                 # decision interval [-]
    alarm_index: int | None  # sample at which the rule fired
    alarm_move: int | None   # index of the move that crossed
    onset_index: int | None = None  # first move of the alarm run (the CUSUM's onset estimate)


def command_moves(pc: np.ndarray, nominal: float, begin: int, end: int,
                  spacing: int = 1) -> np.ndarray:
    """Sample indices in [begin, end) where the command changes by > MOVE_FRACTION of nominal.

    Successive moves closer than ``spacing`` samples are merged into the first
    (a continuously moving command is tested once per window, so the tests
    do not overlap and stay independent).
    """
    d = np.abs(np.diff(pc[begin - 1:end])) if begin > 0 else np.abs(np.diff(pc[:end]))
    idx = np.flatnonzero(d > MOVE_FRACTION * abs(nominal)) + (begin if begin > 0 else 1)
    keep = []
    last = -spacing
    for i in idx:
        if i - last >= spacing:
            keep.append(i)
            last = i
    return np.asarray(keep, dtype=np.int64)


def move_test(valve: ValveParams, pc: np.ndarray, ctx: FluidContext, X: np.ndarray,
              e_T: np.ndarray, phi: np.ndarray, sigma_w: float, begin: int, end: int,
              dt: float, rate_per_h: float, *, window_s: float = WINDOW_S,
              baseline_stop: int | None = None) -> MoveTest:
    """Run the friction move test over samples [begin, end) (see module doc).

    Parameters
    ----------
    valve : ValveParams
    pc : ndarray
        Command [Pa].
    ctx : FluidContext
        Output-error context of this valve's fluid.
    X : ndarray (n, 2)
        Valve state estimates (detection observer) at each sample.
    e_T : ndarray
        Output-error residual [K] (NaN where not usable).
    phi, sigma_w : ndarray, float
        Whitening AR coefficients and whitened std [K] from the baseline.
    begin, end : int
        Sample range to test.
    baseline_stop : int, optional
        End of the healthy baseline: when it holds at least MIN_BASELINE_MOVES
        moves, their scores calibrate the rule (median removed, spread scaled
        up to at least 1), so a systematic per-move misfit of the nominal model
        (e.g. an estimator's lag at steps, a sensor lag known only roughly) is
        not taken for friction.
    dt : float
        Sample period [s].
    rate_per_h : float
        This rule's false alarms per hour of log [1/h].
    """
    W = max(3, int(round(window_s / dt)))
    p = len(phi)
    moves = command_moves(pc, valve.pc_nominal, max(begin, p + 1), end - W, spacing=W)
    zs = np.full(moves.size, np.nan)
    norms = np.full(moves.size, np.nan)     # ||w(s_m)|| [K per N s/m]
    dmu = 0.05 * valve.mu
    for j, m in enumerate(moves):
        a, b = m - p, m + W
        x0 = X[m]
        if not np.all(np.isfinite(x0)):
            continue
        _, _, T0 = ctx.replay(valve, pc, x0, m, b)
        _, _, T1 = ctx.replay(valve, pc, x0, m, b, 0, dmu, 0, 0.0)
        s = np.concatenate([np.zeros(p), (T1 - T0) / dmu])
        ws, oks = whitened(s, phi)
        # the level just before the move: slow drift is an offset here, not friction
        pre = e_T[max(0, m - PRE_N):m]
        level = float(np.nanmedian(pre)) if np.isfinite(pre).any() else 0.0
        we, oke = whitened(np.ascontiguousarray(e_T[a:b] - level), phi)
        ok = oks & oke
        nrm = math.sqrt(float(ws[ok] @ ws[ok]))
        if nrm <= 0 or ok.sum() < W // 2:
            continue
        zs[j] = float(we[ok] @ ws[ok]) / (sigma_w * nrm)
        norms[j] = nrm
    if baseline_stop is not None:
        base = zs[(moves < baseline_stop) & np.isfinite(zs)]
        if base.size >= MIN_BASELINE_MOVES:
            center = float(np.median(base))
            spread = max(1.0, 1.4826 * float(np.median(np.abs(base - center))))
            # remove the centre only when it is clearly there: a noisy centre
            # estimate would shift every later score by the same error
            if abs(center) < 2.0 * 1.25 * spread / np.sqrt(base.size):
                center = 0.0
            zs = (zs - center) / spread
    zs = _beyond_model_accuracy(zs, norms, sigma_w, DEAD_ZONE_FRACTION * valve.mu)
    duration_h = max((end - begin) * dt / 3600.0, 1e-9)
    moves_per_h = max(moves.size / duration_h, 1.0)
    h = siegmund_h(CUSUM_KAPPA, moves_per_h / (rate_per_h / 2.0))
    gp = gm = 0.0
    zp = zm = 0
    for j, z in enumerate(zs):
        if not math.isfinite(z):
            continue
        z = max(-CUSUM_CLIP, min(CUSUM_CLIP, z))
        gp = max(0.0, gp + z - CUSUM_KAPPA)
        gm = max(0.0, gm - z - CUSUM_KAPPA)
        zp = j + 1 if gp == 0.0 else zp
        zm = j + 1 if gm == 0.0 else zm
        if gp > h or gm > h:
            first = zp if gp > h else zm
            return MoveTest(moves=moves, z=zs, h=h, alarm_index=int(moves[j] + W - 1),
                            alarm_move=j, onset_index=int(moves[min(first, j)]))
    return MoveTest(moves=moves, z=zs, h=h, alarm_index=None, alarm_move=None)
