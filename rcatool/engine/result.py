"""From a finished engine to the plain :class:`rcatool.diagnosis.result.Diagnosis`.

A valve's status is honest (docs/decision.md):

* ``faulty`` when an episode is active at the end (its latest state);
* ``undetermined`` when any stretch could not be judged (the reasons and
  time ranges are listed), when the thresholds could not be set, when the
  flow reconstruction is ill-conditioned on most of the record, when the
  baseline itself looked faulty, when a cause could not be examined (stem
  friction and stiction show only in command moves large and many enough to
  reveal a doubling of friction or a 3 % dead band begun at any time more than
  YOUNG_CHANGE_S before the end, counted since the valve last settled: the
  baseline's end or the last repair; a constant command examines them not at
  all), or when the model
  fits the plant so loosely that the detectors are tuned coarser than the
  smallest fault the tool promises (:data:`PROMISED_FLOW_FRACTION`);
* ``healthy`` only when all of it was examined, for every cause, and no change
  was found.

For a record held in memory the whole-record traces the report draws are
computed here, after the verdicts, from the same rows (figures only).
"""

from __future__ import annotations

import numpy as np

from rcatool.diagnosis.observers import design_observer, run_rca_bank
from rcatool.diagnosis.result import Diagnosis, FrontEnd, ValveDiagnosis, ValveTraces
from rcatool.diagnosis.decision import (FRICTION_REFERENCE_FRACTION, STICTION_REFERENCE_PERCENT,
                                        confirm_threshold, required_evidence)
from rcatool.model.faults import CAUSE_IDS
from rcatool.model.friction import coulomb_from_dead_band, dead_band_percent, with_stiction
from rcatool.engine.episodes import (detection_of, episode_result, reported_candidates,
                                     root_cause_of)
from rcatool.engine.valve import MAX_ILL_FRACTION, Channel
from rcatool.engine.windows import FIT_AFTER_S

__all__ = ["diagnosis_of", "valve_verdict", "dataclass_dict", "PROMISED_FLOW_FRACTION",
           "YOUNG_CHANGE_S"]

#: The smallest steady-flow change a ``healthy`` verdict must have been able to see [-]: the
#: catalog's smallest moderate fault, a leak of 5 % of the nominal command, moves the flow of
#: a linear valve by 5 %. Detectors tuned coarser (a model that fits the plant loosely, e.g.
#: a thermowell lag the self-calibration could not pin) cannot claim a valve is healthy.
PROMISED_FLOW_FRACTION = 0.05


#: A change begun less than this before the end of the record [s] is judged by no verdict:
#: the fits size and name a change on FIT_AFTER_S of data after it.
YOUNG_CHANGE_S = FIT_AFTER_S


def _fmt_range(a: float, b: float) -> str:
    return f"{a:.1f}-{b:.1f} s"


def _after_baseline(ch: Channel) -> tuple[float, float]:
    """The stretch the detectors watched [s]: from the baseline's end to the last row."""
    t = ch.hist.a["t"]
    return (ch.baseline_end_s, float(t[ch.hist.n - 1])) if ch.hist.n else (0.0, 0.0)


def _since_settled(ch: Channel) -> tuple[float, float]:
    """The stretch a healthy verdict rests on [s]: from the baseline's end, or from the end
    of the last fault episode (its repair), to the last row."""
    a, b = _after_baseline(ch)
    return max([a] + [e.end_s for e in ch.episodes if e.end_s is not None]), b


def _time_of(ch: Channel, g: int) -> float:
    """Time [s] of global sample ``g`` (the record's rows are on one grid of step dt)."""
    t = ch.hist.a["t"]
    last = ch.hist.g0 + ch.hist.n - 1
    return float(t[ch.hist.n - 1]) - (last - g) * ch.dt


