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

from rcatool.faults import CAUSE_IDS, CAUSES  # noqa: E402
from rcatool.report.format import FLOW_FACTOR, FLOW_UNIT, display_unit  # noqa: E402

__all__ = ["ReportFigure", "make_figures", "envelope", "zoom_window", "fig_temperatures",
           "fig_flow", "fig_residual", "fig_rca", "fig_estimates", "PIXELS"]

#: Buckets of the min/max envelope of a full-width panel (about its width in pixels).
PIXELS = 900
#: Zoom window around a fault: onset - ZOOM_BEFORE_S to detection + ZOOM_AFTER_S.
ZOOM_BEFORE_S = 10.0
ZOOM_AFTER_S = 30.0

# one palette for every figure (colour-blind-safe Okabe-Ito hues)
C_MEAS = "#9aa3ad"
C_SMOOTH = "#0b5fa5"
C_MODEL = "#e69f00"
C_THRESH = "#c0392b"
C_DETECT = "#c0392b"
C_ONSET = "#444444"
C_ISOL = "#6a3d9a"
C_BASE = "#2e8b57"
CAUSE_COLOURS = {"stem_friction": "#0072b2", "pressure_drop": "#d55e00",
                 "pneumatic_leak": "#009e73", "spring_stiffness": "#cc79a7"}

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


@_styled
def fig_flow(d, valve: str) -> ReportFigure:
    """Reconstructed flow vs the nominal-model (detection observer) flow of one valve."""
    vd, tr = d.valve(valve), d.traces[valve]
    t = d.log.time_s
    onset, det, _ = _times(vd)
    panels = _panels(d, vd)
    fig = _new_figure(10.0, 3.3)
    axes = np.atleast_1d(fig.subplots(1, len(panels), squeeze=False)[0])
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
    vd, tr = d.valve(valve), d.traces[valve]
    t = d.log.time_s
    onset, det, _ = _times(vd)
    panels = _panels(d, vd)
    fig = _new_figure(10.0, 3.3)
    axes = np.atleast_1d(fig.subplots(1, len(panels), squeeze=False)[0])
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


def make_figures(d) -> list[ReportFigure]:
    """Every figure of the report, in reading order (raises if any fails)."""
    figs = [fig_temperatures(d)]
    for vd in d.valves:
        name = vd.valve
        figs.append(fig_flow(d, name))
        figs.append(fig_residual(d, name))
        for make in (fig_rca, fig_estimates):
            f = make(d, name)
            if f is not None:
                figs.append(f)
    return figs
