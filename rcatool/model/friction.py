"""Dry stem friction of a pneumatic control valve: the Karnopp stick-slip model.

Model notes §7, after Karnopp (1985), *Computer simulation of stick-slip friction
in mechanical dynamic systems*, J. Dyn. Sys. Meas. Control 107(1), and the
stiction literature of control-valve diagnosis (Choudhury, Shah & Thornhill 2008,
*Diagnosis of process nonlinearities and valve stiction*, Springer). On top of the
viscous term ``mu X'`` of eq. 12, the stem has Coulomb friction ``Fc`` and static
friction ``Fs >= Fc`` [N]. With the net actuator force ``F_a = Aa u - k X``
(``u = pc + pc_offset + dpc`` the pressure the diaphragm sees [Pa])::

    m X'' = F_a - mu X' - F_f
    moving    (|X'| >= v_eps):                 F_f = Fc sign(X')
    stuck     (|X'| <  v_eps and |F_a| <= Fs): X' = 0, X held
    breakaway (|X'| <  v_eps and |F_a| >  Fs): F_f = Fc sign(F_a)

Consequences (used by the tests and ``rcatool plant check``): a stem at rest
ignores command changes until ``|F_a|`` exceeds ``Fs``, i.e. a dead band of travel
``2 Fc / k`` (``2 Fc / (Aa pc_max)`` of the full travel ``X_full = Aa pc_max / k``),
and when ``Fs > Fc`` it jumps by about ``(Fs - Fc) / k`` when it breaks away.

Integration (:func:`karnopp_substep`): on the simulator's fine grid ``h``, the linear
part is exact (zero-order hold, :func:`rcatool.model.actuator.zoh_closed_form`) and the
friction force is frozen over each step, so a sliding step is the ZOH response to the
effective command ``u - sign Fc / Aa`` (the Coulomb force is a constant input offset
over the step). A velocity reversal inside a step ends the slip where the velocity
crosses zero, located in closed form (:func:`_rest_point`): the stem sticks there, or,
when the force at rest already exceeds ``Fs`` the other way, breaks away for the rest
of the step. So the result does not depend on the step: the 100-ms sub-steps of the
diagnosis's replays follow a controller's reversals as the simulator's 2-ms ones do
(sticking where the step left the stem instead made a 50-ms replay of a closed-loop
utility valve act as if its dead band were 9 % wider, a 100-ms one 14 %). ``Fs = 0`` (hence ``Fc = 0``) takes
the plain linear ZOH step, bit for bit the frictionless valve of eq. 12.

Velocity window ``v_eps`` (:func:`velocity_window`): ``V_EPS_REL * X_full`` [model
units/s], 1e-6 of the full travel per second. Rationale: an overdamped stem sliding
towards its equilibrium never reverses; it sticks when its speed drops below
``v_eps``, at most ``v_eps / |p_slow|`` (p_slow = -4.08 1/s: 2.5e-7 of the full travel,
2.5e-5 %) short of where the frictionless slide would end, far below any dead band
of interest (0.01 % and up) and below what a flow measurement resolves; yet it is
some 1e7 times the velocity round-off of a ZOH step (~1e-16 X / h = 3e-13 model
units/s at X = 5.7, h = 2 ms). Slower commanded motion (a command ramp below
``v_eps k / Aa`` [Pa/s], about 2 Pa/s on the pilot) proceeds by micro stick-slip whose
steps are of the size of one sub-step's force increment.

State layout, carried across calls so that a record can be simulated in chunks:
``state = [X, X', stuck]`` ([model units], [model units/s], 0.0 or 1.0).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from rcatool.jit import njit
from rcatool.model.actuator import (command_between, stem_step, substeps, valve_flow,
                                    zoh_closed_form)
from rcatool.model.plant import ValveParams

__all__ = [
    "V_EPS_REL", "velocity_window", "dead_band_percent", "coulomb_from_dead_band",
    "stick_slip_jump_percent", "faulty_friction", "friction_ratio", "with_dead_band", "karnopp_substep",
    "friction_travel", "simulate_valve_friction", "has_dry_friction", "friction_args",
    "initially_stuck", "DEAD_BAND_HEALTHY_PERCENT", "with_stiction",
]

#: Dead band [% of travel] a healthy valve should stay below (ISA-75.25 / EnTech-style
#: specifications ask for < 1 %; model notes §7): a fitted stiction change that leaves the
#: dead band below it is no fault.
DEAD_BAND_HEALTHY_PERCENT = 1.0

#: Karnopp velocity window relative to the full travel [1/s]: v_eps = V_EPS_REL * X_full.
V_EPS_REL = 1e-6


def has_dry_friction(valve: ValveParams) -> bool:
    """True when the valve has dry friction (``static_friction > 0``, hence possibly Fc > 0)."""
    return valve.static_friction > 0.0


def friction_args(valve: ValveParams) -> tuple[float, float, float]:
    """``(Fc, Fs, v_eps)``: the dry-friction scalars :func:`karnopp_substep` takes, Coulomb and
    static friction [N] and the velocity window [model units/s] (:func:`velocity_window`);
    ``Fs = 0`` (and Fc = 0) for a valve without dry friction, which every kernel then steps
    with the plain linear ZOH, bit for bit the paper's valve."""
    return float(valve.coulomb_friction), float(valve.static_friction), velocity_window(valve)


