"""Figures of the human-readable reports, as self-contained SVG text.

Every figure is drawn with matplotlib's object API (no pyplot state) on the Agg
backend, which this module selects at import when pyplot is not in use yet.
Output is deterministic: fixed ``svg.hashsalt``, no date in the metadata, and
the element ids of each SVG prefixed with the figure id so that several figures
can be inlined in one HTML page without clashing.

Long records are decimated for plotting with :func:`envelope` (min and max of
each pixel bucket, so a one-sample spike is still drawn). Figures of a detected
valve have a second panel zoomed in on the fault (onset - 10 s to detection +
30 s).

Figures (ids): ``fig-temperatures``; per valve ``fig-flow-<valve>``,
``fig-residual-<valve>``, and when the valve was detected ``fig-rca-<valve>``
and ``fig-estimates-<valve>``.

A streamed record (``d.timeline`` set: no whole-record traces) has instead
``fig-timeline``, the whole record as per-bucket envelopes with every fault
episode shaded. Whatever the record, episode ``n`` (1-based, onset order) has
``fig-episode-<n>-<valve>`` when it carries a window of traces around its
detection, and ``fig-trend-<n>-<valve>`` when its size was estimated at least
twice (:attr:`ReportFigure.episode` is then its 0-based index in ``d.episodes``).
"""

from __future__ import annotations

import io
import math
import re
import sys
from dataclasses import dataclass

import matplotlib

if "matplotlib.pyplot" not in sys.modules:  # never switch an interactive user's backend
    matplotlib.use("Agg")

import numpy as np  # noqa: E402
from matplotlib.backends.backend_svg import FigureCanvasSVG  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.ticker import LogLocator, NullLocator  # noqa: E402

from rcatool.model.faults import CAUSE_IDS, CAUSES  # noqa: E402
from rcatool.report.format import FLOW_FACTOR, FLOW_UNIT, display_unit  # noqa: E402
from rcatool.report.palette import CAUSE_COLOURS  # noqa: E402

__all__ = ["ReportFigure", "make_figures", "envelope", "zoom_window", "fig_temperatures",
           "fig_flow", "fig_residual", "fig_rca", "fig_estimates", "fig_timeline",
           "fig_episode_window", "fig_episode_trend", "time_axis", "PIXELS"]

#: Buckets of the min/max envelope of a full-width panel (about its width in pixels).
PIXELS = 900
#: Zoom window around a fault: onset - ZOOM_BEFORE_S to detection + ZOOM_AFTER_S.
ZOOM_BEFORE_S = 10.0
ZOOM_AFTER_S = 30.0

# one palette for every figure (colour-blind-safe Okabe-Ito hues; causes in rcatool.report.palette)
C_MEAS = "#9aa3ad"
C_SMOOTH = "#0b5fa5"
C_MODEL = "#e69f00"
C_THRESH = "#c0392b"
C_DETECT = "#c0392b"
C_ONSET = "#444444"
C_ISOL = "#6a3d9a"
C_BASE = "#2e8b57"
#: Episode marks are coloured by valve.
VALVE_COLOURS = {"process": "#d55e00", "utility": "#7b3294"}
C_FIT = "#009e73"

_RC = {
    "svg.hashsalt": "rcatool",
    "svg.fonttype": "none",          # text stays text: small, crisp, selectable
    "font.family": "sans-serif",
    "font.sans-serif": ["DejaVu Sans"],
    "font.size": 9.0,
    "axes.titlesize": 9.5,
    "axes.titleweight": "bold",
    "axes.labelsize": 9.0,
    "axes.edgecolor": "#8a939c",
    "axes.linewidth": 0.8,
    "axes.grid": True,
    "grid.color": "#e3e7eb",
    "grid.linewidth": 0.7,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "xtick.color": "#4a535c",
    "ytick.color": "#4a535c",
    "legend.fontsize": 8.0,
    "legend.frameon": False,
    "lines.linewidth": 1.2,
    "path.simplify": True,
}


@dataclass(frozen=True)
class ReportFigure:
    """One figure: its stable id (also the file stem), title, caption and SVG text."""

    id: str
    title: str
    caption: str
    svg: str
    valve: str | None = None
    episode: int | None = None   # index in ``d.episodes`` of an episode's figure

    @property
    def filename(self) -> str:
        return f"{self.id}.svg"


# --------------------------------------------------------------------------- helpers

