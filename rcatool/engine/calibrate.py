"""Plant calibration: fit the model constants that healthy data can identify.

No real plant matches its nominal model: heat-transfer surfaces foul (hA),
valve coefficients differ from the data sheet (Cv), inlet temperatures sit off
their design values, temperature sensors lag and are quantised. A diagnoser
that trusts the nominal model sees that mismatch as a fault. :func:`calibrate`
fits, on logs (or windows of logs) the user declares healthy, the constants
the data can actually determine, and says which it could not.

Method: output-error least squares
----------------------------------
For candidate parameters theta the *whole plant* is replayed from the logged
commands: both valves (eq. 12, exact zero-order-hold sub-steps, as in
:mod:`rcatool.model.simulate` and :mod:`rcatool.model.replay`), both fluid temperatures
coupled through eq. 11 and the first-order sensors, RK4 with 20 ms sub-steps
(:func:`rcatool.model.simulate.simulate_readings`). The simulated readings are
compared with the measured Tp, Tu; no derivative of noisy data is taken and
neither fluid's noisy temperature is used as an input. Each window starts from
its own first samples (a straight-line fit over the first 2 s gives the
reading and its rate; the valve starts at rest at its first command), and the
first ``burn_s`` seconds of every window (the start-up) are left out of the fit.

The parameters (``fit``): ``hA`` [W/K]; the flow gain of each valve, fitted as
its ``Cv`` with dP held (``Cv_process``, ``Cv_utility``); the inlet temperatures
``Tpi``, ``Tui`` [degC] as constants, unless the log has Tpi/Tui columns (then
they are inputs); the sensor time constant ``sensor_tau`` [s] (one for both
sensors, as in :class:`rcatool.model.plant.ProcessParams`); each valve's command
offset ``pc_offset_process``, ``pc_offset_utility`` [Pa] (the actuator acts on
pc + pc_offset: a positioner zero error, or a pneumatic leak already present
in the data). The offset is the one fault parameter the others cannot stand
in for: a pressure-drop or spring change scales the flow as Cv does, a
friction change lags the valve as the sensor lag does, but an offset moves the
flow by the same amount at every command, which a moving command tells from a
gain. Without it, a baseline that holds a leak is fitted as a wrong hA and Cv,
and every later change is judged against that wrong model. Each valve's dry-friction
dead band ``dead_band_process``, ``dead_band_utility`` [% of travel, ``2 Fc / k`` over the
full travel; Fs keeps its ratio to Fc] (model notes §7): a data sheet rarely states it, a
healthy valve has a few tenths of a percent, and a model without it misfits every
command reversal; the moves identify it (the stem stops short by ``Fc / k``).

:func:`calibrate` also checks each valve's declared characteristic
(:func:`characteristic_findings`): refitted with each other characteristic, a clearly
better fit is reported ("the flow gain varies with travel as an equal-percentage valve
would; the plant file says linear"). The self-calibration does not (it is a short
baseline, and the check costs a refit per alternative).

Noise and uncertainty: a first fit weights each fluid by a difference-based
noise level; the residual of that fit gives each fluid's noise model (AR
coefficients by :func:`rcatool.diagnosis.fits.fit_ar`, order by BIC, and the
innovation std); the final fit minimises the AR-whitened residuals (feasible
generalised least squares), so coloured noise and slow unmodelled wander do
not make the uncertainties over-confident. The 1-sigma uncertainties are the
square roots of the diagonal of ``s^2 (J^T J)^-1``, J the Jacobian of the
whitened, noise-normalised residuals (forward differences of the replay) and
``s^2`` their mean square (Gauss-Newton / Fisher information; Bard 1974,
*Nonlinear Parameter Estimation*, ch. 7).

Identifiability
---------------
A first pass fits all candidates with a weak prior (so that directions the
data do not determine stay finite); at its result the whitened Fisher
information of all candidates is examined, and parameters are removed one at
a time, worst first, while any is *not identifiable*:

* its 1-sigma uncertainty exceeds ``max_rel_std`` (default 0.5) times its
  prior uncertainty :data:`PRIOR_SD` (10 % for hA and each Cv, 1 K for an
  inlet temperature, 0.5 s for the sensor lag, 2 % of the nominal command for
  an offset): the data would not even halve
  what is known before calibration, so substituting the fit could make the
  model worse; or
* it is correlated with another remaining parameter by ``|rho| > max_corr``
  (default 0.999: the marginal uncertainty is then over 20 times the
  conditional one, and any model error is amplified as much along the poorly
  determined direction). The default is not 0.99 because the process valve's
  flow gain and Tpi are physically correlated by 0.98-0.99 even on well
  excited logs (the heat the process fluid brings is ``Fp (Tpi - Tp)``, and Tp
  moves by only a few % of the 50 K drive), while both are still determined to
  about 1 % and 0.3-1 K.

The remaining set is then fitted without prior; at the result the test is
repeated on it (a parameter failing now is removed and the set refitted).
A removed parameter is held at its nominal value and reported with the reason.
With constant commands the readings sit at one steady state, which is two
numbers (Tp, Tu) for five unknowns: hA, the two flow gains and the two inlet
temperatures are nearly collinear and the sensor lag has no effect at all, so
the calibration fits at most two of them and says the others could not be
identified. With moving commands (steps, PRBS, a controller at work) the
steady states at several operating points fix the ratios gain/hA and the
inlets, and the transients fix the overall scale and the sensor lag.

The reported 1-sigma of a fitted parameter includes the prior uncertainty of
the held ones, propagated through the regression of the fitted on the held
parameters (``B = -(Jf^T Jf)^-1 Jf^T Jh``, ``cov = cov_given_held + B P B^T``,
P = diag(PRIOR_SD^2)). A fitted parameter whose 1-sigma then exceeds the
limit is an *effective* value (status ``conditional``, not identifiable): with
its collinear partners held at nominal it absorbs their error, which keeps the
model consistent with the data (what the diagnosis needs), but its drift from
nominal is not interpreted.

Result: :class:`Calibration` (``.plant`` carries the fitted values and a
``[calibration]`` table with the provenance; ``.to_toml()`` writes a plant file
that :func:`rcatool.model.plant.load_plant` reads back).
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import hashlib
import math
import numbers
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from rcatool.engine.inlet_wander import InletWander
from rcatool.errors import ConfigError, InputError
from rcatool.model.friction import (DEAD_BAND_HEALTHY_PERCENT, coulomb_from_dead_band,
                                    dead_band_percent, friction_ratio, with_dead_band,
                                    with_stiction)
from rcatool.model.plant import DATASHEET_SD, Plant, default_plant, load_plant, plant_to_toml
from rcatool.signal.noise import robust_spread

__all__ = ["Calibration", "calibrate", "self_calibrate", "PARAMETERS", "FIT_GROUPS",
           "DEFAULT_FIT", "PRIOR_SD", "MAX_REL_STD", "MAX_CORR", "DRIFT_WARN_PCT",
           "valve_friction"]

#: Fitted parameters, in the internal order: name -> (plant key, unit, meaning).
PARAMETERS: dict[str, tuple[str, str, str]] = {
    "hA": ("process.hA", "W/K", "overall heat-transfer coefficient x area"),
    "Cv_process": ("valves.process.Cv", "m^3/(s Pa^0.5)",
                   "process-valve coefficient (flow gain Cv sqrt(dP/sg), dP held)"),
    "Cv_utility": ("valves.utility.Cv", "m^3/(s Pa^0.5)",
                   "utility-valve coefficient (flow gain Cv sqrt(dP/sg), dP held)"),
    "Tpi": ("process.Tpi", "degC", "process inlet temperature (constant)"),
    "Tui": ("process.Tui", "degC", "utility inlet temperature (constant)"),
    "sensor_tau": ("process.sensor_tau", "s", "temperature-sensor time constant"),
    "pc_offset_process": ("valves.process.pc_offset", "Pa",
                          "process-valve command offset (positioner zero error, or a leak)"),
    "pc_offset_utility": ("valves.utility.pc_offset", "Pa",
                          "utility-valve command offset (positioner zero error, or a leak)"),
    "dead_band_process": ("valves.process.coulomb_friction", "%",
                          "process-valve dry-friction dead band 2 Fc / k in % of travel"),
    "dead_band_utility": ("valves.utility.coulomb_friction", "%",
                          "utility-valve dry-friction dead band 2 Fc / k in % of travel"),
    "friction_ratio_process": ("valves.process.static_friction", "-",
                               "process-valve static over Coulomb friction Fs / Fc (breakaway "
                               "jump (Fs - Fc) / k)"),
    "friction_ratio_utility": ("valves.utility.static_friction", "-",
                               "utility-valve static over Coulomb friction Fs / Fc (breakaway "
                               "jump (Fs - Fc) / k)"),
}
_NAMES = tuple(PARAMETERS)
#: Names accepted in ``fit`` and the parameters they stand for.
FIT_GROUPS: dict[str, tuple[str, ...]] = {
    "hA": ("hA",), "flow_gain": ("Cv_process", "Cv_utility"), "Cv": ("Cv_process", "Cv_utility"),
    "flow_gain.process": ("Cv_process",), "flow_gain.utility": ("Cv_utility",),
    "Cv_process": ("Cv_process",), "Cv_utility": ("Cv_utility",),
    "inlet": ("Tpi", "Tui"), "Tpi": ("Tpi",), "Tui": ("Tui",), "sensor_tau": ("sensor_tau",),
    "pc_offset": ("pc_offset_process", "pc_offset_utility"),
    "pc_offset.process": ("pc_offset_process",), "pc_offset.utility": ("pc_offset_utility",),
    "pc_offset_process": ("pc_offset_process",), "pc_offset_utility": ("pc_offset_utility",),
    "dead_band": ("dead_band_process", "dead_band_utility"),
    "dead_band.process": ("dead_band_process",), "dead_band.utility": ("dead_band_utility",),
    "dead_band_process": ("dead_band_process",), "dead_band_utility": ("dead_band_utility",),
    "friction_ratio": ("friction_ratio_process", "friction_ratio_utility"),
    "friction_ratio.process": ("friction_ratio_process",),
    "friction_ratio.utility": ("friction_ratio_utility",),
    "friction_ratio_process": ("friction_ratio_process",),
    "friction_ratio_utility": ("friction_ratio_utility",),
}
DEFAULT_FIT = ("hA", "flow_gain", "inlet", "sensor_tau", "pc_offset", "dead_band",
               "friction_ratio")

#: Typical uncertainty of a nominal value before calibration: relative for hA (fouling) and
#: Cv (data-sheet tolerance), K for the inlet temperatures, s for the sensor lag, a
#: fraction of the valve's nominal command for a command offset.
PRIOR_SD: dict[str, float] = {"hA": DATASHEET_SD["hA"], "Cv_process": DATASHEET_SD["Cv"],
                              "Cv_utility": DATASHEET_SD["Cv"], "Tpi": DATASHEET_SD["inlet"],
                              "Tui": DATASHEET_SD["inlet"], "sensor_tau": DATASHEET_SD["sensor_tau"],
                              "pc_offset_process": DATASHEET_SD["pc_offset"],
                              "pc_offset_utility": DATASHEET_SD["pc_offset"],
                              "dead_band_process": DATASHEET_SD["dead_band"],
                              "dead_band_utility": DATASHEET_SD["dead_band"],
                              "friction_ratio_process": DATASHEET_SD["friction_ratio"],
                              "friction_ratio_utility": DATASHEET_SD["friction_ratio"]}
#: A parameter whose 1-sigma uncertainty from the data exceeds this fraction of its
#: PRIOR_SD is not identifiable (the data would not even halve what is known already) ...
MAX_REL_STD = 0.5
#: ... nor one correlated with another remaining parameter by more than this.
MAX_CORR = 0.9999
#: A fitted hA or Cv further than this from nominal [%] raises a drift warning.
DRIFT_WARN_PCT = 10.0
#: A fitted command offset beyond this [% of the nominal command] raises a drift warning
#: (a leak of the fault catalog's smallest size, model.md sec. 3).
DRIFT_WARN_OFFSET_PCT = 3.0
#: A fitted inlet temperature further than this from nominal [K] raises a drift warning.
DRIFT_WARN_INLET_K = 2.0
#: A fitted sensor lag above this [s] raises a warning.
DRIFT_WARN_TAU_S = 3.0
#: Largest dead band the fit may reach [% of travel] (beyond it the stem barely moves).
_DEAD_BAND_MAX = 20.0
#: Largest Fs / Fc the fit may reach [-] (packings measure 1-2).
_RATIO_MAX = 5.0
#: Replay integration step [s] (exact valve + RK4; at 50 ms the replayed readings of the
#: pilot differ from the 2 ms simulator by < 1e-5 K, far below any sensor noise).
REPLAY_STEP_S = 0.05
#: Start-up left out of each window [s] (at most a fifth of the window).
BURN_S = 10.0
#: Shortest usable window [s].
MIN_WINDOW_S = 20.0
#: Span of the straight-line fit that starts each window [s].
INIT_FIT_S = 2.0

_TAU_MAX = 10.0
#: Sensor lags below this [s] are not replayed: the fit interpolates between the ideal
#: sensor and this lag (``_Problem.readings``), and a plant file gets an ideal sensor (the
#: RK4 sub-step of a replay must stay well below the sensor's time constant; 50 ms is
#: invisible at 10 Hz).
TAU_MIN_S = 0.05
_SCHEMA = "rcatool.calibration/1"


# =========================================================================
# Result
# =========================================================================
@dataclass(frozen=True)
class Calibration:
    """Result of :func:`calibrate` / :func:`self_calibrate`.

    Attributes
    ----------
    plant : Plant
        The nominal plant with the fitted values substituted, its
        ``calibration`` table filled with the provenance (sources with sha256,
        windows, date, tool version, every parameter with std/identifiable/drift,
        the noise model, the drift warnings).
    nominal : Plant
        The plant the calibration started from.
    parameters : list of dict
        One per candidate parameter: ``name``, ``key`` (plant key), ``unit``,
        ``nominal``, ``value`` (the value now in ``plant``), ``std`` (1-sigma,
        None when held), ``identifiable`` (bool), ``fitted`` (bool),
        ``conditional`` (bool: fitted with a collinear partner held at nominal),
        ``status`` (``fitted``, ``conditional``, ``held``, ``logged``,
        ``not requested``), ``drift`` (value - nominal, in unit), ``drift_pct``
        (hA, Cv, sensor_tau with nominal > 0; else None), ``reason`` (str).
    noise : dict
        Per fluid ``"Tp"``, ``"Tu"``: ``std`` [K] (residual std after the fit),
        ``ar`` (AR coefficients phi of ``r[n] = sum phi_k r[n-k] + w[n]``),
        ``innovation_std`` [K] (std of w), ``rms_nominal`` [K] (residual RMS of
        the nominal model over the same samples).
    drift_warnings : list of str
    warnings : list of str
        Notes on the data (windows dropped or split, etc.).
    sources : list of dict
        ``path``, ``sha256`` (file) or ``data_sha256`` (in-memory data).
    windows : list of dict
        ``source`` (index), ``start_s``, ``stop_s`` actually fitted.
    """

    plant: Plant
    nominal: Plant
    parameters: list[dict]
    noise: dict[str, dict]
    drift_warnings: list[str]
    warnings: list[str] = field(default_factory=list)
    sources: list[dict] = field(default_factory=list)
    windows: list[dict] = field(default_factory=list)
    samples: int = 0

    def parameter(self, name: str) -> dict:
        """The entry of :attr:`parameters` called ``name``."""
        for p in self.parameters:
            if p["name"] == name:
                return p
        raise KeyError(name)

    @property
    def fitted(self) -> list[str]:
        """Names of the parameters whose fitted value was substituted."""
        return [p["name"] for p in self.parameters if p["fitted"]]

    @property
    def identifiable(self) -> list[str]:
        """Names of the parameters the data identified (unconditionally)."""
        return [p["name"] for p in self.parameters if p["identifiable"]]

    def to_toml(self) -> str:
        """The calibrated plant as TOML that :func:`rcatool.model.plant.load_plant` reads back."""
        return plant_to_toml(self.plant)

    def write(self, path: str | Path) -> Path:
        """Write :meth:`to_toml` to ``path`` (atomically); returns the path."""
        from rcatool.atomic import atomic_write_text
        path = Path(path)
        atomic_write_text(path, self.to_toml())
        return path

    def summary_text(self) -> str:
        """A table for a person: each parameter's nominal and fitted value, std, drift, status."""
        lines = [f"Calibration of plant {self.nominal.name!r} on {self.samples} samples "
                 f"({len(self.windows)} window(s) from {len(self.sources)} source(s))", ""]
        wn = max(11, *(len(p["name"]) for p in self.parameters))
        head = f"{'parameter':<{wn}} {'unit':<15} {'nominal':>12} {'value':>12} {'1-sigma':>10} " \
               f"{'drift':>8}  status"
        lines += [head, "-" * len(head)]
        reasons = []
        for p in self.parameters:
            std = "-" if p["std"] is None else _fmt(p["std"])
            if p["drift_pct"] is not None:
                drift = f"{p['drift_pct']:+.1f}%"
            elif p["unit"] in ("degC", "s", "%"):
                drift = f"{p['drift']:+.3f}"
            else:
                drift = "-"
            lines.append(f"{p['name']:<{wn}} {p['unit']:<15} {_fmt(p['nominal']):>12} "
                         f"{_fmt(p['value']):>12} {std:>10} {drift:>8}  {p['status']}")
            if p["reason"] and not p["reason"].startswith("1-sigma includes"):
                reasons.append(f"  {p['name']}: {p['reason']}")
        held = [p["name"] for p in self.parameters if p["status"] == "held"]
        if held and any(p["status"] == "fitted" for p in self.parameters):
            reasons.append(f"  (each fitted 1-sigma includes the prior uncertainty of the held "
                           f"{', '.join(held)})")
        if reasons:
            lines += ["", "Why:"] + reasons
        lines += ["", "Measurement noise (residual of the fitted model):"]
        for name, nz in self.noise.items():
            ar = ", ".join(f"{c:.3f}" for c in nz["ar"]) or "white"
            lines.append(f"  {name}: std {nz['std']:.4f} K (nominal model: {nz['rms_nominal']:.4f}"
                         f" K), innovation std {nz['innovation_std']:.4f} K, AR [{ar}]")
        if self.drift_warnings:
            lines += ["", "Drift warnings:"] + [f"  - {w}" for w in self.drift_warnings]
        if self.warnings:
            lines += ["", "Notes:"] + [f"  - {w}" for w in self.warnings]
        return "\n".join(lines) + "\n"


