"""The batch overview page at scale: generation time, file size and browser load of N units.

    python benchmarks/bench_batch_index.py                 # 10 000 units, Chromium if installed
    python benchmarks/bench_batch_index.py --n 50000 --keep /tmp/overview

Synthesises N unit records as a batch over 5-minute historian files would
give them (no diagnosis runs: plain summary rows and unit overviews, the
page's only inputs): hive partitions ``date=YYYY-MM-DD``, one pressure-drop
change repaired within its file every 97 files, a stem-friction fault that
persists over 300 files (carried), a leak drifting over 12 files, an
unreadable file every 211, and data-quality notes whose figures vary. Then
times :func:`rcatool.report.batch_index.write_index` (best of ``--repeat``),
prints the page size, and, when Chromium is installed, loads the page
headless (networking off) and reports DOMContentLoaded, the first table
render, and the time one status-filter click takes to re-render the table.
"""

from __future__ import annotations

import argparse
import datetime as dt
import html
import json
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from rcatool.engine.batch import SUMMARY_COLUMNS
from rcatool.model.faults import CAUSES

T0 = dt.datetime(2026, 3, 1, tzinfo=dt.timezone.utc)
FILE_S = 300.0   # one historian file [s]
NOMINAL = {"pressure_drop": 60e3, "pneumatic_leak": 1e6, "stem_friction": 1000.0}


def _stamp(t0, s):
    return None if s is None else (t0 + dt.timedelta(seconds=s)).isoformat()


def _episode(valve, cause, onset, change, t0, end=None, trend=None):
    return {"valve": valve, "cause": cause, "kind": "incipient" if trend else "abrupt",
            "status": "ended" if end is not None else "active", "onset_s": onset,
            "onset_at": _stamp(t0, onset), "end_s": end, "end_at": _stamp(t0, end),
            "estimated_change": change, "change_std": abs(change) * 0.01,
            "relative_change": change / NOMINAL[cause], "unit": CAUSES[cause].unit,
            "confidence": 0.97, "ambiguous_with": [],
            "trend": trend or [[onset + 2.0, change]]}


def synthesise(n: int, root: str = "/plant/historian") -> tuple[list[dict], dict]:
    """N units of a 5-minute-file history: (summary rows, overviews by unit id)."""
    rows, overviews = [], {}
    for k in range(n):
        t0 = T0 + dt.timedelta(seconds=FILE_S * k)
        date = f"{t0:%Y-%m-%d}"
        uid = f"date={date}__{t0:%H%M}.parquet"
        base = {c: None for c in SUMMARY_COLUMNS}
        warnings = [f"utility valve: an alarm at {37.5 + k % 50:.1f} s (median rule) was not "
                    "confirmed by the offline fit; treated as healthy"] if k % 3 == 0 else []
        if k % 41 == 0:
            warnings.append("calibration: hA 12 % above nominal - nominal value too low, or a "
                            "cleaned heat-transfer surface?")
        base.update(input=f"{root}/date={date}/{t0:%H%M}.parquet", input_name=uid, unit=uid,
                    partitions=f"date={date}", error="", error_kind="",
                    warnings_count=len(warnings), warnings=" | ".join(warnings),
                    ambiguous_with="", report="")
        if k % 211 == 17:
            rows.append(dict(base, status="error", error_kind="input",
                             error=f"{root}/date={date}/{t0:%H%M}.parquet: Parquet magic bytes "
                                   "not found (truncated file?)"))
            overviews[uid] = {"episodes": [], "warnings": warnings}
            continue
        eps, faulty = [], {}
        if k % 97 == 50:
            eps.append(_episode("process", "pressure_drop", 80.0, -2e4, t0, end=210.0))
        if 4000 <= k < 4012:                     # a leak drifting over an hour of files
            step = -8e3 * (1 + (k - 4000) / 12)
            eps.append(_episode("utility", "pneumatic_leak", 90.0, step, t0,
                                trend=[[90.0 + 20 * j, step * (j + 1) / 10] for j in range(10)]))
            faulty["utility"] = ("pneumatic_leak", step)
        if k == 6000:                            # stem friction from here on, unseen later
            eps.append(_episode("process", "stem_friction", 120.0, 350.0, t0))
            faulty["process"] = ("stem_friction", 350.0)
        for valve in ("process", "utility"):
            r = dict(base, valve=valve, status="healthy", window_start_s=0.0,
                     window_end_s=FILE_S - 0.1, window_start_at=t0.isoformat(),
                     window_end_at=_stamp(t0, FILE_S - 0.1), report=f"reports/{uid}/report.html",
                     episodes=sum(e["valve"] == valve for e in eps), episodes_ended=0)
            if valve in faulty:
                cause, change = faulty[valve]
                r.update(status="faulty", cause=cause, parameter=CAUSES[cause].parameter,
                         estimated_change=change, unit_of_change=CAUSES[cause].unit,
                         relative_change=change / NOMINAL[cause], confidence=0.97,
                         change_std=abs(change) * 0.01, action=CAUSES[cause].action)
            rows.append(r)
        overviews[uid] = {"episodes": eps, "warnings": warnings}
    return rows, overviews


