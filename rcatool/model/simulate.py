"""Forward simulation of the HEX pilot with injected valve faults (ground truth for tests).

The plant is the cascade valve (eq. 12) -> process (eq. 11) of Zhang et al. 2017
(model notes §1-2). Integration:

* each log interval ``[t_n, t_n + dt)`` is split into ``substeps`` sub-intervals
  of length ``h``; the logged command ``pc[n]`` is held over the interval (ZOH);
* the stiff valves are advanced *exactly* over each sub-interval
  (:func:`rcatool.model.actuator.zoh_closed_form`), with parameters held at their value
  at the sub-interval midpoint (so an abrupt fault starts on the sub-step grid,
  resolution ``h``; a ramp is a staircase of step ``h``);
* the process temperatures (and the optional first-order sensors) are advanced
  by classical RK4 whose stage flows are the exact valve flows at ``t``,
  ``t + h/2`` and ``t + h``.

With the default ``h = 2 ms`` the temperatures agree with a converged reference
solution to better than 1e-6 degC (tests/test_simulate.py).

Beyond the paper (model notes §7):

* each valve's inherent characteristic (:func:`rcatool.model.actuator.travel_flow`)
  and dry stem friction (the Karnopp model of :mod:`rcatool.model.friction`,
  integrated on the same sub-steps with the linear part exact and the friction force
  frozen over each sub-step); a valve with neither is computed with exactly the
  arithmetic of the paper's valve;
* the fault cause ``stiction`` (an additive change of the Coulomb friction Fc [N],
  :data:`rcatool.model.faults.CAUSES`);
* closed loop (``Scenario.controller = "pi"``): a discrete PI controller
  (:mod:`rcatool.model.control`) moves the utility command pc2 from the *measured*
  Tp, the reading the log records (sensor lag, noise and quantisation included), so
  the noise is drawn before the kernel and added inside it; the logged pc2 is the
  controller's output. The process command pc1 follows the excitation or an
  operator schedule (``Scenario.operator_steps``).

Noise is added to the measured temperatures (after the simulation in open loop,
inside it in closed loop, the same draws for the same seed): white
Gaussian, or AR(2) ``e[n] = 1.5 e[n-1] - 0.6 e[n-2] + w[n]`` (poles 0.775
at +-14.5 deg, per sample) scaled so that the stationary std is the requested
level; optional quantisation to a sensor resolution.

Long records (a month at 10 Hz is 26 M samples) are simulated in bounded
memory by :func:`simulate_chunks`: the kernel's state and the AR(2) filter
state are carried from chunk to chunk, faults are evaluated at global times,
and the commands are a deterministic function of the global sample index
(:func:`command_chunk`), so the record does not depend on the chunk size; the dry
friction's stuck flags and the controller's state are carried too.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from rcatool.jit import njit
from rcatool.model.actuator import (characteristic_code, stem_step, substeps, travel_flow,
                                    zoh_closed_form)
from rcatool.atomic import atomic_path, atomic_write_text
from rcatool.errors import ConfigError
from rcatool.model.control import CONTROLLERS, pi_tuning, pi_update, schedule_values
from rcatool.model.faults import CAUSE_IDS, CAUSES, get_cause
from rcatool.model.friction import (faulty_friction, friction_ratio, has_dry_friction,
                                    karnopp_substep, velocity_window)
from rcatool.model.plant import VALVE_NAMES, Plant, default_plant
from rcatool.model.process import steady_state

__all__ = [
    "FaultSpec", "Scenario", "Simulation", "simulate", "scenario_preset", "SCENARIOS",
    "make_command", "make_noise", "parse_fault", "write_simulation", "EXCITATIONS",
    "AR2_COEFFS", "DEFAULT_START", "mismatched_plant", "wandering_inlet", "simulate_readings",
    "simulate_chunks", "command_chunk",
]

#: AR(2) colouring of the coloured-noise option, ``e[n] = a1 e[n-1] + a2 e[n-2] + w[n]``.
AR2_COEFFS = (1.5, -0.6)
#: Excitation kinds and their default period [s].
EXCITATIONS = {"constant": 0.0, "steps": 20.0, "prbs": 5.0, "sine": 30.0}
#: Timestamp of t = 0 when ``timestamps="datetime"``.
DEFAULT_START = "2026-03-01T00:00:00Z"
#: Kernel index of each simulated cause: 0 mu, 1 dP, 2 pc, 3 k, 4 Fc (stiction).
_CAUSE_INDEX = {c: i for i, c in enumerate(CAUSE_IDS)}


@dataclass(frozen=True)
class FaultSpec:
    """One injected fault: ``valve``'s parameter of ``cause`` changes by ``change``.

    Attributes
    ----------
    valve : str
        ``"process"`` or ``"utility"``.
    cause : str
        A cause id of :data:`rcatool.model.faults.CAUSES`.
    t0 : float
        Onset [s since the first sample].
    change : float
        Additive parameter change, in the parameter's SI unit (N s/m, Pa, Pa, N/m; N for
        ``stiction``, a change of the Coulomb friction Fc, the static friction keeping its
        ratio Fs/Fc, :func:`rcatool.model.friction.faulty_friction`).
    ramp_s : float
        0 for an abrupt fault, else the duration [s] of a linear ramp from 0 to
        ``change`` (an incipient fault).
    """

    valve: str
    cause: str
    t0: float
    change: float
    ramp_s: float = 0.0

    def __post_init__(self):
        if self.valve not in VALVE_NAMES:
            raise ConfigError(f"fault valve {self.valve!r}: expected one of {', '.join(VALVE_NAMES)}")
        get_cause(self.cause)
        for name in ("t0", "change", "ramp_s"):
            v = getattr(self, name)
            if not math.isfinite(v):
                raise ConfigError(f"fault {name} = {v!r}: expected a finite number")
        if self.ramp_s < 0:
            raise ConfigError(f"fault ramp = {self.ramp_s!r} s: must be >= 0")

    def to_dict(self) -> dict[str, Any]:
        cause = CAUSES[self.cause]
        return {"valve": self.valve, "cause": self.cause, "parameter": cause.parameter,
                "unit": cause.unit, "t0_s": self.t0, "change": self.change,
                "ramp_s": self.ramp_s}


def parse_fault(text: str) -> FaultSpec:
    """Parse ``VALVE:CAUSE:T0:CHANGE[:RAMP_S]``, e.g. ``process:pressure_drop:80:50e3``."""
    parts = text.split(":")
    if len(parts) not in (4, 5):
        raise ConfigError(f"--fault {text!r}: expected VALVE:CAUSE:T0:CHANGE[:RAMP_S], "
                          "e.g. process:pressure_drop:80:50e3")
    try:
        nums = [float(p) for p in parts[2:]]
    except ValueError:
        raise ConfigError(f"--fault {text!r}: T0, CHANGE and RAMP_S must be numbers") from None
    return FaultSpec(parts[0], parts[1], nums[0], nums[1], nums[2] if len(nums) == 3 else 0.0)


@dataclass(frozen=True)
class Scenario:
    """Everything that defines one simulated log (see ``rcatool simulate --help``).

    Attributes
    ----------
    duration : float
        Log length [s].
    rate : float
        Sample rate [Hz].
    noise : float
        Measurement-noise std on Tp, Tu [degC].
    noise_kind : str
        ``"white"`` or ``"ar2"``.
    excitation : str
        ``constant``, ``steps``, ``prbs`` or ``sine`` (both valve commands).
    excitation_amp : float
        Amplitude as a fraction of the nominal command [-].
    excitation_period : float or None
        Step dwell / PRBS clock / sine period [s]; None = the kind's default.
    faults : tuple of FaultSpec
    seed : int
    substeps_s : float
        Internal integration step h [s] (rounded so that it divides 1/rate).
    resolution : float
        Temperature quantisation step [degC], 0 = none.
    controller : str
        ``"none"`` (open loop: both commands from the excitation) or ``"pi"``: a discrete PI
        controller holds the measured Tp at ``setpoint`` by moving pc2
        (:mod:`rcatool.model.control`; the excitation then drives pc1 only).
    setpoint : tuple of (float, float)
        Tp set-point schedule ((t [s], Tp [degC]), ...), piecewise constant; before its
        first entry (and when empty) the initial steady Tp. Closed loop only.
    kp : float or None
        Controller gain [Pa/K], positive (direct acting: Tp above the set-point opens the
        cooling valve); None = :func:`rcatool.model.control.pi_tuning`'s.
    ti : float or None
        Integral time [s]; None = :func:`rcatool.model.control.pi_tuning`'s.
    controller_period : float
        Controller sample period [s], a multiple of the log's sample period.
    operator_steps : tuple of (float, float)
        Process-valve command schedule ((t [s], pc1 [Pa]), ...), piecewise constant, the
        nominal command before its first entry; replaces the excitation of pc1 (empty =
        the excitation). Open or closed loop.
    """

    name: str = "custom"
    duration: float = 600.0
    rate: float = 10.0
    noise: float = 0.0
    noise_kind: str = "white"
    excitation: str = "constant"
    excitation_amp: float = 0.1
    excitation_period: float | None = None
    faults: tuple[FaultSpec, ...] = ()
    seed: int = 0
    substep_s: float = 0.002
    resolution: float = 0.0
    controller: str = "none"
    setpoint: tuple[tuple[float, float], ...] = ()
    kp: float | None = None
    ti: float | None = None
    controller_period: float = 1.0
    operator_steps: tuple[tuple[float, float], ...] = ()

    def __post_init__(self):
        checks = [("duration", self.duration > 0, "> 0 s"), ("rate", self.rate > 0, "> 0 Hz"),
                  ("noise", self.noise >= 0, ">= 0 degC"),
                  ("excitation_amp", 0 <= self.excitation_amp < 1, "in [0, 1)"),
                  ("substep_s", self.substep_s > 0, "> 0 s"),
                  ("resolution", self.resolution >= 0, ">= 0 degC")]
        for name, ok, allowed in checks:
            if not ok:
                raise ConfigError(f"{name} = {getattr(self, name)!r}: must be {allowed}")
        if self.noise_kind not in ("white", "ar2"):
            raise ConfigError(f"noise kind {self.noise_kind!r}: expected 'white' or 'ar2'")
        if self.excitation not in EXCITATIONS:
            raise ConfigError(f"excitation {self.excitation!r}: expected one of "
                              f"{', '.join(EXCITATIONS)}")
        if self.excitation_period is not None and self.excitation_period <= 0:
            raise ConfigError(f"excitation_period = {self.excitation_period!r}: must be > 0 s")
        if self.duration * self.rate < 2:
            raise ConfigError(f"duration {self.duration} s at {self.rate} Hz gives fewer than 2 samples")
        self._check_loop()

    def _check_loop(self) -> None:
        """Validate the closed-loop fields (controller, set-point, gains, schedules)."""
        if self.controller not in CONTROLLERS:
            raise ConfigError(f"controller {self.controller!r}: expected one of "
                              f"{', '.join(CONTROLLERS)}")
        for name, unit in (("setpoint", "degC"), ("operator_steps", "Pa")):
            sched = getattr(self, name)
            try:
                pairs = tuple((float(t), float(v)) for t, v in sched)
            except (TypeError, ValueError):
                raise ConfigError(f"{name} {sched!r}: expected (time s, value {unit}) "
                                  "pairs") from None
            object.__setattr__(self, name, pairs)   # normalised: tuples of floats
            times = [t for t, _ in pairs]
            if not all(math.isfinite(t) and math.isfinite(v) for t, v in pairs):
                raise ConfigError(f"{name} {sched!r}: expected finite (time s, value {unit}) pairs")
            if any(t1 <= t0 for t0, t1 in zip(times, times[1:])):
                raise ConfigError(f"{name} {sched!r}: times must be strictly increasing")
        for name, unit in (("kp", "Pa/K"), ("ti", "s")):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                extra = (" (the controller is direct acting: Tp above the set-point raises pc2, "
                         "opening the cooling valve)") if name == "kp" else ""
                raise ConfigError(f"{name} = {value!r}: must be > 0 [{unit}]{extra}")
        if not (math.isfinite(self.controller_period) and self.controller_period > 0):
            raise ConfigError(f"controller_period = {self.controller_period!r}: must be > 0 s")
        if self.controller == "none":
            given = [n for n in ("setpoint", "kp", "ti") if getattr(self, n) not in ((), None)]
            if given:
                raise ConfigError(f"{', '.join(given)} given without a controller: set "
                                  "controller = 'pi' (--controller pi)")
            return
        ratio = self.controller_period * self.rate
        if abs(ratio - round(ratio)) > 1e-6 * max(1.0, ratio) or round(ratio) < 1:
            raise ConfigError(f"controller_period = {self.controller_period!r} s: must be a "
                              f"multiple of the sample period 1/rate = {1.0 / self.rate!r} s")

    @property
    def closed_loop(self) -> bool:
        """True when a controller moves pc2 (``controller != "none"``)."""
        return self.controller != "none"

    @property
    def controller_samples(self) -> int:
        """Controller period in log samples."""
        return max(1, int(round(self.controller_period * self.rate)))

    @property
    def period(self) -> float:
        """Excitation period [s] actually used."""
        return self.excitation_period or EXCITATIONS[self.excitation]

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["faults"] = [f.to_dict() for f in self.faults]
        d["excitation_period"] = self.period
        return d


#: Documented presets (model notes §5). Case (b)'s missing values are chosen here:
#: AR(2) noise of std 0.05 degC, dP -20 kPa on the process valve at 60 s,
#: a pneumatic offset +0.1 MPa (flow rises) on the utility valve at 40 s.
SCENARIOS: dict[str, Scenario] = {
    "healthy": Scenario(name="healthy", duration=300.0, noise=0.02, excitation="steps"),
    "case-a": Scenario(name="case-a", duration=120.0, noise=0.0, faults=(
        FaultSpec("process", "pressure_drop", 80.0, 50e3),
        FaultSpec("utility", "spring_stiffness", 60.0, 1000.0))),
    "case-b": Scenario(name="case-b", duration=120.0, noise=0.05, noise_kind="ar2", faults=(
        FaultSpec("process", "pressure_drop", 60.0, -20e3),
        FaultSpec("utility", "pneumatic_leak", 40.0, 0.1e6))),
}


def scenario_preset(name: str, **overrides) -> Scenario:
    """A preset of :data:`SCENARIOS` with any field overridden."""
    if name not in SCENARIOS:
        raise ConfigError(f"unknown scenario {name!r}; expected one of {', '.join(SCENARIOS)}")
    return dataclasses.replace(SCENARIOS[name], **overrides)


# --------------------------------------------------------------------------- signals

def make_command(kind: str, nominal: float, amp: float, period: float, n: int, dt: float,
                 rng: np.random.Generator, phase: float = 0.0) -> np.ndarray:
    """A valve command sequence [Pa] of ``n`` samples.

    * ``constant``: ``nominal``;
    * ``steps``: every ``period`` seconds (first step at ``phase``), a step to a
      new level ``nominal (1 + u)`` with ``|u|`` uniform in ``[amp/2, amp]`` and
      alternating sign, as in a step test;
    * ``prbs``: ``nominal (1 +- amp)``, switching sign with probability 1/2 at
      every multiple of ``period`` (clock), as a PRBS identification signal;
    * ``sine``: ``nominal (1 + amp sin(2 pi (t - phase) / period))``.
    """
    t = np.arange(n) * dt
    if kind == "constant" or amp == 0:
        return np.full(n, float(nominal))
    if kind == "sine":
        return nominal * (1 + amp * np.sin(2 * np.pi * (t - phase) / period))
    slot = np.floor((t - phase) / period).astype(np.int64)
    slot = np.where(t < phase, -1, slot)
    nslots = int(slot.max()) + 1 if n else 0
    if kind == "steps":
        mags = rng.uniform(0.5 * amp, amp, size=max(nslots, 1))
        signs = np.where(np.arange(max(nslots, 1)) % 2 == 0, 1.0, -1.0)
        levels = mags * signs
    elif kind == "prbs":
        flips = rng.random(max(nslots, 1)) < 0.5
        levels = amp * np.where(np.cumsum(flips) % 2 == 0, 1.0, -1.0)
    else:
        raise ConfigError(f"excitation {kind!r}: expected one of {', '.join(EXCITATIONS)}")
    u = np.where(slot >= 0, levels[np.clip(slot, 0, None)], 0.0)
    return nominal * (1 + u)


def make_noise(n: int, std: float, kind: str, rng: np.random.Generator) -> np.ndarray:
    """Measurement noise of stationary std ``std`` [degC]: white or AR(2) (see module doc).

    For AR(2) with coefficients (a1, a2) the stationary variance of unit-driven
    noise is ``(1 - a2) / ((1 + a2) ((1 - a2)^2 - a1^2))`` (Box & Jenkins 1976,
    §3.2.4); the driving noise is scaled by its inverse square root, and the
    recursion is started from the stationary distribution (200 burn-in samples).
    """
    if std == 0:
        return np.zeros(n)
    if kind == "white":
        return std * rng.standard_normal(n)
    from scipy.signal import lfilter
    a1, a2 = AR2_COEFFS
    var_unit = (1 - a2) / ((1 + a2) * ((1 - a2) ** 2 - a1 ** 2))
    burn = 200
    w = rng.standard_normal(n + burn) * (std / math.sqrt(var_unit))
    return lfilter([1.0], [1.0, -a1, -a2], w)[burn:]


# --------------------------------------------------------------------------- kernel

@njit(cache=True)
def _fault_offsets(t, valve_idx, f_valve, f_cause, f_t0, f_change, f_ramp, out):
    """Sum the active faults of one valve at time t into out = [dmu, ddP, dpc, dk, dFc]."""
    for j in range(5):
        out[j] = 0.0
    for i in range(f_valve.shape[0]):
        if f_valve[i] != valve_idx or t < f_t0[i]:
            continue
        frac = 1.0
        if f_ramp[i] > 0.0:
            frac = min(1.0, (t - f_t0[i]) / f_ramp[i])
        out[f_cause[i]] += f_change[i] * frac


@njit(cache=True, inline="always")
def _reading(T, noise, res):
    """What the logger (and the controller) reads: sensor + noise, quantised to res [degC]."""
    y = T + noise
    if res > 0.0:
        y = np.rint(y / res) * res
    return y


@njit(cache=True)
def _plant_kernel(pc, tin, dt, nsub, vpar, fpar_i, fpar_f, proc, state, i0, aux, ctrl, sp,
                  noise):
    """Simulate valves + process over the log grid; returns per-sample truth.

    pc: (n, 2) commands the actuators act on [Pa] (logged + pc_offset; in closed loop
    column 1 is ignored: the controller sets it); tin: (n, 2) inlet temperatures [degC];
    dt: sample period [s]; nsub: sub-steps per sample;
    vpar: (2, 14) per valve [m kg, Aa m^2, mu N s/m, k N/m, Cv, sg, dP Pa, Fc N, Fs N,
    characteristic code, rangeability, X_full, v_eps model units/s, Fs/Fc ratio of a
    stiction fault] (see :func:`_valve_array`);
    fpar_i: (nf, 2) [valve, cause (0 mu, 1 dP, 2 pc, 3 k, 4 Fc)]; fpar_f: (nf, 3)
    [t0 s, change, ramp s];
    proc: [Vp m^3, Vu m^3, a 1/s, b 1/s, tau s]; state: [X1, V1, X2, V2, Tp, Tu, Tpm,
    Tum degC] at the first sample (updated in place to the state one sample period
    after the last one, so the next chunk can continue from it);
    i0: global index of the first sample (time offset ``i0 * dt`` [s]): sample
    ``i`` of this call is at ``t = (i0 + i) dt``, the time the fault schedule is
    evaluated at. The offset is an integer sample index, not a float time, so
    that a record simulated chunk by chunk sees exactly the same sample and
    sub-step times whatever the chunk size;
    aux: [stuck1, stuck2, u_prev Pa, e_prev K, started] the dry-friction stuck flags
    (:mod:`rcatool.model.friction`) and the PI controller's state, updated in place
    like ``state``;
    ctrl: [on, kp Pa/K, ti s, period samples, period s, umin Pa, umax Pa, pc_offset2 Pa,
    resolution degC]: the PI controller on the measured Tp moving pc2
    (:func:`rcatool.model.control.pi_update`; off when ``on`` = 0); it updates at the
    global samples that are multiples of its period, from the reading the log records;
    sp: (n,) Tp set-point [degC] (closed loop only); noise: (n, 2) measurement noise
    [degC] added to the readings inside the kernel (closed loop only; open loop adds
    it afterwards).

    Returns out (n, 12): X1, X2, F1, F2, Tp, Tu, Tpm, Tum, Tp read, Tu read, pc2 logged
    [Pa] (the last three in closed loop only, else NaN), stuck flags (bit 0 valve 1,
    bit 1 valve 2) at the sample instants.
    """
    n = pc.shape[0]
    h = dt / nsub
    out = np.empty((n, 12))
    Vp, Vu, a, b, tau = proc[0], proc[1], proc[2], proc[3], proc[4]
    f_valve = fpar_i[:, 0]
    f_cause = fpar_i[:, 1]
    f_t0 = fpar_f[:, 0]
    f_change = fpar_f[:, 1]
    f_ramp = fpar_f[:, 2]
    closed = ctrl[0] != 0.0
    kp, ti, nper, per = ctrl[1], ctrl[2], int(ctrl[3]), ctrl[4]
    umin, umax, off2, res = ctrl[5], ctrl[6], ctrl[7], ctrl[8]
    off = np.zeros(5)
    last = np.full((2, 5), np.nan)
    Ah = np.zeros((2, 9))   # full step coefficients per valve (stem_step)
    Ahh = np.zeros((2, 6))  # half step coefficients
    gain = np.zeros(2)
    kcur = np.zeros(2)      # spring stiffness with its fault [N/m]
    fric = np.zeros((2, 2))  # Fc, Fs with a stiction fault [N]
    code = np.zeros(2, dtype=np.int64)
    for v in range(2):
        code[v] = int(vpar[v, 9])
    X = np.array([state[0], state[2]])
    V = np.array([state[1], state[3]])
    T = np.array([state[4], state[5], state[6], state[7]])
    stuck = np.array([aux[0] != 0.0, aux[1] != 0.0])
    u = np.zeros(2)
    Fm = np.zeros(2)
    Fe = np.zeros(2)
    F0 = np.zeros(2)
    k1 = np.zeros(4)
    k2 = np.zeros(4)
    k3 = np.zeros(4)
    k4 = np.zeros(4)
    Ttmp = np.zeros(4)
    for i in range(n):
        # parameters at t_n for the output equation
        for v in range(2):
            _fault_offsets((i0 + i) * dt, v, f_valve, f_cause, f_t0, f_change, f_ramp, off)
            dPv = vpar[v, 6] + off[1]
            g = vpar[v, 4] * math.sqrt(dPv / vpar[v, 5]) if dPv > 0 else 0.0
            out[i, 2 + v] = travel_flow(X[v], g, vpar[v, 11], code[v], vpar[v, 10])
        out[i, 0] = X[0]
        out[i, 1] = X[1]
        for j in range(4):
            out[i, 4 + j] = T[j]
        out[i, 11] = (1.0 if stuck[0] else 0.0) + (2.0 if stuck[1] else 0.0)
        u[0] = pc[i, 0]
        if closed:
            yp = _reading(T[2], noise[i, 0], res)
            out[i, 8] = yp
            out[i, 9] = _reading(T[3], noise[i, 1], res)
            if (i0 + i) % nper == 0:
                e = yp - sp[i]
                if aux[4] == 0.0:       # first update: no proportional kick from e_prev
                    aux[3] = e
                    aux[4] = 1.0
                aux[2] = pi_update(aux[2], aux[3], e, kp, ti, per, umin, umax)
                aux[3] = e
            out[i, 10] = aux[2]
            u[1] = aux[2] + off2
        else:
            out[i, 8] = np.nan
            out[i, 9] = np.nan
            out[i, 10] = np.nan
            u[1] = pc[i, 1]
        for s in range(nsub):
            t = (i0 + i) * dt + s * h
            tm = t + 0.5 * h
            for v in range(2):
                _fault_offsets(tm, v, f_valve, f_cause, f_t0, f_change, f_ramp, off)
                # recompute only what the changed offsets affect (a leak ramp
                # moves u alone; the ZOH coefficients depend on mu and k only)
                if off[0] != last[v, 0] or off[3] != last[v, 3]:
                    mu = vpar[v, 2] + off[0]
                    kk = vpar[v, 3] + off[3]
                    kcur[v] = kk
                    c = stem_step(vpar[v, 0], mu, kk, vpar[v, 1], h)
                    ch = zoh_closed_form(vpar[v, 0], mu, kk, vpar[v, 1], 0.5 * h)
                    for j in range(9):
                        Ah[v, j] = c[j]
                    for j in range(6):
                        Ahh[v, j] = ch[j]
                if off[1] != last[v, 1]:
                    dPv = vpar[v, 6] + off[1]
                    gain[v] = vpar[v, 4] * math.sqrt(dPv / vpar[v, 5]) if dPv > 0 else 0.0
                if off[4] != last[v, 4]:
                    fc, fs = faulty_friction(vpar[v, 7], vpar[v, 8], vpar[v, 13], off[4])
                    fric[v, 0] = fc
                    fric[v, 1] = fs
                for j in range(5):
                    last[v, j] = off[j]
                uv = u[v] + last[v, 2]
                F0[v] = travel_flow(X[v], gain[v], vpar[v, 11], code[v], vpar[v, 10])
                xn, vn, st, xm = karnopp_substep(X[v], V[v], stuck[v], uv, fric[v, 0],
                                                 fric[v, 1], kcur[v], vpar[v, 1], Ah[v],
                                                 Ahh[v], vpar[v, 12])
                Fm[v] = travel_flow(xm, gain[v], vpar[v, 11], code[v], vpar[v, 10])
                X[v] = xn
                V[v] = vn
                stuck[v] = st
                Fe[v] = travel_flow(xn, gain[v], vpar[v, 11], code[v], vpar[v, 10])
            Tpi = tin[i, 0]
            Tui = tin[i, 1]
            _proc_rhs(T, F0, Tpi, Tui, Vp, Vu, a, b, tau, k1)
            for j in range(4):
                Ttmp[j] = T[j] + 0.5 * h * k1[j]
            _proc_rhs(Ttmp, Fm, Tpi, Tui, Vp, Vu, a, b, tau, k2)
            for j in range(4):
                Ttmp[j] = T[j] + 0.5 * h * k2[j]
            _proc_rhs(Ttmp, Fm, Tpi, Tui, Vp, Vu, a, b, tau, k3)
            for j in range(4):
                Ttmp[j] = T[j] + h * k3[j]
            _proc_rhs(Ttmp, Fe, Tpi, Tui, Vp, Vu, a, b, tau, k4)
            for j in range(4):
                T[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
    state[0] = X[0]
    state[1] = V[0]
    state[2] = X[1]
    state[3] = V[1]
    for j in range(4):
        state[4 + j] = T[j]
    aux[0] = 1.0 if stuck[0] else 0.0
    aux[1] = 1.0 if stuck[1] else 0.0
    return out


@njit(cache=True)
def _proc_rhs(T, F, Tpi, Tui, Vp, Vu, a, b, tau, out):
    """eq. 11 plus first-order sensors (tau dTm/dt = T - Tm; Tm = T when tau = 0)."""
    out[0] = F[0] / Vp * (Tpi - T[0]) + a * (T[1] - T[0])
    out[1] = F[1] / Vu * (Tui - T[1]) + b * (T[0] - T[1])
    if tau > 0.0:
        out[2] = (T[0] - T[2]) / tau
        out[3] = (T[1] - T[3]) / tau
    else:
        out[2] = out[0]
        out[3] = out[1]


# --------------------------------------------------------------------------- driver

@dataclass
class Simulation:
    """A simulated log and its ground truth.

    Attributes
    ----------
    log : pandas.DataFrame
        Canonical columns ``time`` [s], ``Tp``, ``Tu`` [degC], ``pc1``, ``pc2`` [Pa].
    truth : pandas.DataFrame
        ``time`` [s], true flows ``Fp``, ``Fu`` [m^3/s], travels ``X1``, ``X2``,
        noise-free fluid temperatures ``Tp_true``, ``Tu_true`` [degC], the
        noise-free sensor readings ``Tp_sensor``, ``Tu_sensor`` [degC] and the true
        inlet temperatures ``Tpi``, ``Tui`` [degC]; in closed loop the set-point ``Tsp``
        [degC]; with dry friction or a stiction fault the stuck flags ``stuck1``,
        ``stuck2`` (bool).
    scenario : Scenario
    plant : Plant
        The plant that was simulated (the "true" plant).
    """

    log: pd.DataFrame
    truth: pd.DataFrame
    scenario: Scenario
    plant: Plant
    meta: dict[str, Any] = field(default_factory=dict)

    def truth_dict(self) -> dict[str, Any]:
        """Ground truth as JSON-ready data: scenario, faults, plant, seed."""
        from rcatool.version import __version__
        from rcatool.model.plant import plant_to_table
        return {"schema": "rcatool.truth/1", "tool_version": __version__,
                "scenario": self.scenario.to_dict(), "faults": [f.to_dict() for f in self.scenario.faults],
                "plant": plant_to_table(self.plant), **self.meta}


def _acting(plant: Plant, commands: np.ndarray) -> np.ndarray:
    """The commands the actuators act on: the logged ones plus each valve's ``pc_offset`` [Pa]."""
    off = np.array([v.pc_offset for v in plant.valves])
    return np.ascontiguousarray(commands + off) if off.any() else commands