def initially_stuck(valve: ValveParams, V: float) -> bool:
    """Stuck flag of a replay started at stem rate ``V`` [model units/s] (the diagnosis's
    replays start from a travel and rate, not a stuck flag): a valve with dry friction whose
    stem is at rest, ``|V| < v_eps`` (Karnopp's own criterion, module doc), starts stuck;
    otherwise it starts sliding, and the first sub-step decides (friction opposing the
    motion stops a nearly resting stem within a sub-step, which then sticks). The simplest
    honest choice: the rate is all the state a start has."""
    return has_dry_friction(valve) and abs(float(V)) < velocity_window(valve)


def velocity_window(valve: ValveParams) -> float:
    """Karnopp's stick velocity window ``v_eps = V_EPS_REL X_full`` [model units/s] (module doc)."""
    return V_EPS_REL * valve.travel_full


def dead_band_percent(valve: ValveParams, *, dFc: float = 0.0) -> float:
    """Dead band of the valve in % of full travel: ``100 (2 Fc / k) / X_full`` [%].

    ``2 Fc / k`` is the travel a command reversal must cover before the stuck stem
    moves (model notes §7); with ``X_full = Aa pc_max / k`` (nominal k) this is
    ``200 Fc / (Aa pc_max)``. ``dFc`` [N] adds a stiction fault's change (Fc floored at 0).
    """
    Fc = max(0.0, valve.coulomb_friction + dFc)
    return 100.0 * (2.0 * Fc / valve.k) / valve.travel_full


def coulomb_from_dead_band(valve: ValveParams, percent: float) -> float:
    """The Coulomb friction Fc [N] giving a dead band of ``percent`` [% of full travel]
    (inverse of :func:`dead_band_percent`): ``Fc = k X_full percent / 200``."""
    if percent < 0:
        from rcatool.errors import ConfigError
        raise ConfigError(f"dead band = {percent!r} %: must be >= 0")
    return valve.k * valve.travel_full * percent / 200.0


def stick_slip_jump_percent(valve: ValveParams) -> float:
    """Stick-slip jump at breakaway ``(Fs - Fc) / k`` in % of full travel [%] (model notes §7)."""
    return 100.0 * (valve.static_friction - valve.coulomb_friction) / valve.k / valve.travel_full


def friction_ratio(valve: ValveParams) -> float:
    """Fs / Fc of the healthy valve, the ratio a stiction fault keeps [-]; 1 when Fc = 0."""
    Fc = valve.coulomb_friction
    return valve.static_friction / Fc if Fc > 0.0 else 1.0


def with_dead_band(valve: ValveParams, percent: float, ratio: float) -> ValveParams:
    """The valve with a dead band of ``percent`` [% of travel] and ``Fs = ratio Fc``: Fc from
    :func:`coulomb_from_dead_band`, the ratio at least 1 (static friction is never below
    Coulomb friction, model notes §7); the rest unchanged."""
    fc = coulomb_from_dead_band(valve, percent)
    return dataclasses.replace(valve, coulomb_friction=float(fc),
                               static_friction=float(fc * max(ratio, 1.0)))


def with_stiction(valve: ValveParams, dFc: float) -> ValveParams:
    """The valve after a stiction change ``dFc`` [N]: its frictions as
    :func:`faulty_friction` makes them (Fs keeps its ratio to Fc), the rest unchanged."""
    Fc, Fs = faulty_friction(valve.coulomb_friction, valve.static_friction,
                             friction_ratio(valve), float(dFc))
    return dataclasses.replace(valve, coulomb_friction=float(Fc), static_friction=float(Fs))


@njit(cache=True, inline="always")
def faulty_friction(Fc, Fs, ratio, dFc):
    """(Fc', Fs') [N] of a valve with frictions ``Fc``, ``Fs`` after a stiction fault ``dFc`` [N].

    Root cause ``stiction`` (model notes §7): an additive change of Fc with Fs keeping
    its ratio to Fc, ``Fs' = Fs + ratio dFc`` (``ratio = Fs / Fc`` of the healthy valve,
    :func:`friction_ratio`; 1 when the healthy valve has no Coulomb friction, so that a
    frictionless valve acquires ``Fc' = Fs' - Fs = dFc``: pure Coulomb friction on top of
    any static friction it had). A negative change (a repair) floors Fc' at 0 and keeps
    ``Fs' >= Fc'``.
    """
    Fc1 = Fc + dFc
    Fs1 = Fs + ratio * dFc
    if Fc1 < 0.0:
        Fc1 = 0.0
    if Fs1 < Fc1:
        Fs1 = Fc1
    return Fc1, Fs1


