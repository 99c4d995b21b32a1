"""The batch overview page from synthetic units: work list, timeline, table data, notes, errors.

Deterministic and fast: no diagnosis runs (tests/batch_synth.py builds the
rows and overviews a batch would give), so these hold whatever the engine
concludes about a given log.
"""

from __future__ import annotations

import datetime as dt
import json
import re

import pytest

from batch_synth import DAY, T0, episode, month_batch, unit
from rcatool.report.batch_data import build_units, partition_time, relative_input
from rcatool.report.batch_history import place_units, valve_history, valve_segments
from rcatool.report.batch_index import render_index, write_index
from rcatool.report.batch_timeline import BUCKETS, strip_cells


def _data(page: str) -> dict:
    m = re.search(r'<script type="application/json" id="batch-data">(.*?)</script>', page, re.S)
    return json.loads(m.group(1))


def _work(page: str) -> list[tuple[str, str]]:
    return re.findall(r'<tr class="work" data-valve="(\w+)" data-cause="(\w*)"', page)


def _history(rows, ovs, root=None):
    units = build_units(rows, ovs, root)
    axis, placed = place_units(units)
    chains = {v: valve_history(placed, v, axis) for v in ("process", "utility")}
    return units, axis, placed, chains


def _status_at(placed, chains, axis, valve: str, when: dt.datetime):
    """The strip cell's (status, cause, carried) at a time."""
    cells = strip_cells(valve_segments(placed, valve, chains[valve]), axis.lo, axis.hi)
    b = int((when.timestamp() - axis.lo) / (axis.hi - axis.lo) * BUCKETS)
    c = next(c for c in cells if c.b0 <= b < c.b1)
    return c.status, c.cause, c.carried


# =========================================================================== the month

def test_month_episodes_sit_on_the_right_valves_and_days():
    rows, ovs = month_batch()
    units, axis, placed, chains = _history(rows, ovs)
    assert axis.source == "timestamps" and axis.kind == "time"
    assert axis.lo == T0.timestamp() and axis.hi == pytest.approx(T0.timestamp() + 3 * DAY, abs=1)
    proc, util = chains["process"], chains["utility"]
    assert [(c.cause, c.ended) for c in proc] == [("pressure_drop", True),
                                                 ("spring_stiffness", False)]
    assert [(c.cause, c.ended) for c in util] == [("pneumatic_leak", False)]
    pd_, spring = proc
    assert pd_.x_start == (T0 + dt.timedelta(hours=7.2)).timestamp()
    assert pd_.x_seen == (T0 + dt.timedelta(hours=14.4)).timestamp()
    assert spring.x_start == (T0 + dt.timedelta(days=2, hours=6)).timestamp()
    leak = util[0]
    assert leak.x_start == (T0 + dt.timedelta(days=1, hours=1.2)).timestamp()
    assert leak.growing and abs(leak.trend[-1][1]) > abs(leak.trend[0][1])
    # carried through day 3, whose baseline holds it
    assert [u.id for _, _, u in leak.carried] == ["date=2026-03-03__part-0.parquet"]
    # the strip: faulty by cause where the episodes are, healthy elsewhere, carried on day 3
    at = lambda d, h: T0 + dt.timedelta(days=d, hours=h)  # noqa: E731
    assert _status_at(placed, chains, axis, "process", at(0, 10)) == \
        ("faulty", "pressure_drop", False)
    assert _status_at(placed, chains, axis, "process", at(0, 20))[0] == "healthy"
    assert _status_at(placed, chains, axis, "process", at(1, 12))[0] == "healthy"
    assert _status_at(placed, chains, axis, "process", at(2, 12)) == \
        ("faulty", "spring_stiffness", False)
    assert _status_at(placed, chains, axis, "utility", at(0, 12))[0] == "healthy"
    assert _status_at(placed, chains, axis, "utility", at(1, 12)) == \
        ("faulty", "pneumatic_leak", False)
    assert _status_at(placed, chains, axis, "utility", at(2, 12)) == \
        ("faulty", "pneumatic_leak", True)