def _valve_array(plant: Plant) -> np.ndarray:
    """The kernel's valve table (2, 14): m [kg], Aa [m^2], mu [N s/m], k [N/m], Cv, sg [-],
    dP [Pa], Fc, Fs [N], characteristic code, rangeability [-], X_full [model units],
    v_eps [model units/s], Fs/Fc ratio kept by a stiction fault [-]."""
    return np.array([[v.m, v.Aa, v.mu, v.k, v.Cv, v.sg, v.dP, v.coulomb_friction,
                      v.static_friction, float(characteristic_code(v)), v.rangeability,
                      v.travel_full, velocity_window(v), friction_ratio(v)]
                     for v in plant.valves])


def _process_array(plant: Plant) -> np.ndarray:
    proc = plant.process
    return np.array([proc.Vp, proc.Vu, proc.a, proc.b, proc.sensor_tau])


def _fault_arrays(faults) -> tuple[np.ndarray, np.ndarray]:
    fpar_i = np.array([[VALVE_NAMES.index(f.valve), _CAUSE_INDEX[f.cause]] for f in faults],
                      dtype=np.int64).reshape(-1, 2)
    fpar_f = np.array([[f.t0, f.change, f.ramp_s] for f in faults], dtype=float).reshape(-1, 3)
    return fpar_i, fpar_f


