"""Detection decision: thresholds from a healthy baseline, multi-scale persistence rule.

The detection residual ``e = F~ - F^`` of a valve (flow reconstructed from the
temperatures minus the detection observer's flow, [m^3/s]) is judged on
several time scales at once. At each scale ``w`` (default 0.3 s, 1 s, 5 s and
30 s) the residual is passed through a running median of ``w`` (a single spike
cannot move a median) and compared with a threshold

    thr_w = max( z * k_tol * sigma_w,  1.25 * max|baseline excursion|,  floor )

where ``sigma_w`` is the robust std (1.4826 MAD) of the filtered residual over
the healthy baseline window, ``z`` the two-sided normal quantile for the
false-alarm budget of that scale (the stated false-alarm rate per hour of log,
split equally over the scales, one test per max(w, correlation time) of log),
``k_tol`` the 99 % upper confidence factor of a std estimated from ``n_eff``
independent baseline windows (chi-square, ``sqrt((n-1)/chi2_0.01(n-1))``), and
``floor`` a model-accuracy floor (default 0.5 % of the valve's nominal flow).
An alarm needs the filtered residual above ``thr_w`` for ``persist`` consecutive
samples (default 2); the detection time is the first sample of that run. Scales
whose window the baseline holds fewer than ``MIN_WINDOWS`` times are not used.

Beside the scales, a two-sided CUSUM (Page 1954) watches for small persistent
shifts and slow drifts: the residual is whitened with an AR model fitted on the
baseline (``u = (e - mu - sum phi_k (e[n-k] - mu)) / sigma_w``), clipped to
+-``CUSUM_CLIP`` (so one spike adds at most ``CUSUM_CLIP - kappa``), and
``g+ = max(0, g+ + u - kappa)``, ``g- = max(0, g- - u - kappa)``; an alarm when
either exceeds h. h is set from Siegmund's approximation of the in-control
average run length, ``ARL0 = (exp(2 kappa b) - 2 kappa b - 1) / (2 kappa^2)``
with ``b = h + 1.166`` (Siegmund 1985, Basseville & Nikiforov 1993 §5.2), for
the CUSUM's half of the false-alarm budget. Its detection time is the alarm
itself (the onset is estimated later, by the isolation fit).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.optimize

# scipy.ndimage is imported where used, and scipy.stats not at all (its import
# alone is ~0.6 s of every command's start-up): the two quantiles needed come
# from scipy.special below.


def chi2_ppf(q: float, df: float) -> float:
    """Quantile of the chi-square law: ``P(X <= x) = q`` for ``df`` degrees of freedom.

    ``x = 2 P^-1(df/2, q)`` with P the regularised lower incomplete gamma function
    (Abramowitz & Stegun 26.4.19); equals ``scipy.stats.chi2.ppf``.
    """
    import scipy.special
    return 2.0 * float(scipy.special.gammaincinv(0.5 * df, q))


def norm_isf(p: float) -> float:
    """Upper quantile of the standard normal law: ``P(Z > z) = p`` (= -Phi^-1(p))."""
    import scipy.special
    return -float(scipy.special.ndtri(p))

from rcatool.jit import njit

__all__ = ["DetectionSettings", "ScaleThreshold", "Baseline", "Alarm", "fit_baseline",
           "detect", "filtered", "CusumModel", "cusum", "fit_cusum", "siegmund_h",
           "remove_slow_drift", "cusum_chunk"]

#: A scale is calibrated only when the baseline holds this many of its windows.
MIN_WINDOWS = 20
#: CUSUM reference value kappa (half the whitened shift it is tuned to) and clip.
CUSUM_KAPPA = 0.5
CUSUM_CLIP = 4.0


@dataclass(frozen=True)
class DetectionSettings:
    """Settings of the detection rule.

    Attributes
    ----------
    false_alarm_rate_per_h : float
        Target false alarms per hour of log per valve [1/h].
    scales_s : tuple of float
        Running-median window lengths [s].
    persist : int
        Consecutive samples above threshold that make an alarm.
    floor_fraction : float
        Threshold floor as a fraction of the nominal flow [-].
    warmup_s : float
        Start-up time skipped at the beginning of each segment [s].
    """

    false_alarm_rate_per_h: float = 1e-3
    scales_s: tuple[float, ...] = (0.3, 1.0, 5.0, 30.0)
    persist: int = 2
    floor_fraction: float = 0.005
    warmup_s: float = 5.0
    cusum: bool = True


@dataclass(frozen=True)
class ScaleThreshold:
    """Threshold of one time scale (see module doc)."""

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
    """Whitening model and decision interval of the CUSUM rule.

    Attributes
    ----------
    center : float
        Baseline mean of the residual [m^3/s].
    phi : ndarray
        AR coefficients of the baseline residual.
    sigma_w : float
        Std of the whitened residual [m^3/s] (with the tolerance factor).
    h : float
        Decision interval [whitened sigma units].
    kappa : float
        Reference value [whitened sigma units].
    min_shift : float
        Persistent residual shift the rule is tuned to, ``2 kappa sigma_w /
        (1 - sum phi)`` [m^3/s] (reported as the threshold when it fires).
    """

    center: float
    phi: np.ndarray
    sigma_w: float
    h: float
    kappa: float
    min_shift: float


@dataclass(frozen=True)
class Baseline:
    """Statistics of the healthy baseline of one valve's residual."""

    start: int
    stop: int
    scales: tuple[ScaleThreshold, ...]
    corr_time_s: float
    floor: float
    notes: tuple[str, ...] = field(default_factory=tuple)
    cusum: CusumModel | None = None


