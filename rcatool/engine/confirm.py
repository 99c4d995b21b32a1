"""The judgement of a valve's alarm: the window around it fitted for every cause and
judged by the decision rule (:mod:`rcatool.diagnosis.decision`), and what the verdict does
to the valve (module doc of :mod:`rcatool.engine.valve`).

:func:`confirm` judges the alarm pending on the valve's
:class:`rcatool.engine.valve.Channel` ``ch``, which calls it once FIT_AFTER_S of data follow
the alarm (or the segment or record ends). A window the rule cannot decide on (too little
before the change, a change that may be older, a test without power) is widened back, up
to FIT_MAX_BEFORE_S before the alarm; a slow drift or a growing episode is judged
quasi-statically (each cause present over the whole window).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from rcatool.diagnosis.decision import (ONSET_RESOLUTION_S, Verdict, confirmation_index,
                                        decide, healthy_base, isolation_index, rank_threshold)
from rcatool.diagnosis.detection import Alarm
from rcatool.diagnosis.fits import (ONSET_SEARCH_S, FitProblem, fit_quasi_static,
                                    fit_window)
from rcatool.diagnosis.result import TrendPoint
from rcatool.engine.episodes import OpenEpisode, candidates_of, refine_onset, repaired
from rcatool.engine.review import reidentified, schedule_review
from rcatool.engine.windows import (FIT_BEFORE_S, FIT_MARGIN_S, FIT_MAX_BEFORE_S,
                                    MIN_AFTER_ONSET_S, SLOW_WINDOW_S)
from rcatool.model.actuator import command_moved
from rcatool.model.faults import CAUSE_IDS
from rcatool.signal.noise import MIN_NOISE_SAMPLES

__all__ = ["confirm"]


def _window_start(ch, al: Alarm, growing: bool, b: int) -> int:
    """First history row of the fit window of alarm ``al`` that ends at row ``b``
    (exclusive).

    FIT_BEFORE_S before the alarm, and, when the detector estimates an onset,
    at least as long before that onset as the detector needed after it (and
    FIT_MARGIN_S): the nuisances are pinned by the healthy data before a
    change, which must weigh as much as the evidence after it. Far enough back
    that the window holds MIN_NOISE_SAMPLES samples (its variance factor is a
    statistic of them; a 180-s window at 10-s sampling holds 18). Never before
    a chain restart, nor more than FIT_MAX_BEFORE_S (SLOW_WINDOW_S for a
    drift) before the alarm.
    """
    g0 = ch.hist.g0
    kd = al.index - g0
    back = min(kd - ch.n(FIT_BEFORE_S), b - _min_window_n(ch))
    if al.onset_index is not None:
        k0 = al.onset_index - g0
        back = min(back, k0 - max(ch.n(FIT_MARGIN_S), kd - k0))
    if ch.unjudged_from is not None:
        # reach back over the stretch nobody judged, to where the model was accepted
        back = min(back, ch.unjudged_from - g0 - ch.n(FIT_MARGIN_S))
    longest = SLOW_WINDOW_S if (al.rule == "slow_drift" or growing) else FIT_MAX_BEFORE_S
    return max(back, kd - ch.n(longest), ch.floor_g - g0, 0)


def _min_window_n(ch) -> int:
    """The fewest samples a fit window may hold: MIN_NOISE_SAMPLES, and 2 s."""
    return max(MIN_NOISE_SAMPLES, ch.n(2.0))


def confirm(ch, c: int, hi: int) -> None:
    """Judge the pending alarm on history rows up to ``c`` (inclusive); act on it."""
    al = ch.pending.alarm
    ch.pending = None
    h = ch.hist
    g0 = h.g0
    t = h.a["t"]
    growing = any(e.kind == "incipient" for e in ch.active.values())
    b = c + 1
    a = _window_start(ch, al, growing, b)
    ka = al.alarm_index - g0
    if ch.noise is None or b - a < _min_window_n(ch) or ka <= a:
        ch.mark_undetermined(a, c, "too little data around the alarm to judge it")
        return
    ctx, pc = ch.context(a, b)
    start_of = ch.start_of(a, ctx.nsub)
    if al.rule == "slow_drift" or growing:
        _confirm_slow(ch, al, ctx, pc, start_of, a, b, c, hi, growing)
        return
    limit = max(ch.floor_g - g0, al.index - g0 - ch.n(FIT_MAX_BEFORE_S), 0)
    while True:
        prob, fits, v = _judge(ch, al, ctx, pc, start_of, a, b)
        if v.kind not in ("short", "older", "weak"):
            break
        # a change with too little before it, or a test without the power to dismiss
        # one: reach back twice as far (at least FIT_BEFORE_S more); a change that may
        # have begun before the window: a window twice as long
        k0 = a + {"short": v.best.onset_index, "older": b - a}.get(v.kind, ka - a)
        a2 = max(limit, min(k0 - 2 * (k0 - a), a - ch.n(FIT_BEFORE_S)))
        if a2 >= a:
            v = dataclasses.replace(v, kind="undetermined", reason=v.reason + (
                " (the record holds no earlier healthy stretch for it)"
                if v.kind in ("short", "older") else ""))
            break
        a = a2
        ctx, pc = ch.context(a, b)
        start_of = ch.start_of(a, ctx.nsub)
    ch.last_fit_window = (float(t[a]), float(t[c]))
    if v.kind == "confirmed":
        if reidentified(ch, al, v, fits, ctx, pc, a, b, c, hi):
            return
        # the last window judged is [a, b): its problem holds the valve's start state
        _confirmed(ch, al, v, prob, ctx, pc, prob.x0, a, b, c, hi)
    elif v.kind == "undetermined":
        # the stretch not judged: from where the detector's evidence starts
        ch.mark_undetermined(max(a, (al.onset_index if al.onset_index is not None
                                   else al.index) - g0), c, v.reason)
    else:
        # dismissed: no change in the window; later: none up to the alarm
        ch.dismiss(al, v, a, c if v.kind == "dismissed" else ka)


def _judge(ch, al: Alarm, ctx, pc, start_of, a: int, b: int):
    """Fit every cause over history rows [a, b) and apply the decision rule."""
    g0 = ch.hist.g0
    model = ch.chain.model
    prob = FitProblem(model, pc, ctx, start_of(model), ch.noise.phi, ch.noise.sigma,
                      0, b - a, ch.prior, start_of=start_of)
    lo_on = max(1, ch.baseline_end - g0 - a)
    hi_on = max(lo_on, (b - a) - 1 - ch.n(MIN_AFTER_ONSET_S))
    kd = al.index - g0 - a
    near = [(kd - ch.n(ONSET_SEARCH_S), kd + ch.n(ONSET_RESOLUTION_S))]
    if al.onset_index is not None:
        k0 = al.onset_index - g0 - a
        near.append((k0 - ch.n(ONSET_SEARCH_S), k0 + ch.n(ONSET_SEARCH_S)))
    fits = fit_window(prob, (lo_on, hi_on), min(max(kd, lo_on), hi_on),
                      max_ramp_s=(b - a) * ch.dt - ONSET_SEARCH_S, near=tuple(near))
    v = decide(fits, model, al.alarm_index - g0 - a,
               (hi_on - lo_on) * ch.dt / ONSET_RESOLUTION_S,
               ch.floor_fraction, ch.reference_fraction,
               evidence_from=None if al.onset_index is None else al.onset_index - g0 - a,
               friction_alarm=al.rule == "move_test", unsampled=ch.unsampled)
    return prob, fits, v


def _peak(ch, al: Alarm, b: int) -> float:
    """Largest deviation of the firing rule's residual from its centre after the alarm."""
    key, center = {"median": ("e:", ch.flow.scales[0].center if ch.flow and
                              ch.flow.scales else 0.0),
                   "cusum": ("e:", ch.flow.cusum.center if ch.flow and ch.flow.cusum
                             else 0.0),
                   "output_error": ("eT:", ch.oe.center if ch.oe else 0.0)}.get(
        al.rule, ("eTr:", 0.0))
    lo = al.index - ch.hist.g0
    # the flow rules see the residual at the baseline's conditioning (Channel.flow_residual)
    x = ch.flow_residual(lo, b) if key == "e:" else \
        np.asarray(ch.hist.a[key + ch.name][lo:b])
    x = x[np.isfinite(x)]
    return float(np.max(np.abs(x - center))) if x.size else float("nan")