def _has_friction(plant: Plant, faults) -> bool:
    """Whether any valve has dry friction or a stiction fault is injected."""
    return any(has_dry_friction(v) for v in plant.valves) or any(f.cause == "stiction"
                                                                 for f in faults)


class _Loop:
    """The closed-loop part of one simulated record: controller constants and state.

    Holds what :func:`simulate` and :func:`simulate_chunks` share: the kernel's ``ctrl``
    vector, the set-point schedule with its default (the initial steady Tp), the
    effective gains and the record's metadata. Open loop: ``ctrl[0] = 0``.
    """

    def __init__(self, scenario: Scenario, plant: Plant):
        self.closed = scenario.closed_loop
        self.scenario = scenario
        self.ctrl = np.zeros(9)
        self.tuning = None
        self.setpoint_default = math.nan
        if not self.closed:
            return
        util = plant.valve("utility")
        self.tuning = pi_tuning(plant, scenario.controller_period)
        self.kp = scenario.kp if scenario.kp is not None else self.tuning.kp
        self.ti = scenario.ti if scenario.ti is not None else self.tuning.ti
        self.u0 = util.pc_nominal
        self.ctrl[:] = [1.0, self.kp, self.ti, float(scenario.controller_samples),
                        scenario.controller_period, util.pc_min, util.pc_max, util.pc_offset,
                        scenario.resolution]

    def initial_commands(self, acting0: np.ndarray, plant: Plant) -> np.ndarray:
        """The acting commands at t = 0: in closed loop pc2 starts at its nominal value."""
        if not self.closed:
            return acting0
        return np.array([acting0[0], self.u0 + plant.valve("utility").pc_offset])

    def start(self, state: np.ndarray) -> None:
        """Fix the default set-point: the initial steady sensor reading of Tp [degC]."""
        self.setpoint_default = float(state[6])

    def setpoints(self, t: np.ndarray) -> np.ndarray:
        if not self.closed:
            return np.zeros(0)
        return schedule_values(self.scenario.setpoint, t, self.setpoint_default)

    def meta(self) -> dict[str, Any]:
        if not self.closed:
            return {}
        return {"controller": {
            "kind": self.scenario.controller, "kp_Pa_per_K": self.kp, "ti_s": self.ti,
            "period_s": self.scenario.controller_period,
            "period_samples": self.scenario.controller_samples,
            "setpoint_default_degC": self.setpoint_default, "initial_pc2_Pa": self.u0,
            "action": "direct (e = Tp_measured - setpoint; Tp above the set-point raises pc2, "
                      "opening the cooling valve)",
            "default_tuning": self.tuning.to_dict()}}