def test_month_work_list_is_exactly_the_valves_faulty_at_the_end(tmp_path):
    rows, ovs = month_batch(str(tmp_path / "plant"))
    path = tmp_path / "index.html"
    write_index(rows, tmp_path, path, overviews=ovs, root=str(tmp_path / "plant"))
    page = path.read_text()
    assert _work(page) == [("process", "spring_stiffness"), ("utility", "pneumatic_leak")]
    work = page[page.index('id="worklist"'):page.index('id="timeline-section"')]
    assert "Bench-test the actuator spring range" in work        # the cause's action
    assert "Leak-test the actuator housing" in work
    assert "2026-03-02 01:12 UTC" in work and "2026-03-03 06:00 UTC" in work   # since
    assert "growing: -10.7 kPa → -150 kPa" in work
    assert "-150 kPa (-15 %) ± 100 Pa (1σ)" in work
    assert "did not see it" in work                               # the carried leak
    # the timeline: the three episodes as bars, the repaired one ended
    eps = re.findall(r'<g class="episode (\w+)" data-valve="(\w+)" data-cause="(\w+)"', page)
    assert eps == [("ended", "process", "pressure_drop"), ("open", "process", "spring_stiffness"),
                   ("open", "utility", "pneumatic_leak")]
    assert page.count('class="repair"') == 1
    # cells link to the units' reports, relative
    svg = page[page.index("<svg"):page.index("</svg>")]
    cells = re.findall(r'<a href="([^"]+)" class="cell">', svg)
    assert set(cells) == {f"reports/date=2026-03-0{d}__part-0.parquet/report.html"
                          for d in (1, 2, 3)}
    assert "<b>2</b>valves to repair" in page
    assert str(tmp_path) not in page
    data = _data(page)
    assert [u[0] for u in data["units"]] == [f"date=2026-03-0{d}/part-0.parquet" for d in (1, 2, 3)]
    assert data["partValues"] == {"date": ["2026-03-01", "2026-03-02", "2026-03-03"]}


def test_a_repair_takes_a_valve_off_the_work_list():
    rows, ovs = unit("a", "/d/a.parquet", t0=T0,
                     episodes=[episode("process", "pressure_drop", 3600.0, -20e3, end_s=7200.0)])
    page = render_index(rows, overviews={"a": ovs})
    assert _work(page) == []
    assert 'id="worklist-empty"' in page and "<b>0</b>valves to repair" in page


def test_an_episode_seen_by_two_overlapping_windows_is_one():
    rows, ovs = [], {}
    for k, (a, b) in enumerate([(0.0, 600.0), (400.0, 1000.0)]):
        r, ov = unit(f"log__w{k:03d}", "/d/log.parquet", t0=T0, start_s=a, end_s=b, window=k,
                     faulty={"process": ("pressure_drop", -20e3)},
                     episodes=[episode("process", "pressure_drop", 450.0 + k, -20e3, t0=T0)])
        rows += r
        ovs[f"log__w{k:03d}"] = ov
    _, _, _, chains = _history(rows, ovs)
    assert len(chains["process"]) == 1 and chains["process"][0].sightings == 2
    assert _work(render_index(rows, overviews=ovs)) == [("process", "pressure_drop")]


def _hourly(faults: dict[int, tuple[str, str, float, float]]):
    """24 hourly units; ``faults`` maps an hour to (valve, cause, onset [s in the hour], change)."""
    rows, ovs = [], {}
    for h in range(24):
        t0 = T0 + dt.timedelta(hours=h)
        f = faults.get(h)
        r, ov = unit(f"h{h:02d}", f"/d/date=2026-03-01/hour={h:02d}/part-0.parquet", t0=t0,
                     end_s=3599.9, partitions=f"date=2026-03-01/hour={h:02d}",
                     faulty={f[0]: (f[1], f[3])} if f else None,
                     episodes=[episode(f[0], f[1], f[2], f[3], t0=t0)] if f else ())
        rows += r
        ovs[f"h{h:02d}"] = ov
    return rows, ovs