@dataclass(frozen=True)
class Alarm:
    """A detection: the first sample of the alarm run, at one scale."""

    index: int
    time_s: float
    threshold: float
    peak: float
    rule: str           # "median", "cusum" or "output_error"
    window_s: float     # time scale of the rule [s]
    alarm_index: int    # sample at which the alarm was raised
    unit: str = "m^3/s"  # unit of threshold and peak
    onset_index: int | None = None  # the rule's own onset estimate (CUSUM: last zero)


def filtered(e: np.ndarray, window_n: int) -> np.ndarray:
    """Trailing running median of ``e`` over ``window_n`` samples (NaN-aware).

    The value at sample n uses samples n-w+1..n only (causal), so an alarm is
    never raised before the data show it. NaN samples are ignored; a window
    with more than half NaN gives NaN.
    """
    e = np.asarray(e, dtype=float)
    if window_n <= 1:
        return e.copy()
    nan = ~np.isfinite(e)
    if not nan.any() and window_n % 2 == 1:
        import scipy.ndimage
        med = scipy.ndimage.median_filter(e, size=window_n, mode="nearest",
                                          origin=(window_n - 1) // 2)
        med[: window_n - 1] = np.nan
        return med
    # with missing samples: fill by the median of each window's valid values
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


def remove_slow_drift(e: np.ndarray, dt: float, window_s: float,
                      model: str = "trend") -> np.ndarray:
    """``e`` minus the causal estimate of its slow drift (:func:`rcatool.signal.drift.remove_drift`).

    Slow wander that is not a valve fault -- inlet temperatures drifting over
    minutes, slow fouling -- moves the residuals of an otherwise calibrated
    model. ``trend``: a local-linear-trend predictor with a memory of about
    ``window_s`` [s] takes out wander and ramps and keeps changes that take
    seconds; ``level``: a trailing running median over ``window_s`` takes out
    offsets only and keeps ramps. ``window_s <= 0`` returns ``e`` unchanged.
    """
    from rcatool.signal.drift import remove_drift
    return remove_drift(e, dt, window_s, model)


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


def fit_baseline(e: np.ndarray, start: int, stop: int, dt: float, floor: float,
                 settings: DetectionSettings = DetectionSettings(), *,
                 share: float = 1.0) -> Baseline:
    """Thresholds of every scale from the residual over ``[start, stop)`` (see module doc).

    Parameters
    ----------
    e : ndarray
        Detection residual F~ - F^ [m^3/s] over the whole record.
    start, stop : int
        Baseline window (sample indices).
    dt : float
        Sample period [s].
    floor : float
        Threshold floor [m^3/s].
    share : float
        Fraction of the false-alarm budget given to this residual's rules (the
        rest goes to other detectors running beside it).
    """
    notes = []
    base = e[start:stop]
    tau = _corr_time(base, dt)
    dur = (stop - start) * dt
    rate = share * settings.false_alarm_rate_per_h / (2.0 if settings.cusum else 1.0)
    scales = []
    for w_s in settings.scales_s:
        wn = max(1, int(round(w_s / dt)))
        wn += 1 - wn % 2  # odd, so the median is a sample value
        if wn * dt > dur / MIN_WINDOWS:
            continue  # the baseline cannot calibrate a scale this long
        f = filtered(e, wn)[start:stop]
        f = f[np.isfinite(f)]
        if f.size < 4:
            continue
        center = float(np.median(f))
        sigma = 1.4826 * float(np.median(np.abs(f - center)))
        sigma = max(sigma, float(np.std(f)) * 0.5)
        spacing = max(wn * dt, tau)
        tests_per_h = 3600.0 / spacing
        alpha = rate / (tests_per_h * len(settings.scales_s))
        z = norm_isf(alpha / 2)
        n_eff = max(2.0, dur / spacing)
        k_tol = math.sqrt((n_eff - 1) / chi2_ppf(0.01, n_eff - 1))
        peak = float(np.max(np.abs(f - center)))
        thr = max(z * k_tol * sigma, 1.25 * peak, floor)
        scales.append(ScaleThreshold(window_s=wn * dt, window_n=wn, center=center, sigma=sigma,
                                     threshold=thr, z=z, k_tol=k_tol, n_eff=n_eff))
    if not scales:
        notes.append(f"baseline of {dur:.1f} s is too short to set a threshold")
    model = fit_cusum(base, dt, floor, rate) if settings.cusum and scales else None
    return Baseline(start=start, stop=stop, scales=tuple(scales), corr_time_s=tau, floor=floor,
                    notes=tuple(notes), cusum=model)


def fit_cusum(base: np.ndarray, dt: float, floor: float, rate_per_h: float) -> CusumModel | None:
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
    """
    from rcatool.signal.noise import fit_ar, whitened
    x = base[np.isfinite(base)]
    if x.size < 50:
        return None
    center = float(np.median(x))
    phi = fit_ar(base - center)
    w, ok = whitened(np.ascontiguousarray(base - center), phi)
    w = w[ok]
    if w.size < 30:
        return None
    sigma = max(1.4826 * float(np.median(np.abs(w - np.median(w)))), 0.5 * float(np.std(w)))
    n_eff = float(w.size)
    sigma *= math.sqrt((n_eff - 1) / chi2_ppf(0.01, n_eff - 1))
    gain = 1.0 - float(phi.sum())
    # decision interval for ARL0 = samples per hour / (rate per side)
    kappa = CUSUM_KAPPA
    h = siegmund_h(kappa, (3600.0 / dt) / (rate_per_h / 2.0))
    min_shift = 2 * kappa * sigma / max(gain, 1e-12)
    if not min_shift >= floor:
        # the model-accuracy floor also bounds the CUSUM: raise sigma to it
        sigma = floor * max(gain, 1e-12) / (2 * kappa)
        min_shift = floor
    return CusumModel(center=center, phi=phi, sigma_w=sigma, h=h, kappa=kappa,
                      min_shift=min_shift)


def siegmund_h(kappa: float, arl0: float) -> float:
    """CUSUM decision interval h for an in-control average run length ``arl0`` [steps].

    Solves Siegmund's approximation ``ARL0 = (exp(2 kappa b) - 2 kappa b - 1) /
    (2 kappa^2)``, ``b = h + 1.166``, for a unit-variance Gaussian statistic
    (Siegmund 1985; Basseville & Nikiforov 1993, §5.2).
    """
    f = lambda h: (math.exp(2 * kappa * (h + 1.166)) - 2 * kappa * (h + 1.166) - 1) \
        / (2 * kappa ** 2) - arl0
    return float(scipy.optimize.brentq(f, 0.01, 500.0))


@njit(cache=True, nogil=True)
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


def cusum(e: np.ndarray, model: CusumModel, begin: int) -> tuple[int, int] | None:
    """Run the CUSUM rule from sample ``begin``: (alarm index, onset index) or None."""
    p = len(model.phi)
    start = max(begin - p, 0)           # the p samples before ``begin`` prime the whitening
    st = np.array([0.0, 0.0, begin - start, begin - start, 0.0])   # "last zero" = begin
    i, z = cusum_chunk(np.ascontiguousarray(e[start:], dtype=float), model.center, model.phi,
                       model.sigma_w, model.kappa, CUSUM_CLIP, model.h, st, np.zeros(max(p, 1)))
    return None if i < 0 else (int(i) + start, int(z) + start)


def _first_run(mask: np.ndarray, persist: int, begin: int) -> int | None:
    """Index of the first run of ``persist`` True values starting at or after ``begin``."""
    m = mask[begin:]
    if persist <= 1:
        idx = np.flatnonzero(m)
        return int(idx[0]) + begin if idx.size else None
    c = np.convolve(m.astype(np.int32), np.ones(persist, dtype=np.int32), mode="valid")
    idx = np.flatnonzero(c == persist)
    return int(idx[0]) + begin if idx.size else None


def detect(e: np.ndarray, baseline: Baseline, dt: float, *, begin: int,
           settings: DetectionSettings = DetectionSettings()) -> Alarm | None:
    """First alarm at or after sample ``begin`` over all scales, or None.

    The alarm run must last ``settings.persist`` samples; its first sample is the
    detection time. With several scales firing, the earliest wins.
    """
    best: Alarm | None = None
    for sc in baseline.scales:
        f = filtered(e, sc.window_n)
        dev = np.abs(f - sc.center)
        over = np.nan_to_num(dev, nan=0.0) > sc.threshold
        i = _first_run(over, settings.persist, begin)
        if i is None:
            continue
        if best is None or i < best.index:
            peak = float(np.nanmax(dev[i:]))
            best = Alarm(index=i, time_s=i * dt, threshold=sc.threshold, peak=peak,
                         rule="median", window_s=sc.window_s, alarm_index=i + settings.persist - 1)
    if baseline.cusum is not None:
        hit = cusum(e, baseline.cusum, begin)
        if hit is not None and (best is None or hit[0] < best.alarm_index):
            alarm_i = hit[0]
            m = baseline.cusum
            dev = np.abs(e[alarm_i:] - m.center)
            best = Alarm(index=alarm_i, time_s=alarm_i * dt, threshold=m.min_shift,
                         peak=float(np.nanmax(dev)) if np.isfinite(dev).any() else 0.0,
                         rule="cusum", window_s=0.0, alarm_index=alarm_i, onset_index=hit[1])
    return best
