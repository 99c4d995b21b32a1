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

The judgement of an alarm is :mod:`rcatool.engine.confirm`'s; an episode whose first
window left rivals in its set is ranked again on later data (:mod:`rcatool.engine.review`);
the windows' lengths are in :mod:`rcatool.engine.windows`. This module holds the valve's
state and the transitions a verdict makes (:meth:`Channel.decided`,
:meth:`Channel.dismiss`, :meth:`Channel.mark_undetermined`, :meth:`Channel.switch`,
:meth:`Channel.end_episode`).

Every index is a global sample of the record and every state lives here or
in arrays, so the verdicts do not depend on how the record was chunked.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rcatool.diagnosis.chain import DriftModes, ValveChain, initial_travel
from rcatool.diagnosis.decision import Verdict, reference_change
from rcatool.diagnosis.detection import (CUSUM_CLIP, Alarm, CusumModel, FlowThresholds,
                                         compression_floor, covering_threshold, cusum_chunk,
                                         fit_cusum, fit_flow_thresholds, median_chunk)
from rcatool.diagnosis.fits import PREROLL_MAX_S, window_start_state
from rcatool.diagnosis.movetest import MoveArrays, MoveTest
from rcatool.diagnosis.nuisance import NuisancePrior
from rcatool.diagnosis.result import EpisodeWindow
from rcatool.diagnosis.settings import DiagnoseSettings
from rcatool.diagnosis.slowdrift import SlowDetector, fit_slow
from rcatool.diagnosis.window import smoothed_other_input, stretch_context
from rcatool.engine.confirm import confirm
from rcatool.engine.coverage import Coverage
from rcatool.engine.episodes import OpenEpisode, grow
from rcatool.engine.review import Review, review
from rcatool.engine.windows import FIT_AFTER_S, FIT_MARGIN_S
from rcatool.model.check import lost_to_sampling
from rcatool.model.faults import CAUSE_IDS
from rcatool.model.plant import Plant
from rcatool.model.process import flow_sensitivity
from rcatool.signal.noise import MIN_NOISE_SAMPLES, fit_ar, robust_spread, whitened

__all__ = ["Channel", "NoiseModel", "MAX_ILL_FRACTION"]

