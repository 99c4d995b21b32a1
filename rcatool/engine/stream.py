"""Streaming diagnosis of long records in bounded memory, with every fault episode.

``diagnose_stream(paths, plant)`` walks a record chunk by chunk
(:mod:`rcatool.io.chunks`) and carries every state from one chunk to the next:

1. **Baseline.** The first ``baseline_s`` of the record (default 25 % of it,
   between 10 s and 1 h) tunes the derivative estimator (:func:`rcatool.signal.derivative.estimate`,
   noise level re-estimated from the model residual as the in-memory path
   does) and is checked for a change-point (:mod:`rcatool.engine.pipeline`).
2. **Front end**, per chunk: causal Kalman filter of Tp, Tu with the tuned
   q, r (state carried), sensor inverse, flow reconstruction (eq. 11 inverted,
   conditioning guard).
3. **Detection chain** per valve (:func:`rcatool.diagnosis.kernels.valve_chunk`,
   the two valves in parallel threads): detection observer, matched flow
   residual and output-error residual, slow-drift tracking; thresholds from
   the baseline (:func:`rcatool.diagnosis.detection.fit_cusum`): a CUSUM on the flow
   residual, one on the temperature residual, and a slow CUSUM on 30-s block
   means of the raw temperature residual that sees drifts too slow for the
   others (incipient faults over hours to days).
4. **Episodes.** An alarm waits ``FIT_AFTER_S`` for data, then the offline
   fit of every cause over the window around it (:func:`rcatool.diagnosis.fits.isolate`,
   relative to the valve's *current* model) confirms or rejects it. A
   confirmed change updates the valve's model (the detectors re-arm against
   it): a new cause opens an episode; a further change of an active cause is
   a new size estimate of its episode (the trend of an incipient fault); a
   change that brings the cumulative deviation back to nominal (within
   ``REPAIR_FRACTION`` of it or 3 sigma) ends the episode: the valve was
   repaired, and detection continues against the nominal model.

**Equivalence.** Every step is a function of the samples only: the kernels
keep their complete state, alarms and re-arming happen at fixed samples, and
the history kept for the fits (``HISTORY_S``) covers every window. The report
is therefore the same for any chunk size; one chunk holding the whole record
is the in-memory run of the same engine (tested). It is not the result of
:func:`rcatool.engine.pipeline.diagnose`, which smooths the whole record and runs the
friction move test: on a short log both find the same faults (tested), with
slightly different times and sizes.
"""

from __future__ import annotations

import dataclasses
import math
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rcatool.diagnosis import kernels as K
from rcatool.signal import derivative
from rcatool.model.actuator import flow_gain, steady_travel
from rcatool.io.chunks import DEFAULT_CHUNK_ROWS, RecordReader
from rcatool.diagnosis.detection import CUSUM_CLIP, chi2_ppf, cusum_chunk, fit_cusum, siegmund_h
from rcatool.signal.drift import TAU_PER_WINDOW, new_trend_state, resolve_drift_model, trend_chunk
from rcatool.errors import InputError
from rcatool.model.faults import CAUSES
from rcatool.io.logdata import LogData
from rcatool.diagnosis.fits import FluidContext, isolate
from rcatool.io.logconfig import LogConfig, parse_log_table
from rcatool.diagnosis.observers import design_observer
from rcatool.model.plant import Plant, default_plant, load_plant
from rcatool.model.process import sensor_inverse
from rcatool.diagnosis.result import Candidate, Detection, Diagnosis, Episode, EpisodeWindow, RecordInfo, \
    RootCause, Timeline, TrendPoint, ValveDiagnosis

__all__ = ["StreamSettings", "diagnose_stream", "diagnose_log_streamed"]

#: History kept for the fits around an alarm [s].
HISTORY_S = 1800.0
# An alarm is fitted with FIT_AFTER_S of data after it and FIT_BEFORE_S before it
# (or from the detector's onset estimate minus FIT_MARGIN_S), as in memory.
from rcatool.engine.pipeline import FIT_AFTER_S, FIT_BEFORE_S, FIT_MARGIN_S  # noqa: E402
#: Longest look-back of a fit window before the alarm [s] (fast rules / slow rule).
FIT_MAX_BEFORE_S = 300.0
SLOW_WINDOW_S = 1200.0
#: ... and for the size updates of a growing (incipient) episode [s].
REGROW_WINDOW_S = 300.0
#: A growing episode's size updates rank every cause again for its first updates
#: and then every this many (the others refit only its own cause).
REIDENTIFY_EVERY = 5
#: BIC gain a fixed-onset step of some cause must reach for the full fit to run.
SCREEN_BIC = 2.5
#: Shares of the false-alarm budget: flow CUSUM, temperature CUSUM, slow block CUSUM.
FLOW_SHARE, OE_SHARE, SLOW_SHARE = 0.45, 0.45, 0.10
#: A change that leaves less than this fraction of an episode's deviation ends it.
REPAIR_FRACTION = 0.25
#: Rows are processed in blocks of this length [s] (a model switch re-runs the
#: rest of one block with the new model).
BLOCK_S = 3600.0
#: Smallest block-mean shift the slow detector is tuned to [K].
SLOW_FLOOR_K = 0.005
#: Fewest baseline blocks that calibrate the slow detector.
SLOW_MIN_BLOCKS = 20


@dataclass(frozen=True)
class StreamSettings:
    """Settings of the streaming engine (recorded in the report).

    chunk_rows : rows read per chunk (memory scales with it, not with the record).
    baseline_s : healthy baseline at the record's start [s] (None: 25 % of
        the record when its length is known, between 10 s and 1 h; 1 h otherwise).
    replay_step_s : integration step of the replays of the confirmation fits [s].
    kernel_step_s : integration step of the per-sample detection replays [s].
        Both RK4 with exact valve sub-steps; at 0.1 s the local error is ~1e-5 of
        the temperature differences, far below sensor noise (measured on the
        month benchmark: the same episodes, onsets and sizes to the printed
        digits as with 0.05 s), and the replays run twice as fast.
    slow_block_s : block length of the slow-drift detector [s].
    timeline_buckets : about this many buckets in the report's timeline.
    threads : valves processed in parallel (1 or 2).
    """

    chunk_rows: int = DEFAULT_CHUNK_ROWS
    baseline_s: float | None = None
    replay_step_s: float = 0.1
    kernel_step_s: float = 0.1
    slow_block_s: float = 30.0
    timeline_buckets: int = 4000
    threads: int = 2

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


# ----------------------------------------------------------------------------- state

@dataclass
class _Pending:
    index: int          # global sample of the alarm
    onset: int | None   # global sample of the detector's onset estimate
    rule: str
    threshold: float
    unit: str
    confirm: int        # global sample at which the fit runs


@dataclass
class _Ep:
    """An episode while it is being followed."""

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
    trend: list = field(default_factory=list)
    end_s: float | None = None
    window: EpisodeWindow | None = None


