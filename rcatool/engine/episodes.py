"""Fault episodes of one valve while a record is followed, and their report objects.

A confirmed change of a cause no episode has opens an episode; a further
change of an active episode's cause (or of one its fit cannot tell from it) is
a new size of that episode, whose ``trend`` records every size; a change that
brings the cumulative deviation back near nominal (within REPAIR_FRACTION of
it, or 3 sigma, in a window that can tell the deviation from none:
:func:`repaired`) ends it: the valve was repaired.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from rcatool.diagnosis.result import (Candidate, Detection, Episode, EpisodeWindow, RootCause,
                                      TrendPoint)
from rcatool.model.faults import CAUSES
from rcatool.model.friction import dead_band_percent, with_stiction
from rcatool.model.plant import ValveParams

__all__ = ["OpenEpisode", "grow", "ramp_onset", "episode_result", "root_cause_of", "detection_of",
           "nominal_of", "dead_band_of", "candidates_of", "reported_candidates", "refine_onset",
           "REPAIR_FRACTION", "repaired"]

#: A change that leaves less than this fraction of an episode's deviation ends it.
REPAIR_FRACTION = 0.25


def dead_band_of(valve: ValveParams, cause: str, change: float) -> tuple[float, float] | None:
    """A stiction change's dead band before and after, ``(nominal, now)`` [% of travel]
    (:func:`rcatool.model.friction.dead_band_percent`); None for the other causes."""
    if CAUSES[cause].parameter != "Fc":
        return None
    return dead_band_percent(valve), dead_band_percent(valve, dFc=change)


def nominal_of(valve: ValveParams, cause: str) -> float:
    """The nominal value of ``cause``'s parameter on ``valve`` [its SI unit]."""
    return {"mu": valve.mu, "dP": valve.dP, "pc": valve.pc_nominal,
            "k": valve.k, "Fc": valve.coulomb_friction}[CAUSES[cause].parameter]


@dataclass
class OpenEpisode:
    """An episode while it is being followed (times in s on the record axis)."""

    cause: str
    onset_s: float
    detection_s: float
    rule: str
    kind: str
    ramp_s: float
    deviation: float
    std: float
    confidence: float
    ambiguous: tuple
    candidates: tuple
    isolation_s: float | None
    moved: bool
    threshold: float
    unit: str
    peak: float
    scale_s: float = 0.0
    trend: list = field(default_factory=list)
    end_s: float | None = None
    window: EpisodeWindow | None = None
    #: the earliest time an onset may take (the end of the baseline the changes are
    #: relative to) [s], and the onset the first confirming window gave [s]
    earliest_s: float = -math.inf
    sighted_onset_s: float | None = None
    #: of a friction change on a model without a healthy valve's band: the part of
    #: ``deviation`` that is the healthy band the stretch before the onset showed, and its
    #: 1-sigma [N] (:func:`rcatool.diagnosis.decision.healthy_base`); the change reported
    #: is what came on top of it, relative to the valve with that band
    base: float = 0.0
    base_std: float = 0.0

    def __post_init__(self):
        if self.sighted_onset_s is None:
            self.sighted_onset_s = self.onset_s

    @property
    def growth_s(self) -> float:
        """Ramp [s]: the fitted one, or for an incipient fault the time it was seen growing
        (onset to the last size of its growth run, :func:`growth_run`)."""
        if self.kind == "incipient" and self.trend:
            return max(self.ramp_s, float(growth_run(self.trend)[-1].time_s) - self.onset_s)
        return self.ramp_s


def repaired(ep: OpenEpisode, cause: str, total: float, std: float) -> bool:
    """Whether a window that puts the valve's change at ``total`` (1-sigma ``std``) of
    ``cause`` ends episode ``ep``: the size is within 3 sigma of none, or, of the
    episode's own cause, less than REPAIR_FRACTION of its deviation, and the window
    tells its deviation from none (3 sigma below it: a window whose fit is flat in the
    size, a stem stuck throughout under a grown dead band, says nothing of a repair).
    (A size of another cause is in another unit: the episode's deviation is no bound
    on it.)"""
    if cause != ep.cause:
        return abs(total) <= 3 * std
    return abs(total) <= max(3 * std, REPAIR_FRACTION * abs(ep.deviation)) \
        and 3 * std < abs(ep.deviation)