def envelope(t, y, n_buckets: int) -> tuple[np.ndarray, np.ndarray]:
    """Decimate ``(t, y)`` for plotting, keeping the min and max of every bucket.

    The record is cut into consecutive buckets of ``w = ceil(n / n_buckets)``
    samples (the last one may be shorter). Each bucket gives two points, its
    minimum and its maximum at their own times, in time order, so a line
    through the result draws the full vertical extent of every bucket and no
    spike is lost. Non-finite samples are ignored; a bucket with no finite
    sample gives two NaN points (a gap in the line). Records of at most
    ``2 * n_buckets`` samples are returned unchanged (as copies).
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.shape != y.shape or t.ndim != 1:
        raise ValueError("envelope: t and y must be 1-D arrays of the same length")
    if n_buckets < 1:
        raise ValueError("envelope: n_buckets must be >= 1")
    n = y.size
    if n <= 2 * n_buckets:
        return t.copy(), y.copy()
    w = -(-n // n_buckets)
    m = -(-n // w)
    Y = np.concatenate([y, np.full(m * w - n, np.nan)]).reshape(m, w)
    finite = np.isfinite(Y)
    has = finite.any(axis=1)
    imin = np.where(finite, Y, np.inf).argmin(axis=1)
    imax = np.where(finite, Y, -np.inf).argmax(axis=1)
    base = np.arange(m) * w
    idx = np.stack([base + np.minimum(imin, imax), base + np.maximum(imin, imax)], axis=1).ravel()
    idx = np.minimum(idx, n - 1)
    yy = y[idx].copy()
    yy[np.repeat(~has, 2)] = np.nan
    return t[idx], yy


def zoom_window(onset_s: float | None, detect_s: float | None, t_end: float,
                t_start: float = 0.0) -> tuple[float, float] | None:
    """``(onset - 10 s, detection + 30 s)`` clipped to the record; None without a detection."""
    if detect_s is None:
        return None
    first = min(onset_s, detect_s) if onset_s is not None else detect_s
    lo = max(t_start, first - ZOOM_BEFORE_S)
    hi = min(t_end, detect_s + ZOOM_AFTER_S)
    if not hi > lo:
        return None
    return lo, hi


def _slice(t, lo, hi):
    """Index slice of the samples of ``t`` in ``[lo, hi]`` (with one sample margin)."""
    a = max(0, int(np.searchsorted(t, lo, side="left")) - 1)
    b = min(t.size, int(np.searchsorted(t, hi, side="right")) + 1)
    return slice(a, b)


def _line(ax, t, y, window=None, n_buckets=PIXELS, **kw):
    """Plot ``y(t)`` (optionally restricted to ``window``) through the envelope."""
    if window is not None:
        s = _slice(t, *window)
        t, y = t[s], y[s]
    te, ye = envelope(t, y, n_buckets)
    return ax.plot(te, ye, **kw)


def _svg_text(fig: Figure, fig_id: str) -> str:
    """The figure as inline-ready SVG: no XML prolog, ids prefixed with ``fig_id``."""
    FigureCanvasSVG(fig)
    buf = io.StringIO()
    with matplotlib.rc_context(_RC):
        fig.savefig(buf, format="svg", metadata={"Date": None, "Creator": "rcatool"},
                    )
    svg = buf.getvalue()
    svg = svg[svg.index("<svg"):]
    svg = re.sub(r"\s*<metadata>.*?</metadata>", "", svg, count=1, flags=re.S)
    ids = set(re.findall(r'\bid="([^"]+)"', svg))
    if ids:
        pat = re.compile(r'(\bid="|#)(' + "|".join(re.escape(i) for i in
                                                    sorted(ids, key=len, reverse=True))
                         + r')(?=["\)])')
        svg = pat.sub(lambda m: f"{m.group(1)}{fig_id}-{m.group(2)}", svg)
    svg = svg.replace("<svg ", f'<svg role="img" aria-label="{fig_id}" ', 1)
    return svg.strip() + "\n"


def _styled(func):
    """Run a figure function inside the report's matplotlib style."""
    import functools

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        with matplotlib.rc_context(_RC):
            return func(*args, **kwargs)
    return wrapper


def _new_figure(width_in: float, height_in: float) -> Figure:
    return Figure(figsize=(width_in, height_in), dpi=100, layout="constrained")


def _fig_legend(fig, ax, ncols=None):
    """One legend for the whole figure, above the panels (never over the data)."""
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside upper center",
                   ncols=ncols or min(len(handles), 6), fontsize=8.0)


def _time_label(d) -> str:
    at = d.timestamp(0.0)
    return f"time [s] since {at}" if at else "time [s]"


def _marks(ax, *, onset=None, detect=None, isolation=None, baseline=None, legend=True):
    """Vertical marks: baseline window, onset, detection and isolation times."""
    if baseline is not None and baseline[1] > baseline[0]:
        lo, hi = ax.get_xlim()
        if baseline[1] > lo and baseline[0] < hi:
            ax.axvspan(baseline[0], baseline[1], color=C_BASE, alpha=0.10, lw=0,
                       label="healthy baseline" if legend else None)
    if onset is not None:
        ax.axvline(onset, color=C_ONSET, ls=":", lw=1.1, label="fitted onset" if legend else None)
    if detect is not None:
        ax.axvline(detect, color=C_DETECT, ls="-", lw=1.1, alpha=0.85,
                   label="detection" if legend else None)
    if isolation is not None and (detect is None or abs(isolation - detect) > 1e-9):
        ax.axvline(isolation, color=C_ISOL, ls="--", lw=1.0,
                   label="isolation" if legend else None)


def _times(vd):
    det = vd.detection.time_s if vd.detection is not None else None
    rc = vd.root_cause
    onset = rc.onset_s if rc is not None else None
    iso = rc.isolation_time_s if rc is not None else None
    return onset, det, iso