def _moves_unexamined(ch: Channel) -> tuple[list[tuple[float, float, str]], list[str]]:
    """(unexamined, notes): (from_s, to_s, why) for each cause that only command moves
    reveal and whose change could have begun, since the valve last settled
    (``Channel.settled``: the baseline's end or the last repair), with too few or too small
    moves behind it to show: a doubling of stem friction (the move test's CUSUM,
    :meth:`MoveTest.friction_shown`) or a dead band of STICTION_REFERENCE_PERCENT (its
    evidence, :meth:`MoveTest.stiction_evidence`, reaching what the decision rule needs to
    confirm it with probability POWER, Bonferroni over the causes and the moves).

    Both tests add evidence move by move, so the moves after a change's onset are what
    count, and a change begun in the last few moves has too few behind it. Onsets younger
    than YOUNG_CHANGE_S are outside every verdict's reach (the fits judge a change on that
    much data after it), so such a tail only gets a note saying from when; an older
    unexamined onset makes the range undetermined."""
    move = ch.move
    if move is None:
        return [], []
    a, b = _since_settled(ch)
    since = ("after the baseline" if ch.settled <= ch.baseline_end
             else "after the last fault episode ended")
    m, shown = move.friction_shown(FRICTION_REFERENCE_FRACTION * ch.chain.model.mu, ch.settled)
    if not m.size:
        still = f"the command did not move {since}"
        return [(a, b, f"stem friction not examined: {still}"),
                (a, b, f"stiction not examined: {still}")], []
    out, notes = [], []
    if move.stiction_step > 0:
        _, lam = move.stiction_evidence(ch.settled)
        k = np.arange(m.size, 0, -1)
        need = np.array([required_evidence(confirm_threshold(len(CAUSE_IDS) * n)) for n in k])
        stiction_lacking = lam < need
    else:
        stiction_lacking = np.zeros(m.size, dtype=bool)
    # the move test discounts every move's score by the spread the baseline's moves showed
    # (MoveTest.calibrate): where it did, that is part of why the moves cannot show a change
    scatter = (f"; the baseline's moves scattered {move.spread:.2g} times as much as the noise "
               "model says, and every move's evidence is discounted by that"
               if move.spread > 1.0 else "")
    for cause, bad, what in (("stem friction", ~shown, "a doubling of it"),
                             ("stiction", stiction_lacking,
                              f"a dead band of {STICTION_REFERENCE_PERCENT:g} % of travel")):
        j = np.flatnonzero(bad)
        if not j.size:
            continue
        j = int(j[0])
        n = m.size - j
        if j == 0:
            out.append((a, b, f"{cause} not examined: the command moves {since} ({n}) are "
                              f"too small or few to show {what}{scatter}"))
        else:
            t = _time_of(ch, int(m[j - 1]))
            why = (f"{cause} not examined after {t:.1f} s: the {n} command moves since are "
                   f"too small or few to show {what} begun then{scatter}")
            if t < b - YOUNG_CHANGE_S:
                out.append((t, b, why))
            else:
                notes.append(f"{why} (a change younger than {YOUNG_CHANGE_S:g} s is judged by "
                             "no verdict)")
    return out, notes


def valve_verdict(ch: Channel, baseline_faulty: bool) -> ValveDiagnosis:
    """The latest state of one valve, with its notes (module doc)."""
    notes = list(ch.notes)
    ended = [e for e in ch.episodes if e.end_s is not None]
    if ended:
        notes.append(f"{len(ended)} earlier fault episode(s) ended (see episodes)")
    for e in ch.episodes:
        if e.base or e.base_std:
            # the plant model lacks a healthy valve's band: the data before the onset gave it
            band = dead_band_percent(with_stiction(ch.nominal, e.base))
            sd = e.base_std / coulomb_from_dead_band(ch.nominal, 1.0)
            model = dead_band_percent(ch.nominal)
            if e.base:
                notes.append(f"the {e.cause} change from {e.onset_s:.1f} s is sized on top of "
                             f"a healthy dead band of {band:.2g} +- {sd:.2g} % of travel, which "
                             f"the data before it show (the plant model has {model:.2g} %)")
            else:
                notes.append(f"the {e.cause} change from {e.onset_s:.1f} s is relative to the "
                             f"plant model's {model:.2g} % dead band: the data before it show "
                             f"no healthy band beyond it, to +- {sd:.2g} % of travel (in the "
                             "change's 1-sigma)")
    if ch.dismissed:
        notes.append(f"{ch.dismissed} alarm(s) examined and dismissed: no change beyond what "
                     "the model's uncertain constants explain")
    und = tuple(ch.undetermined)
    for a, b, why in und:
        notes.append(f"not judged {_fmt_range(a, b)}: {why}")
    base = ch.flow
    common = dict(valve=ch.name, candidates=(), baseline=base, undetermined=und)
    if not ch.calibrated or (ch.oe is None and not (base is not None and base.scales)):
        notes.append("the baseline is too short to set thresholds: the valve was not examined")
        return ValveDiagnosis(status="undetermined", detection=None, root_cause=None,
                              notes=tuple(notes), **common)
    if ch.ill_fraction > MAX_ILL_FRACTION:
        notes.append(f"flow reconstruction ill-conditioned on {ch.ill_fraction:.0%} of the log "
                     "(inlet and fluid temperatures too close, or implausible flows)")
        return ValveDiagnosis(status="undetermined", detection=None, root_cause=None,
                              notes=tuple(notes), **common)
    if ch.active:
        ep = max(ch.active.values(), key=lambda e: e.detection_s)
        if len(ch.active) > 1:
            notes.append("more than one cause active: " + ", ".join(ch.active))
        return ValveDiagnosis(status="faulty", detection=detection_of(ep),
                              root_cause=root_cause_of(ch.nominal, ep), notes=tuple(notes),
                              **{**common, "candidates": reported_candidates(ep)})
    if und:
        return ValveDiagnosis(status="undetermined", detection=None, root_cause=None,
                              notes=tuple(notes), **common)
    unexamined, young = _moves_unexamined(ch)
    unexamined = tuple(unexamined)
    notes += young
    for a, b, why in unexamined:
        notes.append(f"{why} ({_fmt_range(a, b)}); no change of the other causes was found")
    if baseline_faulty:
        notes.append("the baseline looks faulty, so the thresholds may hide a fault that "
                     "started there: healthy cannot be claimed")
    if ch.reference_fraction > PROMISED_FLOW_FRACTION:
        # coarse thresholds: a promised fault could pass unseen
        why = (f"the detectors are tuned to changes of more than "
               f"{100.0 * ch.reference_fraction:.1f} % of the nominal flow, coarser than the "
               f"{100.0 * PROMISED_FLOW_FRACTION:g} % of the smallest fault the tool promises: "
               f"{_coarseness(ch)}")
        span = _after_baseline(ch)
        notes.append(f"{why} ({_fmt_range(*span)}); no change was found")
        unexamined = unexamined + ((span[0], span[1], why),)
    if unexamined or baseline_faulty:
        return ValveDiagnosis(status="undetermined", detection=None, root_cause=None,
                              notes=tuple(notes), **{**common, "undetermined": und + unexamined})
    # what "healthy" covers: changes the detectors are tuned to see (a model that fits the
    # plant poorly widens the thresholds, and a smaller fault would pass unseen)
    notes.append(f"examined for every cause: no change of more than "
                 f"{100.0 * ch.reference_fraction:.1f} % of the nominal flow, the smallest the "
                 "detectors are tuned to here")
    return ValveDiagnosis(status="healthy", detection=None, root_cause=None,
                          notes=tuple(notes), **common)