def _operator_commands(scenario: Scenario, plant: Plant, t: np.ndarray,
                       commands: np.ndarray) -> np.ndarray:
    """Replace pc1 by the operator's schedule, if the scenario has one (in place)."""
    if scenario.operator_steps:
        v = plant.valve("process")
        for t0, value in scenario.operator_steps:
            if not v.pc_min <= value <= v.pc_max:
                raise ConfigError(f"operator step {value!r} Pa at {t0!r} s: outside the process "
                                  f"valve's range [pc_min, pc_max] = [{v.pc_min!r}, {v.pc_max!r}] Pa")
        commands[:, 0] = schedule_values(scenario.operator_steps, t, v.pc_nominal)
    return commands


def _frames(t, commands, meas, out, inlet, loop: _Loop, sp, friction: bool, index=None):
    """The log and truth frames of one run of the kernel (see :class:`Simulation`)."""
    pc2 = out[:, 10] if loop.closed else commands[:, 1]
    log = pd.DataFrame({"time": t, "Tp": meas[:, 0], "Tu": meas[:, 1],
                        "pc1": commands[:, 0], "pc2": pc2}, index=index)
    cols = {"time": t, "Fp": out[:, 2], "Fu": out[:, 3], "X1": out[:, 0],
            "X2": out[:, 1], "Tp_true": out[:, 4], "Tu_true": out[:, 5],
            "Tp_sensor": out[:, 6], "Tu_sensor": out[:, 7],
            "Tpi": inlet[:, 0], "Tui": inlet[:, 1]}
    if loop.closed:
        cols["Tsp"] = sp
    if friction:
        flags = out[:, 11].astype(np.int64)
        cols["stuck1"] = (flags & 1) != 0
        cols["stuck2"] = (flags & 2) != 0
    return log, pd.DataFrame(cols, index=index)