@njit(cache=True, inline="always")
def karnopp_substep(X, V, stuck, u, Fc, Fs, k, Aa, A, Ah, v_eps):
    """One step ``h`` of the valve stem with Karnopp dry friction (module doc, model notes §7).

    Parameters
    ----------
    X, V : float
        Travel [model units] and its rate [model units/s] at the start of the step.
    stuck : bool
        Whether the stem is stuck at the start of the step.
    u : float
        Pressure acting on the diaphragm over the step (held) [Pa].
    Fc, Fs : float
        Coulomb and static friction [N]; ``Fs <= 0`` is the frictionless valve.
    k, Aa : float
        Spring stiffness [N/m] (the faulty one, if any) and diaphragm area [m^2].
    A, Ah : arrays (6,)
        :func:`~rcatool.model.actuator.stem_step` coefficients for the step ``h`` and
        :func:`~rcatool.model.actuator.zoh_closed_form` ones for ``h/2`` (the midpoint
        travel, for the RK4 stage of the process).
    v_eps : float
        Stick velocity window [model units/s] (> 0).

    Returns
    -------
    (X1, V1, stuck1, Xmid) : (float, float, bool, float)
        Travel, rate and stuck flag at the end of the step, travel at its midpoint.
    """
    if Fs <= 0.0:
        # the paper's valve: the linear ZOH step, the same arithmetic as without friction
        Xm = Ah[0] * X + Ah[1] * V + Ah[4] * u
        X1 = A[0] * X + A[1] * V + A[4] * u
        V1 = A[2] * X + A[3] * V + A[5] * u
        return X1, V1, False, Xm
    Fa = Aa * u - k * X
    if stuck or abs(V) < v_eps:
        if abs(Fa) <= Fs:
            return X, 0.0, True, X        # stuck: X held, X' = 0
        s = 1.0 if Fa > 0.0 else -1.0     # breakaway: friction Fc sign(F_a)
    else:
        s = 1.0 if V > 0.0 else -1.0      # sliding: friction Fc sign(X')
    ue = u - s * Fc / Aa                  # Coulomb force as a constant input offset
    Xm = Ah[0] * X + Ah[1] * V + Ah[4] * ue
    X1 = A[0] * X + A[1] * V + A[4] * ue
    V1 = A[2] * X + A[3] * V + A[5] * ue
    if s * V1 >= 0.0:
        return X1, V1, False, Xm
    # the velocity reverses inside the step: the slip ends where it crosses zero
    m, mu, h = A[6], A[7], A[8]
    tr, Xr = _rest_point(X, V, Aa * ue / k, m, mu, k, h)
    if tr < 0.0:
        return X1, 0.0, True, Xm          # not located (no real poles): stick at the end
    Xmid = Xm if tr >= 0.5 * h else Xr
    Fr = Aa * u - k * Xr
    if abs(Fr) <= Fs:
        return Xr, 0.0, True, Xmid        # stuck where the slip ended
    # the force at rest exceeds Fs the other way: it breaks away for the rest of the step
    s2 = 1.0 if Fr > 0.0 else -1.0
    ue2 = u - s2 * Fc / Aa
    b11, _, b21, _, c1, c2 = zoh_closed_form(m, mu, k, Aa, h - tr)
    X2 = b11 * Xr + c1 * ue2
    V2 = b21 * Xr + c2 * ue2
    if s2 * V2 < 0.0:
        return X2, 0.0, True, Xmid
    return X2, V2, False, Xmid


@njit(cache=True, inline="always")
def _rest_point(X, V, Xeq, m, mu, k, t_max):
    """(t, X(t)): the first time in (0, t_max] [s] at which a stem sliding from (X, V)
    towards ``Xeq`` under ``m X'' + mu X' + k (X - Xeq) = 0`` has zero velocity, and its
    travel then; t = -1 when there is none or the poles are not real.

    With real poles ``p1 > p2``, ``X(t) = Xeq + c1 e^{p1 t} + c2 e^{p2 t}`` and
    ``X'(t) = 0`` at ``e^{(p1 - p2) t} = -p2 c2 / (p1 c1)``.
    """
    c = mu / m
    d = 0.25 * c * c - k / m
    if d <= 0.0:
        return -1.0, X
    q = math.sqrt(d)
    p1 = -0.5 * c + q
    p2 = -0.5 * c - q
    e0 = X - Xeq
    c1 = (V - p2 * e0) / (p1 - p2)
    c2 = (p1 * e0 - V) / (p1 - p2)
    den = p1 * c1
    if den == 0.0:
        return -1.0, X
    ratio = -p2 * c2 / den
    if ratio <= 1.0:
        return -1.0, X
    t = math.log(ratio) / (p1 - p2)
    if t > t_max:
        return -1.0, X
    return t, Xeq + c1 * math.exp(p1 * t) + c2 * math.exp(p2 * t)


