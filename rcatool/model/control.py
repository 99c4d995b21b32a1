"""Closed-loop operation of the simulated plant: a discrete PI controller and schedules.

Model notes §7 ("Closed loop"): plants run under control; typically a PI controller
holds the process temperature Tp at a set-point by moving the utility valve's
command pc2 from the *measured* Tp, while the process valve follows operator moves.
This module holds what :mod:`rcatool.model.simulate` needs for that:

* :func:`pi_update`, the controller's law (numba-callable), in incremental
  ("velocity") form, which makes clipping the output its anti-windup;
* :func:`pi_tuning`, the default gains, from the plant's linearised model by the
  SIMC rules (Skogestad 2003);
* :func:`parse_schedule` / :func:`schedule_values`, piecewise-constant schedules of
  the set-point [degC] and of the operator's process-valve command [Pa].

Direction of action. The utility fluid is the cold one (Tui < Tp): opening the utility
valve (pc2 up, more Fu) lowers Tu and, through the exchange term ``a (Tu - Tp)``, Tp;
the process gain dTp/dpc2 is negative. The controller is therefore *direct acting*
(ISA sense: the output rises with the measurement): with the error ``e = Tp_meas -
setpoint`` and a positive gain ``kp`` [Pa/K], Tp above its set-point opens the cooling
valve.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rcatool.errors import ConfigError
from rcatool.jit import njit
from rcatool.model.actuator import valve_flow_slope, valve_poles
from rcatool.model.plant import Plant
from rcatool.model.process import process_jacobian, steady_state

__all__ = ["CONTROLLERS", "PITuning", "pi_tuning", "pi_update", "parse_schedule",
           "schedule_values"]

#: Controller kinds of ``rcatool simulate --controller``: ``none`` (open loop), ``pi``.
CONTROLLERS = ("none", "pi")


@njit(cache=True, inline="always")
def pi_update(u_prev, e_prev, e, kp, ti, period, umin, umax):
    """One update of the discrete PI controller in incremental form [Pa].

    ``u_k = clip(u_{k-1} + kp ((e_k - e_{k-1}) + (period / ti) e_k), umin, umax)``:
    the backward-Euler discretisation of ``u = kp (e + (1/ti) int e dt)``
    (Åström & Hägglund 2006, *Advanced PID control*, §3.5 and §13.3, "incremental
    algorithm"). Because the integral lives in the clipped output itself, clipping is
    the anti-windup: at a limit the controller stops integrating, and leaves the limit as
    soon as the error changes sign. ``e`` [K], ``kp`` [Pa/K], ``ti`` and ``period`` [s],
    ``umin``, ``umax`` [Pa].
    """
    u = u_prev + kp * ((e - e_prev) + (period / ti) * e)
    if u < umin:
        u = umin
    elif u > umax:
        u = umax
    return u


@dataclass(frozen=True)
class PITuning:
    """Default PI gains for the Tp loop and the model they come from (:func:`pi_tuning`).

    Attributes
    ----------
    kp : float
        Proportional gain [Pa/K] (positive: direct acting, see the module doc).
    ti : float
        Integral time [s].
    process_gain : float
        Steady-state gain dTp/dpc2 at the nominal operating point [K/Pa] (negative).
    tau : float
        Dominant time constant of the first-order-plus-delay approximation [s].
    theta : float
        Its effective delay [s] (including half the controller period).
    tau_c : float
        SIMC closed-loop time constant [s] (= theta).
    """

    kp: float
    ti: float
    process_gain: float
    tau: float
    theta: float
    tau_c: float

    def to_dict(self) -> dict:
        return {"kp_Pa_per_K": self.kp, "ti_s": self.ti, "process_gain_K_per_Pa": self.process_gain,
                "tau_s": self.tau, "theta_s": self.theta, "tau_c_s": self.tau_c}


def pi_tuning(plant: Plant, period: float) -> PITuning:
    """SIMC PI gains (Skogestad 2003, J. Process Control 13) for Tp by pc2 at the nominal point.

    Model, linearised at the nominal operating point (both valves at their nominal
    command):

    * gain ``K = dTp/dFu * dFu/dpc2`` [K/Pa]: ``dTp/dFu`` by a central difference of the
      steady state of eq. 11 (``process.steady_state``), ``dFu/dpc2 = (dF/dX) Aa / k``
      with the characteristic's local slope dF/dX (``actuator.travel_flow_slope``);
    * lags: the two process poles (eq. 11's Jacobian, 3.07 s and 0.39 s on the pilot),
      the two valve poles (0.245 s and 1.3 ms), the sensor lag ``sensor_tau``; plus the
      controller's sample-and-hold, an effective delay of ``period / 2``;
    * Skogestad's half rule: the largest lag is ``tau``; half the second largest is added
      to it and the other half, the remaining lags and the hold delay form ``theta``.

    SIMC with ``tau_c = theta`` (its recommendation for fast, robust control: gain margin
    about 3, overshoot about 10 % on a set-point step): ``kp = tau / (|K| (tau_c +
    theta))``, ``ti = min(tau, 4 (tau_c + theta))``. On the default pilot with a 1 s period:
    K = -4.29e-6 K/Pa (-0.43 K per 0.1 MPa), tau = 3.26 s, theta = 0.94 s, kp = 4.04e5
    Pa/K, ti = 3.26 s; simulated, a -0.81 K set-point step overshoots by 1.5 % and is
    within 2 % of the step after 10 s (tests/test_closed_loop_sim.py).
    """
    if not period > 0:
        raise ConfigError(f"controller period = {period!r} s: must be > 0")
    proc = plant.process
    vp, vu = plant.valve("process"), plant.valve("utility")
    Fp, Fu = vp.flow_nominal, vu.flow_nominal
    Tp, Tu = steady_state(Fp, Fu, proc)
    d = 1e-4 * Fu
    dTp_dFu = (steady_state(Fp, Fu + d, proc)[0] - steady_state(Fp, Fu - d, proc)[0]) / (2 * d)
    dFu_dpc = float(valve_flow_slope(vu.travel_nominal, vu)) * vu.Aa / vu.k
    K = float(dTp_dFu * dFu_dpc)
    if not (math.isfinite(K) and K != 0.0):
        raise ConfigError("the utility valve has no effect on Tp at the nominal operating point "
                          f"(dTp/dpc2 = {K!r} K/Pa): give --kp and --ti explicitly")
    lags = [-1.0 / float(e.real) for e in np.linalg.eigvals(process_jacobian(Tp, Tu, Fp, Fu, proc))]
    lags += [-1.0 / float(p.real) for p in valve_poles(vu)]
    if proc.sensor_tau > 0:
        lags.append(proc.sensor_tau)
    lags.sort(reverse=True)
    tau = lags[0] + 0.5 * lags[1]
    theta = 0.5 * lags[1] + sum(lags[2:]) + 0.5 * period
    tau_c = theta
    kp = tau / (abs(K) * (tau_c + theta))
    ti = min(tau, 4.0 * (tau_c + theta))
    return PITuning(kp=kp, ti=ti, process_gain=K, tau=tau, theta=theta, tau_c=tau_c)


def parse_schedule(text: str, option: str, unit: str) -> tuple[tuple[float, float], ...]:
    """Parse ``'T0:VALUE,T1:VALUE,...'`` (times [s], values [``unit``]) into ((t, value), ...).

    A bare ``VALUE`` means ``0:VALUE``. Times must be finite and strictly increasing,
    values finite. ``option`` names the option in error messages (ConfigError, exit 2).
    """
    out: list[tuple[float, float]] = []
    items = [p.strip() for p in str(text).split(",") if p.strip()]
    if not items:
        raise ConfigError(f"{option} {text!r}: empty; expected T0:VALUE[,T1:VALUE...] "
                          f"(s:{unit})")
    for item in items:
        parts = item.split(":")
        try:
            if len(parts) == 1:
                t, v = 0.0, float(parts[0])
            elif len(parts) == 2:
                t, v = float(parts[0]), float(parts[1])
            else:
                raise ValueError
        except ValueError:
            raise ConfigError(f"{option} {text!r}: {item!r} is not T:VALUE (s:{unit}), e.g. "
                              f"'0:{'24.8' if unit == 'degC' else '1.2e6'},300:"
                              f"{'24.0' if unit == 'degC' else '1.3e6'}'") from None
        if not (math.isfinite(t) and math.isfinite(v)):
            raise ConfigError(f"{option} {text!r}: {item!r}: expected finite numbers")
        if out and not t > out[-1][0]:
            raise ConfigError(f"{option} {text!r}: times must be strictly increasing "
                              f"({t!r} s after {out[-1][0]!r} s)")
        out.append((t, v))
    return tuple(out)


def schedule_values(schedule, t, default: float) -> np.ndarray:
    """Piecewise-constant schedule at times ``t`` [s]: the value of the last entry whose
    time is <= t, ``default`` before the first entry."""
    t = np.asarray(t, dtype=float)
    out = np.full(t.shape, float(default))
    for t0, v in schedule:
        out[t >= t0] = v
    return out
