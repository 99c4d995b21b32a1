"""Process subsystem: the HEX-reactor cell model and its inverse (flow reconstruction).

Model (Zhang et al. 2017, eq. 11, sign of the heat balance corrected; model notes §1)::

    dTp/dt = Fp/Vp (Tpi - Tp) + a (Tu - Tp)
    dTu/dt = Fu/Vu (Tui - Tu) + b (Tp - Tu)
    a = hA / (rho_p cp_p Vp),  b = hA / (rho_u cp_u Vu)

Temperatures in degC, flows in m^3/s, time in s. An optional first-order
temperature sensor, ``tau dTm/dt = T - Tm``, sits between the fluid temperature
T and the measured Tm (``ProcessParams.sensor_tau``, 0 = ideal sensor).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rcatool.model.plant import ProcessParams

__all__ = [
    "process_rhs", "steady_state", "reconstruct_flows", "Reconstruction",
    "decoupling_matrix", "process_jacobian", "sensor_inverse", "invert_fluid",
    "DEFAULT_MIN_DRIVE_K",
]

#: Smallest inlet-to-fluid temperature difference |Tpi - Tp|, |Tui - Tu| [K] at
#: which the flow is reconstructed; below it the decoupling matrix is too close
#: to singular and the sample is flagged ill-conditioned.
DEFAULT_MIN_DRIVE_K = 0.5


def process_rhs(Tp, Tu, Fp, Fu, proc: ProcessParams, Tpi=None, Tui=None):
    """Time derivatives of the fluid temperatures (eq. 11).

    Parameters
    ----------
    Tp, Tu : array_like
        Process- and utility-fluid temperatures [degC].
    Fp, Fu : array_like
        Process- and utility-fluid flows [m^3/s].
    proc : ProcessParams
        Process constants.
    Tpi, Tui : array_like, optional
        Inlet temperatures [degC]; default the plant constants.

    Returns
    -------
    dTp, dTu : ndarray
        [K/s]. ``dTp = Fp/Vp (Tpi - Tp) + a (Tu - Tp)``,
        ``dTu = Fu/Vu (Tui - Tu) + b (Tp - Tu)``.

    References
    ----------
    Zhang, Li, Cabassud, Dahhou (2017), IJMIC 27(4), eq. 11.
    """
    Tpi = proc.Tpi if Tpi is None else Tpi
    Tui = proc.Tui if Tui is None else Tui
    Tp, Tu, Fp, Fu = (np.asarray(v, dtype=float) for v in (Tp, Tu, Fp, Fu))
    dTp = Fp / proc.Vp * (Tpi - Tp) + proc.a * (Tu - Tp)
    dTu = Fu / proc.Vu * (Tui - Tu) + proc.b * (Tp - Tu)
    return dTp, dTu


def steady_state(Fp: float, Fu: float, proc: ProcessParams, Tpi=None, Tui=None):
    """Steady-state temperatures for constant flows (eq. 11 with dT/dt = 0).

    Solves ``[[-(alpha+a), a], [b, -(beta+b)]] [Tp, Tu] = [-alpha Tpi, -beta Tui]``
    with ``alpha = Fp/Vp``, ``beta = Fu/Vu`` [1/s].

    Returns
    -------
    Tp, Tu : float
        [degC]
    """
    Tpi = proc.Tpi if Tpi is None else Tpi
    Tui = proc.Tui if Tui is None else Tui
    alpha, beta = Fp / proc.Vp, Fu / proc.Vu
    a, b = proc.a, proc.b
    M = np.array([[-(alpha + a), a], [b, -(beta + b)]])
    Tp, Tu = np.linalg.solve(M, np.array([-alpha * Tpi, -beta * Tui]))
    return float(Tp), float(Tu)


def flow_sensitivity(F: float, V: float, a_hx: float, T_in: float, T_other: float) -> float:
    """Steady-state sensitivity of one fluid's temperature to its own flow [K per unit ln F].

    One row of eq. 11 with the other fluid's temperature held (the output-error
    form, model.md sec. 6): ``0 = g (T_in - T) + a_hx (T_other - T)``, ``g = F/V``,
    so ``T = (g T_in + a_hx T_other) / (g + a_hx)`` and

        dT / d(ln F) = g a_hx (T_in - T_other) / (g + a_hx)^2.
    """
    g = F / V
    return g * a_hx * (T_in - T_other) / (g + a_hx) ** 2


def decoupling_matrix(Tp: float, Tu: float, proc: ProcessParams, Tpi=None, Tui=None) -> np.ndarray:
    """Decoupling matrix of eq. 11 w.r.t. the inputs (Fp, Fu), relative degree 1 each.

    ``D = diag((Tpi - Tp)/Vp, (Tui - Tu)/Vu)`` [K/m^3]; the process is
    left-invertible wherever D is non-singular (Zhang et al. 2017, §3, Theorem 2;
    model notes §1).
    """
    Tpi = proc.Tpi if Tpi is None else Tpi
    Tui = proc.Tui if Tui is None else Tui
    return np.diag([(Tpi - Tp) / proc.Vp, (Tui - Tu) / proc.Vu])


def process_jacobian(Tp: float, Tu: float, Fp: float, Fu: float, proc: ProcessParams) -> np.ndarray:
    """Jacobian d(dT/dt)/dT of eq. 11 at a point [1/s]; its eigenvalues are the process poles."""
    return np.array([[-Fp / proc.Vp - proc.a, proc.a],
                     [proc.b, -Fu / proc.Vu - proc.b]])


def sensor_inverse(Tm, dTm, d2Tm, tau: float):
    """Fluid temperature and its rate from a first-order sensor's reading.

    Sensor ``tau dTm/dt = T - Tm`` inverted: ``T = Tm + tau dTm/dt`` and
    ``dT/dt = dTm/dt + tau d2Tm/dt2``.

    Parameters
    ----------
    Tm, dTm, d2Tm : array_like
        Measured temperature [degC], its first [K/s] and second [K/s^2] derivative.
    tau : float
        Sensor time constant [s]; 0 returns the inputs unchanged.
    """
    Tm = np.asarray(Tm, dtype=float)
    dTm = np.asarray(dTm, dtype=float)
    if tau == 0:
        return Tm, dTm
    if d2Tm is None:
        raise ValueError("sensor_inverse: a sensor lag needs the second derivative")
    return Tm + tau * dTm, dTm + tau * np.asarray(d2Tm, dtype=float)


def invert_fluid(T, dT, T_other, T_in, V: float, a_hx: float):
    """Flow of one fluid from its temperature and rate: one row of the inverse of eq. 11.

    ``F = V (dT/dt - a_hx (T_other - T)) / (T_in - T)`` [m^3/s], with ``a_hx`` =
    a (process fluid) or b (utility fluid) [1/s], V [m^3], temperatures [degC],
    dT/dt [K/s]. No conditioning guard (see :func:`reconstruct_flows`).
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        return V * (np.asarray(dT, dtype=float) - a_hx * (np.asarray(T_other) - T)) / (T_in - T)


