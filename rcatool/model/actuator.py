"""Actuator subsystem: the pneumatic control valve and its exact discretisation.

Model (Zhang et al. 2017, eq. 12; Bartys et al. 2006; model notes §2)::

    m X'' + mu X' + k X = Aa (pc + dpc)          stem travel X [model units]
    F = Cv sqrt((dP + ddP) / sg) X               flow [m^3/s], linear characteristic

Valve characteristic (model notes §7): with the full travel ``X_full = Aa pc_max / k``
(nominal k) and the travel fraction ``x = clip(X / X_full, 0, 1)``::

    F = Cv sqrt((dP + ddP) / sg) X_full f(x)
    linear: f = x      equal_percentage: f = R^(x - 1)      quick_opening: f = sqrt(x)

so ``Cv sqrt(dP/sg) X_full`` is the full-open flow of every characteristic (f(1) = 1)
and ``Cv`` is the coefficient of the linear valve with the same full-open flow; only
for the linear valve is ``Cv sqrt(dP/sg)`` also the flow per unit travel everywhere.
The linear case is computed as the paper's ``Cv sqrt(dP/sg) X``, without the clip
(:func:`travel_flow`, the numba-callable scalar form, defined in
:mod:`rcatool.model.characteristic` so that :mod:`rcatool.model.plant` can use it
without an import cycle, and re-exported here with its inverse :func:`flow_travel`;
:func:`valve_flow` is the array form for a valve, :func:`valve_flow_slope` the local gain
dF/dX, :func:`valve_travel` the inverse, :func:`characteristic_args` the scalars every
kernel takes). Dry stem friction is in :mod:`rcatool.model.friction`.

State ``x = [X, X']``, input ``pc`` [Pa]. The valve is stiff (poles -4.08 and
-745.9 1/s at nominal), so it is never integrated with an explicit scheme at the
log rate: it is discretised exactly under a zero-order hold (the command is held
constant between samples), ``Ad = exp(A h)``, ``Bd = A^-1 (Ad - I) B``.

Faults enter as additive parameter changes (model notes §3): ``dmu`` [N s/m],
``dk`` [N/m], ``dpc`` [Pa], ``ddP`` [Pa].
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from rcatool.jit import njit
from rcatool.model.characteristic import (CHAR_EQUAL_PERCENTAGE, CHAR_LINEAR, CHAR_QUICK_OPENING,
                                          flow_travel, travel_flow, travel_flow_slope)
from rcatool.model.plant import CHARACTERISTICS, ValveParams

__all__ = [
    "valve_state_space", "zoh_expm", "zoh_closed_form", "stem_step", "steady_travel", "valve_flow",
    "simulate_valve", "flow_gain", "valve_poles", "characteristic_code", "travel_flow",
    "travel_flow_slope", "valve_flow_slope", "relative_gain", "CHAR_LINEAR",
    "CHAR_EQUAL_PERCENTAGE", "CHAR_QUICK_OPENING", "flow_travel", "characteristic_args",
    "valve_travel", "substeps", "command_between", "MOVE_FRACTION", "command_moved",
]


def substeps(dt: float, step_s: float) -> int:
    """Integration sub-steps per sample period ``dt`` [s] for sub-steps of at most
    ``step_s`` [s]: ``nsub = ceil(dt / step_s)``, so the sub-step ``dt / nsub`` lies in
    (step_s / 2, step_s] at every sample period at or above ``step_s`` (the command is held
    over each sub-step, :func:`command_between`, and the valve's ~0.25 s dynamics are
    integrated on this grid, whatever the log's sampling; the linear part is exact (ZOH),
    so only the frozen friction and the RK4 temperature step depend on the sub-step's
    size)."""
    return max(1, int(math.ceil(dt / step_s - 1e-9)))


@njit(cache=True, inline="always")
def command_between(u0, u1, w):
    """The command [Pa] a sub-step holds at fraction ``w`` of a sample period (its
    midpoint) when the command goes in a straight line from ``u0`` to ``u1`` over the
    period (:func:`rcatool.model.replay.command_ramps`); ``u1 = u0``: held, exactly."""
    return u0 + w * (u1 - u0)


#: A command change larger than this fraction of the valve's nominal command is a move
#: (below it, a recorded command's quantisation and a controller's dither).
MOVE_FRACTION = 1e-3


def command_moved(pc: np.ndarray, valve: ValveParams) -> bool:
    """Whether the command ``pc`` [Pa] moved over a window: its range (NaN samples left
    out) exceeds MOVE_FRACTION of the valve's nominal command."""
    pc = np.asarray(pc)
    pc = pc[np.isfinite(pc)]
    return bool(pc.size and np.ptp(pc) > MOVE_FRACTION * abs(valve.pc_nominal))




