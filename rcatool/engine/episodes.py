"""Fault episodes of one valve while a record is followed, and their report objects.

A confirmed change of a cause no episode has opens an episode; a further
change of an active episode's cause (or of one its fit cannot tell from it) is
a new size of that episode, whose ``trend`` records every size; a change that
brings the cumulative deviation back near nominal (within REPAIR_FRACTION of
it, or 3 sigma) ends it: the valve was repaired.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from rcatool.diagnosis.result import (Candidate, Detection, Episode, EpisodeWindow, RootCause,
                                      TrendPoint)
from rcatool.model.faults import CAUSES
from rcatool.model.plant import ValveParams

__all__ = ["OpenEpisode", "grow", "ramp_onset", "episode_result", "root_cause_of", "detection_of",
           "nominal_of", "candidates_of", "refine_onset", "REPAIR_FRACTION"]

#: A change that leaves less than this fraction of an episode's deviation ends it.
REPAIR_FRACTION = 0.25


def nominal_of(valve: ValveParams, cause: str) -> float:
    """The nominal value of ``cause``'s parameter on ``valve`` [its SI unit]."""
    return {"mu": valve.mu, "dP": valve.dP, "pc": valve.pc_nominal,
            "k": valve.k}[CAUSES[cause].parameter]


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
    #: the onset the first confirming window gave, and the earliest time an onset may
    #: take (the end of the baseline the changes are relative to) [s]
    sighted_onset_s: float | None = None
    earliest_s: float = -math.inf

    @property
    def growth_s(self) -> float:
        """Ramp [s]: the fitted one, or for an incipient fault the time it was seen growing
        (onset to the last size of its growth run, :func:`growth_run`)."""
        if self.kind == "incipient" and self.trend:
            return max(self.ramp_s, float(growth_run(self.trend)[-1].time_s) - self.onset_s)
        return self.ramp_s


def grow(ep: OpenEpisode, delta: float, std: float, det_s: float, onset_s: float,
         incipient: bool) -> bool:
    """A further change ``delta`` (1-sigma ``std``) of the episode's cause, fitted at
    ``det_s`` with onset ``onset_s`` [s]: a new size, or the repair. Returns True when
    the episode ended."""
    total = ep.deviation + delta
    tot_std = math.hypot(ep.std if math.isfinite(ep.std) else 0.0,
                         std if math.isfinite(std) else 0.0)
    if abs(total) <= max(REPAIR_FRACTION * abs(ep.deviation), 3 * tot_std):
        ep.end_s = onset_s
        ep.trend.append(TrendPoint(det_s, 0.0, tot_std))
        return True
    ep.deviation, ep.std = total, tot_std
    ep.trend.append(TrendPoint(det_s, total, tot_std))
    if incipient:
        ep.kind = "incipient"
    refine_onset(ep)
    return False


def growth_run(trend) -> list:
    """The leading trend points whose size keeps growing away from zero (one sign)."""
    run = []
    for p in trend:
        if run and not (abs(p.estimated_change) > abs(run[-1].estimated_change)
                        and math.copysign(1.0, p.estimated_change)
                        == math.copysign(1.0, run[0].estimated_change)):
            break
        run.append(p)
    return run


def ramp_onset(trend) -> float | None:
    """Where the line through an incipient episode's growing sizes meets zero [s].

    An incipient fault is a linear degradation from its onset (model.md sec. 5),
    so its sizes while it still grows lie on a line through zero at the onset:
    the least-squares line through the leading trend points whose magnitude
    keeps increasing, back-extrapolated to zero. None with fewer than two such
    points, or a line that does not grow away from zero.
    """
    run = growth_run(trend)
    if len(run) < 2:
        return None
    n = len(run)
    tm = sum(p.time_s for p in run) / n
    cm = sum(p.estimated_change for p in run) / n
    stt = sum((p.time_s - tm) ** 2 for p in run)
    slope = sum((p.time_s - tm) * (p.estimated_change - cm) for p in run) / stt if stt > 0 else 0.0
    if slope == 0.0 or math.copysign(1.0, slope) != math.copysign(1.0, cm):
        return None
    return tm - cm / slope


def refine_onset(ep: OpenEpisode) -> None:
    """An incipient episode's onset from its growth line (:func:`ramp_onset`), no later than
    the first confirming window placed it and no earlier than ``ep.earliest_s``."""
    if ep.kind != "incipient":
        return
    if ep.sighted_onset_s is None:
        ep.sighted_onset_s = ep.onset_s
    t0 = ramp_onset(ep.trend)
    if t0 is not None:
        ep.onset_s = min(ep.sighted_onset_s, max(ep.earliest_s, t0))


def episode_result(valve: str, nominal: ValveParams, ep: OpenEpisode) -> Episode:
    """The report object of an episode."""
    cause = CAUSES[ep.cause]
    return Episode(valve=valve, cause=ep.cause, parameter=cause.parameter, unit=cause.unit,
                   nominal=nominal_of(nominal, ep.cause), onset_s=ep.onset_s,
                   detection_s=ep.detection_s, rule=ep.rule, estimated_change=ep.deviation,
                   change_std=ep.std, confidence=ep.confidence, ambiguous_with=ep.ambiguous,
                   kind=ep.kind, ramp_s=ep.growth_s, end_s=ep.end_s, trend=tuple(ep.trend),
                   window=ep.window)


def detection_of(ep: OpenEpisode) -> Detection:
    """The detection of an episode (for a valve's latest state)."""
    return Detection(index=0, time_s=ep.detection_s, threshold=ep.threshold,
                     peak_residual=ep.peak, scale_s=ep.scale_s, rule=ep.rule,
                     alarm_time_s=ep.detection_s, unit=ep.unit)


def root_cause_of(nominal: ValveParams, ep: OpenEpisode) -> RootCause:
    """The root cause of an episode (for a valve's latest state)."""
    cause = CAUSES[ep.cause]
    return RootCause(cause=ep.cause, parameter=cause.parameter, unit=cause.unit,
                     nominal=nominal_of(nominal, ep.cause), estimated_change=ep.deviation,
                     change_std=ep.std, isolation_time_s=ep.isolation_s,
                     confidence=ep.confidence, ambiguous_with=ep.ambiguous, onset_s=ep.onset_s,
                     ramp_s=ep.growth_s, commands_moved=ep.moved)


def candidates_of(fits, times, std_of) -> tuple[Candidate, ...]:
    """Report candidates from the decision rule's chosen fits (``times`` maps a
    window-local sample to seconds, ``std_of`` gives a fit's 1-sigma)."""
    return tuple(Candidate(cause=c.cause, estimated_change=c.delta, residual_rms=c.residual_rms,
                           score=c.score, bic=c.J, onset_s=times(c.onset_index),
                           ramp_s=c.ramp_s, change_std=std_of(c)) for c in fits)
