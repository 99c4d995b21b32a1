"""End to end: make_month's three episodes, cut into daily files, through ``rcatool batch --stream``.

Slow (about a minute: 2.6 M simulated rows, three day-long diagnoses), so
marked ``slow``: ``pytest -m "not slow"`` skips it. It checks what the
overview page must show for the simulated month: the three episodes on the
right valves and days, and a work list of exactly the valves still faulty at
the end (the process valve's spring fault and the utility valve's leak).
"""

from __future__ import annotations

import datetime
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from rcatool.engine.batch import run_batch

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def month_page(tmp_path_factory) -> str:
    work = tmp_path_factory.mktemp("month")
    log = work / "month.parquet"
    for cmd in ([sys.executable, str(ROOT / "benchmarks" / "make_month.py"), "--days", "3",
                 "-o", str(log)],
                [sys.executable, str(ROOT / "benchmarks" / "split_month.py"), str(log), "-o",
                 str(work / "daily"), "--every", "1d"]):
        res = subprocess.run(cmd, capture_output=True, text=True, check=False,
                             env={**os.environ, "PYTHONPATH": str(ROOT)})
        assert res.returncode == 0, res.stderr[-2000:]
    out = work / "out"
    res = run_batch([str(work / "daily")], out, formats=["json"], jobs=2, quiet=True, stream=True)
    assert res.units == 3 and res.counts["error"] == 0
    return (out / "index.html").read_text()


def test_month_overview_shows_the_three_episodes_and_the_valves_still_faulty(month_page):
    page = month_page
    bars = re.findall(r'<g class="episode (\w+)" data-valve="(\w+)" data-cause="(\w+)">.*?'
                      r"<title>(.*?)</title>", page, re.S)
    found = {(valve, cause): (kind, title) for kind, valve, cause, title in bars}
    kind, title = found[("process", "pressure_drop")]
    assert kind == "ended" and "since 2026-03-01 07:1" in title and "2026-03-01 14:" in title
    kind, title = found[("utility", "pneumatic_leak")]
    # the leak ramps from 0.35 D = 2026-03-02 01:12 over 0.10 D = 7.2 h: its onset, where
    # the line through its growing sizes meets zero, within 5 % of the ramp either way
    since = re.search(r"since (\d{4}-\d\d-\d\d \d\d:\d\d) UTC", title).group(1)
    onset = datetime.datetime.fromisoformat(since + "+00:00")
    truth = datetime.datetime(2026, 3, 2, 1, 12, tzinfo=datetime.timezone.utc)
    assert kind == "open" and abs((onset - truth).total_seconds()) <= 0.05 * 0.10 * 3 * 86400
    kind, title = found[("process", "spring_stiffness")]
    assert kind == "open" and "since 2026-03-03 06:0" in title
    work = re.findall(r'<tr class="work" data-valve="(\w+)" data-cause="(\w*)"', page)
    assert {v for v, _ in work} == {"process", "utility"}
    assert ("process", "spring_stiffness") in work and ("utility", "pneumatic_leak") in work