def simulate(scenario: Scenario, plant: Plant | None = None, *, commands: np.ndarray | None = None,
             inlet: np.ndarray | None = None, noise: np.ndarray | None = None) -> Simulation:
    """Simulate one log of ``scenario`` on ``plant`` (default: the nominal pilot).

    Parameters
    ----------
    scenario : Scenario
    plant : Plant, optional
        The true plant (may differ from the nominal one to model a mismatch).
    commands : ndarray (n, 2), optional
        Explicit pc1, pc2 [Pa] instead of the scenario's excitation (and operator
        schedule). In closed loop the pc2 column is not used: the controller sets pc2,
        starting from the utility valve's nominal command.
    inlet : ndarray (n, 2), optional
        Time-varying true inlet temperatures Tpi, Tui [degC] (default constant,
        from the plant).
    noise : ndarray (n, 2), optional
        Explicit measurement noise on Tp, Tu [degC] instead of the scenario's draws (which
        are made, for the same seed, whether or not this is given, so that the other
        draws do not change).

    Returns
    -------
    Simulation
        Closed loop: the log's pc2 is the controller's output, the truth has the
        set-point ``Tsp`` [degC] and ``meta["controller"]`` the gains used. With dry
        friction (or a stiction fault) the truth has the stuck flags ``stuck1``, ``stuck2``.
    """
    plant = plant or default_plant()
    dt = 1.0 / scenario.rate
    n = int(round(scenario.duration * scenario.rate)) + 1
    nsub = substeps(dt, scenario.substep_s)
    t = np.arange(n) * dt
    rng = np.random.default_rng(scenario.seed)
    if commands is None:
        pcs = []
        for idx, v in enumerate(plant.valves):
            pcs.append(make_command(scenario.excitation, v.pc_nominal, scenario.excitation_amp,
                                    scenario.period, n, dt, rng,
                                    phase=scenario.period * (0.25 + 0.5 * idx)))
        commands = _operator_commands(scenario, plant, t, np.column_stack(pcs))
    commands = np.ascontiguousarray(commands, dtype=float)
    if commands.shape != (n, 2):
        raise ConfigError(f"commands must have shape ({n}, 2), got {commands.shape}")
    if inlet is None:
        inlet = np.tile([plant.process.Tpi, plant.process.Tui], (n, 1))
    inlet = np.ascontiguousarray(inlet, dtype=float)
    # the noise is drawn before the kernel (the controller reads it), in the order and
    # from the generator state of the open-loop simulator: the same draws either way
    drawn = np.column_stack([make_noise(n, scenario.noise, scenario.noise_kind, rng)
                             for _ in range(2)])
    if noise is not None:
        drawn = np.ascontiguousarray(noise, dtype=float)
        if drawn.shape != (n, 2):
            raise ConfigError(f"noise must have shape ({n}, 2), got {drawn.shape}")
    faults = scenario.faults
    fpar_i, fpar_f = _fault_arrays(faults)
    loop = _Loop(scenario, plant)
    acting = _acting(plant, commands)
    state, aux = _initial_state(plant, loop.initial_commands(acting[0], plant), inlet[0], faults,
                                loop)
    loop.start(state)
    sp = loop.setpoints(t)
    out = _plant_kernel(acting, inlet, dt, nsub, _valve_array(plant), fpar_i, fpar_f,
                        _process_array(plant), state, 0, aux, loop.ctrl, sp,
                        drawn if loop.closed else np.zeros((0, 2)))
    meas = _readings(out, drawn, loop.closed, scenario.resolution)
    log, truth = _frames(t, commands, meas, out, inlet, loop, sp, _has_friction(plant, faults))
    return Simulation(log=log, truth=truth, scenario=scenario, plant=plant,
                      meta={"substeps": nsub, "substep_s": dt / nsub, **loop.meta()})


