"""Nuisance parameters of the decision rule: what the model may be off by without a fault.

A valve's output-error replay (:mod:`rcatool.model.replay`) depends on model
constants that are only known to some accuracy: the heat-transfer coefficient
hA, the valve's flow coefficient Cv and command offset, the temperature
sensor's lag, and, when they are not logged, the inlet temperatures, which
also wander slowly. Over a
fit window their effect on the replayed reading is, to first order,

    y(theta + nu) = y(theta) + S nu,

with ``S`` the reading's sensitivities (one replay per parameter, from the
same start: :func:`sensitivities`) and ``nu ~ N(0, P)`` the deviations, whose
prior covariance ``P`` comes from the calibration (stored or the log's own
self-calibration) or, when neither exists, from a data-sheet uncertainty
(:class:`NuisancePrior`). The inlet offset is piecewise linear in time (knots
at most INLET_KNOT_S apart): a constant part with the calibration's
uncertainty plus a slow wander (an Ornstein-Uhlenbeck process of standard
deviation INLET_WANDER_K and correlation time INLET_WANDER_S).

Minimising a whitened residual ``r`` (noise-normalised) over ``nu`` with that
prior,

    J(r) = min_nu ||r - B nu||^2 + nu' P^-1 nu = r' (I + B P B')^-1 r,

(``B`` the whitened, noise-normalised sensitivities; the second form by the
Woodbury identity) is the same as marginalising ``nu``. With ``M = B L`` (``L``
the Cholesky factor of ``P``), ``(I + M M')^(-1/2)`` (:class:`NuisanceBasis`) maps a
residual to a vector whose squared norm is ``J`` (:meth:`NuisanceTransform.apply`):
every fit minimises it by ordinary least squares. With an infinitely wide
prior this is the projection onto the complement of ``B``; with none it is
the identity.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from rcatool.model.plant import DATASHEET_SD, Plant
from rcatool.signal.noise import whitened

__all__ = ["NuisancePrior", "NuisanceTransform", "NuisanceBasis", "sensitivities",
           "nuisance_prior", "inlet_hats", "inlet_covariance", "ACCURACY_SD", "INLET_KNOT_S",
           "INLET_WANDER_K", "NUISANCE_TITLES"]

#: The least uncertainty a calibrated constant keeps (the model's stated accuracy,
#: and what a plant drifts by between calibrations): same units.
ACCURACY_SD = {"hA": 0.01, "Cv": 0.01, "inlet": 0.1, "sensor_tau": 0.05, "pc_offset": 0.001,
               "dead_band": 0.05}
#: Knot spacing of the inlet-offset nuisance [s]: an unlogged inlet wanders over
#: minutes; a valve fault changes within seconds.
INLET_KNOT_S = 60.0
#: Wander of an unlogged inlet temperature about its mean [K] (1-sigma) ...
INLET_WANDER_K = 0.3
#: ... and its correlation time [s]: the wander is a stationary (Ornstein-Uhlenbeck)
#: process, slow against a valve fault, so knots t_j, t_k apart have the covariance
#: INLET_WANDER_K^2 exp(-|t_j - t_k| / INLET_WANDER_S).
INLET_WANDER_S = 300.0
#: What each nuisance is, as a report names it (the columns of :func:`sensitivities`).
NUISANCE_TITLES = {"hA": "the heat-transfer coefficient hA",
                   "Cv": "the valve's flow coefficient Cv",
                   "sensor_tau": "the sensor lag",
                   "pc_offset": "the command's offset",
                   "inlet": "the unlogged inlet temperature's offset and wander"}
#: Relative step of the finite-difference sensitivities to hA and Cv [-], and
#: lag step [s].
REL_STEP = 1e-3
TAU_STEP_S = 0.05


@dataclass(frozen=True)
class NuisancePrior:
    """1-sigma uncertainty of each nuisance parameter for one valve's fit.

    ``hA`` and ``Cv`` relative [-], ``inlet`` [K] (the constant part; None when
    the inlet is logged: no inlet nuisance), ``wander`` [K] (the wander's std,
    correlation time INLET_WANDER_S), ``sensor_tau`` [s], ``pc_offset`` the command
    offset as a fraction of the valve's nominal command [-]. ``source`` says where
    they came from. The valve's healthy dry-friction dead band [% of travel], the one
    nuisance not linear in the data (replayed, not linearised:
    :func:`rcatool.diagnosis.decision.fit_at_healthy_band`): its prior mean
    ``dead_band`` (None: the model's own band) and 1-sigma ``dead_band_sd``.
    """

    hA: float
    Cv: float
    inlet: float | None
    wander: float
    sensor_tau: float
    source: str
    pc_offset: float = 0.0
    inlet_tag: str = ""     # the log column of this fluid's inlet temperature (Tpi or Tui)
    dead_band: float | None = None
    dead_band_sd: float = DATASHEET_SD["dead_band"]


def nuisance_prior(plant: Plant, valve_index: int, inlet_logged: bool,
                   calibration: list[dict] | None, source: str) -> NuisancePrior:
    """The prior of valve ``valve_index``'s nuisances.

    ``calibration`` is a list of calibrated parameters (``name``, ``nominal``,
    ``std``, ``status``: the rows of :mod:`rcatool.engine.calibrate`), or None.
    A parameter the calibration fitted keeps its 1-sigma, but not less than
    :data:`ACCURACY_SD`; any other keeps the data sheet's
    (:data:`rcatool.model.plant.DATASHEET_SD`).
    """
    vname = plant.valves[valve_index].name
    inlet_name = "Tpi" if valve_index == 0 else "Tui"
    names = {"hA": "hA", "Cv": f"Cv_{vname}", "inlet": inlet_name, "sensor_tau": "sensor_tau",
             "pc_offset": f"pc_offset_{vname}"}
    rows = {p["name"]: p for p in (calibration or [])}
    sd = {}
    for key, cname in names.items():
        p = rows.get(cname)
        fitted = p is not None and p.get("std") and p.get("status") in ("fitted", "conditional")
        if fitted:
            v = float(p["std"])
            if key in ("hA", "Cv"):
                v /= abs(float(p["nominal"])) or 1.0
            elif key == "pc_offset":
                v /= plant.valves[valve_index].pc_nominal
            sd[key] = max(v, ACCURACY_SD[key])
        else:
            sd[key] = DATASHEET_SD[key]
    # the dead band a calibration fitted (a self-calibration's is fitted, not applied:
    # its value is the prior's mean, the model keeps the plant file's band)
    band = rows.get(f"dead_band_{vname}")
    band_fitted = band is not None and band.get("std") and band.get("status") in (
        "fitted", "conditional")
    return NuisancePrior(hA=sd["hA"], Cv=sd["Cv"], inlet=None if inlet_logged else sd["inlet"],
                         wander=INLET_WANDER_K, sensor_tau=sd["sensor_tau"], source=source,
                         pc_offset=sd["pc_offset"], inlet_tag=inlet_name,
                         dead_band=float(band["value"]) if band_fitted else None,
                         dead_band_sd=max(float(band["std"]), ACCURACY_SD["dead_band"])
                         if band_fitted else DATASHEET_SD["dead_band"])


def inlet_hats(n: int, dt: float) -> list[np.ndarray]:
    """Hat functions on ``n`` samples, knots evenly spaced at most INLET_KNOT_S apart
    (their span: the piecewise-linear functions on those knots)."""
    m = max(2, int(math.ceil(n * dt / INLET_KNOT_S)) + 1)
    x = np.linspace(0.0, m - 1.0, n)
    return [np.clip(1.0 - np.abs(x - j), 0.0, None) for j in range(m)]


def inlet_covariance(m: int, span_s: float, constant_sd: float, wander_sd: float) -> np.ndarray:
    """Prior covariance (m, m) [K^2] of an unlogged inlet's offset at ``m`` knots evenly
    spread over ``span_s`` [s] (:func:`inlet_hats`): a constant part of 1-sigma
    ``constant_sd`` plus the Ornstein-Uhlenbeck wander, ``wander_sd^2 exp(-|t_j - t_k| /
    INLET_WANDER_S)`` (module doc)."""
    knots = np.linspace(0.0, span_s, m)
    return constant_sd ** 2 + wander_sd ** 2 * np.exp(
        -np.abs(knots[:, None] - knots[None, :]) / INLET_WANDER_S)


def sensitivities(valve, pc, ctx, x0, a: int, b: int, prior: NuisancePrior, y0=None):
    """Columns ``S`` (n, q) of the reading's response to each nuisance over [a, b), their
    prior covariance ``P`` (q, q), and the nuisance each column belongs to (q names, keys
    of :data:`NUISANCE_TITLES`).

    Order: ln hA, ln Cv, sensor lag [s], the command offset [fraction of the nominal
    command], then (unlogged inlet) the inlet offset at each knot [K]. Each column is a finite difference of the replay from the same
    start (:meth:`rcatool.diagnosis.fits.FluidContext.replay`); the inlet columns
    are exact (the balance is linear in the inlet temperature). A lag makes the
    reading trail the fluid and the *other* fluid's measured temperature, an
    input of the replay, trail its fluid too: both are shifted. ``y0``: the nominal
    replayed reading over [a, b), when the caller has it.
    """
    if y0 is None:
        _, _, y0 = ctx.replay(valve, pc, x0, a, b)
    cols, var = [], []
    _, _, y = ctx.replay(valve, pc, x0, a, b, hx_scale=1.0 + REL_STEP)
    cols.append((y - y0) / REL_STEP)
    var.append(prior.hA ** 2)
    v2 = dataclasses.replace(valve, Cv=valve.Cv * (1.0 + REL_STEP))
    _, _, y = ctx.replay(v2, pc, x0, a, b)
    cols.append((y - y0) / REL_STEP)
    var.append(prior.Cv ** 2)
    cols.append(ctx.lag_sensitivity(valve, pc, x0, a, b, TAU_STEP_S, y0=y0))
    var.append(prior.sensor_tau ** 2)
    dpc = REL_STEP * valve.pc_nominal
    _, _, y = ctx.replay(valve, np.ascontiguousarray(pc + dpc), x0, a, b)
    cols.append((y - y0) / REL_STEP)
    var.append(prior.pc_offset ** 2)
    q0 = len(cols)
    P = None
    if prior.inlet is not None:
        _, _, y = ctx.replay(valve, pc, x0, a, b, inlet_offset=1.0)
        s_in = y - y0
        hats = inlet_hats(b - a, ctx.dt)
        cols += [s_in * h for h in hats]
        m = len(hats)
        P = np.zeros((q0 + m, q0 + m))
        P[q0:, q0:] = inlet_covariance(m, (b - a - 1) * ctx.dt, prior.inlet, prior.wander)
    S = np.column_stack(cols)
    if P is None:
        P = np.zeros((q0, q0))
    P[np.arange(q0), np.arange(q0)] = var
    groups = ("hA", "Cv", "sensor_tau", "pc_offset") + ("inlet",) * (len(cols) - q0)
    return S, P, groups


class NuisanceBasis:
    """The factor of ``(I + M M')^(-1/2)`` for one validity mask (``M = B L``, module doc).

    With the eigen-decomposition of the small Gram matrix ``M'M = V diag(e) V'`` and
    ``A = M V`` (n, q) (columns orthogonal, of squared norms ``e``; zero rows at
    invalid samples),

        (I + M M')^(-1/2) = I - A diag(f) A',   f = 1 / (sqrt(1 + e) (1 + sqrt(1 + e))),
        (I + M M')^(-1)   = I - A diag(g) A',   g = 1 / (1 + e),

    both smooth at e = 0 (no division by a singular value). So the objective of a
    residual ``w`` with the nuisances taken out is ``w'w - sum_i g_i z_i^2`` with ``z =
    A'w`` (:meth:`coords`): a fit needs the q coordinates of each residual, not the
    residual with its nuisance part subtracted.
    """

    __slots__ = ("A", "At", "f", "g")

    def __init__(self, M: np.ndarray):
        e, V = np.linalg.eigh(M.T @ M)
        e = np.maximum(e, 0.0)
        self.A = np.ascontiguousarray(M @ V)
        self.At = np.ascontiguousarray(self.A.T)
        r = np.sqrt(1.0 + e)
        self.f = 1.0 / (r * (1.0 + r))
        self.g = 1.0 / (1.0 + e)

    def coords(self, w: np.ndarray) -> np.ndarray:
        """``A'w`` (q,) of a whitened residual ``w`` (n,)."""
        return self.At @ w

    def taken_out(self, w: np.ndarray, z: np.ndarray | None = None) -> np.ndarray:
        """``(I + M M')^(-1/2) w`` (``z`` = :meth:`coords` of ``w``, when known)."""
        return w - self.A @ (self.f * (self.coords(w) if z is None else z))


class NuisanceTransform:
    """``r -> (I + B P B')^(-1/2) r`` for whitened, noise-normalised residuals (module doc).

    ``S`` (n, q) raw sensitivities [K per unit], ``P`` their prior covariance,
    ``phi`` the AR whitening model, ``sigma`` the whitened noise std [K]. The
    factor (:class:`NuisanceBasis`) is built per validity mask (a residual cut
    short, or with missing samples, has other valid rows) and cached.
    """

    def __init__(self, S: np.ndarray, P: np.ndarray, phi: np.ndarray, sigma: float,
                 groups: tuple[str, ...] | None = None):
        self.phi = phi
        self.sigma = sigma
        self.P = P
        #: the nuisance of each column (keys of NUISANCE_TITLES; None: not named)
        self.groups = groups
        self.Bw = np.column_stack([whitened(np.ascontiguousarray(c), phi)[0]
                                   for c in S.T]) / sigma
        self.L = np.linalg.cholesky(P + 1e-18 * np.eye(P.shape[0]))
        self._cache: dict = {}

    def evidence(self, d: np.ndarray, ok: np.ndarray, without: str | None = None) -> float:
        """``d' (I + M M')^-1 d`` [chi-square units] of a whitened, noise-normalised
        difference ``d`` (the evidence it holds with the nuisances taken out), with the
        nuisance ``without`` left out of ``M`` (the model taken as exact in it), by the
        Woodbury identity ``d'd - (M'd)' (I + M'M)^-1 (M'd)``."""
        if without is not None and self.groups is None:
            raise ValueError("this transform's columns are not named: nothing to leave out")
        dd = float(d @ d)
        if without is None:
            keep, L = list(range(self.Bw.shape[1])), self.L
        else:
            keep = [i for i, g in enumerate(self.groups) if g != without]
            if not keep:
                return dd
            L = np.linalg.cholesky(self.P[np.ix_(keep, keep)] + 1e-18 * np.eye(len(keep)))
        M = np.nan_to_num(self.Bw[:d.size][:, keep]) @ L
        M[~ok] = 0.0
        u = M.T @ d
        return dd - float(u @ np.linalg.solve(np.eye(len(keep)) + M.T @ M, u))

    def basis(self, n: int, ok: np.ndarray) -> NuisanceBasis:
        """The factor for residuals of ``n`` samples with validity mask ``ok`` (cached by
        length and valid count)."""
        key = (n, int(ok.sum()))
        f = self._cache.get(key)
        if f is None:
            M = np.nan_to_num(self.Bw[:n]) @ self.L
            if key[1] != n:             # invalid samples carry no nuisance either
                M[~ok] = 0.0
            f = NuisanceBasis(M)
            self._cache[key] = f
        return f

    def apply(self, w: np.ndarray, ok: np.ndarray) -> np.ndarray:
        """``w`` (whitened, noise-normalised; invalid samples 0) with the nuisances'
        allowed part taken out of its valid samples."""
        return self.basis(w.size, ok).taken_out(w)

    def estimate(self, w: np.ndarray, ok: np.ndarray) -> np.ndarray:
        """The nuisance deviations ``nu`` that best explain ``w`` under the prior (q,)."""
        B = np.nan_to_num(self.Bw[:w.size][ok])
        P = self.L @ self.L.T
        A = B.T @ B + np.linalg.pinv(P)
        return np.linalg.solve(A, B.T @ np.nan_to_num(w[ok]))