@njit(cache=True)
def friction_travel(u, dt, nsub, m, mu, k, Aa, Fc, Fs, v_eps, state, ramp=False):
    """Travel of one valve with dry friction under a sampled command, chunkable.

    ``u[i]`` [Pa] (the pressure on the diaphragm: logged command + offset + leak) is held
    over ``[t_i, t_i + dt)``, split into ``nsub`` steps ``h = dt / nsub`` [s] of
    :func:`karnopp_substep` with constant parameters ``m`` [kg], ``mu`` [N s/m], ``k``
    [N/m], ``Aa`` [m^2], ``Fc``, ``Fs`` [N], ``v_eps`` [model units/s].

    ``state = [X, X', stuck]`` at the first sample is updated in place to the state one
    sample period after the last one, so that consecutive calls continue one record
    (chunked == one-shot, bit for bit). With ``ramp`` the command goes in a straight line
    from ``u[i]`` to ``u[i + 1]`` over period i (:func:`rcatool.model.replay.command_ramps`;
    each sub-step holds its midpoint value) and the last sample's period, which has no
    end value, is not integrated: ``state`` is left at the last sample.

    Returns
    -------
    (X, stuck) : ndarray (n,), ndarray (n,) of bool
        Travel [model units] and stuck flag at the sample instants (before the step).
    """
    n = u.shape[0]
    h = dt / nsub
    A = np.array(stem_step(m, mu, k, Aa, h))
    Ah = np.array(zoh_closed_form(m, mu, k, Aa, 0.5 * h))
    X = state[0]
    V = state[1]
    st = state[2] != 0.0
    out = np.empty(n)
    stuck = np.empty(n, dtype=np.bool_)
    for i in range(n):
        out[i] = X
        stuck[i] = st
        if ramp and i == n - 1:
            break
        for s in range(nsub):
            us = command_between(u[i], u[i + 1], (s + 0.5) / nsub) if ramp else u[i]
            X, V, st, _xm = karnopp_substep(X, V, st, us, Fc, Fs, k, Aa, A, Ah, v_eps)
    state[0] = X
    state[1] = V
    state[2] = 1.0 if st else 0.0
    return out, stuck


def simulate_valve_friction(pc, dt: float, valve: ValveParams, *, state=None,
                            substep_s: float = 0.002, dmu: float = 0.0, dk: float = 0.0,
                            dpc: float = 0.0, ddP: float = 0.0, dFc: float = 0.0):
    """Response of one valve with its dry friction to a sampled command (ZOH), with flow.

    ``pc`` [Pa] is the command the actuator acts on (logged + ``pc_offset``, as every
    ``pc`` of :mod:`rcatool.model.actuator`), held over each sample period ``dt`` [s],
    integrated on sub-steps of at most ``substep_s`` [s] by :func:`friction_travel`. The
    valve's frictions and characteristic come from ``valve``; ``dmu``, ``dk``, ``dpc``,
    ``ddP`` [N s/m, N/m, Pa, Pa] and ``dFc`` [N] (stiction, :func:`faulty_friction`) are
    constant parameter changes.

    Parameters
    ----------
    state : array (3,), optional
        ``[X, X', stuck]`` at the first sample, updated in place (pass the same array to
        the next call to continue the record); default: stuck at the frictionless steady
        travel ``Aa (pc[0] + dpc) / (k + dk)`` (``|F_a| = 0 <= Fs``).

    Returns
    -------
    X, F, stuck : ndarray
        Travel [model units], flow [m^3/s] (:func:`~rcatool.model.actuator.travel_flow`)
        and stuck flag at the sample instants.
    """
    pc = np.ascontiguousarray(pc, dtype=float)
    k = valve.k + dk
    if state is None:
        state = np.array([valve.Aa * (pc[0] + dpc) / k, 0.0, 1.0])
    nsub = substeps(dt, substep_s)
    Fc, Fs = faulty_friction(valve.coulomb_friction, valve.static_friction,
                             friction_ratio(valve), dFc)
    X, stuck = friction_travel(pc + dpc, float(dt), nsub, valve.m, valve.mu + dmu, k, valve.Aa,
                               Fc, Fs, velocity_window(valve), state)
    return X, valve_flow(X, valve, ddP=ddP), stuck