def _panels(d, vd):
    """``[(ax_title, window or None)]``: the full record, then the zoom when detected."""
    t = d.log.time_s
    onset, det, _ = _times(vd)
    win = zoom_window(onset, det, float(t[-1]), float(t[0])) if t.size else None
    out = [("whole record", None)]
    if win is not None:
        out.append((f"around the fault ({win[0]:.0f}-{win[1]:.0f} s)", win))
    return out


def _set_window(ax, t, window):
    if window is not None:
        ax.set_xlim(*window)
    elif t.size:
        ax.set_xlim(float(t[0]), float(t[-1]))


# --------------------------------------------------------------------------- figures

@_styled
def fig_temperatures(d) -> ReportFigure:
    """Measured and smoothed temperatures of both fluids, with the detections marked."""
    t = d.log.time_s
    fig = _new_figure(10.0, 4.6)
    axes = fig.subplots(2, 1, sharex=True)
    dets = {v.valve: v.detection.time_s for v in d.valves if v.detection is not None}
    for ax, key, smooth, name, valve in (
            (axes[0], "Tp", d.front.Tp_smooth, "process fluid outlet Tp", "process"),
            (axes[1], "Tu", d.front.Tu_smooth, "utility fluid outlet Tu", "utility")):
        y = np.asarray(d.log.signals[key], dtype=float)
        _line(ax, t, y, color=C_MEAS, lw=1.0, label="measured")
        if smooth is not None and np.size(smooth) == t.size:
            _line(ax, t, np.asarray(smooth, dtype=float), color=C_SMOOTH, lw=1.3,
                  label="smoothed (fluid)")
        _set_window(ax, t, None)
        _marks(ax, detect=dets.get(valve), baseline=d.baseline)
        ax.set_ylabel(f"{key} [degC]")
        ax.set_title(name, loc="left")
    axes[1].set_xlabel(_time_label(d))
    _fig_legend(fig, axes[0] if "process" in dets or "utility" not in dets else axes[1])
    cap = ("Measured temperatures (grey) and the smoothed fluid temperatures the flows are "
           "reconstructed from (blue). Green band: healthy baseline window; red line: "
           "detection of a fault on that fluid's valve.")
    return ReportFigure("fig-temperatures", "Temperatures", cap, _svg_text(fig, "fig-temperatures"))


def _valve_figure(d, valve: str):
    """What a per-valve trace figure starts from: the valve's verdict and traces, the
    time axis, onset and detection times, the panels (whole record, zoom) and a
    figure with one axis per panel."""
    vd, tr = d.valve(valve), d.traces[valve]
    onset, det, _ = _times(vd)
    panels = _panels(d, vd)
    fig = _new_figure(10.0, 3.3)
    axes = np.atleast_1d(fig.subplots(1, len(panels), squeeze=False)[0])
    return vd, tr, d.log.time_s, onset, det, panels, fig, axes


@_styled
def fig_flow(d, valve: str) -> ReportFigure:
    """Reconstructed flow vs the nominal-model (detection observer) flow of one valve."""
    vd, tr, t, onset, det, panels, fig, axes = _valve_figure(d, valve)
    nominal = d.plant.valve(valve).flow_nominal * FLOW_FACTOR
    for ax, (title, win) in zip(axes, panels):
        nb = PIXELS // len(panels)
        _line(ax, t, np.asarray(tr.F_tilde) * FLOW_FACTOR, win, nb, color=C_SMOOTH, lw=1.3,
              label="reconstructed from temperatures")
        _line(ax, t, np.asarray(tr.F_hat) * FLOW_FACTOR, win, nb, color=C_MODEL, lw=1.2,
              ls="--", label="nominal valve model (observer)")
        ax.axhline(nominal, color="#7f8c8d", lw=0.8, ls=":", label="nominal flow")
        _set_window(ax, t, win)
        _marks(ax, onset=onset, detect=det, baseline=d.baseline if win is None else None,
               legend=win is None or len(panels) == 1)
        ax.set_title(title, loc="left")
        ax.set_xlabel(_time_label(d) if win is None else "time [s]")
    axes[0].set_ylabel(f"flow [{FLOW_UNIT}]")
    _fig_legend(fig, axes[0])
    fid = f"fig-flow-{valve}"
    cap = (f"{valve.capitalize()} valve: flow reconstructed from the temperatures (blue) and the "
           "flow the nominal valve model predicts from the logged command (orange, dashed). "
           "They separate when the valve no longer behaves as designed.")
    return ReportFigure(fid, f"{valve.capitalize()} valve flow", cap, _svg_text(fig, fid), valve)