class _Channel:
    """One valve: its model, kernel state, detectors and episodes."""

    def __init__(self, j: int, valve, plant: Plant, dt: float, est: dict, s: StreamSettings,
                 speedup: float, drift_model: str = "level", warm_n: int = 0,
                 drift_window_s: float = 120.0):
        self.j = j
        self.drift_model = drift_model      # "trend" or "level" (rcatool.signal.drift)
        self.drift_tau_s = drift_window_s / TAU_PER_WINDOW
        self.warm_n = warm_n
        self.nominal = valve
        self.name = valve.name
        self.own, self.other = ("Tp", "Tu") if j == 0 else ("Tu", "Tp")
        self.cmd = valve.command_column
        self.dt = dt
        self.speedup = speedup
        self.plant = plant
        self.est = est[self.own]
        self.nsub = max(1, int(math.ceil(dt / s.kernel_step_s - 1e-9)))
        self.block_n = max(1, int(round(1.0 / dt)))
        self.nb = max(1, int(round(drift_window_s / (self.block_n * dt))))
        self.dev = {c: 0.0 for c in CAUSES}
        self.P = np.zeros(K.P_SIZE)
        self.S = np.zeros(K.S_SIZE)
        self._set_model()
        self._set_filter()
        self.reset_drift()
        self.flow_model = self.oe_model = self.slow = None
        self.pending: _Pending | None = None
        self.begin = 0          # first global sample the detectors may look at
        self.cus = {}           # detector states
        self.episodes: list[_Ep] = []
        self.active: dict[str, _Ep] = {}
        self.rejected = 0
        self.notes: list[str] = []
        self.hist = _History()      # this valve's rows: inputs (shared views) and its outputs
        self.seg_start = 0          # global index of the current segment's first row

    # model ---------------------------------------------------------------------------
    @property
    def model(self):
        return self.model_for(self.dev)

    def model_for(self, dev: dict):
        """The valve with the parameter deviations ``dev`` (the leak is a command offset)."""
        v = self.nominal
        return dataclasses.replace(v, mu=v.mu + dev["stem_friction"], dP=v.dP + dev["pressure_drop"],
                                   k=v.k + dev["spring_stiffness"])

    @property
    def pcoff(self) -> float:
        return self.dev["pneumatic_leak"]

    def _set_model(self):
        m = self.model
        d = design_observer(m, self.dt, speedup=self.speedup)
        proc = self.plant.process
        P = self.P
        P[K.P_M], P[K.P_MU], P[K.P_K], P[K.P_AA] = m.m, m.mu, m.k, m.Aa
        P[K.P_C0], P[K.P_PCOFF] = flow_gain(m), self.pcoff
        P[K.P_AD:K.P_AD + 4] = np.asarray(d.Ad, dtype=float).ravel()
        P[K.P_BD:K.P_BD + 2] = np.asarray(d.Bd, dtype=float).ravel()
        P[K.P_L:K.P_L + 2] = np.asarray(d.L, dtype=float).ravel()
        P[K.P_V] = proc.Vp if self.j == 0 else proc.Vu
        P[K.P_AHX] = proc.a if self.j == 0 else proc.b
        P[K.P_TAU], P[K.P_DT], P[K.P_NSUB] = proc.sensor_tau, self.dt, self.nsub

    def _set_filter(self):
        e = self.est
        F, Q = derivative.kinematic_model(e["model"], self.dt, e["q"])
        ss = derivative.steady_state(F, Q, e["r"])
        n = F.shape[0]
        F3 = np.zeros((3, 3))
        F3[:n, :n] = F
        K3 = np.zeros(3)
        K3[:n] = np.asarray(ss.K, dtype=float).ravel()
        self.P[K.P_KF_ORDER] = n
        self.P[K.P_KF_F:K.P_KF_F + 9] = F3.ravel()
        self.P[K.P_KF_K:K.P_KF_K + 3] = K3

    def reset_drift(self):
        """Fresh drift trackers of both residuals (after a restart of the chain)."""
        if self.drift_model == "trend":
            self.TS = [new_trend_state(self.block_n * self.dt, self.drift_tau_s)
                       for _ in range(2)]
            # the replay's start-up transient must not seed the trend (as in pipeline)
            self.drift_skip = self.warm_n
            return
        self.DB = np.zeros((2, self.block_n))       # the open block's values
        self.DR = np.zeros((2, self.nb))
        self.DS = np.zeros((2, self.nb))
        self.DM = np.zeros((2, 4))
        self.DM[:, K.D_LEVEL] = np.nan

    def init_state(self, x, T, kf):
        """Restart the chain at a sample: observer/open-loop valve state x, fluid T, Kalman kf."""
        S = self.S
        S[:] = 0.0
        S[K.S_X1], S[K.S_X2] = x
        S[K.S_OX1], S[K.S_OX2] = x
        S[K.S_MT] = S[K.S_OT] = T
        S[K.S_MS] = S[K.S_OS] = kf[0]
        S[K.S_KF:K.S_KF + 3] = kf
        S[K.S_HAVE] = 0.0
        self.reset_drift()

    def run(self, h: "_History", lo: int, hi: int):
        A = h.a
        e = A["e:" + self.name][lo:hi]
        K.valve_chunk(self.P, self.S, A[self.cmd][lo:hi], A["F" + self.own[1] + "_c"][lo:hi],
                      A[self.own][lo:hi], A["To:" + self.name][lo:hi],
                      A[self.other + "_c"][lo:hi], A["Tin:" + self.name][lo:hi],
                      e, A["eTr:" + self.name][lo:hi], A["X:" + self.name][lo:hi],
                      A["Fh:" + self.name][lo:hi])
        eTr, eT = A["eTr:" + self.name][lo:hi], A["eT:" + self.name][lo:hi]
        if self.drift_model == "trend":
            k = min(self.drift_skip, hi - lo)
            if k:
                self.drift_skip -= k
                e_in, eT_in = e.copy(), eTr.copy()
                e_in[:k] = np.nan
                eT_in[:k] = np.nan
            else:
                e_in, eT_in = e, eTr
            trend_chunk(e_in, e, self.block_n, self.TS[0])
            trend_chunk(eT_in, eT, self.block_n, self.TS[1])
            return
        K.drift_chunk(e, e, self.DB[0], self.DR[0], self.DS[0], self.DM[0], self.block_n,
                      self.nb)
        K.drift_chunk(eTr, eT, self.DB[1], self.DR[1], self.DS[1], self.DM[1], self.block_n,
                      self.nb)

    # detectors -----------------------------------------------------------------------
    def reset_detectors(self):
        self.cus = {"flow": (np.zeros(5), np.zeros(max(1, self._p(self.flow_model)))),
                    "oe": (np.zeros(5), np.zeros(max(1, self._p(self.oe_model)))),
                    "slow": (np.zeros(5), np.zeros(1)), "block": [0.0, 0, 0]}

    @staticmethod
    def _p(m):
        return 0 if m is None else len(m.phi)


class _Cat:
    """Read access to ``tail`` followed by ``block`` as one array (no copy of the block).

    A slice inside the block is a (writable) view of it; a slice across both is
    a new array; integer and (row, column) indexing work as on an ndarray.
    """

    __slots__ = ("tail", "block", "nt")

    def __init__(self, tail: np.ndarray, block: np.ndarray):
        self.tail, self.block, self.nt = tail, block, len(tail)

    def __len__(self) -> int:
        return self.nt + len(self.block)

    def __getitem__(self, key):
        row, rest = (key[0], key[1:]) if isinstance(key, tuple) else (key, ())
        nt = self.nt
        if isinstance(row, slice):
            a, b, _ = row.indices(len(self))
            if a >= nt:
                return self.block[(slice(a - nt, max(a, b) - nt),) + rest]
            if b <= nt:
                return self.tail[(slice(a, b),) + rest]
            return np.concatenate([self.tail[(slice(a, nt),) + rest],
                                   self.block[(slice(0, b - nt),) + rest]])
        i = int(row)
        if i < 0:
            i += len(self)
        return self.block[(i - nt,) + rest] if i >= nt else self.tail[(i,) + rest]


class _History:
    """The last rows of every per-sample array (at least ``keep``), plus the current block.

    ``a[key]`` reads as one array over [0, n): the rows kept from earlier blocks
    followed by the current block, which the kernels write in place. Only the
    kept rows are ever copied (when blocks are shorter than ``keep``).
    """

    def __init__(self):
        self.a: dict[str, _Cat] = {}
        self.g0 = 0          # global index of row 0
        self.n = 0
        self._tail: dict | None = None
        self._block: dict | None = None

    def append(self, new: dict[str, np.ndarray], keep: int):
        if self._block is None:
            tail = {k: v[:0] for k, v in new.items()}
        else:
            drop = max(0, self.n - keep)
            tail = {}
            for k in new:
                t, b = self._tail[k], self._block[k]
                tail[k] = b[drop - len(t):] if drop >= len(t) else np.concatenate([t[drop:], b])
            self.g0 += drop
        self._tail, self._block = tail, new
        self.a = {k: _Cat(tail[k], new[k]) for k in new}
        self.n = len(tail["t"]) + len(new["t"])


