"""The one diagnosis engine: a record, fed in chunks, diagnosed with every state carried.

A short log is one chunk; months of history are many. The result does not
depend on how the rows arrive (tested), because every step is a function of
the samples only:

1. **Baseline.** The record's first stretch (``baseline_until_s``, default
   25 % of the record, 10 s to 1 h) is buffered; it tunes the derivative
   estimator (:func:`rcatool.diagnosis.frontend.smoothed_front`), is checked
   for a change-point (:mod:`rcatool.diagnosis.baseline`), self-calibrates
   the plant (:mod:`rcatool.engine.selfcal`) and sets the noise level. The
   calibration's covariance is the prior of the decision rule's nuisance
   parameters (:func:`rcatool.diagnosis.nuisance.nuisance_prior`).
2. **Front end**, per piece: causal Kalman filter of Tp, Tu with the tuned
   model (state carried), sensor inverse, flow reconstruction
   (:class:`rcatool.diagnosis.frontend.CausalFront`).
3. **Valves**, each on its own thread, block by block (BLOCK_S): chain,
   detectors, the decision rule's verdicts, episodes
   (:class:`rcatool.engine.valve.Channel`).

The front end of the next piece overlaps the valves' work on the previous
one, and each valve, on its own thread, starts on the next piece as soon as it
has finished one (at most two pieces are held). What a report draws of a record held in memory (whole-record traces) is
computed after the verdicts, from the same rows; a record streamed from disk
gets a bounded timeline instead.
"""

from __future__ import annotations

import dataclasses
import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from rcatool.diagnosis.baseline import (baseline_change_point, baseline_residuals,
                                        baseline_verdict, default_baseline_s,
                                        noise_from_baseline)
from rcatool.diagnosis.chain import CHAIN_KEYS, resolve_drift_modes
from rcatool.diagnosis.command_timing import commands_held, first_response
from rcatool.diagnosis.frontend import CausalFront, smoothed_front
from rcatool.diagnosis.nuisance import nuisance_prior
from rcatool.diagnosis.settings import DiagnoseSettings
from rcatool.diagnosis.window import other_input
from rcatool.engine.history import History
from rcatool.engine.logs import CommandHold, compression_deviations
from rcatool.engine.selfcal import BaselineCalibration, calibrate_on_baseline
from rcatool.engine.timeline import Envelope, nice_step
from rcatool.engine.valve import Channel
from rcatool.engine.windows import HISTORY_S
from rcatool.errors import ConfigError, InputError
from rcatool.io.chunks import DEFAULT_CHUNK_ROWS
from rcatool.io.logdata import LogData
from rcatool.model.plant import Plant
from rcatool.signal import derivative

__all__ = ["Engine", "StreamSettings", "BLOCK_S"]

#: Rows are processed in blocks of this length [s] (a model change re-runs at most the
#: rest of one block).
BLOCK_S = 3600.0


def _inlets_logged(log: LogData) -> tuple[bool, bool]:
    """Whether the log has the process and the utility inlet temperature (Tpi, Tui)."""
    return ("Tpi" in log.signals, "Tui" in log.signals)


def _stored_paths(plant: Plant) -> set[str]:
    """The paths (``held``/``ramp``) the plant's stored calibration replayed its windows'
    commands on (each window records ``commands``); empty without one."""
    windows = (plant.calibration or {}).get("windows", []) or []
    return {w.get("commands") for w in windows if isinstance(w, dict)} - {None}


def _with_stored_timing(settings: DiagnoseSettings, plant: Plant) -> DiagnoseSettings:
    """``settings`` with ``command_timing = "auto"`` resolved by a stored calibration: the
    path its windows replayed the commands on, when they all took one. Its constants were
    fitted on that path, so a diagnosis on the other would meet a model that does not fit
    (a calibration made with ``--command-timing held`` on a 1-s log of the controller's own
    clock, diagnosed with ``auto``, would ramp every move half a period early). An explicit
    setting stands, and warns when it differs."""
    paths = _stored_paths(plant)
    if settings.command_timing != "auto" or len(paths) != 1:
        return settings
    return dataclasses.replace(settings, command_timing=paths.pop())