def valve_state_space(valve: ValveParams, *, dmu: float = 0.0, dk: float = 0.0,
                      ddP: float = 0.0):
    """Continuous-time state space of eq. 12: ``x' = A x + B pc``, ``F = C x``.

    Returns
    -------
    A : ndarray (2, 2)
        ``[[0, 1], [-(k+dk)/m, -(mu+dmu)/m]]`` [1/s^2, 1/s].
    B : ndarray (2, 1)
        ``[[0], [Aa/m]]`` [m^2/kg].
    C : ndarray (1, 2)
        ``[[Cv sqrt((dP+ddP)/sg), 0]]`` [m^3/s per unit travel].
    """
    k = valve.k + dk
    mu = valve.mu + dmu
    A = np.array([[0.0, 1.0], [-k / valve.m, -mu / valve.m]])
    B = np.array([[0.0], [valve.Aa / valve.m]])
    C = np.array([[flow_gain(valve, ddP), 0.0]])
    return A, B, C


def flow_gain(valve: ValveParams, ddP: float = 0.0) -> float:
    """Flow per unit travel ``Cv sqrt((dP + ddP)/sg)`` [m^3/s] (eq. 12).

    A pressure drop falling to or below zero gives zero flow gain.
    """
    dP = valve.dP + ddP
    return valve.Cv * math.sqrt(dP / valve.sg) if dP > 0 else 0.0


def valve_poles(valve: ValveParams, *, dmu: float = 0.0, dk: float = 0.0) -> np.ndarray:
    """Eigenvalues of A, the roots of ``m s^2 + mu s + k`` [1/s], sorted slowest first."""
    A, _, _ = valve_state_space(valve, dmu=dmu, dk=dk)
    ev = np.linalg.eigvals(A)
    return ev[np.argsort(-ev.real)]


def zoh_expm(A: np.ndarray, B: np.ndarray, h: float):
    """Zero-order-hold discretisation by the augmented matrix exponential (reference).

    ``exp([[A, B], [0, 0]] h) = [[Ad, Bd], [0, I]]`` (Van Loan 1978).

    Returns
    -------
    Ad, Bd : ndarray
    """
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    E = scipy.linalg.expm(M * h)
    return E[:n, :n], E[:n, n:]


