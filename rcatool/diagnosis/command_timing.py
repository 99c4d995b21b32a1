"""Which path the logged commands took between samples, as the baseline's readings show it.

A log slower than a controller's scan is taken for a historian export by default: each
sample is the command after a change at an unknown time in the period before it, and
the replays take the straight line between samples, its expected path
(:func:`rcatool.model.replay.command_ramps`, docs/decision.md *Historian data*). A log on
the controller's own clock (a controller scanning as slowly as it is logged, or the
simulator) changes its commands at the samples instead, and ramping them makes every
replayed move half a period early: on a 3-day 1-s simulator log a slow-drift alarm was
then confirmed as a viscous friction change, which imitates the lead.

The readings tell the two apart by causality. On the controller's clock the reading at
the first sample that shows a move has not responded to it yet (the move is at that
sample); in an export it has, for the part of the period after the change. With ``r``
the held replay's residual and ``p`` what the straight line adds to the replayed
reading, the increments at those samples give the least-squares coefficient

    beta = sum dr_k dp_k / sum dp_k^2,

0 on the controller's clock and near 1 in an export (a sensor lag or a model error
scales the response the line predicts; measured on the benchmark's exports 0.30-0.87 at
1 s, 0.72-0.83 at 5 s, 0.60-0.78 at 10 s, and 0.002 on the 1-s simulator log). The
two hypotheses split at 1/2 (the least-squares boundary between beta = 0 and 1), and
the straight line stays unless the baseline shows beta below it with the decision
rule's confidence: ``beta + z se < 1/2``, ``z`` the normal quantile of CONFIRM_ALPHA.
A short or quiet baseline keeps the default.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from rcatool.diagnosis.detection import CONFIRM_ALPHA, norm_isf
from rcatool.diagnosis.movetest import command_moves
from rcatool.model.plant import Plant

__all__ = ["first_response", "commands_held", "log_clock", "HELD_BOUNDARY", "CLOCK_MAX_S"]

#: The coefficient between "no response at the first sample of a move" (0) and "the
#: response the straight line predicts" (1) where the least-squares fit of the two
#: hypotheses is equal.
HELD_BOUNDARY = 0.5
#: :func:`log_clock` reads at most this much of a log [s] (an hour of 20-s moves holds
#: 180 of them).
CLOCK_MAX_S = 3600.0


def first_response(held: dict, ramped: dict, signals: dict,
                   plant: Plant) -> tuple[float, float, int]:
    """(beta, its standard error, moves) of the module doc over a baseline.

    ``held``, ``ramped``: :func:`rcatool.diagnosis.baseline.baseline_residuals` of the
    same baseline and plant with held and with ramped commands ({"Tp"/"Tu": (first
    sample, residual [K])}); ``signals`` the baseline's columns (the commands [Pa]).
    A move is a command change the move test counts
    (:func:`rcatool.diagnosis.movetest.command_moves`); each valve's moves are read on its
    own fluid's reading. NaN when no move is seen.
    """
    dr, dp = [], []
    for j, valve in enumerate(plant.valves):
        own = ("Tp", "Tu")[j]
        if own not in held or own not in ramped:
            continue
        k0, rh = held[own]
        _, rr = ramped[own]
        moves = command_moves(signals[valve.command_column][k0:k0 + rh.size],
                              valve.pc_nominal, -1)
        p = rh - rr                      # the ramped replay minus the held one [K]
        dr.append(rh[moves] - rh[moves - 1])
        dp.append(p[moves] - p[moves - 1])
    if not dr:
        return float("nan"), float("nan"), 0
    x, y = np.concatenate(dp), np.concatenate(dr)
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    sxx = float(x @ x)
    if x.size < 2 or sxx <= 0.0:
        return float("nan"), float("nan"), int(x.size)
    beta = float(x @ y) / sxx
    se = float(np.sqrt(np.sum((y - beta * x) ** 2) / (x.size - 1) / sxx))
    return beta, se, int(x.size)


def commands_held(beta: float, se: float) -> bool:
    """Whether the baseline shows, with the decision rule's confidence (CONFIRM_ALPHA, one
    sided), less response at the first sample of each move than the HELD_BOUNDARY between
    the two hypotheses: the commands changed at their samples."""
    return bool(np.isfinite(beta) and np.isfinite(se)
                and beta + norm_isf(CONFIRM_ALPHA) * se < HELD_BOUNDARY)


def log_clock(log, plant: Plant, settings) -> tuple[float, float, int]:
    """:func:`first_response` over the start of ``log``'s first segment (at most
    CLOCK_MAX_S) with ``plant``'s model, its front end tuned there with ``settings``
    (:class:`rcatool.diagnosis.settings.DiagnoseSettings`): the test for a log that is
    not diagnosed (``rcatool calibrate``'s sources)."""
    from rcatool.diagnosis.baseline import baseline_residuals
    from rcatool.diagnosis.frontend import smoothed_front
    seg = log.segment(0) if log.segments else log
    n = min(len(seg), max(2, int(round(CLOCK_MAX_S / seg.dt))))
    lb = dataclasses.replace(seg, time_s=seg.time_s[:n], rows=n, segments=[(0, n)],
                             signals={k: v[:n] for k, v in seg.signals.items()})
    front = smoothed_front(lb, plant, settings, [(0, n)])
    warm = min(n, int(round(settings.detection.warmup_s / lb.dt)))
    step = settings.replay_step_s
    return first_response(baseline_residuals(lb, plant, front, warm, step, False),
                          baseline_residuals(lb, plant, front, warm, step, True),
                          lb.signals, plant)