class _Envelope:
    """Per-bucket min/mean/max of a few series, streamed (the report's timeline)."""

    def __init__(self, step_s: float, names):
        self.step = step_s
        self.names = list(names)
        self.idx: list[np.ndarray] = []
        self.stats = {k: [] for k in self.names}

    def add(self, t: np.ndarray, series: dict, stride: int = 1):
        """Add samples; with ``stride`` > 1 every stride-th one (a figure's envelope)."""
        if stride > 1:
            t = t[::stride]
            series = {k: v[::stride] for k, v in series.items()}
        b = np.floor(t / self.step).astype(np.int64)
        if b.size == 0:
            return
        starts = np.flatnonzero(np.r_[True, b[1:] != b[:-1]])
        self.idx.append(b[starts])
        for k in self.names:
            x = series[k]
            fin = np.isfinite(x)
            xs = np.where(fin, x, 0.0)
            cnt = np.add.reduceat(fin.astype(np.int64), starts)
            tot = np.add.reduceat(xs, starts)
            lo = np.minimum.reduceat(np.where(fin, x, np.inf), starts)
            hi = np.maximum.reduceat(np.where(fin, x, -np.inf), starts)
            self.stats[k].append((cnt, tot, lo, hi))

    def timeline(self) -> Timeline:
        if not self.idx:
            return Timeline(time_s=np.zeros(0), step_s=self.step, series={})
        idx = np.concatenate(self.idx)
        uniq, inv = np.unique(idx, return_inverse=True)
        series = {}
        for k in self.names:
            cnt, tot, lo, hi = (np.concatenate(p) for p in zip(*self.stats[k]))
            c = np.bincount(inv, cnt, len(uniq))
            s = np.bincount(inv, tot, len(uniq))
            mn = np.full(len(uniq), np.inf)
            mx = np.full(len(uniq), -np.inf)
            np.minimum.at(mn, inv, lo)
            np.maximum.at(mx, inv, hi)
            with np.errstate(invalid="ignore", divide="ignore"):
                mean = np.where(c > 0, s / np.maximum(c, 1), np.nan)
            mn[~np.isfinite(mn)] = np.nan
            mx[~np.isfinite(mx)] = np.nan
            series[k] = (mn, mean, mx)
        return Timeline(time_s=uniq * self.step, step_s=self.step, series=series)


# ----------------------------------------------------------------------------- engine

def _nice_step(total_s: float, buckets: int) -> float:
    raw = max(1.0, total_s / max(buckets, 1))
    for s in (1, 2, 5, 10, 15, 30, 60, 120, 300, 600, 900, 1800, 3600, 7200, 10800, 21600,
              43200, 86400):
        if s >= raw:
            return float(s)
    return 86400.0 * math.ceil(raw / 86400.0)