@_styled
def fig_residual(d, valve: str) -> ReportFigure:
    """Detection residual with its thresholds (per time scale) and the detection mark."""
    vd, tr, t, onset, det, panels, fig, axes = _valve_figure(d, valve)
    e = np.asarray(tr.residual, dtype=float) * FLOW_FACTOR
    base = tr.threshold
    scales = list(getattr(base, "scales", ()) or ()) if base is not None else []
    fired = vd.detection.scale_s if vd.detection is not None else None
    for ax, (title, win) in zip(axes, panels):
        nb = PIXELS // len(panels)
        _line(ax, t, e, win, nb, color=C_SMOOTH, lw=1.0, label="residual")
        drawn = set()
        for i, sc in enumerate(scales):
            thr = float(sc.threshold) * FLOW_FACTOR
            c = float(getattr(sc, "center", 0.0) or 0.0) * FLOW_FACTOR
            key = round(thr, 12)
            if key in drawn:
                continue
            drawn.add(key)
            is_fired = fired is not None and abs(float(sc.window_s) - fired) < 1e-9
            kw = dict(color=C_THRESH, lw=1.1 if is_fired else 0.9,
                      ls="--" if is_fired else ":", alpha=1.0 if is_fired else 0.75)
            ax.axhline(c + thr, label=(f"threshold ({sc.window_s:.3g} s median)"
                                       if len(drawn) <= 3 else None), **kw)
            ax.axhline(c - thr, **kw)
        _set_window(ax, t, win)
        _marks(ax, onset=onset, detect=det, baseline=d.baseline if win is None else None,
               legend=win is None or len(panels) == 1)
        if win is not None and det is not None:
            ax.annotate("detected", xy=(det, 1.0), xycoords=("data", "axes fraction"),
                        xytext=(3, -10), textcoords="offset points", color=C_DETECT, fontsize=8)
        ax.set_title(title, loc="left")
        ax.set_xlabel(_time_label(d) if win is None else "time [s]")
        if win is not None:
            _autoscale_y(ax, t, [e], win, extra=[s.threshold * FLOW_FACTOR for s in scales])
    axes[0].set_ylabel(f"residual [{FLOW_UNIT}]")
    _fig_legend(fig, axes[0])
    fid = f"fig-residual-{valve}"
    cap = (f"{valve.capitalize()} valve detection residual: reconstructed minus model flow. A "
           "fault is declared when its running median leaves the band set from the healthy "
           "baseline (red dashed: the time scale that fired) for consecutive samples.")
    rule = getattr(vd.detection, "rule", "median") if vd.detection is not None else None
    if rule is not None and rule != "median":
        from rcatool.report.content import rule_text
        cap += (f" This valve was detected by another rule ({rule_text({'rule': rule})}); "
                "see the detection evidence.")
    return ReportFigure(fid, f"{valve.capitalize()} valve detection residual", cap,
                        _svg_text(fig, fid), valve)


def _autoscale_y(ax, t, ys, win, extra=(), log=False):
    s = _slice(t, *win)
    vals = np.concatenate([np.asarray(y)[..., s].ravel() for y in ys] + [np.abs(extra)])
    vals = vals[np.isfinite(vals)]
    if log:
        vals = vals[vals > 0]
    if not vals.size:
        return
    lo, hi = float(vals.min()), float(vals.max())
    if log:
        ax.set_ylim(lo / 2, hi * 2)
        return
    if not log:
        lo = min(lo, -max(abs(x) for x in extra)) if len(extra) else lo
    pad = 0.08 * (hi - lo or abs(hi) or 1.0)
    ax.set_ylim(lo - pad, hi + pad)


@_styled
def fig_rca(d, valve: str) -> ReportFigure | None:
    """The RCA residual bank ``|F~ - F^_i|``, one line per cause, from the detection on."""
    vd, tr = d.valve(valve), d.traces[valve]
    rca = tr.rca
    if rca is None or vd.detection is None:
        return None
    t = d.log.time_s
    onset, det, iso = _times(vd)
    s_all = np.asarray(rca.residual(np.asarray(tr.F_tilde, dtype=float)), dtype=float) * FLOW_FACTOR
    start = int(rca.start)
    t0 = float(t[min(start, t.size - 1)])
    win = zoom_window(onset, det, float(t[-1]), float(t[0]))
    panels = [("from detection to end of record", (t0, float(t[-1])))]
    if win is not None and win[1] < float(t[-1]) - 1e-9:
        panels.append((f"around the fault ({max(win[0], t0):.0f}-{win[1]:.0f} s)",
                       (max(win[0], t0), win[1])))
    fig = _new_figure(10.0, 3.4)
    axes = np.atleast_1d(fig.subplots(1, len(panels), squeeze=False)[0])
    base = tr.threshold
    scales = list(getattr(base, "scales", ()) or ()) if base is not None else []
    if (vd.detection.unit if hasattr(vd.detection, "unit") else "m^3/s") == "m^3/s":
        thr, thr_label = vd.detection.threshold * FLOW_FACTOR, "detection threshold"
    elif scales:
        thr, thr_label = scales[0].threshold * FLOW_FACTOR, "flow-residual threshold"
    else:
        thr, thr_label = None, None
    best = vd.root_cause.cause if vd.root_cause is not None else None
    causes = tuple(getattr(rca, "causes", CAUSE_IDS))
    for ax, (title, w) in zip(axes, panels):
        nb = PIXELS // len(panels)
        for i, cid in enumerate(causes):
            y = np.where(s_all[i] > 0, s_all[i], np.nan)
            _line(ax, t, y, w, nb, color=CAUSE_COLOURS.get(cid, None),
                  lw=1.8 if cid == best else 1.0, alpha=1.0 if cid == best else 0.85,
                  label=CAUSES[cid].title + (" (root cause)" if cid == best else ""))
        if thr is not None:
            ax.axhline(thr, color=C_THRESH, ls="--", lw=1.0, label=thr_label)
        ax.set_yscale("log")
        ax.yaxis.set_major_locator(LogLocator(base=10.0, numticks=6))
        ax.yaxis.set_minor_locator(NullLocator())
        ax.set_xlim(*w)
        _autoscale_y(ax, t, [s_all], w, extra=[thr] if thr is not None else [], log=True)
        _marks(ax, detect=det, isolation=iso, legend=len(panels) == 1 or w is panels[0][1])
        ax.set_title(title, loc="left")
        ax.set_xlabel("time [s]")
    axes[0].set_ylabel(f"|F~ - F^_i| [{FLOW_UNIT}]")
    _fig_legend(fig, axes[0], ncols=4)
    fid = f"fig-rca-{valve}"
    cap = (f"{valve.capitalize()} valve root-cause bank: one adaptive observer per candidate "
           "cause, each free to adapt only its own parameter; a cause whose residual stays high "
           "cannot explain the fault. Causes that all track the flow (overlapping low lines) "
           "are told apart by the output-error fits in the table above. Purple dashed: "
           "isolation time.")
    return ReportFigure(fid, f"{valve.capitalize()} valve root-cause residuals", cap,
                        _svg_text(fig, fid), valve)