@njit(cache=True)
def zoh_closed_form(m, mu, k, Aa, h):
    """Exact ZOH discretisation of ``m X'' + mu X' + k X = Aa u`` over a step h [s].

    Closed form of ``Ad = exp(A h)`` for the companion matrix
    ``A = [[0, 1], [-w2, -c]]``, ``w2 = k/m``, ``c = mu/m``: with ``s = -c/2`` and
    ``d = c^2/4 - w2``, ``exp(A h) = e^{s h} [phi0 I + phi1 (A - s I)]`` where
    ``phi0 = cosh(q h)``, ``phi1 = sinh(q h)/q`` (``q = sqrt(d)``, real poles),
    ``cos``/``sin`` for complex poles and ``1``, ``h`` for a double pole (used
    when ``q h < 1e-8``; ``sinh`` rather than a difference of exponentials for
    ``q h <= 1``, so that no precision is lost near a double pole); then
    ``Bd = A^-1 (Ad - I) B`` with ``B = [0, Aa/m]`` (requires k > 0).
    Exponentials are combined so that no term overflows for stiff, long steps.

    Returns
    -------
    (a11, a12, a21, a22, b1, b2) : floats
        Ad and Bd entries.
    """
    w2 = k / m
    c = mu / m
    s = -0.5 * c
    d = 0.25 * c * c - w2
    q = math.sqrt(abs(d))
    x = q * h
    if x < 1e-8:
        # (near-)double pole: cosh(x), cos(x) = 1 and sinh(x)/x, sin(x)/x = 1 to
        # within x^2/2 < 1e-16
        es = math.exp(s * h)
        p0 = es
        p1 = es * h
    elif d > 0.0 and x > 1.0:
        # well-separated real poles over a long step: combine the exponents so
        # that e^{sh} (-> 0) times cosh(qh) (-> inf) cannot overflow
        e1 = math.exp((s + q) * h)
        e2 = math.exp((s - q) * h)
        p0 = 0.5 * (e1 + e2)          # e^{sh} cosh(qh)
        p1 = 0.5 * (e1 - e2) / q      # e^{sh} sinh(qh)/q
    elif d > 0.0:
        # real poles, qh <= 1: sinh avoids the cancellation of (e1 - e2) / q
        es = math.exp(s * h)
        p0 = es * math.cosh(x)
        p1 = es * math.sinh(x) / q
    else:
        es = math.exp(s * h)
        p0 = es * math.cos(x)
        p1 = es * math.sin(x) / q
    # Ad = p0 I + p1 (A - s I)
    a11 = p0 + p1 * (0.0 - s)
    a12 = p1
    a21 = p1 * (-w2)
    a22 = p0 + p1 * (-c - s)
    # Bd = A^-1 (Ad - I) B, A^-1 = [[-c/w2, -1/w2], [1, 0]], B = [0, g]
    g = Aa / m
    b1 = (-c / w2) * (a12 * g) + (-1.0 / w2) * ((a22 - 1.0) * g)
    b2 = a12 * g
    return a11, a12, a21, a22, b1, b2


@njit(cache=True)
def stem_step(m, mu, k, Aa, h):
    """The coefficients a dry-friction step of length h [s] needs
    (:func:`rcatool.model.friction.karnopp_substep`): the ZOH ones of
    :func:`zoh_closed_form` followed by ``m`` [kg], ``mu`` [N s/m] and ``h``, with which a
    stop inside the step is located exactly."""
    a11, a12, a21, a22, b1, b2 = zoh_closed_form(m, mu, k, Aa, h)
    return a11, a12, a21, a22, b1, b2, m, mu, h


def steady_travel(pc, valve: ValveParams, *, dk: float = 0.0, dpc: float = 0.0):
    """Steady-state travel ``X = Aa (pc + dpc) / (k + dk)`` [model units] (eq. 12, X'' = X' = 0).

    ``pc`` is the command the actuator acts on: the logged command plus the valve's
    ``pc_offset``, which the callers add (as for every ``pc`` of this module).
    """
    return valve.Aa * (np.asarray(pc, dtype=float) + dpc) / (valve.k + dk)


def characteristic_code(valve: ValveParams) -> int:
    """The kernel code of ``valve.characteristic``: 0 linear, 1 equal percentage, 2 quick opening."""
    return CHARACTERISTICS.index(valve.characteristic)


def characteristic_args(valve: ValveParams) -> tuple[float, int, float]:
    """``(X_full, code, R)``: the characteristic's scalars as every kernel takes them after
    the flow gain (``travel_flow(X, g, X_full, code, R)``, model notes §7): the full travel
    ``valve.travel_full`` [model units] (the nominal spring's, also on a model whose k a
    spring fault changed: :attr:`~rcatool.model.plant.ValveParams.x_full`), the kernel code
    (:func:`characteristic_code`) and the rangeability [-]."""
    return float(valve.travel_full), characteristic_code(valve), float(valve.rangeability)


@njit(cache=True)
def _flow_array(X, g, X_full, code, R, slope):
    out = np.empty(X.shape[0])
    for i in range(X.shape[0]):
        out[i] = (travel_flow_slope(X[i], g, X_full, code, R) if slope
                  else travel_flow(X[i], g, X_full, code, R))
    return out


def valve_flow(X, valve: ValveParams, *, ddP: float = 0.0):
    """Flow through the valve [m^3/s] at travel ``X`` [model units] (eq. 12, model notes §7).

    Linear characteristic: ``F = Cv sqrt((dP+ddP)/sg) X``, as the paper; otherwise
    :func:`travel_flow` element by element (the same arithmetic as the kernels).
    """
    if valve.characteristic == "linear":
        return flow_gain(valve, ddP) * np.asarray(X, dtype=float)
    Xa = np.asarray(X, dtype=float)
    out = _flow_array(np.ascontiguousarray(Xa.ravel()), flow_gain(valve, ddP), valve.travel_full,
                      characteristic_code(valve), float(valve.rangeability), False)
    return out.reshape(Xa.shape) if Xa.ndim else float(out[0])