def _fmt(v: float) -> str:
    if v is None or not math.isfinite(v):
        return str(v)
    if v != 0 and (abs(v) < 1e-3 or abs(v) >= 1e5):
        return f"{v:.5g}"
    return f"{v:.5g}" if abs(v) >= 1 else f"{v:.4f}"


# =========================================================================
# Windows
# =========================================================================
@dataclass
class _Window:
    source: int
    a: int
    b: int
    dt: float
    nsub: int
    ramp: bool              # commands in a straight line between samples (command_ramps)
    burn: int
    pc: np.ndarray          # (n, 2) [Pa]
    y: np.ndarray           # (n, 2) measured Tp, Tu [degC], NaN = missing
    tin: np.ndarray         # (n, 2) logged inlet (NaN columns when not logged)
    logged: tuple[bool, bool]
    y0: np.ndarray          # (2,) reading at the first sample
    dy0: np.ndarray         # (2,) its rate [K/s]
    t0: float
    t1: float


def _line_start(y: np.ndarray, dt: float) -> tuple[float, float]:
    """Value and rate at the first sample from a straight line over the first INIT_FIT_S."""
    m = max(3, min(int(round(INIT_FIT_S / dt)), y.size // 4))
    seg = y[:m]
    ok = np.isfinite(seg)
    if ok.sum() < 2:
        v = y[np.isfinite(y)]
        return (float(v[0]) if v.size else float("nan")), 0.0
    t = np.arange(m)[ok] * dt
    slope, icpt = np.polyfit(t, seg[ok], 1)
    return float(icpt), float(slope)


def _runs(ok: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) runs of True."""
    d = np.diff(np.concatenate([[0], ok.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def _make_windows(k: int, log, ranges: list[tuple[int, int]], burn_s: float,
                  notes: list[str], command_timing: str) -> list[_Window]:
    from rcatool.model.replay import command_ramps
    dt = float(log.dt)
    nsub = max(1, int(math.ceil(dt / REPLAY_STEP_S - 1e-9)))
    ramp = command_ramps(command_timing, dt)
    pc = np.column_stack([log.signals["pc1"], log.signals["pc2"]])
    y = np.column_stack([log.signals["Tp"], log.signals["Tu"]])
    n = len(log)
    tin = np.full((n, 2), np.nan)
    for j, name in enumerate(("Tpi", "Tui")):
        if name in log.signals:
            tin[:, j] = log.signals[name]
    segs = [tuple(s) for s in (log.segments or [(0, n)])]
    label = log.path or f"source {k}"
    out = []
    min_n = int(math.ceil(MIN_WINDOW_S / dt))
    for a0, b0 in ranges:
        pieces = []
        for sa, sb in segs:
            a, b = max(a0, sa), min(b0, sb)
            if b - a <= 0:
                continue
            good = np.all(np.isfinite(pc[a:b]), axis=1)
            pieces += [(a + ra, a + rb) for ra, rb in _runs(good)]
        if len(pieces) > 1:
            notes.append(f"{label}: window {log.time_s[a0]:.1f}-{log.time_s[b0 - 1]:.1f} s split "
                         f"into {len(pieces)} parts at gaps / missing commands")
        for a, b in pieces:
            if b - a < min_n:
                notes.append(f"{label}: part {log.time_s[a]:.1f}-{log.time_s[b - 1]:.1f} s is "
                             f"shorter than {MIN_WINDOW_S:g} s; not used")
                continue
            yy = y[a:b].copy()
            if np.count_nonzero(np.isfinite(yy).all(axis=1)) < min_n // 2:
                notes.append(f"{label}: part {log.time_s[a]:.1f}-{log.time_s[b - 1]:.1f} s has "
                             "too few valid temperatures; not used")
                continue
            ti = tin[a:b].copy()
            logged = []
            for j in range(2):
                col = ti[:, j]
                fin = np.isfinite(col)
                use = fin.mean() > 0.9
                if use and not fin.all():
                    idx = np.arange(col.size)
                    col[~fin] = np.interp(idx[~fin], idx[fin], col[fin])
                logged.append(bool(use))
                if not use:
                    ti[:, j] = np.nan
            starts = [_line_start(yy[:, j], dt) for j in range(2)]
            burn = min(int(round(burn_s / dt)), (b - a) // 5)
            out.append(_Window(source=k, a=a, b=b, dt=dt, nsub=nsub, ramp=ramp, burn=burn,
                               pc=np.ascontiguousarray(pc[a:b]), y=yy, tin=ti,
                               logged=(logged[0], logged[1]),
                               y0=np.array([s[0] for s in starts]),
                               dy0=np.array([s[1] for s in starts]),
                               t0=float(log.time_s[a]), t1=float(log.time_s[b - 1])))
    return out


# =========================================================================
# Model and residuals
# =========================================================================
class _Problem:
    """Output-error residuals of all windows as a function of the 12-vector theta.

    theta = [hA/hA0, Cv1/Cv1_0, Cv2/Cv2_0, Tpi, Tui, sensor_tau, off1, off2, db1, db2, fr1,
    fr2], off_i valve i's command offset as a fraction of its nominal command, db_i its
    dry-friction dead band ``2 Fc / k`` in % of travel, fr_i its ratio Fs / Fc
    (:func:`valve_friction`).
    """

    def __init__(self, plant: Plant, windows: list[_Window]):
        self.plant = plant
        self.windows = windows
        proc = plant.process
        self.theta0 = np.array([1.0, 1.0, 1.0, proc.Tpi, proc.Tui, proc.sensor_tau,
                                *(v.pc_offset / v.pc_nominal for v in plant.valves),
                                *(dead_band_percent(v) for v in plant.valves),
                                *(friction_ratio(v) for v in plant.valves)])
        self.phi = [np.zeros(0), np.zeros(0)]
        self.sigma = np.array([_diff_noise(windows, 0), _diff_noise(windows, 1)])
        self.nfev = 0
        self.wander: InletWander | None = None
        self.fit_wander(self.theta0)

    def plant_at(self, theta) -> Plant:
        p = self.plant
        # plain floats: plant_to_toml writes repr(), and numpy 2 spells np.float64(...)
        proc = dataclasses.replace(p.process, hA=float(p.process.hA * theta[0]),
                                   Tpi=float(theta[3]), Tui=float(theta[4]),
                                   sensor_tau=_tau_eff(theta[5]))
        valves = tuple(dataclasses.replace(v, Cv=float(v.Cv * theta[1 + i]),
                                           pc_offset=float(v.pc_nominal * theta[6 + i]),
                                           **valve_friction(v, theta[8 + i], theta[10 + i]))
                       for i, v in enumerate(p.valves))
        return dataclasses.replace(p, process=proc, valves=valves)

    def readings(self, theta, w: _Window) -> np.ndarray:
        """Replayed sensor readings (n, 2) of window w at theta [degC].

        A lag below ``TAU_MIN_S`` is not replayed (the RK4 sub-step would have
        to shrink with it); there the readings are interpolated linearly in
        tau between the ideal sensor and ``TAU_MIN_S``. That is the lag's
        first-order effect, ``y = T - tau dT/dt + O(tau^2)``, so the cost is
        continuous and smooth down to tau = 0 and an ideal sensor is fitted
        as one (a lower bound at ``TAU_MIN_S`` biased hA and Cv by ~2 %,
        compensating for a lag that was not there).
        """
        tau = float(theta[5])
        if 0.0 < tau < TAU_MIN_S:
            y0 = self._readings(theta, w, 0.0)
            y1 = self._readings(theta, w, TAU_MIN_S)
            return y0 + (tau / TAU_MIN_S) * (y1 - y0)
        return self._readings(theta, w, max(tau, 0.0))

    def _readings(self, theta, w: _Window, tau: float) -> np.ndarray:
        from rcatool.model.actuator import characteristic_args
        from rcatool.model.friction import friction_args, initially_stuck
        from rcatool.model.replay import replay_plant
        proc = self.plant.process
        tin = w.tin.copy()
        for j in range(2):
            if not w.logged[j]:
                tin[:, j] = theta[3 + j]
        # the valves with theta's dead band (the characteristic as the plant has it)
        valves = [dataclasses.replace(v, **valve_friction(v, theta[8 + i], theta[10 + i]))
                  for i, v in enumerate(self.plant.valves)]
        # per valve [m, mu, k, Aa, flow gain, X_full, code, R, Fc, Fs, v_eps]
        # (replay.VPAR_COLUMNS)
        vpar = np.array([[v.m, v.mu, v.k, v.Aa, v.Cv * math.sqrt(v.dP / v.sg) * theta[1 + i],
                          *characteristic_args(v), *friction_args(v)]
                         for i, v in enumerate(valves)])
        pc = w.pc + np.array([v.pc_nominal * theta[6 + i] for i, v in enumerate(valves)])
        # steady travel of the first command, at rest: a valve with dry friction starts stuck
        x0 = np.array([valves[0].Aa * pc[0, 0] / valves[0].k, 0.0,
                       valves[1].Aa * pc[0, 1] / valves[1].k, 0.0,
                       float(initially_stuck(valves[0], 0.0)),
                       float(initially_stuck(valves[1], 0.0))])
        T0 = np.array([w.y0[0] + tau * w.dy0[0], w.y0[1] + tau * w.dy0[1], w.y0[0], w.y0[1]])
        self.nfev += 1
        return replay_plant(vpar, w.dt, w.nsub, pc, w.ramp, tin, x0, T0, proc.Vp, proc.Vu,
                            proc.a * theta[0], proc.b * theta[0], tau)

    def raw_residuals(self, theta) -> list[np.ndarray]:
        """Per window (n, 2) measured - simulated, NaN over the burn-in and missing samples."""
        out = []
        for w in self.windows:
            r = w.y - self.readings(theta, w)
            r[: w.burn] = np.nan
            out.append(r)
        return out

    def residuals(self, theta) -> np.ndarray:
        """Whitened, noise-normalised residual vector (fixed length; invalid samples 0), the
        unlogged inlets' wander taken out (:class:`rcatool.engine.inlet_wander.InletWander`):
        its squared norm is ``-2 ln L`` up to a constant."""
        v = self._whitened(self.raw_residuals(theta))
        return self.wander.apply(v) if self.wander is not None else v

    def _whitened(self, raw: list[np.ndarray]) -> np.ndarray:
        from rcatool.signal.noise import whitened
        parts = []
        for r in raw:
            for j in range(2):
                if self.phi[j].size:
                    wr, ok = whitened(np.ascontiguousarray(r[:, j]), self.phi[j])
                else:
                    wr, ok = r[:, j], np.isfinite(r[:, j])
                parts.append(np.where(ok, wr, 0.0) / self.sigma[j])
        return np.concatenate(parts)

    def fit_wander(self, theta) -> None:
        """The wander nuisance of the unlogged inlets at theta with the current noise model:
        the readings' response to +1 K of each unlogged inlet (exact: they are linear in
        it), one replay per window and inlet."""
        responses, valid = [], []
        for w in self.windows:
            y0 = self.readings(theta, w)
            r = w.y - y0
            r[: w.burn] = np.nan
            valid.append(np.isfinite(r))
            free = [j for j in range(2) if not w.logged[j]]
            cols = []
            for j in free:
                t = np.array(theta, dtype=float)
                t[3 + j] += 1.0
                cols.append(self.readings(t, w) - y0)
            responses.append(np.stack(cols, axis=2) if cols else None)
        self.wander = InletWander.build(responses, valid, [w.dt for w in self.windows],
                                        self.phi, self.sigma)

    def jacobian(self, theta, idx: Sequence[int], r0=None) -> np.ndarray:
        r0 = self.residuals(theta) if r0 is None else r0
        J = np.empty((r0.size, len(idx)))
        for c, i in enumerate(idx):
            h = _STEP[i]
            t = theta.copy()
            if t[i] + h > _HI[i]:     # at an upper bound (the lag's, a dead band's): backward
                h = -h
            t[i] += h
            J[:, c] = (self.residuals(t) - r0) / h
        return J

    def fit_noise(self, theta) -> None:
        """AR model and innovation std of each fluid's residual at theta, the inlets' most
        likely wander removed first (it is a nuisance, not noise); then the wander nuisance
        rebuilt with that noise model."""
        from rcatool.signal.noise import fit_ar, whitened
        raw = self.raw_residuals(theta)
        if self.wander is not None and self.wander.blocks:
            eff = self.wander.estimate(self._whitened(raw))
            raw = [r - e for r, e in zip(raw, eff)]
        for j in range(2):
            r = _joined(raw, j)
            phi = fit_ar(r)
            if phi.size:
                wr, ok = whitened(np.ascontiguousarray(r), phi)
                wr = wr[ok]
            else:
                wr = r[np.isfinite(r)] - np.nanmean(r)
            self.phi[j] = phi
            self.sigma[j] = max(float(np.std(wr)), 1e-9)
        self.fit_wander(theta)

    def noise_summary(self, theta) -> dict:
        raw = self.raw_residuals(theta)
        nom = self.raw_residuals(self.theta0)
        out = {}
        for j, name in enumerate(("Tp", "Tu")):
            r = _joined(raw, j)
            rn = _joined(nom, j)
            out[name] = {"std": float(np.nanstd(r)), "ar": [float(c) for c in self.phi[j]],
                         "innovation_std": float(self.sigma[j]),
                         "rms_nominal": float(np.sqrt(np.nanmean(rn ** 2)))}
        return out


def valve_friction(valve, dead_band_pct: float, ratio: float | None = None) -> dict[str, float]:
    """The dry friction giving ``valve`` a dead band of ``dead_band_pct`` [% of travel], as
    ValveParams fields: ``Fc = k X_full dead_band / 200``
    (:func:`rcatool.model.friction.coulomb_from_dead_band`) and ``Fs = ratio Fc`` (``ratio``
    at least 1: static friction is never below Coulomb friction, model notes §7); with
    ``ratio`` None, Fs as a stiction change of Fc leaves it
    (:func:`rcatool.model.friction.with_stiction`)."""
    band = max(float(dead_band_pct), 0.0)
    if ratio is not None:
        w = with_dead_band(valve, band, ratio)
    else:
        w = with_stiction(valve, coulomb_from_dead_band(valve, band) - valve.coulomb_friction)
    return {"coulomb_friction": w.coulomb_friction, "static_friction": w.static_friction}


def _tau_eff(tau: float) -> float:
    """Sensor lag actually replayed: 0 below TAU_MIN_S."""
    tau = float(tau)
    return tau if tau >= TAU_MIN_S else 0.0


#: Finite-difference steps of theta's components.
_STEP = np.array([1e-4, 1e-4, 1e-4, 1e-3, 1e-3, 1e-3, 1e-4, 1e-4, 1e-2, 1e-2, 2e-2, 2e-2])


def _joined(raw: list[np.ndarray], j: int) -> np.ndarray:
    """Residual column j of all windows, separated by NaN runs (no AR lag spans two windows)."""
    from rcatool.signal.noise import MAX_AR_ORDER
    gap = np.full(MAX_AR_ORDER + 2, np.nan)
    parts = []
    for r in raw:
        parts += [r[:, j], gap]
    return np.concatenate(parts[:-1]) if parts else np.zeros(0)


def _diff_noise(windows: list[_Window], j: int) -> float:
    """Robust white-noise level of reading j from first differences [K] (first-pass weight)."""
    d = np.concatenate([np.diff(w.y[:, j]) for w in windows])
    d = d[np.isfinite(d)]
    if d.size < 10:
        return 0.05
    s = robust_spread(d) / math.sqrt(2.0)
    if s <= 0:
        s = float(np.std(d)) / math.sqrt(2.0)
    return max(s, 1e-4)


# =========================================================================
# Identifiability
# =========================================================================
def _covariance(J: np.ndarray, s2: float = 1.0):
    """Covariance s2 (J^T J)^-1 (eigenvalue-floored), std and correlation matrix."""
    F = J.T @ J
    d = np.sqrt(np.diag(F))
    dd = np.where(d > 0, d, 1.0)
    Fn = F / np.outer(dd, dd)
    lam, V = np.linalg.eigh(Fn)
    floor = max(float(lam.max()), 1e-300) * 1e-15
    Cn = (V / np.maximum(lam, floor)) @ V.T
    cov = s2 * Cn / np.outer(dd, dd)
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    std = np.where(d > 0, std, np.inf)
    cs = np.sqrt(np.maximum(np.diag(Cn), 1e-300))
    corr = Cn / np.outer(cs, cs)
    return cov, std, corr


#: Block length of the batch-means (cluster-robust) covariance [s].
ROBUST_BLOCK_S = 10.0


def _robust_inflation(cov: np.ndarray, J: np.ndarray, r: np.ndarray,
                      windows: list[_Window]) -> np.ndarray:
    """``cov`` with each variance raised to its batch-means (sandwich) estimate, if larger.

    The classical ``s2 (J^T J)^-1`` assumes the whitened residual is white. A
    slow input the model holds constant -- an unlogged inlet temperature that
    wanders during the window -- leaves low-frequency residual the AR model
    does not whiten, and the classical std is then too small (measured: a
    150-s baseline put Tui 0.33 K off with a std of 0.09 K). The sandwich
    ``A^-1 (sum_b g_b g_b^T) A^-1``, ``A = J^T J``, ``g_b = J_b^T r_b`` over
    blocks of ROBUST_BLOCK_S (both fluids' samples of a block together; White
    1980, batch means) counts that correlation. Each parameter's variance is
    scaled up to it when larger (never down), keeping the correlation
    structure: ``cov' = D cov D``, ``D = diag(sqrt(max(1, sand_ii / cov_ii)))``.
    """
    ids = []
    off = 0
    for w in windows:
        n = w.y.shape[0]
        L = max(1, int(round(ROBUST_BLOCK_S / w.dt)))
        blk = off + np.arange(n) // L
        ids += [blk, blk]                   # fluid 0 then fluid 1 (layout of residuals())
        off = int(blk[-1]) + 1 if n else off
    ids = np.concatenate(ids) if ids else np.zeros(0, dtype=int)
    if ids.size != r.size or off < 4:
        return cov
    G = np.zeros((off, J.shape[1]))
    np.add.at(G, ids, J * r[:, None])
    A = J.T @ J
    try:
        Ai = np.linalg.inv(A)
    except np.linalg.LinAlgError:
        return cov
    sand = Ai @ (G.T @ G) @ Ai * (off / max(off - J.shape[1], 1))
    var = np.diag(cov)
    f = np.where(var > 0, np.diag(sand) / np.where(var > 0, var, 1.0), 1.0)
    d = np.sqrt(np.maximum(1.0, f))
    return cov * np.outer(d, d)


def _scales(prior_sd: np.ndarray, max_rel_std: float) -> np.ndarray:
    """Largest acceptable 1-sigma of each theta component: max_rel_std x the prior uncertainty."""
    return max_rel_std * prior_sd


def _select(J: np.ndarray, cand: list[int], scale: np.ndarray, s2: float, max_corr: float):
    """Greedy removal of non-identifiable parameters; returns (kept, {index: reason})."""
    kept = list(cand)
    cols = {i: c for c, i in enumerate(cand)}
    dropped: dict[int, str] = {}
    while kept:
        Jk = J[:, [cols[i] for i in kept]]
        _, std, corr = _covariance(Jk, s2)
        ratio = std / scale[kept]
        worst, why = None, ""
        bad = []
        for c, i in enumerate(kept):
            others = [(abs(corr[c, e]), kept[e]) for e in range(len(kept)) if e != c]
            rho, partner = max(others) if others else (0.0, None)
            if not np.isfinite(std[c]):
                bad.append((math.inf, i, "it has no effect on the readings in these windows"))
            elif ratio[c] > 1.0:
                bad.append((ratio[c], i, f"its 1-sigma uncertainty would be {_std_text(i, std[c])}, "
                                         f"more than the limit {_std_text(i, scale[i])}: the data "
                                         "add little to the nominal value"))
            elif rho > max_corr:
                bad.append((ratio[c], i, f"it is collinear with {_NAMES[partner]} "
                                         f"(|rho| = {rho:.4f} > {max_corr:g}): the data fix only a "
                                         "combination of the two"))
        if not bad:
            break
        bad.sort(key=lambda t: (-t[0], _DROP_ORDER.index(t[1])))
        _, worst, why = bad[0]
        dropped[worst] = why
        kept.remove(worst)
    return kept, dropped


#: Tie-break of the removal (first = removed first).
_DROP_ORDER = [11, 10, 9, 8, 7, 6, 5, 0, 4, 3, 2, 1]


def _std_text(i: int, v: float) -> str:
    if i >= 10:
        return f"{v:.2g}" if math.isfinite(v) else "unbounded"
    if i >= 8:
        return f"{v:.2g} % of travel" if math.isfinite(v) else "unbounded"
    if i < 3 or i >= 6:
        what = " of the nominal command" if i >= 6 else ""
        return f"{100 * v:.0f} %{what}" if math.isfinite(v) else "unbounded"
    return f"{v:.3g} {'s' if i == 5 else 'K'}"


# =========================================================================
# Fitting
# =========================================================================
_LO = np.array([0.2, 0.2, 0.2, -np.inf, -np.inf, 0.0, -0.5, -0.5, 0.0, 0.0, 1.0, 1.0])
_HI = np.array([5.0, 5.0, 5.0, np.inf, np.inf, _TAU_MAX, 0.5, 0.5, _DEAD_BAND_MAX,
                _DEAD_BAND_MAX, _RATIO_MAX, _RATIO_MAX])
_XSCALE = np.array([0.05, 0.05, 0.05, 0.5, 0.5, 0.3, 0.05, 0.05, 0.3, 0.3, 0.1, 0.1])


#: Weak prior of the first pass only (theta units: relative for hA and Cv, K, s, fraction
#: of the nominal command, % of travel): keeps the first fit finite along directions the
#: data do not determine; the final fit has none.
_PRIOR_SD = np.array([0.25, 0.25, 0.25, 2.0, 2.0, 1.0, 0.25, 0.25, 2.0, 2.0, 0.5, 0.5])


def _fit(prob: _Problem, theta: np.ndarray, idx: list[int], max_nfev: int,
         prior: bool = False, prior_sd: np.ndarray | None = None) -> np.ndarray:
    """Least squares over theta[idx] (others fixed); with ``prior`` the weak first-pass
    prior, or ``prior_sd`` (theta units, per parameter) as a Gaussian prior about nominal."""
    from scipy.optimize import least_squares
    theta = theta.copy()
    if not idx:
        return theta
    lo = _LO[idx].copy()
    hi = _HI[idx].copy()
    for c, i in enumerate(idx):
        if i in (3, 4):
            lo[c], hi[c] = prob.theta0[i] - 20.0, prob.theta0[i] + 20.0
    x0 = np.clip(theta[idx], lo + 1e-9, hi - 1e-9)
    mu0 = prob.theta0[idx].copy()
    psd = (_PRIOR_SD if prior_sd is None else prior_sd)[idx]
    prior = prior or prior_sd is not None

    def full(x):
        t = theta.copy()
        t[idx] = x
        return t

    def fun(x):
        r = prob.residuals(full(x))
        return np.concatenate([r, (x - mu0) / psd]) if prior else r

    def jac(x):
        J = prob.jacobian(full(x), idx)
        return np.vstack([J, np.diag(1.0 / psd)]) if prior else J

    res = least_squares(fun, x0, jac=jac, bounds=(lo, hi), x_scale=_XSCALE[idx], method="trf",
                        xtol=1e-8, ftol=1e-10, gtol=1e-10, max_nfev=max_nfev)
    return full(res.x)


def _engine(plant: Plant, windows: list[_Window], cand: list[int], *, max_rel_std: float,
            max_corr: float, max_nfev: int, rounds: int, prior: np.ndarray,
            map_fit: bool = False):
    """First pass, select, final fit; returns (theta, kept, dropped, cov, cov_given, prob,
    conditional, n, profiled).

    1. all candidates but the friction ratios, weak prior, first-pass noise weights
       (difference-based);
    2. noise model (AR + innovation std) of each fluid from that fit's residual; each
       requested friction ratio by its profile (:func:`_profile_ratio`; ``profiled``:
       index -> 1-sigma of those kept, held at the profile's value from here on);
    3. identifiability (whitened Fisher information of all candidates at that point);
    4. the identifiable set, whitened residuals (held parameters at nominal), no prior,
       or with ``map_fit`` the data-sheet prior ``prior`` (a maximum a posteriori fit: a
       short baseline cannot then move a constant far from its data sheet);
    5. re-check at the result: a parameter that fails now is removed and 4 repeated
       (at most ``rounds`` times).
    """
    prob = _Problem(plant, windows)
    ratios = [i for i in cand if i in _RATIOS]
    cand = [i for i in cand if i not in _RATIOS]
    theta = _fit(prob, prob.theta0.copy(), cand, max_nfev, prior=True)
    prob.fit_noise(theta)
    profiled: dict[int, float] = {}
    dropped: dict[int, str] = {}
    scale = _scales(prior, max_rel_std)
    for i in ratios:
        value, sd, why = _profile_ratio(prob, theta, i, scale[i])
        if why:
            dropped[i] = why
        else:
            theta[i] = value
            profiled[i] = sd
    J = prob.jacobian(theta, cand)
    kept, dropped_gn = _select(J, cand, scale, 1.0, max_corr)
    dropped.update(dropped_gn)
    Jk = None
    for _ in range(max(rounds, 1)):
        start = prob.theta0.copy()
        start[list(profiled)] = theta[list(profiled)]
        start[kept] = theta[kept]
        theta = _fit(prob, start, kept, max_nfev, prior_sd=_theta_sd(prior) if map_fit else None)
        if not kept:
            break
        Jk = prob.jacobian(theta, kept)
        kept2, dropped2 = _select(Jk, kept, _scales(prior, max_rel_std), 1.0, max_corr)
        if kept2 == kept:
            break
        dropped.update(dropped2)
        kept = kept2
        Jk = None
    r = prob.residuals(theta)
    n_ok = int(np.count_nonzero(r))
    s2 = float(r @ r) / max(n_ok - len(kept), 1)
    cov = np.zeros((0, 0))
    cov_given = np.zeros((0, 0))
    conditional: dict[int, list[int]] = {}
    if kept:
        if Jk is None:
            Jk = prob.jacobian(theta, kept, r)
        # with a prior, its information adds to the data's (the posterior covariance)
        Jp = np.vstack([Jk, np.diag(math.sqrt(s2) / _theta_sd(prior)[kept])]) if map_fit else Jk
        cov_given, _, _ = _covariance(Jp, s2)
        cov_given = _robust_inflation(cov_given, Jk, r, prob.windows)
        cov = cov_given
        # (a held friction ratio's finite difference measures the objective's ripple, not
        # its slope: _profile_ratio)
        held = sorted(i for i in dropped if i not in _RATIOS)
        if held:
            # the held parameters are only known to their prior uncertainty: propagate it
            # through the regression of the fitted ones on them, B = -(Jk'Jk)^-1 Jk'Jh
            Jh = prob.jacobian(theta, held, r)
            B = -np.linalg.lstsq(Jk, Jh, rcond=None)[0]
            P = np.diag(prior[held] ** 2)
            cov = cov_given + B @ P @ B.T
            scale = _scales(prior, max_rel_std)
            for c, i in enumerate(kept):
                if math.sqrt(max(cov[c, c], 0.0)) > scale[i]:
                    share = {j: abs(B[c, e]) * prior[j] for e, j in enumerate(held)}
                    order = sorted(held, key=lambda j: -share[j])
                    tot = sum(share.values()) or 1.0
                    conditional[i] = [j for j in order if share[j] > 0.2 * tot] or order[:1]
    return theta, kept, dropped, cov, cov_given, prob, conditional, n_ok, profiled


#: theta indices of the friction ratios Fs / Fc (profiled, not fitted by Gauss-Newton).
_RATIOS = (10, 11)
#: Fs / Fc values a ratio's profile visits [-] (a packing's 1-2, and beyond).
RATIO_GRID = (1.0, 1.1, 1.2, 1.35, 1.5, 1.75, 2.0, 2.5, 3.0)


def _profile_ratio(prob: _Problem, theta: np.ndarray, i: int, limit: float):
    """(value, 1-sigma, reason held or "") of friction ratio ``theta[i]`` by its profile.

    The ratio acts only through the breakaway jump ``(Fs - Fc) / k``, a few hundredths of
    a percent of travel on a healthy valve: the objective in it is flat to within a
    chi-square unit or so and rippled at that scale, as each stick-slip event moves by a
    sub-step, so a finite-difference Jacobian measures the ripple (a Gauss-Newton fit put
    Fs / Fc at 1.34 +- 0.02 for a true 1.07). The objective is evaluated instead on
    RATIO_GRID, the others held, and a parabola through the lowest point and its two
    neighbours gives the value (within the grid) and the 1-sigma ``sqrt(s2 / a)``
    (``J = a (r - r0)^2 + c`` in chi-square units, ``s2`` the mean square of the residual:
    ``Delta J = s2`` is one standard deviation). Held (reason given) when the valve's dead
    band is zero or that 1-sigma exceeds ``limit``.
    """
    band = theta[i - 2]
    if band <= 0.0:
        return theta[i], math.inf, ("it has no effect on the readings: the fitted dead band "
                                    "is zero")
    grid = np.array(RATIO_GRID)
    J = np.empty(grid.size)
    for g, r in enumerate(grid):
        t = theta.copy()
        t[i] = r
        v = prob.residuals(t)
        J[g] = float(v @ v)
    s2 = float(J.min()) / max(int(np.count_nonzero(v)), 1)
    b = int(np.clip(np.argmin(J), 1, grid.size - 2))
    x, y = grid[b - 1:b + 2], J[b - 1:b + 2]
    a2, a1, _ = np.polyfit(x, y, 2)
    if a2 <= 0.0:
        sd = math.inf
        value = float(grid[int(np.argmin(J))])
    else:
        value = float(np.clip(-a1 / (2.0 * a2), grid[0], grid[-1]))
        sd = math.sqrt(s2 / a2)
    if not sd <= limit:
        return theta[i], sd, (f"its 1-sigma uncertainty would be {_std_text(i, sd)}, more "
                              f"than the limit {_std_text(i, limit)}: the data add little to "
                              "the nominal value")
    return value, sd, ""


# =========================================================================
# Public entry points
# =========================================================================
def _theta_sd(prior: np.ndarray) -> np.ndarray:
    """The prior 1-sigma in theta's units (relative scale factors, K, s, fractions of the
    nominal command): the same numbers."""
    return np.asarray(prior, dtype=float)


def _resolve_fit(fit: Iterable[str]) -> list[str]:
    if isinstance(fit, str):
        fit = (fit,)
    names: list[str] = []
    for f in fit:
        if f not in FIT_GROUPS:
            raise ConfigError(f"fit {f!r}: expected any of {', '.join(FIT_GROUPS)}")
        for n in FIT_GROUPS[f]:
            if n not in names:
                names.append(n)
    return [n for n in _NAMES if n in names]


def _as_list(sources) -> list:
    if isinstance(sources, (list, tuple)):
        return list(sources)
    return [sources]


def _is_pair(w) -> bool:
    return (isinstance(w, (list, tuple)) and len(w) == 2
            and all(isinstance(v, numbers.Real) and not isinstance(v, bool) for v in w))


def _window_spec(windows, nsrc: int) -> list:
    """Per source: None (whole log) or a list of (start_s, stop_s)."""
    if windows is None:
        return [None] * nsrc
    if _is_pair(windows):
        return [[tuple(windows)]] * nsrc
    windows = list(windows)
    if windows and all(_is_pair(w) for w in windows):
        return [[tuple(w) for w in windows]] * nsrc
    if len(windows) != nsrc:
        raise ConfigError("windows: give (start_s, stop_s) pairs for every source, or one entry "
                          f"(None or a list of pairs) per source; got {len(windows)} entries for "
                          f"{nsrc} sources")
    out = []
    for w in windows:
        if w is None:
            out.append(None)
        elif _is_pair(w):
            out.append([tuple(w)])
        elif all(_is_pair(x) for x in w):
            out.append([tuple(x) for x in w])
        else:
            raise ConfigError(f"windows entry {w!r}: expected None or (start_s, stop_s) pairs")
    return out


def _data_sha256(log) -> str:
    h = hashlib.sha256()
    h.update(np.asarray(log.time_s, dtype=float).tobytes())
    for k in sorted(log.signals):
        h.update(k.encode())
        h.update(np.ascontiguousarray(log.signals[k], dtype=float).tobytes())
    return h.hexdigest()


def _load(source, plant: Plant):
    from rcatool.io.logdata import LogData
    if isinstance(source, LogData):
        return source
    from rcatool.engine.logs import load_log
    return load_log(source, plant)


def calibrate(sources, plant: Plant | str | Path | None = None, *,
              windows=None, fit: Iterable[str] = DEFAULT_FIT,
              max_rel_std: float = MAX_REL_STD, max_corr: float = MAX_CORR,
              burn_s: float = BURN_S, drift_warn_pct: float = DRIFT_WARN_PCT,
              allow_conditional: bool = True, max_nfev: int = 60,
              prior_sd: dict[str, float] | None = None,
              method_note: str | None = None, command_timing: str = "auto") -> Calibration:
    """Fit the plant constants the healthy data can identify (output-error least squares).

    Parameters
    ----------
    sources : path, DataFrame, LogData, or a list of them
        Logs the user declares healthy (read with the plant's ``[log]`` settings).
    plant : Plant, path to a plant TOML, or None
        The nominal plant (default: the paper's pilot). Its values are the
        starting point and the values held for parameters the data cannot
        identify.
    windows : optional
        Healthy time windows [s since each log's first sample]: one
        ``(start_s, stop_s)`` pair or a list of pairs applied to every source,
        or one entry per source (None = the whole log, or a list of pairs).
        Windows are split at gaps and missing commands; parts shorter than
        ``MIN_WINDOW_S`` are dropped (noted in ``warnings``).
    fit : iterable of str
        What to fit: ``hA``, ``flow_gain`` (both valves; or ``flow_gain.process``,
        ``flow_gain.utility``, ``Cv_process``, ``Cv_utility``), ``inlet`` (or
        ``Tpi``, ``Tui``; skipped for an inlet the log records), ``sensor_tau``.
    max_rel_std, max_corr : float
        Identifiability limits (module doc): a parameter is not identifiable when
        its 1-sigma exceeds ``max_rel_std`` x its prior uncertainty, or when it
        is correlated with another by more than ``max_corr``.
    prior_sd : dict, optional
        Overrides of :data:`PRIOR_SD` (name -> typical uncertainty of the nominal
        value: relative for hA and Cv, K for Tpi/Tui, s for sensor_tau).
    burn_s : float
        Start-up of each window left out of the fit [s].
    drift_warn_pct : float
        hA / Cv drift from nominal [%] that raises a warning.
    allow_conditional : bool
        Fit a parameter even when a collinear partner had to be held at nominal
        (default; flagged ``conditional``). False holds such parameters too.
    max_nfev : int
        Evaluation limit of each least-squares run.
    command_timing : str
        How the commands behave between samples in the replays: ``auto``, ``held`` or
        ``ramp`` (:func:`rcatool.model.replay.command_ramps`; a diagnosis with ``auto``
        takes them the same way, DiagnoseSettings.command_timing). With ``auto``, logs
        slower than a controller's scan are fitted with ramped commands, then again with
        held ones when every source's readings show the moves at their samples with the
        constants so fitted (:func:`rcatool.diagnosis.command_timing.log_clock`).

    Returns
    -------
    Calibration

    Raises
    ------
    ConfigError
        Bad ``fit`` / ``windows``.
    InputError
        No usable window.
    """
    if not isinstance(plant, Plant):
        plant = load_plant(plant) if plant is not None else default_plant()
    args = dict(windows=windows, fit=fit, max_rel_std=max_rel_std, max_corr=max_corr,
                burn_s=burn_s, drift_warn_pct=drift_warn_pct,
                allow_conditional=allow_conditional, max_nfev=max_nfev, prior_sd=prior_sd,
                method_note=method_note)
    cal, logs = _calibrate_sources(sources, plant, command_timing=command_timing, **args)
    if command_timing != "auto" or not any(w.get("commands") == "ramp" for w in cal.windows):
        return cal
    # a slow log is taken for an export unless its readings show the moves at their
    # samples, with the lag just fitted (rcatool.diagnosis.command_timing)
    from rcatool.diagnosis.command_timing import commands_held, log_clock
    from rcatool.diagnosis.settings import DiagnoseSettings
    tests = [log_clock(log, cal.plant, DiagnoseSettings()) for log in logs]
    if not all(commands_held(beta, se) for beta, se, _ in tests):
        return cal
    held, _ = _calibrate_sources(logs, plant, command_timing="held", **args)
    held.warnings.append(
        "commands taken as held (the logs are on the controller's clock): at the first "
        "sample showing each move the readings had not responded yet ("
        + ", ".join(f"{b:.2f} +- {e:.2f} over {m} moves" for b, e, m in tests)
        + " of the response a straight line between samples predicts); give "
          "--command-timing ramp for a historian export")
    return held


def _calibrate_sources(sources, plant: Plant, *, windows, fit, max_rel_std, max_corr, burn_s,
                       drift_warn_pct, allow_conditional, max_nfev, prior_sd, method_note,
                       command_timing: str) -> tuple[Calibration, list]:
    """:func:`calibrate` with the commands' path between samples given (not ``auto``'s
    test of the readings); also returns the sources as read (LogData), so that a second
    pass does not read them again."""
    srcs = _as_list(sources)
    if not srcs:
        raise ConfigError("calibrate: no source given")
    names = _resolve_fit(fit)
    spec = _window_spec(windows, len(srcs))
    notes: list[str] = []
    wins: list[_Window] = []
    prov = []
    logs = []
    for k, (src, wspec) in enumerate(zip(srcs, spec)):
        log = _load(src, plant)
        logs.append(log)
        entry = {"path": str(log.path) if log.path else "<in-memory data>"}
        if log.sha256:
            entry["sha256"] = log.sha256
        else:
            entry["data_sha256"] = _data_sha256(log)
        prov.append(entry)
        n = len(log)
        if wspec is None:
            ranges = [(0, n)]
        else:
            ranges = []
            for t0, t1 in wspec:
                if not t1 > t0:
                    raise ConfigError(f"window ({t0}, {t1}): expected start_s < stop_s")
                a = int(np.searchsorted(log.time_s, t0, side="left"))
                b = int(np.searchsorted(log.time_s, t1, side="right"))
                if b - a < 2:
                    raise ConfigError(f"window ({t0:g}, {t1:g}) s holds no samples of "
                                      f"{entry['path']} (0-{log.time_s[-1]:g} s)")
                ranges.append((a, b))
        wins += _make_windows(k, log, ranges, burn_s, notes, command_timing)
    return _calibrate_windows(plant, wins, names, prov, notes, max_rel_std=max_rel_std,
                              max_corr=max_corr, drift_warn_pct=drift_warn_pct,
                              allow_conditional=allow_conditional, max_nfev=max_nfev,
                              prior_sd=prior_sd, method_note=method_note,
                              check_characteristic=True), logs


def self_calibrate(log, plant: Plant, window: tuple[int, int], *,
                   fit: Iterable[str] = DEFAULT_FIT, max_rel_std: float = MAX_REL_STD,
                   max_corr: float = MAX_CORR, burn_s: float = BURN_S,
                   allow_conditional: bool = True, max_nfev: int = 30,
                   prior_sd: dict[str, float] | None = None,
                   command_timing: str = "auto") -> Calibration:
    """Calibrate ``plant`` on a log's own healthy baseline, samples ``[start_idx, stop_idx)``.

    For the diagnosis: fits only what that window identifies (a constant-command
    baseline identifies little; see the module doc) and returns quickly (a
    75 s window at 10 Hz takes a few tens of milliseconds once compiled).
    ``log`` is a :class:`rcatool.io.reader.LogData`; the provenance names the log and
    the window.
    """
    a, b = int(window[0]), int(window[1])
    n = len(log)
    if not 0 <= a < b <= n:
        raise ConfigError(f"self_calibrate: window {window!r} outside the log's 0..{n} samples")
    notes: list[str] = []
    wins = _make_windows(0, log, [(a, b)], burn_s, notes, command_timing)
    entry = {"path": str(log.path) if log.path else "<in-memory data>"}
    if log.sha256:
        entry["sha256"] = log.sha256
    else:
        entry["data_sha256"] = _data_sha256(log)
    return _calibrate_windows(plant, wins, _resolve_fit(fit), [entry], notes,
                              max_rel_std=max_rel_std, max_corr=max_corr,
                              drift_warn_pct=DRIFT_WARN_PCT, allow_conditional=allow_conditional,
                              max_nfev=max_nfev, rounds=2, prior_sd=prior_sd, map_fit=True,
                              method_note="self-calibration on the log's own baseline window "
                                          "(maximum a posteriori, data-sheet prior)")


def _calibrate_windows(plant: Plant, wins: list[_Window], names: list[str], prov: list[dict],
                       notes: list[str], *, max_rel_std: float, max_corr: float,
                       drift_warn_pct: float, allow_conditional: bool, max_nfev: int,
                       rounds: int = 3, prior_sd: dict[str, float] | None = None,
                       map_fit: bool = False, method_note: str | None = None,
                       check_characteristic: bool = False) -> Calibration:
    if not wins:
        raise InputError("calibrate: no usable window (each needs at least "
                         f"{MIN_WINDOW_S:g} s of valid commands and temperatures)")
    logged = [all(w.logged[j] for w in wins) for j in range(2)]
    status: dict[int, str] = {}
    reasons: dict[int, str] = {}
    cand = []
    for i, nm in enumerate(_NAMES):
        if nm not in names:
            status[i], reasons[i] = "not requested", ""
        elif i in (3, 4) and logged[i - 3]:
            status[i] = "logged"
            reasons[i] = f"the log records {nm}; used as an input, not fitted"
        else:
            cand.append(i)
    psd = dict(PRIOR_SD)
    for k, v in (prior_sd or {}).items():
        if k not in psd:
            raise ConfigError(f"prior_sd {k!r}: expected any of {', '.join(psd)}")
        if not (isinstance(v, (int, float)) and v > 0 and math.isfinite(v)):
            raise ConfigError(f"prior_sd {k} = {v!r}: must be a positive number")
        psd[k] = float(v)
    prior = np.array([psd[nm] for nm in _NAMES])
    moving = [max(float(np.ptp(w.pc[:, j]) / max(abs(float(np.mean(w.pc[:, j]))), 1.0))
                  for w in wins) for j in range(2)]
    if max(moving) < 1e-3:
        notes.append("the commands are constant in every window: the readings sit at one steady "
                     "state, two numbers (Tp, Tu) for hA, two flow gains and two inlet "
                     "temperatures, and the sensor lag has no effect; fit on windows where the "
                     "commands move (steps, PRBS) to identify them separately")
    theta, kept, dropped, cov, cov_given, prob, conditional, n_ok, profiled = _engine(
        plant, wins, cand, max_rel_std=max_rel_std, max_corr=max_corr, max_nfev=max_nfev,
        rounds=rounds, prior=prior, map_fit=map_fit)
    if not allow_conditional and conditional:
        for i, partners in conditional.items():
            dropped[i] = ("collinear with " + ", ".join(_NAMES[j] for j in partners)
                          + ", which the data could not identify (allow_conditional=False)")
        kept2 = [i for i in kept if i not in conditional] + list(profiled)
        theta, kept, dropped2, cov, cov_given, prob, conditional, n_ok, profiled = _engine(
            plant, wins, kept2, max_rel_std=max_rel_std, max_corr=max_corr,
            max_nfev=max_nfev, rounds=1, prior=prior, map_fit=map_fit)
        dropped.update(dropped2)
    std = np.full(len(_NAMES), np.nan)
    std_given = np.full(len(_NAMES), np.nan)
    for c, i in enumerate(kept):
        std[i] = math.sqrt(max(cov[c, c], 0.0))
        std_given[i] = math.sqrt(max(cov_given[c, c], 0.0))
    for i, sd in profiled.items():
        std[i] = std_given[i] = sd
    for i in dropped:
        status[i], reasons[i] = "held", f"not identifiable, held at nominal: {dropped[i]}"
        theta[i] = prob.theta0[i]
    held_names = ", ".join(_NAMES[j] for j in sorted(dropped))
    for i in kept:
        if i in conditional:
            status[i] = "conditional"
            reasons[i] = ("an effective value, not identified on its own: fitted with "
                          + ", ".join(_NAMES[j] for j in conditional[i]) + " held at nominal, it "
                          "absorbs their error; with their prior uncertainty included its 1-sigma "
                          "exceeds the limit (the given 1-sigma includes it; std_given_held "
                          "assumes them exact), so its drift is not a diagnosis")
        else:
            status[i] = "fitted"
            reasons[i] = (f"1-sigma includes the prior uncertainty of the held {held_names}"
                          if dropped else "")
    for i in profiled:
        status[i] = "fitted"
        reasons[i] = ("by its profile, the other parameters held (the objective is rippled in "
                      "it at the scale of a chi-square unit)")
    fitted_plant = prob.plant_at(theta)
    if 5 not in kept:   # held: exactly the nominal lag (plant_at rounds tiny lags to 0)
        fitted_plant = dataclasses.replace(fitted_plant, process=dataclasses.replace(
            fitted_plant.process, sensor_tau=plant.process.sensor_tau))
    base = plant.process
    v0, v1 = plant.valves
    f0, f1 = fitted_plant.valves
    nominal = [base.hA, v0.Cv, v1.Cv, base.Tpi, base.Tui, base.sensor_tau, v0.pc_offset,
               v1.pc_offset, dead_band_percent(v0), dead_band_percent(v1), friction_ratio(v0),
               friction_ratio(v1)]
    value = [fitted_plant.process.hA, f0.Cv, f1.Cv, fitted_plant.process.Tpi,
             fitted_plant.process.Tui, fitted_plant.process.sensor_tau, f0.pc_offset,
             f1.pc_offset, dead_band_percent(f0), dead_band_percent(f1), friction_ratio(f0),
             friction_ratio(f1)]
    scale = [base.hA, v0.Cv, v1.Cv, 1.0, 1.0, 1.0, v0.pc_nominal, v1.pc_nominal, 1.0, 1.0, 1.0,
             1.0]
    params = []
    for i, nm in enumerate(_NAMES):
        key, unit, _ = PARAMETERS[nm]
        fitted = i in kept or i in profiled
        drift = value[i] - nominal[i]
        pct = None
        if i < 3 or (i == 5 and nominal[i] > 0):
            pct = float(100.0 * drift / nominal[i])
        elif 6 <= i < 8:    # an offset: in % of the valve's nominal command
            pct = float(100.0 * drift / scale[i])
        params.append({
            "name": nm, "key": key, "unit": unit, "nominal": float(nominal[i]),
            "value": float(value[i]),
            "std": float(std[i] * scale[i]) if fitted else None,
            "std_given_held": float(std_given[i] * scale[i]) if fitted else None,
            "identifiable": bool(fitted and i not in conditional),
            "fitted": bool(fitted), "conditional": bool(i in conditional),
            "status": status[i], "drift": float(drift), "drift_pct": pct,
            "reason": reasons[i]})
    warn = _drift_warnings(params, drift_warn_pct)
    if check_characteristic:
        warn += characteristic_findings(prob, theta, kept, max_nfev)
    noise = prob.noise_summary(theta)
    # how each window's commands were replayed between samples (command_ramps): a diagnosis
    # of this plant must take its log's commands the same way
    win_list = [{"source": w.source, "start_s": w.t0, "stop_s": w.t1,
                 "commands": "ramp" if w.ramp else "held"} for w in wins]
    table = _calibration_table(params, noise, warn, prov, win_list, n_ok // 2, method_note)
    fitted_plant = dataclasses.replace(fitted_plant, calibration=table)
    return Calibration(plant=fitted_plant, nominal=plant, parameters=params, noise=noise,
                       drift_warnings=warn, warnings=notes, sources=prov, windows=win_list,
                       samples=n_ok // 2)


#: A characteristic other than the declared one must fit better by this much [chi-square
#: units, the chi2(1) quantile at 1 - 1e-3] before the calibration says the data contradict
#: the plant file (one alternative compared at a time).
CHARACTERISTIC_EVIDENCE = 10.83
#: ... and a valve's commands must span this fraction of its nominal command for the
#: comparison to mean anything (the characteristic is the gain's variation with travel).
CHARACTERISTIC_MIN_SPAN = 0.05


def characteristic_findings(prob: _Problem, theta: np.ndarray, kept: list[int],
                            max_nfev: int) -> list[str]:
    """Whether the data contradict a valve's declared characteristic (model notes §7).

    For each valve whose commands span CHARACTERISTIC_MIN_SPAN of its nominal command, the
    calibration is refitted (the same identifiable set, started at its result, the same noise
    model) with each other characteristic for that valve, its Cv re-sized so that the nominal
    command gives the declared valve's nominal flow. The whitened residual sum of squares is
    ``-2 ln L`` up to a constant (module doc), so ``G = (J_declared - J_alt) / s^2``, ``s^2``
    the declared fit's mean square, is the likelihood-ratio evidence for the alternative; when
    the best alternative's reaches CHARACTERISTIC_EVIDENCE the finding says so ("the flow
    gain varies with travel as an equal-percentage valve would; the plant file says
    linear"). Returns the findings (plain sentences).
    """
    from rcatool.model.plant import CHARACTERISTICS
    r0 = prob.residuals(theta)
    n_ok = max(int(np.count_nonzero(r0)) - len(kept), 1)
    J0 = float(r0 @ r0)
    s2 = J0 / n_ok
    out = []
    for j, v in enumerate(prob.plant.valves):
        span = max(float(np.ptp(w.pc[:, j])) for w in prob.windows) / v.pc_nominal
        if span < CHARACTERISTIC_MIN_SPAN:
            continue
        best, best_G = None, CHARACTERISTIC_EVIDENCE
        for char in CHARACTERISTICS:
            if char == v.characteristic:
                continue
            alt = dataclasses.replace(v, characteristic=char)
            alt = dataclasses.replace(alt, Cv=alt.Cv * v.flow_nominal / alt.flow_nominal)
            p_alt = _Problem(prob.plant.replace_valve(alt), prob.windows)
            p_alt.phi, p_alt.sigma = list(prob.phi), prob.sigma.copy()
            p_alt.fit_wander(theta)
            t_alt = _fit(p_alt, theta, kept, max_nfev)
            r = p_alt.residuals(t_alt)
            G = (J0 - float(r @ r)) / s2
            if G > best_G:
                best, best_G = char, G
        if best is not None:
            out.append(f"{v.name} valve: the flow gain varies with travel as "
                       f"{'an' if best[0] in 'aeiou' else 'a'} {best.replace('_', '-')} valve "
                       f"would (evidence {best_G:.0f} against {CHARACTERISTIC_EVIDENCE:g} for "
                       f"chance); the plant file says {v.characteristic.replace('_', '-')} - "
                       "check the valve's data sheet (characteristic, rangeability)")
    return out


def _drift_warnings(params: list[dict], pct_limit: float) -> list[str]:
    out = []
    for p in params:
        if not p["identifiable"]:
            continue
        nm, pct = p["name"], p["drift_pct"]
        sig = p["std"] is not None and abs(p["drift"]) > 2.0 * p["std"]
        if nm == "hA" and pct is not None and abs(pct) > pct_limit and sig:
            out.append(f"hA {abs(pct):.0f} % {'below' if pct < 0 else 'above'} nominal"
                       + (" - fouling?" if pct < 0 else " - nominal value too low, or a cleaned "
                          "heat-transfer surface?"))
        elif nm.startswith("Cv_") and pct is not None and abs(pct) > pct_limit and sig:
            valve = nm[3:]
            out.append(f"{valve} valve Cv {abs(pct):.0f} % {'below' if pct < 0 else 'above'} "
                       "nominal - valve mis-sized or partly blocked?")
        elif nm in ("Tpi", "Tui") and abs(p["drift"]) > DRIFT_WARN_INLET_K and sig:
            out.append(f"{nm} {abs(p['drift']):.1f} K {'below' if p['drift'] < 0 else 'above'} "
                       "its design value - check the supply, or log the inlet temperature")
        elif nm.startswith("pc_offset_") and abs(pct) > DRIFT_WARN_OFFSET_PCT and sig:
            out.append(f"{nm[10:]} valve acts as if its command were {abs(p['drift']) / 1e3:.0f} kPa "
                       f"({abs(pct):.0f} % of nominal) {'lower' if p['drift'] < 0 else 'higher'} "
                       "than logged - " + ("a pneumatic leak already present in these data, or "
                                           "a positioner zero error?" if p["drift"] < 0 else
                                           "a positioner zero error?"))
        elif nm.startswith("dead_band_") and p["value"] > DEAD_BAND_HEALTHY_PERCENT and sig:
            out.append(f"{nm[10:]} valve dead band {p['value']:.2g} % of travel, beyond the "
                       f"< {DEAD_BAND_HEALTHY_PERCENT:g} % of a healthy valve - stiction already "
                       "present in these data? Stroke-test the valve")
        elif nm == "sensor_tau" and p["value"] > DRIFT_WARN_TAU_S:
            out.append(f"temperature sensors lag by {p['value']:.1f} s - fouled thermowell or "
                       "sensor mounted too far from the fluid?")
    return out


def _calibration_table(params, noise, warn, prov, win_list, samples, method_note) -> dict:
    from rcatool.version import __version__
    ptab = {}
    for p in params:
        row = {"key": p["key"], "unit": p["unit"], "nominal": p["nominal"], "value": p["value"],
               "identifiable": p["identifiable"], "fitted": p["fitted"],
               "conditional": p["conditional"], "status": p["status"], "drift": p["drift"]}
        if p["std"] is not None:
            row["std"] = p["std"]
            row["std_given_held"] = p["std_given_held"]
        if p["drift_pct"] is not None:
            row["drift_pct"] = p["drift_pct"]
        if p["reason"]:
            row["reason"] = p["reason"]
        ptab[p["name"]] = row
    return {
        "schema": _SCHEMA,
        "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "tool_version": __version__,
        "method": method_note or ("output-error least squares: coupled replay of both valves "
                                  "and temperatures, AR-whitened residuals"),
        "samples": int(samples),
        "sources": [dict(s) for s in prov],
        "windows": [dict(w) for w in win_list],
        "drift_warnings": list(warn),
        "parameters": ptab,
        "noise": {k: {"std": v["std"], "ar": list(v["ar"]), "innovation_std": v["innovation_std"],
                      "rms_nominal": v["rms_nominal"]} for k, v in noise.items()},
    }