@_styled
def fig_estimates(d, valve: str) -> ReportFigure | None:
    """Fault-size trajectories v^_i of the RCA bank (engineering units), final fits dashed."""
    vd, tr = d.valve(valve), d.traces[valve]
    rca = tr.rca
    if rca is None or vd.detection is None:
        return None
    t = d.log.time_s
    start = int(rca.start)
    w = (float(t[min(start, t.size - 1)]), float(t[-1]))
    causes = tuple(getattr(rca, "causes", CAUSE_IDS))
    fits = {c.cause: c for c in vd.candidates}
    best = vd.root_cause.cause if vd.root_cause is not None else None
    fig = _new_figure(10.0, 4.4)
    axes = fig.subplots(2, 2, sharex=True).ravel()
    for i, (ax, cid) in enumerate(zip(axes, causes)):
        cause = CAUSES[cid]
        unit, k = display_unit(cause.unit)
        y = np.asarray(rca.v_hat[i], dtype=float) * k
        _line(ax, t, y, w, PIXELS // 2, color=CAUSE_COLOURS.get(cid), lw=1.5,
              label="adaptive observer estimate")
        fit = fits.get(cid)
        final = fit.estimated_change if fit is not None else None
        if final is not None and math.isfinite(final):
            ax.axhline(final * k, color="#333333", ls="--", lw=1.0,
                       label="final fitted estimate")
        ax.axhline(0.0, color="#b0b7be", lw=0.6)
        ax.set_xlim(*w)
        if best == cid:
            ax.set_title(f"{cause.title}  \u2190 root cause", loc="left", color="#b03a2e")
            for sp in ax.spines.values():
                sp.set_color("#b03a2e")
        else:
            ax.set_title(cause.title, loc="left")
        ax.set_ylabel(f"\u0394{cause.parameter} [{unit}]")
        if i >= 2:
            ax.set_xlabel("time [s]")
    _fig_legend(fig, axes[0])
    fid = f"fig-estimates-{valve}"
    cap = (f"{valve.capitalize()} valve fault-size estimates: the change of each cause's "
           "parameter as adapted by its observer (solid) and the final output-error fit "
           "(dashed). Only the root cause's estimate is physically meaningful.")
    return ReportFigure(fid, f"{valve.capitalize()} valve fault-size estimates", cap,
                        _svg_text(fig, fid), valve)


# --------------------------------------------------------------------------- streamed records

#: Short names of the causes, for labels on crowded plots.
CAUSE_SHORT = {"stem_friction": "stem friction", "pressure_drop": "pressure drop",
               "pneumatic_leak": "pneumatic leak", "spring_stiffness": "spring/diaphragm",
               "stiction": "stiction"}
_FLUID_OF = {"process": "Tp", "utility": "Tu"}


def time_axis(span_s: float) -> tuple[str, float]:
    """(unit, seconds per unit) of a time axis spanning ``span_s``: s, min, h or d."""
    span_s = abs(float(span_s)) if span_s is not None and math.isfinite(span_s) else 0.0
    if span_s >= 3 * 86400.0:
        return "d", 86400.0
    if span_s >= 3 * 3600.0:
        return "h", 3600.0
    if span_s >= 1800.0:
        return "min", 60.0
    return "s", 1.0