def test_later_logs_sizes_compose_and_an_opposite_change_is_the_repair():
    """Hourly files: each hour sees the change since its own baseline, which held the fault."""
    rows, ovs = _hourly({2: ("utility", "pneumatic_leak", 1800.0, -20e3),       # a drift
                         3: ("utility", "pneumatic_leak", 1200.0, -20e3),
                         4: ("utility", "pneumatic_leak", 1200.0, -20e3),
                         7: ("process", "pressure_drop", 1000.0, -20e3),        # -33 %
                         12: ("process", "pressure_drop", 1500.0, 30e3)})       # +50 %: back
    _, axis, placed, chains = _history(rows, ovs)
    (leak,), (pd_,) = chains["utility"], chains["process"]
    assert leak.open and leak.pieces == 3 and leak.growing
    assert leak.size == pytest.approx(-20e3 * 3 + 3 * 20e3 ** 2 / 1e6 - 20e3 ** 3 / 1e12)
    assert pd_.ended and pd_.returned
    assert pd_.x_seen == (T0 + dt.timedelta(hours=12, seconds=1500)).timestamp()
    at = lambda h: T0 + dt.timedelta(hours=h)  # noqa: E731
    # hours 8-11 and the start of hour 12 carried; the repair's own sighting is not a fault
    assert _status_at(placed, chains, axis, "process", at(10)) == ("faulty", "pressure_drop", True)
    assert _status_at(placed, chains, axis, "process", at(12.1)) == \
        ("faulty", "pressure_drop", True)
    assert _status_at(placed, chains, axis, "process", at(12.9))[0] == "healthy"
    # the baseline of hour 3 held the drift: carried there, seen again after it
    assert _status_at(placed, chains, axis, "utility", at(3.1)) == ("faulty", "pneumatic_leak", True)
    assert _status_at(placed, chains, axis, "utility", at(3.9)) == \
        ("faulty", "pneumatic_leak", False)
    page = render_index(rows, overviews=ovs)
    assert _work(page) == [("utility", "pneumatic_leak")]
    assert "over 3 logs" in page and "the 19 later unit(s) did not see it" in page


def test_a_verdict_without_episodes_still_counts():
    """Rows of an older record (no overview): the faulty verdict alone makes the episode."""
    rows, _ = unit("a", "/d/a.parquet", t0=T0, faulty={"utility": ("stem_friction", 300.0)})
    page = render_index(rows)
    assert _work(page) == [("utility", "stem_friction")]


# =========================================================================== time axis

def test_axis_from_partition_values_when_the_logs_have_no_timestamps():
    rows, ovs = [], {}
    for h in (3, 1, 2):                     # out of order on purpose
        r, ov = unit(f"h{h}", f"/d/date=2026-03-05/hour={h:02d}/part-0.parquet", t0=None,
                     start_s=0.0, end_s=3599.9, partitions=f"date=2026-03-05/hour={h:02d}",
                     faulty={"process": ("pressure_drop", -20e3)} if h == 2 else None,
                     episodes=[episode("process", "pressure_drop", 1800.0, -20e3)] if h == 2
                     else ())
        rows += r
        ovs[f"h{h}"] = ov
    units, axis, placed, chains = _history(rows, ovs)
    assert axis.source == "partitions"
    assert "partition" in axis.note and "3 of 3 logs without timestamps" in axis.note
    assert [p.unit.id for p in placed] == ["h1", "h2", "h3"]
    t = dt.datetime(2026, 3, 5, 2, 30, tzinfo=dt.timezone.utc).timestamp()
    assert chains["process"][0].x_start == t
    assert partition_time([("date", "2026-03-05"), ("hour", "07")]) == \
        (dt.datetime(2026, 3, 5, 7, tzinfo=dt.timezone.utc).timestamp(), 3600.0)
    assert partition_time([("year", "2026"), ("month", "3"), ("day", "5")])[1] == DAY
    assert partition_time([("plant", "p1")]) is None


def test_axis_falls_back_to_input_order_and_says_so():
    rows, ovs = [], {}
    for name, fault in (("a.csv", ("process", "pressure_drop")), ("b.csv", None), ("c.csv", None)):
        r, ov = unit(name, f"/d/{name}", t0=None, end_s=90.0,
                     faulty={fault[0]: (fault[1], 4e4)} if fault else None,
                     episodes=[episode(*fault, 55.0, 4e4)] if fault else ())
        rows += r
        ovs[name] = ov
    units, axis, placed, chains = _history(rows, ovs)
    assert axis.source == "order" and "input order" in axis.note
    assert [(p.x0, p.x1) for p in placed] == [(0.0, 1.0), (1.0, 2.0), (2.0, 3.0)]
    # unrelated logs: the fault of a.csv is not carried into b.csv and c.csv
    assert chains["process"][0].carried == []
    page = render_index(rows, overviews=ovs)
    assert _work(page) == [("process", "pressure_drop")]
    assert "no later log is known to follow it" in page
    assert "Time axis: input order" in page