class StreamEngine:
    """The streaming diagnosis (see module doc); feed chunks, then :meth:`finish`."""

    def __init__(self, plant: Plant, dsettings, s: StreamSettings, total_rows: int | None):
        self.plant = plant
        self.ds = dsettings
        self.s = s
        self.total_rows = total_rows
        self.dt = None
        self.channels: list[_Channel] = []
        self.env = None
        self.warnings: list[str] = []
        self.baseline_rows: list = []     # buffered pieces until the baseline is complete
        self.baseline_n = None
        self.baseline_span = (0.0, 0.0)
        self.est = None
        self.fluid_kf = {}
        self.rows = 0
        self.t_last = 0.0
        self.pool = ThreadPoolExecutor(max_workers=2) if s.threads > 1 else None
        self._running = None            # (futures, arrays) of the piece the valves work on
        self._seg_t0 = None
        self._seg_row = 0
        self._cal, self._applied = None, ()   # baseline self-calibration, what it applied
        self.drift_model = "level"      # resolved at the baseline (rcatool.signal.drift)
        self.beyond_inlet = False       # move-test alarms judged beyond an inlet drift

    # input ---------------------------------------------------------------------------
    def feed(self, start_s: float, log: LogData, new_segment: bool):
        """Add one chunk (a LogData on the record axis starting at ``start_s``)."""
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
            self._piece(piece, new)

    def _piece(self, piece: dict, new_segment: bool):
        if self.est is None:
            self.baseline_rows.append((piece, new_segment))
            have = sum(len(p["t"]) for p, _ in self.baseline_rows)
            if self.baseline_n is None:
                self.baseline_n = self._baseline_rows()
            if have >= self.baseline_n or (len(self.baseline_rows) > 1 and new_segment):
                self._start()
            return
        self._process_blocks(piece, new_segment)

    def _process_blocks(self, piece: dict, new_segment: bool):
        """Process a piece: each valve on its own thread, block by block (BLOCK_S).

        The valves are independent once the front end is computed, so each runs
        all blocks of the piece without waiting for the other; a model switch
        re-runs at most the rest of one block.
        """
        n = len(piece["t"])
        arrs = self._inputs(piece, new_segment)
        step = max(1, int(round(BLOCK_S / self.dt)))
        blocks = [({k: v[a:a + step] for k, v in arrs.items()}, new_segment and a == 0)
                  for a in range(0, n, step)]

        def run(ch):
            for blk, new in blocks:
                self._valve_block(ch, blk, new)

        # the front end of this piece (above) overlapped the valves' work on the
        # previous one, which must be done before this piece's starts; that piece's
        # timeline is added once the valves are busy again (it only reads its arrays)
        done = self._wait()
        if self.pool is not None and len(self.channels) > 1:
            self._running = ([self.pool.submit(run, ch) for ch in self.channels], arrs)
        else:
            for ch in self.channels:
                run(ch)
            self._running = ([], arrs)
        if done is not None:
            self._account(done)

    def _wait(self) -> dict | None:
        """Wait for the valves' work on the last piece; its arrays (None if none)."""
        if self._running is None:
            return None
        futures, arrs = self._running
        self._running = None
        for f in futures:
            f.result()
        return arrs

    def _account(self, arrs: dict):
        """A finished piece: add it to the timeline and the row count."""
        self.env.add(arrs["t"], {"Tp": arrs["Tp"], "Tu": arrs["Tu"], "pc1": arrs["pc1"],
                                 "pc2": arrs["pc2"], "e_T:process": arrs["eTr:process"],
                                 "e_T:utility": arrs["eTr:utility"]}, stride=self.env_stride)
        self.rows += len(arrs["t"])
        self.t_last = float(arrs["t"][-1])

    def drain(self):
        """Wait for the valves' work on the last piece, then add it to the timeline."""
        done = self._wait()
        if done is not None:
            self._account(done)

    def flush(self):
        """End of the record: start on a record shorter than its baseline, finish the work."""
        if self.est is None and self.baseline_rows:
            self.baseline_n = sum(len(p["t"]) for p, _ in self.baseline_rows)
            self._start()
        self.drain()

    def _baseline_rows(self) -> int:
        from rcatool.engine.pipeline import BASELINE_FRACTION, BASELINE_MAX_S, BASELINE_MIN_S
        if self.s.baseline_s is not None:
            return max(2, int(round(self.s.baseline_s / self.dt)))
        if self.total_rows:
            want = min(max(BASELINE_FRACTION * self.total_rows * self.dt, BASELINE_MIN_S),
                       BASELINE_MAX_S)
        else:
            want = BASELINE_MAX_S
        return max(2, int(round(want / self.dt)))

    # baseline ------------------------------------------------------------------------
    def _start(self):
        """Tune the estimator on the baseline, then process the buffered pieces."""
        from rcatool.engine import pipeline as PL
        pieces = self.baseline_rows
        self.baseline_rows = []
        # the baseline lies in the first segment: join its pieces
        k = 1
        while k < len(pieces) and not pieces[k][1]:
            k += 1
        first = {key: np.concatenate([p[key] for p, _ in pieces[:k]]) for key in pieces[0][0]}
        nb = min(self.baseline_n, len(first["t"]))
        if nb < derivative.MIN_SAMPLES:
            raise InputError(f"the record's first segment has {nb} samples: too short for a "
                             f"baseline (need {derivative.MIN_SAMPLES})")
        def baseline(nb):
            """The first nb rows as a log, and the nominal model's residuals on them."""
            lb = LogData(path=None, sha256=None, rows=nb, time_s=first["t"][:nb] - first["t"][0],
                         t0=None, dt=self.dt,
                         signals={key: v[:nb] for key, v in first.items() if key != "t"},
                         segments=[(0, nb)])
            front = PL._front_end(lb, self.plant, self.ds, [(0, nb)])
            return lb, front, PL._baseline_residuals(lb, self.plant, front, (warm, nb), (0, nb))

        warm = min(int(round(self.ds.detection.warmup_s / self.dt)), nb)
        lb, front, res = baseline(nb)
        # as in memory: a default baseline that holds a change ends before it
        stop, faulty_base = PL._baseline_verdict(PL._baseline_change_point(res, self.dt),
                                                 first["t"], 0, self.dt, self.ds, self.warnings)
        if stop is not None:
            nb = stop
            warm = min(warm, nb)
            lb, front, res = baseline(nb)
        self.drift_model = resolve_drift_model(self.ds.drift_model, lb.signals, streaming=True)
        # as in memory: move-test alarms are confirmed beyond an unlogged inlet's drift
        self.beyond_inlet = resolve_drift_model(self.ds.drift_model, lb.signals) == "inlet"
        plant, self._cal, self._applied = PL._calibrate_on_baseline(
            lb, self.plant, (warm, nb), self.ds, faulty_base, self.warnings)
        if self._applied:
            self.plant = plant
            front = PL._front_end(lb, plant, self.ds, [(0, nb)])
            res = PL._baseline_residuals(lb, plant, front, (warm, nb), (0, nb))
        if self.ds.estimator_r is None:
            r_fix = PL._noise_from_baseline(front, res)
            if r_fix:
                front = PL._front_end(lb, self.plant, self.ds, [(0, nb)], r_fixed=r_fix)
        self.est = front.estimator[0]
        self.baseline_span = (float(first["t"][0]), float(first["t"][nb - 1]))
        self.baseline_end_g = nb            # global rows [0, nb) are the baseline
        total_s = (self.total_rows or nb * 4) * self.dt
        self.env = _Envelope(_nice_step(total_s, self.s.timeline_buckets),
                             ["Tp", "Tu", "pc1", "pc2", "e_T:process", "e_T:utility"])
        self.channels = [_Channel(j, v, self.plant, self.dt, self.est, self.s,
                                  self.ds.observer_speedup, self.drift_model, warm,
                                  self.ds.drift_window_s)
                         for j, v in enumerate(self.plant.valves)]
        self.keep = int(round(HISTORY_S / self.dt))
        # the timeline is drawn from 1-s samples (its buckets are >= 1 s)
        self.env_stride = max(1, int(round(1.0 / self.dt)))
        self.warm_n = warm
        for piece, new in pieces:
            self._process_blocks(piece, new)

    def _fit_channel(self, ch: _Channel):
        """A valve's detector thresholds from the baseline rows (still in its history)."""
        from rcatool.engine.pipeline import OE_FLOOR_K, OE_FLOOR_SPREAD
        rate = self.ds.detection.false_alarm_rate_per_h
        h = ch.hist
        lo = self.warm_n - h.g0
        hi = self.baseline_end_g - h.g0
        e = h.a["e:" + ch.name][lo:hi]
        eT = h.a["eT:" + ch.name][lo:hi]
        raw = h.a["eTr:" + ch.name][lo:hi]
        floor = self.ds.detection.floor_fraction * ch.nominal.flow_nominal
        ch.flow_model = fit_cusum(e, self.dt, floor, FLOW_SHARE * rate)
        fin = eT[np.isfinite(eT)]
        spread = 1.4826 * float(np.median(np.abs(fin - np.median(fin)))) if fin.size else 0.0
        ch.oe_model = fit_cusum(eT, self.dt, max(OE_FLOOR_K, OE_FLOOR_SPREAD * spread),
                                OE_SHARE * rate)
        ch.slow = self._fit_slow(raw, SLOW_SHARE * rate)
        if ch.flow_model is None and ch.oe_model is None:
            ch.notes.append("baseline too short to set thresholds; not diagnosed")
        ch.reset_detectors()
        ch.begin = self.warm_n

    def _fit_slow(self, raw: np.ndarray, rate: float):
        bn = max(1, int(round(self.s.slow_block_s / self.dt)))
        nbk = raw.size // bn
        if nbk < SLOW_MIN_BLOCKS:
            return None
        with np.errstate(invalid="ignore"):
            blocks = np.nanmean(raw[: nbk * bn].reshape(nbk, bn), axis=1)
        blocks = blocks[np.isfinite(blocks)]
        if blocks.size < SLOW_MIN_BLOCKS:
            return None
        center = float(np.median(blocks))
        sigma = max(1.4826 * float(np.median(np.abs(blocks - center))), 0.5 * float(np.std(blocks)))
        n = blocks.size
        sigma *= math.sqrt((n - 1) / chi2_ppf(0.01, n - 1))
        kappa = 0.5
        if 2 * kappa * sigma < SLOW_FLOOR_K:
            sigma = SLOW_FLOOR_K / (2 * kappa)
        hh = siegmund_h(kappa, (3600.0 / self.s.slow_block_s) / (rate / 2.0))
        return {"center": center, "sigma": sigma, "kappa": kappa, "h": hh, "block_n": bn,
                "min_shift": 2 * kappa * sigma}

    # per-piece processing ------------------------------------------------------------
    def _front(self, piece: dict, new_segment: bool) -> dict:
        """Causal estimates and reconstructed flows of one piece."""
        proc = self.plant.process
        out = {}
        for name in ("Tp", "Tu"):
            e = self.est[name]
            st = None if new_segment else self.fluid_kf.get(name)
            y = piece[name]
            if st is None:
                # prior from the first samples only, so it does not depend on the chunk size
                x0, P0 = derivative.default_initial_state(y[:10], self.dt, e["model"], e["r"])
                res = derivative.kalman_filter(y, self.dt, e["model"], e["q"], e["r"],
                                               x0=x0, P0=P0)
            else:
                res = derivative.kalman_filter(y, self.dt, e["model"], e["q"], e["r"],
                                               x0=st[0], P0=st[1], n_updates0=st[2])
            self.fluid_kf[name] = (res.x_next, res.P_next, res.n_updates)
            xf = res.x_filt
            acc = xf[:, 2] if xf.shape[1] > 2 else np.zeros(len(y))
            T, dT = sensor_inverse(xf[:, 0], xf[:, 1], acc, proc.sensor_tau)
            out[name + "_c"], out["d" + name + "_c"] = T, dT
            out[name + "_kf0"], out[name + "_kf1"], out[name + "_kf2"] = xf[:, 0], xf[:, 1], acc
        fmax = tuple(20.0 * v.flow_nominal for v in self.plant.valves)
        n = len(piece["t"])
        tin = [piece[k] if k in piece else np.full(n, c) for k, c in (("Tpi", proc.Tpi),
                                                                      ("Tui", proc.Tui))]
        out["Fp_c"], out["Fu_c"] = np.empty(n), np.empty(n)
        K.reconstruct_chunk(out["Tp_c"], out["Tu_c"], out["dTp_c"], out["dTu_c"], tin[0], tin[1],
                            proc.Vp, proc.Vu, proc.a, proc.b, self.ds.min_drive_K, fmax[0],
                            fmax[1], out["Fp_c"], out["Fu_c"])
        out["Tin:process"], out["Tin:utility"] = tin
        return out

    def _inputs(self, piece: dict, new_segment: bool) -> dict:
        """Front end of a piece (independent of the valve models) and the kernels' arrays."""
        n = len(piece["t"])
        proc = self.plant.process
        front = self._front(piece, new_segment)
        arrs = {"t": piece["t"]}
        for k in ("Tp", "Tu", "pc1", "pc2"):
            arrs[k] = piece[k]
        arrs.update(front)
        for ch in self.channels:
            raw = piece[ch.other]
            arrs["To:" + ch.name] = np.where(np.isfinite(raw), raw, front[ch.other + "_c"])
            for key in ("e:", "eT:", "eTr:", "Fh:"):
                arrs[key + ch.name] = np.empty(n)
            arrs["X:" + ch.name] = np.empty((n, 2))
        return arrs

    def _valve_block(self, ch: _Channel, arrs: dict, new_segment: bool):
        """One valve over one block: history, chain, thresholds once, detectors."""
        h = ch.hist
        n = len(arrs["t"])
        mine = {k: v for k, v in arrs.items() if ":" not in k or k.endswith(":" + ch.name)}
        h.append(mine, self.keep if ch.cus else max(self.keep, self.baseline_end_g + 1))
        lo, hi = h.n - n, h.n
        if new_segment:
            ch.seg_start = h.g0 + lo
            self._restart(ch, lo, segment=True)
        ch.run(h, lo, hi)
        lo_scan = lo
        if not ch.cus and h.g0 + hi >= self.baseline_end_g:
            self._fit_channel(ch)
            lo_scan = max(0, self.warm_n - h.g0)
        if ch.cus:
            self._scan(ch, lo_scan, hi)

    def _restart(self, ch: _Channel, i: int, *, segment: bool):
        """Re-initialise a channel's chain at history row i (segment start or model switch)."""
        A = ch.hist.a
        kf = np.array([A[ch.own + "_kf0"][i], A[ch.own + "_kf1"][i], A[ch.own + "_kf2"][i]])
        T = float(A[ch.own + "_c"][i])
        if segment:
            from rcatool.engine.pipeline import _initial_state
            x = _initial_state(ch.model, A[ch.cmd][i:i + 20] + ch.pcoff,
                               A["F" + ch.own[1] + "_c"][i:i + 20], self.dt)
            ch.begin = max(ch.begin, ch.hist.g0 + i + self.warm_n)
        else:
            x = (float(A["X:" + ch.name][i, 0]), float(A["X:" + ch.name][i, 1]))
        ch.init_state(x, T, kf)

    # detection and episodes ----------------------------------------------------------
    def _scan(self, ch: _Channel, lo: int, hi: int):
        h = ch.hist
        pos = max(lo, ch.begin - h.g0)
        while True:
            if ch.pending is not None:
                c = ch.pending.confirm - h.g0
                if c >= hi:
                    return
                self._confirm(ch, c, hi)
                ch.reset_detectors()
                pos = max(c + 1, ch.begin - h.g0)
                continue
            if pos >= hi:
                return
            alarm = self._detect(ch, pos, hi)
            if alarm is None:
                return
            ch.pending = alarm
            pos = hi

    def _detect(self, ch: _Channel, lo: int, hi: int) -> _Pending | None:
        A = ch.hist.a
        g0 = ch.hist.g0
        found = []
        for key, model, arr, unit in (("flow", ch.flow_model, "e:", "m^3/s"),
                                      ("oe", ch.oe_model, "eT:", "K")):
            if model is None:
                continue
            st, hist = ch.cus[key]
            i, z = cusum_chunk(A[arr + ch.name][lo:hi], model.center, model.phi,
                                 model.sigma_w, model.kappa, CUSUM_CLIP, model.h, st, hist)
            if i >= 0:
                rule = "cusum" if key == "flow" else "output_error"
                found.append(_Pending(index=g0 + lo + i, onset=g0 + lo + z, rule=rule,
                                      threshold=model.min_shift, unit=unit, confirm=0))
        slow = self._detect_slow(ch, lo, hi)
        if slow is not None:
            found.append(slow)
        if not found:
            return None
        best = min(found, key=lambda p: p.index)
        best.confirm = best.index + int(round(FIT_AFTER_S / self.dt))
        return best

    def _detect_slow(self, ch: _Channel, lo: int, hi: int) -> _Pending | None:
        """Slow CUSUM on block means of the raw temperature residual (resumable)."""
        m = ch.slow
        if m is None:
            return None
        raw = ch.hist.a["eTr:" + ch.name]
        acc = ch.cus["block"]          # [sum, finite count, samples] of the open block
        bn = m["block_n"]
        st, hist = ch.cus["slow"]
        i = lo
        means = []
        ends = []
        if acc[2]:                     # finish the open block
            take = min(bn - acc[2], hi - i)
            seg = raw[i:i + take]
            fin = np.isfinite(seg)
            acc[0] += float(seg[fin].sum())
            acc[1] += int(fin.sum())
            acc[2] += take
            i += take
            if acc[2] < bn:
                return None
            means.append(acc[0] / acc[1] if acc[1] * 2 >= bn else np.nan)
            ends.append(i)
        nfull = (hi - i) // bn
        if nfull:
            blk = raw[i:i + nfull * bn].reshape(nfull, bn)
            fin = np.isfinite(blk)
            cnt = fin.sum(axis=1)
            tot = np.where(fin, blk, 0.0).sum(axis=1)
            with np.errstate(invalid="ignore", divide="ignore"):
                means.extend(np.where(cnt * 2 >= bn, tot / np.maximum(cnt, 1), np.nan))
            ends.extend(i + bn * (np.arange(nfull) + 1))
            i += nfull * bn
        rest = raw[i:hi]
        fin = np.isfinite(rest)
        acc[:] = [float(rest[fin].sum()), int(fin.sum()), hi - i]
        if not means:
            return None
        k, z = cusum_chunk(np.asarray(means, dtype=float), m["center"], np.zeros(0),
                             m["sigma"], m["kappa"], CUSUM_CLIP, m["h"], st, hist)
        if k < 0:
            return None
        end = int(ends[k])
        g = ch.hist.g0 + end - 1
        onset = ch.hist.g0 + end - bn * (k - z + 1)    # first block after the last zero
        return _Pending(index=g, onset=onset, rule="slow_drift", threshold=m["min_shift"],
                        unit="K", confirm=0)

    def _window_context(self, ch: _Channel, a: int, b: int) -> tuple[FluidContext, np.ndarray]:
        """Output-error context of the fit window [a, b) (history rows), window-local."""
        A = ch.hist.a
        proc = self.plant.process
        e = self.est[ch.own]
        y = A[ch.own][a:b]
        xs, _ = derivative.kalman_smooth(y, self.dt, e["model"], e["q"], e["r"])
        acc = xs[:, 2] if xs.shape[1] > 2 else None
        T, _ = sensor_inverse(xs[:, 0], xs[:, 1], acc, proc.sensor_tau)
        To = np.ascontiguousarray(A["To:" + ch.name][a:b])
        dTo = np.gradient(To, self.dt) if To.size > 1 else np.zeros_like(To)
        ctx = FluidContext(T_meas=np.ascontiguousarray(y), T0=np.ascontiguousarray(T),
                           Tm0=np.ascontiguousarray(xs[:, 0]), T_other=To,
                           dT_other=np.ascontiguousarray(dTo),
                           T_other_c=np.ascontiguousarray(A[ch.other + "_c"][a:b]),
                           T_in=np.ascontiguousarray(A["Tin:" + ch.name][a:b]),
                           V=proc.Vp if ch.j == 0 else proc.Vu,
                           a_hx=proc.a if ch.j == 0 else proc.b, tau=proc.sensor_tau,
                           nsub=max(1, int(math.ceil(self.dt / self.s.replay_step_s - 1e-9))),
                           dt=self.dt)
        pc = np.ascontiguousarray(A[ch.cmd][a:b] + ch.pcoff)
        return ctx, pc

    def _confirm(self, ch: _Channel, c: int, hi: int):
        """Fit the causes around a pending alarm; update episodes and the model."""
        from rcatool.engine import pipeline as PL
        p = ch.pending
        ch.pending = None
        h = ch.hist
        g0 = h.g0
        kd = p.index - g0
        back = kd - int(round(FIT_BEFORE_S / self.dt))
        if p.onset is not None:
            back = min(back, p.onset - g0 - int(round(FIT_MARGIN_S / self.dt)))
        growing = any(e.kind == "incipient" for e in ch.active.values())
        longest = REGROW_WINDOW_S if growing else \
            SLOW_WINDOW_S if p.rule == "slow_drift" else FIT_MAX_BEFORE_S
        back = max(back, kd - int(round(longest / self.dt)))
        a = max(0, back, ch.seg_start - g0, ch.begin - self.warm_n - g0)
        b = c + 1
        ch.begin = p.index + 1 + (c - kd)      # detectors resume after the fit window
        if b - a < 50 or kd <= a:
            return
        ctx, pc = self._window_context(ch, a, b)
        X = h.a["X:" + ch.name]
        x0 = (float(X[a, 0]), float(X[a, 1]))
        phi = ch.oe_model.phi if ch.oe_model is not None else np.zeros(0)
        model = ch.model
        t = h.a["t"]
        if p.rule == "slow_drift" or growing:
            # a drift, or any alarm while an incipient fault grows: quasi-static fits
            self._confirm_slow(ch, p, ctx, pc, x0, phi, a, b, kd, c, hi)
            return
        if not self._screen(model, pc, ctx, x0, phi, b - a, (p.onset or p.index) - g0 - a):
            ch.rejected += 1
            return
        moves = p.rule == "move_test"
        iso = isolate(model, pc, ctx, self.dt, x0, (0, b - a), kd - a, phi,
                      inlet=moves and self.beyond_inlet)
        top = iso.best
        # the in-memory rules (a move-test alarm needs a margin over the accuracy
        # floor and a healthy stretch before the fitted change)
        if PL._not_a_change(model, iso, 0, kd - a, self.dt,
                            PL._confirm_floor(p.rule, self.ds.detection.floor_fraction), t[a:],
                            pre_change=moves):
            ch.rejected += 1
            return
        onset_s = float(t[a + top.onset_index]) if a + top.onset_index < h.n else float(t[kd])
        det_s = float(t[kd])
        fit = top
        # the change of an active episode's cause (or one it cannot be told from) continues it
        same = [e for e in ch.active.values()
                if e.cause == top.cause or e.cause in iso.ambiguous_with]
        if same:
            ep = same[0]
            fit = next(cf for cf in iso.candidates if cf.cause == ep.cause)
        cause = fit.cause
        delta, std = float(fit.delta), float(fit.delta_std)
        window = self._episode_window(ch, iso, fit, ctx, pc, x0, a, b)
        if same:
            self._grow(ch, same[0], delta, std, det_s,
                       float(t[min(a + fit.onset_index, h.n - 1)]), p, fit.ramp_s)
        else:
            moved = bool(np.nanmax(pc) - np.nanmin(pc) > 1e-3 * abs(model.pc_nominal))
            ep = _Ep(cause=cause, onset_s=onset_s, detection_s=det_s, rule=p.rule,
                     kind="incipient" if (p.rule == "slow_drift" or fit.ramp_s > 0) else "abrupt",
                     ramp_s=float(fit.ramp_s), deviation=delta, std=std,
                     confidence=float(iso.confidence), ambiguous=tuple(iso.ambiguous_with),
                     candidates=tuple(
                         Candidate(cause=cf.cause, estimated_change=cf.delta,
                                   residual_rms=cf.residual_rms, score=cf.score, bic=cf.bic,
                                   onset_s=float(t[min(a + cf.onset_index, h.n - 1)]),
                                   ramp_s=cf.ramp_s, change_std=cf.delta_std)
                         for cf in iso.candidates),
                     isolation_s=None if iso.isolation_index is None
                     else float(t[min(a + iso.isolation_index, h.n - 1)]),
                     moved=moved, window=window, threshold=float(p.threshold), unit=p.unit,
                     peak=self._peak(ch, p, kd, b))
            ep.trend.append(TrendPoint(det_s, delta, std))
            ch.episodes.append(ep)
            ch.active[cause] = ep
            ch.dev[cause] = delta
        self._switch(ch, c, hi)

    @staticmethod
    def _screen(model, pc, ctx, x0, phi, n: int, onset: int) -> bool:
        """Cheap pre-check before the full fit: does any cause, as a step at the detector's
        onset estimate, beat the current model by SCREEN_BIC? (A fixed-onset fit can
        only do worse than the full search, so this skips only alarms the full fit
        would almost surely reject: measured false alarms of the fast rules.)"""
        from rcatool.diagnosis.fits import _Problem, _bic
        prob = _Problem(model, pc, ctx, x0, phi, 0, n)
        w0, ok0 = prob.wres(0, 0.0, 0, 0.0)
        null = _bic(float(w0 @ w0), int(ok0.sum()), 0)
        k = int(min(max(onset, 1), n - 2))
        for ci in range(4):
            _, ssr, cnt, _ = prob.fit_delta(ci, k, 0.0)
            if null - _bic(ssr, cnt, 1) >= SCREEN_BIC:
                return True
        return False

    def _switch(self, ch: _Channel, c: int, hi: int):
        """The valve's model changed: restart its chain at history row c and re-run to hi."""
        ch._set_model()
        self._restart(ch, c, segment=False)
        ch.run(ch.hist, c, hi)
        ch.begin = ch.hist.g0 + c + self.warm_n

    @staticmethod
    def _grow(ch: _Channel, ep: _Ep, delta: float, std: float, det_s: float, onset_s: float,
              p: _Pending, ramp_s: float):
        """A further change of an active episode's cause: a new size, or the repair."""
        total = ep.deviation + delta
        tot_std = math.hypot(ep.std if np.isfinite(ep.std) else 0.0,
                             std if np.isfinite(std) else 0.0)
        if abs(total) <= max(REPAIR_FRACTION * abs(ep.deviation), 3 * tot_std):
            ep.end_s = onset_s
            ep.trend.append(TrendPoint(det_s, 0.0, tot_std))
            del ch.active[ep.cause]
            ch.dev[ep.cause] = 0.0
            return
        ep.deviation, ep.std = total, tot_std
        ep.trend.append(TrendPoint(det_s, total, tot_std))
        if p.rule == "slow_drift" or ramp_s > 0:
            ep.kind = "incipient"
        ch.dev[ep.cause] = total

    def _confirm_slow(self, ch: _Channel, p: _Pending, ctx, pc, x0, phi, a, b, kd, c, hi):
        """Confirm a slow-drift alarm: each cause fitted as a change present over the window.

        A drift too slow for the fast detectors is quasi-static over the window
        (up to SLOW_WINDOW_S before the alarm), so each cause is one 1-D fit of
        its change, ranked by BIC like :func:`rcatool.diagnosis.fits.isolate`; no onset
        or ramp search. A change of an active episode's cause (or one the fit cannot
        tell from it) is a new size of that episode: the trend of an incipient fault.
        """
        from rcatool.model.faults import CAUSE_IDS
        from rcatool.diagnosis.fits import AMBIGUITY_BIC, _Problem, _bic
        from rcatool.engine.pipeline import CONFIRM_BIC, CONFIRM_SIGMA, unconfirmed
        t = ch.hist.a["t"]
        growing = [e for e in sorted(ch.active.values(), key=lambda e: -e.detection_s)
                   if e.kind == "incipient"]
        if growing:
            self._regrow(ch, growing[0], p, ctx, x0, phi, a, b, kd, c, hi)
            return
        model = ch.model
        prob = _Problem(model, pc, ctx, x0, phi, 0, b - a)
        w0, ok0 = prob.wres(0, 0.0, 0, 0.0)
        null = _bic(float(w0 @ w0), int(ok0.sum()), 0)
        fits = []
        for ci, cid in enumerate(CAUSE_IDS):
            d, ssr, cnt, jj = prob.fit_delta(ci, 0, 0.0)
            std = math.sqrt(ssr / max(cnt, 1) / jj) if jj > 0 and ssr > 0 else float("nan")
            res = prob.residual(ci, d, 0, 0.0)
            fits.append((cid, float(d), std, _bic(ssr, cnt, 1),
                         float(np.sqrt(np.nanmean(res ** 2)))))
        fits.sort(key=lambda f: f[3])

        def confirmed(f):
            return null - f[3] >= CONFIRM_BIC and abs(f[1]) > CONFIRM_SIGMA * f[2]

        det_s = float(t[kd])
        # one fault at a time: a drift the active episode's cause explains continues it
        same = [f for e in sorted(ch.active.values(), key=lambda e: -e.detection_s)
                for f in fits if f[0] == e.cause and confirmed(f)]
        best = fits[0]
        # a new episode must also matter (the confirmation floor of pipeline.unconfirmed)
        if not same and (not confirmed(best) or unconfirmed(
                model, best[0], best[1], best[2], null - best[3],
                self.ds.detection.floor_fraction)):
            ch.rejected += 1
            return
        rivals = tuple(f[0] for f in fits[1:] if f[3] - best[3] < AMBIGUITY_BIC)
        if same:
            f = same[0]
            self._grow(ch, ch.active[f[0]], f[1], f[2], det_s, float(t[a]), p, 0.0)
        else:
            bics = np.array([f[3] for f in fits])
            wts = np.exp(-(bics - bics.min()) / 2)
            wts /= wts.sum()
            moved = bool(np.nanmax(pc) - np.nanmin(pc) > 1e-3 * abs(model.pc_nominal))
            cands = tuple(Candidate(cause=f[0], estimated_change=f[1], residual_rms=f[4],
                                    score=float(w), bic=f[3], onset_s=float(t[a]), ramp_s=0.0,
                                    change_std=f[2]) for f, w in zip(fits, wts))
            ci = list(CAUSE_IDS).index(best[0])
            _, _, Tm0 = ctx.replay(model, pc, x0, 0, b - a)
            _, _, Tm1 = ctx.replay(model, pc, x0, 0, b - a, ci, best[1], 0, 0.0)
            A = ch.hist.a
            window = EpisodeWindow(time_s=t[a:b].copy(), fluid=ch.own, T_meas=ctx.T_meas.copy(),
                                   T_model=Tm0, T_fit=Tm1, pc=A[ch.cmd][a:b].copy(),
                                   F_tilde=A["F" + ch.own[1] + "_c"][a:b].copy(),
                                   F_hat=A["Fh:" + ch.name][a:b].copy())
            onset = float(t[max(a, (p.onset or 0) - ch.hist.g0)])
            ep = _Ep(cause=best[0], onset_s=onset, detection_s=det_s, rule=p.rule,
                     kind="incipient", ramp_s=0.0, deviation=best[1], std=best[2],
                     confidence=float(wts.max()), ambiguous=rivals, candidates=cands,
                     isolation_s=None, moved=moved, window=window,
                     threshold=float(p.threshold), unit=p.unit,
                     peak=self._peak(ch, p, kd, b))
            ep.trend.append(TrendPoint(det_s, best[1], best[2]))
            ch.episodes.append(ep)
            ch.active[best[0]] = ep
            ch.dev[best[0]] = best[1]
        self._switch(ch, c, hi)

    def _regrow(self, ch: _Channel, ep: _Ep, p: _Pending, ctx, x0, phi, a, b, kd, c, hi):
        """Refit a growing (incipient) episode's *total* change, every cause again.

        The valve's model without this episode's deviation is the reference; each
        cause is fitted as a total change present over the window (the episode's
        own cause starting from its current size). The episode keeps its cause
        unless another one fits the total better by AMBIGUITY_BIC (evidence
        accumulates as the fault grows: an early, small change can be ambiguous).
        The update is accepted when it beats the current model by CONFIRM_BIC; a
        total back near zero ends the episode (repair).
        """
        from rcatool.model.faults import CAUSE_IDS
        from rcatool.diagnosis.fits import AMBIGUITY_BIC, _Problem, _bic
        from rcatool.engine.pipeline import CONFIRM_BIC
        t = ch.hist.a["t"]
        dev0 = dict(ch.dev)
        dev0[ep.cause] = 0.0
        pc0 = np.ascontiguousarray(ch.hist.a[ch.cmd][a:b] + dev0["pneumatic_leak"])
        prob = _Problem(ch.model_for(dev0), pc0, ctx, x0, phi, 0, b - a)
        ids = list(CAUSE_IDS)
        w, ok = prob.wres(ids.index(ep.cause), ep.deviation, 0, 0.0)
        current = _bic(float(w @ w), int(ok.sum()), 1)
        fits = {}
        # every cause again while the evidence is young, then every REIDENTIFY_EVERY-th
        # update (a grown fault's cause is settled; its own refit gives the size)
        rank = len(ep.trend) < REIDENTIFY_EVERY or len(ep.trend) % REIDENTIFY_EVERY == 0
        for ci, cid in enumerate(ids):
            if not rank and cid != ep.cause:
                continue
            d, ssr, cnt, jj = prob.fit_delta(ci, 0, 0.0,
                                             start=ep.deviation if cid == ep.cause else None)
            std = math.sqrt(ssr / max(cnt, 1) / jj) if jj > 0 and ssr > 0 else float("nan")
            fits[cid] = (float(d), std, _bic(ssr, cnt, 1))
        best = min(fits, key=lambda k: fits[k][2])
        cause = best if fits[best][2] < fits[ep.cause][2] - AMBIGUITY_BIC else ep.cause
        total, std, bic = fits[cause]
        if current - bic < CONFIRM_BIC:
            ch.rejected += 1
            return
        det_s = float(t[kd])
        if abs(total) <= max(REPAIR_FRACTION * abs(ep.deviation), 3 * std):
            ep.end_s = float(t[a])
            ep.trend.append(TrendPoint(det_s, 0.0, std))
            del ch.active[ep.cause]
            ch.dev[ep.cause] = 0.0
        else:
            if cause != ep.cause:     # re-identified: the trend restarts in the new parameter
                del ch.active[ep.cause]
                ch.dev[ep.cause] = 0.0
                ep.ambiguous = tuple(x for x in (ep.cause, *ep.ambiguous) if x != cause)
                ep.cause = cause
                ep.trend = []
                ch.active[cause] = ep
            ep.deviation, ep.std = total, std
            ep.trend.append(TrendPoint(det_s, total, std))
            ch.dev[cause] = total
        self._switch(ch, c, hi)

    def _peak(self, ch: _Channel, p: _Pending, kd: int, b: int) -> float:
        """Largest deviation of the firing rule's residual from its centre after the alarm."""
        key, model = {"cusum": ("e:", ch.flow_model), "output_error": ("eT:", ch.oe_model)}.get(
            p.rule, ("eTr:", None))
        x = ch.hist.a[key + ch.name][kd:b]
        center = model.center if model is not None else (ch.slow or {}).get("center", 0.0)
        x = x[np.isfinite(x)]
        return float(np.max(np.abs(x - center))) if x.size else float("nan")

    def _episode_window(self, ch, iso, fit, ctx, pc, x0, a, b) -> EpisodeWindow:
        A = ch.hist.a
        model = ch.model
        _, _, Tm0 = ctx.replay(model, pc, x0, 0, b - a)
        from rcatool.model.faults import CAUSE_IDS
        ci = list(CAUSE_IDS).index(fit.cause)
        _, _, Tm1 = ctx.replay(model, pc, x0, 0, b - a, ci, fit.delta, fit.onset_index,
                               fit.ramp_s / self.dt)
        return EpisodeWindow(time_s=A["t"][a:b].copy(), fluid=ch.own, T_meas=ctx.T_meas.copy(),
                             T_model=Tm0, T_fit=Tm1, pc=A[ch.cmd][a:b].copy(),
                             F_tilde=A["F" + ch.own[1] + "_c"][a:b].copy(),
                             F_hat=A["Fh:" + ch.name][a:b].copy())

    # result --------------------------------------------------------------------------
    def finish(self, info: RecordInfo, settings_dict: dict) -> Diagnosis:
        from rcatool.engine.pipeline import _calibration_summary
        self.flush()
        if self.pool is not None:
            self.pool.shutdown()
        if self.est is None:
            raise InputError("the record holds no usable samples", path=str(info.path))
        if not self.channels[0].cus:
            self.warnings.append("the record is not longer than its baseline: thresholds set, "
                                 "nothing left to test")
        valves, episodes = [], []
        for ch in self.channels:
            for ep in ch.episodes:
                episodes.append(self._episode(ch, ep))
            valves.append(self._valve(ch))
        episodes.sort(key=lambda e: e.onset_s)
        warnings = list(info.warnings) + self.warnings
        pend = [ch.name for ch in self.channels if ch.pending is not None]
        if pend:
            warnings.append(f"an alarm on the {', '.join(pend)} valve less than "
                            f"{FIT_AFTER_S:.0f} s before the end of the record could not be "
                            "confirmed (too little data after it)")
        settings_dict = {**settings_dict, "drift_model": self.drift_model}
        return Diagnosis(log=info, plant=self.plant, settings=_SettingsView(settings_dict),
                         valves=tuple(valves), traces={}, front=None, warnings=tuple(warnings),
                         baseline=self.baseline_span,
                         extra={"calibration": _calibration_summary(self.plant, self._cal,
                                                                    self._applied)},
                         episodes=tuple(episodes), timeline=self.env.timeline())

    def _episode(self, ch: _Channel, ep: _Ep) -> Episode:
        cause = CAUSES[ep.cause]
        nominal = {"mu": ch.nominal.mu, "dP": ch.nominal.dP, "pc": ch.nominal.pc_nominal,
                   "k": ch.nominal.k}[cause.parameter]
        return Episode(valve=ch.name, cause=ep.cause, parameter=cause.parameter, unit=cause.unit,
                       nominal=nominal, onset_s=ep.onset_s, detection_s=ep.detection_s,
                       rule=ep.rule, estimated_change=ep.deviation, change_std=ep.std,
                       confidence=ep.confidence, ambiguous_with=ep.ambiguous, kind=ep.kind,
                       ramp_s=_growth_s(ep), end_s=ep.end_s, trend=tuple(ep.trend),
                       window=ep.window)

    def _valve(self, ch: _Channel) -> ValveDiagnosis:
        notes = list(ch.notes)
        ended = [e for e in ch.episodes if e.end_s is not None]
        if ended:
            notes.append(f"{len(ended)} earlier fault episode(s) ended (see episodes)")
        if ch.rejected:
            notes.append(f"{ch.rejected} alarm(s) not confirmed by the offline fit; treated as "
                         "healthy")
        if ch.flow_model is None and ch.oe_model is None:
            return ValveDiagnosis(valve=ch.name, status="undetermined", detection=None,
                                  root_cause=None, candidates=(), notes=tuple(notes))
        if not ch.active:
            return ValveDiagnosis(valve=ch.name, status="healthy", detection=None,
                                  root_cause=None, candidates=(), notes=tuple(notes))
        ep = max(ch.active.values(), key=lambda e: e.detection_s)
        if len(ch.active) > 1:
            notes.append("more than one cause active: " + ", ".join(ch.active))
        cause = CAUSES[ep.cause]
        nominal = {"mu": ch.nominal.mu, "dP": ch.nominal.dP, "pc": ch.nominal.pc_nominal,
                   "k": ch.nominal.k}[cause.parameter]
        det = Detection(index=0, time_s=ep.detection_s, threshold=ep.threshold,
                        peak_residual=ep.peak, scale_s=0.0, rule=ep.rule,
                        alarm_time_s=ep.detection_s, unit=ep.unit)
        root = RootCause(cause=ep.cause, parameter=cause.parameter, unit=cause.unit,
                         nominal=nominal, estimated_change=ep.deviation, change_std=ep.std,
                         isolation_time_s=ep.isolation_s, confidence=ep.confidence,
                         ambiguous_with=ep.ambiguous, onset_s=ep.onset_s, ramp_s=_growth_s(ep),
                         commands_moved=ep.moved)
        return ValveDiagnosis(valve=ch.name, status="faulty", detection=det, root_cause=root,
                              candidates=ep.candidates, notes=tuple(notes))


