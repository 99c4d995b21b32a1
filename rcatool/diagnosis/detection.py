"""Detection rules: thresholds from a healthy baseline, and the resumable detectors.

Each valve has four per-sample residuals (:mod:`rcatool.diagnosis.chain`) and
these rules watch them, each with its share of the stated false-alarm rate
(:data:`BUDGET`):

* **multi-scale median** on the flow residual ``e = F~ - F_matched`` [m^3/s]. At
  each scale ``w`` (default 0.3 s, 1 s, 5 s, 30 s) the running median of ``e``
  over ``w`` is compared with

      thr_w = max( z * k_tol * sigma_w,  PEAK_MARGIN * max|baseline excursion|,  floor )

  where ``sigma_w`` is the robust std of the filtered residual over the
  baseline, ``z`` the two-sided normal quantile for the scale's share of the
  budget (one test per max(w, correlation time) of log), ``k_tol`` the 99 %
  upper confidence factor of a std estimated from ``n_eff`` independent
  windows (chi-square, ``sqrt((n-1)/chi2_0.01(n-1))``) and ``floor`` the
  model-accuracy floor (0.5 % of the nominal flow). The running median lies
  beyond ``c + thr`` exactly when more than half of the window's samples do,
  so the rule is evaluated on exceedance counts (:func:`median_chunk`, O(1) per
  sample and resumable) instead of a sorted window. An alarm needs
  ``persist`` consecutive samples; its detection time is the first of them.
  A threshold covers every excursion of data judged healthy: the baseline's
  and, later, a dismissed alarm's (:func:`covering_threshold`); a short
  baseline cannot show the tails months of the same residual will.
* **CUSUM** (Page 1954) on ``e`` and, separately, on the temperature residual
  ``e_T`` [K]: the residual is whitened with an AR model fitted on the
  baseline, clipped to +-``CUSUM_CLIP`` and accumulated two-sided,
  ``g+ = max(0, g+ + u - kappa)``; an alarm when ``g > h``, with h from
  Siegmund's approximation of the in-control average run length
  ``ARL0 = (exp(2 kappa b) - 2 kappa b - 1) / (2 kappa^2)``, ``b = h + 1.166``
  (Siegmund 1985; Basseville & Nikiforov 1993, sec. 5.2). The reference value
  kappa is CUSUM_KAPPA, or larger when the residual's drift tracker would absorb
  a step of that size before the rule decides on it (:func:`decidable_kappa`).
* the friction **move test** (:mod:`rcatool.diagnosis.movetest`) and the **slow
  drift** CUSUM on 30-s block means (:mod:`rcatool.diagnosis.slowdrift`).

A detector's alarm is only a reason to look: the decision rule
(:mod:`rcatool.diagnosis.decision`) confirms or dismisses it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from rcatool.jit import njit
from rcatool.signal.noise import MIN_NOISE_SAMPLES, fit_ar, robust_spread, whitened

__all__ = ["DetectionSettings", "ScaleThreshold", "FlowThresholds", "CusumModel", "Alarm",
           "BUDGET", "fit_flow_thresholds", "fit_cusum", "siegmund_h", "cusum_chunk",
           "median_chunk", "filtered", "chi2_ppf", "norm_isf", "CUSUM_KAPPA", "CUSUM_CLIP",
           "MIN_WINDOWS", "PEAK_MARGIN", "covering_threshold", "COMPRESSION_ALLOWANCE",
           "compression_floor", "CONFIRM_ALPHA", "POWER", "decidable_kappa",
           "llr_cusum_h", "llr_cusum_arl0"]

#: Shares of the false-alarm budget per rule (they sum to 1): the flow residual's
#: multi-scale median and CUSUM, the temperature residual's CUSUM, the friction
#: move test and the slow-drift CUSUM.
BUDGET = {"median": 0.20, "cusum": 0.20, "output_error": 0.25, "move_test": 0.25,
          "slow_drift": 0.10}
#: Probability that the decision rule (rcatool.diagnosis.decision) confirms a change in a
#: window without one: the stated false-alarm rate is the detectors' alarm rate times it.
CONFIRM_ALPHA = 1e-3
#: A claim that a change would have been seen (a dismissal, an examined cause) needs the
#: test to find a change of the reference size with this probability.
POWER = 0.95
#: A scale is calibrated only when the baseline holds this many of its windows.
MIN_WINDOWS = 20
#: A threshold lies this factor beyond the largest excursion of data judged healthy (the
#: next stretch of the same residual reaches a little further than the last).
PEAK_MARGIN = 1.25
#: CUSUM reference value kappa (half the whitened shift it is tuned to) and clip.
CUSUM_KAPPA = 0.5
CUSUM_CLIP = 4.0
#: A CUSUM tuned to a shift twice or half the one it meets detects it within about 1.5
#: times the delay of one tuned to it (Wald's ``h / (shift - kappa)``), so a rule whose
#: drift tracker needs a reference this many times CUSUM_KAPPA runs both (fit_cusum).
KAPPA_SPACING = 2.0
#: Historian compression (swinging door, Bristol 1990) leaves an error |e(t)| <= d that is
#: piecewise linear and can sit near one sign for a whole door segment (seconds to
#: minutes): a persistent offset of up to d, not white noise. A CUSUM with reference value
#: kappa sigma_w / (1 - sum phi) = min_shift / 2 ignores an offset d only when
#: min_shift >= 2 d, so every level rule is tuned to at least this many deviations.
COMPRESSION_ALLOWANCE = 2.0


def compression_floor(deviation_K: float, sensitivity_K: float) -> tuple[float, float]:
    """The level rules' floors from a compression bound ``deviation_K`` [K] on a valve's
    temperature residual: (temperature shift [K] = COMPRESSION_ALLOWANCE d, flow change as
    a fraction of the nominal flow [-] = COMPRESSION_ALLOWANCE d / |S|), ``S`` [K per unit
    flow fraction] the reading's steady sensitivity to the valve's flow
    (:func:`rcatool.model.process.flow_sensitivity`): a flow change whose steady effect on
    the reading stays inside the allowance cannot be told from compression error."""
    shift = COMPRESSION_ALLOWANCE * max(0.0, deviation_K)
    frac = shift / abs(sensitivity_K) if sensitivity_K and math.isfinite(sensitivity_K) else 0.0
    return shift, frac


def chi2_ppf(q: float, df: float) -> float:
    """Quantile of the chi-square law: ``P(X <= x) = q`` for ``df`` degrees of freedom.

    ``x = 2 P^-1(df/2, q)`` with P the regularised lower incomplete gamma function
    (Abramowitz & Stegun 26.4.19); equals ``scipy.stats.chi2.ppf`` (scipy.stats
    itself is not imported: its import alone costs ~0.6 s of every start-up).
    """
    import scipy.special
    return 2.0 * float(scipy.special.gammaincinv(0.5 * df, q))


def norm_isf(p: float) -> float:
    """Upper quantile of the standard normal law: ``P(Z > z) = p`` (= -Phi^-1(p))."""
    import scipy.special
    return -float(scipy.special.ndtri(p))


@dataclass(frozen=True)
class DetectionSettings:
    """Settings of the detection rules.

    Attributes
    ----------
    false_alarm_rate_per_h : float
        Target false alarms per hour of log per valve [1/h], shared by the
        rules as :data:`BUDGET` says.
    scales_s : tuple of float
        Running-median window lengths [s].
    persist : int
        Consecutive samples beyond the threshold that make a median alarm.
    floor_fraction : float
        Model-accuracy floor as a fraction of the nominal flow [-].
    warmup_s : float
        Start-up skipped after each (re)start of a valve's chain [s].
    """

    false_alarm_rate_per_h: float = 1e-3
    scales_s: tuple[float, ...] = (0.3, 1.0, 5.0, 30.0)
    persist: int = 2
    floor_fraction: float = 0.005
    warmup_s: float = 5.0

    def rate(self, rule: str) -> float:
        """Alarms per hour on healthy data [1/h] given to ``rule`` (a key of :data:`BUDGET`).

        A detector's alarm is only a reason to look: the decision rule confirms a
        change where there is none with probability CONFIRM_ALPHA. The level rules
        overlap (a flow-gain change moves the flow and the temperature residuals
        at once) and keep their share of the stated rate; the move test is the only
        witness of friction and may alarm 1 / CONFIRM_ALPHA times as often.
        """
        rate = BUDGET[rule] * self.false_alarm_rate_per_h
        return rate / CONFIRM_ALPHA if rule == "move_test" else rate


@dataclass(frozen=True)
class ScaleThreshold:
    """Threshold of one running-median time scale (see module doc)."""

    window_s: float
    window_n: int
    center: float
    sigma: float
    threshold: float
    z: float
    k_tol: float
    n_eff: float


@dataclass(frozen=True)
class CusumModel:
    """Whitening model and decision interval of a CUSUM rule.

    Attributes
    ----------
    center : float
        Baseline median of the residual [unit of the residual].
    phi : ndarray
        AR coefficients of the baseline residual.
    sigma_w : float
        Std of the whitened residual [unit], with the tolerance factor.
    h : float
        Decision interval [whitened sigma units].
    kappa : float
        Reference value [whitened sigma units].
    min_shift : float
        Persistent residual shift the rule is tuned to, ``2 kappa sigma_w /
        (1 - sum phi)`` [unit] (reported as the threshold when it fires).
    step_kappa, step_h : float or None
        A second reference value and its decision interval, run in parallel on the same
        whitened residual, when the drift tracker leaves the first too little time to
        decide on a step (:func:`fit_cusum`); None when one reference does both.
    spread, n : float, int
        The whitened residual's std as estimated [unit] and the baseline samples it comes
        from (``sigma_w`` is its 99 % upper bound, :attr:`bound`, or the floor's where
        that is larger).
    """

    center: float
    phi: np.ndarray
    sigma_w: float
    h: float
    kappa: float
    min_shift: float
    step_kappa: float | None = None
    step_h: float | None = None
    spread: float = 0.0
    n: int = 0

    @property
    def references(self) -> list[tuple[float, float, float]]:
        """(kappa, h, tuned shift [unit]) of each reference the rule runs."""
        out = [(self.kappa, self.h, self.min_shift)]
        if self.step_kappa is not None:
            out.append((self.step_kappa, self.step_h,
                        self.min_shift * self.step_kappa / self.kappa))
        return out

    @property
    def bound(self) -> float:
        """The 99 % upper bound [unit] of the whitened std from its ``n`` samples."""
        return self.spread * _tolerance(float(self.n)) if self.n > 1 else math.inf

    @property
    def step_shift(self) -> float:
        """The smallest persistent shift [unit] the rule decides before its drift tracker
        absorbs it: the tuned shift of its largest reference."""
        return max(r[2] for r in self.references)


@dataclass(frozen=True)
class FlowThresholds:
    """The flow residual's rules as calibrated on the baseline of one valve."""

    start: int
    stop: int
    scales: tuple[ScaleThreshold, ...]
    corr_time_s: float
    floor: float
    notes: tuple[str, ...] = field(default_factory=tuple)
    cusum: CusumModel | None = None


