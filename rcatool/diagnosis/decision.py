"""The one decision rule: is there a change, of which cause, and can the data tell?

Every alarm of every detector, on a log of any length, is judged here
(``docs/decision.md`` states the rule as mathematics). Over the alarm's fit
window the fits (:mod:`rcatool.diagnosis.fits`) give, for the no-change
hypothesis H0 and for each cause c its best change (size, onset, abrupt or
ramped), the objective ``J`` with the model's nuisance parameters maximised
out under their prior (:mod:`rcatool.diagnosis.nuisance`). Then:

1. The noise level is itself a nuisance: the whitened noise std comes from
   the baseline, and where the window's best fit leaves more residual than
   that, the variance is inflated by ``kappa = max(1, J_best / n)``.
2. The generalised likelihood ratio of cause c against H0 is
   ``G_c = (J_0 - J_c) / kappa`` (minus ``eta_1`` for a ramp's extra parameter).
3. A change is **confirmed** when ``G_best >= eta``, the threshold at which the
   rule confirms a change in a window without one with probability ``ALPHA``
   (Bonferroni over the causes and the onsets the search could take,
   ``eta = F^-1_chi2(1)(1 - ALPHA / M)``), unless a named check below says why
   not.
4. The **candidate set** is every cause with ``G_best - G_c < eta_1 =
   F^-1_chi2(1)(1 - ALPHA)``: the best cannot rule it out at level ALPHA. The
   confidence is the posterior weight ``exp(-G'_c/2)`` normalised over causes.
5. A window that confirms nothing is **dismissed** (examined, no change) only
   when the test had the power to see a change the detectors look for: for
   every cause the window can show (friction and stiction only when the command
   moves), a change of the reference size (the output-error rule's tuned shift as
   a flow change; a doubling of friction; a dead band of STICTION_REFERENCE_PERCENT
   of travel) would have been confirmed with
   probability POWER (``G ~ chi2(1, lambda)``: ``sqrt(lambda) >= sqrt(eta) + z``).
   Otherwise the window is **undetermined**: too little data after the
   alarm, a model that misfits so much that nothing can be confirmed or
   dismissed, or command moves too small or few.

The named checks (one function each, the same list for every log):
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import minimize_scalar

from rcatool.diagnosis.detection import CONFIRM_ALPHA, POWER, chi2_ppf, norm_isf
from rcatool.diagnosis.fits import CandidateFit, FitProblem, WindowFits, best_abrupt, fit_at
from rcatool.diagnosis.nuisance import NUISANCE_TITLES
from rcatool.model.actuator import valve_flow, valve_travel
from rcatool.model.faults import CAUSE_IDS, CAUSES, change_bounds, steady_flow_fraction
from rcatool.model.friction import (DEAD_BAND_HEALTHY_PERCENT, coulomb_from_dead_band,
                                    dead_band_percent, friction_ratio, has_dry_friction,
                                    with_dead_band)
from rcatool.model.plant import DATASHEET_SD, ValveParams

__all__ = ["Verdict", "decide", "confirm_threshold", "rank_threshold", "material_change",
           "CHECKS", "ALPHA", "ONSET_RESOLUTION_S", "MIN_FRICTION_FRACTION", "isolation_index",
           "confirmation_index", "POWER", "required_evidence", "FRICTION_REFERENCE_FRACTION",
           "STICTION_REFERENCE_PERCENT", "reference_change", "healthy_band_reach",
           "best_healthy_band", "fit_at_healthy_band", "profiled_base", "BAND_PRIOR_REACH_SD",
           "healthy_base", "HEALTHY_BAND_STEP_PERCENT", "HEALTHY_RATIO_GRID",
           "evidence_against_reidentified"]

#: Probability that the rule confirms a change in a window that has none (per alarm).
ALPHA = CONFIRM_ALPHA
#: Onsets closer than this [s] are one hypothesis for the threshold's multiplicity, and
#: the onset a fit can place a change to (the fluid's response time).
ONSET_RESOLUTION_S = 1.0
#: The smallest friction change that matters, as a fraction of nominal mu: friction has
#: no steady-state effect, so it is judged against its own nominal value.
MIN_FRICTION_FRACTION = 0.10
#: Block length of the correlation (batch-means) factor of the variance [s]: a few
#: command moves' responses, longer than the fluid's response to one.
CORRELATION_BLOCK_S = 10.0
#: The friction change a dismissal must have been able to see, as a fraction of nominal
#: mu: a doubling (model.md sec. 6), the smallest friction fault the tool promises.
FRICTION_REFERENCE_FRACTION = 1.0
#: The stiction fault a dismissal must have been able to see [% of travel, dead band]: the
#: smallest the tool promises (a dead band three times a healthy valve's limit).
STICTION_REFERENCE_PERCENT = 3.0
#: Above this variance inflation the undetermined reason names a model misfit.
MISFIT_INFLATION = 4.0


def confirm_threshold(n_hypotheses: float) -> float:
    """``eta``: the chi-square(1) quantile at ``1 - ALPHA / n_hypotheses`` [-]."""
    return chi2_ppf(1.0 - ALPHA / max(1.0, n_hypotheses), 1)


def rank_threshold() -> float:
    """``eta_1``: the chi-square(1) quantile at ``1 - ALPHA`` [-] (one comparison)."""
    return chi2_ppf(1.0 - ALPHA, 1)


def evidence_against_reidentified(v: "Verdict", J0: float, J_alt: float, first_weight: float,
                                  first_delta: float, first_std: float, delta: float,
                                  std: float) -> float:
    """The evidence [chi-square units] for the change ``v`` confirmed in a window of
    no-change objective ``J0``, against the hypothesis that an open episode was cause c'
    all along (docs/decision.md): the window's ``G_best`` less what c' present over the
    window explains (objective ``J_alt``, size ``delta`` +- ``std``), plus what c' cost in
    the episode's first window (``first_weight``: c''s posterior weight there relative to
    the cause chosen, so ``-2 ln`` of it is the difference of their evidence) and the
    disagreement of its two sizes (``first_delta`` +- ``first_std`` there; one change
    in both windows). Below ``eta`` the window needs no new change.
    """
    if not (first_weight > 0.0 and J_alt < J0):
        return math.inf
    var = first_std ** 2 + std ** 2
    apart = (delta - first_delta) ** 2 / var if var > 0 else math.inf
    return (v.statistic - (J0 - J_alt) / v.inflation - 2.0 * math.log(min(1.0, first_weight))
            + apart)


def material_change(valve: ValveParams, cause: str, floor_fraction: float) -> float:
    """The smallest change of ``cause``'s parameter that matters [SI unit of it].

    A flow-gain cause matters when it moves the steady-state flow by the model's
    stated accuracy ``floor_fraction`` (:func:`rcatool.model.faults.steady_flow_fraction`
    inverted: dP by ``dP ((1 + f)^2 - 1)``, the leak by ``f pc_nominal``, k by
    ``k (1 / (1 - f) - 1)``; through a nonlinear characteristic the leak and k that move
    the flow by ``f``, :func:`_characteristic_material_change`); friction when it changes
    by MIN_FRICTION_FRACTION; stiction when it takes the dead band beyond what a healthy
    valve's (``DEAD_BAND_HEALTHY_PERCENT``) can look like to the fit,
    :func:`healthy_band_reach` (at least MIN_FRICTION_FRACTION of its scale,
    :func:`rcatool.model.faults.change_bounds`, for a valve already beyond it).
    """
    f = floor_fraction
    param = CAUSES[cause].parameter
    if param == "mu":
        return MIN_FRICTION_FRACTION * valve.mu
    if param == "Fc":
        return _stiction_change_to(valve, healthy_band_reach(valve))
    if param == "dP":
        return valve.dP * ((1.0 + f) ** 2 - 1.0)
    if valve.characteristic != "linear":
        change = _characteristic_material_change(valve, param, f)
        if change is not None:
            return change
    if param == "pc":
        return f * valve.pc_nominal
    return valve.k * (1.0 / (1.0 - f) - 1.0)


def reference_change(valve: ValveParams, cause: str, flow_fraction: float) -> float:
    """The change of ``cause``'s parameter an examination must have been able to see [SI
    unit of it]: a doubling of friction (FRICTION_REFERENCE_FRACTION), a dead band of
    STICTION_REFERENCE_PERCENT, and for a flow-gain cause the change that moves the steady
    flow by ``flow_fraction`` (the detectors' tuned shift, :func:`material_change`)."""
    param = CAUSES[cause].parameter
    if param == "mu":
        return FRICTION_REFERENCE_FRACTION * valve.mu
    if param == "Fc":
        return _stiction_change_to(valve, STICTION_REFERENCE_PERCENT)
    return material_change(valve, cause, flow_fraction)


def healthy_band_reach(valve: ValveParams) -> float:
    """The largest dead band [% of travel] a stiction fit can report for a valve whose true
    band is still healthy: ``2 D_h - D_m`` (``D_h`` = DEAD_BAND_HEALTHY_PERCENT, ``D_m`` the
    model's band), at least ``D_h``.

    A stem stopped short on one side of its band crosses the whole band to stop short on
    the other side at the next reversal, so a healthy band ``D <= D_h`` steps the flow by
    ``D - D_m`` more than the model's band explains; a change fitted from an onset before
    that reversal starts the valve at the model's position and explains the step with a
    stop-short of half its band, hence a band of up to ``D_m + 2 (D - D_m)``. Where the
    baseline identified the band (``D_m`` = the true one) this is ``D_h``; where it did
    not (no reversal in it, ``D_m`` = 0) twice that."""
    d_m = dead_band_percent(valve)
    return max(2.0 * DEAD_BAND_HEALTHY_PERCENT - d_m, DEAD_BAND_HEALTHY_PERCENT)


def _stiction_change_to(valve: ValveParams, percent: float) -> float:
    """The Coulomb-friction change [N] that takes the valve's dead band to ``percent`` [% of
    travel], at least MIN_FRICTION_FRACTION of stiction's scale."""
    scale = change_bounds(valve)["stiction"][2]
    return max(coulomb_from_dead_band(valve, percent) - valve.coulomb_friction,
               MIN_FRICTION_FRACTION * scale)


def _characteristic_material_change(valve: ValveParams, param: str, f: float) -> float | None:
    """Through a nonlinear characteristic (model notes §7): the leak that raises the steady
    flow by the fraction ``f``, ``Aa (pc0 + pc_offset + delta) / k = X'`` with ``X'`` the
    travel passing ``(1 + f) F0`` (:func:`rcatool.model.actuator.valve_travel`), or the
    spring change that lowers it by ``f``, ``Aa (pc0 + pc_offset) / (k + delta) = X'`` at
    ``(1 - f) F0``; None where the characteristic cannot reach that flow (an end stop)."""
    u = valve.pc_nominal + valve.pc_offset
    F0 = float(valve_flow(valve.travel_nominal, valve))
    if param == "pc":
        X1 = valve_travel((1.0 + f) * F0, valve)
        change = X1 * valve.k / valve.Aa - u
    else:
        X1 = valve_travel((1.0 - f) * F0, valve)
        if X1 <= 0.0:
            return None
        change = valve.Aa * u / X1 - valve.k
    return change if math.isfinite(change) and change > 0.0 else None


# ---------------------------------------------------------------------- named checks

def started_after_alarm(fits: WindowFits, fit: CandidateFit, alarm_rel: int, dt: float,
                        kappa: float, eta1: float) -> str:
    """A change the data cannot place before the alarm (beyond the onset resolution) did
    not raise it: the detectors, re-armed after the alarm, will raise its own.

    Either its fitted onset is after the alarm, or the same change starting just after
    the alarm fits within eta_1 of it (a ramp's onset is its least determined
    parameter: a ramp that is still negligible at the alarm could as well start later).
    """
    late = alarm_rel + int(round(ONSET_RESOLUTION_S / dt))
    if fit.onset_index > late:
        return (f"the best-fitting change starts {(fit.onset_index - alarm_rel) * dt:.1f} s "
                "after the alarm (a later change, left to the re-armed detectors)")
    prob = fits.problem
    if prob is None or late >= prob.b - 1:
        return ""
    ci = CAUSE_IDS.index(fit.cause)
    _, J_late, _, _ = prob.fit_delta(ci, late - prob.a, fit.ramp_s / dt, start=fit.delta)
    if (J_late - fit.J) / kappa < eta1:
        return (f"the fitted {fit.cause} change could as well start after the alarm (a later "
                "change, left to the re-armed detectors)")
    return ""


def later_on_a_healthy_band(fits: WindowFits, valve: ValveParams, fit: CandidateFit,
                            alarm_rel: int, dt: float, kappa: float, eta1: float) -> str:
    """A friction change placed before the alarm may be a healthy dead band the model does not
    know plus a change after the alarm: the band is a nuisance of the change hypothesis too.

    A band the model lacks steps the flow at every reversal of the command; a friction
    change from before such a reversal imitates that step and, being friction too, the
    fault after it as well, so one change fitted from before the alarm explains both. The
    change is refitted on top of the healthy band there all along that best explains the
    window up to the alarm (:func:`best_healthy_band` there: under this hypothesis that
    stretch is fault-free, and over the whole window the fault would pull the band up),
    with its onset after the alarm; if that fits within eta_1 of the change fitted, the
    data cannot place the change before the alarm, as in :func:`started_after_alarm`. The
    band is replayed from its own start state all along, so it is at most what a healthy
    valve has, DEAD_BAND_HEALTHY_PERCENT (not :func:`healthy_band_reach`, the size a
    *change* fitted from the model's position can make of it)."""
    prob = fits.problem
    if prob is None or not fits.commands_moved or CAUSES[fit.cause].parameter != "Fc":
        return ""
    res = int(round(ONSET_RESOLUTION_S / dt))
    late, hi = alarm_rel + res, (prob.b - prob.a) - 1 - res
    if late > hi:
        return ""
    if dead_band_percent(valve) >= DEAD_BAND_HEALTHY_PERCENT:
        return ""
    _, band, ratio = best_healthy_band(prob.on_model(valve, late), valve,
                                       DEAD_BAND_HEALTHY_PERCENT)
    base = prob.on_model(with_dead_band(valve, band, ratio))
    after = best_abrupt(base, CAUSE_IDS.index(fit.cause), late, hi)
    if (after.J - fit.J) / kappa < eta1:
        return (f"a healthy dead band of {band:.2g} % of travel there all along and a "
                f"{CAUSES[fit.cause].title} from {(after.onset_index - alarm_rel) * dt:.1f} s "
                f"after the alarm fit the data as well as the change fitted from before it "
                "(a later change, left to the re-armed detectors)")
    return ""


def immaterial(valve: ValveParams, fit: CandidateFit, floor_fraction: float) -> str:
    """A change below the model's stated accuracy cannot be told from model error, however
    significant: it is not attributed to the valve."""
    cause = fit.cause
    if CAUSES[cause].parameter == "mu":
        if abs(fit.delta) < MIN_FRICTION_FRACTION * valve.mu:
            return (f"friction change {fit.delta:+.4g} N s/m is below "
                    f"{MIN_FRICTION_FRACTION:.0%} of nominal, within model accuracy")
        return ""
    if CAUSES[cause].parameter == "Fc":
        after = dead_band_percent(valve, dFc=fit.delta)
        reach = healthy_band_reach(valve)
        if max(after, dead_band_percent(valve)) < reach:
            return (f"the fitted dead band, {after:.2g} % of travel, is within what a healthy "
                    f"valve's (< {DEAD_BAND_HEALTHY_PERCENT:g} %) shows at a reversal of its "
                    f"moves (up to {reach:.2g} % against this model's band)")
        if abs(fit.delta) < MIN_FRICTION_FRACTION * change_bounds(valve)[cause][2]:
            return (f"dry-friction change {fit.delta:+.4g} N is below "
                    f"{MIN_FRICTION_FRACTION:.0%} of its scale, within model accuracy")
        return ""
    frac = steady_flow_fraction(valve, cause, fit.delta)
    if frac < floor_fraction:
        return (f"the change moves the steady flow by {frac:.2%}, below the model's "
                f"{floor_fraction:.1%} accuracy")
    return ""


def not_a_change_point(fits: WindowFits, fit: CandidateFit, kappa: float, eta1: float) -> str:
    """A change is a change *point* only if the data before its onset contradict it: when
    the same cause, present over the whole window, fits as well although the data
    before the onset would have shown the difference, the model was already wrong
    before the onset (a misfit, or a change older than the window)."""
    prob = fits.problem
    if prob is None:
        return ""
    ci = CAUSE_IDS.index(fit.cause)
    _, J_all, _, _ = prob.fit_delta(ci, 1, 0.0, start=fit.delta)
    if (J_all - fit.J) / kappa < eta1:
        return (f"the fitted {fit.cause} change fits the data before its onset as well (the "
                "model did not fit there either), so it is not a change that started in this "
                "stretch")
    return ""


#: The healthy dry friction the no-change hypothesis is replayed with: dead bands from the
#: model's band to :func:`healthy_band_reach` every HEALTHY_BAND_STEP_PERCENT [% of
#: travel], each at the Fs / Fc ratios of HEALTHY_RATIO_GRID (a healthy packing's 1-1.5,
#: :data:`rcatool.model.plant.DATASHEET_SD`'s note). A grid, because the objective is not
#: smooth in them: a stuck stem's response at a small reversal hinges on whether it
#: breaks away, so it is sharply curved and has several minima (15.6 chi-square units at
#: a true 0.7 % band against 24.0 at 0.75 % and 32.8 at 0.5 %), which a local search
#: from a coarse grid misses.
HEALTHY_BAND_STEP_PERCENT = 0.05
HEALTHY_RATIO_GRID = (1.0, 1.25, 1.5)
#: The best grid point is refined by a bounded scalar search (Brent) between its
#: neighbours, to this tolerance [% of travel] (the objective's ripple as stick-slip
#: events shift is about 0.001 units, far below what the refinement gains).
HEALTHY_BAND_XTOL_PERCENT = 0.005


def best_healthy_band(prob: FitProblem, valve: ValveParams,
                      reach: float | None = None) -> tuple[float, float, float]:
    """(the no-change objective at the best healthy dry friction, its dead band [% of
    travel], its Fs / Fc): the no-change hypothesis maximised over the valve's unknown
    healthy friction.

    The friction is the one nuisance of the valve not linear in the data, so it is
    replayed, not linearised: present all along (``FitProblem.objective_all_along``, each
    friction from its own start state) on the grid of HEALTHY_BAND_STEP_PERCENT and
    HEALTHY_RATIO_GRID (with the model's own ratio), the best point then refined in the
    band between its neighbours. A coarser grid under-maximises the no-change hypothesis
    and so confirms changes that a band between its points, or a stiffer breakaway,
    explains. ``reach``: the largest band tried [% of travel] (default
    :func:`healthy_band_reach`)."""
    return _best_band(prob, valve, healthy_band_reach(valve) if reach is None else reach)[:3]


#: The healthy bands a ranking profiles each hypothesis over reach this many of the prior's
#: 1-sigma from its mean (beyond it the prior's penalty, 9 chi-square units, outweighs
#: what a band could gain against the causes' differences).
BAND_PRIOR_REACH_SD = 3.0


def fit_at_healthy_band(prob: FitProblem, valve: ValveParams, changes,
                        starts=None) -> WindowFits:
    """:func:`rcatool.diagnosis.fits.fit_at` with the valve's healthy dry friction as a
    nuisance of every hypothesis, not of no change alone: each cause's fit (and no
    change) maximised over the dead band within its prior (``prob.prior``: a
    calibration's band and 1-sigma, else the data sheet's about the model's own band),
    with the prior's penalty ``((D - D_0) / sd_D)^2`` added to ``J`` as the linear
    nuisances' is. Each band is replayed present all along (from the start state it leaves
    at the window start, ``FitProblem.on_model``), on a grid of HEALTHY_BAND_STEP_PERCENT
    up to BAND_PRIOR_REACH_SD from the prior's mean, below :func:`healthy_band_reach`, at
    the model's Fs / Fc; then at each hypothesis's best band, Fs / Fc from
    HEALTHY_RATIO_GRID, with the data sheet's penalty about the model's ratio.

    A ranking by fits on the model's band alone ranks the band's misfit too: a band the
    model does not know stops the stem short of each command move, which a change that
    scales the travel (a spring, a pressure drop) imitates better than the offset of a
    leak, or the reverse (model.md sec. 7). The candidates carry their own band's fit
    (changes relative to the valve with that band); the result's ``problem`` is the best
    candidate's window."""
    d_m, r_m = dead_band_percent(valve), friction_ratio(valve)
    prior = prob.prior
    mean = d_m if prior is None or prior.dead_band is None else prior.dead_band
    sd = DATASHEET_SD["dead_band"] if prior is None else prior.dead_band_sd
    lo = max(0.0, mean - BAND_PRIOR_REACH_SD * sd)
    hi = min(healthy_band_reach(valve), mean + BAND_PRIOR_REACH_SD * sd)
    n = max(2, int(math.ceil((hi - lo) / HEALTHY_BAND_STEP_PERCENT)) + 1) if hi > lo else 0
    tried: set[tuple[float, float]] = set()
    # per hypothesis (a cause, or None: no change): (J with the penalty, band, its problem,
    # the fit); and every (band, ratio, J with the penalty) it was fitted at
    best: dict = {}
    profile: dict = {}

    def at(band: float, ratio: float) -> WindowFits | None:
        if (band, ratio) in tried:
            return None
        tried.add((band, ratio))
        p = prob if (band, ratio) == (d_m, r_m) else \
            prob.on_model(with_dead_band(valve, band, ratio))
        fits = fit_at(p, changes, starts)
        pen = (((band - mean) / sd) ** 2
               + ((ratio - r_m) / DATASHEET_SD["friction_ratio"]) ** 2)
        for key, J, f in [(None, fits.J0, None), *((f.cause, f.J, f) for f in fits.candidates)]:
            profile.setdefault(key, []).append((band, ratio, J + pen))
            if key not in best or J + pen < best[key][0]:
                best[key] = (J + pen, band, p, f)
        return fits

    base = at(d_m, r_m)
    for b in np.linspace(lo, hi, n):
        if abs(b - d_m) > 1e-9:
            at(float(b), r_m)
    # Fs / Fc at each hypothesis's best band, the band's own grid held at the model's ratio:
    # the ratio shapes the breakaway at a reversal, a change of the stop-short the band
    # makes, so the two are profiled one after the other (a third of the replays)
    for band in sorted({v[1] for v in best.values()}):
        if band > 0.0:
            for r in HEALTHY_RATIO_GRID:
                at(band, r)
    cands = tuple(replace(best[f.cause][3], J=best[f.cause][0]) for f in base.candidates)
    top = min(cands, key=lambda f: f.J)
    return replace(base, candidates=cands, J0=best[None][0], problem=best[top.cause][2],
                   problems={f.cause: best[f.cause][2] for f in cands},
                   band_profiles={f.cause: tuple(profile[f.cause]) for f in cands})


def profiled_base(fits: WindowFits, cause: str, valve: ValveParams,
                  kappa: float) -> tuple[float, float]:
    """(base, its 1-sigma) [N]: the Coulomb friction under a ``cause`` fit of
    :func:`fit_at_healthy_band` beyond ``valve``'s own. A stiction change fitted on top of
    a healthy band the model does not know is a change relative to that band, so the band
    is the change's base (``OpenEpisode.base``), and the change is as uncertain as the
    band is: the data after the onset fix the band and the change together (the same Fc),
    only the data before it split them. The 1-sigma is half the width, in Fc, of the
    bands whose fit (prior's penalty included) lies within ``kappa`` (one chi-square unit,
    inflated) of the best at the best Fs / Fc, at least half the grid's step
    (HEALTHY_BAND_STEP_PERCENT), as :func:`healthy_base` gives it. (0, 0) for the other
    causes and for fits on the model's band alone."""
    p = (fits.problems or {}).get(cause)
    if p is None or CAUSES[cause].parameter != "Fc":
        return 0.0, 0.0
    base = float(p.valve.coulomb_friction - valve.coulomb_friction)
    grid = (fits.band_profiles or {}).get(cause, ())
    if not grid:
        return base, 0.0
    J, band, ratio = min((Jb, b, r) for b, r, Jb in grid)
    near = [b for b, r, Jb in grid if r == ratio and Jb <= J + kappa]
    return base, _band_sd(near, HEALTHY_BAND_STEP_PERCENT, valve)


def _band_sd(near: list, step: float, valve: ValveParams) -> float:
    """[N] The 1-sigma of a healthy band profiled on a grid of ``step`` [% of travel]: half
    the width of the bands ``near`` the best (within kappa of it), at least half the step,
    in Coulomb friction (:func:`healthy_base`, :func:`profiled_base`)."""
    sd = max(0.5 * (max(near) - min(near)), 0.5 * step)
    return float(sd * coulomb_from_dead_band(valve, 1.0))


def _best_band(prob: FitProblem, valve: ValveParams, reach: float):
    """:func:`best_healthy_band`'s (J, band, ratio), with the grid's objectives
    ``{(band, ratio): J}`` and its step [% of travel]."""
    d_m = dead_band_percent(valve)

    def objective(band: float, ratio: float) -> float:
        return prob.objective_all_along(with_dead_band(valve, band, ratio))

    n = max(2, int(math.ceil(abs(reach - d_m) / HEALTHY_BAND_STEP_PERCENT)) + 1)
    bands = np.linspace(d_m, reach, n)[1:]
    ratios = sorted({friction_ratio(valve), *HEALTHY_RATIO_GRID})
    grid = {(float(b), r): objective(float(b), r) for r in ratios for b in bands}
    J, band, ratio = min((Jb, b, r) for (b, r), Jb in grid.items())
    step = abs(reach - d_m) / (n - 1)
    lo, hi = max(min(d_m, reach), band - step), min(max(d_m, reach), band + step)
    if hi - lo > HEALTHY_BAND_XTOL_PERCENT:
        res = minimize_scalar(lambda b: objective(b, ratio), bounds=(lo, hi), method="bounded",
                              options={"xatol": HEALTHY_BAND_XTOL_PERCENT})
        if res.fun < J:
            J, band = float(res.fun), float(res.x)
    return J, band, ratio, grid, step


def healthy_base(prob: FitProblem, valve: ValveParams, fit: CandidateFit,
                 kappa: float) -> tuple[float, float]:
    """(base, its 1-sigma) [N]: the part of a confirmed friction change that is the healthy
    band the model does not know, as the stretch before the change's onset shows it.

    A model without a healthy valve's band (DEAD_BAND_HEALTHY_PERCENT) fits a change of
    Fc relative to itself, so the true valve's healthy band is inside the change. Under
    the change hypothesis the window before the onset is fault-free: the band that best
    explains it there all along (:func:`best_healthy_band`, up to the healthy band) is the
    valve's healthy one, and the change is what came on top of it, if that band beats the
    model's own (none) by the one-comparison threshold eta_1. Its 1-sigma is half the
    width of the bands within ``kappa`` (one chi-square unit, inflated) of the best, on the
    grid at the best Fs / Fc (a stretch with no reversal leaves every band equally good:
    the whole range). (0, 0) for the other causes, on a model with dry friction (its band,
    calibrated or declared, is the one the change is relative to: a band searched from it
    upwards would bias every size up), or when the onset leaves no stretch before it."""
    if CAUSES[fit.cause].parameter != "Fc" or has_dry_friction(valve):
        return 0.0, 0.0
    d_m = dead_band_percent(valve)
    k = fit.onset_index - prob.a
    if k < 2:
        return 0.0, 0.0
    pre = prob.on_model(valve, k)
    J, band, ratio, grid, step = _best_band(pre, valve, DEAD_BAND_HEALTHY_PERCENT)
    J_model = pre.objective_all_along(valve)
    if (J_model - J) / kappa < rank_threshold():
        # the stretch does not show a band beyond the model's own (none) by the
        # one-comparison threshold (the grid holds only bands beyond it)
        J, band, ratio = min(J, J_model), d_m, friction_ratio(valve)
    # the grid's points within kappa at the ratio found, the model's own band among them
    near = [d_m] if J_model <= J + kappa else []
    near += [b for (b, r), Jb in grid.items() if r == ratio and Jb <= J + kappa]
    near.append(band)
    base = max(coulomb_from_dead_band(valve, band) - valve.coulomb_friction, 0.0)
    return float(base), _band_sd(near, step, valve)


def healthy_band(fits: WindowFits, valve: ValveParams, fit: CandidateFit, kappa: float,
                 eta: float) -> str:
    """A change is a fault only if it beats every healthy dead band the model does not know,
    present all along, by the threshold ``eta`` it must beat no change by: the band is a
    nuisance of the no-change hypothesis, which the rule maximises over its nuisances
    (such a band steps the flow at every reversal of the command, which a change at one
    of them imitates).

    The band is the one nuisance of the valve not linear in the data: the no-change
    hypothesis is replayed with the best band up to :func:`healthy_band_reach`
    (:func:`best_healthy_band`), there before the window too (so the stem starts where the
    moves before the window left it in that band), and when ``fit`` does not beat it by
    ``eta``, the window is judged again over a longer stretch (more reversals tell a band
    from a change)."""
    prob = fits.problem
    if prob is None or not fits.commands_moved or CAUSES[fit.cause].parameter == "Fc":
        return ""
    J_band, band, _ = best_healthy_band(prob, valve)
    gain = (J_band - fit.J) / kappa
    if gain < eta:
        return (f"a healthy dead band of {band:.2g} % of travel, there all along, explains "
                f"the data nearly as well as the {CAUSES[fit.cause].title} (evidence "
                f"{gain:.1f} for the change against the band, below the threshold {eta:.1f}; "
                "a band steps the flow at every reversal of the command)")
    return ""


def too_little_before(fits: WindowFits, fit: CandidateFit, kappa: float, eta1: float) -> bool:
    """The change-point test needs data before the onset that could tell the change from the
    same change present all along (for friction: command moves): the distance between
    the two hypotheses' transformed residuals, ``||w(Delta, t0) - w(Delta, start)||^2 /
    kappa``, must reach eta_1; else the window must reach further back."""
    prob = fits.problem
    if prob is None:
        return False
    ci = CAUSE_IDS.index(fit.cause)
    k = fit.onset_index - prob.a
    if k < int(round(ONSET_RESOLUTION_S / prob.ctx.dt)):
        return True
    rn = fit.ramp_s / prob.ctx.dt
    return prob.distance(ci, fit.delta, k, rn, fit.delta, 1) / kappa < eta1


def imitated_by(fits: WindowFits, ci: int, change: float, onsets, needed: float) -> str:
    """Why a window cannot tell a ``change`` of cause ``ci`` from none, as a clause of the
    reason: which nuisance imitates it (the model's constant, or the unlogged inlet, that
    explains the change's signature within its prior), or the noise alone.

    The change's evidence (:meth:`FitProblem.distance_without`, at each window-local onset
    of ``onsets``) is recomputed with each nuisance in turn taken as exact; a nuisance
    whose removal brings it to ``needed`` [chi-square units] (what a confirmation with
    probability POWER takes) is what hides the change. When none alone does but all
    together do, the model's uncertain constants together hide it; when even an exact
    model would not give ``needed``, the noise does (the sample period, the window's
    length and the moves bound it). Empty without a problem to replay."""
    prob = fits.problem
    if prob is None:
        return ""
    ev: dict = {}
    for k in onsets:
        for g, e in prob.distance_without(ci, change, _reference_onset(prob, k)).items():
            ev[g] = max(ev.get(g, 0.0), e)
    if not ev:
        return ""
    single = {g: e for g, e in ev.items() if g != "every"}
    g = max(single, key=single.get) if single else None
    if g is not None and single[g] >= needed:
        remedy = (f"log {prob.prior.inlet_tag} to tell them apart" if g == "inlet" else
                  f"known to within its uncertainty from the {prob.prior.source}; "
                  "rcatool calibrate on a longer healthy log narrows it")
        return f": {NUISANCE_TITLES[g]}, within its uncertainty, would look the same ({remedy})"
    if ev["every"] >= needed:
        most = sorted(single, key=single.get, reverse=True)[:2]
        return (": the model's uncertain constants together would look the same (most of all "
                + " and ".join(NUISANCE_TITLES[x] for x in most) + ")")
    return ": even an exact model would leave it within the noise here"


def required_evidence(eta: float) -> float:
    """The expected evidence (noncentrality) ``lambda`` at which a change is confirmed with
    probability POWER: ``G ~ chi2(1, lambda)``, so ``sqrt(lambda) = sqrt(eta) + z_POWER``."""
    return (math.sqrt(eta) + norm_isf(1.0 - POWER)) ** 2


def without_power(power: float, eta: float) -> bool:
    """A window that confirms nothing is only examined if a change the detectors look for
    would have been confirmed in it (with probability POWER)."""
    return power < required_evidence(eta)


#: The checks, with their one-line rationale, in the order they apply.
CHECKS = (
    ("started_after_alarm", started_after_alarm.__doc__.split("\n")[0]),
    ("later_on_a_healthy_band", later_on_a_healthy_band.__doc__.split("\n")[0]),
    ("too_little_before", too_little_before.__doc__.split("\n")[0]),
    ("not_a_change_point", not_a_change_point.__doc__.split("\n")[0]),
    ("immaterial", immaterial.__doc__.split("\n")[0]),
    ("healthy_band", healthy_band.__doc__.split("\n")[0]),
    ("without_power", without_power.__doc__.split("\n")[0]),
)


# ---------------------------------------------------------------------- the verdict

@dataclass(frozen=True)
class Verdict:
    """What the decision rule concluded about one window.

    ``kind``: ``confirmed`` (a change of ``best.cause``), ``dismissed`` (examined:
    no change that matters), ``undetermined`` (the data cannot tell), ``later``
    (the change found starts after the alarm), ``short`` (a change, but too
    little data before it in the window to call it one), ``older`` (a change that
    fits the whole window as well as from its onset: it began before the window,
    or the model misfits there) or ``weak`` (no change, but without the power to
    dismiss one); after ``short``, ``older`` or ``weak`` the caller judges a longer
    window if it can, else the window is undetermined.
    ``candidates`` are the causes' chosen fits (abrupt or ramp), best first, with their posterior ``score``;
    ``ambiguous_with`` the rivals the best cannot rule out. ``statistic`` is
    ``G_best``, ``threshold`` ``eta``, ``inflation`` ``kappa``, ``power`` the
    largest evidence a material change would have given [chi-square units].
    """

    kind: str
    reason: str
    best: CandidateFit | None
    candidates: tuple[CandidateFit, ...]
    ambiguous_with: tuple[str, ...]
    confidence: float
    statistic: float
    threshold: float
    inflation: float
    power: float

    def delta_std(self, fit: CandidateFit) -> float:
        """1-sigma of ``fit.delta`` with the variance inflation [its unit]."""
        return fit.delta_std * math.sqrt(self.inflation)


def _chosen(fits: WindowFits, kappa: float, pen: float) -> list[tuple[CandidateFit, float]]:
    """Per cause the abrupt or ramped fit, whichever scores better, with its score
    ``J / kappa`` (+ ``pen`` for a ramp)."""
    out = []
    for ab, rp in zip(fits.candidates, fits.ramps):
        s_ab = ab.J / kappa
        if rp is not None and rp.J / kappa + pen < s_ab:
            out.append((rp, rp.J / kappa + pen))
        else:
            out.append((ab, s_ab))
    return out


def _reference_evidence(fits: WindowFits, ci: int, onset: int, delta: float) -> float:
    """Evidence ``||w(delta) - w(0)||^2`` a change ``delta`` of cause ``ci`` starting at
    window-local sample ``onset`` would add against no change: the noncentrality of the
    test for that change, from its replayed signature (with dry friction the signature
    is not linear in the change: a stem stuck in its band absorbs part of it). Without a
    problem to replay, the abrupt fit's curvature times ``delta^2``."""
    prob = fits.problem
    if prob is None:
        return fits.candidates[ci].curvature * delta * delta
    return prob.distance(ci, delta, _reference_onset(prob, onset), 0.0)


def _reference_onset(prob: FitProblem, onset: int) -> int:
    """A reference change's onset kept inside the window: a sample after its first and
    two before its end, so the change has a sample before it and two to show in."""
    return int(min(max(onset, 1), prob.b - prob.a - 2))


def _unsampled_rivals(best: str, unsampled: Mapping[str, frozenset] | None,
                      moved: bool) -> set[str]:
    """The causes the log's sample period cannot separate from ``best`` (``unsampled``,
    under a moving command when ``moved``): what tells them apart is a transient shorter
    than a period (plant check, "lost at"), so a difference of J between them is the
    model's misfit or the commands' unknown timing, not evidence. They keep the best's
    evidence: in its candidate set, sharing its posterior weight."""
    if not unsampled:
        return set()
    pairs = unsampled.get("moving" if moved else "constant", frozenset())
    return {c for pair in pairs if best in pair for c in pair if c != best}


def decide(fits: WindowFits, valve: ValveParams, alarm_rel: int, n_onsets: float,
           floor_fraction: float, reference_fraction: float | None = None,
           evidence_from: int | None = None, friction_alarm: bool = False,
           block_s: float = CORRELATION_BLOCK_S,
           unsampled: Mapping[str, frozenset] | None = None) -> Verdict:
    """The verdict on a window (module doc).

    Parameters
    ----------
    fits : WindowFits
    valve : ValveParams
        The model the changes are relative to.
    alarm_rel : int
        The alarm's sample, window-local (a change must not start after it).
    n_onsets : float
        Distinct onsets the search could place a change at (the threshold's
        multiplicity is that times the number of causes).
    floor_fraction : float
        The model's stated accuracy as a fraction of the steady flow [-]: smaller
        changes are immaterial.
    reference_fraction : float, optional
        The flow change the detectors are tuned to see, as a fraction [-] (at least
        ``floor_fraction``, its default): the power of the test is its evidence
        for a change that large (a flow-gain cause; friction: a doubling) ...
    evidence_from : int, optional
        ... starting anywhere from where the detector's evidence starts (its onset
        estimate, window-local; default the alarm) to the alarm.
    friction_alarm : bool
        The alarm came from the friction (move) test: a dismissal must then also
        have had the power to see a doubling of friction; the level rules answer
        for the flow-gain causes.
    unsampled : mapping, optional
        The cause pairs the log's sample period cannot separate though a finer grid
        could, for a ``constant`` and a ``moving`` command
        (:func:`rcatool.model.check.lost_to_sampling`): such a rival of the best stays in
        the candidate set, with the best's evidence (see :func:`_unsampled_rivals`).
    """
    dt = fits.problem.ctx.dt if fits.problem is not None else 1.0
    n = max(fits.n, 1)
    eta = confirm_threshold(len(CAUSE_IDS) * n_onsets)
    eta1 = rank_threshold()
    best_J = min(min(c.J for c in fits.candidates),
                 min((r.J for r in fits.ramps if r is not None), default=math.inf))
    kappa = max(1.0, best_J / n)
    chosen = _chosen(fits, kappa, eta1)
    if fits.problem is not None:
        # the residual's correlation along the best change inflates its variance too
        top = min(chosen, key=lambda cs: cs[1])[0]
        kappa *= fits.problem.correlation_factor(top, max(1, int(round(block_s / dt))))
        chosen = _chosen(fits, kappa, eta1)
    null = fits.J0 / kappa
    stats = np.array([null - s for _, s in chosen])
    order = np.argsort(-stats, kind="stable")
    g = float(stats[order[0]])
    # the rivals the sample period cannot separate from the best share its evidence (the
    # ranking stays the evidence's own)
    tied = _unsampled_rivals(chosen[order[0]][0].cause, unsampled, fits.commands_moved)
    if tied:
        stats = np.array([g if f.cause in tied else s for s, (f, _) in zip(stats, chosen)])
    w = np.exp(0.5 * (stats - stats.max()))
    w /= w.sum()
    cands = tuple(replace(chosen[i][0], score=float(w[i])) for i in order)
    best = cands[0]
    rivals = tuple(cands[k].cause for k in range(1, len(cands))
                   if g - float(stats[order[k]]) < eta1)
    ref = max(floor_fraction, reference_fraction or 0.0)
    k_ev = alarm_rel if evidence_from is None else min(evidence_from, alarm_rel)

    # could a change of each cause the alarm asks about, of the size the detectors are
    # tuned to, starting anywhere the detector's evidence spans (its start, middle, the
    # alarm), have been confirmed? The weakest of them bounds what a dismissal claims.
    onsets = sorted({k_ev, (k_ev + alarm_rel) // 2, alarm_rel})
    seen = [(cid, ci) for ci, cid in enumerate(CAUSE_IDS)
            if not CAUSES[cid].needs_moving_command or (friction_alarm and fits.commands_moved)]
    per_cause = {cid: max(_reference_evidence(fits, ci, k, reference_change(valve, cid, ref))
                          for k in onsets) / kappa for cid, ci in seen}
    weakest = min(per_cause, key=per_cause.get)
    power = per_cause[weakest]

    def verdict(kind, reason):
        return Verdict(kind=kind, reason=reason, best=best, candidates=cands,
                       ambiguous_with=rivals, confidence=float(best.score), statistic=g,
                       threshold=eta, inflation=kappa, power=float(power))

    if g >= eta:
        why = (started_after_alarm(fits, best, alarm_rel, dt, kappa, eta1)
               or later_on_a_healthy_band(fits, valve, best, alarm_rel, dt, kappa, eta1))
        if why:
            return verdict("later", why)
        if n_onsets > 1:
            if too_little_before(fits, best, kappa, eta1):
                return verdict("short", f"too little data before the fitted {best.cause} change "
                                        f"to tell it from a model that did not fit")
            why = not_a_change_point(fits, best, kappa, eta1)
            if why:
                return verdict("older", why)
        why = immaterial(valve, best, floor_fraction)
        if why:
            return verdict("dismissed", why)
        if n_onsets > 1:
            # after immaterial: a change too small to matter is dismissed whatever explains it
            why = healthy_band(fits, valve, best, kappa, eta)
            if why:
                return verdict("older", why)
        return verdict("confirmed", "")
    if without_power(power, eta):
        if kappa > MISFIT_INFLATION:
            why = (f"the model does not fit this stretch (residual {math.sqrt(kappa):.1f} times "
                   "the baseline noise), so a change can be neither confirmed nor dismissed")
        elif (fits.window[1] - fits.window[0]) - alarm_rel < int(round(10.0 / dt)):
            why = ("too little data after the alarm to confirm or dismiss a change "
                   f"({((fits.window[1] - fits.window[0]) - alarm_rel) * dt:.1f} s)")
        else:
            why = (f"the data cannot tell a {CAUSES[weakest].title} of the size the detectors "
                   "look for from none here"
                   + imitated_by(fits, CAUSE_IDS.index(weakest),
                                 reference_change(valve, weakest, ref), onsets,
                                 required_evidence(eta) * kappa))
        # weak: a longer window (more data to pin the nuisances) may still tell
        return verdict("weak", why)
    return verdict("dismissed", f"no change beyond the nuisances (evidence {g:.1f} below the "
                                f"threshold {eta:.1f})")


def confirmation_index(prob: FitProblem, fit: CandidateFit, eta: float, kappa: float) -> int:
    """First window-local sample after ``fit``'s onset at which the data confirm it: the
    first end of growing windows (0.5 s after the onset, then 25 % longer each) at which its
    evidence against no change reaches ``eta`` (Delta refitted, onset and ramp kept);
    the window's end when none does before."""
    n = prob.b - prob.a
    dt = prob.ctx.dt
    ci = CAUSE_IDS.index(fit.cause)
    k = fit.onset_index - prob.a
    rn = fit.ramp_s / dt
    t = 0.5
    while True:
        e = k + max(2, int(round(t / dt)))
        if e >= n:
            return n - 1
        w0, _ = prob.wres(ci, 0.0, k, rn, stop=e)
        _, J, _, _ = prob.fit_delta(ci, k, rn, stop=e, start=fit.delta)
        if (float(w0 @ w0) - J) / kappa >= eta:
            return e - 1
        t *= 1.25


def isolation_index(prob: FitProblem, cands: tuple[CandidateFit, ...], alarm_rel: int,
                    lead: float) -> int | None:
    """First window-local sample after the alarm at which the final ranking is already clear.

    The candidates are re-fitted (Delta only, onset and ramp kept) on growing
    windows ending 0.2, 0.5, 1, 2.5, 6.25, ... s after the alarm; the isolation
    time is the first end at which the final top cause leads every rival by at
    least ``lead`` [chi-square units]. None when no end does.
    """
    if len(cands) < 2:
        return None
    n = prob.b - prob.a
    dt = prob.ctx.dt
    ends = []
    t = 0.2
    while True:
        e = alarm_rel + int(round(t / dt))
        if e >= n:
            break
        ends.append(e)
        t = {0.2: 0.5, 0.5: 1.0}.get(t, t * 2.5)
    ends.append(n)
    top = cands[0]
    for e in ends:
        scores = {}
        for c in cands:
            k = c.onset_index - prob.a
            if k >= e:
                continue
            ci = CAUSE_IDS.index(c.cause)
            _, s, _, _ = prob.fit_delta(ci, k, c.ramp_s / dt, stop=e, start=c.delta)
            scores[c.cause] = s
        if top.cause not in scores or len(scores) < 2:
            continue
        b = scores[top.cause]
        if all(v - b >= lead for kk, v in scores.items() if kk != top.cause):
            return prob.a + e - 1
    return None
