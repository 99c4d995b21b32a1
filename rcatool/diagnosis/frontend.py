"""Front end: smooth and differentiate Tp, Tu, invert the sensor lag, reconstruct the flows.

Two forms of the same steps:

* :class:`CausalFront` runs over a record chunk by chunk with the Kalman
  filters' state carried (the detectors' input): causal estimate of each
  temperature and its rate (:func:`rcatool.signal.derivative.kalman_filter`),
  sensor inverse (:func:`rcatool.model.process.sensor_inverse`), and the flows
  by the process inverse (eq. 11 inverted, model.md sec. 1), with the
  conditioning guard.
* :func:`smoothed_front` over a stretch held in memory: the estimator tuned
  on it (:func:`rcatool.signal.derivative.estimate`: model chosen by
  likelihood, RTS smoother) and the smoothed and causal estimates. It tunes
  the estimator on the baseline and draws a short record's figures; it never
  decides a verdict on its own.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rcatool.diagnosis import kernels as K
from rcatool.model.plant import Plant
from rcatool.model.process import reconstruct_flows, sensor_inverse
from rcatool.signal import derivative

__all__ = ["CausalFront", "SmoothedFront", "smoothed_front", "smooth_record", "FLOW_BOUND",
           "flow_bound"]

#: Reconstructed flows above this multiple of the nominal flow are implausible (but see
#: :func:`flow_bound`).
FLOW_BOUND = 20.0


def flow_bound(valve) -> float:
    """Largest plausible reconstructed flow of a valve [m^3/s]: FLOW_BOUND times its nominal
    flow, and at least twice its full-open flow ``Cv sqrt(dP/sg) X_full`` (model notes §7:
    ``f(1) = 1`` for every characteristic; an equal-percentage valve at its nominal travel
    passes only ``R^(x - 1)`` of it, 1/7 at x = 0.5 for R = 50)."""
    return max(FLOW_BOUND * valve.flow_nominal, 2.0 * valve.flow_gain * valve.travel_full)


@dataclass
class SmoothedFront:
    """Front-end arrays of a stretch in memory (NaN outside usable segments).

    ``arrays``: fluid temperatures (sensor lag inverted) ``Tp``, ``Tu`` [degC], rates
    ``dTp``, ``dTu`` [K/s], smoothed readings ``Tpm``, ``Tum`` and their rates
    ``dTpm``, ``dTum``, flows ``Fp``, ``Fu`` [m^3/s]; ``*_c`` the causal versions.
    ``ok`` (2, n) where the reconstruction is conditioned; ``estimator`` per
    segment, per fluid, the tuned model (``model``, ``q``, ``r``, ``loglik``).
    """

    arrays: dict
    ok: np.ndarray
    estimator: list


def _causal(y, dt, model, q, r):
    """Forward-filter (causal) value, rate and acceleration with fixed q, r."""
    xf = derivative.kalman_filter(y, dt, model, q, r).x_filt
    return xf[:, 0], xf[:, 1], (xf[:, 2] if xf.shape[1] > 2 else None)


def smoothed_front(log, plant: Plant, settings, segs, r_fixed: dict | None = None) -> SmoothedFront:
    """Tune the estimator on each segment of ``log`` and return the smoothed and causal
    front-end arrays (see :class:`SmoothedFront`).

    ``r_fixed`` maps "Tp"/"Tu" to a measurement-noise variance [K^2] to use
    instead of the estimator's own (the baseline's model residual level).
    """
    s = settings
    n = len(log)
    proc = plant.process
    model = s.estimator_model
    if proc.sensor_tau > 0 and model == "auto":
        model = "ca"  # the sensor inverse needs the second derivative
    keys = ("Tp", "Tu", "dTp", "dTu", "Tpm", "Tum", "dTpm", "dTum", "Tp_c", "Tu_c", "dTp_c",
            "dTu_c", "Fp", "Fu", "Fp_c", "Fu_c")
    arr = {k: np.full(n, np.nan) for k in keys}
    ok = np.zeros((2, n), dtype=bool)
    info = []
    tin = {k: (log.signals[k] if k in log.signals else None) for k in ("Tpi", "Tui")}
    fmax = tuple(flow_bound(v) for v in plant.valves)
    for a, b in segs:
        seg_info = {}
        for name in ("Tp", "Tu"):
            r = (r_fixed or {}).get(name)
            y = log.signals[name][a:b]
            est = derivative.estimate(y, log.dt, model=model, q=s.estimator_q,
                                      r=s.estimator_r if r is None else r,
                                      min_bandwidth=s.estimator_min_bandwidth)
            cv, cr, ca = _causal(y, log.dt, est.model, est.q, est.r)
            T, dT = sensor_inverse(est.value, est.rate, est.accel, proc.sensor_tau)
            Tc, dTc = sensor_inverse(cv, cr, ca, proc.sensor_tau)
            arr[name][a:b], arr["d" + name][a:b] = T, dT
            arr[name + "m"][a:b], arr["d" + name + "m"][a:b] = est.value, est.rate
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
    return SmoothedFront(arrays=arr, ok=ok, estimator=info)


class CausalFront:
    """The causal front end over a record, chunk by chunk (module doc).

    ``estimator`` maps "Tp"/"Tu" to the tuned model (``model``, ``q``, ``r``).
    Each segment's filters start from a prior fitted to its first samples only,
    so the numbers do not depend on how the record is chunked.
    """

    def __init__(self, plant: Plant, estimator: dict, dt: float, min_drive_K: float):
        self.plant = plant
        self.est = estimator
        self.dt = dt
        self.min_drive = min_drive_K
        self.state: dict = {}

    def piece(self, piece: dict, new_segment: bool) -> dict:
        """Causal estimates and flows of one piece of a segment (dict of column arrays).

        Returns ``Tp_c``, ``Tu_c`` (lag inverted) [degC], ``dTp_c``, ``dTu_c`` [K/s],
        the filters' states ``Tp_kf0..2``, ``Tu_kf0..2`` (reading, rate,
        acceleration), ``Fp_c``, ``Fu_c`` [m^3/s] and the inlet temperatures
        ``Tin:process``, ``Tin:utility`` [degC] (logged, else the plant's).
        """
        proc = self.plant.process
        out = {}
        for name in ("Tp", "Tu"):
            e = self.est[name]
            st = None if new_segment else self.state.get(name)
            y = piece[name]
            if st is None:
                x0, P0 = derivative.default_initial_state(y[:10], self.dt, e["model"], e["r"])
                res = derivative.kalman_filter(y, self.dt, e["model"], e["q"], e["r"],
                                               x0=x0, P0=P0)
            else:
                res = derivative.kalman_filter(y, self.dt, e["model"], e["q"], e["r"],
                                               x0=st[0], P0=st[1], n_updates0=st[2])
            self.state[name] = (res.x_next, res.P_next, res.n_updates)
            xf = res.x_filt
            acc = xf[:, 2] if xf.shape[1] > 2 else np.zeros(len(y))
            T, dT = sensor_inverse(xf[:, 0], xf[:, 1], acc, proc.sensor_tau)
            out[name + "_c"], out["d" + name + "_c"] = T, dT
            out[name + "_kf0"], out[name + "_kf1"], out[name + "_kf2"] = xf[:, 0], xf[:, 1], acc
        fmax = tuple(flow_bound(v) for v in self.plant.valves)
        n = len(piece["Tp"])
        tin = [piece[k] if k in piece else np.full(n, c) for k, c in (("Tpi", proc.Tpi),
                                                                      ("Tui", proc.Tui))]
        out["Fp_c"], out["Fu_c"] = np.empty(n), np.empty(n)
        K.reconstruct_chunk(out["Tp_c"], out["Tu_c"], out["dTp_c"], out["dTu_c"], tin[0], tin[1],
                            proc.Vp, proc.Vu, proc.a, proc.b, self.min_drive, fmax[0], fmax[1],
                            out["Fp_c"], out["Fu_c"])
        out["Tin:process"], out["Tin:utility"] = tin
        return out


def smooth_record(log, plant: Plant, estimator: dict, min_drive_K: float) -> dict:
    """RTS-smoothed fluid temperatures [degC] and reconstructed flows [m^3/s] of a whole
    record in memory, with the estimator tuned on the baseline (``estimator`` per fluid).

    For a short record's figures only (``Tp``, ``Tu``, ``Fp``, ``Fu``, and ``ok`` (2, n)
    where the reconstruction is conditioned); no verdict uses it.
    """
    n = len(log)
    proc = plant.process
    out = {k: np.full(n, np.nan) for k in ("Tp", "Tu", "dTp", "dTu", "Fp", "Fu")}
    ok = np.zeros((2, n), dtype=bool)
    tin = {k: (log.signals[k] if k in log.signals else None) for k in ("Tpi", "Tui")}
    fmax = tuple(flow_bound(v) for v in plant.valves)
    for a, b in (log.segments or [(0, n)]):
        if b - a < derivative.MIN_SAMPLES:
            continue
        for name in ("Tp", "Tu"):
            e = estimator[name]
            xs, _ = derivative.kalman_smooth(log.signals[name][a:b], log.dt, e["model"], e["q"],
                                             e["r"])
            acc = xs[:, 2] if xs.shape[1] > 2 else None
            out[name][a:b], out["d" + name][a:b] = sensor_inverse(xs[:, 0], xs[:, 1], acc,
                                                                   proc.sensor_tau)
        rec = reconstruct_flows(out["Tp"][a:b], out["Tu"][a:b], out["dTp"][a:b], out["dTu"][a:b],
                                proc, None if tin["Tpi"] is None else tin["Tpi"][a:b],
                                None if tin["Tui"] is None else tin["Tui"][a:b],
                                min_drive=min_drive_K, max_flow=fmax)
        out["Fp"][a:b], out["Fu"][a:b] = rec.Fp, rec.Fu
        ok[0, a:b], ok[1, a:b] = rec.ok_p, rec.ok_u
    out["ok"] = ok
    return out
