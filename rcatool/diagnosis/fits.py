"""Offline confirmation of the root cause: fit every candidate cause and compare the fits.

For a detected valve, each cause i is a hypothesis "parameter theta_i changed by
Delta at onset t0, abruptly or along a linear ramp of length T_r". It is
*replayed* in output-error form (:mod:`rcatool.model.replay`, model notes §6): the
exact ZOH valve model (eq. 12) from the valve state at the window start, driven
by the logged command, feeds the fluid's heat balance (eq. 11) with the other
fluid's smoothed temperature as a known input, and the simulated reading is
compared with the *measured* temperature over the fault window. No
derivative of noisy data enters, so the estimator's smoothing cannot distort
the shape of a fast transient (which is what separates an instant
pressure-drop step from a leak's second-order response). The issue's
suggestion was a replay against F~; fitting against the temperature the flow
was reconstructed from is the same model with an honest likelihood.
Delta is fitted by a safeguarded 1-D Gauss-Newton for every onset on a grid
(coarse, then refined to one sample), and ramps of increasing length are tried.

The residual ``T_meas - T_i`` is whitened with an AR model fitted on the
healthy baseline's nominal replay residual (measurement noise is coloured in
real logs), so its sum of squares is a Gaussian log-likelihood with the
variance profiled out:
``-2 ln L = N ln(SSR_w / N)``. Hypotheses are compared by the Bayesian
information criterion ``BIC = -2 ln L + p ln N`` (p = 2 for Delta and t0, 3 with
a ramp length; Schwarz 1978). With equal prior weight on the four causes the
posterior weight of cause i is ``exp(-BIC_i/2) / sum_j exp(-BIC_j/2)``: the top
weight is the reported ``confidence``; every cause within ``AMBIGUITY_BIC`` of
the best (a Bayes factor under e^(AMBIGUITY_BIC/2), about 150 at 10) cannot be
ruled out and is listed in ``ambiguous_with``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from rcatool.model.actuator import flow_gain
from rcatool.model.faults import CAUSE_IDS
from rcatool.diagnosis.observers import _cause_bounds
from rcatool.model.plant import ValveParams
from rcatool.model.replay import replay_temperature
from rcatool.signal.noise import whitened

__all__ = ["CandidateFit", "Isolation", "FluidContext", "isolate", "AMBIGUITY_BIC", "ranked_by"]

#: BIC difference below which a rival cause is reported as not ruled out.
AMBIGUITY_BIC = 10.0
#: Onsets are searched this long before the detection [s] (abrupt faults).
ONSET_SEARCH_S = 5.0


#: Threads searching the causes of one isolation in parallel.
ISOLATION_THREADS = 2
@dataclass(frozen=True)
class FluidContext:
    """Everything the output-error replay of one valve needs, over the whole record.

    Attributes
    ----------
    T_meas : ndarray
        Measured temperature of this valve's fluid [degC] (raw reading).
    T0, Tm0 : ndarray
        Smoothed fluid temperature (sensor lag inverted) and smoothed reading [degC].
    T_other, dT_other : ndarray
        Smoothed temperature [degC] and rate [K/s] of the other fluid.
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
    T_other_c : ndarray, optional
        Causal (forward-filter) temperature of the other fluid [degC].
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
    T_other_c: np.ndarray | None = None

    def replay(self, valve: ValveParams, pc, x0, a: int, b: int, cause_idx: int = 0,
               delta: float = 0.0, onset: int = 0, ramp_n: float = 0.0, *, fluid0=None,
               inlet_offset: float = 0.0, hx_scale: float = 1.0):
        """Replay over samples [a, b): returns (F, T, Tm) (see :mod:`rcatool.model.replay`).

        ``fluid0`` = (T, Tm) at sample a overrides the smoothed temperatures;
        ``inlet_offset`` [K] is added to the inlet temperature and ``hx_scale``
        multiplies the heat-exchange rate (the model perturbed, for sensitivities).
        """
        return self.replay_states(valve, pc, x0, a, b, cause_idx, delta, onset, ramp_n,
                                  fluid0=fluid0, inlet_offset=inlet_offset,
                                  hx_scale=hx_scale)[:3]

    def replay_states(self, valve: ValveParams, pc, x0, a: int, b: int, cause_idx: int = 0,
                      delta: float = 0.0, onset: int = 0, ramp_n: float = 0.0, *, fluid0=None,
                      inlet_offset: float = 0.0, hx_scale: float = 1.0):
        """As :meth:`replay`, also returning the valve velocity X' per sample."""
        T0, S0 = (self.T0[a], self.Tm0[a]) if fluid0 is None else fluid0
        T_in = self.T_in[a:b] + inlet_offset if inlet_offset else self.T_in[a:b]
        return replay_temperature(
            cause_idx, valve.m, valve.mu, valve.k, valve.Aa, flow_gain(valve), valve.dP,
            self.dt, self.nsub, np.ascontiguousarray(pc[a:b]), float(x0[0]), float(x0[1]),
            float(delta), int(onset), float(ramp_n), float(T0), float(S0),
            np.ascontiguousarray(self.T_other[a:b]), np.ascontiguousarray(self.dT_other[a:b]),
            np.ascontiguousarray(T_in), self.V, self.a_hx * hx_scale, self.tau)