def test_relative_paths_never_absolute():
    assert relative_input("/data/plant/date=1/p.parquet", "/data/plant") == "date=1/p.parquet"
    assert relative_input("/elsewhere/x.csv", "/data/plant") == "x.csv"
    assert relative_input("logs/x.csv", None) == "logs/x.csv"


# =========================================================================== notes, errors, scale

def test_repeated_notes_are_grouped_with_their_text_once():
    rows, ovs = [], {}
    for k in range(40):
        notes = [f"utility valve: an alarm at {100 + k}.5 s was not confirmed; treated as healthy",
                 "calibration: hA 17 % above nominal"]
        r, ov = unit(f"u{k:02d}", f"/d/u{k:02d}.parquet", t0=T0 + dt.timedelta(hours=k),
                     end_s=3599.0, warnings=notes)
        rows += r
        ovs[f"u{k:02d}"] = ov
    page = render_index(rows, overviews=ovs)
    notes = page[page.index('id="notes-section"'):page.index('id="errors-section"')]
    assert notes.count('<li class="note">') == 2
    assert "the same note on 40 units" in notes
    assert "the same note, figures varying, on 40 units" in notes
    assert page.count("calibration: hA 17 % above nominal") == 1
    assert all(u[7] == [0, 1] for u in _data(page)["units"])


def test_errors_have_their_own_section_with_the_readers_message():
    rows, ovs = month_batch("/data/plant")
    r, ov = unit("bad", "/data/plant/date=2026-03-04/part-0.parquet", start_s=None,
                 partitions="date=2026-03-04", error_kind="input",
                 error="/data/plant/date=2026-03-04/part-0.parquet: not a Parquet file")
    page = render_index(rows + r, overviews={**ovs, "bad": ov}, root="/data/plant")
    errors = page[page.index('id="errors-section"'):]
    assert ('<code>date=2026-03-04/part-0.parquet</code> <span class="kind">input</span>: '
            "date=2026-03-04/part-0.parquet: not a Parquet file") in errors
    assert "/data/plant" not in page
    # the unreadable day is on the timeline by its partition: an error cell on both valves
    units, axis, placed, chains = _history(rows + r, {**ovs, "bad": ov}, "/data/plant")
    assert axis.hi == pytest.approx(T0.timestamp() + 4 * DAY)
    day4 = T0 + dt.timedelta(days=3, hours=12)
    assert _status_at(placed, chains, axis, "process", day4)[0] == "error"
    assert _status_at(placed, chains, axis, "utility", day4)[0] == "error"
    # the leak goes on through the unreadable day (which saw nothing, so it is not "carried")
    leak = chains["utility"][0]
    assert leak.open and leak.x_last == pytest.approx(T0.timestamp() + 4 * DAY)
    assert [u.id for _, _, u in leak.carried] == ["date=2026-03-03__part-0.parquet"]


@pytest.mark.slow
def test_ten_thousand_units_stay_a_few_megabytes_and_a_bounded_figure():
    rows, ovs = [], {}
    for k in range(10_000):
        faulty = k % 7 == 3          # a fault repaired within its 5-minute file
        r, ov = unit(f"f{k:05d}", f"/h/date=2026-{1 + k // 2880:02d}-01/f{k:05d}.parquet",
                     t0=T0 + dt.timedelta(minutes=5 * k), end_s=299.9,
                     partitions=f"date=2026-{1 + k // 2880:02d}-01",
                     episodes=[episode("process", "pressure_drop", 100.0, -2e4, end_s=200.0)]
                     if faulty else (),
                     warnings=["utility valve: 1 alarm(s) not confirmed by the offline fit"])
        rows += r
        ovs[f"f{k:05d}"] = ov
    page = render_index(rows, overviews=ovs, root="/h")
    assert len(page.encode()) < 5e6
    svg = page[page.index("<svg"):page.index("</svg>")]
    assert svg.count("<rect") < 4 * BUCKETS
    assert len(_data(page)["units"]) == 10_000
    assert "<tbody></tbody>" in page[page.index('id="units"'):]   # rows come from the script
