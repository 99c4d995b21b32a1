"""Independent reference solutions of the plant model, for tests.

Nothing here imports the simulator's kernels: the equations of the model notes
(``/work/shared/docs/model.md`` §1-3) are written out again and integrated with
:func:`scipy.integrate.solve_ivp` at tight tolerances, so that a test comparing
:func:`rcatool.model.simulate.simulate` against :func:`reference_solution` checks the
simulator's discretisation (ZOH valve steps, RK4 process steps, fault timing)
against a converged solution of the same continuous-time equations.

The only things taken from the package are the plain parameter containers
(:class:`rcatool.model.plant.Plant`, :class:`rcatool.model.simulate.FaultSpec`), read
attribute by attribute.

Conventions (the simulator's documented ones, model notes / ``simulate`` docs):

* command sample ``pc[n]`` is held constant over ``[t_n, t_n + dt)`` (ZOH);
* a fault with onset ``t0`` and change ``c`` adds ``c * frac(t)`` to its
  parameter (mu, dP, pc or k), ``frac = 0`` for ``t < t0``, then 1 (abrupt) or
  ``min(1, (t - t0) / ramp_s)`` (ramp);
* the logged flow at ``t_n`` uses the parameters at ``t_n`` (an abrupt
  ``pressure_drop`` shows in the flow sample at ``t_n = t0``);
* initial state: steady state at the first command with the faults active at
  ``t <= 0``.

The integration is piecewise: it restarts at every command change and at every
fault onset / ramp end, so the right-hand side is smooth on each piece and the
solver never steps across a discontinuity.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

__all__ = ["ReferenceSolution", "reference_solution", "max_temperature_error", "fault_offsets",
           "CAUSE_PARAMETER"]

#: cause id -> the valve parameter it changes (model notes §3).
CAUSE_PARAMETER = {"stem_friction": "mu", "pressure_drop": "dP",
                   "pneumatic_leak": "pc", "spring_stiffness": "k"}


@dataclass
class ReferenceSolution:
    """Reference trajectories at the log's sample instants.

    Attributes
    ----------
    time : ndarray
        Sample times [s].
    Tp, Tu : ndarray
        Fluid temperatures [degC].
    X1, X2 : ndarray
        Stem travels of the process and utility valves [model units].
    Fp, Fu : ndarray
        Flows [m^3/s] (parameters at the sample instant).
    nfev : int
        Total right-hand-side evaluations (for information).
    """

    time: np.ndarray
    Tp: np.ndarray
    Tu: np.ndarray
    X1: np.ndarray
    X2: np.ndarray
    Fp: np.ndarray
    Fu: np.ndarray
    nfev: int = 0


def fault_offsets(faults, valve_name: str, t: float, *, right: bool = True) -> dict[str, float]:
    """Additive parameter changes {mu, dP, pc, k} of one valve at time ``t``.

    ``right=True`` treats an abrupt onset at exactly ``t`` as active (the value on
    ``[t0, ...)``); ``right=False`` gives the value just before ``t``.
    """
    off = {"mu": 0.0, "dP": 0.0, "pc": 0.0, "k": 0.0}
    for f in faults:
        if f.valve != valve_name:
            continue
        if (t < f.t0) if right else (t <= f.t0):
            continue
        frac = 1.0 if f.ramp_s == 0 else min(1.0, (t - f.t0) / f.ramp_s)
        off[CAUSE_PARAMETER[f.cause]] += f.change * frac
    return off


def _gain(v, ddP: float) -> float:
    """Flow gain Cv sqrt((dP + ddP)/sg) [m^3/s], 0 when the pressure drop is <= 0."""
    dP = v.dP + ddP
    return v.Cv * math.sqrt(dP / v.sg) if dP > 0 else 0.0


def reference_solution(plant, faults, commands, dt: float, *, rtol: float = 1e-11,
                       atol: float = 1e-12, method: str = "LSODA") -> ReferenceSolution:
    """Solve valves (eq. 12) + process (eq. 11) with ``solve_ivp``, piecewise.

    Parameters
    ----------
    plant : rcatool.model.plant.Plant
        Its ``process`` constants and two ``valves`` (ideal sensors assumed:
        ``sensor_tau`` must be 0; inlet temperatures are the plant constants).
    faults : sequence of FaultSpec-like
        Objects with ``valve``, ``cause``, ``t0``, ``change``, ``ramp_s``.
    commands : ndarray (n, 2)
        Sampled commands pc1, pc2 [Pa] (e.g. the simulated log's), held (ZOH).
    dt : float
        Sample period [s]; sample ``i`` is at ``i * dt``.
    rtol, atol, method
        Passed to ``solve_ivp`` ("Radau", "LSODA" or "BDF": the valves are stiff).

    Returns
    -------
    ReferenceSolution
    """
    proc = plant.process
    if proc.sensor_tau != 0:
        raise ValueError("reference_solution models ideal sensors only (sensor_tau = 0)")
    commands = np.asarray(commands, dtype=float)
    n = commands.shape[0]
    t_s = np.arange(n) * dt
    t_end = t_s[-1]
    valves = plant.valves
    a = proc.hA / (proc.rho_p * proc.cp_p * proc.Vp)
    b = proc.hA / (proc.rho_u * proc.cp_u * proc.Vu)
    Vp, Vu, Tpi, Tui = proc.Vp, proc.Vu, proc.Tpi, proc.Tui

    # --- initial steady state (faults active at t <= 0)
    y0 = np.zeros(6)
    F0 = []
    for j, v in enumerate(valves):
        off = fault_offsets(faults, v.name, 0.0)
        X = v.Aa * (commands[0, j] + off["pc"]) / (v.k + off["k"])
        y0[2 * j] = X
        F0.append(_gain(v, off["dP"]) * X)
    al, be = F0[0] / Vp, F0[1] / Vu
    M = np.array([[-(al + a), a], [b, -(be + b)]])
    y0[4:6] = np.linalg.solve(M, [-al * Tpi, -be * Tui])

    # --- breakpoints: command changes, fault onsets and ramp ends
    brk = {0.0, float(t_end)}
    change = np.any(commands[1:] != commands[:-1], axis=1)
    brk.update(float(t) for t in t_s[1:][change])
    for f in faults:
        for tb in (f.t0, f.t0 + f.ramp_s):
            if 0.0 < tb < t_end:
                brk.add(float(tb))
    brk = sorted(brk)

    Y = np.empty((n, 6))
    nfev = 0
    y = y0
    for ta, tb in zip(brk[:-1], brk[1:]):
        # command held on the piece: the sample at or before ta
        idx = min(n - 1, int(math.floor(ta / dt + 1e-9)))
        tmid = 0.5 * (ta + tb)
        # every parameter is affine in t on the piece: p(t) = p0 + p1 (t - tmid)
        # (abrupt faults and finished ramps give p1 = 0; a running ramp its slope)
        par0, par1 = [], []
        for j, v in enumerate(valves):
            off = fault_offsets(faults, v.name, tmid)
            slope = {"mu": 0.0, "dP": 0.0, "pc": 0.0, "k": 0.0}
            for f in faults:
                if f.valve == v.name and f.ramp_s > 0 and f.t0 < tmid < f.t0 + f.ramp_s:
                    slope[CAUSE_PARAMETER[f.cause]] += f.change / f.ramp_s
            par0.append((v.Aa * (commands[idx, j] + off["pc"]) / v.m, (v.k + off["k"]) / v.m,
                         (v.mu + off["mu"]) / v.m, v.dP + off["dP"]))
            par1.append((v.Aa * slope["pc"] / v.m, slope["k"] / v.m, slope["mu"] / v.m,
                         slope["dP"]))
        cvs = [v.Cv / math.sqrt(v.sg) for v in valves]

        def coeffs(t, _p0=par0, _p1=par1, _tm=tmid, _cvs=cvs):
            tau = t - _tm
            out = []
            for j in range(2):
                f0, w0, c0, dP0 = _p0[j]
                f1, w1, c1, dP1 = _p1[j]
                dP = dP0 + dP1 * tau
                out.append((f0 + f1 * tau, w0 + w1 * tau, c0 + c1 * tau,
                            _cvs[j] * math.sqrt(dP) if dP > 0 else 0.0))
            return out

        def rhs(t, y):
            (u1, w1, c1, g1), (u2, w2, c2, g2) = coeffs(t)
            X1, V1, X2, V2, Tp, Tu = y
            return np.array([
                V1, u1 - w1 * X1 - c1 * V1,
                V2, u2 - w2 * X2 - c2 * V2,
                g1 * X1 / Vp * (Tpi - Tp) + a * (Tu - Tp),
                g2 * X2 / Vu * (Tui - Tu) + b * (Tp - Tu)])

        def jac(t, y):
            (u1, w1, c1, g1), (u2, w2, c2, g2) = coeffs(t)
            X1, V1, X2, V2, Tp, Tu = y
            return np.array([
                [0.0, 1.0, 0.0, 0.0, 0.0, 0.0],
                [-w1, -c1, 0.0, 0.0, 0.0, 0.0],
                [0.0, 0.0, 0.0, 1.0, 0.0, 0.0],
                [0.0, 0.0, -w2, -c2, 0.0, 0.0],
                [g1 / Vp * (Tpi - Tp), 0.0, 0.0, 0.0, -g1 * X1 / Vp - a, a],
                [0.0, 0.0, g2 / Vu * (Tui - Tu), 0.0, b, -g2 * X2 / Vu - b]])

        sel = np.nonzero((t_s >= ta - 1e-9) & (t_s < tb - 1e-9))[0]
        t_eval = np.append(t_s[sel], tb)
        t_eval[0] = max(t_eval[0], ta)  # guard rounding at the piece start
        kw = {"jac": jac} if method in ("Radau", "BDF", "LSODA") else {}
        sol = solve_ivp(rhs, (ta, tb), y, method=method, t_eval=t_eval, rtol=rtol, atol=atol,
                        **kw)
        if not sol.success:  # pragma: no cover - would be a test-setup problem
            raise RuntimeError(f"reference solve_ivp failed on [{ta}, {tb}]: {sol.message}")
        nfev += sol.nfev
        Y[sel] = sol.y[:, :-1].T
        y = sol.y[:, -1]
    Y[-1] = y

    Fp = np.empty(n)
    Fu = np.empty(n)
    for i, t in enumerate(t_s):
        Fp[i] = _gain(valves[0], fault_offsets(faults, valves[0].name, t)["dP"]) * Y[i, 0]
        Fu[i] = _gain(valves[1], fault_offsets(faults, valves[1].name, t)["dP"]) * Y[i, 2]
    return ReferenceSolution(time=t_s, Tp=Y[:, 4], Tu=Y[:, 5], X1=Y[:, 0], X2=Y[:, 2],
                             Fp=Fp, Fu=Fu, nfev=nfev)


def max_temperature_error(log, ref: ReferenceSolution) -> float:
    """Largest |Tp - Tp_ref|, |Tu - Tu_ref| [degC] of a log frame (columns Tp, Tu) vs a reference."""
    return float(max(np.max(np.abs(np.asarray(log["Tp"], dtype=float) - ref.Tp)),
                     np.max(np.abs(np.asarray(log["Tu"], dtype=float) - ref.Tu))))