def _record_span(d) -> tuple[float, float]:
    """First and last sample time of the record [s] (a streamed record keeps only these)."""
    t = np.asarray(d.log.time_s, dtype=float)
    if t.size:
        return float(t[0]), float(t[-1])
    tl = d.timeline
    if tl is not None and np.size(tl.time_s):
        return float(tl.time_s[0]), float(tl.time_s[-1]) + float(tl.step_s)
    return 0.0, 0.0


def _axis_label(d, unit: str) -> str:
    at = d.timestamp(0.0)
    return f"time [{unit}] since {at}" if at else f"time [{unit}]"


def _coarsen(lo, mid, hi, n_max: int):
    """Merge consecutive buckets so at most ``n_max`` remain: (first index, min, mean, max)."""
    lo, mid, hi = (np.asarray(a, dtype=float) for a in (lo, mid, hi))
    m = lo.size
    if m <= n_max:
        return np.arange(m), lo, mid, hi
    w = -(-m // n_max)
    k = -(-m // w)
    pad = k * w - m

    def blocks(a):
        return np.concatenate([a, np.full(pad, np.nan)]).reshape(k, w)
    import warnings
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)   # all-NaN (empty) buckets stay NaN
        return (np.arange(k) * w, np.nanmin(blocks(lo), axis=1), np.nanmean(blocks(mid), axis=1),
                np.nanmax(blocks(hi), axis=1))


def _bucket_grid(time_s: np.ndarray, step: float):
    """(dense bucket starts, position of each given bucket in them).

    A timeline lists only the buckets that hold samples; a gap in the record
    must stay a gap in the plot, so the buckets are put back on their regular
    grid (empty ones NaN). Irregular or huge grids are used as given.
    """
    if time_s.size < 2 or not (step > 0):
        return time_s, None
    pos = np.rint((time_s - time_s[0]) / step).astype(np.int64)
    m = int(pos[-1]) + 1
    if m > 50 * max(time_s.size, 2 * PIXELS) or np.any(np.diff(pos) <= 0):
        return time_s, None
    return time_s[0] + step * np.arange(m), pos


def _on_grid(a, pos, m: int) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if pos is None:
        return a
    out = np.full(m, np.nan)
    out[pos] = a
    return out


def _episode_span(e, t_end: float) -> tuple[float, float]:
    return float(e.onset_s), float(e.end_s) if e.end_s is not None else t_end


@_styled
def fig_timeline(d) -> ReportFigure:
    """The whole streamed record: Tp, Tu and per-valve e_T envelopes, episodes shaded."""
    from matplotlib.patches import Patch
    tl = d.timeline
    t0, t1 = _record_span(d)
    unit, k = time_axis(t1 - t0)
    rows = [(key, title, ylabel) for key, title, ylabel in (
        ("Tp", "process fluid outlet Tp", "Tp [degC]"),
        ("Tu", "utility fluid outlet Tu", "Tu [degC]"),
        ("e_T:process", "process valve: temperature residual (measured - model)", "e_T [K]"),
        ("e_T:utility", "utility valve: temperature residual (measured - model)", "e_T [K]"))
        if key in tl.series]
    owner = {"Tp": "process", "Tu": "utility", "e_T:process": "process",
             "e_T:utility": "utility"}
    fig = _new_figure(10.0, 1.9 * max(len(rows), 1) + 1.0)
    axes = np.atleast_1d(fig.subplots(max(len(rows), 1), 1, sharex=True, squeeze=False)[:, 0])
    step = float(tl.step_s)
    starts, pos = _bucket_grid(np.asarray(tl.time_s, dtype=float), step)
    handles = []
    for ax, (key, title, ylabel) in zip(axes, rows):
        lo, mid, hi = (_on_grid(a, pos, starts.size) for a in tl.series[key])
        idx, lo, mid, hi = _coarsen(lo, mid, hi, 2 * PIXELS)
        w = (idx[1] - idx[0]) if idx.size > 1 else 1
        x = (starts[idx] + 0.5 * w * step) / k
        band = ax.fill_between(x, lo, hi, color=C_SMOOTH, alpha=0.22, lw=0,
                               label="min to max per bucket")
        (line,) = ax.plot(x, mid, color=C_SMOOTH, lw=1.0, label="bucket mean")
        if not handles:
            handles = [band, line]
        if key.startswith("e_T"):
            ax.axhline(0.0, color="#7f8c8d", lw=0.7, ls=":")
        ax.set_ylabel(ylabel)
        ax.set_title(title, loc="left")
    for ax in axes:
        ax.set_xlim(t0 / k, t1 / k if t1 > t0 else t0 / k + 1.0)
    b = d.baseline
    if b is not None and b[1] > b[0]:
        for ax in axes:
            ax.axvspan(b[0] / k, b[1] / k, color=C_BASE, alpha=0.12, lw=0)
        handles.append(Patch(color=C_BASE, alpha=0.3, label="healthy baseline"))
    seen = set()
    counts: dict = {}
    for n, e in enumerate(d.episodes, start=1):
        c = VALVE_COLOURS.get(e.valve, C_ONSET)
        lo_s, hi_s = _episode_span(e, t1)
        for ax, (key, _, _) in zip(axes, rows):
            ax.axvspan(lo_s / k, max(hi_s, lo_s) / k, color=c, alpha=0.16, lw=0)
            ax.axvline(e.detection_s / k, color=c, lw=0.8, alpha=0.9)
            if owner[key] == e.valve:
                j = counts.get((key, e.valve), 0)
                counts[(key, e.valve)] = j + 1
                ax.annotate(f"#{n} {CAUSE_SHORT.get(e.cause, e.cause)}"
                            + ("" if e.end_s is not None else " (active)"),
                            xy=(lo_s / k, 1.0), xycoords=("data", "axes fraction"),
                            xytext=(2, -3 - 9 * (j % 3)), textcoords="offset points",
                            fontsize=7, color=c, va="top", annotation_clip=True,
                            bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none",
                                      alpha=0.75))
        if e.valve not in seen:
            seen.add(e.valve)
            handles.append(Patch(color=c, alpha=0.35, label=f"{e.valve} valve fault episode"))
    axes[-1].set_xlabel(_axis_label(d, unit))
    if handles:
        fig.legend(handles, [h.get_label() for h in handles], loc="outside upper center",
                   ncols=min(len(handles), 5), fontsize=8.0)
    n_ep = len(d.episodes)
    cap = (f"The whole record as an envelope: for every {step:.3g} s bucket the range of the "
           "readings (band) and their mean (line). The temperature residuals compare each "
           "valve's fluid temperature with the model of that valve as currently diagnosed. "
           f"Shaded: the {n_ep} fault episode{'s' if n_ep != 1 else ''} from onset to end "
           "(or to the end of the record while active), coloured by valve and labelled with "
           "its number and cause; the thin line is its detection.")
    return ReportFigure("fig-timeline", "Whole-record timeline", cap,
                        _svg_text(fig, "fig-timeline"))


