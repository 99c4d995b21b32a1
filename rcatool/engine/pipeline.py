"""The diagnosis, step by step: ``diagnose(source, plant, settings) -> Diagnosis``.

1. read the log (:func:`rcatool.io.reader.read_log`): canonical, uniform, with quality notes;
2. smooth and differentiate Tp, Tu (:func:`rcatool.signal.derivative.estimate`), invert
   the sensor lag if configured (:func:`rcatool.model.process.sensor_inverse`);
3. reconstruct Fp~, Fu~ (:func:`rcatool.model.process.reconstruct_flows`) with the
   conditioning guard;
4. per valve: detection observer (eq. 14) -> residual -> thresholds from the
   healthy baseline -> alarm (:mod:`rcatool.diagnosis.detection`);
5. per detected valve: RCA observer bank (eq. 15) from the detection time, and
   the offline confirmation fit of every cause (:mod:`rcatool.diagnosis.fits`);
6. plain results (:mod:`rcatool.diagnosis.result`), read by every writer.

The two valves are judged independently: each on its own reconstructed flow,
which already accounts for the other fluid's measured temperature.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rcatool.signal import derivative
from rcatool.diagnosis.detection import Alarm, DetectionSettings, cusum, detect, fit_baseline, fit_cusum, \
    remove_slow_drift
from rcatool.errors import ConfigError, InputError
from rcatool.signal.drift import remove_inlet_drift, resolve_drift_model
from rcatool.model.faults import CAUSES, steady_flow_fraction
from rcatool.io.logdata import LogData
from rcatool.io.reader import read_log
from rcatool.diagnosis.fits import FluidContext, isolate, ranked_by
from rcatool.signal.noise import fit_ar, whitened
from rcatool.diagnosis.movetest import command_moves, move_test
from rcatool.model.replay import smooth_given_flow
from rcatool.diagnosis.observers import DEFAULT_GAMMA, DEFAULT_SPEEDUP, design_observer, \
    run_detection_observer, run_rca_bank
from rcatool.model.plant import Plant, default_plant, load_plant
from rcatool.model.actuator import flow_gain, steady_travel
from rcatool.model.process import DEFAULT_MIN_DRIVE_K, invert_fluid, reconstruct_flows, sensor_inverse
from rcatool.diagnosis.result import Detection, Diagnosis, Episode, RootCause, Candidate, TrendPoint, \
    ValveDiagnosis, ValveTraces, FrontEnd

__all__ = ["DiagnoseSettings", "diagnose", "load_log"]

#: Default baseline: this fraction of the first segment ...
BASELINE_FRACTION = 0.25
#: ... but at most this long [s] ...
BASELINE_MAX_S = 3600.0
#: ... and at least this long [s].
BASELINE_MIN_S = 10.0
#: Fit window around a detection: this long before [s] and after [s].
FIT_BEFORE_S = 60.0
FIT_AFTER_S = 120.0
#: ... and at least this long before the detecting rule's own onset estimate [s].
FIT_MARGIN_S = 20.0
#: After a move-test alarm the fit window ends this soon [s]: that rule accumulates
#: small per-move evidence over minutes, and a long window after it would let a
#: later, unrelated change (another fault) "confirm" an alarm it did not raise.
MOVE_FIT_AFTER_S = 10.0
#: A move-test alarm confirmed by a change other than friction must move the
#: steady flow by this many times the accuracy floor: such a change, had it
#: been clearly beyond the model's accuracy, would have raised a level rule.
MOVE_FLOOR_FACTOR = 2.0
#: Healthy command moves kept in a move-test alarm's fit window before the
#: rule's onset estimate ...
PRE_MOVES = 2
#: The least data [s] a confirmed change must leave before its fitted onset in
#: the fit window (else it is a misfit of the whole window, not a change).
PRE_CHANGE_S = 2.0
#: Times a fit window is doubled back towards the baseline when the fitted change
#: starts with it.
WIDEN_TRIES = 3
#: A change must be confirmed by the data up to this long after the alarm [s]
#: too (the sizing window runs on FIT_AFTER_S).
CONFIRM_AFTER_S = 10.0
#: An alarm is confirmed when the best cause's fit beats the healthy model by at
#: least this BIC difference ...
CONFIRM_BIC = 10.0
#: ... and its fitted change is this many standard deviations away from zero ...
CONFIRM_SIGMA = 3.0
#: ... and it matters: its steady-state flow effect is at least the detection's
#: model-accuracy floor (``DetectionSettings.floor_fraction`` of the nominal
#: flow), or for stem friction (no steady-state effect) at least this fraction
#: of the nominal friction. A calibrated model is right to a fraction of a
#: percent, not better: a "spring change" of 0.3 % that a wandering inlet or a
#: 0.5 % valve-coefficient error fits significantly is model error, not a fault.
MIN_FRICTION_FRACTION = 0.10
#: A fitted change whose onset is later than the alarm by more than this [s] did not
#: raise it (the fit window extends FIT_AFTER_S past the alarm).
ONSET_SLACK_S = 2.0
#: Alarms examined per valve: after this many unconfirmed ones the rest of the
#: log is not (a model this far off needs calibrating, not more fits).
MAX_ALARMS = 4
#: A valve whose reconstruction is ill-conditioned on more than this fraction of
#: samples is reported ``undetermined``.
MAX_ILL_FRACTION = 0.5


@dataclass(frozen=True)
class DiagnoseSettings:
    """Every setting of a diagnosis run (all recorded in the report).

    Attributes
    ----------
    baseline_until_s : float or None
        End of the healthy baseline window [s since the first sample]; None =
        25 % of the first segment, between 10 s and 1 h.
    estimator_model : str
        ``auto``, ``cv`` or ``ca`` (Kalman derivative estimator).
    estimator_q, estimator_r : float or None
        Fix the estimator's process-noise density / measurement variance
        (None = from the data).
    detection : DetectionSettings
    observer_speedup : float
        Slow observer pole as a multiple of the valve's slow pole.
    gamma : float
        RCA adaptation gain.
    min_drive_K : float
        Conditioning guard of the reconstruction [K].
    drift_window_s : float
        Slow-drift tracking of the detection residuals [s]: changes slower than
        this (inlet wander, fouling) are not alarms (0 = off).
    drift_model : str
        ``trend`` (follows the wander of unlogged inlet temperatures, and ramps
        with it: an incipient fault is then seen at its onset and end, not
        while it grows), ``inlet`` (as ``trend``, the output-error residual's
        drift taken for an inlet offset whose effect follows the flow, and
        move-test alarms confirmed beyond such a drift), ``level`` (offsets
        only: ramps stay visible, a wander alarms), or ``auto`` (``level`` when
        the log records both inlet temperatures, else ``inlet``); see
        :mod:`rcatool.signal.drift`.
    calibrate : bool
        Self-calibrate the plant on the healthy baseline before the observer
        banks run (skipped when the plant file carries a stored calibration).
        Only parameters the baseline identifies and that differ from nominal
        by more than SELF_CAL_SIGMA standard deviations are applied, so an
        exact plant is diagnosed with its nominal model (measured on the
        scorecard: identical results with and without on the exact plant;
        false alarms on mismatched plants 5 -> 0-1 per hour).
    estimator_min_bandwidth : float
        Lowest bandwidth of the derivative estimator [rad/s]: the temperatures
        answer a valve fault within about a second (process poles -2.56 and
        -0.33 1/s), so the estimator must follow at least that fast even when
        the baseline shows no movement.
    """

    baseline_until_s: float | None = None
    estimator_model: str = "auto"
    estimator_q: float | None = None
    estimator_r: float | None = None
    detection: DetectionSettings = DetectionSettings()
    observer_speedup: float = DEFAULT_SPEEDUP
    gamma: float = DEFAULT_GAMMA
    min_drive_K: float = DEFAULT_MIN_DRIVE_K
    estimator_min_bandwidth: float = 2.0
    calibrate: bool = True
    drift_window_s: float = 120.0
    drift_model: str = "auto"

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def load_log(source, plant: Plant, *, mapping: dict[str, str] | None = None,
             tz: str | None = None) -> LogData:
    """Read a log with the plant's ``[log]`` settings, ``mapping`` overriding its columns."""
    if isinstance(source, LogData):
        return source
    from rcatool.io.logconfig import LogConfig, parse_log_table
    table = dict(plant.log)
    if mapping:
        table["mapping"] = {**dict(table.get("mapping", {})), **mapping}
    cfg = parse_log_table(table) if table else LogConfig()
    limits = {v.command_column: (v.pc_min, v.pc_max) for v in plant.valves}
    return read_log(source, cfg, pc_limits=limits, tz=tz)