@dataclass(frozen=True)
class Reconstruction:
    """Flows reconstructed by inverting eq. 11, with their conditioning flags.

    Attributes
    ----------
    Fp, Fu : ndarray
        Reconstructed flows [m^3/s]; NaN where the sample is ill-conditioned.
    ok_p, ok_u : ndarray of bool
        True where the reconstruction is well conditioned and plausible.
    drive_p, drive_u : ndarray
        Inlet-to-fluid temperature differences Tpi - Tp, Tui - Tu [K].
    """

    Fp: np.ndarray
    Fu: np.ndarray
    ok_p: np.ndarray
    ok_u: np.ndarray
    drive_p: np.ndarray
    drive_u: np.ndarray


def reconstruct_flows(Tp, Tu, dTp, dTu, proc: ProcessParams, Tpi=None, Tui=None, *,
                      min_drive: float = DEFAULT_MIN_DRIVE_K, max_flow=None) -> Reconstruction:
    """Reconstruct the unmeasured flows from temperatures and their derivatives.

    Left inverse of eq. 11 (Zhang et al. 2017, §5.2.2, corrected in model notes §1)::

        Fp~ = Vp (dTp/dt - a (Tu - Tp)) / (Tpi - Tp)
        Fu~ = Vu (dTu/dt - b (Tp - Tu)) / (Tui - Tu)

    Parameters
    ----------
    Tp, Tu : array_like
        Fluid temperatures [degC] (smoothed; sensor lag already inverted).
    dTp, dTu : array_like
        Their time derivatives [K/s].
    proc : ProcessParams
        Process constants.
    Tpi, Tui : array_like, optional
        Measured inlet temperatures [degC]; default the plant constants.
    min_drive : float
        Smallest |Tpi - Tp| and |Tui - Tu| [K] accepted; nearer samples are
        flagged (the division would amplify noise without bound).
    max_flow : (float, float), optional
        Plausibility bounds [m^3/s] for (Fp, Fu): flows above the bound or below
        -5 % of it are flagged. Default: no bound.

    Returns
    -------
    Reconstruction
        Flows [m^3/s] and per-sample conditioning flags. A sample is flagged when
        the drive is below ``min_drive``, the flow is not finite, or outside the
        ``max_flow`` bounds.
    """
    Tpi = proc.Tpi if Tpi is None else Tpi
    Tui = proc.Tui if Tui is None else Tui
    Tp, Tu, dTp, dTu = (np.asarray(v, dtype=float) for v in (Tp, Tu, dTp, dTu))
    drive_p = np.broadcast_to(Tpi - Tp, Tp.shape).astype(float)
    drive_u = np.broadcast_to(Tui - Tu, Tu.shape).astype(float)
    ok_p = np.abs(drive_p) >= min_drive
    ok_u = np.abs(drive_u) >= min_drive
    Fp = invert_fluid(Tp, dTp, Tu, Tpi, proc.Vp, proc.a)
    Fu = invert_fluid(Tu, dTu, Tp, Tui, proc.Vu, proc.b)
    ok_p &= np.isfinite(Fp)
    ok_u &= np.isfinite(Fu)
    if max_flow is not None:
        fp_max, fu_max = max_flow
        ok_p &= (Fp <= fp_max) & (Fp >= -0.05 * fp_max)
        ok_u &= (Fu <= fu_max) & (Fu >= -0.05 * fu_max)
    Fp = np.where(ok_p, Fp, np.nan)
    Fu = np.where(ok_u, Fu, np.nan)
    return Reconstruction(Fp=Fp, Fu=Fu, ok_p=ok_p, ok_u=ok_u, drive_p=drive_p, drive_u=drive_u)