def _readings(out: np.ndarray, drawn: np.ndarray, closed: bool, resolution: float) -> np.ndarray:
    """The logged Tp, Tu [degC] of a kernel output: in closed loop the readings the kernel
    made (noise and resolution applied there, where the controller reads them), else the
    sensor temperatures plus the drawn noise, rounded to ``resolution`` [degC]."""
    if closed:
        return out[:, 8:10].copy()
    meas = out[:, 6:8] + drawn
    if resolution > 0:
        meas = np.round(meas / resolution) * resolution
    return meas


def _initial_state(plant: Plant, pc0, tin0, faults, loop: "_Loop | None" = None):
    """Steady state of the plant at the first acting command ``pc0`` [Pa], with faults
    active at t <= 0; returns (state, aux) in the layout of :func:`_plant_kernel`.

    A valve with dry friction starts stuck at the frictionless steady travel (where the
    net actuator force is 0, the centre of its dead band); the controller starts at
    ``loop.u0`` (closed loop) with no error history.
    """
    X, F, stuck = [], [], []
    for idx, v in enumerate(plant.valves):
        d = {c: 0.0 for c in CAUSE_IDS}
        for f in faults:
            if f.valve == v.name and f.t0 <= 0:
                frac = 1.0 if f.ramp_s == 0 else min(1.0, -f.t0 / f.ramp_s)
                d[f.cause] += f.change * frac
        x = v.Aa * (pc0[idx] + d["pneumatic_leak"]) / (v.k + d["spring_stiffness"])
        dP = v.dP + d["pressure_drop"]
        X.append(x)
        g = v.Cv * math.sqrt(dP / v.sg) if dP > 0 else 0.0
        F.append(travel_flow(x, g, v.travel_full, characteristic_code(v), v.rangeability))
        _, fs = faulty_friction(v.coulomb_friction, v.static_friction, friction_ratio(v),
                                d["stiction"])
        stuck.append(1.0 if fs > 0.0 else 0.0)
    Tp, Tu = steady_state(F[0], F[1], plant.process, Tpi=tin0[0], Tui=tin0[1])
    u0 = loop.u0 if loop is not None and loop.closed else 0.0
    return (np.array([X[0], 0.0, X[1], 0.0, Tp, Tu, Tp, Tu]),
            np.array([stuck[0], stuck[1], u0, 0.0, 0.0]))


# --------------------------------------------------------------------------- chunked driver

#: Slots (step dwells / PRBS clock periods) per block of chunked command draws.
_SLOT_BLOCK = 4096
#: Second entropy word of the chunked generators' seeds (keeps the streams apart).
_STREAM_COMMAND, _STREAM_NOISE = 0xC0, 0xE0


def _slot_uniforms(seed: int, stream: int, slot: np.ndarray) -> np.ndarray:
    """One uniform [0, 1) per excitation slot index (``slot >= 0``), a pure function of the slot.

    Slots are grouped in blocks of :data:`_SLOT_BLOCK`; block ``b`` of stream
    ``stream`` draws its uniforms from ``default_rng([seed, 0xC0, stream, b])``,
    so the value of a slot does not depend on which chunk asks for it.
    """
    out = np.zeros(slot.shape)
    valid = slot >= 0
    if not valid.any():
        return out
    s = slot[valid]
    lo, hi = int(s.min()) // _SLOT_BLOCK, int(s.max()) // _SLOT_BLOCK
    table = np.concatenate([np.random.default_rng([seed, _STREAM_COMMAND, stream, b]).random(_SLOT_BLOCK)
                            for b in range(lo, hi + 1)])
    out[valid] = table[s - lo * _SLOT_BLOCK]
    return out


def command_chunk(kind: str, nominal: float, amp: float, period: float, i0: int, m: int,
                  dt: float, seed: int, stream: int, phase: float = 0.0) -> np.ndarray:
    """Valve command [Pa] at the global samples ``i0 .. i0 + m - 1`` of a chunked record.

    The same excitation kinds as :func:`make_command` (``nominal`` [Pa],
    ``amp`` fraction of nominal, ``period`` [s], first slot at ``phase`` [s],
    sample period ``dt`` [s]), but every sample is a deterministic function of
    its global index, ``seed`` and ``stream`` (one stream per valve), so the
    sequence does not depend on how the record is cut into chunks:

    * ``steps``: slot ``j`` (``j`` = floor((t - phase) / period)) holds
      ``nominal (1 + u_j)``, ``|u_j| = amp (1 + U_j) / 2`` (uniform in
      ``[amp/2, amp]``), sign ``+`` for even ``j``, ``-`` for odd ``j``;
    * ``prbs``: slot ``j`` holds ``nominal (1 +- amp)``, sign ``+`` if ``U_j < 1/2``
      (a fair independent sign per clock period; the same law as
      :func:`make_command`'s cumulative flips);
    * ``constant``, ``sine``: as :func:`make_command`.

    ``U_j`` are the per-slot uniforms of :func:`_slot_uniforms`. The draws are
    not those of :func:`make_command` (whose sequence depends on the record length).
    """
    t = np.arange(i0, i0 + m) * dt
    if kind == "constant" or amp == 0:
        return np.full(m, float(nominal))
    if kind == "sine":
        return nominal * (1 + amp * np.sin(2 * np.pi * (t - phase) / period))
    if kind not in ("steps", "prbs"):
        raise ConfigError(f"excitation {kind!r}: expected one of {', '.join(EXCITATIONS)}")
    slot = np.floor((t - phase) / period).astype(np.int64)
    slot = np.where(t < phase, -1, slot)
    uni = _slot_uniforms(seed, stream, slot)
    if kind == "steps":
        u = 0.5 * amp * (1.0 + uni) * np.where(slot % 2 == 0, 1.0, -1.0)
    else:
        u = amp * np.where(uni < 0.5, 1.0, -1.0)
    return nominal * (1 + np.where(slot >= 0, u, 0.0))


class _NoiseStream:
    """Measurement noise of stationary std ``std`` [degC] drawn chunk by chunk.

    White or AR(2) as :func:`make_noise` (same scaling and 200-sample burn-in);
    the AR(2) filter state (``scipy.signal.lfilter``'s ``zi``) is carried from
    one chunk to the next, so consecutive draws concatenate to one continuous
    record, whatever their lengths.
    """

    def __init__(self, std: float, kind: str, rng: np.random.Generator):
        self.std, self.kind, self.rng = std, kind, rng
        self.scale, self.zi = std, None
        if std > 0 and kind == "ar2":
            from scipy.signal import lfilter
            a1, a2 = AR2_COEFFS
            self.scale = std / math.sqrt((1 - a2) / ((1 + a2) * ((1 - a2) ** 2 - a1 ** 2)))
            self._den = [1.0, -a1, -a2]
            _, self.zi = lfilter([1.0], self._den, rng.standard_normal(200) * self.scale,
                                 zi=np.zeros(2))

    def draw(self, m: int) -> np.ndarray:
        """The next ``m`` noise samples [degC]."""
        if self.std == 0:
            return np.zeros(m)
        w = self.rng.standard_normal(m) * self.scale
        if self.zi is None:
            return w
        from scipy.signal import lfilter
        e, self.zi = lfilter([1.0], self._den, w, zi=self.zi)
        return e


