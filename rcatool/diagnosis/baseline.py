"""The healthy baseline at the start of a record: its model residual, its noise, its check.

Before the detectors run, the baseline (the record's first stretch, assumed
healthy) tunes them. These functions work on the baseline held in memory:

* :func:`baseline_residuals`: each valve's output-error residual [K] over the
  baseline with the plant model (the valve replayed from the detection
  observer's state, model.md sec. 6): only measurement noise and model error;
* :func:`noise_from_baseline`: the measurement-noise variance the derivative
  estimator should use (difference-based estimates see only the high-frequency
  part of coloured noise);
* :func:`baseline_change_point`: a fault that starts inside the baseline
  would otherwise be taken for normal behaviour; :func:`baseline_verdict`
  shortens a default baseline that holds one, or calls it faulty.
"""

from __future__ import annotations

import numpy as np

from rcatool.diagnosis.chain import initial_travel
from rcatool.diagnosis.detection import DetectionSettings
from rcatool.diagnosis.frontend import SmoothedFront
from rcatool.diagnosis.observers import design_observer, run_detection_observer
from rcatool.diagnosis.window import other_input, stretch_context
from rcatool.model.plant import Plant
from rcatool.signal.noise import MIN_NOISE_SAMPLES, fit_ar, robust_spread, whitened

__all__ = ["baseline_residuals", "noise_from_baseline", "baseline_change_point",
           "baseline_verdict", "BASELINE_FRACTION", "BASELINE_MAX_S", "BASELINE_MIN_S",
           "default_baseline_s"]

#: Default baseline: this fraction of the record (or its first segment) ...
BASELINE_FRACTION = 0.25
#: ... but at most this long [s] ...
BASELINE_MAX_S = 3600.0
#: ... and at least this long [s].
BASELINE_MIN_S = 10.0
#: Re-estimate with the baseline's noise level when it exceeds the estimator's by this factor.
NOISE_RATIO = 1.5
#: Critical value of the baseline self-check (Kolmogorov: P(sup|B| > 1.95) = 0.1 %) ...
CHANGE_POINT_CRIT = 1.95
#: ... and the smallest change it reports, as a fraction of the residual's spread
#: (slow noise from the other fluid's reading can pass the test alone), measured
#: between the medians of this long [s] just before and just after it ...
CHANGE_POINT_SIZE = 1.0
CHANGE_POINT_LOCAL_S = 5.0
#: ... and never smaller than this [K] (model and sensor accuracy).
CHANGE_POINT_FLOOR_K = 0.02
#: Samples of each end of the baseline that fit its noise model (at least; or a quarter).
CHANGE_POINT_AR_N = 600
#: Start-up of the baseline replay left out [s].
REPLAY_SKIP_S = 2.0


def default_baseline_s(duration_s: float | None, dt: float | None = None) -> float:
    """The default baseline's length [s] for a record of ``duration_s`` (None: unknown)
    sampled every ``dt`` [s]: BASELINE_FRACTION of it, at least BASELINE_MIN_S and at least
    MIN_NOISE_SAMPLES sample periods after the start-up (detector warm-up and
    REPLAY_SKIP_S; at 10 s sampling 207 s), at most BASELINE_MAX_S."""
    if duration_s is None:
        return BASELINE_MAX_S
    startup = DetectionSettings().warmup_s + REPLAY_SKIP_S
    shortest = max(BASELINE_MIN_S, startup + MIN_NOISE_SAMPLES * dt if dt else 0.0)
    return min(max(BASELINE_FRACTION * duration_s, shortest), BASELINE_MAX_S)