@dataclass(frozen=True)
class StreamSettings:
    """How a record is read: memory and parallelism only, never a verdict.

    chunk_rows : rows read per chunk (memory scales with it, not with the record).
    timeline_buckets : about this many buckets in a streamed report's timeline.
    threads : valves processed in parallel (1 or 2).
    """

    chunk_rows: int = DEFAULT_CHUNK_ROWS
    timeline_buckets: int = 4000
    threads: int = 2

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


class Engine:
    """Feed a record's chunks with :meth:`feed`, then :meth:`flush`; the valves' results
    are then in :attr:`channels` (see :mod:`rcatool.engine.result` for the report).

    Parameters
    ----------
    plant : Plant
    settings : DiagnoseSettings
    stream : StreamSettings
    total_rows : int or None
        Rows of the record, when known (sets the default baseline and timeline).
    keep_all : bool
        Keep every row (a record held in memory: its report draws whole-record
        traces); else HISTORY_S of rows.
    """

    def __init__(self, plant: Plant, settings: DiagnoseSettings, stream: StreamSettings,
                 total_rows: int | None, *, keep_all: bool = False):
        self.plant = plant
        self.s = _with_stored_timing(settings, plant)
        self.stream = stream
        self.total_rows = total_rows
        self.keep_all = keep_all
        self.dt: float | None = None
        self.channels: list[Channel] = []
        self.env: Envelope | None = None
        self.warnings: list[str] = []
        self.baseline_rows: list = []
        self.baseline_n: int | None = None
        self.baseline_span = (0.0, 0.0)
        self.baseline_faulty = False
        self.front: CausalFront | None = None
        self.estimator: list = []
        self.calibration = BaselineCalibration(plant)
        self.drift = None
        self.compression: dict = {}
        self.rows = 0
        self.t_last = 0.0
        self.hold = CommandHold()
        # one worker per valve: a valve's blocks run in order on its own thread, and a valve
        # that finishes a piece starts on the next one without waiting for the other
        self.pools = [ThreadPoolExecutor(max_workers=1) for _ in range(2)] \
            if stream.threads > 1 else None
        self._running = None
        self._seg_t0 = None
        self._seg_row = 0

    # input -------------------------------------------------------------------------------
    def feed(self, start_s: float, log: LogData, new_segment: bool) -> None:
        """Add one chunk (a LogData whose first sample is at ``start_s`` on the record axis)."""
        if self.dt is None:
            self.dt = log.dt
        segs = log.segments or [(0, len(log))]
        for k, (a, b) in enumerate(segs):
            if b <= a:
                continue
            piece = {n: np.asarray(v[a:b], dtype=float) for n, v in log.signals.items()}
            new = new_segment or k > 0
            t_first = start_s + float(log.time_s[a])
            if new or self._seg_t0 is None:
                self._seg_t0, self._seg_row = t_first, 0
            # times from the row count within the segment: independent of the chunking
            piece["t"] = self._seg_t0 + (self._seg_row + np.arange(b - a)) * self.dt
            self._seg_row += b - a
            self._piece(self.hold.piece(piece, new), new)

    def _piece(self, piece: dict, new_segment: bool) -> None:
        if self.front is None:
            self.baseline_rows.append((piece, new_segment))
            have = sum(len(p["t"]) for p, _ in self.baseline_rows)
            if self.baseline_n is None:
                self.baseline_n = self._baseline_rows()
            if have >= self.baseline_n or (len(self.baseline_rows) > 1 and new_segment):
                self._start()
            return
        self._process(piece, new_segment)

    def flush(self) -> None:
        """The record has ended: start on a record shorter than its baseline, finish the
        valves' work, and judge the alarms still waiting for data."""
        if self.front is None and self.baseline_rows:
            self.baseline_n = sum(len(p["t"]) for p, _ in self.baseline_rows)
            self._start()
        self._drain()
        for ch in self.channels:
            ch.settle()
        for pool in self.pools or ():
            pool.shutdown()

    def _baseline_rows(self) -> int:
        if self.s.baseline_until_s is not None:
            if self.s.baseline_until_s < 0:
                raise ConfigError(f"--baseline-until {self.s.baseline_until_s:g} s lies before "
                                  "the first sample at 0 s")
            return max(2, int(math.floor(self.s.baseline_until_s / self.dt + 1e-9)) + 1)
        dur = self.total_rows * self.dt if self.total_rows else None
        return max(2, int(round(default_baseline_s(dur, self.dt) / self.dt)))

    # baseline ----------------------------------------------------------------------------
    def _start(self) -> None:
        """Tune, check and calibrate on the baseline, then process the buffered pieces."""
        s = self.s
        dt = self.dt
        declared = self.plant
        pieces = self.baseline_rows
        self.baseline_rows = []
        k = 1
        while k < len(pieces) and not pieces[k][1]:
            k += 1
        first = {key: np.concatenate([p[key] for p, _ in pieces[:k]]) for key in pieces[0][0]}
        nb = self._baseline_n_of(first)
        if nb < derivative.MIN_SAMPLES:
            raise InputError(f"the record's first segment has {nb} samples: too short for a "
                             f"baseline (need {derivative.MIN_SAMPLES})")
        noted = len(self.warnings)
        nb, warm, baseline, (lb, front, res) = self._checked_baseline(first)
        if s.command_timing == "auto" and s.ramps(dt) and self.calibration.applied:
            # a slow log is taken for an export unless its readings show the moves at
            # their samples (rcatool.diagnosis.command_timing); only with the sensor lag
            # the self-calibration fitted (an unmodelled lag attenuates the first response
            # of an export too: 0.16-0.27 of the line's on the nominal plant at 1 s)
            held = baseline_residuals(lb, self.plant, front, warm, s.replay_step_s, False)
            beta, se, moves = first_response(held, res, lb.signals, self.plant)
            if commands_held(beta, se):
                # the baseline is checked and calibrated again, all with held commands
                s = self.s = dataclasses.replace(s, command_timing="held")
                del self.warnings[noted:]
                self.warnings.append(
                    f"commands taken as held (the log is on the controller's clock): at the "
                    f"first sample showing each of the baseline's {moves} command moves the "
                    f"readings had not responded yet ({beta:.2f} +- {se:.2f} of the response "
                    "a straight line between samples predicts); give --command-timing ramp "
                    "for a historian export")
                self.plant = declared
                nb, warm, baseline, (lb, front, res) = self._checked_baseline(first)
        inlets = _inlets_logged(lb)
        if self.plant.calibration:
            self.warnings.extend(f"stored calibration: {w}" for w in
                                 self.plant.calibration.get("drift_warnings", []) or [])
            mine = s.command_path(dt)
            theirs = _stored_paths(self.plant) - {mine}
            if theirs:
                self.warnings.append(f"stored calibration: it replayed the commands as "
                                     f"{'/'.join(sorted(theirs))} between samples, this "
                                     f"diagnosis as {mine} (--command-timing): its constants "
                                     "may not fit this log")
        if s.estimator_r is None:
            r_fix = noise_from_baseline(front, res)
            if r_fix:
                lb, front, res = baseline(nb, self.plant, r_fix)
        self.estimator = front.estimator
        self.compression = compression_deviations(self.plant, first["t"][:nb],
                                                  {k: v[:nb] for k, v in first.items()})
        unseen = [tag for tag in ("Tp", "Tu")
                  if self.compression.get(tag, {}).get("source") == "not identifiable"]
        if unseen:
            self.warnings.append(f"{', '.join(unseen)}: no historian compression seen (raw "
                                 "scans, or an export coarser than the archive), so no "
                                 "allowance is made for it (give [log] compression_deviation "
                                 "if the log comes from a compressing historian)")
        est = front.estimator[0]
        self.front = CausalFront(self.plant, est, dt, s.min_drive_K)
        self.baseline_span = (float(first["t"][0]), float(first["t"][nb - 1]))
        rows, source = self.calibration.nuisance_rows()
        keep = None if self.keep_all else int(round(HISTORY_S / dt))
        self.keep = keep
        total_s = (self.total_rows or nb * 4) * dt
        self.env = Envelope(nice_step(total_s, self.stream.timeline_buckets),
                            ["Tp", "Tu", "pc1", "pc2", "e_T:process", "e_T:utility"])
        self.env_stride = max(1, int(round(1.0 / dt)))
        self.channels = []
        for j in range(len(self.plant.valves)):
            prior = nuisance_prior(self.plant, j, inlets[j], rows, source)
            ch = Channel(j, self.plant, dt, est, s, self.drift, warm, nb, prior,
                         keep_traces=self.keep_all,
                         compression_K=self._compression_K(("Tp", "Tu")[j], ("Tu", "Tp")[j]))
            ch.hist = History()
            self.channels.append(ch)
        for piece, new in pieces:
            self._process(piece, new)

    def _baseline_n_of(self, first: dict) -> int:
        """Samples of the baseline the record's first segment ``first`` holds."""
        return min(self.baseline_n, len(first["t"]))

    def _checked_baseline(self, first: dict):
        """The baseline's change-point check and calibration, with the commands' path of the
        current settings (``self.s``) from ``self.plant``: sets ``baseline_faulty``,
        ``drift``, ``calibration`` (and ``plant`` when it applies). Returns (baseline
        samples, warm-up samples, ``baseline(nb, plant, r_fixed=None)`` that builds a
        baseline's (LogData, front end, residuals), and that triple as calibrated)."""
        s = self.s
        dt = self.dt
        nb = self._baseline_n_of(first)
        warm = min(int(round(s.detection.warmup_s / dt)), nb)

        def baseline(nb, plant, r_fixed=None):
            lb = LogData(path=None, sha256=None, rows=nb, time_s=first["t"][:nb] - first["t"][0],
                         t0=None, dt=dt, signals={key: v[:nb] for key, v in first.items()
                                                  if key != "t"}, segments=[(0, nb)])
            front = smoothed_front(lb, plant, s, [(0, nb)], r_fixed=r_fixed)
            return lb, front, baseline_residuals(lb, plant, front, warm, s.replay_step_s,
                                                 s.ramps(dt))

        lb, front, res = baseline(nb, self.plant)
        cp = baseline_change_point(res, dt)
        trial = None
        if cp is not None:
            cp, trial = self._calibrated_change_point(lb, (warm, nb), baseline, dt, cp)
        stop, faulty = baseline_verdict(cp, first["t"], dt, s.baseline_until_s is not None,
                                        self.warnings)
        if stop is not None:
            nb = stop
            warm = min(warm, nb)
            lb, front, res = baseline(nb, self.plant)
        self.baseline_faulty = faulty
        self.drift = resolve_drift_modes(s.drift_model, all(_inlets_logged(lb)))
        rebuilt = None
        if trial is not None and stop is None and not faulty:
            # the baseline kept is the one the check calibrated: that calibration stands
            self.calibration, cal_warnings, rebuilt = trial
            self.warnings.extend(cal_warnings)
        else:
            self.calibration = calibrate_on_baseline(lb, self.plant, (warm, nb), s.calibrate,
                                                     faulty, self.warnings, s.command_timing)
        if self.calibration.applied:
            self.plant = self.calibration.plant
            lb, front, res = rebuilt or baseline(nb, self.plant)
        return nb, warm, baseline, (lb, front, res)

    def _calibrated_change_point(self, lb, window, baseline, dt, cp):
        """The baseline's change point ``cp`` (found with the plant file's constants) as the
        self-calibrated model sees it: a command move on a plant off its data sheet steps
        the residual of the declared model, so a change that the nuisance constants (hA, Cv,
        lag, inlets, fitted on the whole baseline) explain is no change (the decision
        rule's principle, docs/decision.md); a fault inside the baseline still leaves a step
        the constant constants cannot absorb. Without self-calibration ``cp`` stands.

        Returns (change point or None, (calibration, its warnings, ``baseline(...)`` with
        the calibrated plant or None)): the baseline is calibrated once, and when it is
        kept whole that calibration is the record's."""
        warnings: list = []
        trial = calibrate_on_baseline(lb, self.plant, window, self.s.calibrate, False, warnings,
                                      self.s.command_timing)
        if not trial.applied:
            return cp, (trial, warnings, None)
        rebuilt = baseline(window[1], trial.plant)
        return baseline_change_point(rebuilt[2], dt), (trial, warnings, rebuilt)

    def _compression_K(self, own: str, other: str) -> float:
        """Bound [K] of the compression error in a valve's temperature residual: its own
        reading's deviation plus the other's, which enters the replay as its input with a
        gain below 1 (a bound, not a variance); NaN (not identifiable) counts 0."""
        vals = [self.compression.get(k, {}).get("value", 0.0) for k in (own, other)]
        return float(sum(v for v in vals if math.isfinite(v)))

    # per piece ---------------------------------------------------------------------------
    def _inputs(self, piece: dict, new_segment: bool) -> dict:
        """Front end of a piece and the valves' output arrays."""
        n = len(piece["t"])
        tau = self.plant.process.sensor_tau
        arrs = {"t": piece["t"]}
        for k in ("Tp", "Tu", "pc1", "pc2"):
            arrs[k] = piece[k]
        arrs.update(self.front.piece(piece, new_segment))
        for ch in self.channels:
            o = ch.other
            arrs["To:" + ch.name] = other_input(piece[o], arrs[o + "_kf0"], arrs[o + "_kf1"], tau)
            for key in CHAIN_KEYS:
                arrs[f"{key}:{ch.name}"] = np.empty((n, 2)) if key == "X" else np.empty(n)
        return arrs

    def _process(self, piece: dict, new_segment: bool) -> None:
        """One piece: each valve on its own thread, block by block."""
        n = len(piece["t"])
        arrs = self._inputs(piece, new_segment)
        step = max(1, int(round(BLOCK_S / self.dt)))
        blocks = [({k: v[a:a + step] for k, v in arrs.items()}, new_segment and a == 0)
                  for a in range(0, n, step)]

        def run(ch):
            mine_keys = [k for k in arrs if ":" not in k or k.endswith(":" + ch.name)]
            for blk, new in blocks:
                rows = {k: blk[k] for k in mine_keys}
                keep = ch.hist.n + len(rows["t"]) if self.keep is None else self.keep
                ch.block(keep, rows, new)

        if self.pools is not None and len(self.channels) > 1:
            # queued behind the previous piece on each valve's thread; then wait for that
            # piece (so at most two pieces' arrays are held)
            futures = [pool.submit(run, ch) for pool, ch in zip(self.pools, self.channels)]
            done = self._wait()
            self._running = (futures, arrs)
        else:
            done = self._wait()
            for ch in self.channels:
                run(ch)
            self._running = ([], arrs)
        if done is not None:
            self._account(done)

    def _wait(self) -> dict | None:
        if self._running is None:
            return None
        futures, arrs = self._running
        self._running = None
        for f in futures:
            f.result()
        return arrs

    def _account(self, arrs: dict) -> None:
        """A finished piece: add it to the timeline and the row count."""
        self.env.add(arrs["t"], {"Tp": arrs["Tp"], "Tu": arrs["Tu"], "pc1": arrs["pc1"],
                                 "pc2": arrs["pc2"], "e_T:process": arrs["eTr:process"],
                                 "e_T:utility": arrs["eTr:utility"]}, stride=self.env_stride)
        self.rows += len(arrs["t"])
        self.t_last = float(arrs["t"][-1])

    def _drain(self) -> None:
        done = self._wait()
        if done is not None:
            self._account(done)