#: Smallest persistent temperature shift the output-error CUSUM is tuned to [K] ...
OE_FLOOR_K = 0.005
#: ... and at least this fraction of the baseline residual's spread (a calibrated model is
#: right to about the noise level, not to the whitened noise's resolution).
OE_FLOOR_SPREAD = 1.0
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
            confirm(self, end - 1, end)
            self._scan(self.begin - h.g0, end)
        if self.review is not None:
            # ranked on what the record (or segment) holds after the last ranking
            if h.g0 + end - 1 > self.review.ranked_to:
                review(self, end - 1, end)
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
        e = self.flow_residual(lo, hi)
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
                confirm(self, c, hi)
                pos = self.begin - h.g0
                continue
            end = hi
            if self.review is not None:
                r = self.review.due - h.g0
                if r < pos:     # every row up to the review's end scanned, no alarm waiting
                    review(self, r, hi)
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
        e = self.flow_residual(lo, hi)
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

    def flow_residual(self, lo: int, hi: int) -> np.ndarray:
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

    def context(self, a: int, b: int):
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

    def start_of(self, a: int, nsub: int, offset: float | None = None):
        """``start_of(valve, shift=0.0)``: the state a fit window starting at history row
        ``a`` replays a valve model from: the observer's, or with dry friction that model's
        over the rows before (at most PREROLL_MAX_S;
        :func:`rcatool.diagnosis.fits.window_start_state` picks its start in them; never
        before a chain restart), on the command with ``offset`` [Pa] (default the chain's,
        :attr:`rcatool.diagnosis.chain.Chain.pc_offset`) and ``shift`` [Pa] more."""
        A = self.hist.a
        # back to the chain's last restart at most (floor_g is warm_n after it)
        lo = min(a, max(a - self.n(PREROLL_MAX_S), self.floor_g - self.warm_n - self.hist.g0, 0))
        pc = A[self.cmd][lo:a + 1] + (self.chain.pc_offset if offset is None else offset)
        X = A["X:" + self.name][lo:a + 1]
        ramp = self.chain.ramp
        return lambda valve, shift=0.0: window_start_state(valve, pc + shift if shift else pc,
                                                           X, self.dt, nsub, ramp)

    def start_without(self, ep: OpenEpisode, a: int, nsub: int):
        """:meth:`start_of` for the model of :meth:`without`: on its command offset."""
        return self.start_of(a, nsub, self.chain.offset_for(self._dev_without(ep)))

    def _dev_without(self, ep: OpenEpisode) -> dict:
        """The chain's changes with episode ``ep``'s taken out."""
        dev = dict(self.chain.dev)
        dev[ep.cause] = 0.0
        return dev

    def without(self, ep: OpenEpisode, pc: np.ndarray) -> tuple:
        """(valve model, command with its offset [Pa]) of the chain without episode ``ep``'s
        change, the other active changes kept; ``pc`` is the window's command with the
        chain's offset (:meth:`context`)."""
        dev = self._dev_without(ep)
        return (self.chain.model_for(dev),
                np.ascontiguousarray(pc - self.chain.pc_offset + self.chain.offset_for(dev)))

    def enter(self, ep: OpenEpisode) -> None:
        """Episode ``ep`` is the active one of its cause: the model takes its size."""
        self.active[ep.cause] = ep
        self.chain.dev[ep.cause] = ep.deviation

    def leave(self, ep: OpenEpisode) -> None:
        """Episode ``ep`` is no longer the active one of its cause (it ended, or is being
        re-identified): the model forgets its change."""
        del self.active[ep.cause]
        self.chain.dev[ep.cause] = 0.0

    def open_episode(self, ep: OpenEpisode) -> None:
        """A newly confirmed episode: reported, and active from now on."""
        self.episodes.append(ep)
        self.enter(ep)

    def grow_episode(self, ep: OpenEpisode, delta: float, std: float, at_s: float,
                     onset_s: float, incipient: bool, end_row: int) -> None:
        """A further change ``delta`` (1-sigma ``std``) of active episode ``ep``'s cause
        (:func:`rcatool.engine.episodes.grow`): its new size in the model, or, when it
        takes the size back to none, its end at history row ``end_row``."""
        if grow(ep, delta, std, at_s, onset_s, incipient):
            self.end_episode(ep.cause, self.hist.g0 + end_row)
        else:
            self.chain.dev[ep.cause] = ep.deviation

    def end_episode(self, cause: str, g: int) -> None:
        """The episode of ``cause`` ended at global sample ``g`` (its repair): the model
        forgets its change, and what the valve shows from ``g`` on is examined afresh
        (``settled``: a healthy verdict rests on the moves after it)."""
        self.leave(self.active[cause])
        self.settled = max(self.settled, g)

    def times(self, a: int):
        """``f(k)``: the time [s] of window sample k of a window starting at history row
        ``a`` (the record's last sample for k beyond it)."""
        t = self.hist.a["t"]
        n = self.hist.n
        return lambda k: float(t[min(a + int(k), n - 1)])

    @property
    def undetermined(self) -> list[tuple[float, float, str]]:
        """The stretches (start [s], end [s], reason) no decided window covers."""
        return self.coverage.undetermined

    def decided(self, a: int, c: int) -> None:
        """History rows [a, c] were judged (a change confirmed or an alarm dismissed)."""
        t = self.hist.a["t"]
        self.coverage.forget_before(float(t[0]))
        self.coverage.decided(float(t[a]), float(t[c]))

    def dismiss(self, al: Alarm, v: Verdict, a: int, c: int) -> None:
        self.dismissed += 1
        self.unjudged_from = None
        self.decided(a, c)
        if al.rule == "median":
            # the window was judged healthy: the firing scale's threshold covers it, as the
            # baseline's covers the baseline (otherwise the same excursion alarms again)
            j = next(i for i, x in enumerate(self.flow.scales) if x.window_s == al.scale_s)
            sc = self.flow.scales[j]
            self.med_thr[j] = covering_threshold(self.med_thr[j], self.flow_residual(a, c + 1),
                                                 sc.center, sc.window_n)
        self._reset_detectors(al.alarm_index + 1)
        if al.rule == "slow_drift" and self.slow is not None:
            # the level explained is the one the judged window ended at: its last
            # FIT_AFTER_S (:meth:`rcatool.diagnosis.slowdrift.SlowDetector.recentre`)
            lo = max(a, c + 1 - self.n(FIT_AFTER_S))
            self.slow.recentre(np.asarray(self.hist.a["eTr:" + self.name][lo:c + 1]))

    def mark_undetermined(self, a: int, c: int, reason: str) -> None:
        t = self.hist.a["t"]
        self.coverage.undecided(float(t[a]), float(t[c]), reason)
        if self.unjudged_from is None:
            self.unjudged_from = self.hist.g0 + a
        self._reset_detectors(self.hist.g0 + c + 1)

    def switch(self, c: int, hi: int) -> None:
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

    def episode_window(self, fit, ctx, pc, x0, a: int, b: int, model=None) -> EpisodeWindow:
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

    # results ---------------------------------------------------------------------------
    @property
    def ill_fraction(self) -> float:
        """Fraction of the examined samples with an ill-conditioned reconstruction [-]."""
        return self.ill / self.examined if self.examined else 0.0
