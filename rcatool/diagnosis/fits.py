"""Fits of every candidate cause over a window: the evidence the decision rule weighs.

For a valve, each cause i is a hypothesis "parameter theta_i changed by Delta
at onset t0, abruptly or along a linear ramp of length T_r". It is *replayed*
in output-error form (:mod:`rcatool.model.replay`, model notes sec. 6): the
exact ZOH valve model (eq. 12), from the valve state at the window start and
driven by the logged command, feeds the fluid's heat balance (eq. 11) with the
other fluid's measured temperature as a known input, and the replayed reading
is compared with the *measured* one. No derivative of noisy data enters, so
the shape of a fast transient (which separates an instant pressure-drop step
from a leak's second-order response) is not smoothed away. The replay has the valve's
characteristic and, when it has dry friction, the Karnopp stick-slip (model notes §7):
a window starts from the valve model replayed over the minute before it
(:func:`window_start_state`: a dead band's position is set by the command history, which
the frictionless observer does not track), and a faulty replay restarts at its onset
from the nominal replay's travel, rate and stuck flag there. A change there from before
the window (onset at or before its first sample) was there over those commands too: its
replay starts from the state the changed valve's model leaves at the window start.

The residual ``T_meas - T_i`` is AR-whitened with the baseline's noise model
and divided by its whitened noise std, so its sum of squares is ``-2 ln L``
up to a constant; the model's nuisance parameters (hA, Cv, the sensor lag,
an unlogged inlet's offset) are maximised out with their prior
(:mod:`rcatool.diagnosis.nuisance`), which leaves the objective

    J_i(Delta, t0, T_r) = r' (I + B P B')^-1 r      [chi-square units].

Delta is fitted by a safeguarded 1-D Gauss-Newton for every onset on a grid
(coarse, then refined to one sample), and ramps of increasing length are
tried. A dead band appearing on a model without one, or growing to several times
the model's, is not smooth in its size, so its size is searched
(:data:`SEARCHED_CAUSES`): screened at halvings of its bound, refined by
shrinking multiplicative steps. :func:`fit_window` returns each cause's best
hypothesis with ``J``,
its curvature in Delta (the Fisher information, which gives the 1-sigma of
Delta and the power of the test) and the no-change objective ``J_0``;
:mod:`rcatool.diagnosis.decision` turns them into a verdict.
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from rcatool.diagnosis.nuisance import NuisancePrior, NuisanceTransform, sensitivities
from rcatool.model.actuator import characteristic_args, command_moved, flow_gain
from rcatool.model.friction import (friction_args, friction_travel, has_dry_friction,
                                    initially_stuck)
from rcatool.model.faults import CAUSE_IDS, change_bounds, changed_valve, sensitivity_step
from rcatool.model.plant import ValveParams
from rcatool.model.replay import replay_temperature
from rcatool.signal.noise import whitened

__all__ = ["FluidContext", "FitProblem", "CandidateFit", "WindowFits", "fit_window",
           "fit_quasi_static", "fit_at", "window_start_state", "ONSET_SEARCH_S", "MIN_RAMP_S",
           "PREROLL_S", "PREROLL_MAX_S", "timing_scale", "best_abrupt", "SEARCHED_CAUSES",
           "SEARCH_HALVINGS"]

#: Ramp onsets are searched this long before the ramp's end at the detection [s].
ONSET_SEARCH_S = 5.0
#: Shortest ramp tried [s] (shorter is an abrupt change to the fits' resolution).
MIN_RAMP_S = 4.0
#: Gauss-Newton on Delta: at most this many iterations, stopping when a step moves Delta
#: by less than GN_TOL of its size (or of 0.1 % of nominal).
GN_MAX_ITER = 12
GN_TOL = 1e-4
#: ... or when the step promises to lower J by less than this [chi-square units]: no
#: decision threshold (tens of units) resolves it.
GN_J_TOL = 1e-2
#: Onset refinements start from this many of the best grid points.
REFINE_STARTS = 3
#: Causes fitted by a search over their size when the model has no dry friction: a band
#: appearing on a frictionless stem is no perturbation of its response but a new
#: behaviour (it sticks, then slips), so J is piecewise in the band's size and the slope
#: of a small step (1e-3 of the scale, a band of 0.003 % of travel) says nothing of it
#: (measured on a closed-loop utility valve whose band grew over 130 s: J = 2066, 2068,
#: 2074, 2065, 2063, 1997, 1968 for Fc = 0.3, 50, 200, 500, 1000, 2000, 3000 N; fitted by
#: slopes the change stayed at none while a leak, J = 2018, took the window). On a model
#: with a band the two-sided slopes (FitProblem.two_sided) follow a small change of it,
#: which moves the stick and slip instants, but a band growing to several times the
#: healthy one sticks through moves the healthy one followed: the same new behaviour. There
#: the search screens the growths beyond the model's band, from the slopes' fit, and keeps
#: whichever J is lower (measured on a
#: closed-loop utility valve with its calibrated band, growing by 1632 N over 179 s: the
#: slopes fitted -109 N and viscous friction at its bound took the window; searched, 2830 N
#: and stiction named).
SEARCHED_CAUSES = frozenset({"stiction"})
#: A searched cause is screened at its bound's size and this many successive halvings of
#: it, on each side of no change the bounds allow ...
SEARCH_HALVINGS = 6
#: ... and its fit refines the best of them by multiplicative steps from sqrt(2) down to
#: SEARCH_FINEST_FACTOR; its curvature is the secant across SEARCH_SECANT of the size
#: (J's ripple averages out over it, where a tiny step measures the ripple).
SEARCH_FINEST_FACTOR = 1.02
SEARCH_SECANT = 0.1
#: Threads searching the causes of one window in parallel (the replays release the GIL).
FIT_THREADS = 2
#: A sensor lag is replayed only when it spans this many integration sub-steps (RK4's
#: stability and accuracy); shorter lags enter to first order.
LAG_REPLAY_STEPS = 3.0
#: The valve of a window with dry friction starts from its model replayed from this long
#: [s] before the last command move that broke its stem away (:func:`window_start_state`).
PREROLL_S = 60.0
#: ... looked for over at most this long before the window [s] (the history the engine
#: keeps for its fits).
PREROLL_MAX_S = 1800.0


def window_start_state(valve: ValveParams, pc: np.ndarray, X: np.ndarray, dt: float,
                       nsub: int, ramp: bool = False) -> tuple:
    """The valve state a fit window replays from, at the last of the rows given.

    ``X`` (n, 2) is the detection observer's state over the rows [lo, a] (travel [model
    units], rate [model units/s]) and ``pc`` the acting command [Pa] over the same rows;
    the window starts at the last one, ``a``. A frictionless valve starts from the
    observer's state at ``a``, ``(X, X')``. A valve with dry friction holds a position
    anywhere in its dead band, set by the command history (a hysteresis), which the
    frictionless observer does not know (it sits part of the way between the flow's travel
    and its own frictionless model). So its start is its own model's: the valve alone
    (Karnopp, :func:`rcatool.model.friction.friction_travel`, ``nsub`` sub-steps per period
    ``dt`` [s], as the replay integrates it) replayed over the commands up to ``a`` from
    the observer's state at a start ``lo`` (stuck by :func:`initially_stuck`). After a
    move that breaks the stem away its position no longer depends on that start, so
    ``lo`` is PREROLL_S before the last row whose command differs from the window's first
    by more than the ``2 Fs / Aa`` a stuck stem can hold (between the two the stem must
    have moved), or the first row given when there is none: a band's position is set by
    the last moves, minutes before the window when they come from an operator.
    The commands hold over each period, or with ``ramp`` go in a straight line between
    samples, as the fit's replay takes them.
    Returns ``(X, X', stuck)`` (a single row: the observer's state with
    :func:`initially_stuck`).
    """
    x0 = (float(X[-1, 0]), float(X[-1, 1]))
    if not has_dry_friction(valve):
        return x0
    if X.shape[0] < 2:
        return (*x0, initially_stuck(valve, x0[1]))
    Fc, Fs, v_eps = friction_args(valve)
    moved = np.flatnonzero(np.abs(pc[:-1] - pc[-1]) > 2.0 * Fs / valve.Aa)
    lo = max(0, int(moved[-1]) - int(round(PREROLL_S / dt))) if moved.size else 0
    state = np.array([float(X[lo, 0]), float(X[lo, 1]),
                      1.0 if initially_stuck(valve, X[lo, 1]) else 0.0])
    friction_travel(np.ascontiguousarray(pc[lo:] if ramp else pc[lo:-1], dtype=float),
                    float(dt), int(nsub), valve.m, valve.mu, valve.k, valve.Aa, Fc, Fs, v_eps,
                    state, bool(ramp))
    return (float(state[0]), float(state[1]), bool(state[2] != 0.0))


@dataclass(frozen=True)
class FluidContext:
    """Everything the output-error replay of one valve needs, over a stretch of samples.

    Attributes
    ----------
    T_meas : ndarray
        Measured reading of this valve's fluid [degC].
    T0, Tm0 : ndarray
        Smoothed fluid temperature (sensor lag inverted) and smoothed reading [degC].
    T_other, dT_other : ndarray
        The other fluid's temperature [degC] and rate [K/s] (its reading, lag-inverted
        when the sensor lags).
    T_in : ndarray
        Inlet temperature of this fluid [degC] per sample.
    V : float
        Fluid volume [m^3].
    a_hx : float
        Heat-exchange rate of this fluid (a or b of eq. 11) [1/s].
    tau : float
        Sensor time constant [s].
    nsub : int
        Integration sub-steps per sample.
    dt : float
        Sample period [s].
    dTm0 : ndarray, optional
        Rate of the smoothed reading [K/s] (for a perturbed sensor lag).
    ramp : bool
        The command goes in a straight line between samples instead of holding
        (:func:`rcatool.model.replay.command_ramps`).
    """

    T_meas: np.ndarray
    T0: np.ndarray
    Tm0: np.ndarray
    T_other: np.ndarray
    dT_other: np.ndarray
    T_in: np.ndarray
    V: float
    a_hx: float
    tau: float
    nsub: int
    dt: float
    dTm0: np.ndarray | None = None
    ramp: bool = False

    def replay(self, valve: ValveParams, pc, x0, a: int, b: int, cause_idx: int = 0,
               delta: float = 0.0, onset: int = 0, ramp_n: float = 0.0, *, fluid0=None,
               inlet_offset: float = 0.0, hx_scale: float = 1.0):
        """Replay over samples [a, b): returns (F, T, Tm) (see :mod:`rcatool.model.replay`).

        ``x0`` = (X, X') [model units, model units/s] at sample a, or (X, X', stuck) with
        the dry friction's stuck flag (default :func:`initially_stuck`, the rate's rule);
        ``fluid0`` = (T, Tm) at sample a overrides the smoothed temperatures;
        ``inlet_offset`` [K] is added to the inlet temperature and ``hx_scale``
        multiplies the heat-exchange rate (the model perturbed, for sensitivities).
        """
        return self.replay_states(valve, pc, x0, a, b, cause_idx, delta, onset, ramp_n,
                                  fluid0=fluid0, inlet_offset=inlet_offset,
                                  hx_scale=hx_scale)[:3]

    def replay_states(self, valve: ValveParams, pc, x0, a: int, b: int, cause_idx: int = 0,
                      delta: float = 0.0, onset: int = 0, ramp_n: float = 0.0, *, fluid0=None,
                      inlet_offset: float = 0.0, hx_scale: float = 1.0, tau=None,
                      T_other=None):
        """As :meth:`replay`, also returning the valve velocity X', travel X and stuck flag
        per sample: (F, T, Tm, X', X, stuck)."""
        T0, S0 = (self.T0[a], self.Tm0[a]) if fluid0 is None else fluid0
        T_in = self.T_in[a:b] + inlet_offset if inlet_offset else self.T_in[a:b]
        To = self.T_other[a:b] if T_other is None else T_other
        stuck = bool(x0[2]) if len(x0) > 2 else initially_stuck(valve, x0[1])
        X_full, code, R = characteristic_args(valve)
        Fc, Fs, v_eps = friction_args(valve)
        return replay_temperature(
            cause_idx, valve.m, valve.mu, valve.k, valve.Aa, flow_gain(valve), valve.dP,
            X_full, code, R, Fc, Fs, v_eps,
            self.dt, self.nsub, np.ascontiguousarray(pc[a:b]), bool(self.ramp), float(x0[0]),
            float(x0[1]),
            stuck, float(delta), int(onset), float(ramp_n), float(T0), float(S0),
            np.ascontiguousarray(To), np.ascontiguousarray(self.dT_other[a:b]),
            np.ascontiguousarray(T_in), self.V, self.a_hx * hx_scale,
            self.tau if tau is None else float(tau))

    def lag_sensitivity(self, valve: ValveParams, pc, x0, a: int, b: int,
                        dtau: float, y0=None) -> np.ndarray:
        """d(reading)/d(sensor lag) over [a, b) [K/s], by a finite step ``dtau`` [s].

        A longer lag makes the replayed reading trail its fluid, and the other
        fluid's measured temperature (an input of the replay) trail *its* fluid,
        so both move: the input by ``dtau`` times its rate, the output through
        the sensor. Where the lag is below a few integration sub-steps the sensor
        is not replayed (RK4 would be unstable there) and its first-order effect,
        ``-dtau dS/dt``, is used instead. ``y0``: the nominal replayed reading, when the
        caller has it.
        """
        if y0 is None:
            _, _, y0 = self.replay(valve, pc, x0, a, b)
        rate0 = float(self.dTm0[a]) if self.dTm0 is not None else 0.0
        To = self.T_other[a:b] + dtau * self.dT_other[a:b]
        fluid0 = (self.T0[a] + dtau * rate0, self.Tm0[a])
        h = self.dt / self.nsub
        if self.tau + dtau >= LAG_REPLAY_STEPS * h:
            y1 = self.replay_states(valve, pc, x0, a, b, fluid0=fluid0, tau=self.tau + dtau,
                                    T_other=To)[2]
            return (y1 - y0) / dtau
        y1 = self.replay_states(valve, pc, x0, a, b, fluid0=fluid0, T_other=To)[2]
        grad = np.gradient(y0, self.dt) if y0.size > 1 else np.zeros_like(y0)
        return (y1 - y0) / dtau - grad


@dataclass(frozen=True)
class CandidateFit:
    """Best fit of one cause over a window.

    Attributes
    ----------
    cause : str
    delta : float
        Fitted parameter change [SI unit of the parameter].
    onset_index : int
        Onset sample (window-local).
    ramp_s : float
        Ramp length [s] (0 = abrupt).
    J : float
        Objective at the fit [chi-square units] (module doc).
    n : int
        Whitened samples used.
    curvature : float
        ``d^2 J / d Delta^2 / 2`` at the fit [per unit^2]: ``1/sqrt`` of it is the
        1-sigma of Delta, and ``Delta^2`` times it the evidence a change of that size
        gives.
    residual_rms : float
        RMS of ``T_meas - T_i`` over the window [K].
    score : float
        Posterior weight among the causes (set by the decision rule).
    flow : ndarray or None
        The fitted flow over the window [m^3/s] (for figures).
    """

    cause: str
    delta: float
    onset_index: int
    ramp_s: float
    J: float
    n: int
    curvature: float
    residual_rms: float
    score: float = 0.0
    flow: np.ndarray | None = None

    @property
    def delta_std(self) -> float:
        """1-sigma of ``delta`` [its unit] (NaN when the data do not bound it)."""
        return 1.0 / math.sqrt(self.curvature) if self.curvature > 0 else float("nan")


@dataclass(frozen=True)
class WindowFits:
    """Every cause's best abrupt and ramped fit over one window, and the no-change objective
    ``J0`` [chi-square units] over ``n`` whitened samples."""

    candidates: tuple[CandidateFit, ...]   # abrupt changes, catalog order
    ramps: tuple[CandidateFit | None, ...]  # ramps, catalog order (None: not tried)
    J0: float
    n: int
    window: tuple[int, int]
    commands_moved: bool
    problem: "FitProblem" = field(repr=False, default=None)
    # cause -> the window it was fitted on (a fit maximised over the healthy dead band:
    # each cause on its own band, ``problem`` the best one's); None: all on ``problem``
    problems: dict | None = field(repr=False, default=None)
    # cause -> every (dead band [% of travel], Fs / Fc, J) it was fitted at in such a fit
    band_profiles: dict | None = field(repr=False, default=None)



class _Whitened:
    """A whitened, noise-normalised residual ``w`` (validity mask ``ok``) whose nuisance
    part is not yet taken out: it is kept as the coordinates ``z`` in the window's
    :class:`~rcatool.diagnosis.nuisance.NuisanceBasis` (None: no nuisances), so that the
    fits' inner products cost one pass over the samples instead of three
    (``<Pa, Pb> = a'b - sum_i g_i z_a,i z_b,i``)."""

    __slots__ = ("w", "ok", "z", "basis")

    def __init__(self, w, ok, z, basis):
        self.w, self.ok, self.z, self.basis = w, ok, z, basis

    def full(self) -> np.ndarray:
        """The residual with the nuisances taken out (``||.||^2`` is J)."""
        return self.w if self.basis is None else self.basis.taken_out(self.w, self.z)

    def dot(self, other: "_Whitened") -> float:
        """Inner product of the two residuals with their nuisances taken out."""
        if self.basis is None and other.basis is None:
            return float(self.w @ other.w)
        if self.basis is other.basis:
            return float(self.w @ other.w) - float((self.basis.g * self.z) @ other.z)
        return float(self.full() @ other.full())

    def minus(self, other: "_Whitened", scale: float) -> "_Whitened":
        """``(self - other) * scale``."""
        if self.basis is other.basis:
            return _Whitened((self.w - other.w) * scale, self.ok,
                             None if self.z is None else (self.z - other.z) * scale, self.basis)
        return _Whitened((self.full() - other.full()) * scale, self.ok, None, None)


class FitProblem:
    """One valve's window [a, b): replay, whiten, take the nuisances out, fit Delta.

    Parameters
    ----------
    valve : ValveParams
        The model the change is relative to.
    pc : ndarray
        Command [Pa] (indexed like the context).
    ctx : FluidContext
    x0 : (float, float)
        Valve state at sample ``a``.
    phi, sigma : ndarray, float
        Whitening AR model and whitened noise std [K] (from the baseline).
    a, b : int
        The window.
    prior : NuisancePrior or None
        The nuisances' prior (None: the model is taken as exact).
    start_of : callable or None
        ``start_of(valve, shift=0.0)``: the state at sample ``a`` of a valve model that
        was there before the window too, with the command shifted by ``shift`` [Pa]
        (:func:`window_start_state` over the rows before it); None: ``x0`` for any model.
    """

    def __init__(self, valve: ValveParams, pc, ctx: FluidContext, x0, phi, sigma: float,
                 a: int, b: int, prior: NuisancePrior | None = None, start_of=None):
        self.valve, self.pc, self.ctx, self.x0, self.phi = valve, pc, ctx, x0, phi
        self.prior = prior
        self.start_of = start_of if start_of is not None else (lambda _valve, _shift=0.0: x0)
        self.sigma = float(sigma)
        self.a, self.b = a, b
        self.y = np.ascontiguousarray(ctx.T_meas[a:b], dtype=float)
        self.bounds = change_bounds(valve)
        #: the objective's first-order model is taken from both sides of no change (see
        #: :meth:`_side_slopes`): a valve with dry friction has a kink there
        self.two_sided = has_dry_friction(valve)
        #: finite-difference step of each cause's signature [SI unit of its parameter]
        self.steps = {cid: sensitivity_step(valve, cid, self.bounds[cid][2])
                      for cid in CAUSE_IDS}
        # nominal replay of the whole window: states to restart faulty replays at the onset
        F, T, S, V, X, stuck = ctx.replay_states(valve, pc, x0, a, b)
        self.c0 = flow_gain(valve)
        if valve.characteristic == "linear":
            # the travel as F / c0, the arithmetic of the linear valve before the replay
            # returned its travel (bit for bit the same fits)
            X = F / self.c0 if self.c0 else np.zeros_like(F)
        self.nom = (X, V, T, S, stuck)
        self._w0 = None
        #: per-sample scale of the residual for the commands' unknown timing (None: known)
        self.scale = timing_scale(S, self.sigma) if ctx.ramp else None
        self.nuisance = None
        if prior is not None:
            Smat, P, groups = sensitivities(valve, pc, ctx, x0, a, b, prior, y0=S)
            if self.scale is not None:
                Smat = Smat * self.scale[:, None]
            self.nuisance = NuisanceTransform(Smat, P, phi, self.sigma, groups)

    def on_model(self, valve: ValveParams, stop: int | None = None) -> "FitProblem":
        """The same window (up to window sample ``stop``, default its end), data, noise
        model and nuisances' prior, with the changes relative to ``valve`` (there before
        the window too: started from ``start_of(valve)``)."""
        b = self.b if stop is None else self.a + int(stop)
        return FitProblem(valve, self.pc, self.ctx, self.start_of(valve), self.phi,
                          self.sigma, self.a, b, self.prior, start_of=self.start_of)

    def residual(self, ci: int, delta: float, onset: int, ramp_n: float, stop=None):
        """Measured minus replayed reading [K] over the window (up to ``stop``)."""
        b = self.b if stop is None else self.a + stop
        S = self.nom[3]
        if delta == 0.0:
            return self.y[: b - self.a] - S[: b - self.a]
        return self._residual_of(*self._changed(ci, delta, onset, ramp_n, b))

    def _residual_of(self, k: int, Tm: np.ndarray) -> np.ndarray:
        """Measured minus replayed reading [K]: the nominal replay up to window sample k,
        ``Tm`` (a changed replay from k) after it."""
        return self.y[: k + Tm.size] - np.concatenate([self.nom[3][:k], Tm])

    def _changed(self, ci: int, delta: float, onset: int, ramp_n: float, b: int):
        """(k, Tm): the reading replayed with the change from window sample k (the onset,
        within the window) to history row b, restarted from the nominal replay's state."""
        k = int(min(max(onset, 0), b - self.a - 1))
        X1, X2, T, S, st = self.nom
        x = (X1[k], X2[k], st[k])
        if k == 0:
            # the change reached before the window: its kernel's fraction at sample 0
            before = 1.0 if ramp_n <= 0.0 else min(1.0, max(0.0, -onset / ramp_n))
            x = self._start_changed(ci, delta * before, x)
        _, _, Tm = self.ctx.replay(self.valve, self.pc, x, self.a + k, b,
                                   ci, delta, onset - k, ramp_n, fluid0=(T[k], S[k]))
        return k, Tm

    def _start_changed(self, ci: int, delta: float, x):
        """The valve state at the window start of the model with a change ``delta`` of
        cause ``ci`` there over the commands before the window, or ``x`` (the nominal
        replay's) when the change leaves the travel's dynamics as they are (none, a
        pressure drop) or neither model has dry friction: a frictionless valve's state
        is the observer's under any model, while a stuck stem's position is set by the
        friction, spring, damping and actuator force that held it (eq. 12 with Karnopp
        friction, model notes §7)."""
        cause = CAUSE_IDS[ci]
        if delta == 0.0 or cause == "pressure_drop":
            return x
        v, shift = changed_valve(self.valve, cause, delta)
        if not (self.two_sided or has_dry_friction(v)):
            return x
        return self.start_of(v, shift)

    def wres(self, ci: int, delta: float, onset: int, ramp_n: float, stop=None):
        """The whitened, noise-normalised residual with the nuisances taken out, and its
        validity mask: ``||w||^2`` is the objective J."""
        r = self._whitened(ci, delta, onset, ramp_n, stop)
        return r.full(), r.ok

    def objective_all_along(self, valve: ValveParams) -> float:
        """``J`` of the hypothesis that the window's valve is ``valve`` (the model with some
        of its constants changed), and was so before the window too: replayed from the
        state ``start_of(valve)`` that model leaves at the window start (a dead band's
        position is set by the moves before it), from the window's first sample."""
        _, _, Tm = self.ctx.replay(valve, self.pc, self.start_of(valve), self.a, self.b)
        w = self._whiten(self.y - Tm)
        return w.dot(w)

    def distance(self, ci: int, delta: float, onset: int, ramp_n: float,
                 delta_b: float = 0.0, onset_b: int = 0) -> float:
        """``||w(delta, onset) - w(delta_b, onset_b)||^2`` over the window: how far apart
        two hypotheses of cause ``ci`` (same ramp) leave the transformed residual; with the
        defaults, the evidence the change adds against no change. Computed in the
        nuisance basis's coordinates (no full transform of either residual)."""
        d = self._whitened(ci, delta, onset, ramp_n).minus(
            self._whitened(ci, delta_b, onset_b, ramp_n), 1.0)
        return d.dot(d)

    def distance_without(self, ci: int, delta: float, onset: int) -> dict:
        """The evidence :meth:`distance` gives an abrupt change ``delta`` of cause ``ci`` at
        window sample ``onset`` against no change, with each nuisance in turn taken as
        exact ({nuisance: chi-square units}; key ``every``: all of them exact). What a
        nuisance's removal adds back is the part of the change that nuisance imitates
        within its prior. Empty without nuisances."""
        if self.nuisance is None or self.nuisance.groups is None:
            return {}
        w0 = self._whitened(0, 0.0, 0, 0.0)
        d = self._whitened(ci, delta, onset, 0.0).w - w0.w
        ok = w0.ok
        out = {g: self.nuisance.evidence(d, ok, without=g)
               for g in dict.fromkeys(self.nuisance.groups)}
        out["every"] = float(d @ d)
        return out

    def _whitened(self, ci: int, delta: float, onset: int, ramp_n: float,
                  stop=None) -> "_Whitened":
        """:meth:`wres` in the nuisance basis's coordinates (:class:`_Whitened`).

        Over the whole window a change leaves the residual as it is before its onset k:
        the whitening (a causal filter) and the coordinates are updated from the no-change
        residual's over samples k.. only, which is what makes screening late onsets cheap.
        """
        if stop is not None:
            return self._whiten(self.residual(ci, delta, onset, ramp_n, stop))
        if self._w0 is None:
            self._w0 = self._whiten(self.residual(0, 0.0, 0, 0.0))
        w0 = self._w0
        if delta == 0.0:
            return w0
        k, Tm = self._changed(ci, delta, onset, ramp_n, self.b)
        if not np.isfinite(Tm).all():
            return self._whiten(self._residual_of(k, Tm))
        p = self.phi.shape[0]
        dr = np.concatenate([np.zeros(p), self.nom[3][k:] - Tm])   # the residual's change
        if self.scale is not None:
            dr[p:] *= self.scale[k:]
        dw = whitened(dr, self.phi)[0][p:] * (w0.ok[k:] / self.sigma)
        w = w0.w.copy()
        w[k:] += dw
        z = None if w0.basis is None else w0.z + w0.basis.At[:, k:] @ dw
        return _Whitened(w, w0.ok, z, w0.basis)

    def _whiten(self, r: np.ndarray) -> "_Whitened":
        if self.scale is not None:
            r = r * self.scale[:r.size]
        w, ok = whitened(r, self.phi)
        w = w / self.sigma
        if self.nuisance is None:
            return _Whitened(w, ok, None, None)
        basis = self.nuisance.basis(w.size, ok)
        return _Whitened(w, ok, basis.coords(w), basis)

    def fit_delta(self, ci: int, onset: int, ramp_n: float, stop=None, start=None):
        """The best Delta of cause ``ci`` at a fixed onset and ramp; returns (delta, J, n,
        curvature). A cause of SEARCHED_CAUSES is searched (:meth:`_search_delta`), on a
        model with dry friction from the Gauss-Newton fit (:meth:`_gauss_newton`); every
        other cause is that Gauss-Newton fit."""
        if self.searched(ci):
            return self._search_delta(ci, onset, ramp_n, stop, start)
        fit = self._gauss_newton(ci, onset, ramp_n, stop, start)
        if CAUSE_IDS[ci] in SEARCHED_CAUSES:
            found = self._search_delta(ci, onset, ramp_n, stop, fit[0], fit[1])
            if found is not None and found[1] < fit[1]:
                return found
        return fit

    def _gauss_newton(self, ci: int, onset: int, ramp_n: float, stop, start):
        """Safeguarded Gauss-Newton on Delta; returns (delta, J, n, curvature).

        The first Jacobian is a finite difference; later ones are secants
        through the last two iterates (one residual per iteration). Stops when
        the step falls below GN_TOL of the parameter's scale, or when the decrease of J
        the local quadratic model promises for it is below GN_J_TOL (dry friction
        makes J ripple at that scale, where the secants only chase the ripple).
        """
        lo, hi, _ = self.bounds[CAUSE_IDS[ci]]
        h = self.steps[CAUSE_IDS[ci]]
        d = 0.0 if start is None else float(np.clip(start, lo, hi))
        if d == 0.0 and self.two_sided:
            # from no change, start on the side whose first-order model promises more
            d, w, Jv = self._best_side(ci, onset, ramp_n, stop)
        else:
            w = self._whitened(ci, d, onset, ramp_n, stop)
            hd = h if d + h <= hi else -h
            Jv = self._whitened(ci, d + hd, onset, ramp_n, stop).minus(w, 1.0 / hd)
        ssr = w.dot(w)
        jj = Jv.dot(Jv)
        for _ in range(GN_MAX_ITER):
            if jj <= 0:
                break
            g = w.dot(Jv)
            step = -g / jj
            accepted = False
            for _ in range(6):
                dn = float(np.clip(d + step, lo, hi))
                s_ = dn - d
                if dn == d or -(2.0 * s_ * g + s_ * s_ * jj) < GN_J_TOL:
                    break
                wn = self._whitened(ci, dn, onset, ramp_n, stop)
                sn = wn.dot(wn)
                if sn <= ssr:
                    accepted = True
                    break
                step *= 0.5
            if not accepted:
                break
            moved = dn - d
            Js = wn.minus(w, 1.0 / moved)
            d, w, ssr = dn, wn, sn
            js = Js.dot(Js)
            if js > 0:
                Jv, jj = Js, js
            if abs(moved) <= GN_TOL * max(abs(d), h):
                break
        return d, ssr, int(w.ok.sum()), jj

    def _search_sizes(self, ci: int, side: float | None = None) -> list[float]:
        """The sizes a searched cause is screened at: each allowed bound and
        SEARCH_HALVINGS halvings of it (``side`` +1 or -1: that side only). On a model
        with dry friction only the growths beyond its own band (Fc): the slopes follow a
        change of the order of the band, the search is for the new behaviour beyond it."""
        lo, hi, _ = self.bounds[CAUSE_IDS[ci]]
        out = []
        for b in (hi, lo):
            if b != 0.0 and (side is None or side * b > 0):
                out += [b * 0.5 ** j for j in range(SEARCH_HALVINGS + 1)]
        if self.two_sided:
            out = [x for x in out if x > self.valve.coulomb_friction]
        return out

    def _search_delta(self, ci: int, onset: int, ramp_n: float, stop, start,
                      start_J: float | None = None):
        """:meth:`fit_delta` of a cause in SEARCHED_CAUSES: the best screened size (or
        ``start``), refined by multiplicative steps (sqrt(2), shrinking to
        SEARCH_FINEST_FACTOR) while J falls; the curvature is the secant across
        SEARCH_SECANT of the size found. ``start_J``: ``start``'s J, from a fit that has
        already refined it locally; None is returned when no screened size beats it."""
        lo, hi, _ = self.bounds[CAUSE_IDS[ci]]

        def J(d):
            w = self._whitened(ci, d, onset, ramp_n, stop)
            return w.dot(w), w

        d = 0.0 if start is None else float(np.clip(start, lo, hi))
        cur, w = (start_J, None) if start_J is not None else J(d)
        for x in self._search_sizes(ci):
            jx, wx = J(x)
            if jx < cur:
                d, cur, w = x, jx, wx
        if w is None:
            return None
        fac = math.sqrt(2.0)
        while d != 0.0:
            moved = False
            for x in (d * fac, d / fac):
                x = float(np.clip(x, lo, hi))
                if x == d:
                    continue
                jx, wx = J(x)
                if jx < cur:
                    d, cur, w, moved = x, jx, wx, True
                    break
            if not moved:
                if fac <= SEARCH_FINEST_FACTOR:
                    break
                fac = max(SEARCH_FINEST_FACTOR, math.sqrt(fac))
        hd = self._secant_step(CAUSE_IDS[ci], d)
        Jv = self._whitened(ci, d + hd, onset, ramp_n, stop).minus(w, 1.0 / hd)
        return d, cur, int(w.ok.sum()), Jv.dot(Jv)

    def searched(self, ci: int) -> bool:
        """Whether cause ``ci``'s size is searched alone in this window, slopes having
        nothing to follow: a cause of SEARCHED_CAUSES on a model without dry friction (on
        a model with it, the search starts from the slopes' fit, :meth:`fit_delta`)."""
        return CAUSE_IDS[ci] in SEARCHED_CAUSES and not self.two_sided

    def _secant_step(self, cause: str, delta: float) -> float:
        """The step of the secant that measures J's curvature at ``delta`` [SI unit]:
        the cause's finite-difference step, or for a cause of SEARCHED_CAUSES SEARCH_SECANT
        of the size (at least that step: J ripples in a band's size on every model, the
        stick and slip instants moving by whole samples); towards no change where the bound
        is near."""
        lo, hi, _ = self.bounds[cause]
        h = self.steps[cause]
        if cause in SEARCHED_CAUSES:
            h = max(h, SEARCH_SECANT * abs(delta))
        return h if delta + h <= hi else -h

    def linear_fit(self, ci: int, onset: int, ramp_n: float,
                   side: float | None = None) -> tuple[float, float]:
        """(J, Delta) of the best change of cause ``ci`` at a fixed onset, to first order in
        Delta: ``J0 - (g'w0)^2 / g'g`` with ``g = dw/dDelta`` at Delta = 0 (one replay per
        side of no change, :meth:`_side_slopes`; ``side`` = +1 or -1: that side only, for
        a screening that knows the change's sign).

        Screens onsets cheaply: the shape of a change's signature, which ranks the
        onsets, is what the first order keeps. Unlike :meth:`_best_side`, a side's optimum
        is kept when it falls on the other side: for ranking onsets, the extrapolated
        slope still carries the signature's shape (dropping such optima lost the
        calibrated real strata 6-14 points of top-1 and the candidate set up to 14).
        """
        w0 = self._whitened(0, 0.0, 0, 0.0)
        J0 = w0.dot(w0)
        best = (J0, 0.0)
        if self.searched(ci):
            for d in self._search_sizes(ci, side):
                w = self._whitened(ci, d, onset, ramp_n)
                if w.dot(w) < best[0]:
                    best = (w.dot(w), d)
            return best
        for _, _, g in self._side_slopes(ci, onset, ramp_n, None, w0, side):
            gain, delta = _first_order(g, w0)
            if J0 - gain < best[0]:
                best = (J0 - gain, delta)
        return best

    def _side_slopes(self, ci: int, onset: int, ramp_n: float, stop, w0, only=None):
        """``[(side, w(side h), g)]``: the transformed residual a step ``side h`` from no
        change and its secant slope ``g = (w(side h) - w(0)) / (side h)``, ``side`` = +1
        and, when :attr:`two_sided`,
        -1 (within the cause's bounds; ``h`` its finite-difference step); ``only``: that
        side alone.

        Why two: a stuck stem (dry friction) answers a change of either sign from the
        position its band left it at, so the objective has a kink at no change (measured:
        a -20 kPa leak of a utility valve with Fc = 116 N, Fs = 139 N: J falls by 36
        going 2 kPa down and by 16 going 2 kPa up, so the slope from above pointed the fit
        to +8.3 kPa). A slope from one side then points the fit, and the onset screening,
        to the wrong sign. Each side's slope is valid on its own side only.
        """
        lo, hi, _ = self.bounds[CAUSE_IDS[ci]]
        h = self.steps[CAUSE_IDS[ci]]
        if self.two_sided:
            sides = [x for x in ((1.0, -1.0) if only is None else (only,)) if lo <= x * h <= hi]
        else:
            sides = [1.0]
        out = []
        for side in sides:
            w = self._whitened(ci, side * h, onset, ramp_n, stop)
            out.append((side, w, w.minus(w0, 1.0 / (side * h))))
        return out

    def _best_side(self, ci: int, onset: int, ramp_n: float, stop):
        """(Delta, w(Delta), Jacobian) to start a fit from no change: the step of the side
        whose first-order model lowers J most, and that side's slope (:meth:`_side_slopes`);
        no change itself (with the first side's slope) when neither lowers it."""
        w0 = self._whitened(ci, 0.0, onset, ramp_n, stop)
        h = self.steps[CAUSE_IDS[ci]]
        best, most = None, 0.0
        sides = self._side_slopes(ci, onset, ramp_n, stop, w0)
        for side, w, g in sides:
            gain, delta = _first_order(g, w0)
            if delta * side > 0 and gain > most:
                best, most = (side, w, g), gain
        if best is None:
            return 0.0, w0, sides[0][2] if sides else w0.minus(w0, 1.0)
        side, w, g = best
        return side * h, w, g

    def correlation_factor(self, fit: "CandidateFit", block_n: int) -> float:
        """How much the residual's correlation inflates the variance of ``fit.delta`` [-].

        The curvature's variance ``1 / (J'J)`` assumes whitened residuals are
        white. A model misfit that repeats at every command move (a lag, a
        gain known only roughly) is not; the batch-means (sandwich) estimate
        ``sum_b g_b^2 / J'J`` with ``g_b = sum_{i in b} J_i r_i`` over blocks of
        ``block_n`` samples counts it (White 1980). Returns that ratio times
        ``B / (B - 1)`` (B blocks), never below 1; 1 when there are fewer than
        4 blocks.
        """
        ci = CAUSE_IDS.index(fit.cause)
        k = fit.onset_index - self.a
        rn = fit.ramp_s / self.ctx.dt
        w, ok = self.wres(ci, fit.delta, k, rn)
        hd = self._secant_step(fit.cause, fit.delta)
        w2, _ = self.wres(ci, fit.delta + hd, k, rn)
        Jv = (w2 - w) / hd
        jj = float(Jv @ Jv)
        nb = w.size // block_n
        if jj <= 0 or nb < 4:
            return 1.0
        g = (Jv[: nb * block_n] * w[: nb * block_n]).reshape(nb, block_n).sum(axis=1)
        return max(1.0, float(g @ g) / jj * nb / (nb - 1))


def timing_scale(reading: np.ndarray, sigma: float) -> np.ndarray:
    """Per-sample factor ``sigma / sqrt(sigma^2 + V_k)`` [-] that scales a residual whose
    replay ramps the commands between samples to the noise level ``sigma`` [K].

    A command that changed at an unknown time within a period (uniform) puts the reading
    anywhere within its change over that period: ``V_k = (y_k - y_(k-1))^2 / 12`` [K^2],
    ``y`` the replayed reading [K] (a uniform variable's variance). The ramp, the command's
    expected path, makes the mean right; this is its spread, largest right after a move,
    where a change of the valve's dynamics (a spring, friction) would otherwise be read
    from the timing of a move the log cannot show. Scaling each sample by the factor
    before the whitening weighs it as noise of variance ``sigma^2 + V_k`` would.
    """
    y = np.asarray(reading, dtype=float)
    V = np.zeros(y.size)
    if y.size > 1:
        V[1:] = np.nan_to_num(np.diff(y)) ** 2 / 12.0
    return sigma / np.sqrt(sigma * sigma + V)


def _first_order(g: "_Whitened", w0: "_Whitened") -> tuple[float, float]:
    """(decrease of J, Delta) of the best change along the slope ``g`` from the residual
    ``w0``: ``(g'w0)^2 / g'g`` at ``Delta = -g'w0 / g'g``; (0, 0) for a zero slope."""
    gg = g.dot(g)
    if gg <= 0:
        return 0.0, 0.0
    gw = g.dot(w0)
    return gw * gw / gg, -gw / gg


def _onset_grid(lo: int, hi: int, step: int) -> list[int]:
    lo = max(lo, 1)
    if hi < lo:
        return [max(hi, 1)]
    g = list(range(lo, hi + 1, max(1, step)))
    if g[-1] != hi:
        g.append(hi)
    return g


def _refine_onset(prob: FitProblem, ci: int, lo: int, hi: int, ramp_n: float,
                  near: tuple[tuple[int, int], ...] = ()):
    """Best onset in [lo, hi] for one cause (returns (delta, onset, J, n, curvature)).

    Onsets are screened to first order (:meth:`FitProblem.linear_fit`, one replay
    each): a coarse grid over the whole range and dense ones (every other sample)
    over the ranges ``near`` (where the detectors say the change began), then finer
    grids around each of the best REFINE_STARTS points, down to one sample (with
    little noise the objective's minimum over the onset is a needle a coarse grid
    alone misses). The best screened onsets are then fitted in full, and the full
    fit refined by a sample either way.
    """
    lin: dict[int, tuple] = {}

    def screen(k, side=None):
        if k not in lin:
            lin[k] = prob.linear_fit(ci, k, ramp_n, side)
        return lin[k][0]

    step0 = max(1, (hi - lo) // 24)
    for k in _onset_grid(lo, hi, step0):
        screen(k)
    for r_lo, r_hi in near:
        n_lo, n_hi = max(lo, r_lo), min(hi, r_hi)
        if n_hi >= n_lo:
            for k in _onset_grid(n_lo, n_hi, 2):
                screen(k)
    starts = sorted(lin, key=lambda k: lin[k][0])[:REFINE_STARTS]
    ends = []
    for k in starts:
        # onsets next to a screened one keep its change's sign (one side replayed where the
        # objective has a kink, FitProblem.two_sided; the grids above try both)
        side = _sign(lin[k][1]) if prob.two_sided else None
        step = step0
        while step > 1:
            step = max(1, step // 4)
            for kk in _onset_grid(max(lo, k - 4 * step), min(hi, k + 4 * step), step):
                screen(kk, side)
            k = min((kk for kk in lin if abs(kk - k) <= 4 * step), key=lambda kk: lin[kk][0])
        for kk in (k - 1, k + 1):
            if lo <= kk <= hi:
                screen(kk, side)
        ends.append(min((kk for kk in lin if abs(kk - k) <= 1), key=lambda kk: lin[kk][0]))
    full: dict[int, tuple] = {}

    def at(k):
        if k not in full:
            d, s, cnt, jj = prob.fit_delta(ci, k, ramp_n, start=lin[k][1] if k in lin else None)
            full[k] = (d, k, s, cnt, jj)
        return full[k]

    best = min((at(k) for k in dict.fromkeys(ends)), key=lambda f: f[2])
    while True:
        nxt = min((at(kk) for kk in (best[1] - 1, best[1] + 1) if lo <= kk <= hi),
                  key=lambda f: f[2], default=best)
        if nxt[2] >= best[2]:
            return best
        best = nxt


def best_abrupt(prob: FitProblem, ci: int, lo: int, hi: int) -> CandidateFit:
    """The best abrupt change of cause ``ci`` with its onset in [lo, hi] (window-local
    samples), searched as :func:`fit_window` searches it."""
    d, k, s, cnt, jj = _refine_onset(prob, ci, lo, hi, 0.0)
    return _candidate(prob, ci, (d, k, 0.0, s, cnt, jj), prob.ctx.dt)


def _sign(delta: float) -> float | None:
    """The side of no change a screened change lies on (None: none found)."""
    return None if delta == 0.0 else math.copysign(1.0, delta)


def _polish_ramp(prob: FitProblem, ci: int, fit, lo: int, hi: int, dt: float,
                 max_ramp_s: float):
    """Local search of onset and ramp length around a grid fit (pattern search, screened
    to first order), then the full fit at the point found.

    Onset steps start at 1/8 of the ramp and halve down to one sample, moving the
    whole ramp or its start only (its end held: the data after a ramp pin its end
    and slope, so its start is the direction a misplaced onset must move along);
    the ramp length moves by factors starting at 1.25 and shrinking to 1.02.
    """
    d, k, rn, s, cnt, jj = fit
    side = _sign(d) if prob.two_sided else None     # the fitted ramp's sign, kept nearby
    cur = prob.linear_fit(ci, k, rn, side)[0]
    step = max(1, int(rn // 8))
    fac = 1.25
    while True:
        improved = False
        for kk, rr in ((k - step, rn), (k + step, rn), (k, rn * fac), (k, rn / fac),
                       (k - step, rn + step), (k + step, rn - step)):
            if not (lo <= kk <= hi) or not (MIN_RAMP_S / dt <= rr <= max_ramp_s / dt):
                continue
            ss = prob.linear_fit(ci, kk, rr, side)[0]
            if ss < cur:
                k, rn, cur = kk, rr, ss
                improved = True
        if not improved:
            if step == 1 and fac <= 1.02:
                break
            step = max(1, step // 2)
            fac = max(1.02, fac ** 0.5)
    dd, ss, cc, jr = prob.fit_delta(ci, k, rn, start=d)
    return (dd, k, rn, ss, cc, jr) if ss < s else fit


def _search_cause(prob: FitProblem, ci: int, lo: int, hi: int, ramp_end: int, dt: float,
                  max_ramp_s: float, near: tuple[tuple[int, int], ...] = ()):
    """The best abrupt change of one cause with the onset in [lo, hi] (refined to one
    sample), and the best linear ramp of 4 s up to ``max_ramp_s`` reaching at least to
    ``ramp_end`` (onsets up to ONSET_SEARCH_S earlier than its length implies), or None.

    Each as (delta, onset, ramp_n, J, n, curvature).
    """
    d, k, s, cnt, jj = _refine_onset(prob, ci, lo, hi, 0.0, near)
    abrupt = (d, k, 0.0, s, cnt, jj)
    if max_ramp_s < MIN_RAMP_S:
        return abrupt, None
    back = int(round(ONSET_SEARCH_S / dt))
    ramps = []
    T = MIN_RAMP_S
    while T <= max_ramp_s:
        rn = T / dt
        r_lo = max(lo, ramp_end - min(int(rn), ramp_end) - back)
        r_hi = min(hi, ramp_end)
        if r_hi >= r_lo:
            onsets = _onset_grid(r_lo, r_hi, max(1, (r_hi - r_lo) // 8))
            kr = min(onsets, key=lambda kk: prob.linear_fit(ci, kk, rn)[0])
            dr, sr, cr, jr = prob.fit_delta(ci, kr, rn, start=d)
            ramps.append((dr, kr, rn, sr, cr, jr))
        T *= 2.5
    if not ramps:
        return abrupt, None
    return abrupt, _polish_ramp(prob, ci, min(ramps, key=lambda t: t[3]), lo, hi, dt,
                                max_ramp_s)


def _candidate(prob: FitProblem, ci: int, fit, dt: float) -> CandidateFit:
    d, k, rn, s, cnt, jj = fit
    F, _, Tm = prob.ctx.replay(prob.valve, prob.pc, prob.x0, prob.a, prob.b, ci, d, k, rn)
    res = prob.y - Tm
    return CandidateFit(cause=CAUSE_IDS[ci], delta=float(d), onset_index=prob.a + k,
                        ramp_s=rn * dt, J=float(s), n=int(cnt), curvature=float(jj),
                        residual_rms=float(np.sqrt(np.nanmean(res ** 2))), flow=F)


def _per_cause(fit) -> list:
    """``fit(ci)`` for every cause of the catalog, in catalog order; on FIT_THREADS
    threads (the causes' fits are independent and their replays release the GIL)."""
    if FIT_THREADS > 1:
        with ThreadPoolExecutor(max_workers=FIT_THREADS) as pool:
            return list(pool.map(fit, range(len(CAUSE_IDS))))
    return [fit(ci) for ci in range(len(CAUSE_IDS))]


def _no_change(prob: FitProblem) -> tuple[float, int]:
    """(J0, n): the no-change objective, computed like every candidate's J (basis
    coordinates), and the window's valid samples."""
    w0 = prob._whitened(0, 0.0, 0, 0.0)
    return w0.dot(w0), int(w0.ok.sum())


def fit_window(prob: FitProblem, onsets: tuple[int, int], ramp_end: int, *,
               max_ramp_s: float, near: tuple[tuple[int, int], ...] = ()) -> WindowFits:
    """Each cause's best change over ``prob``'s window, with the onset in ``onsets`` =
    (lo, hi) (window-local samples): abrupt, and ramped (:func:`_search_cause`);
    ``near`` are the ranges where the detectors place the onset (searched densely)."""
    lo, hi = onsets
    dt = prob.ctx.dt
    J0, n = _no_change(prob)

    def search(ci):
        abrupt, ramp = _search_cause(prob, ci, lo, hi, ramp_end, dt, max_ramp_s, near)
        return (_candidate(prob, ci, abrupt, dt),
                None if ramp is None else _candidate(prob, ci, ramp, dt))

    fits = _per_cause(search)
    return WindowFits(candidates=tuple(f[0] for f in fits), ramps=tuple(f[1] for f in fits),
                      J0=J0, n=n, window=(prob.a, prob.b),
                      commands_moved=command_moved(prob.pc[prob.a:prob.b], prob.valve),
                      problem=prob)


def fit_quasi_static(prob: FitProblem, starts=None, causes=None) -> WindowFits:
    """Each cause as a change present over the whole window (onset at its first sample):
    the hypothesis of a drift too slow to have an onset inside the window, or of a change
    there since before it. ``starts`` optionally maps a cause to its Gauss-Newton starting
    value; ``causes``: only these (default every cause of the catalog)."""
    return fit_at(prob, {c: (0, 0.0) for c in (CAUSE_IDS if causes is None else causes)},
                  starts)


def fit_at(prob: FitProblem, changes, starts=None) -> WindowFits:
    """Each cause of ``changes`` (cause -> (onset, ramp): window-local onset sample, ramp
    [samples]) fitted with that onset and ramp, in catalog order: a change whose onset is
    known (an open episode's, ranked again on a longer window; onset 0: present over the
    whole window, :func:`fit_quasi_static`). ``starts`` optionally maps a cause to its
    Gauss-Newton starting value."""
    dt = prob.ctx.dt

    def fit(ci):
        onset, ramp_n = changes[CAUSE_IDS[ci]]
        d, s, cnt, jj = prob.fit_delta(ci, onset, ramp_n,
                                       start=(starts or {}).get(CAUSE_IDS[ci]))
        return _candidate(prob, ci, (d, onset, ramp_n, s, cnt, jj), dt)

    if len(changes) == len(CAUSE_IDS):
        fits = _per_cause(fit)
    else:
        fits = [fit(ci) for ci, c in enumerate(CAUSE_IDS) if c in changes]
    J0, n = _no_change(prob)
    return WindowFits(candidates=tuple(fits), ramps=(None,) * len(fits), J0=J0,
                      n=n, window=(prob.a, prob.b),
                      commands_moved=command_moved(prob.pc[prob.a:prob.b], prob.valve),
                      problem=prob)
