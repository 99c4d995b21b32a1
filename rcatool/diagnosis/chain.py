"""One valve's per-sample detection chain, resumable over chunks.

For each sample the compiled kernel :func:`rcatool.diagnosis.kernels.valve_chunk`
gives the detection observer's state and flow (eq. 14 of Zhang et al. 2017),
the flow residual ``e = F~ - F_matched`` [m^3/s], the output-error residual
``e_T`` [K] of the open-loop replay and the replay's inlet sensitivity ``s``
[K/K]. :class:`ValveChain` then takes the slow drift out of the residuals
(:mod:`rcatool.signal.drift`):

* ``e``: a level tracker (running median of 1-s block means over the drift
  window), or a local-linear-trend tracker when an inlet temperature is not
  logged (it follows a wander without lag);
* ``e_T``: a level or trend tracker, or the inlet tracker ``e_T - d s`` with
  ``d = forecast(e_T) / forecast(s)``: an unlogged inlet off by ``d`` [K] adds
  ``d s`` to ``e_T``, and ``s`` steps with the flow at every command move.

The chain holds the valve's *current* model: the nominal valve plus the
changes of its confirmed fault episodes (``dev``, per cause); after a change
it restarts from the observer's state at the restart sample. Every state
lives in arrays, so any chunking of the record gives the same numbers.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from rcatool.diagnosis import kernels as K
from rcatool.diagnosis.observers import design_observer
from rcatool.model.actuator import (characteristic_args, flow_gain, flow_travel, steady_travel,
                                    substeps, travel_flow)
from rcatool.model.friction import friction_args, initially_stuck
from rcatool.model.faults import CAUSE_IDS, changed_valve
from rcatool.model.plant import ProcessParams, ValveParams
from rcatool.signal import derivative
from rcatool.signal.drift import InletTracker, new_trend_state, tracker_tau, trend_chunk

__all__ = ["ValveChain", "DriftModes", "resolve_drift_modes", "CHAIN_KEYS", "initial_travel",
           "tracker_geometry", "tracker_step_response"]

#: Per-sample outputs of a chain: flow residual e [m^3/s], drift-tracked e_T and raw e_T
#: [K], e_T as the move test judges it [K] (ValveChain.move_residual_tracked), observer
#: state X and flow Fh, inlet sensitivity s [K/K].
CHAIN_KEYS = ("e", "eT", "eTr", "eTm", "X", "Fh", "s")


@dataclasses.dataclass(frozen=True)
class DriftModes:
    """How the chain tracks slow drift: ``flow`` (``level``/``trend``) for e, ``temperature``
    (``level``/``trend``/``inlet``) for e_T, and the resolved setting's name."""

    flow: str
    temperature: str
    name: str


def resolve_drift_modes(model: str, inlets_logged: bool) -> DriftModes:
    """The trackers a ``drift_model`` setting stands for (see DiagnoseSettings.drift_model)."""
    if model == "auto":
        model = "level" if inlets_logged else "inlet"
    if model == "level":
        return DriftModes("level", "level", "level")
    if model == "trend":
        return DriftModes("trend", "trend", "trend")
    return DriftModes("trend", "inlet", "inlet")


def initial_travel(valve: ValveParams, pc: np.ndarray, F: np.ndarray, dt: float) -> tuple:
    """Observer start (X, X'): travel from the median reconstructed flow of the first second
    through the inverse of the valve's characteristic (:func:`flow_travel`; linear
    ``F / (Cv sqrt(dP/sg))``), else the steady travel of the first command."""
    k = max(1, int(round(1.0 / dt)))
    f = F[:k]
    f = f[np.isfinite(f)]
    if f.size:
        X_full, code, R = characteristic_args(valve)
        return (float(flow_travel(float(np.median(f)), flow_gain(valve), X_full, code, R)), 0.0)
    return (float(steady_travel(pc[0], valve)), 0.0)


def tracker_geometry(dt: float, drift_window_s: float) -> tuple[int, int, float]:
    """(samples per 1-s block, blocks in the drift window, tracker time constant [s]) of the
    drift trackers at sample period ``dt`` [s]."""
    block_n = max(1, int(round(1.0 / dt)))
    return (block_n, max(1, int(round(drift_window_s / (block_n * dt)))),
            tracker_tau(drift_window_s, dt))


