"""The ranking again of an open episode: its first window extended over later moves
(:func:`review`), and its re-identification at a later alarm (:func:`reidentified`).

Under constant commands a leak, a spring and a pressure drop end in the same flow step, so
the window that opens an episode may leave rivals in its candidate set (model.md sec. 3).
A later move of the valve's command can tell them apart (a leak offsets the travel, a
spring or a pressure drop scales it), though no detector need fire on it. Both functions
act on the valve's :class:`rcatool.engine.valve.Channel` ``ch`` (its history, its open
episodes, its chain's model), which imports them; neither examines a stretch for a new
change (docs/decision.md).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from rcatool.diagnosis.decision import (Verdict, decide, evidence_against_reidentified,
                                        fit_at_healthy_band, profiled_base, rank_threshold)
from rcatool.diagnosis.detection import Alarm
from rcatool.diagnosis.fits import FitProblem
from rcatool.diagnosis.result import TrendPoint
from rcatool.engine.episodes import OpenEpisode, candidates_of
from rcatool.engine.windows import REVIEW_FIRST_S, REVIEW_MAX_S
from rcatool.model.actuator import command_moved
from rcatool.model.faults import CAUSE_IDS

__all__ = ["Review", "review", "rank_extended", "reidentified", "schedule_review"]


@dataclass
class Review:
    """An open episode waiting to be ranked again (REVIEW_FIRST_S) on its first window
    extended."""

    episode: OpenEpisode
    first: dict         # cause -> its Candidate in the episode's first window
    problem: FitProblem  # the first window's: its model, start state and start_of
    first_set: tuple    # the first window's candidate set (its cause and rivals)
    start: int          # global sample where the first window starts
    end: int            # ... and its last one
    due: int            # global sample where the extended window ends
    ranked_to: int      # last global sample the episode was ranked on


def reidentified(ch, al: Alarm, v: Verdict, fits, ctx, pc, a: int, b: int, c: int,
                 hi: int) -> bool:
    """Whether the change confirmed over history rows [a, b) is an open episode of
    another cause than the one chosen, there all along; if so the episode is
    re-identified as that cause.

    An episode's first window may hardly tell its cause from others: under one
    operator step a leak, a spring, a pressure drop and a grown dead band each explain
    the step's travel. A later move can: a dead band offsets the travel against the
    direction of every move, so after a step back the leak chosen first needs a change
    of the opposite sign, the band none. The no-change hypothesis is therefore
    maximised over the episode's other causes too: each is fitted present over the
    whole window on the model without the episode, with the valve's healthy dead band
    as its nuisance (:func:`rcatool.diagnosis.decision.fit_at_healthy_band`, as in
    :func:`rank_extended`: a band the model does not know stops the stem short at
    the move that raised the alarm, which a cause that scales the travel imitates;
    the no-change side is maximised over the band, as ``healthy_band`` has it), and
    judged on both windows
    (:func:`evidence_against_reidentified`: what it explains here, what it cost in the
    first window, and whether its two sizes agree). Where the best leaves the new change
    below the threshold, the episode takes that cause, sized here; its candidate set is
    the causes within eta_1 of it on that joint evidence."""
    best = None
    for ep in ch.active.values():
        first = {x.cause: x for x in ep.candidates}
        top = max((x.score for x in ep.candidates), default=0.0)
        others = tuple(x for x in CAUSE_IDS if x != ep.cause and x not in ch.active
                       and x in first and first[x].score > 0.0)
        if not others or top <= 0.0:
            continue
        model, pc0 = ch.without(ep, pc)
        start_of = ch.start_without(ep, a, ctx.nsub)
        prob = FitProblem(model, pc0, ctx, start_of(model), ch.noise.phi, ch.noise.sigma,
                          0, b - a, ch.prior, start_of=start_of)
        alt = fit_at_healthy_band(prob, model, {x: (0, 0.0) for x in others},
                                  {x: first[x].estimated_change for x in others})
        va = decide(alt, model, al.alarm_index - ch.hist.g0 - a, 1.0, ch.floor_fraction,
                    ch.reference_fraction, unsampled=ch.unsampled)
        G = {f.cause: evidence_against_reidentified(
                 v, fits.J0, f.J, first[f.cause].score / top, first[f.cause].estimated_change,
                 first[f.cause].change_std, f.delta, va.delta_std(f))
             for f in alt.candidates}
        cause = min(G, key=G.get)
        if G[cause] < v.threshold and (best is None or G[cause] < best[0]):
            best = (G[cause], ep, first, G, va, alt, model, pc0, prob)
    if best is None:
        return False
    _, ep, first, G, va, alt, model, pc0, prob = best
    g_min = min(G.values())
    w = {x: math.exp(-0.5 * (g - g_min)) for x, g in G.items() if math.isfinite(g)}
    total = sum(w.values())
    ranked = sorted((f for f in va.candidates if f.cause in w), key=lambda f: G[f.cause])
    ch.decided(a, c)
    _reassign(ch, ep, first, ranked, {x: y / total for x, y in w.items()},
              tuple(f.cause for f in ranked[1:] if G[f.cause] - g_min < rank_threshold()),
              va.delta_std, model, pc0, prob, ctx, a, b, c, hi,
              base=profiled_base(alt, ranked[0].cause, model, va.inflation))
    return True


def _reassign(ch, ep: OpenEpisode, first: dict, ranked: list, weight: dict,
              ambiguous: tuple, std_of, model, pc0, prob, ctx, a: int, b: int, c: int,
              hi: int, base: tuple[float, float] = (0.0, 0.0)) -> None:
    """Re-identify open episode ``ep`` as ``ranked[0]``'s cause, sized on history rows
    [a, b) (``ranked``: the fits there, best first, ``weight`` their posterior
    weights, ``ambiguous`` the causes within eta_1 of the best, ``std_of`` their
    1-sigma; each fitted on ``model``, the model without the episode, under command
    ``pc0``; ``base`` [N]: for a stiction change fitted on top of a healthy band the
    model does not know, that band's Coulomb friction and its 1-sigma, OpenEpisode.base
    and base_std). The model takes it from row ``c``. What the rows were judged for is
    the caller's to record: a ranking examines no stretch for a new change."""
    new = ranked[0]
    f1 = first[new.cause]
    t = ch.hist.a["t"]
    ch.leave(ep)
    ep.cause, ep.confidence, ep.ambiguous = new.cause, weight[new.cause], ambiguous
    ep.onset_s = ep.sighted_onset_s = f1.onset_s
    ep.ramp_s = f1.ramp_s
    ep.kind = "incipient" if f1.ramp_s > 0 else "abrupt"
    ep.deviation, ep.std = float(new.delta) + base[0], std_of(new)
    # the trend restarts in the new parameter: its size in the first window, then here
    ep.trend = [TrendPoint(ep.trend[0].time_s, f1.estimated_change, f1.change_std),
                TrendPoint(float(t[c]), ep.deviation, ep.std)]
    ep.candidates = tuple(
        dataclasses.replace(x, score=weight[x.cause], onset_s=first[x.cause].onset_s,
                            ramp_s=first[x.cause].ramp_s)
        for x in candidates_of(ranked, ch.times(a), std_of))
    ep.base, ep.base_std = float(base[0]), float(base[1])
    ep.window = ch.episode_window(new, ctx, pc0, prob.x0, a, b, model)
    ch.enter(ep)
    ch.switch(c, hi)