#: A scatter's upper bound this many times its estimate is named with the baseline's
#: sample count (the 99 % bound of a std from 30 samples is 1.4 times the estimate).
FEW_SAMPLES_BOUND = 1.25


def _coarseness(ch) -> str:
    """What sets the detectors' tuned change above the promise, and what would lower it.

    The tuned change is the larger of the accuracy floor (the settings' floor, or the
    historian's compression deviation, :func:`rcatool.diagnosis.detection.compression_floor`)
    and the output-error rule's decidable step (``CusumModel.step_shift``) over the
    reading's sensitivity to the flow. That step is the baseline residual's scatter times
    the rule's reference, and a drift tracker that absorbs a step within a few samples
    (coarse sampling) multiplies the reference by ``step_kappa / kappa``: the scatter is
    named where it alone exceeds the promise, the tracker wherever it multiplies the
    reference, each with its remedy."""
    oe, sens = ch.oe, ch.sensitivity
    if oe is None or sens <= 0 or ch.floor_fraction >= oe.step_shift / sens:
        if ch.compression_fraction >= ch.floor_fraction:
            return (f"the historian's compression deviation ({ch.compression_K:.3g} K) allows "
                    "a change of that size (the archived points, or a tighter deviation, "
                    "would show smaller changes)")
        return "the detection floor the settings give"
    parts = []
    factor = oe.step_kappa / oe.kappa if oe.step_kappa else 1.0
    noise_fraction = oe.step_shift / sens / factor
    if noise_fraction > PROMISED_FLOW_FRACTION:
        advice = ["calibrate the plant on a healthy log, or on a longer one if it was: "
                  "rcatool calibrate"]
        few = ""
        if oe.spread > 0 and oe.bound / oe.spread >= FEW_SAMPLES_BOUND:
            few = f", bounded at {oe.bound:.2g} K from {oe.n} baseline samples"
            advice.append("a longer healthy baseline tightens the bound")
        if oe.sigma_w > oe.bound * (1.0 + 1e-9):
            few += f", raised to the rule's accuracy floor of {oe.sigma_w:.2g} K"
        if ch.chain.ramp:
            advice.append(f"at this {ch.dt:g}-s sample period each command move is known only "
                          "to within a period, and an export on a finer grid, or the archived "
                          "points, would show smaller changes")
        parts.append(f"the model fits this plant loosely: its temperature residual over the "
                     f"baseline scatters {oe.spread:.2g} K{few} ({'; '.join(advice)})")
    if factor > 1.0:
        unlogged = ch.prior.inlet is not None
        follows = "the unlogged inlet temperature's wander" if unlogged else "slow drift"
        remedy = (f"log {ch.prior.inlet_tag}, or export on a finer grid" if unlogged
                  else "an export on a finer grid would leave it more samples")
        parts.append(f"the drift tracker that follows {follows} absorbs a step within a few "
                     f"samples at this {ch.dt:g}-s sample period, so a step is decided only "
                     f"at {factor:.1f} times the size the scatter alone allows ({remedy})")
    if not parts:
        parts.append(f"the temperature residual over the baseline scatters {oe.spread:.2g} K")
    return "; and ".join(parts)


