"""A one-line progress bar on stderr: done/total, rate, ETA (silent unless on a TTY)."""

from __future__ import annotations

import sys
import time

__all__ = ["Progress", "format_duration"]


def format_duration(seconds: float | None) -> str:
    """``75`` -> ``1m15s``; ``None`` -> ``?``."""
    if seconds is None or seconds != seconds or seconds == float("inf"):
        return "?"
    s = int(round(seconds))
    h, rem = divmod(s, 3600)
    m, s = divmod(rem, 60)
    if h:
        return f"{h}h{m:02d}m"
    if m:
        return f"{m}m{s:02d}s"
    return f"{s}s"


def _compact(n: float) -> str:
    """``25920001`` -> ``25.9M``; ``1500`` -> ``1.5k``."""
    n = float(n)
    for div, suffix in ((1e9, "G"), (1e6, "M"), (1e3, "k")):
        if abs(n) >= div:
            return f"{n / div:.1f}{suffix}"
    return f"{n:.0f}"


class Progress:
    """Progress of ``total`` units, redrawn in place on ``stream``.

    Enabled only when ``stream`` is a terminal and not ``quiet``; otherwise every
    call is a no-op. The rate counts only units processed in this run (resumed
    units are skipped in ``total`` and ``done`` alike via ``skipped``).
    """

    def __init__(self, total: int, *, label: str = "units", stream=None, quiet: bool = False,
                 min_interval: float = 0.2):
        self.stream = stream if stream is not None else sys.stderr
        self.total = total
        self.label = label
        isatty = getattr(self.stream, "isatty", lambda: False)
        try:
            tty = bool(isatty())
        except (ValueError, OSError):
            tty = False
        self.enabled = tty and not quiet
        self.done = 0
        self.errors = 0
        self.skipped = 0
        self.start = time.monotonic()
        self.min_interval = min_interval
        self._last = 0.0
        self._width = 0

    def skip(self, n: int) -> None:
        """Count ``n`` units already done (resume) without affecting the rate."""
        self.skipped += n
        self.done += n
        self.draw(force=True)

    def update(self, n: int = 1, *, error: bool = False) -> None:
        self.done += n
        self.errors += int(error)
        self.draw()

    def set(self, done: int) -> None:
        """Set the count done (e.g. rows read so far) and redraw."""
        self.done = done
        self.draw()

    def line(self) -> str:
        elapsed = time.monotonic() - self.start
        fresh = self.done - self.skipped
        rate = fresh / elapsed if elapsed > 0 else 0.0
        num = _compact if self.label == "rows" else str
        if not self.total:      # unknown total (e.g. a CSV being streamed)
            return f"{num(self.done)} {self.label}  {num(rate)}/s"
        left = self.total - self.done
        eta = left / rate if rate > 0 else None
        frac = self.done / self.total if self.total else 1.0
        bar = "#" * int(round(20 * frac))
        shown = num(rate) if self.label == "rows" else f"{rate:.2f}"
        text = (f"[{bar:<20}] {num(self.done)}/{num(self.total)} {self.label}  {shown}/s  "
                f"ETA {format_duration(eta if left else 0)}")
        if self.errors:
            text += f"  {self.errors} error(s)"
        return text

    def draw(self, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if not force and now - self._last < self.min_interval and self.done < self.total:
            return
        self._last = now
        text = self.line()
        pad = max(0, self._width - len(text))
        self._width = len(text)
        self.stream.write("\r" + text + " " * pad)
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.draw(force=True)
            self.stream.write("\n")
            self.stream.flush()
