"""Actuator subsystem: the pneumatic control valve and its exact discretisation.

Model (Zhang et al. 2017, eq. 12; Bartys et al. 2006; model notes §2)::

    m X'' + mu X' + k X = Aa (pc + dpc)          stem travel X [model units]
    F = Cv sqrt((dP + ddP) / sg) X               flow [m^3/s], linear characteristic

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
from rcatool.model.plant import ValveParams

__all__ = [
    "valve_state_space", "zoh_expm", "zoh_closed_form", "steady_travel", "valve_flow",
    "simulate_valve", "flow_gain", "valve_poles",
]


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


def steady_travel(pc, valve: ValveParams, *, dk: float = 0.0, dpc: float = 0.0):
    """Steady-state travel ``X = Aa (pc + dpc) / (k + dk)`` [model units] (eq. 12, X'' = X' = 0).

    ``pc`` is the command the actuator acts on: the logged command plus the valve's
    ``pc_offset``, which the callers add (as for every ``pc`` of this module).
    """
    return valve.Aa * (np.asarray(pc, dtype=float) + dpc) / (valve.k + dk)


def valve_flow(X, valve: ValveParams, *, ddP: float = 0.0):
    """Flow through the valve ``F = Cv sqrt((dP+ddP)/sg) X`` [m^3/s] (eq. 12, linear f(X) = X)."""
    return flow_gain(valve, ddP) * np.asarray(X, dtype=float)


def simulate_valve(pc, dt: float, valve: ValveParams, *, x0=None, dmu: float = 0.0,
                   dk: float = 0.0, dpc: float = 0.0, ddP: float = 0.0):
    """Exact response of one valve to a sampled command held between samples (ZOH).

    ``x[n+1] = Ad x[n] + Bd (pc[n] + dpc)``, ``F[n] = C x[n]`` with constant
    parameters. The command sample ``pc[n]`` acts over ``[t_n, t_n + dt)``.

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