def _traces(engine, log) -> tuple[dict, FrontEnd]:
    """Whole-record traces of a record held in memory (NaN where no row was analysed)."""
    from rcatool.diagnosis.frontend import smooth_record
    n = len(log)
    est = engine.estimator[0]
    sm = smooth_record(log, engine.plant, est, engine.s.min_drive_K)
    traces = {}
    for ch in engine.channels:
        A = ch.hist.a
        t = np.asarray(A["t"][0:ch.hist.n])
        idx = np.rint((t - float(log.time_s[0])) / log.dt).astype(np.int64)
        keep = (idx >= 0) & (idx < n)

        def whole(key, shape=()):
            out = np.full((n,) + shape, np.nan)
            out[idx[keep]] = np.asarray(A[key][0:ch.hist.n])[keep]
            return out

        F_s = sm["Fp" if ch.j == 0 else "Fu"]
        rca = None
        vd_active = max(ch.active.values(), key=lambda e: e.detection_s) if ch.active else None
        if vd_active is not None:
            kd = int(np.searchsorted(log.time_s, vd_active.detection_s))
            X = whole("X:" + ch.name, (2,))
            if 0 <= kd < n and np.all(np.isfinite(X[kd])):
                design = design_observer(ch.nominal, log.dt, speedup=engine.s.observer_speedup)
                rca = run_rca_bank(design, log.signals[ch.cmd] + ch.nominal.pc_offset, F_s, kd,
                                   (float(X[kd, 0]), float(X[kd, 1])), gamma=engine.s.gamma)
        traces[ch.name] = ValveTraces(
            F_tilde=F_s, F_hat=whole("Fh:" + ch.name), residual=whole("e:" + ch.name),
            ok=sm["ok"][ch.j], threshold=ch.flow, rca=rca,
            F_causal=whole("F" + ch.own[1] + "_c"), T_residual=whole("eT:" + ch.name),
            move_test=tuple(sorted(ch.move.moves.items())) if ch.move is not None else None,
            fit_window=ch.last_fit_window)
    front = FrontEnd(Tp_smooth=sm["Tp"], Tu_smooth=sm["Tu"], Fp=sm["Fp"], Fu=sm["Fu"],
                     estimator=engine.estimator)
    return traces, front


def diagnosis_of(engine, info, settings_dict: dict, log=None) -> Diagnosis:
    """The Diagnosis of a finished engine: ``info`` is the record (a LogData held in memory,
    given again as ``log`` for its whole-record traces, or a RecordInfo)."""
    valves, episodes = [], []
    for ch in engine.channels:
        episodes.extend(episode_result(ch.name, ch.nominal, ep) for ep in ch.episodes)
        valves.append(valve_verdict(ch, engine.baseline_faulty))
    episodes.sort(key=lambda e: e.onset_s)
    warnings = list(info.warnings) + engine.hold.notes() + engine.warnings
    settings_dict = {**settings_dict, "drift_model": engine.drift.name if engine.drift else None,
                     "nuisance_prior": [dataclass_dict(ch.prior) for ch in engine.channels]}
    if log is not None and engine.keep_all:
        traces, front = _traces(engine, log)
        timeline = None
    else:
        traces, front, timeline = {}, None, engine.env.timeline()
    return Diagnosis(log=info, plant=engine.plant, settings=_SettingsView(settings_dict),
                     valves=tuple(valves), traces=traces, front=front,
                     warnings=tuple(warnings), baseline=engine.baseline_span,
                     extra={"calibration": engine.calibration.summary(),
                            "estimator": engine.estimator,
                            "compression_deviation": engine.compression,
                            "commands_between_samples": engine.s.command_path(engine.dt)},
                     episodes=tuple(episodes), timeline=timeline)


def dataclass_dict(x) -> dict:
    """A frozen dataclass as a plain dict (for the report's settings)."""
    import dataclasses
    return dataclasses.asdict(x)


class _SettingsView:
    """What Diagnosis.settings offers a report: ``to_dict()`` and attribute access."""

    def __init__(self, d: dict):
        self._d = d

    def to_dict(self) -> dict:
        return dict(self._d)

    def __getattr__(self, name):
        try:
            return self._d[name]
        except KeyError:
            raise AttributeError(name) from None