@_styled
def fig_episode_window(d, index: int) -> ReportFigure | None:
    """Zoom on one episode's detection: temperatures vs models, flows, command."""
    from rcatool.report.format import fmt_quantity, fmt_time
    e = d.episodes[index]
    w = e.window
    if w is None or np.size(w.time_s) == 0:
        return None
    n = index + 1
    t = np.asarray(w.time_s, dtype=float)
    ref = float(e.detection_s)
    unit, k = time_axis(float(t[-1]) - float(t[0]))
    x = (t - ref) / k
    fig = _new_figure(10.0, 6.2)
    axes = fig.subplots(3, 1, sharex=True)
    fluid = w.fluid or _FLUID_OF.get(e.valve, "T")
    _line(axes[0], x, np.asarray(w.T_meas, dtype=float), color=C_MEAS, lw=1.0,
          label="measured")
    _line(axes[0], x, np.asarray(w.T_model, dtype=float), color=C_MODEL, lw=1.2, ls="--",
          label="model before the change")
    _line(axes[0], x, np.asarray(w.T_fit, dtype=float), color=C_FIT, lw=1.3,
          label="model with the fitted cause")
    axes[0].set_ylabel(f"{fluid} [degC]")
    axes[0].set_title(f"{fluid}: measured vs models", loc="left")
    _line(axes[1], x, np.asarray(w.F_tilde, dtype=float) * FLOW_FACTOR, color=C_SMOOTH,
          lw=1.3, label="flow reconstructed from temperatures")
    _line(axes[1], x, np.asarray(w.F_hat, dtype=float) * FLOW_FACTOR, color=C_MODEL, lw=1.2,
          ls=":", label="nominal valve model (observer)")
    axes[1].set_ylabel(f"flow [{FLOW_UNIT}]")
    axes[1].set_title("valve flow", loc="left")
    pc_unit, pk = display_unit("Pa")
    cmd = d.plant.valve(e.valve).command_column
    _line(axes[2], x, np.asarray(w.pc, dtype=float) * pk, color="#4a535c", lw=1.1,
          label="command")
    axes[2].set_ylabel(f"{cmd} [{pc_unit}]")
    axes[2].set_title(f"valve command {cmd}", loc="left")
    onset = (float(e.onset_s) - ref) / k
    end = (float(e.end_s) - ref) / k if e.end_s is not None else None
    for i, ax in enumerate(axes):
        ax.set_xlim(float(x[0]), float(x[-1]))
        _marks(ax, onset=onset if x[0] <= onset <= x[-1] else None, detect=0.0, legend=i == 0)
        if end is not None and x[0] <= end <= x[-1]:
            ax.axvline(end, color=C_BASE, lw=1.1, ls="--", label="end" if i == 0 else None)
    if onset < x[0]:    # an incipient fault starts long before its detection
        axes[0].set_title(f"fitted onset {fmt_quantity(ref - float(e.onset_s), 's')} before "
                          f"the detection, at {fmt_time(e.onset_s, d.timestamp(e.onset_s))}",
                          loc="right", fontsize=7.5, fontweight="normal", color=C_ONSET)
    at = d.timestamp(ref)
    axes[2].set_xlabel(f"time [{unit}] from the detection at {fmt_time(ref, at)}")
    handles, labels = [], []
    for ax in axes:
        h, lab = ax.get_legend_handles_labels()
        handles += h
        labels += lab
    fig.legend(handles, labels, loc="outside upper center", ncols=4, fontsize=8.0)
    fid = f"fig-episode-{n}-{e.valve}"
    cap = (f"Episode {n}, {e.valve} valve ({CAUSES[e.cause].title}): the {fluid} reading "
           "(grey), the replay of the valve's model before the change (orange, dashed) and "
           "with the fitted cause (green); below, the flow reconstructed from the temperatures "
           "and the nominal valve model's flow, and the valve command. Red: detection at "
           f"{fmt_time(ref, at)}; "
           + ("dotted: " if onset >= x[0] else "before the window: ")
           + f"fitted onset {fmt_time(e.onset_s, d.timestamp(e.onset_s))}.")
    return ReportFigure(fid, f"Episode {n}: {e.valve} valve around its detection", cap,
                        _svg_text(fig, fid), e.valve, index)