def _confirmed(ch, al: Alarm, v: Verdict, prob: FitProblem, ctx, pc, x0, a: int, b: int,
               c: int, hi: int) -> None:
    ch.decided(a, c)
    t = ch.hist.a["t"]
    times = ch.times(a)
    best = v.best
    kd = al.index - ch.hist.g0
    if kd < a + best.onset_index:
        # the detector fired just before the change it led to (noise): the change was
        # detected when the data first confirmed it
        kd = a + confirmation_index(prob, best, v.threshold, v.inflation)
    det_s = float(t[kd])

    def sized_at(fit) -> float:
        """The time a fitted size describes: a ramp reaches it at its end (or the
        window's), a step at once (its detection)."""
        if fit.ramp_s <= 0:
            return det_s
        return min(times(fit.onset_index) + fit.ramp_s, float(t[c]))

    same = [e for e in ch.active.values()
            if e.cause == best.cause or e.cause in v.ambiguous_with]
    if same:
        ep = same[0]
        fit = next(cf for cf in v.candidates if cf.cause == ep.cause)
        ch.grow_episode(ep, fit.delta, v.delta_std(fit), sized_at(fit),
                        times(fit.onset_index), fit.ramp_s > 0,
                        min(a + fit.onset_index, ch.hist.n - 1))
    else:
        iso = isolation_index(prob, v.candidates, al.alarm_index - ch.hist.g0 - a,
                              rank_threshold() * v.inflation)
        std_of = v.delta_std
        base, base_std = healthy_base(prob, prob.valve, best, v.inflation)
        ep = OpenEpisode(
            cause=best.cause, onset_s=times(best.onset_index), detection_s=det_s,
            rule=al.rule, kind="incipient" if best.ramp_s > 0 else "abrupt",
            ramp_s=float(best.ramp_s), deviation=float(best.delta), std=std_of(best),
            confidence=v.confidence, ambiguous=v.ambiguous_with,
            candidates=candidates_of(v.candidates, times, std_of),
            isolation_s=None if iso is None else times(iso),
            moved=command_moved(pc, ch.nominal),
            threshold=float(al.threshold), unit=al.unit, peak=_peak(ch, al, b),
            scale_s=al.scale_s, window=ch.episode_window(best, ctx, pc, x0, a, b),
            earliest_s=ch.baseline_end_s, base=base, base_std=base_std)
        ep.trend.append(TrendPoint(sized_at(best), ep.deviation, ep.std))
        ch.open_episode(ep)
        ch.switch(c, hi)
        schedule_review(ch, ep, prob, a, c)
        return
    ch.switch(c, hi)