def grow(ep: OpenEpisode, delta: float, std: float, det_s: float, onset_s: float,
         incipient: bool) -> bool:
    """A further change ``delta`` (1-sigma ``std``) of the episode's cause, fitted at
    ``det_s`` with onset ``onset_s`` [s]: a new size, or the repair. Returns True when
    the episode ended."""
    total = ep.deviation + delta
    tot_std = math.hypot(ep.std if math.isfinite(ep.std) else 0.0,
                         std if math.isfinite(std) else 0.0)
    if repaired(ep, ep.cause, total, tot_std):
        ep.end_s = onset_s
        ep.trend.append(TrendPoint(det_s, 0.0, tot_std))
        return True
    ep.deviation, ep.std = total, tot_std
    ep.trend.append(TrendPoint(det_s, total, tot_std))
    if incipient:
        ep.kind = "incipient"
    refine_onset(ep)
    return False


#: A trend point continues an episode's linear growth when it lies within this many
#: standard deviations of the line through the growth before it (the first step: when it
#: exceeds the first size by this many standard deviations of the difference).
GROWTH_Z = 2.0


def _sd(p) -> float:
    return p.change_std if math.isfinite(p.change_std) and p.change_std > 0 else 0.0


def _line(run) -> tuple[float, float, np.ndarray, float]:
    """Weighted least-squares line ``c = a + b (t - tm)`` through trend points: (a, b, cov, tm)."""
    t = np.array([p.time_s for p in run])
    c = np.array([p.estimated_change for p in run])
    sd = np.array([_sd(p) for p in run])
    w = 1.0 / np.maximum(sd, 1e-12 * max(1.0, float(np.max(np.abs(c))))) ** 2
    tm = float(np.sum(w * t) / np.sum(w))
    X = np.column_stack([np.ones_like(t), t - tm])
    cov = np.linalg.inv(X.T @ (w[:, None] * X))
    a, b = cov @ (X.T @ (w * c))
    return float(a), float(b), cov, tm


def growth_run(trend) -> list:
    """The leading trend points that grow linearly away from zero (one sign).

    The second point must exceed the first by GROWTH_Z standard deviations of
    their difference; each later one must lie within GROWTH_Z standard
    deviations (its own and the line's) of the weighted line through the run
    before it. A fault that stops growing (held, or grown more slowly) ends the run.
    """
    run = []
    for p in trend:
        if run and math.copysign(1.0, p.estimated_change) != \
                math.copysign(1.0, run[0].estimated_change):
            break
        if len(run) == 1:
            q = run[0]
            if not abs(p.estimated_change) - abs(q.estimated_change) > \
                    GROWTH_Z * math.hypot(_sd(q), _sd(p)):
                break
        elif len(run) >= 2:
            a, b, cov, tm = _line(run)
            x = np.array([1.0, p.time_s - tm])
            pred = a + b * x[1]
            sd = math.sqrt(_sd(p) ** 2 + float(x @ cov @ x))
            if abs(p.estimated_change - pred) > GROWTH_Z * sd:
                break
        run.append(p)
    return run


def ramp_onset(trend) -> float | None:
    """Where the line through an incipient episode's growing sizes meets zero [s].

    An incipient fault is a linear degradation from its onset (model.md sec. 5),
    so its sizes while it grows lie on a line through zero at the onset: the
    weighted least-squares line through :func:`growth_run`, back-extrapolated
    to zero, but no further before its first point than the run spans (a line is
    not extrapolated beyond the length it was fitted on: a step re-sized slightly
    later is not a ramp from long before). None with fewer than two such points,
    a line that does not grow away from zero, or one that would reach further.
    """
    run = growth_run(trend)
    if len(run) < 2:
        return None
    a, b, _, tm = _line(run)
    if b == 0.0 or math.copysign(1.0, b) != math.copysign(1.0, a):
        return None
    t0 = tm - a / b
    if run[0].time_s - t0 > run[-1].time_s - run[0].time_s:
        return None
    return t0