def _growth_s(ep: _Ep) -> float:
    """Ramp of an episode [s]: the fitted one, or for an incipient fault the time it was
    seen growing (onset to its latest size estimate)."""
    if ep.kind == "incipient" and ep.trend:
        return max(ep.ramp_s, float(ep.trend[-1].time_s) - ep.onset_s)
    return ep.ramp_s


class _SettingsView:
    """What Diagnosis.settings must offer a report: ``to_dict()``."""

    def __init__(self, d: dict):
        self._d = d

    def to_dict(self) -> dict:
        return dict(self._d)

    def __getattr__(self, name):
        try:
            return self._d[name]
        except KeyError:
            raise AttributeError(name) from None


def diagnose_stream(paths, plant: Plant | str | Path | None = None, settings=None,
                    stream: StreamSettings | None = None, *, mapping: dict | None = None,
                    tz: str | None = None, progress=None, **overrides) -> Diagnosis:
    """Diagnose one long record (one file, or consecutive files in order) in one pass.

    Parameters
    ----------
    paths : str, Path or list of them
        The record: a Parquet/CSV file, or files that continue one another.
    plant : Plant, path to a plant TOML, or None
    settings : rcatool.engine.pipeline.DiagnoseSettings, optional
    stream : StreamSettings, optional
    mapping, tz : as :func:`rcatool.engine.pipeline.diagnose`.
    progress : callable(rows_done, rows_total or None), optional
        Called after every chunk.
    **overrides : fields of DiagnoseSettings.

    Returns
    -------
    Diagnosis
        With ``episodes`` (every fault episode) and a ``timeline``; ``traces``
        are empty (the record was never held in memory).
    """
    from rcatool.engine.pipeline import DiagnoseSettings
    if not isinstance(plant, Plant):
        plant = load_plant(plant) if plant is not None else default_plant()
    settings = dataclasses.replace(settings or DiagnoseSettings(), **overrides)
    stream = stream or StreamSettings()
    if isinstance(paths, (str, Path)):
        paths = [paths]
    paths = [str(p) for p in paths]
    table = dict(plant.log)
    if mapping:
        table["mapping"] = {**dict(table.get("mapping", {})), **mapping}
    cfg = parse_log_table(table) if table else LogConfig()
    if cfg.layout == "long":
        raise InputError("a long (tag/value) layout cannot be streamed; diagnose it in memory "
                         "(without --stream)", path=paths[0])
    limits = {v.command_column: (v.pc_min, v.pc_max) for v in plant.valves}
    reader = RecordReader(paths=paths, config=cfg, pc_limits=limits, tz=tz,
                          chunk_rows=stream.chunk_rows)
    total = reader.total_rows()
    eng = StreamEngine(plant, settings, stream, total)
    t_start = time.monotonic()
    for chunk in _prefetched(reader):
        eng.feed(chunk.start_s, chunk.log, chunk.new_segment)
        if progress is not None:
            progress(reader.rows, total)
    if reader.dt is None:
        raise InputError("the record holds no data rows", path=paths[0])
    eng.flush()         # the record's end time is known once the last piece is done
    sha = reader.sha256[paths[0]] if len(paths) == 1 else _combined_sha(reader.sha256, paths)
    info = RecordInfo(path=paths[0] if len(paths) == 1 else f"{paths[0]} (+{len(paths) - 1} files)",
                      sha256=sha, rows=reader.rows, time_s=np.array([0.0, eng.t_last]),
                      dt=reader.dt, t0=reader.t0, gaps=tuple(reader.gaps),
                      warnings=tuple(reader.warnings), sources=tuple(paths))
    sd = {**settings.to_dict(), "stream": stream.to_dict(),
          "elapsed_s": round(time.monotonic() - t_start, 3)}
    return eng.finish(info, sd)