def simulate_chunks(scenario: Scenario, plant: Plant | None = None, *, chunk_rows: int = 864_000,
                    inlet_fn=None, noise_out: list | None = None):
    """Simulate a long record of ``scenario`` chunk by chunk, in bounded memory.

    The record (``round(duration * rate) + 1`` samples, as :func:`simulate`) is
    produced ``chunk_rows`` samples at a time; the plant state (valve travels
    and velocities, temperatures, sensors) and the AR(2) noise state are carried
    across chunks, so the record is one continuous simulation and, noise aside,
    the same whatever ``chunk_rows``:

    * commands: :func:`command_chunk` (a deterministic function of the global
      sample index and ``scenario.seed``, one stream per valve, same phases as
      :func:`simulate`); not :func:`simulate`'s draws, but ``simulate(...,
      commands=...)`` with the concatenated commands reproduces the record;
    * faults: the kernel evaluates ``scenario.faults`` at global times, so an
      onset or a ramp may straddle a chunk boundary;
    * noise: per temperature, drawn from its own Generator seeded from
      ``[scenario.seed, 0xE0, j]`` (j = 0 Tp, 1 Tu), chunk by chunk; then the
      quantisation to ``scenario.resolution`` [degC];
    * operator schedule and set-point: functions of the global time;
    * closed loop: the controller's state (last output and error) and the stuck flags
      of dry friction are carried in the kernel's ``aux`` vector, and the controller
      updates at the global samples that are multiples of its period, so a closed-loop
      record too is the same whatever ``chunk_rows``; ``simulate(..., commands=...,
      noise=...)`` with the concatenated pc1 and noise reproduces it.

    Parameters
    ----------
    scenario : Scenario
    plant : Plant, optional
        The true plant (default: the nominal pilot).
    chunk_rows : int
        Samples per chunk (memory is about 250 bytes per row of a chunk).
    inlet_fn : callable, optional
        ``inlet_fn(t)`` with ``t`` an array of times [s] returns the true inlet
        temperatures Tpi, Tui [degC] as an array (len(t), 2); default constant,
        from the plant.
    noise_out : list, optional
        When given, each chunk's measurement noise (m, 2) [degC] is appended to it (for
        tests and reproductions with ``simulate(..., noise=...)``).

    Yields
    ------
    (log, truth) : pandas.DataFrame, pandas.DataFrame
        Consecutive chunks of :func:`simulate`'s ``log`` (``time`` [s], ``Tp``,
        ``Tu`` [degC], ``pc1``, ``pc2`` [Pa]) and ``truth`` (``time``, ``Fp``,
        ``Fu`` [m^3/s], ``X1``, ``X2`` [m], ``Tp_true``, ``Tu_true``,
        ``Tp_sensor``, ``Tu_sensor``, ``Tpi``, ``Tui`` [degC]; ``Tsp`` [degC] in closed
        loop; ``stuck1``, ``stuck2`` with dry friction), indexed by the global sample index.
    """
    if int(chunk_rows) < 1:
        raise ConfigError(f"chunk_rows = {chunk_rows!r}: must be >= 1")
    chunk_rows = int(chunk_rows)
    plant = plant or default_plant()
    dt = 1.0 / scenario.rate
    n = int(round(scenario.duration * scenario.rate)) + 1
    nsub = substeps(dt, scenario.substep_s)
    proc = plant.process
    proc_arr = _process_array(plant)
    vpar = _valve_array(plant)
    faults = scenario.faults
    fpar_i, fpar_f = _fault_arrays(faults)
    friction = _has_friction(plant, faults)
    loop = _Loop(scenario, plant)
    noise = [_NoiseStream(scenario.noise, scenario.noise_kind,
                          np.random.default_rng([scenario.seed, _STREAM_NOISE, j])) for j in range(2)]
    state = aux = None
    for i0 in range(0, n, chunk_rows):
        m = min(chunk_rows, n - i0)
        t = np.arange(i0, i0 + m) * dt
        commands = np.column_stack([
            command_chunk(scenario.excitation, v.pc_nominal, scenario.excitation_amp, scenario.period,
                          i0, m, dt, scenario.seed, idx, phase=scenario.period * (0.25 + 0.5 * idx))
            for idx, v in enumerate(plant.valves)])
        commands = _operator_commands(scenario, plant, t, commands)
        if inlet_fn is None:
            inlet = np.tile([proc.Tpi, proc.Tui], (m, 1))
        else:
            inlet = np.ascontiguousarray(inlet_fn(t), dtype=float)
            if inlet.shape != (m, 2):
                raise ConfigError(f"inlet_fn must return shape ({m}, 2), got {inlet.shape}")
        acting = _acting(plant, commands)
        if state is None:
            state, aux = _initial_state(plant, loop.initial_commands(acting[0], plant), inlet[0],
                                        faults, loop)
            loop.start(state)
        drawn = np.column_stack([noise[j].draw(m) for j in range(2)])
        if noise_out is not None:
            noise_out.append(drawn)
        sp = loop.setpoints(t)
        out = _plant_kernel(acting, inlet, dt, nsub, vpar, fpar_i, fpar_f, proc_arr, state, i0,
                            aux, loop.ctrl, sp, drawn if loop.closed else np.zeros((0, 2)))
        meas = _readings(out, drawn, loop.closed, scenario.resolution)
        yield _frames(t, commands, meas, out, inlet, loop, sp, friction,
                      index=pd.RangeIndex(i0, i0 + m))


# --------------------------------------------------------------------------- output

def _with_time(frame: pd.DataFrame, timestamps: str, start: str) -> pd.DataFrame:
    if timestamps == "seconds":
        return frame
    if timestamps != "datetime":
        raise ConfigError(f"timestamps {timestamps!r}: expected 'seconds' or 'datetime'")
    out = frame.copy()
    t0 = pd.Timestamp(start)
    if t0.tzinfo is None:
        t0 = t0.tz_localize("UTC")
    out["time"] = t0 + pd.to_timedelta(np.round(frame["time"].to_numpy() * 1e6), unit="us")
    return out


def _write_frame(frame: pd.DataFrame, path: Path) -> None:
    name = path.name.lower()
    with atomic_path(path) as tmp:
        if name.endswith(".parquet"):
            frame.to_parquet(tmp, index=False)
        elif name.endswith(".csv") or name.endswith(".csv.gz"):
            out = frame
            if isinstance(frame["time"].dtype, pd.DatetimeTZDtype):
                out = frame.assign(time=frame["time"].map(lambda ts: ts.isoformat()))
            out.to_csv(tmp, index=False, float_format="%.10g",
                       compression="gzip" if name.endswith(".gz") else None)
        else:
            raise ConfigError(f"{path}: unknown output format; expected .parquet, .csv or .csv.gz")


def truth_paths(path: str | Path) -> tuple[Path, Path]:
    """``F.truth.json`` and ``F.truth.parquet`` beside a log ``F.ext``."""
    path = Path(path)
    stem = path.name
    for ext in (".csv.gz", ".csv", ".parquet"):
        if stem.lower().endswith(ext):
            stem = stem[: -len(ext)]
            break
    return path.with_name(stem + ".truth.json"), path.with_name(stem + ".truth.parquet")