def refine_onset(ep: OpenEpisode) -> None:
    """An incipient episode's onset from its growth line (:func:`ramp_onset`), no later
    than the first confirming window placed it and no earlier than ``ep.earliest_s``."""
    if ep.kind != "incipient" or ep.sighted_onset_s is None:
        return
    t0 = ramp_onset(ep.trend)
    if t0 is not None:
        ep.onset_s = min(ep.sighted_onset_s, max(ep.earliest_s, t0))


def _on_base(ep: OpenEpisode, change: float, std: float) -> tuple[float, float]:
    """A size of the episode's cause relative to the model, and its 1-sigma, as reported:
    with ``ep.base`` what came on top of the healthy band the data showed, the band's
    1-sigma added."""
    return change - ep.base, math.hypot(std, ep.base_std)


def _reported(nominal: ValveParams, ep: OpenEpisode):
    """(the valve the change is reported against, the change, its 1-sigma): the model, or
    with ``ep.base`` the model with the healthy band the data showed."""
    if ep.base == 0.0 and ep.base_std == 0.0:
        return nominal, ep.deviation, ep.std
    return (with_stiction(nominal, ep.base), *_on_base(ep, ep.deviation, ep.std))


def reported_candidates(ep: OpenEpisode) -> tuple[Candidate, ...]:
    """The episode's candidates as reported: its own cause's size as :func:`_reported`
    gives the episode's."""
    if ep.base == 0.0 and ep.base_std == 0.0:
        return ep.candidates

    def on_base(c: Candidate) -> Candidate:
        change, std = _on_base(ep, c.estimated_change, c.change_std)
        return dataclasses.replace(c, estimated_change=change, change_std=std)

    return tuple(on_base(c) if c.cause == ep.cause else c for c in ep.candidates)


def episode_result(valve: str, nominal: ValveParams, ep: OpenEpisode) -> Episode:
    """The report object of an episode."""
    cause = CAUSES[ep.cause]
    nom, change, std = _reported(nominal, ep)
    trend = tuple(ep.trend) if ep.base == 0.0 and ep.base_std == 0.0 else tuple(
        TrendPoint(p.time_s, *_on_base(ep, p.estimated_change, p.change_std))
        for p in ep.trend)
    return Episode(valve=valve, cause=ep.cause, parameter=cause.parameter, unit=cause.unit,
                   nominal=nominal_of(nom, ep.cause), onset_s=ep.onset_s,
                   detection_s=ep.detection_s, rule=ep.rule, estimated_change=change,
                   change_std=std, confidence=ep.confidence, ambiguous_with=ep.ambiguous,
                   kind=ep.kind, ramp_s=ep.growth_s, end_s=ep.end_s, trend=trend,
                   window=ep.window, dead_band_pct=dead_band_of(nom, ep.cause, change))


def detection_of(ep: OpenEpisode) -> Detection:
    """The detection of an episode (for a valve's latest state)."""
    return Detection(index=0, time_s=ep.detection_s, threshold=ep.threshold,
                     peak_residual=ep.peak, scale_s=ep.scale_s, rule=ep.rule,
                     alarm_time_s=ep.detection_s, unit=ep.unit)


def root_cause_of(nominal: ValveParams, ep: OpenEpisode) -> RootCause:
    """The root cause of an episode (for a valve's latest state)."""
    cause = CAUSES[ep.cause]
    nom, change, std = _reported(nominal, ep)
    return RootCause(cause=ep.cause, parameter=cause.parameter, unit=cause.unit,
                     nominal=nominal_of(nom, ep.cause), estimated_change=change,
                     change_std=std, isolation_time_s=ep.isolation_s,
                     confidence=ep.confidence, ambiguous_with=ep.ambiguous, onset_s=ep.onset_s,
                     ramp_s=ep.growth_s, commands_moved=ep.moved,
                     dead_band_pct=dead_band_of(nom, ep.cause, change))


def candidates_of(fits, times, std_of) -> tuple[Candidate, ...]:
    """Report candidates from the decision rule's chosen fits (``times`` maps a
    window-local sample to seconds, ``std_of`` gives a fit's 1-sigma)."""
    return tuple(Candidate(cause=c.cause, estimated_change=c.delta, residual_rms=c.residual_rms,
                           score=c.score, bic=c.J, onset_s=times(c.onset_index),
                           ramp_s=c.ramp_s, change_std=std_of(c)) for c in fits)