def _prefetched(reader, depth: int = 1):
    """Iterate over the reader's chunks, reading the next one in a thread meanwhile.

    Parquet decoding and the kernels release the GIL, so reading overlaps the
    analysis; at most ``depth`` chunks wait in memory. A reader error is raised
    in the caller when its chunk is due.
    """
    import queue
    import threading
    q: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()
    done = object()

    def work():
        try:
            for chunk in reader:
                while not stop.is_set():
                    try:
                        q.put(("ok", chunk), timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if stop.is_set():
                    return
            q.put(("ok", done))
        except BaseException as exc:   # handed to the consumer
            q.put(("err", exc))

    th = threading.Thread(target=work, name="rcatool-reader", daemon=True)
    th.start()
    try:
        while True:
            kind, item = q.get()
            if kind == "err":
                raise item
            if item is done:
                return
            yield item
    finally:
        stop.set()
        th.join(timeout=5)


def diagnose_log_streamed(log: LogData, plant: Plant | str | Path | None = None, settings=None,
                          stream: StreamSettings | None = None) -> Diagnosis:
    """The streaming engine on a record already in memory (e.g. a batch window).

    Same result as :func:`diagnose_stream` on the file holding these rows (the
    engine's result does not depend on how the rows arrive). Times stay those of
    ``log`` (a batch window keeps its log's seconds).
    """
    from rcatool.engine.pipeline import DiagnoseSettings
    if not isinstance(plant, Plant):
        plant = load_plant(plant) if plant is not None else default_plant()
    settings = settings or DiagnoseSettings()
    stream = stream or StreamSettings()
    if len(log) == 0:
        raise InputError("the record holds no data rows", path=log.path)
    t_start = time.monotonic()
    eng = StreamEngine(plant, settings, stream, len(log))
    eng.feed(0.0, log, True)
    eng.flush()
    info = RecordInfo(path=log.path or "<frame>", sha256=log.sha256, rows=log.rows,
                      time_s=np.array([float(log.time_s[0]), float(log.time_s[-1])]),
                      dt=log.dt, t0=log.t0, gaps=tuple(log.gaps), warnings=tuple(log.warnings))
    sd = {**settings.to_dict(), "stream": stream.to_dict(),
          "elapsed_s": round(time.monotonic() - t_start, 3)}
    return eng.finish(info, sd)


def _combined_sha(shas: dict, paths) -> str:
    import hashlib
    h = hashlib.sha256()
    for p in paths:
        h.update(shas[p].encode())
    return h.hexdigest()