def tracker_step_response(kind: str, dt: float, drift_window_s: float) -> np.ndarray:
    """What a fresh drift tracker of ``kind`` (``level``, or ``trend``/``inlet``: the inlet
    tracker's ``d s`` is the trend of e_T at constant ``s``) leaves of a unit step in its
    input, per sample from the step on, run until it has absorbed it (the trend trackers
    within 5 ``tau``; the level tracker's running median once half its window has passed)."""
    block_n, nb, tau_s = tracker_geometry(dt, drift_window_s)
    warm = (nb + 1) * block_n
    n = max(int(math.ceil(5.0 * tau_s / dt)), (nb + 1) * block_n)
    x = np.concatenate([np.zeros(warm), np.ones(n)])
    out = np.empty_like(x)
    if kind == "level":
        meta = np.zeros(4)
        meta[K.D_LEVEL] = np.nan
        K.drift_chunk(x, out, np.zeros(block_n), np.zeros(nb), np.zeros(nb), meta, block_n, nb)
    else:
        trend_chunk(x, out, block_n, new_trend_state(block_n * dt, tau_s))
    return out[warm:]


class ValveChain:
    """The per-sample chain of valve ``j`` (0 process, 1 utility); see the module doc.

    Parameters
    ----------
    j : int
    valve : ValveParams
        The nominal valve.
    process : ProcessParams
    dt : float
        Sample period [s].
    estimator : dict
        The own fluid's derivative-estimator model (``model``, ``q``, ``r``).
    kernel_step_s : float
        Integration step of the per-sample replays [s].
    speedup : float
        Observer speed-up (:func:`rcatool.diagnosis.observers.design_observer`).
    drift : DriftModes
    warm_n : int
        Samples after a restart that the drift trackers do not see (the replay's
        start-up transient would seed them with a slope that is not there).
    drift_window_s : float
        Memory of the drift trackers [s].
    ramp : bool
        The replays' commands go in a straight line between samples
        (:func:`rcatool.model.replay.command_ramps`).
    """

    def __init__(self, j: int, valve: ValveParams, process: ProcessParams, dt: float,
                 estimator: dict, kernel_step_s: float, speedup: float, drift: DriftModes,
                 warm_n: int, drift_window_s: float, ramp: bool = False):
        self.j = j
        self.nominal = valve
        self.name = valve.name
        self.process = process
        self.own, self.other = ("Tp", "Tu") if j == 0 else ("Tu", "Tp")
        self.cmd = valve.command_column
        self.dt = dt
        self.speedup = speedup
        self.drift = drift
        self.warm_n = warm_n
        self.est = estimator
        self.nsub = substeps(dt, kernel_step_s)
        self.ramp = ramp
        self.drift_window_s = drift_window_s
        self.block_n, self.nb, self.tau_s = tracker_geometry(dt, drift_window_s)
        self.dev = {c: 0.0 for c in CAUSE_IDS}
        self.P = np.zeros(K.P_SIZE)
        self.S = np.zeros(K.S_SIZE)
        self.set_model()
        self._set_filter()
        self._reset_drift()

    # model ------------------------------------------------------------------------
    @property
    def model(self) -> ValveParams:
        """The valve as the chain now models it (nominal plus the confirmed changes)."""
        return self.model_for(self.dev)

    def model_for(self, dev: dict) -> ValveParams:
        """The nominal valve with the parameter changes ``dev`` (the leak is a command offset,
        :attr:`pc_offset`, not a valve parameter; a spring fault keeps the nominal full
        travel of the characteristic, ``x_full``; stiction moves Fs with Fc,
        :func:`rcatool.model.friction.with_stiction`)."""
        v = self.nominal
        for cause in CAUSE_IDS:
            v, _ = changed_valve(v, cause, dev[cause])
        return v

    def offset_for(self, dev: dict) -> float:
        """Command offset [Pa] the actuator adds with the changes ``dev``: the valve's own
        (``ValveParams.pc_offset``) plus a pneumatic leak's."""
        return self.nominal.pc_offset + dev["pneumatic_leak"]

    @property
    def pc_offset(self) -> float:
        """Command offset of the current model [Pa] (:meth:`offset_for` its changes)."""
        return self.offset_for(self.dev)

    def set_model(self) -> None:
        """Load the current model into the kernel's parameter vector."""
        m = self.model
        # the observer's output gain is the characteristic's slope at the steady travel of
        # the nominal command with the model's offset (its leak included)
        d = design_observer(m, self.dt, speedup=self.speedup,
                            X_op=float(steady_travel(m.pc_nominal + self.pc_offset, m)))
        proc = self.process
        P = self.P
        P[K.P_M], P[K.P_MU], P[K.P_K], P[K.P_AA] = m.m, m.mu, m.k, m.Aa
        P[K.P_C0], P[K.P_PCOFF] = flow_gain(m), self.pc_offset
        P[K.P_XFULL], P[K.P_CODE], P[K.P_R] = characteristic_args(m)
        P[K.P_FC], P[K.P_FS], P[K.P_VEPS] = friction_args(m)
        P[K.P_AD:K.P_AD + 4] = np.asarray(d.Ad, dtype=float).ravel()
        P[K.P_BD:K.P_BD + 2] = np.asarray(d.Bd, dtype=float).ravel()
        P[K.P_L:K.P_L + 2] = np.asarray(d.L, dtype=float).ravel()
        P[K.P_V] = proc.Vp if self.j == 0 else proc.Vu
        P[K.P_AHX] = proc.a if self.j == 0 else proc.b
        P[K.P_TAU], P[K.P_DT], P[K.P_NSUB] = proc.sensor_tau, self.dt, self.nsub
        P[K.P_RAMP] = 1.0 if self.ramp else 0.0

    def _set_filter(self) -> None:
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

    def step_response(self, residual: str) -> np.ndarray:
        """What this chain's drift tracker of ``residual`` (``flow``: e, ``temperature``:
        e_T) leaves of a unit step in its input (:func:`tracker_step_response`)."""
        kind = self.drift.flow if residual == "flow" else self.drift.temperature
        return tracker_step_response(kind, self.dt, self.drift_window_s)

    # state ------------------------------------------------------------------------
    def _reset_drift(self) -> None:
        self.trend = [new_trend_state(self.block_n * self.dt, self.tau_s) for _ in range(2)]
        self.inlet = InletTracker(self.block_n, self.dt, self.tau_s)
        self.DB = np.zeros((2, self.block_n))
        self.DR = np.zeros((2, self.nb))
        self.DS = np.zeros((2, self.nb))
        self.DM = np.zeros((2, 4))
        self.DM[:, K.D_LEVEL] = np.nan
        self.skip = self.warm_n

    def restart(self, x, T: float, kf) -> None:
        """Restart the chain: observer and open-loop valve state ``x`` = (X, X'), fluid
        temperature ``T`` [degC], matched Kalman state ``kf`` (3,); fresh drift trackers."""
        S = self.S
        S[:] = 0.0
        S[K.S_X1], S[K.S_X2] = x
        S[K.S_OX1], S[K.S_OX2] = x
        S[K.S_MT] = S[K.S_OT] = T
        S[K.S_MS] = S[K.S_OS] = kf[0]
        S[K.S_KF:K.S_KF + 3] = kf
        S[K.S_OSTUCK] = 1.0 if initially_stuck(self.nominal, x[1]) else 0.0
        P = self.P
        g = travel_flow(float(x[0]), P[K.P_C0], P[K.P_XFULL], int(P[K.P_CODE]), P[K.P_R]) / P[K.P_V]
        s0 = g / (g + self.P[K.P_AHX]) if g + self.P[K.P_AHX] > 0 else 0.0
        S[K.S_SENS] = S[K.S_SENSM] = s0
        S[K.S_HAVE] = 0.0
        self._reset_drift()

    @property
    def move_residual_tracked(self) -> bool:
        """Whether ``eTm``, the residual the move test reads, is the drift-tracked e_T (the
        inlet and level trackers) rather than the raw one (the trend tracker; the move test
        then removes a local level before each move: MoveTest.tracked)."""
        return self.drift.temperature != "trend"

    # per chunk --------------------------------------------------------------------
    def run(self, A: dict, lo: int, hi: int) -> None:
        """Run rows [lo, hi) of the arrays ``A`` (history rows; this valve's outputs are the
        keys ``CHAIN_KEYS`` suffixed ``:<valve>``)."""
        nm = self.name

        def out(key):
            return A[f"{key}:{nm}"][lo:hi]

        e, eTr, s = out("e"), out("eTr"), out("s")
        K.valve_chunk(self.P, self.S, A[self.cmd][lo:hi], A["F" + self.own[1] + "_c"][lo:hi],
                      A[self.own][lo:hi], A["To:" + nm][lo:hi], A[self.other + "_c"][lo:hi],
                      A["Tin:" + nm][lo:hi], e, eTr, out("X"), out("Fh"), s)
        k = min(self.skip, hi - lo)
        self.skip -= k
        if k:
            e_in, eT_in, s_in = e.copy(), eTr.copy(), s.copy()
            e_in[:k] = eT_in[:k] = s_in[:k] = np.nan
        else:
            e_in, eT_in, s_in = e, eTr, s
        eT, eTm = out("eT"), out("eTm")
        if self.drift.flow == "trend":
            trend_chunk(e_in, e, self.block_n, self.trend[0])
        else:
            K.drift_chunk(e_in, e, self.DB[0], self.DR[0], self.DS[0], self.DM[0],
                          self.block_n, self.nb)
        if self.drift.temperature == "inlet":
            self.inlet.chunk(eT_in, s_in, out=eT)
        elif self.drift.temperature == "trend":
            trend_chunk(eT_in, eT, self.block_n, self.trend[1])
        else:
            K.drift_chunk(eT_in, eT, self.DB[1], self.DR[1], self.DS[1], self.DM[1],
                          self.block_n, self.nb)
        eTm[:] = eT if self.move_residual_tracked else eT_in
