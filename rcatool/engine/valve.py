"""One valve inside the engine: its chain, its detectors, its alarms' verdicts and episodes.

Per block of rows (:meth:`Channel.block`): the valve's chain
(:class:`rcatool.diagnosis.chain.ValveChain`) runs over the rows; once the
baseline is complete the detectors are calibrated on it; then the detectors
scan the new rows (:data:`rcatool.diagnosis.detection.BUDGET`). An alarm waits
until FIT_AFTER_S of data follow it (or the segment or record ends), then the
decision rule (:mod:`rcatool.diagnosis.decision`) judges the window around it:

* **confirmed**: a change of a cause opens an episode or grows an active one
  (:mod:`rcatool.engine.episodes`); the valve's model takes the change, the
  chain restarts from the observer's state at the window's end and the
  detectors re-arm against the new model there;
* **dismissed** or **later**: the model stands up to the alarm; the detectors
  re-arm just after it, so a later change gets its own alarm;
* **undetermined**: the data could not tell; the window is recorded with the
  reason, and the detectors re-arm after it.

Every index is a global sample of the record and every state lives here or
in arrays, so the verdicts do not depend on how the record was chunked.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from rcatool.diagnosis.chain import DriftModes, ValveChain, initial_travel
from rcatool.diagnosis.decision import (ONSET_RESOLUTION_S, Verdict, confirmation_index,
                                        decide, evidence_against_reidentified,
                                        fit_at_healthy_band, healthy_base, isolation_index,
                                        profiled_base, rank_threshold, reference_change)
from rcatool.diagnosis.detection import (CUSUM_CLIP, Alarm, CusumModel, FlowThresholds,
                                         compression_floor, covering_threshold, cusum_chunk,
                                         fit_cusum, fit_flow_thresholds, median_chunk)
from rcatool.diagnosis.fits import (ONSET_SEARCH_S, PREROLL_MAX_S, FitProblem,
                                    fit_quasi_static, fit_window, window_start_state)
from rcatool.diagnosis.movetest import MoveArrays, MoveTest
from rcatool.diagnosis.nuisance import NuisancePrior
from rcatool.diagnosis.result import EpisodeWindow, TrendPoint
from rcatool.diagnosis.settings import DiagnoseSettings
from rcatool.diagnosis.slowdrift import SlowDetector, fit_slow
from rcatool.diagnosis.window import smoothed_other_input, stretch_context
from rcatool.engine.coverage import Coverage
from rcatool.engine.episodes import (REPAIR_FRACTION, OpenEpisode, candidates_of, grow,
                                     refine_onset)
from rcatool.model.actuator import command_moved
from rcatool.model.check import lost_to_sampling
from rcatool.model.faults import CAUSE_IDS
from rcatool.model.plant import Plant
from rcatool.model.process import flow_sensitivity
from rcatool.signal.noise import MIN_NOISE_SAMPLES, fit_ar, robust_spread, whitened

__all__ = ["Channel", "NoiseModel", "FIT_BEFORE_S", "FIT_AFTER_S",
           "FIT_MAX_BEFORE_S", "SLOW_WINDOW_S", "HISTORY_S"]

#: A fit window reaches this long before the alarm [s] ...
FIT_BEFORE_S = 60.0
#: ... and this long after it [s] (the data that size and name the change).
FIT_AFTER_S = 120.0
#: ... and at least this long before the detector's own onset estimate, or before a
#: stretch the rule could not judge [s] (a healthy stretch to compare with) ...
FIT_MARGIN_S = 20.0
#: ... but never more than this before the alarm [s] (slow-drift alarms: SLOW_WINDOW_S).
FIT_MAX_BEFORE_S = 600.0
SLOW_WINDOW_S = 1200.0
#: A change is fitted with at least this much data after its onset [s].
MIN_AFTER_ONSET_S = 1.0
#: History kept for the fits, re-scans and move windows [s] (covers every window).
HISTORY_S = 1800.0
#: Smallest persistent temperature shift the output-error CUSUM is tuned to [K] ...
OE_FLOOR_K = 0.005
#: ... and at least this fraction of the baseline residual's spread (a calibrated model is
#: right to about the noise level, not to the whitened noise's resolution).
OE_FLOOR_SPREAD = 1.0
#: An open abrupt episode whose first window left rivals in its candidate set is ranked
#: again on that window extended by this much more data [s] (as much as it had after its
#: alarm) ...
REVIEW_FIRST_S = FIT_AFTER_S
#: ... and again each time the extension has doubled, while it stays within the longest
#: window a fit takes [s] (so at most four times, 120-960 s after the first window; the
#: history holds every such window: FIT_MAX_BEFORE_S + 960 s < HISTORY_S).
REVIEW_MAX_S = SLOW_WINDOW_S
#: The whitened noise std the fits assume is at least this [K] (the replay's accuracy).
NOISE_FLOOR_K = 1e-4
#: A valve whose flow reconstruction is ill-conditioned on more than this fraction of
#: the examined samples cannot be judged.
MAX_ILL_FRACTION = 0.5


@dataclass(frozen=True)
class NoiseModel:
    """Whitening AR model and whitened noise std [K] of a valve's temperature residual."""

    phi: np.ndarray
    sigma: float


@dataclass
class Pending:
    """An alarm waiting for its data."""

    alarm: Alarm
    confirm: int        # global sample at which the window ends (at the latest)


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