def baseline_residuals(log, plant: Plant, front: SmoothedFront, start: int, replay_step_s: float,
                       ramp: bool = False) -> dict:
    """Output-error residual [K] of each fluid over samples [start, len(log)) of the
    baseline ``log``, with ``plant``'s model: {"Tp"/"Tu": (first sample, residual)};
    ``ramp``: the commands go in a straight line between samples
    (:func:`rcatool.model.replay.command_ramps`).

    The detection observer runs from the first sample (its state at ``start``
    starts the replay); the replay's first REPLAY_SKIP_S are dropped.
    """
    n = len(log)
    out = {}
    if n - start < MIN_NOISE_SAMPLES:
        return out
    arr = front.arrays
    est = front.estimator[0]
    for j, valve in enumerate(plant.valves):
        own, other = ("Tp", "Tu") if j == 0 else ("Tu", "Tp")
        inlet = "Tpi" if j == 0 else "Tui"
        T_in = log.signals.get(inlet)
        if T_in is None:
            T_in = np.full(n, plant.process.Tpi if j == 0 else plant.process.Tui)
        To = other_input(log.signals[other], arr[other + "m"], arr["d" + other + "m"],
                         plant.process.sensor_tau)   # (the smoothed rate of the whole baseline)
        ctx = stretch_context(j, log.signals[own], To, T_in, est[own], plant.process, log.dt,
                              replay_step_s, ramp)
        F = arr["Fp_c" if j == 0 else "Fu_c"]
        pc = log.signals[valve.command_column] + valve.pc_offset   # the acting command
        _, X, _ = run_detection_observer(design_observer(valve, log.dt), pc, F,
                                         initial_travel(valve, pc, F, log.dt))
        _, _, Tm = ctx.replay(valve, pc, X[start], start, n)
        skip = min(int(round(REPLAY_SKIP_S / log.dt)), (n - start) // 2)
        out[own] = (start + skip, (ctx.T_meas[start:] - Tm)[skip:])
    return out


def noise_from_baseline(front: SmoothedFront, residuals: dict) -> dict:
    """Measurement-noise variance of Tp and Tu from the baseline's model residual [K^2].

    A Kalman filter tuned on a difference-based level treats the slow part of
    coloured noise as signal and differentiates it; with the model residual's
    robust variance it does not. Returns the fluids whose level exceeds the
    estimator's by more than NOISE_RATIO (empty: keep the estimator's own).
    """
    out = {}
    for name, (_, res) in residuals.items():
        res = res[np.isfinite(res)]
        if res.size < MIN_NOISE_SAMPLES:
            continue
        var = robust_spread(res) ** 2
        if var > NOISE_RATIO * front.estimator[0][name]["r"]:
            out[name] = var
    return out


def baseline_change_point(residuals: dict, dt: float) -> tuple[int, str] | None:
    """Earliest mean change inside the baseline, if any: (sample index, fluid).

    The baseline's output-error residual is whitened with an AR model fitted on
    it (so slow, correlated noise is not taken for a change; a real change
    survives whitening as a step) and tested for one change of mean with the
    normalised CUSUM ``max_k |S_k - k S_N / N| / (sigma sqrt(N))``, whose null
    law is the supremum of a Brownian bridge (Kolmogorov; Basseville & Nikiforov
    1993, sec. 2.6). The change must also be a step: the residual's levels over
    CHANGE_POINT_LOCAL_S before and after it differ by more than
    CHANGE_POINT_SIZE times its spread (a wandering unlogged inlet moves the
    mean but makes no step).
    """
    found = []
    for name, (start, res) in residuals.items():
        if res.size < MIN_NOISE_SAMPLES or not np.isfinite(res).all():
            continue
        # the noise model from the baseline's first or last quarter, whichever is the
        # less persistent: a step inside the window makes an AR fit over it near-unit-
        # root (whitening the step away), and a single step cannot be in both quarters
        q = max(res.size // 4, min(res.size, CHANGE_POINT_AR_N))
        phis = [fit_ar(part - np.median(part)) for part in (res[:q], res[-q:])]
        phi = max(phis, key=lambda f: 1.0 - float(np.sum(f)))
        w, ok = whitened(np.ascontiguousarray(res - np.median(res)), phi)
        w = w[ok]
        sd = float(np.std(w))
        if w.size < MIN_NOISE_SAMPLES - len(phi) or sd <= 0:
            continue
        S = np.cumsum(w - w.mean())
        stat = np.abs(S) / (sd * np.sqrt(w.size))
        k = int(np.argmax(stat))
        kk = len(phi) + k
        wn = max(2, int(round(CHANGE_POINT_LOCAL_S / dt)))
        shift = abs(float(np.median(res[kk:kk + wn])) - float(np.median(res[max(0, kk - wn):kk]))) \
            if 0 < kk < res.size else 0.0
        if stat[k] > CHANGE_POINT_CRIT and shift > max(CHANGE_POINT_FLOOR_K,
                                                       CHANGE_POINT_SIZE * robust_spread(res)):
            found.append((start + kk, name))
    return min(found) if found else None


def baseline_verdict(cp, time_s, dt: float, user_chose: bool, warnings: list
                     ) -> tuple[int | None, bool]:
    """What a change-point ``cp`` in the baseline means: (new baseline stop or None, faulty).

    A default baseline that holds a change ends 2 s before it, when at least
    BASELINE_MIN_S remain; a baseline the user chose (``user_chose``), or one too
    short to cut, is kept and called faulty (thresholds set on it may hide a
    fault, and it must not calibrate the plant). Either way the warning goes
    into ``warnings``; ``time_s`` gives the times it names.
    """
    if cp is None:
        return None, False
    k, fluid = cp
    shorter = k - int(round(2.0 / dt))
    if not user_chose and shorter * dt >= BASELINE_MIN_S:
        warnings.append(f"the default baseline looked faulty: the {fluid} model residual "
                        f"changes near {float(time_s[k]):.1f} s; the baseline was shortened to "
                        f"end at {float(time_s[shorter]):.1f} s (give --baseline-until to "
                        "choose it)")
        return shorter, False
    warnings.append(f"the baseline window looks faulty: the {fluid} model residual changes "
                    f"near {float(time_s[k]):.1f} s; thresholds set on it may hide a fault that "
                    "started there (choose a healthy window with --baseline-until)")
    return None, True