@dataclass(frozen=True)
class CandidateFit:
    """Best fit of one cause.

    Attributes
    ----------
    cause : str
    delta : float
        Fitted parameter change [SI unit of the parameter].
    onset_index : int
        Sample index of the onset.
    ramp_s : float
        Ramp length [s] (0 = abrupt).
    ssr : float
        Whitened sum of squares [K^2].
    n : int
        Whitened samples used.
    bic : float
    residual_rms : float
        RMS of ``T_meas - T_i`` over the window [K].
    score : float
        Posterior weight among the four causes.
    delta_std : float
        1-sigma uncertainty of ``delta`` from the Gauss-Newton curvature with the
        profiled variance [SI unit]; NaN when not available.
    flow : ndarray or None
        The fitted flow over the window [m^3/s] (for figures).
    """

    cause: str
    delta: float
    onset_index: int
    ramp_s: float
    ssr: float
    n: int
    bic: float
    residual_rms: float
    score: float = 0.0
    delta_std: float = float("nan")
    flow: np.ndarray | None = None


@dataclass(frozen=True)
class Isolation:
    """Result of :func:`isolate` for one valve."""

    candidates: tuple[CandidateFit, ...]   # sorted best first
    null_bic: float
    window: tuple[int, int]
    ambiguous_with: tuple[str, ...]
    confidence: float
    commands_moved: bool
    isolation_index: int | None
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def best(self) -> CandidateFit:
        return self.candidates[0]


#: Knot spacing of the inlet-offset nuisance [s]: an unlogged inlet wanders over
#: minutes (the drift tracker's window); a valve fault changes within seconds.
INLET_KNOT_S = 60.0


def _hats(n: int, dt: float) -> list[np.ndarray]:
    """Hat functions on ``n`` samples, knots evenly spaced at most INLET_KNOT_S apart.

    Their span is the piecewise-linear functions on those knots (two knots:
    offset and slope).
    """
    m = max(2, int(math.ceil(n * dt / INLET_KNOT_S)) + 1)
    x = np.linspace(0.0, m - 1.0, n)
    return [np.clip(1.0 - np.abs(x - j), 0.0, None) for j in range(m)]


def _bic(ssr: float, n: int, p: int) -> float:
    n = max(n, 1)
    return n * math.log(max(ssr, 1e-300) / n) + p * math.log(n)