@dataclass
class _Front:
    """Whole-record front-end arrays (NaN outside usable segments).

    Temperatures are fluid temperatures (sensor lag inverted) [degC], rates
    [K/s], flows [m^3/s]; ``*_c`` are the causal (forward-filter) versions used
    for detection, the others the smoothed ones. ``Tpm``/``Tum`` are the
    smoothed sensor readings.
    """

    arrays: dict
    ok: np.ndarray
    estimator: list


def _estimates(y, dt, model, s: DiagnoseSettings, r=None):
    """Smoothed and causal estimates of one temperature (value, rate, accel) + the fit."""
    est = derivative.estimate(y, dt, model=model, q=s.estimator_q,
                              r=s.estimator_r if r is None else r,
                              min_bandwidth=s.estimator_min_bandwidth)
    causal = _causal(y, dt, est.model, est.q, est.r)
    return est, causal


def _causal(y, dt, model, q, r):
    """Forward-filter (causal) value, rate and acceleration with fixed q, r."""
    xf = derivative.kalman_filter(y, dt, model, q, r).x_filt
    return xf[:, 0], xf[:, 1], (xf[:, 2] if xf.shape[1] > 2 else None)


def _front_end(log: LogData, plant: Plant, s: DiagnoseSettings, segs,
               r_fixed: dict | None = None) -> _Front:
    """Smooth/filter Tp, Tu per segment, invert the sensor, reconstruct the flows.

    ``r_fixed`` maps "Tp"/"Tu" to a measurement-noise variance [K^2] to use
    instead of the estimator's own (see :func:`_noise_from_baseline`).
    """
    n = len(log)
    proc = plant.process
    model = s.estimator_model
    if proc.sensor_tau > 0 and model == "auto":
        model = "ca"  # the sensor inverse needs the second derivative
    keys = ("Tp", "Tu", "dTp", "dTu", "Tpm", "Tum", "Tp_c", "Tu_c", "dTp_c", "dTu_c",
            "Fp", "Fu", "Fp_c", "Fu_c")
    arr = {k: np.full(n, np.nan) for k in keys}
    ok = np.zeros((2, n), dtype=bool)
    info = []
    tin = {k: (log.signals[k] if k in log.signals else None) for k in ("Tpi", "Tui")}
    fmax = tuple(20.0 * v.flow_nominal for v in plant.valves)
    for a, b in segs:
        seg_info = {}
        for name in ("Tp", "Tu"):
            r = (r_fixed or {}).get(name)
            est, (cv, cr, ca) = _estimates(log.signals[name][a:b], log.dt, model, s, r)
            T, dT = sensor_inverse(est.value, est.rate, est.accel, proc.sensor_tau)
            Tc, dTc = sensor_inverse(cv, cr, ca, proc.sensor_tau)
            arr[name][a:b], arr["d" + name][a:b], arr[name + "m"][a:b] = T, dT, est.value
            arr[name + "_c"][a:b], arr["d" + name + "_c"][a:b] = Tc, dTc
            seg_info[name] = {"model": est.model, "q": est.q, "r": est.r, "loglik": est.loglik,
                              "segment": [int(a), int(b)],
                              "r_source": "baseline model residual" if r is not None
                              else ("given" if s.estimator_r is not None else "differences")}
        Tpi = None if tin["Tpi"] is None else tin["Tpi"][a:b]
        Tui = None if tin["Tui"] is None else tin["Tui"][a:b]
        for suffix in ("", "_c"):
            rec = reconstruct_flows(arr["Tp" + suffix][a:b], arr["Tu" + suffix][a:b],
                                    arr["dTp" + suffix][a:b], arr["dTu" + suffix][a:b], proc,
                                    Tpi, Tui, min_drive=s.min_drive_K, max_flow=fmax)
            arr["Fp" + suffix][a:b], arr["Fu" + suffix][a:b] = rec.Fp, rec.Fu
            if suffix == "":
                ok[0, a:b], ok[1, a:b] = rec.ok_p, rec.ok_u
        info.append(seg_info)
    return _Front(arrays=arr, ok=ok, estimator=info)


#: Integration step of the output-error replays [s] (RK4 with exact valve
#: sub-steps; 20 ms keeps the replay error near 1e-6 K on the pilot).
REPLAY_STEP_S = 0.02
#: Re-estimate with the baseline's noise level when it exceeds the estimator's by this factor.
NOISE_RATIO = 1.5