_PROBE = """<script>
(function () {
  var out = {first_render_ms: window.rcatoolTable.since_navigation_ms,
             units: window.rcatoolTable.matching};
  var t = performance.now();
  document.querySelector('#f-status button[data-status="faulty"]').click();
  out.filter_click_ms = performance.now() - t;
  out.faulty = window.rcatoolTable.matching;
  var q = document.getElementById("f-valve");
  t = performance.now();
  q.value = "utility"; q.dispatchEvent(new Event("change"));
  out.valve_filter_ms = performance.now() - t;
  out.dom_elements = document.getElementsByTagName("*").length;
  window.addEventListener("load", function () {
    var nav = performance.getEntriesByType("navigation")[0];
    out.dom_content_loaded_ms = nav.domContentLoadedEventEnd;
    var pre = document.createElement("pre"); pre.id = "probe";
    pre.textContent = JSON.stringify(out); document.body.appendChild(pre);
  });
})();
</script>"""


def _chromium() -> str | None:
    return next((p for p in (shutil.which("chromium"), shutil.which("chromium-browser"),
                             shutil.which("google-chrome")) if p), None)


def browser_load(page: Path, work: Path, chromium: str, runs: int) -> list[dict]:
    """Load the page ``runs`` times in headless Chromium (fresh profile each); the probe's findings."""
    text = page.read_text()
    i = text.rindex("</body>")
    probe = page.with_name("probe.html")
    probe.write_text(text[:i] + _PROBE + text[i:])
    out = []
    for k in range(runs):
        cmd = [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
               "--disable-background-networking", "--disable-component-update", "--disable-sync",
               "--disable-extensions", "--proxy-server=127.0.0.1:9", f"--user-data-dir={work}/p{k}",
               "--virtual-time-budget=10000", "--dump-dom", probe.resolve().as_uri()]
        t = time.perf_counter()
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=180, check=False)
        wall = time.perf_counter() - t
        m = re.search(r'<pre id="probe">(.*?)</pre>', res.stdout, re.S)
        if not m:
            print("Chromium gave no probe result:", res.stderr[-500:], file=sys.stderr)
            continue
        found = json.loads(html.unescape(m.group(1)))
        found["chromium_wall_s"] = round(wall, 2)
        out.append(found)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=10_000, help="units (default 10 000)")
    ap.add_argument("--repeat", type=int, default=3, help="page generations timed (best of)")
    ap.add_argument("--browser-runs", type=int, default=3, help="Chromium loads (0: none)")
    ap.add_argument("--keep", type=Path, help="write the page here (default: a temporary dir)")
    args = ap.parse_args(argv)
    from rcatool.report.batch_index import write_index

    t = time.perf_counter()
    rows, overviews = synthesise(args.n)
    print(f"synthesised {args.n} units ({len(rows)} summary rows) in "
          f"{time.perf_counter() - t:.2f} s")
    work = Path(tempfile.mkdtemp(prefix="rcatool-bench-index-"))
    out = args.keep or work
    out.mkdir(parents=True, exist_ok=True)
    page = out / "index.html"
    times = []
    for _ in range(max(1, args.repeat)):
        t = time.perf_counter()
        write_index(rows, out, page, overviews=overviews, root="/plant/historian")
        times.append(time.perf_counter() - t)
    size = page.stat().st_size
    text = page.read_text()
    svg = text[text.index("<svg"):text.index("</svg>")]
    print(f"page generation: best {min(times):.2f} s of {len(times)} "
          f"({', '.join(f'{x:.2f}' for x in times)} s)")
    print(f"page size: {size / 1e6:.2f} MB ({size / args.n:.0f} B/unit); timeline "
          f"{svg.count('<rect')} rects; {page}")
    chromium = _chromium()
    if chromium and args.browser_runs > 0:
        runs = browser_load(page, work, chromium, args.browser_runs)
        for r in runs:
            print("chromium: DOMContentLoaded {dom_content_loaded_ms:.0f} ms, first table render "
                  "at {first_render_ms:.0f} ms, 'faulty' filter click {filter_click_ms:.1f} ms "
                  "({faulty} units), valve filter {valve_filter_ms:.1f} ms, {dom_elements} DOM "
                  "elements, process wall {chromium_wall_s} s".format(**r))
        if runs:
            best = min(r["dom_content_loaded_ms"] for r in runs)
            print(f"chromium DOMContentLoaded: best {best:.0f} ms of {len(runs)}")
    elif not chromium:
        print("chromium not installed: no browser timing (apt-get install chromium)")
    if not args.keep:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