class Channel:
    """One valve's part of the engine (module doc).

    Parameters
    ----------
    j : int
        Valve index (0 process, 1 utility).
    plant : Plant
        The plant as diagnosed (calibrated if it was).
    dt : float
        Sample period [s].
    estimator : dict
        Per fluid the tuned derivative-estimator model.
    settings : DiagnoseSettings
    drift : DriftModes
    warm_n : int
        Start-up samples after each (re)start.
    baseline_end : int
        Global sample where the baseline ends.
    prior : NuisancePrior
    keep_traces : bool
        Keep per-move scores and the other records a whole-record figure needs.
    compression_K : float
        Bound of the historian's compression error in the valve's temperature residual
        [K] (0: none); every level rule and the decision rule's accuracy floor allow
        for it (:func:`rcatool.diagnosis.detection.compression_floor`).
    """

    def __init__(self, j: int, plant: Plant, dt: float, estimator: dict,
                 settings: DiagnoseSettings, drift: DriftModes, warm_n: int, baseline_end: int,
                 prior: NuisancePrior, keep_traces: bool, compression_K: float = 0.0):
        valve = plant.valves[j]
        self.j, self.plant, self.dt, self.s = j, plant, dt, settings
        self.name = valve.name
        self.nominal = valve
        self.est = estimator
        self.prior = prior
        self.chain = ValveChain(j, valve, plant.process, dt, estimator[("Tp", "Tu")[j]],
                                settings.kernel_step_s, settings.observer_speedup, drift,
                                warm_n, settings.drift_window_s, ramp=settings.ramps(dt))
        self.own, self.other = self.chain.own, self.chain.other
        self.cmd = valve.command_column
        self.warm_n = warm_n
        # after a restart the detectors wait for the chain to settle and for a stretch a
        # fit window can compare a change with (an alarm before it could not be judged)
        self.settle_n = warm_n + int(round(FIT_MARGIN_S / dt))
        self.baseline_end = baseline_end
        self.baseline_end_s = -np.inf   # its time [s], once the baseline is in
        self.settled = 0                # global sample since which no episode ended
        self.keep_traces = keep_traces
        self.hist = None                # set by the engine (rcatool.engine.history.History)
        self.flow: FlowThresholds | None = None
        # the median rule's thresholds now [m^3/s]: the baseline's, raised to cover the
        # excursions of dismissed alarms
        self.med_thr = np.zeros(0)
        self.oe: CusumModel | None = None
        self.noise: NoiseModel | None = None
        self.slow = None
        self.move: MoveTest | None = None
        self.calibrated = False
        self.cond_ref: float | None = None
        self.reference_fraction = settings.detection.floor_fraction
        self.compression_K = compression_K
        self._unsampled: dict | None = None
        # the model's accuracy as a fraction of the nominal flow: the stated one, raised to
        # the compression allowance once the baseline gives the reading's flow sensitivity
        self.floor_fraction = settings.detection.floor_fraction
        self.compression_fraction = 0.0   # the compression allowance's part of it
        self.sensitivity = 0.0            # the reading's steady sensitivity [K per flow fraction]
        self.pending: Pending | None = None
        self.review: Review | None = None
        self.begin = 0                  # first global sample the detectors may look at
        # first sample of a stretch the rule could not judge and the detectors then skipped
        # (None: everything before the current alarm was accepted)
        self.unjudged_from: int | None = None
        self.floor_g = 0                # no fit window starts before this global sample
        self.episodes: list[OpenEpisode] = []
        self.active: dict[str, OpenEpisode] = {}
        self.coverage = Coverage(self.dt)
        self.dismissed = 0
        self.notes: list[str] = []
        self.examined = 0               # samples after the baseline seen by the detectors
        self.ill = 0                    # ... of which the reconstruction was ill-conditioned
        self.last_fit_window: tuple[float, float] | None = None

    def n(self, seconds: float) -> int:
        """Samples in ``seconds``."""
        return int(round(seconds / self.dt))

    # rows ------------------------------------------------------------------------
    def restart(self, i: int, *, segment: bool) -> None:
        """Restart the chain at history row ``i`` (a segment start, or a model change)."""
        A = self.hist.a
        kf = np.array([A[self.own + "_kf0"][i], A[self.own + "_kf1"][i],
                       A[self.own + "_kf2"][i]])
        T = float(A[self.own + "_c"][i])
        g = self.hist.g0 + i
        if segment:
            F = A["F" + self.own[1] + "_c"][i:i + 20]
            x = initial_travel(self.chain.model, A[self.cmd][i:i + 20] + self.chain.pc_offset,
                               F, self.dt)
            self.begin = max(self.begin, g + self.settle_n)
        else:
            x = (float(A["X:" + self.name][i, 0]), float(A["X:" + self.name][i, 1]))
        # the observer state at a restart is the old chain's: the new model's observer
        # settles first, and no fit window starts before it has
        self.floor_g = g + self.warm_n
        self.chain.restart(x, T, kf)

    def block(self, keep: int, rows: dict, new_segment: bool) -> None:
        """Take one block of rows (this valve's arrays), run the chain and the detectors."""
        h = self.hist
        n = len(rows["t"])
        if new_segment and (self.pending is not None or self.review is not None):
            self.settle()    # the segment ended: judge what waits on the data it has
        h.append(rows, keep if self.calibrated else max(keep, self.baseline_end + 1))
        lo, hi = h.n - n, h.n
        if new_segment:
            self.restart(lo, segment=True)
        self.chain.run(h.a, lo, hi)
        scan_from = lo
        if not self.calibrated and h.g0 + hi >= self.baseline_end:
            self._calibrate()
            scan_from = max(0, self.baseline_end - h.g0)
        if self.calibrated:
            self._count(lo, hi)
            self._scan(scan_from, hi)

    def settle(self) -> None:
        """The record or the segment ended: judge the waiting alarm on the data it has, and
        re-scan what its verdict leaves to the detectors, until no alarm waits."""
        if not self.calibrated:
            return
        h = self.hist
        end = h.n
        while self.pending is not None:
            self._confirm(end - 1, end)
            self._scan(self.begin - h.g0, end)
        if self.review is not None:
            # ranked on what the record (or segment) holds after the last ranking
            if h.g0 + end - 1 > self.review.ranked_to:
                self._review(end - 1, end)
            self.review = None

    def _count(self, lo: int, hi: int) -> None:
        g0 = self.hist.g0
        lo = max(lo, self.baseline_end - g0)
        if hi > lo:
            F = self.hist.a["F" + self.own[1] + "_c"][lo:hi]
            self.examined += hi - lo
            self.ill += int(np.count_nonzero(~np.isfinite(F)))

    # calibration of the detectors ---------------------------------------------------
    def _calibrate(self) -> None:
        """The detectors' thresholds and the fits' noise model from the baseline rows."""
        s = self.s
        h = self.hist
        lo = self.warm_n - h.g0
        hi = self.baseline_end - h.g0
        A = h.a
        self.baseline_end_s = float(A["t"][hi - 1])
        self.settled = self.baseline_end
        cond = self._conditioning(lo, hi)
        fin = cond[np.isfinite(cond)]
        self.cond_ref = float(np.median(fin)) if fin.size else None
        e = self._flow_residual(lo, hi)
        eT = np.asarray(A["eT:" + self.name][lo:hi])
        raw = np.asarray(A["eTr:" + self.name][lo:hi])
        # the reading's steady sensitivity to the valve's flow [K per flow fraction]
        proc = self.plant.process
        other = np.asarray(A[self.other][lo:hi])
        sens = abs(flow_sensitivity(
            self.nominal.flow_nominal, proc.Vp if self.j == 0 else proc.Vu,
            proc.a if self.j == 0 else proc.b, float(np.nanmedian(np.asarray(
                A["Tin:" + self.name][lo:hi]))), float(np.nanmedian(other))))
        comp_K, comp_frac = compression_floor(self.compression_K, sens)
        self.floor_fraction = max(s.detection.floor_fraction, comp_frac)
        floor = self.floor_fraction * self.nominal.flow_nominal
        self.flow = fit_flow_thresholds(e, self.warm_n, self.dt, floor, s.detection,
                                        self.chain.step_response("flow"))
        self.med_thr = np.array([x.threshold for x in self.flow.scales])
        spread = robust_spread(eT)
        self.oe = fit_cusum(eT, self.dt, max(OE_FLOOR_K, OE_FLOOR_SPREAD * spread, comp_K),
                            s.detection.rate("output_error"),
                            self.chain.step_response("temperature"))
        fin = eT[np.isfinite(eT)]
        if fin.size >= MIN_NOISE_SAMPLES:
            phi = self.oe.phi if self.oe is not None else fit_ar(eT)
            w, ok = whitened(np.ascontiguousarray(eT - np.median(fin)), phi)
            self.noise = NoiseModel(phi=phi, sigma=max(robust_spread(w[ok]), NOISE_FLOOR_K))
        self.slow = None
        sm = fit_slow(raw, self.dt, s.slow_block_s, s.detection.rate("slow_drift"), comp_K)
        if sm is not None:
            self.slow = SlowDetector(sm)
        if self.oe is not None:
            proc = self.plant.process
            self.move = MoveTest(self.chain.model, self.dt, self.oe.phi, self.oe.sigma_w,
                                 s.detection.rate("move_test"), self.chain.nsub,
                                 proc.Vp if self.j == 0 else proc.Vu,
                                 proc.a if self.j == 0 else proc.b, proc.sensor_tau,
                                 keep_scores=self.keep_traces,
                                 stiction_step=reference_change(self.chain.model, "stiction",
                                                                self.floor_fraction),
                                 ramp=self.chain.ramp,
                                 tracked=self.chain.move_residual_tracked)
            self.move.reset(self.warm_n)
            self.move.calibrate(A[self.cmd], h.g0, self.baseline_end, self._move_arrays)
        # the flow change the output-error rule is tuned to see [fraction of nominal]: a
        # window that could not confirm one that large cannot dismiss an alarm either
        self.reference_fraction = max(self.floor_fraction,
                                      self.oe.step_shift / sens if self.oe and sens > 0 else 0.0)
        self.sensitivity, self.compression_fraction = sens, comp_frac
        if not self.flow.scales and self.oe is None:
            self.notes.append("baseline too short to set thresholds; not diagnosed")
        self.calibrated = True
        # the baseline is healthy by assumption (and checked for a change-point): the
        # detectors watch what follows it
        self._reset_detectors(self.baseline_end)

    def _reset_detectors(self, at: int, model_changed: bool = False) -> None:
        """Fresh detector states; the detectors look at global samples from ``at`` on
        (``model_changed``: the slow detector learns its centre again)."""
        self.begin = at
        sc = self.flow.scales if self.flow is not None else ()
        wmax = max((x.window_n for x in sc), default=1)
        self.med = (np.array([x.center for x in sc]), self.med_thr.copy(),
                    np.array([x.window_n for x in sc], dtype=np.int64),
                    np.zeros((len(sc), wmax), dtype=np.int64),
                    np.zeros((len(sc), 5), dtype=np.int64), np.zeros(len(sc), dtype=np.int64))
        self.cus = {}
        for key, m in (("cusum", self.flow.cusum if self.flow is not None else None),
                       ("output_error", self.oe)):
            if m is not None:
                self.cus[key] = [(m, kappa, h, shift, np.zeros(5), np.zeros(max(1, len(m.phi))))
                                 for kappa, h, shift in m.references]
        if self.slow is not None:
            self.slow.reset(relearn=model_changed)
        if self.move is not None:
            self.move.reset(at)

    # detection ------------------------------------------------------------------------
    def _scan(self, lo: int, hi: int) -> None:
        h = self.hist
        pos = max(lo, self.begin - h.g0)
        while True:
            if self.pending is not None:
                c = self.pending.confirm - h.g0
                if c >= hi:
                    return
                self._confirm(c, hi)
                pos = self.begin - h.g0
                continue
            end = hi
            if self.review is not None:
                r = self.review.due - h.g0
                if r < pos:     # every row up to the review's end scanned, no alarm waiting
                    self._review(r, hi)
                    pos = max(pos, self.begin - h.g0)
                    continue
                end = min(hi, r + 1)
            if pos >= end:
                return
            alarm = self._detect(pos, end)
            if alarm is None:
                if end >= hi:
                    return
                pos = end
                continue
            self.pending = Pending(alarm, alarm.alarm_index + self.n(FIT_AFTER_S))
            pos = end

    def _detect(self, lo: int, hi: int) -> Alarm | None:
        """The earliest alarm of the valve's rules over history rows [lo, hi)."""
        A = self.hist.a
        g0 = self.hist.g0
        found = []
        e = self._flow_residual(lo, hi)
        centers, thr, win, ring, counts, run = self.med
        if win.size:
            j, i = median_chunk(e, centers, thr, win,
                                self.s.detection.persist, ring, counts, run)
            if j >= 0:
                sc = self.flow.scales[j]
                found.append(Alarm(index=g0 + lo + i,
                                   alarm_index=g0 + lo + i + self.s.detection.persist - 1,
                                   rule="median", threshold=float(self.med_thr[j]), unit="m^3/s",
                                   scale_s=sc.window_s))
        for key, refs in self.cus.items():
            x = np.ascontiguousarray(e if key == "cusum" else A["eT:" + self.name][lo:hi])
            for m, kappa, h, shift, st, hist in refs:
                i, z = cusum_chunk(x, m.center, m.phi, m.sigma_w, kappa, CUSUM_CLIP, h, st, hist)
                if i >= 0:
                    found.append(Alarm(index=g0 + lo + i, alarm_index=g0 + lo + i, rule=key,
                                       threshold=shift,
                                       unit="m^3/s" if key == "cusum" else "K",
                                       onset_index=g0 + lo + z))
        if self.slow is not None:
            a = self.slow.scan(np.ascontiguousarray(A["eTr:" + self.name][lo:hi]), g0 + lo)
            if a is not None:
                found.append(a)
        if self.move is not None:
            a = self.move.scan(A[self.cmd], g0, g0 + hi, self._move_arrays)
            if a is not None:
                found.append(a)
        if not found:
            return None
        first = min(found, key=lambda a: a.alarm_index)
        if self.move is not None and first.rule != "move_test":
            self.move.forget_from(first.alarm_index)
        return first

    def _conditioning(self, lo: int, hi: int) -> np.ndarray:
        """``|T_in - T|`` [K] over history rows [lo, hi): the flow inverse divides the
        temperature derivative's noise by it (``F~ = V (dT/dt - a (T_o - T)) / (T_in -
        T)``, model.md sec. 2), so the flow residual's noise grows as it shrinks."""
        A = self.hist.a
        return np.abs(np.asarray(A["Tin:" + self.name][lo:hi])
                      - np.asarray(A[self.own + "_c"][lo:hi]))

    def _flow_residual(self, lo: int, hi: int) -> np.ndarray:
        """The flow residual [m^3/s] at the baseline's conditioning: ``e |T_in - T|`` over
        its baseline median, so that its noise, and the thresholds learned on the
        baseline, hold at every operating point (a fault that moves the operating point
        would otherwise make the flow rules fire on noise)."""
        e = np.asarray(self.hist.a["e:" + self.name][lo:hi])
        if not self.cond_ref:
            return np.ascontiguousarray(e)
        return np.ascontiguousarray(e * (self._conditioning(lo, hi) / self.cond_ref))

    def _move_arrays(self, a: int, b: int) -> MoveArrays:
        """The move test's arrays over global rows [a, b) (clipped to the history)."""
        h = self.hist
        A = h.a
        lo, hi = max(0, a - h.g0), min(h.n, b - h.g0)

        def col(key):
            return np.ascontiguousarray(A[key][lo:hi])

        return MoveArrays(a=h.g0 + lo, pc=np.ascontiguousarray(col(self.cmd) + self.chain.pc_offset),
                          X=col("X:" + self.name), T0=col(self.own + "_c"),
                          Tm0=col(self.own + "_kf0"), To=col("To:" + self.name),
                          Tin=col("Tin:" + self.name), e_T=col("eTm:" + self.name))

    # the verdict ------------------------------------------------------------------------
    @property
    def unsampled(self) -> dict:
        """The cause pairs this log's sample period cannot separate (plant check's "lost
        at", :func:`rcatool.model.check.lost_to_sampling`), worked out at the first verdict."""
        if self._unsampled is None:
            self._unsampled = lost_to_sampling(self.plant, self.name, self.dt)
        return self._unsampled

    def _context(self, a: int, b: int):
        """Replay context and command (current model's leak added) over history rows [a, b)."""
        A = self.hist.a
        proc = self.plant.process
        To = smoothed_other_input(np.asarray(A[self.other][a:b]),
                                  np.asarray(A[self.other + "_kf0"][a:b]), self.est[self.other],
                                  self.dt, proc.sensor_tau)
        ctx = stretch_context(self.j, A[self.own][a:b], To, A["Tin:" + self.name][a:b],
                              self.est[self.own], proc, self.dt, self.s.replay_step_s,
                              self.chain.ramp)
        pc = np.ascontiguousarray(A[self.cmd][a:b] + self.chain.pc_offset)
        return ctx, pc

    def _start_of(self, a: int, nsub: int):
        """``start_of(valve)``: the state a fit window starting at history row ``a`` replays
        a valve model from: the observer's, or with dry friction that model's over the
        rows before (at most PREROLL_MAX_S; :func:`rcatool.diagnosis.fits.window_start_state`
        picks its start in them; never before a chain restart)."""
        A = self.hist.a
        # back to the chain's last restart at most (floor_g is warm_n after it)
        lo = min(a, max(a - self.n(PREROLL_MAX_S), self.floor_g - self.warm_n - self.hist.g0, 0))
        pc = A[self.cmd][lo:a + 1] + self.chain.pc_offset
        X = A["X:" + self.name][lo:a + 1]
        ramp = self.chain.ramp
        return lambda valve: window_start_state(valve, pc, X, self.dt, nsub, ramp)

    def _window_start(self, al: Alarm, growing: bool, b: int) -> int:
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
        g0 = self.hist.g0
        kd = al.index - g0
        back = min(kd - self.n(FIT_BEFORE_S), b - self._min_window_n)
        if al.onset_index is not None:
            k0 = al.onset_index - g0
            back = min(back, k0 - max(self.n(FIT_MARGIN_S), kd - k0))
        if self.unjudged_from is not None:
            # reach back over the stretch nobody judged, to where the model was accepted
            back = min(back, self.unjudged_from - g0 - self.n(FIT_MARGIN_S))
        longest = SLOW_WINDOW_S if (al.rule == "slow_drift" or growing) else FIT_MAX_BEFORE_S
        return max(back, kd - self.n(longest), self.floor_g - g0, 0)

    @property
    def _min_window_n(self) -> int:
        """The fewest samples a fit window may hold: MIN_NOISE_SAMPLES, and 2 s."""
        return max(MIN_NOISE_SAMPLES, self.n(2.0))

    def _confirm(self, c: int, hi: int) -> None:
        """Judge the pending alarm on history rows up to ``c`` (inclusive); act on it."""
        al = self.pending.alarm
        self.pending = None
        h = self.hist
        g0 = h.g0
        t = h.a["t"]
        growing = any(e.kind == "incipient" for e in self.active.values())
        b = c + 1
        a = self._window_start(al, growing, b)
        ka = al.alarm_index - g0
        if self.noise is None or b - a < self._min_window_n or ka <= a:
            self._undetermined(a, c, "too little data around the alarm to judge it")
            return
        ctx, pc = self._context(a, b)
        start_of = self._start_of(a, ctx.nsub)
        if al.rule == "slow_drift" or growing:
            self._confirm_slow(al, ctx, pc, start_of(self.chain.model), a, b, c, hi, growing)
            return
        limit = max(self.floor_g - g0, al.index - g0 - self.n(FIT_MAX_BEFORE_S), 0)
        while True:
            prob, fits, v = self._judge(al, ctx, pc, start_of, a, b)
            if v.kind not in ("short", "older", "weak"):
                break
            # a change with too little before it, or a test without the power to dismiss
            # one: reach back twice as far (at least FIT_BEFORE_S more); a change that may
            # have begun before the window: a window twice as long
            k0 = a + {"short": v.best.onset_index, "older": b - a}.get(v.kind, ka - a)
            a2 = max(limit, min(k0 - 2 * (k0 - a), a - self.n(FIT_BEFORE_S)))
            if a2 >= a:
                v = dataclasses.replace(v, kind="undetermined", reason=v.reason + (
                    " (the record holds no earlier healthy stretch for it)"
                    if v.kind in ("short", "older") else ""))
                break
            a = a2
            ctx, pc = self._context(a, b)
            start_of = self._start_of(a, ctx.nsub)
        self.last_fit_window = (float(t[a]), float(t[c]))
        if v.kind == "confirmed":
            if self._reidentified(al, v, fits, ctx, pc, start_of, a, b, c, hi):
                return
            # the last window judged is [a, b): its problem holds the valve's start state
            self._confirmed(al, v, prob, ctx, pc, prob.x0, a, b, c, hi)
        elif v.kind == "undetermined":
            # the stretch not judged: from where the detector's evidence starts
            self._undetermined(max(a, (al.onset_index if al.onset_index is not None
                                       else al.index) - g0), c, v.reason)
        else:
            # dismissed: no change in the window; later: none up to the alarm
            self._dismissed(al, v, a, c if v.kind == "dismissed" else ka)

    def _judge(self, al: Alarm, ctx, pc, start_of, a: int, b: int):
        """Fit every cause over history rows [a, b) and apply the decision rule."""
        g0 = self.hist.g0
        model = self.chain.model
        prob = FitProblem(model, pc, ctx, start_of(model), self.noise.phi, self.noise.sigma,
                          0, b - a, self.prior, start_of=start_of)
        lo_on = max(1, self.baseline_end - g0 - a)
        hi_on = max(lo_on, (b - a) - 1 - self.n(MIN_AFTER_ONSET_S))
        kd = al.index - g0 - a
        near = [(kd - self.n(ONSET_SEARCH_S), kd + self.n(ONSET_RESOLUTION_S))]
        if al.onset_index is not None:
            k0 = al.onset_index - g0 - a
            near.append((k0 - self.n(ONSET_SEARCH_S), k0 + self.n(ONSET_SEARCH_S)))
        fits = fit_window(prob, (lo_on, hi_on), min(max(kd, lo_on), hi_on),
                          max_ramp_s=(b - a) * self.dt - ONSET_SEARCH_S, near=tuple(near))
        v = decide(fits, model, al.alarm_index - g0 - a,
                   (hi_on - lo_on) * self.dt / ONSET_RESOLUTION_S,
                   self.floor_fraction, self.reference_fraction,
                   evidence_from=None if al.onset_index is None else al.onset_index - g0 - a,
                   friction_alarm=al.rule == "move_test", unsampled=self.unsampled)
        return prob, fits, v

    def _reidentified(self, al: Alarm, v: Verdict, fits, ctx, pc, start_of, a: int, b: int,
                      c: int, hi: int) -> bool:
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
        :meth:`_rank_extended`: a band the model does not know stops the stem short at
        the move that raised the alarm, which a cause that scales the travel imitates;
        the no-change side is maximised over the band, as ``healthy_band`` has it), and
        judged on both windows
        (:func:`evidence_against_reidentified`: what it explains here, what it cost in the
        first window, and whether its two sizes agree). Where the best leaves the new change
        below the threshold, the episode takes that cause, sized here; its candidate set is
        the causes within eta_1 of it on that joint evidence."""
        best = None
        for ep in self.active.values():
            first = {x.cause: x for x in ep.candidates}
            top = max((x.score for x in ep.candidates), default=0.0)
            others = tuple(x for x in CAUSE_IDS if x != ep.cause and x not in self.active
                           and x in first and first[x].score > 0.0)
            if not others or top <= 0.0:
                continue
            model, pc0 = self._without(ep, pc)
            prob = FitProblem(model, pc0, ctx, start_of(model), self.noise.phi, self.noise.sigma,
                              0, b - a, self.prior, start_of=start_of)
            alt = fit_at_healthy_band(prob, model, {x: (0, 0.0) for x in others},
                                      {x: first[x].estimated_change for x in others})
            va = decide(alt, model, al.alarm_index - self.hist.g0 - a, 1.0, self.floor_fraction,
                        self.reference_fraction, unsampled=self.unsampled)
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
        self._decided(a, c)
        self._reassign(ep, first, ranked, {x: y / total for x, y in w.items()},
                       tuple(f.cause for f in ranked[1:] if G[f.cause] - g_min < rank_threshold()),
                       va.delta_std, model, pc0, prob, ctx, a, b, c, hi,
                       base=profiled_base(alt, ranked[0].cause, model))
        return True

    def _reassign(self, ep: OpenEpisode, first: dict, ranked: list, weight: dict,
                  ambiguous: tuple, std_of, model, pc0, prob, ctx, a: int, b: int, c: int,
                  hi: int, base: float = 0.0) -> None:
        """Re-identify open episode ``ep`` as ``ranked[0]``'s cause, sized on history rows
        [a, b) (``ranked``: the fits there, best first, ``weight`` their posterior
        weights, ``ambiguous`` the causes within eta_1 of the best, ``std_of`` their
        1-sigma; each fitted on ``model``, the model without the episode, under command
        ``pc0``; ``base`` [N]: for a stiction change fitted on top of a healthy band the
        model does not know, that band's Coulomb friction, OpenEpisode.base). The model
        takes it from row ``c``. What the rows were judged for is the
        caller's to record: a ranking examines no stretch for a new change."""
        new = ranked[0]
        f1 = first[new.cause]
        t = self.hist.a["t"]
        del self.active[ep.cause]
        self.chain.dev[ep.cause] = 0.0
        ep.cause, ep.confidence, ep.ambiguous = new.cause, weight[new.cause], ambiguous
        ep.onset_s = ep.sighted_onset_s = f1.onset_s
        ep.ramp_s = f1.ramp_s
        ep.kind = "incipient" if f1.ramp_s > 0 else "abrupt"
        ep.deviation, ep.std = float(new.delta) + base, std_of(new)
        # the trend restarts in the new parameter: its size in the first window, then here
        ep.trend = [TrendPoint(ep.trend[0].time_s, f1.estimated_change, f1.change_std),
                    TrendPoint(float(t[c]), ep.deviation, ep.std)]
        ep.candidates = tuple(
            dataclasses.replace(x, score=weight[x.cause], onset_s=first[x.cause].onset_s,
                                ramp_s=first[x.cause].ramp_s)
            for x in candidates_of(ranked, self._times(a), std_of))
        ep.base, ep.base_std = float(base), 0.0
        ep.window = self._episode_window(new, ctx, pc0, prob.x0, a, b, model)
        self.active[ep.cause] = ep
        self.chain.dev[ep.cause] = ep.deviation
        self._switch(c, hi)

    def _schedule_review(self, ep: OpenEpisode, prob: FitProblem, a: int, c: int) -> None:
        """Rank a newly opened abrupt episode again (REVIEW_FIRST_S) when its first window,
        history rows [a, c] judged as ``prob``, left rivals in its set; call after the
        model's switch."""
        if ep.kind != "abrupt" or not ep.ambiguous:
            return
        g = self.hist.g0
        self.review = Review(ep, {x.cause: x for x in ep.candidates}, prob,
                             (ep.cause, *ep.ambiguous), g + a, g + c,
                             g + c + self.n(REVIEW_FIRST_S), g + c)

    def _review(self, r: int, hi: int) -> None:
        """Rank the episode under review again on its first window extended to history row
        ``r`` (inclusive): each of its first window's candidates (other causes' open
        episodes excepted) fitted at its onset there on the model the first window had,
        from the same start state, with the valve's healthy dead band as its nuisance
        (:func:`rcatool.diagnosis.decision.fit_at_healthy_band`: a band the model does not
        know offsets the travel at each move, which the causes imitate unequally), and
        ranked by the decision rule (its candidate scores and eta_1 set). A cause other
        than the episode's that now ranks first re-identifies the episode
        (:meth:`_reassign`); otherwise its confidence becomes the extended window's. The
        set keeps the causes the first window could not rule out. Only an extension in
        which the valve's command moved is ranked. Either way the episode is
        ranked again when the extension has doubled (REVIEW_MAX_S), while rivals remain.

        A command move after the first window can tell apart what one step could not: a
        leak offsets the travel by the same amount at every command, a spring or a pressure
        drop scales it. Only the ranking is updated; the episode keeps its first size
        unless it is re-identified (the model the detectors use stays as it is)."""
        rv, self.review = self.review, None
        ep = rv.episode
        h = self.hist
        a, b = rv.start - h.g0, r + 1
        causes = {x: f for x, f in rv.first.items()
                  if f.score > 0.0 and (x == ep.cause or x not in self.active)}
        if self.active.get(ep.cause) is not ep or a < 0 or len(causes) < 2:
            return
        # an extension without a move of the command holds no evidence between the causes
        # a review separates (model.md sec. 3): refitting it would only re-draw the noise
        if command_moved(np.asarray(h.a[self.cmd][rv.end - h.g0:b]), self.nominal):
            self._rank_extended(rv, causes, a, b, r, hi)
        # the ranking goes on across its own re-identification: every extension is fitted
        # on the first window's model, whatever the detectors' model since
        span = 2 * (rv.due - rv.end)
        if ep.ambiguous and span <= self.n(REVIEW_MAX_S):
            self.review = dataclasses.replace(rv, due=rv.end + span, ranked_to=h.g0 + r)

    def _rank_extended(self, rv: Review, causes: dict, a: int, b: int, r: int,
                       hi: int) -> None:
        """:meth:`_review`'s fits and ranking over history rows [a, b)."""
        ep = rv.episode
        ctx, pc = self._context(a, b)
        model, pc0 = self._without(ep, pc)
        p1 = rv.problem
        prob = FitProblem(model, pc0, ctx, p1.x0, self.noise.phi, self.noise.sigma, 0, b - a,
                          self.prior, start_of=p1.start_of)
        t = np.asarray(self.hist.a["t"][a:b])
        fits = fit_at_healthy_band(
            prob, model, {x: (int(np.searchsorted(t, f.onset_s - 0.5 * self.dt)),
                              f.ramp_s / self.dt) for x, f in causes.items()},
            {x: f.estimated_change for x, f in causes.items()})
        v = decide(fits, model, b - a - 1, 1.0, self.floor_fraction, self.reference_fraction,
                   unsampled=self.unsampled)
        weight = {f.cause: f.score for f in v.candidates}
        # a cause the first window could not rule out stays in the set: the extension
        # tells the causes apart by the moves alone, which a misfit can imitate (an
        # unmodelled healthy dead band offsets the travel against each move, as a leak
        # offsets it); it picks the leader
        ambiguous = tuple(f.cause for f in v.candidates[1:]
                          if f.cause in v.ambiguous_with or f.cause in rv.first_set)
        if v.best.cause != ep.cause:
            self._reassign(ep, rv.first, list(v.candidates), weight, ambiguous,
                           v.delta_std, model, pc0, prob, ctx, a, b, r, hi,
                           base=profiled_base(fits, v.best.cause, model))
            return
        ep.confidence, ep.ambiguous = v.confidence, ambiguous
        ep.candidates = tuple(dataclasses.replace(x, score=weight.get(x.cause, 0.0))
                              for x in ep.candidates)

    def _without(self, ep: OpenEpisode, pc: np.ndarray) -> tuple:
        """(valve model, command with its offset [Pa]) of the chain without episode ``ep``'s
        change, the other active changes kept; ``pc`` is the window's command with the
        chain's offset (:meth:`_context`)."""
        dev = dict(self.chain.dev)
        dev[ep.cause] = 0.0
        return (self.chain.model_for(dev),
                np.ascontiguousarray(pc - self.chain.pc_offset + self.chain.offset_for(dev)))

    def _ended(self, cause: str, g: int) -> None:
        """The episode of ``cause`` ended at global sample ``g`` (its repair): the model
        forgets its change, and what the valve shows from ``g`` on is examined afresh
        (``settled``: a healthy verdict rests on the moves after it)."""
        del self.active[cause]
        self.chain.dev[cause] = 0.0
        self.settled = max(self.settled, g)

    def _times(self, a: int):
        t = self.hist.a["t"]
        n = self.hist.n
        return lambda k: float(t[min(a + int(k), n - 1)])

    @property
    def undetermined(self) -> list[tuple[float, float, str]]:
        """The stretches (start [s], end [s], reason) no decided window covers."""
        return self.coverage.undetermined

    def _decided(self, a: int, c: int) -> None:
        """History rows [a, c] were judged (a change confirmed or an alarm dismissed)."""
        t = self.hist.a["t"]
        self.coverage.forget_before(float(t[0]))
        self.coverage.decided(float(t[a]), float(t[c]))

    def _dismissed(self, al: Alarm, v: Verdict, a: int, c: int) -> None:
        self.dismissed += 1
        self.unjudged_from = None
        self._decided(a, c)
        if al.rule == "median":
            # the window was judged healthy: the firing scale's threshold covers it, as the
            # baseline's covers the baseline (otherwise the same excursion alarms again)
            j = next(i for i, x in enumerate(self.flow.scales) if x.window_s == al.scale_s)
            sc = self.flow.scales[j]
            self.med_thr[j] = covering_threshold(self.med_thr[j], self._flow_residual(a, c + 1),
                                                 sc.center, sc.window_n)
        self._reset_detectors(al.alarm_index + 1)
        if al.rule == "slow_drift" and self.slow is not None:
            # the level explained is the one the judged window ended at: its last
            # FIT_AFTER_S (:meth:`rcatool.diagnosis.slowdrift.SlowDetector.recentre`)
            lo = max(a, c + 1 - self.n(FIT_AFTER_S))
            self.slow.recentre(np.asarray(self.hist.a["eTr:" + self.name][lo:c + 1]))

    def _undetermined(self, a: int, c: int, reason: str) -> None:
        t = self.hist.a["t"]
        self.coverage.undecided(float(t[a]), float(t[c]), reason)
        if self.unjudged_from is None:
            self.unjudged_from = self.hist.g0 + a
        self._reset_detectors(self.hist.g0 + c + 1)

    def _switch(self, c: int, hi: int) -> None:
        """The valve's model changed: restart its chain at history row c and re-run to hi
        (an episode waiting to be ranked again is then ranked no more: its window would
        straddle two models)."""
        self.review = None
        self.chain.set_model()
        if self.move is not None:
            self.move.valve = self.chain.model
        self.restart(c, segment=False)
        self.chain.run(self.hist.a, c, hi)
        g = self.hist.g0 + c
        self.unjudged_from = None
        self._reset_detectors(g + self.settle_n, model_changed=True)

    def _peak(self, al: Alarm, b: int) -> float:
        """Largest deviation of the firing rule's residual from its centre after the alarm."""
        key, center = {"median": ("e:", self.flow.scales[0].center if self.flow and
                                  self.flow.scales else 0.0),
                       "cusum": ("e:", self.flow.cusum.center if self.flow and self.flow.cusum
                                 else 0.0),
                       "output_error": ("eT:", self.oe.center if self.oe else 0.0)}.get(
            al.rule, ("eTr:", 0.0))
        lo = al.index - self.hist.g0
        # the flow rules see the residual at the baseline's conditioning (_flow_residual)
        x = self._flow_residual(lo, b) if key == "e:" else \
            np.asarray(self.hist.a[key + self.name][lo:b])
        x = x[np.isfinite(x)]
        return float(np.max(np.abs(x - center))) if x.size else float("nan")

    def _episode_window(self, fit, ctx, pc, x0, a: int, b: int, model=None) -> EpisodeWindow:
        """The window of ``fit`` for the report's figure: the readings, the replay of
        ``model`` (default the chain's) without and with the change, the flows."""
        A = self.hist.a
        model = self.chain.model if model is None else model
        _, _, Tm0 = ctx.replay(model, pc, x0, 0, b - a)
        ci = CAUSE_IDS.index(fit.cause)
        _, _, Tm1 = ctx.replay(model, pc, x0, 0, b - a, ci, fit.delta, fit.onset_index,
                               fit.ramp_s / self.dt)
        return EpisodeWindow(time_s=np.asarray(A["t"][a:b]).copy(), fluid=self.own,
                             T_meas=ctx.T_meas.copy(), T_model=Tm0, T_fit=Tm1,
                             pc=np.asarray(A[self.cmd][a:b]).copy(),
                             F_tilde=np.asarray(A["F" + self.own[1] + "_c"][a:b]).copy(),
                             F_hat=np.asarray(A["Fh:" + self.name][a:b]).copy())

    def _confirmed(self, al: Alarm, v: Verdict, prob: FitProblem, ctx, pc, x0, a: int, b: int,
                   c: int, hi: int) -> None:
        self._decided(a, c)
        t = self.hist.a["t"]
        times = self._times(a)
        best = v.best
        kd = al.index - self.hist.g0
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

        same = [e for e in self.active.values()
                if e.cause == best.cause or e.cause in v.ambiguous_with]
        if same:
            ep = same[0]
            fit = next(cf for cf in v.candidates if cf.cause == ep.cause)
            if grow(ep, fit.delta, v.delta_std(fit), sized_at(fit), times(fit.onset_index),
                    fit.ramp_s > 0):
                self._ended(ep.cause, self.hist.g0 + min(a + fit.onset_index, self.hist.n - 1))
            else:
                self.chain.dev[ep.cause] = ep.deviation
        else:
            iso = isolation_index(prob, v.candidates, al.alarm_index - self.hist.g0 - a,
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
                moved=command_moved(pc, self.nominal),
                threshold=float(al.threshold), unit=al.unit, peak=self._peak(al, b),
                scale_s=al.scale_s, window=self._episode_window(best, ctx, pc, x0, a, b),
                earliest_s=self.baseline_end_s, base=base, base_std=base_std)
            ep.trend.append(TrendPoint(sized_at(best), ep.deviation, ep.std))
            self.episodes.append(ep)
            self.active[best.cause] = ep
            self.chain.dev[best.cause] = ep.deviation
            self._switch(c, hi)
            self._schedule_review(ep, prob, a, c)
            return
        self._switch(c, hi)

    def _confirm_slow(self, al: Alarm, ctx, pc, x0, a: int, b: int, c: int, hi: int,
                      growing: bool) -> None:
        """A drift too slow for an onset in the window: each cause as a change present over
        the whole window (quasi-static), judged by the same rule with one onset."""
        t = self.hist.a["t"]
        det_s = float(t[al.index - self.hist.g0])
        # a change fitted as present over the window is its mean there: the size at the
        # window's middle (for a linear growth), the time its trend point describes
        mid_s = 0.5 * (float(t[a]) + float(t[c]))
        ka = al.alarm_index - self.hist.g0 - a
        floor = self.floor_fraction
        ep = None
        if growing:
            ep = max((e for e in self.active.values() if e.kind == "incipient"),
                     key=lambda e: e.detection_s)
            model, pc0 = self._without(ep, pc)
            prob = FitProblem(model, pc0, ctx, x0, self.noise.phi, self.noise.sigma, 0, b - a,
                              self.prior)
            fits = fit_quasi_static(prob, starts={ep.cause: ep.deviation})
            # the episode's current size is the no-change hypothesis of an update
            ci = CAUSE_IDS.index(ep.cause)
            w, _ = prob.wres(ci, ep.deviation, 0, 0.0)
            fits = type(fits)(candidates=fits.candidates, ramps=fits.ramps, J0=float(w @ w),
                              n=fits.n, window=fits.window, commands_moved=fits.commands_moved,
                              problem=prob)
        else:
            model = self.chain.model
            prob = FitProblem(model, pc, ctx, x0, self.noise.phi, self.noise.sigma, 0, b - a,
                              self.prior)
            fits = fit_quasi_static(prob)
        v = decide(fits, model, ka, 1.0, floor, self.reference_fraction,
                   unsampled=self.unsampled)
        self.last_fit_window = (float(t[a]), float(t[c]))
        if v.kind in ("undetermined", "older", "weak"):   # a drift window is the longest
            self._undetermined(a, c, v.reason)
            return
        if v.kind != "confirmed" and not (growing and v.statistic >= v.threshold):
            self._dismissed(al, v, a, c)
            return
        self._decided(a, c)
        best = v.best
        if growing:
            cause = best.cause if best.cause != ep.cause and ep.cause not in v.ambiguous_with \
                else ep.cause
            fit = next(cf for cf in v.candidates if cf.cause == cause)
            total, std = float(fit.delta), v.delta_std(fit)
            if abs(total) <= max(REPAIR_FRACTION * abs(ep.deviation), 3 * std):
                ep.end_s = float(t[a])
                ep.trend.append(TrendPoint(det_s, 0.0, std))
                self._ended(ep.cause, self.hist.g0 + a)
            else:
                if cause != ep.cause:   # re-identified: the trend restarts in the new parameter
                    del self.active[ep.cause]
                    self.chain.dev[ep.cause] = 0.0
                    ep.ambiguous = tuple(x for x in (ep.cause, *ep.ambiguous) if x != cause)
                    ep.cause = cause
                    ep.trend = []
                    self.active[cause] = ep
                ep.deviation, ep.std = total, std
                ep.trend.append(TrendPoint(mid_s, total, std))
                refine_onset(ep)
                self.chain.dev[cause] = total
            self._switch(c, hi)
            return
        times = self._times(a)
        same = [e for e in self.active.values()
                if e.cause == best.cause or e.cause in v.ambiguous_with]
        if same:
            e0 = same[0]
            fit = next(cf for cf in v.candidates if cf.cause == e0.cause)
            if grow(e0, fit.delta, v.delta_std(fit), mid_s, float(t[a]), True):
                self._ended(e0.cause, self.hist.g0 + a)
            else:
                self.chain.dev[e0.cause] = e0.deviation
        else:
            onset = float(t[max(a, (al.onset_index or 0) - self.hist.g0)])
            ep = OpenEpisode(
                cause=best.cause, onset_s=onset, detection_s=det_s, rule=al.rule,
                kind="incipient", ramp_s=0.0, deviation=float(best.delta),
                std=v.delta_std(best), confidence=v.confidence, ambiguous=v.ambiguous_with,
                candidates=candidates_of(v.candidates, times, v.delta_std),
                isolation_s=None, moved=command_moved(pc, self.nominal),
                threshold=float(al.threshold), unit=al.unit, peak=self._peak(al, b),
                window=self._episode_window(best, ctx, pc, x0, a, b), earliest_s=self.baseline_end_s)
            ep.trend.append(TrendPoint(mid_s, ep.deviation, ep.std))
            self.episodes.append(ep)
            self.active[best.cause] = ep
            self.chain.dev[best.cause] = ep.deviation
        self._switch(c, hi)

    # results ---------------------------------------------------------------------------
    @property
    def ill_fraction(self) -> float:
        """Fraction of the examined samples with an ill-conditioned reconstruction [-]."""
        return self.ill / self.examined if self.examined else 0.0