class _Problem:
    """One valve's fit window [a, b): replay, whiten, and the 1-D fit of Delta."""

    def __init__(self, valve: ValveParams, pc, ctx: FluidContext, x0, phi, a: int, b: int,
                 detrend: bool = False, inlet: bool = False, coupling: bool = False):
        self.valve, self.pc, self.ctx, self.x0, self.phi = valve, pc, ctx, x0, phi
        self.a, self.b = a, b
        self._basis: dict = {}
        self.y = np.ascontiguousarray(ctx.T_meas[a:b], dtype=float)
        self.bounds = _cause_bounds(valve)
        self.evals = 0
        # nominal replay of the whole window: states to restart faulty replays at the onset
        F, T, S, V = ctx.replay_states(valve, pc, x0, a, b)
        self.c0 = flow_gain(valve)
        self.nom = (F / self.c0 if self.c0 else np.zeros_like(F), V, T, S)
        # nuisance regressors projected out of every residual (raw, whitened later)
        t = np.linspace(-1.0, 1.0, b - a)
        cols = []
        if detrend:
            cols += [np.ones(b - a), t]
        if inlet:
            # the reading's response to a unit inlet offset [K/K], from the same
            # start (the balance is linear in the inlet: exact for a constant offset),
            # times a piecewise-linear offset with a knot every INLET_KNOT_S
            s_in = ctx.replay(valve, pc, x0, a, b, inlet_offset=1.0)[2] - S
            cols += [s_in * h for h in _hats(b - a, ctx.dt)]
        if coupling:
            # the reading's response to a 1 % error of the heat-exchange rate (hA):
            # seen once the other fluid's temperature moves far from where the
            # model was calibrated
            cols.append(ctx.replay(valve, pc, x0, a, b, hx_scale=1.01)[2] - S)
        self.nuisance = np.column_stack(cols) if cols else None

    def residual(self, ci, delta, onset, ramp_n, stop=None):
        """Measured minus replayed reading [K] over the window (up to ``stop``)."""
        b = self.b if stop is None else self.a + stop
        k = int(min(max(onset, 0), b - self.a - 1))
        self.evals += 1
        X1, X2, T, S = self.nom
        _, _, Tm = self.ctx.replay(self.valve, self.pc, (X1[k], X2[k]), self.a + k, b, ci, delta,
                                   onset - k, ramp_n, fluid0=(T[k], S[k]))
        return self.y[: b - self.a] - np.concatenate([S[:k], Tm])

    def wres(self, ci, delta, onset, ramp_n, stop=None):
        w, ok = whitened(self.residual(ci, delta, onset, ramp_n, stop), self.phi)
        if self.nuisance is not None:
            w = self._without_nuisance(w, ok)
        return w, ok

    def _without_nuisance(self, w: np.ndarray, ok: np.ndarray) -> np.ndarray:
        """``w`` minus its least-squares fit by the whitened nuisance regressors.

        An unlogged inlet that wanders during the window adds a slow, nearly
        linear term ``c0 + c1 t`` to every candidate's residual (``detrend``),
        or, more exactly, ``d(t) s_in(t)`` with ``s_in`` the reading's
        sensitivity to the inlet, which steps with the flow at every command
        move, and ``d`` a piecewise-linear inlet offset (knots INLET_KNOT_S
        apart) (``inlet``); a heat-exchange rate off its calibrated value shows
        once the other fluid moves (``coupling``). Projecting the (whitened)
        span of these out of all of them, the null model included, compares
        the causes on what a valve fault adds beyond such a drift.
        """
        n = w.size
        key = (n, int(ok.sum()))
        Q = self._basis.get(key)
        if Q is None:
            B = np.column_stack([whitened(np.ascontiguousarray(c), self.phi)[0]
                                 for c in self.nuisance[:n].T])
            Q, _ = np.linalg.qr(np.nan_to_num(B[ok]))
            self._basis[key] = Q
        out = w.copy()
        v = np.nan_to_num(w[ok])
        out[ok] = v - Q @ (Q.T @ v)
        return out

    def fit_delta(self, ci, onset, ramp_n, stop=None, start=None):
        """Safeguarded Gauss-Newton on Delta; returns (delta, ssr, n, curvature)."""
        lo, hi, nominal = self.bounds[CAUSE_IDS[ci]]
        h = 1e-3 * nominal
        d = 0.0 if start is None else float(np.clip(start, lo, hi))
        w, ok = self.wres(ci, d, onset, ramp_n, stop)
        ssr = float(w @ w)
        jj = 0.0
        for _ in range(12):
            hd = h if d + h <= hi else -h
            w2, _ = self.wres(ci, d + hd, onset, ramp_n, stop)
            J = (w2 - w) / hd
            jj = float(J @ J)
            if jj <= 0:
                break
            step = -float(w @ J) / jj
            accepted = False
            for _ in range(6):
                dn = float(np.clip(d + step, lo, hi))
                wn, okn = self.wres(ci, dn, onset, ramp_n, stop)
                sn = float(wn @ wn)
                if sn <= ssr:
                    accepted = True
                    break
                step *= 0.5
            if not accepted:
                break
            moved = abs(dn - d)
            d, w, ok, ssr = dn, wn, okn, sn
            if moved <= 1e-6 * nominal:
                break
        return d, ssr, int(ok.sum()), jj