def _baseline_residuals(log: LogData, plant: Plant, front: _Front, base, seg) -> dict:
    """Output-error residual [K] of each fluid over the baseline, with the nominal model.

    Over a healthy baseline the replay of each valve with the nominal model
    (:mod:`rcatool.model.replay`) leaves only measurement noise and model error.
    The first 2 s of the replay (its start-up) are dropped.
    """
    bstart, bstop = base
    out = {}
    if bstop - bstart < 50:
        return out
    arr = front.arrays
    a, b = seg
    for j, valve in enumerate(plant.valves):
        ctx = _fluid_context(j, log, plant, arr)
        F = arr["Fp_c" if j == 0 else "Fu_c"]
        pc = log.signals[valve.command_column]
        _, X, _ = run_detection_observer(design_observer(valve, log.dt), pc[a:bstop], F[a:bstop],
                                         _initial_state(valve, pc[a:b], F[a:b], log.dt))
        _, _, Tm = ctx.replay(valve, pc, X[bstart - a], bstart, bstop)
        skip = min(int(round(2.0 / log.dt)), (bstop - bstart) // 2)
        out["Tp" if j == 0 else "Tu"] = (bstart + skip, (ctx.T_meas[bstart:bstop] - Tm)[skip:])
    return out


def _noise_from_baseline(front: _Front, residuals: dict) -> dict:
    """Measurement-noise variance of Tp and Tu from the baseline's model residual [K^2].

    Difference-based estimates see only the high-frequency part of coloured
    noise, so a Kalman filter tuned on them treats the rest as signal and
    differentiates it; with the model residual's (robust) variance it does
    not. Returns the fluids whose level exceeds the estimator's by more than
    NOISE_RATIO (empty: keep the estimator's own).
    """
    out = {}
    for name, (_, res) in residuals.items():
        res = res[np.isfinite(res)]
        if res.size < 20:
            continue
        var = float((1.4826 * np.median(np.abs(res - np.median(res)))) ** 2)
        if var > NOISE_RATIO * front.estimator[0][name]["r"]:
            out[name] = var
    return out


#: Critical value of the baseline self-check (Kolmogorov: P(sup|B| > 1.95) = 0.1 %) ...
CHANGE_POINT_CRIT = 1.95
#: ... and the smallest change it reports, as a fraction of the residual's spread
#: (slow noise from the smoothed other-fluid temperature can pass the test alone),
#: measured between the medians of this long [s] just before and just after it.
CHANGE_POINT_SIZE = 1.0
CHANGE_POINT_LOCAL_S = 5.0
#: Samples of each end of the baseline that fit its noise model (at least; or a quarter).
CHANGE_POINT_AR_N = 600


def _baseline_change_point(residuals: dict, dt: float) -> tuple[int, str] | None:
    """Earliest mean change inside the baseline, if any: (sample index, fluid).

    The baseline's output-error residual is whitened with an AR model fitted on
    it (so slow, correlated noise is not taken for a change; a real change
    survives whitening as a step) and tested for one change of mean with the normalised
    CUSUM ``max_k |S_k - k S_N / N| / (sigma sqrt(N))``, whose null law is the
    supremum of a Brownian bridge (Kolmogorov; Basseville & Nikiforov 1993,
    §2.6), and the change must be a step: the residual's levels over the
    CHANGE_POINT_LOCAL_S before and after it differ by more than
    CHANGE_POINT_SIZE times its spread (a slow drift of the residual, e.g. a
    wandering unlogged inlet, moves the mean but makes no step; an incipient
    fault inside the baseline is therefore not flagged either). A fault that
    starts inside the baseline would otherwise be taken for normal behaviour.
    """
    found = []
    for name, (start, res) in residuals.items():
        if res.size < 60 or not np.isfinite(res).all():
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
        if w.size < 60 or sd <= 0:
            continue
        S = np.cumsum(w - w.mean())
        stat = np.abs(S) / (sd * np.sqrt(w.size))
        k = int(np.argmax(stat))
        kk = len(phi) + k
        # the change must be abrupt: the levels just before and just after it differ
        # (a wandering inlet drifts the residual across the baseline, which the
        # bridge statistic alone takes for a change of mean)
        wn = max(2, int(round(CHANGE_POINT_LOCAL_S / dt)))
        shift = abs(float(np.median(res[kk:kk + wn])) - float(np.median(res[max(0, kk - wn):kk]))) \
            if 0 < kk < res.size else 0.0
        spread = 1.4826 * float(np.median(np.abs(res - np.median(res))))
        if stat[k] > CHANGE_POINT_CRIT and shift > max(4 * OE_FLOOR_K, CHANGE_POINT_SIZE * spread):
            found.append((start + kk, name))
    return min(found) if found else None


def _hold_commands(log: LogData) -> LogData:
    """Missing command samples hold the last valid command (the valve keeps its last input).

    A valve positioner holds its last setpoint when a historian sample is lost,
    so a zero-order hold is the physical repair; leading missing samples take
    the first valid one. Done within each segment (gaps are never bridged);
    the count is added to the log's warnings. Temperatures stay missing.
    """
    signals = dict(log.signals)
    notes = []
    for col in ("pc1", "pc2"):
        x = np.asarray(signals[col], dtype=float)
        miss = ~np.isfinite(x)
        if not miss.any():
            continue
        y = x.copy()
        for a, b in (log.segments or [(0, len(x))]):
            seg = y[a:b]
            ok = np.isfinite(seg)
            if not ok.any():
                continue
            idx = np.where(ok, np.arange(seg.size), 0)
            np.maximum.accumulate(idx, out=idx)
            first = int(np.argmax(ok))
            idx[:first] = first
            y[a:b] = seg[idx]
        filled = int((miss & np.isfinite(y)).sum())
        if filled:
            notes.append(f"{col}: {filled} missing command sample(s) held at the last valid value")
        signals[col] = y
    if not notes:
        return log
    return dataclasses.replace(log, signals=signals, warnings=list(log.warnings) + notes)


def _baseline_stop(log: LogData, seg: tuple[int, int], s: DiagnoseSettings) -> int:
    a, b = seg
    if s.baseline_until_s is not None:
        stop = int(np.searchsorted(log.time_s, s.baseline_until_s, side="right"))
        if stop <= a:
            raise ConfigError(f"--baseline-until {s.baseline_until_s:g} s lies before the first "
                              f"sample at {log.time_s[a]:g} s")
        return min(stop, b)
    dur = (b - a) * log.dt
    want = min(max(BASELINE_FRACTION * dur, BASELINE_MIN_S), BASELINE_MAX_S)
    return min(b, a + int(round(want / log.dt)))


def diagnose(source, plant: Plant | str | Path | None = None,
             settings: DiagnoseSettings | None = None, *, mapping: dict[str, str] | None = None,
             tz: str | None = None, **overrides) -> Diagnosis:
    """Diagnose both valves of one log.

    Parameters
    ----------
    source : str, Path, pandas.DataFrame or LogData
        The log (CSV/Parquet path, or a frame in the canonical wide layout).
    plant : Plant, path to a plant TOML, or None
        Plant configuration (default: the paper's pilot).
    settings : DiagnoseSettings, optional
    mapping : dict, optional
        Canonical name -> source column (``--map``).
    tz : str, optional
        Time zone of naive timestamps (default UTC).
    **overrides
        Any field of :class:`DiagnoseSettings`, e.g. ``baseline_until_s=40``.

    Returns
    -------
    Diagnosis
        ``.to_report()`` gives the JSON report, ``.summary()`` a plain dict.
    """
    if not isinstance(plant, Plant):
        plant = load_plant(plant) if plant is not None else default_plant()
    settings = dataclasses.replace(settings or DiagnoseSettings(), **overrides)
    log = load_log(source, plant, mapping=mapping, tz=tz)
    log = _hold_commands(log)
    n = len(log)
    dt = log.dt
    segs = [sg for sg in (log.segments or [(0, n)]) if sg[1] - sg[0] > 0]
    warnings = list(log.warnings)
    usable = []
    for sg in segs:
        if sg[1] - sg[0] < derivative.MIN_SAMPLES:
            warnings.append(f"segment {log.time_s[sg[0]]:.1f}-{log.time_s[sg[1]-1]:.1f} s is too "
                            "short to analyse; skipped")
        else:
            usable.append(sg)
    if not usable:
        raise InputError("no segment of the log is long enough to analyse "
                         f"(need {derivative.MIN_SAMPLES} samples)", path=log.path)
    first = usable[0]
    # the drift tracker actually used (reported in the settings)
    settings = dataclasses.replace(settings, drift_model=resolve_drift_model(
        settings.drift_model, log.signals))
    bstop = _baseline_stop(log, first, settings)
    warm = int(round(settings.detection.warmup_s / dt))
    bstart = min(first[0] + warm, bstop)
    front = _front_end(log, plant, settings, usable)
    residuals = _baseline_residuals(log, plant, front, (bstart, bstop), first)
    stop, faulty_base = _baseline_verdict(_baseline_change_point(residuals, dt), log.time_s,
                                          first[0], dt, settings, warnings)
    if stop is not None:
        bstop = stop
        residuals = _baseline_residuals(log, plant, front, (bstart, bstop), first)
    plant, calibration, applied = _calibrate_on_baseline(log, plant, (bstart, bstop), settings,
                                                         faulty_base, warnings)
    if applied:
        front = _front_end(log, plant, settings, usable)
        residuals = _baseline_residuals(log, plant, front, (bstart, bstop), first)
    if plant.calibration:
        warnings.extend(f"stored calibration: {w}" for w in
                        plant.calibration.get("drift_warnings", []) or [])
    if settings.estimator_r is None:
        r_fix = _noise_from_baseline(front, residuals)
        if r_fix:
            front = _front_end(log, plant, settings, usable, r_fixed=r_fix)
    valves = []
    traces = {}
    arr = front.arrays
    for j, valve in enumerate(plant.valves):
        pc = log.signals[valve.command_column]
        ctx = _fluid_context(j, log, plant, arr)
        vd, tr = _diagnose_valve(valve, j, pc, arr, front.ok[j], usable, (bstart, bstop),
                                 settings, log, ctx, front.estimator)
        valves.append(vd)
        traces[valve.name] = tr
    later = _later_change(valves)
    if later is not None:
        # the valve whose change came second is judged again, beyond the coupling;
        # when its confirmed change does not stand, the valve is diagnosed again with
        # that rule, so the detectors re-arm after the alarm
        j, other = later
        valve = plant.valves[j]
        pc = log.signals[valve.command_column]
        ctx = _fluid_context(j, log, plant, arr)
        onset = int(np.searchsorted(log.time_s, valves[other].root_cause.onset_s))
        if not _beyond_coupling(valve, pc, ctx, dt, traces[valve.name], onset):
            valves[j], traces[valve.name] = _diagnose_valve(
                valve, j, pc, arr, front.ok[j], usable, (bstart, bstop), settings, log, ctx,
                front.estimator, after_other=(valves[other].valve, onset))
    fe = FrontEnd(Tp_smooth=arr["Tpm"], Tu_smooth=arr["Tum"], Fp=arr["Fp"], Fu=arr["Fu"],
                  estimator=front.estimator)
    extra = {"calibration": _calibration_summary(plant, calibration, applied)}
    return Diagnosis(log=log, plant=plant, settings=settings, valves=tuple(valves),
                     traces=traces, front=fe, warnings=tuple(warnings),
                     baseline=(float(log.time_s[bstart]), float(log.time_s[bstop - 1])),
                     extra=extra, episodes=episodes_of(valves))


def _beyond_coupling(valve, pc, ctx: FluidContext, dt: float, tr: ValveTraces,
                     other_onset: int) -> bool:
    """Whether a valve's confirmed change stands beyond an hA error (see _diagnose_valve):
    True when it started before the other valve's change, or its fit with the
    coupling (and, for an unlogged inlet, the inlet) nuisance still confirms it."""
    x0, kd, phi, floor, inlet, onset = tr.confirmed_fit
    if onset < other_onset - int(round(ONSET_SLACK_S / dt)):
        return True
    return not _coupling_misfit(valve, pc, ctx, dt, x0, tr.fit_window, kd, phi, inlet, floor)


def _coupling_misfit(valve, pc, ctx: FluidContext, dt: float, x0, window, kd: int, phi,
                     inlet: bool, floor_fraction: float) -> str:
    """Why a change fitted over ``window`` is not beyond a constant hA error (and, with
    ``inlet``, an unlogged inlet's drift): :func:`best_unconfirmed` of that fit."""
    chk = isolate(valve, pc, ctx, dt, x0, window, kd, phi, inlet=inlet, coupling=True)
    return best_unconfirmed(valve, chk, floor_fraction)


def _later_change(valves) -> tuple[int, int] | None:
    """(index of the valve whose change started later, index of the other), when both
    valves are faulty; None otherwise."""
    if len(valves) != 2 or not all(v.status == "faulty" and v.root_cause for v in valves):
        return None
    j = 0 if valves[0].root_cause.onset_s > valves[1].root_cause.onset_s else 1
    return j, 1 - j


def episodes_of(valves) -> tuple[Episode, ...]:
    """A short log's episodes: one per faulty valve, still active at the end of the log."""
    out = []
    for v in valves:
        r, det = v.root_cause, v.detection
        if v.status != "faulty" or r is None or det is None:
            continue
        out.append(Episode(valve=v.valve, cause=r.cause, parameter=r.parameter, unit=r.unit,
                           nominal=r.nominal, onset_s=r.onset_s, detection_s=det.time_s,
                           rule=det.rule, estimated_change=r.estimated_change,
                           change_std=r.change_std, confidence=r.confidence,
                           ambiguous_with=r.ambiguous_with,
                           kind="incipient" if r.ramp_s > 0 else "abrupt", ramp_s=r.ramp_s,
                           trend=(TrendPoint(det.time_s, r.estimated_change, r.change_std),)))
    return tuple(sorted(out, key=lambda e: e.onset_s))


def _baseline_verdict(cp, time_s, seg_start: int, dt: float, settings: DiagnoseSettings,
                      warnings: list) -> tuple[int | None, bool]:
    """What a change-point ``cp`` in the baseline means: (new baseline stop or None, faulty).

    A default baseline that holds a change ends 2 s before it, when at least
    BASELINE_MIN_S from the segment start ``seg_start`` remain; a baseline the
    user chose, or one too short to cut, is kept and called faulty (thresholds
    set on it may hide a fault, and it must not calibrate the plant). Either
    way the warning goes into ``warnings``; ``time_s`` gives the times it names.
    Shared by the in-memory and streaming paths.
    """
    if cp is None:
        return None, False
    k, fluid = cp
    shorter = k - int(round(2.0 / dt))
    if settings.baseline_until_s is None and (shorter - seg_start) * dt >= BASELINE_MIN_S:
        warnings.append(f"the default baseline looked faulty: the {fluid} model residual "
                        f"changes near {float(time_s[k]):.1f} s; the baseline was shortened to "
                        f"end at {float(time_s[shorter]):.1f} s (give --baseline-until to "
                        "choose it)")
        return shorter, False
    warnings.append(f"the baseline window looks faulty: the {fluid} model residual changes "
                    f"near {float(time_s[k]):.1f} s; thresholds set on it may hide a fault that "
                    "started there (choose a healthy window with --baseline-until)")
    return None, True


def _calibrate_on_baseline(log: LogData, plant: Plant, base, settings: DiagnoseSettings,
                           faulty: bool, warnings: list):
    """The default self-calibration of a diagnosis: (plant, Calibration or None, applied).

    Not run when ``settings.calibrate`` is off or the plant file carries a
    stored calibration; skipped, with a warning, when the baseline looks
    ``faulty``; else :func:`_self_calibrate`. Shared by the in-memory and
    streaming paths.
    """
    if not settings.calibrate or plant.calibration:
        return plant, None, ()
    if faulty:
        warnings.append("self-calibration skipped: the baseline looks faulty")
        return plant, None, ()
    return _self_calibrate(log, plant, base, warnings)


def _self_calibrate(log: LogData, plant: Plant, base, warnings: list):
    """Fit what the healthy baseline identifies (hA, flow gains, inlets, sensor lag).

    Returns the plant to diagnose with, the :class:`rcatool.engine.calibrate.Calibration`
    (None when nothing could be fitted) and the names of the parameters applied
    (empty: the nominal model is kept). Large drifts from nominal are findings
    in themselves (fouling, a mis-sized valve) and go into the warnings.
    """
    from rcatool.engine.calibrate import self_calibrate
    a, b = base
    a = max(a, b - int(round(SELF_CAL_MAX_S / log.dt)))   # the baseline's last SELF_CAL_MAX_S
    try:
        cal = self_calibrate(log, plant, (a, b))
    except (ConfigError, InputError, ValueError, np.linalg.LinAlgError) as exc:
        warnings.append(f"self-calibration on the baseline skipped: {exc}")
        return plant, None, ()
    used = [p for p in cal.parameters if p.get("status") == "fitted" and p.get("std")
            and abs(p["value"] - p["nominal"]) > max(SELF_CAL_SIGMA * p["std"],
                                                     _self_cal_floor(p))]
    if not used:
        return plant, cal, ()
    warnings.extend(f"calibration: {w}" for w in cal.drift_warnings)
    return _apply_parameters(plant, used), cal, tuple(p["name"] for p in used)


#: Self-calibration applies a fitted parameter only when the data identify it and
#: it differs from nominal by more than this many standard deviations (effective,
#: non-identifiable values from a short baseline would bias the diagnosis) ...
SELF_CAL_SIGMA = 3.0
#: ... and by more than the model's stated accuracy: hA and the valve coefficients
#: to this fraction, the inlet temperatures to SELF_CAL_FLOOR_K [K], the sensor lag
#: to SELF_CAL_FLOOR_TAU_S [s]. On a noise-free or very quiet log the standard
#: deviations shrink to the replay's numerical error, and "correcting" hA by 0.2 %
#: from 25 s of data only moves the model away from a plant that matches it.
SELF_CAL_FLOOR_REL = 0.01
SELF_CAL_FLOOR_K = 0.1
SELF_CAL_FLOOR_TAU_S = 0.05
#: Longest stretch of the baseline self-calibration fits [s] (its cost grows with
#: the window; ten minutes identify what a baseline can).
SELF_CAL_MAX_S = 600.0


def _self_cal_floor(p: dict) -> float:
    """Smallest deviation from nominal self-calibration applies for parameter ``p``."""
    if p["name"] in ("Tpi", "Tui"):
        return SELF_CAL_FLOOR_K
    if p["name"] == "sensor_tau":
        return SELF_CAL_FLOOR_TAU_S
    return SELF_CAL_FLOOR_REL * abs(p["nominal"])


def _apply_parameters(plant: Plant, params: list[dict]) -> Plant:
    """The plant with the calibrated values of ``params`` (names of rcatool.engine.calibrate)."""
    dc = dataclasses
    proc = plant.process
    valves = {v.name: v for v in plant.valves}
    for p in params:
        name, value = p["name"], float(p["value"])
        if name in ("hA", "Tpi", "Tui", "sensor_tau"):
            proc = dc.replace(proc, **{name: value})
        elif name.startswith("Cv_") and name[3:] in valves:
            valves[name[3:]] = dc.replace(valves[name[3:]], Cv=value)
    return dc.replace(plant, process=proc, valves=tuple(valves[v.name] for v in plant.valves))


def _calibration_summary(plant: Plant, cal, applied=()) -> dict:
    """What was calibrated, for the report: source, and per parameter value/std/drift.

    For a self-calibration every fitted parameter is listed with ``applied``
    (True when the diagnosis used its value: more than SELF_CAL_SIGMA and the
    accuracy floor away from nominal; else the nominal value was kept).
    """
    if cal is not None:
        keep = ("name", "unit", "nominal", "value", "std", "status", "identifiable", "drift_pct",
                "reason")
        params = [{**{k: p.get(k) for k in keep}, "applied": p["name"] in applied}
                  for p in cal.parameters]
        return {"source": "baseline self-calibration", "applied": list(applied),
                "parameters": params, "drift_warnings": list(cal.drift_warnings)}
    if plant.calibration:
        return {"source": "plant file", "table": dict(plant.calibration)}
    return {"source": "none (nominal plant)"}


def _other_input(raw, smooth, rate, dt: float, tau: float):
    """The other fluid's temperature [degC] and rate [K/s] as the replay's known input.

    The raw reading is used (missing samples from the smoother): it is noisy but
    unbiased, whereas a smoother's estimate lags or leads at every command step
    by an amount that depends on the noise level, and that systematic error
    looks like a valve fault (friction in particular). The rate is the centred
    difference, so the replay's cubic Hermite interpolation is a Catmull-Rom
    spline through the readings. With a sensor lag the reading is not the
    fluid temperature, and the smoothed, lag-inverted estimate is used instead.
    """
    if tau > 0:
        return smooth, rate
    x = np.where(np.isfinite(raw), raw, smooth)
    if np.isfinite(x).sum() < 3:
        return smooth, rate
    d = np.gradient(x, dt)
    d = np.where(np.isfinite(d), d, rate)
    return np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(d, dtype=float)


def _fluid_context(j: int, log: LogData, plant: Plant, arr: dict) -> FluidContext:
    """Output-error context of valve j: its fluid's measured/smoothed T and the other's."""
    proc = plant.process
    n = len(log)
    own, other = ("Tp", "Tu") if j == 0 else ("Tu", "Tp")
    inlet = "Tpi" if j == 0 else "Tui"
    T_in = log.signals.get(inlet)
    if T_in is None:
        T_in = np.full(n, proc.Tpi if j == 0 else proc.Tui)
    T_other, dT_other = _other_input(log.signals[other], arr[other], arr["d" + other],
                                     log.dt, proc.sensor_tau)
    return FluidContext(T_meas=log.signals[own], T0=arr[own], Tm0=arr[own + "m"],
                        T_other=T_other, dT_other=dT_other,
                        T_other_c=arr[other + "_c"],
                        T_in=np.ascontiguousarray(T_in, dtype=float),
                        V=proc.Vp if j == 0 else proc.Vu, a_hx=proc.a if j == 0 else proc.b,
                        tau=proc.sensor_tau, nsub=max(1, int(np.ceil(log.dt / REPLAY_STEP_S - 1e-9))),
                        dt=log.dt)


def _matched_flow(valve, pc, Xh, ctx: FluidContext, seg, info: dict, own: str):
    """The (causal) flow the front end would reconstruct if the observer's flow were true.

    The observer's valve states drive the fluid's heat balance (output-error
    form, :func:`rcatool.model.replay.smooth_given_flow`); the simulated reading goes
    through the *same* forward Kalman filter (same model, q, r), sensor inverse
    and inversion as the log. The residual ``F~ - this flow`` then carries no
    estimator lag at command steps, only noise and faults.
    """
    a, b = seg
    Tm = smooth_given_flow(valve.m, valve.mu, valve.k, valve.Aa, flow_gain(valve), ctx.dt,
                           ctx.nsub, np.ascontiguousarray(pc[a:b]),
                           np.ascontiguousarray(Xh[a:b]), float(ctx.T0[a]), float(ctx.Tm0[a]),
                           np.ascontiguousarray(ctx.T_other[a:b]),
                           np.ascontiguousarray(ctx.dT_other[a:b]),
                           np.ascontiguousarray(ctx.T_in[a:b]), ctx.V, ctx.a_hx, ctx.tau)
    est = info[own]
    v, r, acc = _causal(Tm, ctx.dt, est["model"], est["q"], est["r"])
    T, dT = sensor_inverse(v, r, acc, ctx.tau)
    return invert_fluid(T, dT, ctx.T_other_c[a:b], ctx.T_in[a:b], ctx.V, ctx.a_hx)


def _diagnose_valve(valve, j, pc, arr, ok, segs, base, s: DiagnoseSettings, log: LogData,
                    ctx: FluidContext, est_info: list, after_other: tuple | None = None):
    """Detection and isolation for one valve over the usable segments.

    ``after_other`` = (name, onset sample) of the other valve's confirmed change:
    a change of this valve fitted from then on must also stand beyond a misfit
    of the heat-exchange coupling (the other valve's change moved the operating
    point away from where the model was calibrated).
    """
    dt = log.dt
    n = len(log)
    own = "Tp" if j == 0 else "Tu"
    Ft = arr["Fp" if j == 0 else "Fu"]          # smoothed reconstruction
    Fc = arr["Fp_c" if j == 0 else "Fu_c"]      # causal reconstruction (detection)
    design = design_observer(valve, dt, speedup=s.observer_speedup)
    Fh = np.full(n, np.nan)
    Fm = np.full(n, np.nan)
    Xh = np.full((n, 2), np.nan)
    for (a, b), info in zip(segs, est_info):
        x0 = _initial_state(valve, pc[a:b], Fc[a:b], dt)
        f, X, _ = run_detection_observer(design, pc[a:b], Fc[a:b], x0)
        Fh[a:b], Xh[a:b] = f, X
        Fm[a:b] = _matched_flow(valve, pc, Xh, ctx, (a, b), info, own)
    e = Fc - Fm
    # output-error residual: measured reading minus the nominal open-loop replay
    e_T = np.full(n, np.nan)
    drift = resolve_drift_model(s.drift_model, log.signals)   # as resolved by diagnose()
    sens = np.full(n, np.nan) if drift == "inlet" else None
    for a, b in segs:
        _, _, Tm = ctx.replay(valve, pc, Xh[a], a, b)
        e_T[a:b] = ctx.T_meas[a:b] - Tm
        if sens is not None:   # the reading's sensitivity to the inlet [K/K]
            sens[a:b] = ctx.replay(valve, pc, Xh[a], a, b, inlet_offset=1.0)[2] - Tm
    # slow wander (inlet temperatures, fouling) is not a valve fault: track it out,
    # from the end of each segment's warm-up (the replay's start-up transient
    # would otherwise seed the tracker with a slope that is not there). With an
    # inlet tracker the output-error residual loses the inlet offset's effect,
    # which follows the flow at every move (what the move test judges).
    warm = int(round(s.detection.warmup_s / dt))
    e_T_raw = e_T.copy()
    for a, b in segs:
        w = min(b, a + warm)
        e[a:w] = np.nan
        e_T[a:w] = np.nan
        e[w:b] = remove_slow_drift(e[w:b], dt, s.drift_window_s, drift)
        if sens is not None:
            # (this is e_T minus its trend where the sensitivity holds still: the
            # output-error rule and the move test both take it)
            e_T_raw[w:b] = remove_inlet_drift(e_T_raw[w:b], sens[w:b], dt, s.drift_window_s)
            e_T[w:b] = e_T_raw[w:b]
        else:
            e_T[w:b] = remove_slow_drift(e_T[w:b], dt, s.drift_window_s, drift)
    bstart, bstop = base
    notes = []
    traces = ValveTraces(F_tilde=Ft, F_hat=Fh, residual=e, ok=ok, threshold=None, rca=None,
                         F_matched=Fm, F_causal=Fc, T_residual=e_T)
    ill = 1.0 - ok[bstart:].mean() if bstop > bstart else 1.0
    if ill > MAX_ILL_FRACTION:
        notes.append(f"flow reconstruction ill-conditioned on {ill:.0%} of the log "
                     "(inlet and fluid temperatures too close, or implausible flows)")
        return ValveDiagnosis(valve=valve.name, status="undetermined", detection=None,
                              root_cause=None, candidates=(), notes=tuple(notes)), traces
    floor = s.detection.floor_fraction * valve.flow_nominal
    baseline = fit_baseline(e, bstart, bstop, dt, floor, s.detection,
                            share=1 - OE_SHARE - MOVE_SHARE)
    base_T = e_T[bstart:bstop]
    spread = 1.4826 * float(np.nanmedian(np.abs(base_T - np.nanmedian(base_T)))) \
        if np.isfinite(base_T).any() else 0.0
    oe = fit_cusum(base_T, dt, max(OE_FLOOR_K, OE_FLOOR_SPREAD * spread),
                   OE_SHARE * s.detection.false_alarm_rate_per_h)
    notes.extend(baseline.notes)
    if not baseline.scales:
        return ValveDiagnosis(valve=valve.name, status="undetermined", detection=None,
                              root_cause=None, candidates=(), notes=tuple(notes)), traces
    # detection: never inside a segment's warm-up (NaN in e and e_T). An alarm
    # the offline fit does not confirm re-arms the rules after it, so a spurious
    # alarm (model error) cannot hide a later fault.
    traces = dataclasses.replace(traces, threshold=baseline)
    phi = oe.phi if oe is not None else fit_ar(e_T[bstart:bstop])   # whitening model
    start = bstart
    for _ in range(MAX_ALARMS):
        alarm, mt = _first_alarm(e, e_T, e_T_raw, baseline, oe, valve, pc, ctx, Xh, start,
                                 bstop, n, dt, s)
        if start == bstart:
            traces = dataclasses.replace(traces, move_test=mt)
        if alarm is None:
            break
        kd = alarm.index
        seg = next(sg for sg in segs if sg[0] <= kd < sg[1])
        back = kd - int(round(FIT_BEFORE_S / dt))
        if alarm.onset_index is not None:
            back = min(back, alarm.onset_index - int(round(FIT_MARGIN_S / dt)))
        if alarm.rule == "move_test":
            # the window holds PRE_MOVES healthy moves before the run's first one
            # (friction shows only at moves: without them a change at the window's
            # start cannot be told from a model misfit)
            prior = command_moves(pc, valve.pc_nominal, seg[0] + warm,
                                  alarm.onset_index if alarm.onset_index is not None else kd)
            if prior.size:
                back = min(back, int(prior[-min(PRE_MOVES, prior.size)]) - 1)
        a = max(seg[0] + warm, back)
        after = MOVE_FIT_AFTER_S if alarm.rule == "move_test" else FIT_AFTER_S
        b = min(seg[1], max(kd, alarm.alarm_index) + int(round(after / dt)) + 1)
        # whether there is a change, and how much: the plain fit; for a move-test
        # alarm with an unlogged inlet, the fit beyond an inlet drift (the move
        # test judges the response to each move, which an inlet offset scales
        # with the flow: a piecewise-linear inlet offset is projected out)
        beyond_inlet = alarm.rule == "move_test" and drift == "inlet"
        iso = isolate(valve, pc, ctx, dt, Xh[a], (a, b), kd, phi, inlet=beyond_inlet)
        # a fit that differs from the model from the window's first sample may be a
        # change that began before the window (the rules re-armed after an earlier
        # alarm, or accumulated slowly): reach back towards the healthy baseline
        # until a change with a healthy stretch before it appears, or the baseline
        # is reached (then it is a misfit of the model, and stays unconfirmed)
        lim = max(seg[0] + warm, bstart)
        for _ in range(WIDEN_TRIES):
            if iso.best.onset_index - a >= int(round(PRE_CHANGE_S / dt)) or a <= lim:
                break
            a = max(lim, kd - 2 * (kd - a))
            iso = isolate(valve, pc, ctx, dt, Xh[a], (a, b), kd, phi, inlet=beyond_inlet)
        detection = Detection(index=kd, time_s=float(log.time_s[kd]), threshold=alarm.threshold,
                              peak_residual=alarm.peak, scale_s=alarm.window_s, rule=alarm.rule,
                              alarm_time_s=float(log.time_s[alarm.alarm_index]), unit=alarm.unit)
        top = iso.best
        cause = CAUSES[top.cause]
        # the level rules watch steady flow shifts down to the model's accuracy
        # floor: a change only the move test saw must clear it with a margin
        confirm_floor = _confirm_floor(alarm.rule, s.detection.floor_fraction)
        why = _not_a_change(valve, iso, a, alarm.alarm_index, dt, confirm_floor, log.time_s)
        if not why and b > alarm.alarm_index + int(round(CONFIRM_AFTER_S / dt)) + 1:
            # the window runs on past the alarm (to size the change well): the change
            # must be in the data the alarm saw, not only in a later stretch (a later
            # fault would otherwise "confirm" a spurious alarm before it)
            b_early = alarm.alarm_index + int(round(CONFIRM_AFTER_S / dt)) + 1
            early = isolate(valve, pc, ctx, dt, Xh[a], (a, b_early), kd, phi,
                            inlet=beyond_inlet)
            w2 = _not_a_change(valve, early, a, alarm.alarm_index, dt, confirm_floor, log.time_s)
            if w2:
                why = (f"the data up to {CONFIRM_AFTER_S:g} s after the alarm do not confirm "
                       f"a change: {w2}")
        if not why and after_other is not None and top.onset_index >= after_other[1] - int(
                round(ONSET_SLACK_S / dt)):
            w2 = _coupling_misfit(valve, pc, ctx, dt, Xh[a], (a, b), kd, phi,
                                  drift == "inlet", confirm_floor)
            if w2:
                why = (f"it follows the {after_other[0]} valve's change at "
                       f"{log.time_s[after_other[1]]:.1f} s and is not beyond a misfit of the "
                       f"heat-exchange coupling hA at the new operating point ({w2})")
        if not why:
            # which cause of an abrupt change: judged beyond a slow drift in the window
            # (isolation.ranked_by), when that cause's own plain fit confirms it too; a
            # ramp is too close to the drift's slope for that judgement, so incipient
            # changes keep the plain ranking (and a fit beyond the inlet is already
            # beyond a drift)
            if top.ramp_s == 0.0 and not beyond_inlet:
                named = ranked_by(isolate(valve, pc, ctx, dt, Xh[a], (a, b), kd, phi,
                                          detrend=True), iso)
                nb_ = named.best
                if nb_.ramp_s == 0.0 and not best_unconfirmed(valve, named, confirm_floor):
                    iso, top, cause = named, nb_, CAUSES[nb_.cause]
            break
        notes.append(f"an alarm at {detection.time_s:.1f} s ({detection.rule} rule) was not "
                     f"confirmed by the offline fit (best: {top.cause} "
                     f"{top.delta:+.4g} {cause.unit} +- {top.delta_std:.2g}, BIC gain over the "
                     f"healthy model {iso.null_bic - top.bic:.1f}: {why}); treated as healthy")
        start = max(start + 1, alarm.alarm_index + 1)
        alarm = None
    else:
        rest = (n - start) * dt
        notes.append(f"{MAX_ALARMS} unconfirmed alarms: the log after "
                     f"{log.time_s[min(start, n - 1)]:.1f} s ({rest:.1f} s, "
                     f"{rest / max(n * dt, dt):.0%} of it) was not examined (the model fits "
                     "this valve poorly there; calibrate the plant)")
    if alarm is None:
        return ValveDiagnosis(valve=valve.name, status="healthy", detection=None, root_cause=None,
                              candidates=(), notes=tuple(notes), baseline=baseline), traces
    bank = run_rca_bank(design, pc[:b], Ft[:b], kd, Xh[kd], gamma=s.gamma)
    pad = np.full((bank.F_hat.shape[0], n - b), np.nan)   # whole-record arrays, NaN after b
    bank = dataclasses.replace(bank, F_hat=np.hstack([bank.F_hat, pad]),
                               v_hat=np.hstack([bank.v_hat, pad]))
    traces = dataclasses.replace(traces, rca=bank, fit_window=(a, b), confirmed_fit=(
        (float(Xh[a, 0]), float(Xh[a, 1])), kd, phi, confirm_floor, drift == "inlet",
        top.onset_index))
    notes.extend(iso.notes)
    cands = tuple(Candidate(cause=c.cause, estimated_change=c.delta, residual_rms=c.residual_rms,
                            score=c.score, bic=c.bic, onset_s=float(log.time_s[c.onset_index]),
                            ramp_s=c.ramp_s, change_std=c.delta_std) for c in iso.candidates)
    nominal = {"mu": valve.mu, "dP": valve.dP, "pc": valve.pc_nominal, "k": valve.k}[cause.parameter]
    root = RootCause(cause=top.cause, parameter=cause.parameter, unit=cause.unit, nominal=nominal,
                     estimated_change=top.delta, change_std=top.delta_std,
                     isolation_time_s=None if iso.isolation_index is None
                     else float(log.time_s[iso.isolation_index]),
                     confidence=float(iso.confidence), ambiguous_with=iso.ambiguous_with,
                     onset_s=float(log.time_s[top.onset_index]), ramp_s=top.ramp_s,
                     commands_moved=iso.commands_moved)
    return ValveDiagnosis(valve=valve.name, status="faulty", detection=detection, root_cause=root,
                          candidates=cands, notes=tuple(notes), baseline=baseline), traces


#: Share of the false-alarm budget given to the output-error CUSUM (the flow-
#: residual rules of the detection observer get what the others leave).
OE_SHARE = 0.25
#: Share of the false-alarm budget given to the friction move test.
MOVE_SHARE = 0.25
#: Smallest persistent temperature shift the output-error rule is tuned to [K]
#: (model and sensor accuracy; keeps noise-free logs from alarming on rounding).
OE_FLOOR_K = 0.005
#: ... and at least this fraction of the baseline residual's spread: a calibrated
#: model is right to about the noise level, not to the whitened noise's
#: resolution, so smaller persistent shifts are model error, not faults.
OE_FLOOR_SPREAD = 1.0


def _first_alarm(e, e_T, e_T_raw, baseline, oe, valve, pc, ctx, Xh, start: int, bstop: int,
                 n: int, dt: float, s: DiagnoseSettings):
    """Earliest alarm of the valve's rules from sample ``start`` on, and the move test run."""
    alarm = detect(e, baseline, dt, begin=start, settings=s.detection)
    alarm = _earliest(alarm, _oe_alarm(e_T, oe, start, dt))
    mt = None
    if oe is not None:
        mt = move_test(valve, pc, ctx, Xh, e_T_raw, oe.phi, oe.sigma_w, start, n, dt,
                       MOVE_SHARE * s.detection.false_alarm_rate_per_h, baseline_stop=bstop)
        if mt.alarm_index is not None:
            i = mt.alarm_index
            alarm = _earliest(alarm, Alarm(index=i, time_s=i * dt, threshold=mt.h,
                                           peak=float(np.nanmax(np.abs(mt.z))), rule="move_test",
                                           window_s=0.0, alarm_index=i, unit="-",
                                           onset_index=mt.onset_index))
    return alarm, mt


def _not_a_change(valve, iso, a: int, alarm_index: int, dt: float, floor_fraction: float,
                  time_s, *, pre_change: bool = True) -> str:
    """Why the best fit of ``iso`` (window starting at sample ``a``) does not confirm an
    alarm raised at ``alarm_index`` ('' when it does): :func:`best_unconfirmed`, or
    a fitted change starting after the alarm (ONSET_SLACK_S) or, with
    ``pre_change``, with the window (PRE_CHANGE_S: a misfit of the whole window,
    with no healthy stretch before it). ``time_s`` gives the times it names.
    """
    top = iso.best
    why = best_unconfirmed(valve, iso, floor_fraction)
    if not why and top.onset_index > alarm_index + int(round(ONSET_SLACK_S / dt)):
        # the fit window reaches past the alarm: a change it finds there did not
        # raise this alarm (a later fault is found by the rules re-armed after it)
        why = f"the fitted change starts at {time_s[top.onset_index]:.1f} s, after the alarm"
    if not why and pre_change and top.onset_index - a < int(round(PRE_CHANGE_S / dt)):
        why = (f"the fitted change starts {(top.onset_index - a) * dt:.1f} s into the fit "
               "window, with no healthy stretch before it to tell a change from a model misfit")
    return why


def _confirm_floor(rule: str, floor_fraction: float) -> float:
    """The accuracy floor a change confirming an alarm of ``rule`` must clear [-]
    (MOVE_FLOOR_FACTOR times ``floor_fraction`` for the move test)."""
    return floor_fraction * (MOVE_FLOOR_FACTOR if rule == "move_test" else 1.0)


def best_unconfirmed(valve, iso, floor_fraction: float) -> str:
    """:func:`unconfirmed` for the best fit of an :class:`rcatool.diagnosis.fits.Isolation`."""
    b = iso.best
    return unconfirmed(valve, b.cause, b.delta, b.delta_std, iso.null_bic - b.bic,
                       floor_fraction)


def unconfirmed(valve, cause: str, delta: float, delta_std: float, bic_gain: float,
                floor_fraction: float) -> str:
    """Why a fitted change does not confirm an alarm ('' when it does).

    Three tests (see CONFIRM_BIC, CONFIRM_SIGMA, MIN_FRICTION_FRACTION): the
    fit beats the healthy model, the change is away from zero, and it is large
    enough to be a fault rather than model error
    (:func:`rcatool.model.faults.steady_flow_fraction` against ``floor_fraction``).
    """
    if bic_gain < CONFIRM_BIC:
        return f"BIC gain below {CONFIRM_BIC:g}"
    if np.isfinite(delta_std) and delta_std > 0 and abs(delta) <= CONFIRM_SIGMA * delta_std:
        return f"change within {CONFIRM_SIGMA:g} sigma of zero"
    if CAUSES[cause].parameter == "mu":
        if abs(delta) < MIN_FRICTION_FRACTION * valve.mu:
            return (f"friction change below {MIN_FRICTION_FRACTION:.0%} of nominal, "
                    "within model accuracy")
    elif steady_flow_fraction(valve, cause, delta) < floor_fraction:
        return (f"steady-state flow effect below {floor_fraction:.1%}, within the model's "
                "accuracy")
    return ""


def _oe_alarm(e_T, model, begin: int, dt: float):
    """Alarm of the output-error CUSUM (detection time = the CUSUM's alarm)."""
    if model is None:
        return None
    hit = cusum(e_T, model, begin)
    if hit is None:
        return None
    i = hit[0]
    peak = float(np.nanmax(np.abs(e_T[i:] - model.center)))
    return Alarm(index=i, time_s=i * dt, threshold=model.min_shift, peak=peak,
                 rule="output_error", window_s=0.0, alarm_index=i, unit="K", onset_index=hit[1])


def _earliest(*alarms):
    alarms = [a for a in alarms if a is not None]
    return min(alarms, key=lambda a: a.alarm_index) if alarms else None


def _initial_state(valve, pc, Ft, dt):
    """Observer start: travel from the median reconstructed flow of the first second."""
    k = max(1, int(round(1.0 / dt)))
    f = Ft[:k]
    f = f[np.isfinite(f)]
    if f.size:
        return (float(np.median(f)) / flow_gain(valve), 0.0)
    return (float(steady_travel(pc[0], valve)), 0.0)