@_styled
def fig_episode_trend(d, index: int) -> ReportFigure | None:
    """An episode's size estimates over time, with their 1-sigma error bars."""
    e = d.episodes[index]
    pts = tuple(e.trend)
    if len(pts) < 2:
        return None
    n = index + 1
    t0, t1 = _record_span(d)
    t = np.array([p.time_s for p in pts], dtype=float)
    y = np.array([p.estimated_change for p in pts], dtype=float)
    sd = np.array([p.change_std if p.change_std is not None else np.nan for p in pts],
                  dtype=float)
    lo_t = min(float(e.onset_s), float(t.min()))
    hi_t = max(float(t.max()), float(e.end_s) if e.end_s is not None else float(t.max()))
    unit, k = time_axis(max(t1 - t0, hi_t - lo_t))
    y_unit, yk = display_unit(e.unit)
    c = VALVE_COLOURS.get(e.valve, C_SMOOTH)
    fig = _new_figure(10.0, 3.4)
    ax = fig.subplots(1, 1)
    ax.errorbar(t / k, y * yk, yerr=np.where(np.isfinite(sd), sd, 0.0) * yk, fmt="o-",
                color=c, ms=4, lw=1.2, capsize=3, elinewidth=1.0,
                label="estimated size ± 1σ")
    ax.axhline(0.0, color="#b0b7be", lw=0.7)
    pad = 0.05 * (hi_t - lo_t or 1.0)
    ax.set_xlim((lo_t - pad) / k, (hi_t + pad) / k)
    ax.axvline(float(e.onset_s) / k, color=C_ONSET, ls=":", lw=1.1, label="fitted onset")
    ax.axvline(float(e.detection_s) / k, color=C_DETECT, lw=1.1, alpha=0.85, label="detection")
    if e.end_s is not None:
        ax.axvline(float(e.end_s) / k, color=C_BASE, ls="--", lw=1.1, label="end")
    ax.set_ylabel(f"Δ{e.parameter} [{y_unit}]")
    ax.set_xlabel(_axis_label(d, unit))
    ax.set_title(f"{CAUSES[e.cause].title}, {e.kind}", loc="left")
    if e.nominal:
        nom = float(e.nominal) * yk
        sec = ax.secondary_yaxis("right", functions=(lambda v: 100.0 * v / nom,
                                                     lambda p: p * nom / 100.0))
        sec.set_ylabel("% of nominal")
    _fig_legend(fig, ax)
    fid = f"fig-trend-{n}-{e.valve}"
    cap = (f"Episode {n}, {e.valve} valve: size of the change of {e.parameter} since its "
           f"nominal value each time it was re-estimated (error bars: 1σ; right axis: "
           "percent of nominal). A growing size is an incipient fault getting worse.")
    return ReportFigure(fid, f"Episode {n}: {e.valve} valve fault-size trend", cap,
                        _svg_text(fig, fid), e.valve, index)


def _has_traces(d, valve: str) -> bool:
    return bool(d.traces) and valve in d.traces and np.size(d.log.time_s) > 2


def make_figures(d) -> list[ReportFigure]:
    """Every figure of the report, in reading order (raises if any fails).

    A streamed record (``d.timeline`` set) has no whole-record traces: its
    record figure is :func:`fig_timeline`. Episodes with a window or a trend
    add their own figures after the record's.
    """
    if getattr(d, "timeline", None) is not None:
        figs = [fig_timeline(d)]
    else:
        figs = []
        if d.front is not None and d.log.signals:
            figs.append(fig_temperatures(d))
        for vd in d.valves:
            name = vd.valve
            if not _has_traces(d, name):
                continue
            figs.append(fig_flow(d, name))
            figs.append(fig_residual(d, name))
            for make in (fig_rca, fig_estimates):
                f = make(d, name)
                if f is not None:
                    figs.append(f)
    for i in range(len(getattr(d, "episodes", ()) or ())):
        for make in (fig_episode_window, fig_episode_trend):
            f = make(d, i)
            if f is not None:
                figs.append(f)
    return figs