def schedule_review(ch, ep: OpenEpisode, prob: FitProblem, a: int, c: int) -> None:
    """Rank a newly opened abrupt episode again (REVIEW_FIRST_S) when its first window,
    history rows [a, c] judged as ``prob``, left rivals in its set; call after the
    model's switch."""
    if ep.kind != "abrupt" or not ep.ambiguous:
        return
    g = ch.hist.g0
    ch.review = Review(ep, {x.cause: x for x in ep.candidates}, prob,
                       (ep.cause, *ep.ambiguous), g + a, g + c,
                       g + c + ch.n(REVIEW_FIRST_S), g + c)


def review(ch, r: int, hi: int) -> None:
    """Rank the episode under review again on its first window extended to history row
    ``r`` (inclusive): each of its first window's candidates (other causes' open
    episodes excepted) fitted at its onset there on the model the first window had,
    from the same start state, with the valve's healthy dead band as its nuisance
    (:func:`rcatool.diagnosis.decision.fit_at_healthy_band`: a band the model does not
    know offsets the travel at each move, which the causes imitate unequally), and
    ranked by the decision rule (its candidate scores and eta_1 set). A cause other
    than the episode's that now ranks first re-identifies the episode
    (:func:`_reassign`); otherwise its confidence becomes the extended window's. The
    set keeps the causes the first window could not rule out. Only an extension in
    which the valve's command moved is ranked. Either way the episode is
    ranked again when the extension has doubled (REVIEW_MAX_S), while rivals remain.

    A command move after the first window can tell apart what one step could not: a
    leak offsets the travel by the same amount at every command, a spring or a pressure
    drop scales it. Only the ranking is updated; the episode keeps its first size
    unless it is re-identified (the model the detectors use stays as it is)."""
    rv, ch.review = ch.review, None
    ep = rv.episode
    h = ch.hist
    a, b = rv.start - h.g0, r + 1
    causes = {x: f for x, f in rv.first.items()
              if f.score > 0.0 and (x == ep.cause or x not in ch.active)}
    if ch.active.get(ep.cause) is not ep or a < 0 or len(causes) < 2:
        return
    # an extension without a move of the command holds no evidence between the causes
    # a review separates (model.md sec. 3): refitting it would only re-draw the noise
    if command_moved(np.asarray(h.a[ch.cmd][rv.end - h.g0:b]), ch.nominal):
        rank_extended(ch, rv, causes, a, b, r, hi)
    # the ranking goes on across its own re-identification: every extension is fitted
    # on the first window's model, whatever the detectors' model since
    span = 2 * (rv.due - rv.end)
    if ep.ambiguous and span <= ch.n(REVIEW_MAX_S):
        ch.review = dataclasses.replace(rv, due=rv.end + span, ranked_to=h.g0 + r)