def write_simulation(sim: Simulation, path: str | Path, *, timestamps: str = "seconds",
                     start: str = DEFAULT_START) -> list[Path]:
    """Write the log to ``path`` (.parquet, .csv, .csv.gz) and its truth beside it.

    Returns the paths written: the log, ``F.truth.json`` and ``F.truth.parquet``.
    All writes are atomic.
    """
    path = Path(path)
    _write_frame(_with_time(sim.log, timestamps, start), path)
    jpath, ppath = truth_paths(path)
    truth = sim.truth_dict()
    truth["log_file"] = path.name
    truth["timestamps"] = timestamps
    truth["start"] = start if timestamps == "datetime" else None
    atomic_write_text(jpath, json.dumps(truth, indent=2) + "\n")
    _write_frame(sim.truth, ppath)
    return [path, jpath, ppath]


# --------------------------------------------------------------------------- plant mismatch

def _rng(rng_or_seed) -> np.random.Generator:
    if isinstance(rng_or_seed, np.random.Generator):
        return rng_or_seed
    return np.random.default_rng(rng_or_seed)


def mismatched_plant(plant: Plant | None, rng_or_seed=None, *,
                     hA: tuple[float, float] | None = (-0.05, 0.05),
                     cv: tuple[float, float] | None = (-0.05, 0.05),
                     inlet: tuple[float, float] | None = (-0.5, 0.5),
                     tau: tuple[float, float] | None = (0.3, 1.5)) -> tuple[Plant, dict]:
    """A random "true" plant near ``plant`` (default: the nominal pilot), and what was drawn.

    Real plants never match their nominal model: surfaces foul (hA), valve
    coefficients differ from the data sheet (Cv), inlet temperatures sit off
    their design values, sensors lag. Each range is drawn uniformly:

    * ``hA``: relative change of hA, ``hA_true = hA (1 + u)``;
    * ``cv``: relative change of each valve's Cv (drawn per valve; dP held, so
      the flow gain Cv sqrt(dP/sg) changes by the same fraction);
    * ``inlet``: additive offsets of Tpi and Tui [degC] (drawn per inlet);
    * ``tau``: the sensor time constant ``sensor_tau`` [s] (absolute, both sensors).

    ``None`` for a range keeps that parameter at its value in ``plant``.

    Returns
    -------
    (Plant, dict)
        The true plant and ``info``: ``hA_rel``, ``cv_rel`` {valve: fraction},
        ``inlet_offset`` {"Tpi", "Tui": degC}, ``sensor_tau`` [s], and the true
        values ``hA``, ``Cv`` {valve}, ``Tpi``, ``Tui``.
    """
    plant = plant or default_plant()
    rng = _rng(rng_or_seed)
    proc = plant.process
    hA_rel = float(rng.uniform(*hA)) if hA is not None else 0.0
    cv_rel = {v.name: (float(rng.uniform(*cv)) if cv is not None else 0.0) for v in plant.valves}
    off = {k: (float(rng.uniform(*inlet)) if inlet is not None else 0.0) for k in ("Tpi", "Tui")}
    s_tau = float(rng.uniform(*tau)) if tau is not None else proc.sensor_tau
    new_proc = dataclasses.replace(proc, hA=proc.hA * (1.0 + hA_rel), Tpi=proc.Tpi + off["Tpi"],
                                   Tui=proc.Tui + off["Tui"], sensor_tau=s_tau)
    valves = tuple(dataclasses.replace(v, Cv=v.Cv * (1.0 + cv_rel[v.name])) for v in plant.valves)
    true = dataclasses.replace(plant, process=new_proc, valves=valves)
    info = {"hA_rel": hA_rel, "cv_rel": cv_rel, "inlet_offset": off, "sensor_tau": s_tau,
            "hA": new_proc.hA, "Cv": {v.name: v.Cv for v in valves},
            "Tpi": new_proc.Tpi, "Tui": new_proc.Tui}
    return true, info


#: Periods of the wander's components as multiples of ``period_s``.
_WANDER_PERIODS = (1.0, 0.55, 0.31)


def wandering_inlet(n: int, dt: float, base_Tpi: float, base_Tui: float, amp_degC: float,
                    period_s: float, rng=None) -> np.ndarray:
    """Slowly wandering inlet temperatures for ``simulate(..., inlet=...)``: array (n, 2) [degC].

    Each inlet (independently) is its base value plus a smooth wander
    ``w(t) = sum_k c_k sin(2 pi t / P_k + phi_k)`` of three sinusoids with
    periods ``P_k = period_s * (1, 0.55, 0.31) * U(0.8, 1.25)``, random phases
    and weights ``c_k ~ U(0.5, 1) / (k + 1)`` (slower components larger), scaled
    so that ``max |w - mean(w)|`` over the record equals ``amp_degC``; the
    record mean of ``w`` is then subtracted, so the wander averages to the
    base value over the whole record (a constant fitted over the record
    should land near the base). The fastest component's period is at least
    ``0.31 * 0.8 * period_s`` (about a quarter of it): with ``period_s`` of
    minutes the wander is far slower than the process (time constants 0.4 and
    3 s), yet fast enough that a constant inlet cannot follow it.

    Parameters
    ----------
    n, dt : int, float
        Samples and sample period [s] (as in the simulated log).
    base_Tpi, base_Tui : float
        Mean inlet temperatures [degC].
    amp_degC : float
        Largest deviation from the mean [degC] (0 = constant inlets).
    period_s : float
        Period of the slowest component [s].
    rng : Generator or int seed, optional
    """
    if n < 1 or dt <= 0 or period_s <= 0 or amp_degC < 0:
        raise ConfigError("wandering_inlet: need n >= 1, dt > 0, period_s > 0, amp_degC >= 0")
    rng = _rng(rng)
    t = np.arange(n) * dt
    out = np.empty((n, 2))
    for j, base in enumerate((base_Tpi, base_Tui)):
        w = np.zeros(n)
        for k, rel in enumerate(_WANDER_PERIODS):
            P = period_s * rel * rng.uniform(0.8, 1.25)
            w += rng.uniform(0.5, 1.0) / (k + 1) * np.sin(2 * np.pi * t / P + rng.uniform(0, 2 * np.pi))
        w -= w.mean()
        peak = float(np.max(np.abs(w))) if n else 0.0
        out[:, j] = base + (w * (amp_degC / peak) if peak > 0 else 0.0)
    return out


def simulate_readings(plant: Plant, commands: np.ndarray, inlet: np.ndarray, dt: float,
                      nsub: int, state: np.ndarray) -> np.ndarray:
    """Noise-free sensor readings (Tpm, Tum) of ``plant`` driven by ``commands``: (n, 2) [degC].

    The simulator's kernel (exact valve ZOH sub-steps, RK4 on the temperatures
    and sensors) without faults, from ``state`` = [X1, X1', X2, X2', Tp, Tu,
    Tpm, Tum] at the first sample, ``nsub`` sub-steps per sample, the valves acting
    on ``commands`` plus their ``pc_offset``, through their characteristic and with their
    dry friction, if any (such a valve starts stuck at ``state``'s travel); used as the
    output-error model of :mod:`rcatool.engine.calibrate`. ``state`` is not modified.
    """
    state = np.array(state, dtype=float)
    aux = np.array([1.0 if has_dry_friction(v) else 0.0 for v in plant.valves] + [0.0, 0.0, 0.0])
    out = _plant_kernel(_acting(plant, np.ascontiguousarray(commands, dtype=float)),
                        np.ascontiguousarray(inlet, dtype=float), float(dt), int(nsub),
                        _valve_array(plant), np.zeros((0, 2), dtype=np.int64), np.zeros((0, 3)),
                        _process_array(plant), state, 0, aux, np.zeros(9), np.zeros(0),
                        np.zeros((0, 2)))
    return out[:, 6:8]