def valve_flow_slope(X, valve: ValveParams, *, ddP: float = 0.0):
    """Local flow gain ``dF/dX`` [m^3/s per unit travel] at travel ``X`` (:func:`travel_flow_slope`)."""
    Xa = np.asarray(X, dtype=float)
    out = _flow_array(np.ascontiguousarray(Xa.ravel()), flow_gain(valve, ddP), valve.travel_full,
                      characteristic_code(valve), float(valve.rangeability), True)
    return out.reshape(Xa.shape) if Xa.ndim else float(out[0])


def valve_travel(F, valve: ValveParams, *, ddP: float = 0.0) -> float:
    """Travel [model units] at which the valve passes the flow ``F`` [m^3/s] (scalar): the
    characteristic inverted (:func:`flow_travel`; linear ``F / (Cv sqrt((dP+ddP)/sg))``)."""
    X_full, code, R = characteristic_args(valve)
    return float(flow_travel(float(F), flow_gain(valve, ddP), X_full, code, R))


def relative_gain(valve: ValveParams, X: float | None = None) -> float:
    """Relative gain ``(dF/F) / (dX/X) = x f'(x) / f(x)`` [-] of the characteristic at travel
    ``X`` [model units] (default the nominal travel), i.e. the local gain relative to a linear
    valve passing the same flow at the same travel (model notes §7).

    Linear 1; equal percentage ``x ln R`` (``0.5 ln R`` = 1.96 at x = 0.5 for R = 50);
    quick opening 0.5; 0 where the travel fraction is clipped at 0 or 1 (nonlinear only).
    """
    X = valve.travel_nominal if X is None else float(X)
    F = float(valve_flow(X, valve))
    if F == 0.0:
        return 0.0
    return float(valve_flow_slope(X, valve)) * X / F


def simulate_valve(pc, dt: float, valve: ValveParams, *, x0=None, dmu: float = 0.0,
                   dk: float = 0.0, dpc: float = 0.0, ddP: float = 0.0):
    """Exact response of one valve to a sampled command held between samples (ZOH).

    ``x[n+1] = Ad x[n] + Bd (pc[n] + dpc)``, ``F[n]`` from ``X[n]`` through the valve's
    characteristic (:func:`valve_flow`), with constant parameters. The command sample
    ``pc[n]`` acts over ``[t_n, t_n + dt)``. Viscous friction only: the valve's dry
    friction, if any, is ignored here (:func:`rcatool.model.friction.simulate_valve_friction`
    integrates it).

    Parameters
    ----------
    pc : array_like
        Command [Pa], one per sample.
    dt : float
        Sample period [s].
    valve : ValveParams
    x0 : (float, float), optional
        Initial ``[X, X']``; default the steady state of ``pc[0]`` under the
        given parameters.
    dmu, dk, dpc, ddP : float
        Additive parameter changes (fault) [N s/m, N/m, Pa, Pa].

    Returns
    -------
    X, F : ndarray
        Travel [model units] and flow [m^3/s] at the sample instants.
    """
    pc = np.asarray(pc, dtype=float)
    a11, a12, a21, a22, b1, b2 = zoh_closed_form(valve.m, valve.mu + dmu, valve.k + dk,
                                                 valve.Aa, dt)
    if x0 is None:
        x0 = (float(steady_travel(pc[0], valve, dk=dk, dpc=dpc)), 0.0)
    X = _lti_travel(pc + dpc, a11, a12, a21, a22, b1, b2, float(x0[0]), float(x0[1]))
    return X, valve_flow(X, valve, ddP=ddP)


@njit(cache=True)
def _lti_travel(u, a11, a12, a21, a22, b1, b2, x1, x2):
    n = u.shape[0]
    out = np.empty(n)
    for i in range(n):
        out[i] = x1
        y1 = a11 * x1 + a12 * x2 + b1 * u[i]
        x2 = a21 * x1 + a22 * x2 + b2 * u[i]
        x1 = y1
    return out