def rank_extended(ch, rv: Review, causes: dict, a: int, b: int, r: int,
                  hi: int) -> None:
    """:func:`review`'s fits and ranking over history rows [a, b)."""
    ep = rv.episode
    ctx, pc = ch.context(a, b)
    model, pc0 = ch.without(ep, pc)
    p1 = rv.problem
    prob = FitProblem(model, pc0, ctx, p1.x0, ch.noise.phi, ch.noise.sigma, 0, b - a,
                      ch.prior, start_of=p1.start_of)
    t = np.asarray(ch.hist.a["t"][a:b])
    fits = fit_at_healthy_band(
        prob, model, {x: (int(np.searchsorted(t, f.onset_s - 0.5 * ch.dt)),
                          f.ramp_s / ch.dt) for x, f in causes.items()},
        {x: f.estimated_change for x, f in causes.items()})
    v = decide(fits, model, b - a - 1, 1.0, ch.floor_fraction, ch.reference_fraction,
               unsampled=ch.unsampled)
    weight = {f.cause: f.score for f in v.candidates}
    # a cause the first window could not rule out stays in the set: the extension
    # tells the causes apart by the moves alone, which a misfit can imitate (an
    # unmodelled healthy dead band offsets the travel against each move, as a leak
    # offsets it); it picks the leader
    ambiguous = tuple(f.cause for f in v.candidates[1:]
                      if f.cause in v.ambiguous_with or f.cause in rv.first_set)
    if v.best.cause != ep.cause:
        _reassign(ch, ep, rv.first, list(v.candidates), weight, ambiguous,
                  v.delta_std, model, pc0, prob, ctx, a, b, r, hi,
                  base=profiled_base(fits, v.best.cause, model, v.inflation))
        return
    ep.confidence, ep.ambiguous = v.confidence, ambiguous
    ep.candidates = tuple(dataclasses.replace(x, score=weight.get(x.cause, 0.0))
                          for x in ep.candidates)