@dataclass(frozen=True)
class Alarm:
    """A detector's alarm (sample indices on the record axis).

    ``index`` is the detection sample (first sample of the evidence that
    crossed), ``alarm_index`` the sample at which the rule fired, and
    ``onset_index`` the rule's own onset estimate (the CUSUM's last zero), if
    any. ``threshold`` and ``unit`` describe what crossed; ``scale_s`` is the
    running-median window that fired (0 for other rules).
    """

    index: int
    alarm_index: int
    rule: str
    threshold: float
    unit: str
    onset_index: int | None = None
    scale_s: float = 0.0


def covering_threshold(threshold: float, e: np.ndarray, center: float, window_n: int) -> float:
    """A median-rule threshold [m^3/s] raised, if need be, to PEAK_MARGIN times the largest
    excursion of the running median of ``e`` (data judged healthy) from ``center``."""
    f = filtered(np.ascontiguousarray(e, dtype=float), window_n)
    f = f[np.isfinite(f)]
    if not f.size:
        return threshold
    return max(threshold, PEAK_MARGIN * float(np.max(np.abs(f - center))))


def filtered(e: np.ndarray, window_n: int) -> np.ndarray:
    """Trailing running median of ``e`` over ``window_n`` samples (NaN-aware).

    The value at sample n uses samples n-w+1..n only (causal). NaN samples are
    ignored; a window with more than half NaN gives NaN. Used to calibrate the
    scales on the baseline (detection itself uses :func:`median_chunk`).
    """
    e = np.asarray(e, dtype=float)
    if window_n <= 1:
        return e.copy()
    nan = ~np.isfinite(e)
    if nan.any() and window_n % 2 == 1:
        fin = np.flatnonzero(~nan)
        if fin.size and not nan[fin[0]:].any():
            # missing samples only at the head (a warm-up): the fast path on the rest
            out = np.full(e.size, np.nan)
            out[fin[0]:] = filtered(e[fin[0]:], window_n)
            return out
    if not nan.any() and window_n % 2 == 1:
        import scipy.ndimage
        med = scipy.ndimage.median_filter(e, size=window_n, mode="nearest",
                                          origin=(window_n - 1) // 2)
        med[: window_n - 1] = np.nan
        return med
    from numpy.lib.stride_tricks import sliding_window_view
    pad = np.concatenate([np.full(window_n - 1, np.nan), e])
    win = sliding_window_view(pad, window_n)
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        med = np.nanmedian(win, axis=1)
    count = np.sum(np.isfinite(win), axis=1)
    med[count * 2 < window_n] = np.nan
    return med


def _corr_time(x: np.ndarray, dt: float) -> float:
    """Integral correlation time [s] of x up to the first zero crossing of its autocorrelation."""
    x = x[np.isfinite(x)]
    if x.size < 8 or np.std(x) == 0:
        return dt
    x = x - x.mean()
    nfft = 1 << int(math.ceil(math.log2(2 * x.size)))
    f = np.fft.rfft(x, nfft)
    ac = np.fft.irfft(f * np.conj(f), nfft)[: x.size]
    ac /= ac[0]
    neg = np.nonzero(ac <= 0)[0]
    end = int(neg[0]) if neg.size else x.size
    return max(dt, float(dt * (2 * ac[:end].sum() - 1)))


def _tolerance(n_eff: float) -> float:
    """99 % upper confidence factor of a std estimated from ``n_eff`` independent values."""
    return math.sqrt((n_eff - 1) / chi2_ppf(0.01, n_eff - 1))


def fit_flow_thresholds(base: np.ndarray, start: int, dt: float, floor: float,
                        settings: DetectionSettings = DetectionSettings(),
                        step: np.ndarray | None = None) -> FlowThresholds:
    """The flow residual's scales and CUSUM from its baseline values ``base`` [m^3/s].

    ``start`` is the baseline's first sample (recorded), ``floor`` the
    threshold floor [m^3/s], ``step`` the drift tracker's step response (:func:`fit_cusum`).
    Scales whose window the baseline holds fewer than MIN_WINDOWS times are left out.
    """
    notes = []
    tau = _corr_time(base, dt)
    dur = base.size * dt
    rate = settings.rate("median")
    scales = []
    seen = set()
    for w_s in settings.scales_s:
        wn = max(1, int(round(w_s / dt)))
        wn += 1 - wn % 2  # odd, so the median is a sample value
        if wn in seen:
            continue   # at coarse sampling two scales round to one window: test it once
        seen.add(wn)
        if wn * dt > dur / MIN_WINDOWS:
            continue
        f = filtered(base, wn)
        f = f[np.isfinite(f)]
        if f.size < 4:
            continue
        center = float(np.median(f))
        sigma = max(robust_spread(f), float(np.std(f)) * 0.5)
        spacing = max(wn * dt, tau)
        alpha = rate / ((3600.0 / spacing) * len(settings.scales_s))
        z = norm_isf(alpha / 2)
        n_eff = max(2.0, dur / spacing)
        k_tol = _tolerance(n_eff)
        peak = float(np.max(np.abs(f - center)))
        thr = max(z * k_tol * sigma, PEAK_MARGIN * peak, floor)
        scales.append(ScaleThreshold(window_s=wn * dt, window_n=wn, center=center, sigma=sigma,
                                     threshold=thr, z=z, k_tol=k_tol, n_eff=n_eff))
    if not scales:
        notes.append(f"baseline of {dur:.1f} s is too short to set a threshold")
    model = fit_cusum(base, dt, floor, settings.rate("cusum"), step) if scales else None
    return FlowThresholds(start=start, stop=start + base.size, scales=tuple(scales),
                          corr_time_s=tau, floor=floor, notes=tuple(notes), cusum=model)


def decidable_kappa(step: np.ndarray | None, arl0: float) -> float:
    """The CUSUM's reference value [whitened sigma units] when a drift tracker runs before it.

    The rule is tuned to a persistent shift of ``2 kappa``: its increments ``u - kappa``
    then climb by ``kappa`` per sample, and it decides in about ``h / kappa`` samples.
    A tracker that follows slow drift turns every step into a transient, ``step[j]``
    of it left ``j`` samples after the onset (:meth:`rcatool.diagnosis.chain.ValveChain.
    step_response`), and a tuned-size step then adds ``kappa (2 step[j] - 1)`` while
    ``step[j] > 1/2``: on its expected path it reaches at most ``kappa C``, with the
    tracker's capacity ``C = sum_j max(0, 2 step[j] - 1)`` [samples]. The reference is
    the smallest ``kappa >= CUSUM_KAPPA`` with ``kappa C >= h(kappa)`` (:func:`siegmund_h`
    for ``arl0`` samples): a step the rule is tuned to is decided before the tracker
    absorbs it. At 10 Hz the trend tracker leaves ``C`` = 34 samples and ``kappa`` stays
    ~0.5; a 5-s log's tracker absorbs a step in a few samples, and the rule is tuned to
    the larger steps it can still decide there. Capped at ``CUSUM_CLIP / 2`` (a larger
    tuned shift would be clipped). ``kappa C - h(kappa)`` increases with ``kappa`` (h
    falls with it), so the root is found by bisection. ``step`` None: no tracker."""
    if step is None:
        return CUSUM_KAPPA
    cap = float(np.sum(np.maximum(0.0, 2.0 * np.asarray(step, dtype=float) - 1.0)))
    hi = 0.5 * CUSUM_CLIP
    if cap * CUSUM_KAPPA >= siegmund_h(CUSUM_KAPPA, arl0):
        return CUSUM_KAPPA
    if cap * hi < siegmund_h(hi, arl0):
        return hi
    lo = CUSUM_KAPPA
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if cap * mid >= siegmund_h(mid, arl0):
            hi = mid
        else:
            lo = mid
    return hi


def fit_cusum(base: np.ndarray, dt: float, floor: float, rate_per_h: float,
              step: np.ndarray | None = None) -> CusumModel | None:
    """AR whitening and decision interval of a CUSUM rule from a baseline residual.

    Parameters
    ----------
    base : ndarray
        Residual over the healthy baseline [any unit].
    dt : float
        Sample period [s].
    floor : float
        Smallest persistent shift the rule may be tuned to [unit of base].
    rate_per_h : float
        This rule's false alarms per hour of log (both sides together) [1/h].
    step : ndarray or None
        What the residual's drift tracker leaves of a unit step, per sample from its
        onset (None: no tracker); sets the reference value (:func:`decidable_kappa`).
    """
    x = base[np.isfinite(base)]
    if x.size < MIN_NOISE_SAMPLES:
        return None
    center = float(np.median(x))
    phi = fit_ar(base - center)
    w, ok = whitened(np.ascontiguousarray(base - center), phi)
    w = w[ok]
    if w.size < MIN_NOISE_SAMPLES - len(phi):
        return None
    spread = max(robust_spread(w), 0.5 * float(np.std(w)))
    sigma = spread * _tolerance(float(w.size))
    gain = 1.0 - float(phi.sum())
    arl0 = (3600.0 / dt) / (rate_per_h / 2.0)
    kappa = decidable_kappa(step, arl0)
    step_kappa = step_h = None
    if kappa >= KAPPA_SPACING * CUSUM_KAPPA:
        # two references share the rate: CUSUM_KAPPA for what the tracker does not absorb
        # (a misfit repeated at every command move), the decidable one for a step
        step_kappa, step_h = kappa, siegmund_h(kappa, 2.0 * arl0)
        kappa = CUSUM_KAPPA
        h = siegmund_h(kappa, 2.0 * arl0)
    else:
        h = siegmund_h(kappa, arl0)
    min_shift = 2 * kappa * sigma / max(gain, 1e-12)
    if not min_shift >= floor:
        # the model-accuracy floor also bounds the CUSUM: raise sigma to it
        sigma = floor * max(gain, 1e-12) / (2 * kappa)
        min_shift = floor
    return CusumModel(center=center, phi=phi, sigma_w=sigma, h=h, kappa=kappa,
                      min_shift=min_shift, step_kappa=step_kappa, step_h=step_h,
                      spread=spread, n=int(w.size))


def siegmund_h(kappa: float, arl0: float) -> float:
    """CUSUM decision interval h for an in-control average run length ``arl0`` [steps].

    Solves Siegmund's approximation ``ARL0 = (exp(2 kappa b) - 2 kappa b - 1) /
    (2 kappa^2)``, ``b = h + 1.166``, for a unit-variance Gaussian statistic
    (Siegmund 1985; Basseville & Nikiforov 1993, sec. 5.2).
    """
    # with u = 2 kappa b: exp(u) - u - 1 = c, solved by the fixed point u = log(c + u + 1)
    # (a contraction: its slope 1 / (c + u + 1) < 1 for c > 0)
    c = 2.0 * kappa ** 2 * arl0
    u = math.log1p(c)
    for _ in range(200):
        nxt = math.log(c + u + 1.0)
        if abs(nxt - u) <= 1e-14 * max(1.0, u):
            u = nxt
            break
        u = nxt
    return u / (2.0 * kappa) - 1.166


def llr_cusum_arl0(h: float, delta: float) -> float:
    """Siegmund's in-control average run length [steps] of a CUSUM of log-likelihood
    ratios ``delta x - delta^2 / 2`` (x unit-variance Gaussian, ``delta`` the reference
    change's standardized mean) with decision interval ``h``: the unit-variance CUSUM with
    ``kappa = delta / 2`` and interval ``h / delta`` (:func:`siegmund_h`), so ``ARL0 =
    (exp(h + 1.166 delta) - h - 1.166 delta - 1) / (delta^2 / 2)``."""
    u = h + 1.166 * delta
    return (math.expm1(u) - u) / (0.5 * delta * delta)


#: The standardized reference changes over which :func:`llr_cusum_h` takes the least run
#: length (the minimum lies near 1.7 whatever h: a move that shows a change by much less
#: or much more than its noise raises fewer false alarms).
_LLR_DELTAS = np.geomspace(0.05, 20.0, 400)


def llr_cusum_h(arl0: float) -> float:
    """Decision interval h of a CUSUM of log-likelihood ratios whose steps have unequal
    signal-to-noise ratios ``delta`` (the friction move test: every move shows a change by
    its own amount): the smallest h whose run length :func:`llr_cusum_arl0` is at least
    ``arl0`` [steps] whatever ``delta`` (Siegmund 1985; Basseville & Nikiforov 1993, sec.
    5.2; Lorden's bound ``ARL0 >= exp(h)`` holds too, and is looser by ~1.6 in h)."""
    def least(h):
        return min(llr_cusum_arl0(h, float(d)) for d in _LLR_DELTAS)
    lo, hi = 0.0, math.log(max(arl0, 2.0)) + 1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if least(mid) >= arl0:
            hi = mid
        else:
            lo = mid
    return hi


@njit(cache=True)
def cusum_chunk(e, center, phi, sigma, kappa, clip, h, st, hist):
    """Two-sided clipped CUSUM over a chunk, resumable (see the module doc).

    ``st`` = [g+, g-, last zero of g+ and of g- (indices relative to this chunk's
    start, negative for an earlier chunk), count of valid history values];
    ``hist`` the last len(phi) centred residuals, newest first. A sample is
    tested once the len(phi) samples before it are finite. Returns (alarm index,
    onset index = first sample after the last zero), relative to the chunk, or
    (-1, 0); the state is left at the alarm, or ready for the next chunk.
    """
    p = phi.shape[0]
    gp, gm = st[0], st[1]
    zp, zm = int(st[2]), int(st[3])
    cnt = int(st[4])
    n = e.shape[0]
    for i in range(n):
        x = e[i] - center
        if not (x == x):
            cnt = 0
            continue
        ok = cnt >= p
        v = x
        if ok:
            for k in range(p):
                v -= phi[k] * hist[k]
        for k in range(p - 1, 0, -1):
            hist[k] = hist[k - 1]
        if p > 0:
            hist[0] = x
        cnt = min(cnt + 1, p)
        if not ok:
            continue
        u = v / sigma
        if u > clip:
            u = clip
        elif u < -clip:
            u = -clip
        gp = max(0.0, gp + u - kappa)
        gm = max(0.0, gm - u - kappa)
        if gp == 0.0:
            zp = i
        if gm == 0.0:
            zm = i
        if gp > h or gm > h:
            z = zp if gp > h else zm
            st[0], st[1], st[2], st[3], st[4] = gp, gm, zp - n, zm - n, cnt
            return i, z + 1
    st[0], st[1], st[2], st[3], st[4] = gp, gm, zp - n, zm - n, cnt
    return -1, 0


@njit(cache=True)
def median_chunk(e, centers, thresholds, windows, persist, ring, counts, run):
    """The multi-scale running-median rule over a chunk, resumable.

    For scale j with window ``windows[j]`` (odd), the trailing running median of
    ``e`` lies above ``centers[j] + thresholds[j]`` exactly when more than half of
    the window's valid samples do (and below likewise); a window with more than
    half missing samples tests nothing (as :func:`filtered`). ``ring[j, :w]``
    holds each window sample's class (1 above, -1 below, 0 inside, 2 missing),
    ``counts[j]`` = [above, below, valid, ring position, samples seen],
    ``run[j]`` the current run of samples beyond. Returns (scale, first sample
    of the run) relative to the chunk at the first run of ``persist`` samples
    (the state left just after it), or (-1, 0).

    The scales are independent, so each runs over the chunk on its own
    (:func:`_median_scale`, stopping at its first run); the alarm is the earliest
    of them (the lowest scale on a tie), and a scale that ran past it runs again
    from its saved state up to it.
    """
    nsc = windows.shape[0]
    n = e.shape[0]
    ring0 = ring.copy()
    counts0 = counts.copy()
    run0 = run.copy()
    ends = np.full(nsc, n, dtype=np.int64)      # samples each scale has taken
    first = n
    hit = -1
    for j in range(nsc):
        i = _median_scale(e, 0, min(first + 1, n), centers[j], thresholds[j], windows[j],
                          persist, ring, counts, run, j)
        if i >= 0:
            ends[j] = i + 1
            if i < first:
                first, hit = i, j
        else:
            ends[j] = min(first + 1, n)
    if hit < 0:
        return -1, 0
    for j in range(nsc):
        if ends[j] > first + 1:
            ring[j] = ring0[j]
            counts[j] = counts0[j]
            run[j] = run0[j]
            _median_scale(e, 0, first + 1, centers[j], thresholds[j], windows[j], n + 1, ring,
                          counts, run, j)
    return hit, first - persist + 1


@njit(cache=True)
def _median_scale(e, lo, hi, center, thr, w, persist, ring, counts, run, j):
    """Scale ``j`` of :func:`median_chunk` over samples [lo, hi): its state updated in
    place; returns the first sample whose run of samples beyond reaches ``persist`` (the
    state left just after it), or -1."""
    above, below, valid = counts[j, 0], counts[j, 1], counts[j, 2]
    pos, seen = counts[j, 3], counts[j, 4]
    rj = ring[j]
    r = run[j]
    out = -1
    for i in range(lo, hi):
        # (branch-free counting: the classes of noise samples are unpredictable)
        if seen >= w:
            old = rj[pos]
            above -= old == 1
            below -= old == -1
            valid -= old != 2
        else:
            seen += 1
        x = e[i]
        if x == x:
            d = x - center
            up = d > thr
            down = d < -thr
            rj[pos] = up - down
            valid += 1
            above += up
            below += down
        else:
            rj[pos] = 2
        pos += 1
        if pos >= w:
            pos = 0
        if seen >= w and 2 * valid >= w and (2 * above > valid or 2 * below > valid):
            r += 1
            if r >= persist:
                out = i
                break
        else:
            r = 0
    counts[j, 0], counts[j, 1], counts[j, 2] = above, below, valid
    counts[j, 3], counts[j, 4] = pos, seen
    run[j] = r
    return out
