"""Observer banks on the reconstructed flows (Zhang et al. 2017, eqs. 6-10, 14, 15).

Both banks run on one valve at a time, in discrete time at the log period
``dt`` with the valve model discretised exactly (zero-order hold, the command
held between samples; :func:`rcatool.model.actuator.zoh_closed_form`).

Detection observer (eqs. 6, 7, 14), per valve::

    x^[n+1] = Ad x^[n] + Bd pc[n] + L (F~[n] - C x^[n]),    F^[n] = C x^[n]
    r[n]    = |F~[n] - F^[n]|

with ``F^ = f_c(x^_1)`` the flow through the valve's characteristic (model notes §7:
``travel_flow(X, Cv sqrt(dP/sg), X_full, code, R)``; ``Cv sqrt(dP/sg) X`` for the
paper's linear valve) and, for the design, its linearisation ``C = [dF/dX, 0]`` at the
operating point (``travel_flow_slope``; ``[Cv sqrt(dP/sg), 0]`` for the linear valve).
The observer stays frictionless on a valve with dry friction (a detector; its alarms are
judged by the decision rule's replays, which model it). The gain L places the observer's error
dynamics ``H = Ad - L C`` at ``exp(-lambda dt)``: the fast valve pole is kept and
the slow one is moved from -4.08 1/s to ``-speedup * 4.08`` 1/s (default
``speedup = 2``). This is the paper's noise/sensitivity trade-off made explicit:
a larger gain forgets a wrong initial state faster and follows noise more, but
also *absorbs* a persistent fault: a constant flow bias leaves a residual of
``residual_dc_fraction`` (about 0.60 at the default, 10 Hz) of its size, where a pure
simulator (L = 0) would leave all of it. Samples where F~ is missing are
predicted without correction.

RCA observer banks (eqs. 8, 9, 10, 15), per valve one adaptive observer per
cause i, holding the other parameters at nominal and adapting the change
``v_i`` of the cause's parameter (mu, dP, pc, k or Fc) from the detection time on.
Departure from the paper, and why: eq. 8's update ``v_i' = 2 gamma e^T P_i g_ai``
needs the error e to be the full state error, but only the flow (a scalar
output) is known; with a scalar output error that law is only a descent
direction under a strict-positive-real condition the valve does not meet for
every cause (for dP the cause is not even in the state equation). We use the
adaptive observer of Q. Zhang (2002, IEEE TAC 47(3)), whose update replaces
``P_i g_ai`` by the output sensitivity ``psi = C Y + D`` of a regressor filter
``Y[n+1] = H_i Y[n] + Phi_i[n] - L D[n]`` (``Phi_i = A^-1 (Ad - I) g_ai(x^)``
the exact one-step effect of the cause, ``D`` the output-equation effect), in
normalised-gradient form::

    v^[n+1] = v^[n] + gamma psi e / (delta + psi^2)
    x^[n+1] = Ad(v^) x^[n] + Bd(v^) (pc + v^_pc) + L e + Y[n+1] (v^[n+1] - v^[n])

Stiction's observer adapts a Coulomb force ``-v s(X')`` on the stem, with the sign
smoothed, ``s = tanh(X' / v_s)`` and ``v_s = STICTION_SMOOTH_REL X_full`` [model units/s]:
the Karnopp stuck phase (model notes §7) has no gradient to adapt along, and a hard sign
frozen over a sample would chatter at rest; the smooth force acts like a leak
``-v s / Aa`` that follows the stem's direction, so ``Phi`` is the leak's times ``-s / Aa``.

With a nonlinear characteristic C is its local slope at the current state x^_1 (the
output equation linearised along the trajectory) and ``D = dF/d(dP) = F^ / (2 (dP +
v))`` (the flow gain scales as sqrt(dP) for every characteristic).

``H_i = Ad - L C`` is Schur (the discrete Hurwitz), and P_i from the Lyapunov
equation ``H_c^T P_i + P_i H_c = -Q_i`` of its continuous-time equivalent is
computed as the stability certificate (:class:`ObserverDesign`). ``gamma``
(dimensionless, 0 < gamma < 2) is the fraction of the output error corrected
per sample. The observer's own model uses the adapted parameter exactly, so
large changes (friction x3) are tracked without linearisation error.

Isolation rule (matched observer, model notes §4; Fragkoulis et al. 2011): the
observer whose hypothesis matches the fault can track F~, so its residual
``s_i = |F~ - F^_i|`` returns below the threshold while the others stay above.
The paper's §4.2.2 prose states it the other way round in one sentence; the
adaptive-estimation theory it cites is the matched-observer-converges rule.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from rcatool.jit import njit
from rcatool.model.actuator import (characteristic_args, flow_gain, steady_travel, travel_flow,
                                    travel_flow_slope, valve_flow_slope, valve_state_space,
                                    zoh_closed_form)
from rcatool.model.faults import CAUSE_IDS, change_bounds
from rcatool.model.plant import ValveParams

#: Velocity scale of the stiction observer's smoothed Coulomb sign, per full travel [1/s]
#: (module doc): 1 % of the travel per second, well below a command step's stem speed.
STICTION_SMOOTH_REL = 1e-2

__all__ = [
    "ObserverDesign", "design_observer", "run_detection_observer", "RcaBank", "run_rca_bank",
    "DEFAULT_SPEEDUP", "DEFAULT_GAMMA",
]

#: Slow observer pole = DEFAULT_SPEEDUP x the valve's slow pole.
DEFAULT_SPEEDUP = 2.0
#: Default adaptation gain of the RCA observers (fraction of the error per sample).
DEFAULT_GAMMA = 0.05
#: A nonlinear characteristic's observer is designed at a travel at least this fraction of
#: the full travel away from its end stops (where its slope is 0 or infinite).
DESIGN_TRAVEL_MARGIN = 0.02


@dataclass(frozen=True)
class ObserverDesign:
    """Discrete observer design for one valve at one sample period.

    Attributes
    ----------
    dt : float
        Sample period [s].
    Ad, Bd : ndarray
        Exact ZOH valve model (2x2, 2) at nominal parameters.
    c0 : float
        Nominal flow gain Cv sqrt(dP/sg) [m^3/s per unit travel] (the ``g`` of the
        characteristic's ``F = g X_full f(X / X_full)``).
    slope : float
        Local flow gain dF/dX at the design travel [m^3/s per unit travel] (the C of the
        design; ``c0`` for a linear valve).
    characteristic : (float, int, float)
        ``(X_full, code, R)`` of the valve's characteristic (:func:`characteristic_args`).
    L : ndarray (2,)
        Output-injection gain [travel units per m^3/s].
    poles : ndarray (2,)
        Eigenvalues of H = Ad - L C (inside the unit circle).
    poles_ct : ndarray (2,)
        The same as continuous-time rates ln(z)/dt [1/s].
    P, Q : ndarray (2, 2)
        Lyapunov pair of the continuous-time error dynamics H_c (H_c^T P + P H_c = -Q).
    residual_dc_fraction : float
        Fraction of a constant flow bias that remains in the residual at steady state.
    """

    dt: float
    Ad: np.ndarray
    Bd: np.ndarray
    c0: float
    L: np.ndarray
    poles: np.ndarray
    poles_ct: np.ndarray
    P: np.ndarray
    Q: np.ndarray
    residual_dc_fraction: float
    valve: ValveParams
    slope: float = 0.0
    characteristic: tuple = (1.0, 0, 50.0)


def design_observer(valve: ValveParams, dt: float, *, speedup: float = DEFAULT_SPEEDUP,
                    X_op: float | None = None) -> ObserverDesign:
    """Pole-placement design of the detection (and RCA) observer gain for one valve.

    The output matrix is ``C = [dF/dX, 0]``, the characteristic's local slope at the
    travel ``X_op`` [model units] (default the steady travel at the nominal command,
    ``valve.travel_nominal``; model notes §7), ``[Cv sqrt(dP/sg), 0]`` for a linear valve.

    The valve's continuous poles p1 (slow), p2 (fast) become ``speedup*p1`` and
    ``p2``; their discrete images ``exp(p dt)`` are placed by Ackermann's formula
    ``L = phi(Ad) O^-1 [0, 1]^T`` with the observability matrix ``O = [C; C Ad]``
    and ``phi`` the desired characteristic polynomial (Ogata, Discrete-Time
    Control Systems, 2nd ed., §6-5). The Lyapunov pair is computed for the
    continuous-time error matrix ``H_c = A - K C`` with the same poles
    (``scipy.linalg.solve_continuous_lyapunov``, Q = I scaled to the states).
    """
    A, B, _ = valve_state_space(valve)
    c0 = flow_gain(valve)
    X_op = valve.travel_nominal if X_op is None else float(X_op)
    if valve.characteristic == "linear":
        slope = c0
    else:
        # at (or beyond) an end stop the slope is 0 or infinite: design just inside it
        X_full = valve.travel_full
        X_op = min(max(X_op, DESIGN_TRAVEL_MARGIN * X_full), (1.0 - DESIGN_TRAVEL_MARGIN) * X_full)
        slope = float(valve_flow_slope(X_op, valve))
    Cm = np.array([[slope, 0.0]])
    a11, a12, a21, a22, b1, b2 = zoh_closed_form(valve.m, valve.mu, valve.k, valve.Aa, dt)
    Ad = np.array([[a11, a12], [a21, a22]])
    Bd = np.array([b1, b2])
    ev = np.linalg.eigvals(A)
    ev = ev[np.argsort(-ev.real)]
    target_ct = np.array([speedup * ev[0].real, ev[1].real])
    target = np.exp(target_ct * dt)
    C = np.array([[slope, 0.0]])
    O = np.vstack([C, C @ Ad])
    phi = Ad @ Ad - (target[0] + target[1]) * Ad + target[0] * target[1] * np.eye(2)
    L = (phi @ np.linalg.solve(O, np.array([0.0, 1.0]))).ravel()
    H = Ad - np.outer(L, C.ravel())
    poles = np.linalg.eigvals(H)
    # continuous-time twin for the Lyapunov certificate
    Oc = np.vstack([Cm, Cm @ A])
    phic = A @ A - (target_ct[0] + target_ct[1]) * A + target_ct[0] * target_ct[1] * np.eye(2)
    K = (phic @ np.linalg.solve(Oc, np.array([0.0, 1.0]))).ravel()
    Hc = A - np.outer(K, Cm.ravel())
    scale = np.diag([1.0, 1.0 / abs(ev[1].real)])
    Q = scale @ scale
    P = scipy.linalg.solve_continuous_lyapunov(Hc.T, -Q)
    # DC residual of a constant output bias b: e = b (1 - C (I - H)^-1 L)
    dc = float(1.0 - (C @ np.linalg.solve(np.eye(2) - H, L)).item())
    with np.errstate(divide="ignore"):   # a deadbeat (zero) pole is -inf 1/s in continuous time
        poles_ct = np.log(poles.astype(complex)).real / dt
    return ObserverDesign(dt=dt, Ad=Ad, Bd=Bd, c0=c0, L=L, poles=poles, poles_ct=poles_ct,
                          P=P, Q=Q, residual_dc_fraction=dc, valve=valve, slope=slope,
                          characteristic=characteristic_args(valve))


@njit(cache=True)
def _detection_kernel(Ad, Bd, c0, X_full, code, R, L, pc, Ft, x1, x2):
    """eq. 14 with the output through the characteristic (``travel_flow``; module doc)."""
    n = pc.shape[0]
    Fh = np.empty(n)
    X = np.empty((n, 2))
    for i in range(n):
        y = travel_flow(x1, c0, X_full, code, R)
        Fh[i] = y
        X[i, 0] = x1
        X[i, 1] = x2
        e = Ft[i] - y
        if not np.isfinite(e):
            e = 0.0
        n1 = Ad[0, 0] * x1 + Ad[0, 1] * x2 + Bd[0] * pc[i] + L[0] * e
        n2 = Ad[1, 0] * x1 + Ad[1, 1] * x2 + Bd[1] * pc[i] + L[1] * e
        x1 = n1
        x2 = n2
    return Fh, X, x1, x2


def run_detection_observer(design: ObserverDesign, pc: np.ndarray, F_tilde: np.ndarray,
                           x0=None):
    """Run the detection observer (eq. 14) over a record.

    Parameters
    ----------
    design : ObserverDesign
    pc : ndarray
        Commands [Pa], held over each sample period.
    F_tilde : ndarray
        Reconstructed flow [m^3/s]; NaN where unavailable (prediction only).
    x0 : (float, float), optional
        Initial state [X, X']; default the nominal steady state of ``pc[0]``.

    Returns
    -------
    F_hat : ndarray
        Observer flow [m^3/s]. The residual is ``F_tilde - F_hat``.
    X_hat : ndarray (n, 2)
        Observer state [X, X'] [model units, 1/s] at each sample.
    state : (float, float)
        Final state, to continue on the next chunk.
    """
    pc = np.ascontiguousarray(pc, dtype=float)
    Ft = np.ascontiguousarray(F_tilde, dtype=float)
    if x0 is None:
        x0 = (float(steady_travel(pc[0], design.valve)), 0.0)
    X_full, code, R = design.characteristic
    Fh, X, s1, s2 = _detection_kernel(design.Ad, design.Bd, design.c0, X_full, code, R,
                                      design.L, pc, Ft, float(x0[0]), float(x0[1]))
    return Fh, X, (s1, s2)


@dataclass(frozen=True)
class RcaBank:
    """Outputs of one valve's RCA bank, one row per cause (catalog order).

    Attributes
    ----------
    causes : tuple of str
    start : int
        First sample the bank ran on (t >= t_f); earlier entries are NaN.
    F_hat : ndarray (5, n)
        Each hypothesis' flow [m^3/s].
    v_hat : ndarray (5, n)
        Each hypothesis' adapted parameter change [N s/m, Pa, Pa, N/m, N].
    """

    causes: tuple[str, ...]
    start: int
    F_hat: np.ndarray
    v_hat: np.ndarray

    def residual(self, F_tilde: np.ndarray) -> np.ndarray:
        """RCA residuals ``s_i = |F~ - F^_i|`` (eq. 10) [m^3/s], shape (5, n)."""
        return np.abs(F_tilde[None, :] - self.F_hat)


@njit(cache=True)
def _rca_step_kernel(cause, m, mu0, k0, Aa, c0, dP0, X_full, code, R, dt, L, pc, Ft, x1, x2,
                     gamma, delta, vmin, vmax):
    """Adaptive observer of one cause (see module doc); returns F^_i, v^_i and the state.

    The output is the flow through the characteristic ``travel_flow(x1, c, X_full, code,
    R)`` and the regressor filter's C its local slope at x1 (linear: ``c x1`` and ``c``)."""
    n = pc.shape[0]
    Fh = np.empty(n)
    vh = np.empty(n)
    v = 0.0
    u1 = 0.0
    u2 = 0.0
    mu = mu0
    kk = k0
    a11, a12, a21, a22, b1, b2 = zoh_closed_form(m, mu, kk, Aa, dt)
    last_mu = mu
    last_k = kk
    for i in range(n):
        if cause == 0:
            mu = mu0 + v
        elif cause == 3:
            kk = k0 + v
        if mu != last_mu or kk != last_k:
            a11, a12, a21, a22, b1, b2 = zoh_closed_form(m, mu, kk, Aa, dt)
            last_mu = mu
            last_k = kk
        c = c0
        D = 0.0
        if cause == 1:
            ratio = 1.0 + v / dP0
            if ratio < 1e-6:
                ratio = 1e-6
            c = c0 * math.sqrt(ratio)
            D = travel_flow(x1, c0, X_full, code, R) / (2.0 * dP0 * math.sqrt(ratio))
        y = travel_flow(x1, c, X_full, code, R)
        cs = travel_flow_slope(x1, c, X_full, code, R)
        Fh[i] = y
        vh[i] = v
        e = Ft[i] - y
        valid = np.isfinite(e)
        if not valid:
            e = 0.0
        # exact one-step effect of the cause: Phi = A^-1 (Ad - I) g(x, u)
        g2 = 0.0
        sgn = 0.0
        if cause == 0:
            g2 = -x2 / m
        elif cause == 2:
            g2 = Aa / m
        elif cause == 3:
            g2 = -x1 / m
        elif cause == 4:
            sgn = math.tanh(x2 / (STICTION_SMOOTH_REL * X_full))
            g2 = -sgn / m
        w2 = kk / m
        cc = mu / m
        # A^-1 = [[-cc/w2, -1/w2], [1, 0]]; (Ad - I) [0, g2] = [a12 g2, (a22 - 1) g2]
        p1 = (-cc / w2) * (a12 * g2) + (-1.0 / w2) * ((a22 - 1.0) * g2)
        p2 = a12 * g2
        # regressor filter with H = Ad - L C (C = [dF/dX, 0] at x1; [c, 0] for a linear valve)
        h11 = a11 - L[0] * cs
        h21 = a21 - L[1] * cs
        n1 = h11 * u1 + a12 * u2 + p1 - L[0] * D
        n2 = h21 * u1 + a22 * u2 + p2 - L[1] * D
        psi = cs * u1 + D
        dv = 0.0
        if valid:
            dv = gamma * psi * e / (delta + psi * psi)
            if v + dv > vmax:
                dv = vmax - v
            elif v + dv < vmin:
                dv = vmin - v
        u = pc[i] + (v if cause == 2 else 0.0) - (v * sgn / Aa if cause == 4 else 0.0)
        nx1 = a11 * x1 + a12 * x2 + b1 * u + L[0] * e + n1 * dv
        nx2 = a21 * x1 + a22 * x2 + b2 * u + L[1] * e + n2 * dv
        x1 = nx1
        x2 = nx2
        u1 = n1
        u2 = n2
        v += dv
    return Fh, vh, x1, x2


def run_rca_bank(design: ObserverDesign, pc: np.ndarray, F_tilde: np.ndarray, start: int,
                 x_start=None, *, gamma: float = DEFAULT_GAMMA) -> RcaBank:
    """Run the five adaptive RCA observers of one valve from sample ``start`` on (eq. 15).

    Parameters
    ----------
    design : ObserverDesign
        Gains (H_i = Ad - L C for every cause).
    pc, F_tilde : ndarray
        Commands [Pa] and reconstructed flow [m^3/s] (NaN = unavailable).
    start : int
        Index of t_f, the detection time (or any start).
    x_start : (float, float), optional
        Valve state at ``start`` (e.g. the detection observer's); default the
        nominal steady state of ``pc[start]``.
    gamma : float
        Adaptation gain, 0 < gamma < 2 (normalised gradient).

    Returns
    -------
    RcaBank
    """
    valve = design.valve
    pc = np.ascontiguousarray(pc, dtype=float)
    Ft = np.ascontiguousarray(F_tilde, dtype=float)
    n = pc.shape[0]
    if not 0 < gamma < 2:
        raise ValueError(f"gamma = {gamma}: must lie in (0, 2)")
    if x_start is None:
        x_start = (float(steady_travel(pc[start], valve)), 0.0)
    Fh = np.full((len(CAUSE_IDS), n), np.nan)
    vh = np.full((len(CAUSE_IDS), n), np.nan)
    bounds = change_bounds(valve)
    X_full, code, R = design.characteristic
    F0 = travel_flow(valve.travel_nominal, design.c0, X_full, code, R)
    for idx, cid in enumerate(CAUSE_IDS):
        lo, hi, nominal = bounds[cid]
        delta = (1e-2 * F0 / nominal) ** 2  # regulariser: sensitivity of 1 % of F0 per 100 %
        f, v, _, _ = _rca_step_kernel(idx, valve.m, valve.mu, valve.k, valve.Aa, design.c0,
                                      valve.dP, X_full, code, R, design.dt, design.L, pc[start:],
                                      Ft[start:], float(x_start[0]), float(x_start[1]), gamma,
                                      delta, lo, hi)
        Fh[idx, start:] = f
        vh[idx, start:] = v
    return RcaBank(causes=CAUSE_IDS, start=start, F_hat=Fh, v_hat=vh)