def _confirm_slow(ch, al: Alarm, ctx, pc, start_of, a: int, b: int, c: int, hi: int,
                  growing: bool) -> None:
    """A drift too slow for an onset in the window: each cause as a change present over
    the whole window (quasi-static), judged by the same rule with one onset."""
    t = ch.hist.a["t"]
    det_s = float(t[al.index - ch.hist.g0])
    # a change fitted as present over the window is its mean there: the size at the
    # window's middle (for a linear growth), the time its trend point describes
    mid_s = 0.5 * (float(t[a]) + float(t[c]))
    ka = al.alarm_index - ch.hist.g0 - a
    floor = ch.floor_fraction
    ep = None
    if growing:
        ep = max((e for e in ch.active.values() if e.kind == "incipient"),
                 key=lambda e: e.detection_s)
        model, pc0 = ch.without(ep, pc)
        start_of = ch.start_without(ep, a, ctx.nsub)
        prob = FitProblem(model, pc0, ctx, start_of(model), ch.noise.phi, ch.noise.sigma,
                          0, b - a, ch.prior, start_of=start_of)
        fits = fit_quasi_static(prob, starts={ep.cause: ep.deviation})
        # the episode's current size is the no-change hypothesis of an update
        ci = CAUSE_IDS.index(ep.cause)
        w, _ = prob.wres(ci, ep.deviation, 0, 0.0)
        fits = type(fits)(candidates=fits.candidates, ramps=fits.ramps, J0=float(w @ w),
                          n=fits.n, window=fits.window, commands_moved=fits.commands_moved,
                          problem=prob)
    else:
        model = ch.chain.model
        prob = FitProblem(model, pc, ctx, start_of(model), ch.noise.phi, ch.noise.sigma,
                          0, b - a, ch.prior, start_of=start_of)
        fits = fit_quasi_static(prob)
    v = decide(fits, model, ka, 1.0, floor, ch.reference_fraction,
               unsampled=ch.unsampled)
    ch.last_fit_window = (float(t[a]), float(t[c]))
    if v.kind in ("undetermined", "older", "weak"):   # a drift window is the longest
        ch.mark_undetermined(a, c, v.reason)
        return
    if v.kind != "confirmed" and not (growing and v.statistic >= v.threshold):
        ch.dismiss(al, v, a, c)
        return
    best = v.best
    if growing:
        cause = best.cause if best.cause != ep.cause and ep.cause not in v.ambiguous_with \
            else ep.cause
        fit = next(cf for cf in v.candidates if cf.cause == cause)
        total, std = float(fit.delta), v.delta_std(fit)
        ended = repaired(ep, cause, total, std)
        if not (ended or 3 * std < abs(total)):
            # the data leave the episode's size, but their fit is flat in it (its 3 sigma
            # reaches none): the episode stands as it was, and the window is unjudged
            ch.mark_undetermined(a, c, f"the data leave the {cause} episode's last size, "
                                 "but their fit is flat in the size: it cannot be sized")
            return
        ch.decided(a, c)
        if ended:
            ep.end_s = float(t[a])
            ep.trend.append(TrendPoint(det_s, 0.0, std))
            ch.end_episode(ep.cause, ch.hist.g0 + a)
        else:
            if cause != ep.cause:   # re-identified: the trend restarts in the new parameter
                ch.leave(ep)
                ep.ambiguous = tuple(x for x in (ep.cause, *ep.ambiguous) if x != cause)
                ep.cause = cause
                ep.trend = []
            ep.deviation, ep.std = total, std
            ep.trend.append(TrendPoint(mid_s, total, std))
            refine_onset(ep)
            ch.enter(ep)
        ch.switch(c, hi)
        return
    ch.decided(a, c)
    times = ch.times(a)
    same = [e for e in ch.active.values()
            if e.cause == best.cause or e.cause in v.ambiguous_with]
    if same:
        e0 = same[0]
        fit = next(cf for cf in v.candidates if cf.cause == e0.cause)
        ch.grow_episode(e0, fit.delta, v.delta_std(fit), mid_s, float(t[a]), True, a)
    else:
        onset = float(t[max(a, (al.onset_index or 0) - ch.hist.g0)])
        ep = OpenEpisode(
            cause=best.cause, onset_s=onset, detection_s=det_s, rule=al.rule,
            kind="incipient", ramp_s=0.0, deviation=float(best.delta),
            std=v.delta_std(best), confidence=v.confidence, ambiguous=v.ambiguous_with,
            candidates=candidates_of(v.candidates, times, v.delta_std),
            isolation_s=None, moved=command_moved(pc, ch.nominal),
            threshold=float(al.threshold), unit=al.unit, peak=_peak(ch, al, b),
            window=ch.episode_window(best, ctx, pc, prob.x0, a, b),
            earliest_s=ch.baseline_end_s)
        ep.trend.append(TrendPoint(mid_s, ep.deviation, ep.std))
        ch.open_episode(ep)
    ch.switch(c, hi)