def _onset_grid(lo: int, hi: int, step: int) -> list[int]:
    lo = max(lo, 1)
    if hi < lo:
        return [max(hi, 1)]
    g = list(range(lo, hi + 1, max(1, step)))
    if g[-1] != hi:
        g.append(hi)
    return g


def _refine_onset(prob: _Problem, ci: int, lo: int, hi: int, ramp_n: float, start=None):
    """Best onset in [lo, hi] for one cause: a coarse grid, then finer grids around the best.

    Returns (delta, onset, ssr, n, curvature).
    """
    step = max(1, (hi - lo) // 24)
    grid = _onset_grid(lo, hi, step)
    best = None
    seen = set()
    while True:
        for k in grid:
            if k in seen:
                continue
            seen.add(k)
            d, s, cnt, jj = prob.fit_delta(ci, k, ramp_n, start=start if best is None else best[0])
            if best is None or s < best[2]:
                best = (d, k, s, cnt, jj)
        if step == 1:
            return best
        k = best[1]
        step = max(1, step // 4)
        grid = _onset_grid(max(lo, k - 4 * step), min(hi, k + 4 * step), step)


def _polish_ramp(prob: _Problem, ci: int, fit, det_rel: int, dt: float, max_ramp_s: float):
    """Local search of onset and ramp length around a grid fit (pattern search).

    Onset steps start at 1/8 of the ramp and halve down to one sample; the
    ramp length moves by factors starting at 1.25 and shrinking to 1.02.
    """
    d, k, rn, s, cnt, p, jj = fit
    step = max(1, int(rn // 8))
    fac = 1.25
    while True:
        improved = False
        trials = [(k - step, rn), (k + step, rn), (k, rn * fac), (k, rn / fac)]
        for kk, rr in trials:
            if not (1 <= kk <= det_rel) or not (2.0 / dt <= rr <= max_ramp_s / dt):
                continue
            dd, ss, cc, jr = prob.fit_delta(ci, kk, rr, start=d)
            if ss < s:
                d, k, rn, s, cnt, jj = dd, kk, rr, ss, cc, jr
                improved = True
        if not improved:
            if step == 1 and fac <= 1.02:
                return (d, k, rn, s, cnt, p, jj)
            step = max(1, step // 2)
            fac = max(1.02, fac ** 0.5)


def _search_cause(prob: _Problem, ci: int, det_rel: int, dt: float, max_ramp_s: float):
    """Candidate fits of one cause: abrupt (onset anywhere before detection, refined to
    one sample) and linear ramps (incipient faults) of length 4 s up to ``max_ramp_s``,
    which may run on past the detection.

    Returns a list of (delta, onset, ramp_n, ssr, n, p, curvature).
    """
    out = []
    d, k, s, cnt, jj = _refine_onset(prob, ci, 1, det_rel, 0.0)
    out.append((d, k, 0.0, s, cnt, 2, jj))
    back = int(round(ONSET_SEARCH_S / dt))

    def ramp_fit(T):
        rn = T / dt
        lo = max(1, det_rel - min(int(rn), det_rel) - back)
        onsets = _onset_grid(lo, det_rel, max(1, (det_rel - lo) // 8))
        fits = [(prob.fit_delta(ci, kk, rn, start=d), kk) for kk in onsets]
        (dr, sr, cr, jr), kr = min(fits, key=lambda t: t[0][1])
        return (dr, kr, rn, sr, cr, 3, jr)

    ramps = []
    T = 4.0
    while T <= max_ramp_s:
        ramps.append(ramp_fit(T))
        T *= 2.5
    if ramps:
        ramps.append(_polish_ramp(prob, ci, min(ramps, key=lambda t: t[3]), det_rel, dt,
                                  max_ramp_s))
    return out + ramps


def isolate(valve: ValveParams, pc: np.ndarray, ctx: FluidContext, dt: float, x_start,
            window: tuple[int, int], detection_index: int, phi: np.ndarray, *,
            max_ramp_s: float | None = None, detrend: bool = False,
            inlet: bool = False, coupling: bool = False) -> Isolation:
    """Fit the four causes over ``window`` and rank them (see module doc).

    Parameters
    ----------
    valve : ValveParams
    pc : ndarray
        Whole-record command [Pa].
    ctx : FluidContext
        Temperatures and constants of this valve's fluid.
    dt : float
        Sample period [s].
    x_start : (float, float)
        Valve state at ``window[0]`` (e.g. from the detection observer).
    window : (int, int)
        Sample range [a, b) of the fit.
    detection_index : int
        Detection sample; onsets are searched before it.
    phi : ndarray
        AR whitening coefficients of the temperature residual (from the baseline).
    max_ramp_s : float, optional
        Longest ramp tried [s]; default the window length.
    detrend, inlet, coupling : bool
        Nuisance terms projected out of every fit (see ``_Problem._without_nuisance``):
        an offset and slope of the reading (``detrend``), a piecewise-linear
        inlet-temperature offset (``inlet``), a constant error of the heat-
        exchange rate (``coupling``).
    """
    a, b = window
    prob = _Problem(valve, pc, ctx, x_start, phi, a, b, detrend=detrend, inlet=inlet,
                    coupling=coupling)
    det_rel = detection_index - a
    if max_ramp_s is None:
        max_ramp_s = max(0.0, (b - a) * dt - ONSET_SEARCH_S)
    w0, ok0 = prob.wres(0, 0.0, 0, 0.0)
    null_bic = _bic(float(w0 @ w0), int(ok0.sum()), 0)
    per_cause = []
    # the causes' searches are independent and their replays release the GIL:
    # two threads (same results, about 1.7x faster on two cores)
    from concurrent.futures import ThreadPoolExecutor
    with ThreadPoolExecutor(max_workers=ISOLATION_THREADS) as pool:
        searched = list(pool.map(lambda ci: _search_cause(prob, ci, det_rel, dt, max_ramp_s),
                                 range(len(CAUSE_IDS))))
    for ci, cid in enumerate(CAUSE_IDS):
        fits = searched[ci]
        d, k, rn, s, cnt, p, jj = min(fits, key=lambda t: _bic(t[3], t[4], t[5]))
        res = prob.residual(ci, d, k, rn)
        F, _, _ = ctx.replay(valve, pc, x_start, a, b, ci, d, k, rn)
        std = math.sqrt(s / max(cnt, 1) / jj) if jj > 0 and s > 0 else float("nan")
        per_cause.append(CandidateFit(cause=cid, delta=d, onset_index=a + k, ramp_s=rn * dt,
                                      ssr=s, n=cnt, bic=_bic(s, cnt, p),
                                      residual_rms=float(np.sqrt(np.nanmean(res ** 2))),
                                      delta_std=std, flow=F))
    bics = np.array([c.bic for c in per_cause])
    wts = np.exp(-(bics - bics.min()) / 2)
    wts /= wts.sum()
    cands = sorted((CandidateFit(**{**c.__dict__, "score": float(x)})
                    for c, x in zip(per_cause, wts)), key=lambda c: c.bic)
    top = cands[0]
    ambiguous = tuple(c.cause for c in cands[1:] if c.bic - top.bic < AMBIGUITY_BIC)
    seg_pc = pc[a:b]
    moved = bool(np.nanmax(seg_pc) - np.nanmin(seg_pc) > 1e-3 * abs(valve.pc_nominal))
    notes = []
    if ambiguous and not moved:
        notes.append("the command did not move during the fault window, so a pressure-drop "
                     "change, a pneumatic leak and a spring fault end as the same flow step (and "
                     "stem friction has no effect); a step test on this valve would separate them")
    iso = _isolation_index(prob, cands, det_rel)
    return Isolation(candidates=tuple(cands), null_bic=null_bic, window=window,
                     ambiguous_with=ambiguous, confidence=top.score, commands_moved=moved,
                     isolation_index=iso, notes=tuple(notes))


def _isolation_index(prob: _Problem, cands, det_rel: int) -> int | None:
    """First time after detection at which the final ranking is already clear.

    The candidates are re-fitted (Delta only, onset and ramp kept) on growing
    windows ending 0.2, 0.5, 1, 2.5, 6.25, ... s after detection; the isolation
    time is the first end at which the final top cause leads every rival by at
    least AMBIGUITY_BIC. None when the final ranking itself is ambiguous.
    """
    if len(cands) < 2 or cands[1].bic - cands[0].bic < AMBIGUITY_BIC:
        return None
    n = prob.b - prob.a
    ends = []
    t = 0.2
    while True:
        e = det_rel + int(round(t / prob.ctx.dt))
        if e >= n:
            break
        ends.append(e)
        t = {0.2: 0.5, 0.5: 1.0}.get(t, t * 2.5)
    ends.append(n)
    top = cands[0]
    for e in ends:
        scores = {}
        for c in cands:
            k = c.onset_index - prob.a
            if k >= e:
                continue
            ci = CAUSE_IDS.index(c.cause)
            rn = c.ramp_s / prob.ctx.dt
            _, s, cnt, _ = prob.fit_delta(ci, k, rn, stop=e, start=c.delta)
            scores[c.cause] = _bic(s, cnt, 3 if c.ramp_s > 0 else 2)
        if top.cause not in scores or len(scores) < 2:
            continue
        best = scores[top.cause]
        if all(v - best >= AMBIGUITY_BIC for kk, v in scores.items() if kk != top.cause):
            return prob.a + e - 1
    return None


def ranked_by(ranking: Isolation, sizing: Isolation) -> Isolation:
    """The causes in ``ranking``'s order and scores, with ``sizing``'s fits of each.

    The detrended fit (``isolate(..., detrend=True)``) is the better judge of
    *which* cause: on a plant whose unlogged inlets wander, the slow drift in
    the window otherwise decides the ranking (measured on the mismatched-plant
    scorecard: top-1 75 % -> 92 %). But it is the worse estimator of *how
    much*: a ramp is nearly collinear with the slope nuisance, and a step
    with the offset where the commands do not move (incipient size error
    0.6 % -> 4 %). So names, scores, rivals, confidence and the isolation
    time come from ``ranking``; each cause's change, onset, ramp, fit
    statistics and BIC, and the null model's BIC, from ``sizing``. Both must
    be fits of the same window. (The pipeline confirms the change on
    ``sizing`` alone, and uses this naming only when the named cause's own
    plain fit confirms it too.)
    """
    fits = {c.cause: c for c in sizing.candidates}
    cands = tuple(dataclasses.replace(fits[c.cause], score=c.score) for c in ranking.candidates)
    return dataclasses.replace(ranking, candidates=cands, null_bic=sizing.null_bic)
