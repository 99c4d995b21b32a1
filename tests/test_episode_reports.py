"""Reports of fault episodes: JSON schema, Markdown/HTML episodes table, streamed-record figures.

A streamed long-log diagnosis is built by hand here (what the streaming engine
returns: a RecordInfo log, no traces, no front end, a Timeline and episodes
with windows and trends), so these tests need no engine run; one real
short-log diagnosis (sample_data/case_b.parquet) checks that today's reports
validate and show their episodes.
"""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import jsonschema
import numpy as np
import pandas as pd
import pytest

from rcatool.report import figures as figmod
from rcatool.report.json import load_schema, report_json
from rcatool.diagnosis.result import (Candidate, Detection, Diagnosis, Episode, EpisodeWindow, RecordInfo,
                            RootCause, Timeline, TrendPoint, ValveDiagnosis)

ROOT = Path(__file__).resolve().parents[1]
SHARED_SCHEMA = ROOT.parent / "shared" / "docs" / "report.schema.json"
FIG_REF = re.compile(r"!\[[^\]]*\]\(([^)\s]+)\)")
T0 = pd.Timestamp("2026-03-01T00:00:00", tz="UTC")
T_END = 300_000.0          # about 3.5 days at 10 Hz
STEP = 60.0                # timeline bucket [s]


# --------------------------------------------------------------------------- streamed diagnosis

def _window(fluid: str, det: float, onset: float, rng, n: int = 900) -> EpisodeWindow:
    t = det - 30.0 + 0.1 * np.arange(n)
    step = (t >= onset).astype(float)
    T_model = 40.0 + 0.05 * np.sin(t / 7.0)
    T_fit = T_model + 0.4 * step
    return EpisodeWindow(time_s=t, fluid=fluid, T_meas=T_fit + rng.normal(0, 0.02, n),
                         T_model=T_model, T_fit=T_fit, pc=np.full(n, 1.2e6),
                         F_tilde=4.17e-6 * (1 - 0.1 * step) + rng.normal(0, 2e-8, n),
                         F_hat=np.full(n, 4.17e-6))


def _timeline(rng) -> Timeline:
    starts = np.arange(0.0, T_END, STEP)
    m = starts.size
    series = {}
    for key, level, spread in (("Tp", 45.0, 0.3), ("Tu", 25.0, 0.2), ("pc1", 1.2e6, 1e4),
                               ("pc2", 1.0e6, 1e4), ("e_T:process", 0.0, 0.02),
                               ("e_T:utility", 0.0, 0.02)):
        mid = level + spread * np.sin(starts / 20_000.0) + rng.normal(0, spread / 10, m)
        lo, hi = mid - spread, mid + spread
        if key == "e_T:process":   # the incipient fault the record shows before it is fitted
            ramp = np.clip((starts - 50_000.0) / 3600.0, 0, 1) * (starts < 120_000.0)
            lo, mid, hi = lo + 0.3 * ramp, mid + 0.3 * ramp, hi + 0.3 * ramp
        for a in (lo, mid, hi):
            a[1000:1010] = np.nan     # an empty stretch (a gap)
        series[key] = (lo, mid, hi)
    return Timeline(time_s=starts, step_s=STEP, series=series)


def _rc(cause, parameter, unit, nominal, change, std, onset, ramp=0.0, amb=()):
    return RootCause(cause=cause, parameter=parameter, unit=unit, nominal=nominal,
                     estimated_change=change, change_std=std, isolation_time_s=None,
                     confidence=0.9, ambiguous_with=amb, onset_s=onset, ramp_s=ramp,
                     commands_moved=False)


def streamed_diagnosis() -> Diagnosis:
    from rcatool.diagnosis.settings import DiagnoseSettings
    from rcatool.model.plant import default_plant
    rng = np.random.default_rng(7)
    plant = default_plant()
    log = RecordInfo(path="plant_long.parquet", sha256="ab" * 32, rows=3_000_001,
                     time_s=np.array([0.0, T_END]), dt=0.1, t0=T0,
                     gaps=((60_000.0, 60_600.0),), warnings=())
    ep1 = Episode(valve="process", cause="pressure_drop", parameter="dP", unit="Pa",
                  nominal=60e3, onset_s=50_000.0, detection_s=52_000.0, rule="output_error",
                  estimated_change=21e3, change_std=600.0, confidence=0.93, ambiguous_with=(),
                  kind="incipient", ramp_s=3600.0, end_s=120_000.0,
                  trend=(TrendPoint(52_000.0, 9e3, 900.0), TrendPoint(55_000.0, 15e3, 700.0),
                         TrendPoint(60_000.0, 19e3, 650.0), TrendPoint(70_000.0, 21e3, 600.0)),
                  window=_window("Tp", 52_000.0, 51_990.0, rng))
    ep2 = Episode(valve="utility", cause="pneumatic_leak", parameter="pc", unit="Pa",
                  nominal=1.0e6, onset_s=200_000.0, detection_s=200_003.2, rule="cusum",
                  estimated_change=-1.5e5, change_std=float("nan"), confidence=0.55,
                  ambiguous_with=("spring_stiffness",), kind="abrupt",
                  trend=(TrendPoint(200_003.2, -1.5e5, float("nan")),),
                  window=_window("Tu", 200_003.2, 200_000.0, rng))
    ep3 = Episode(valve="process", cause="stem_friction", parameter="mu", unit="N s/m",
                  nominal=1500.0, onset_s=250_000.0, detection_s=255_000.0, rule="median",
                  estimated_change=900.0, change_std=40.0, confidence=0.8, ambiguous_with=(),
                  kind="incipient", ramp_s=10_000.0,
                  trend=(TrendPoint(255_000.0, 400.0, 60.0), TrendPoint(270_000.0, 700.0, 50.0),
                         TrendPoint(290_000.0, 900.0, 40.0)))
    proc = ValveDiagnosis(
        valve="process", status="faulty",
        detection=Detection(index=2_550_000, time_s=255_000.0, threshold=2e-8,
                            peak_residual=3e-7, scale_s=30.0, rule="median"),
        root_cause=_rc("stem_friction", "mu", "N s/m", 1500.0, 900.0, 40.0, 250_000.0,
                       ramp=10_000.0),
        candidates=(Candidate("stem_friction", 900.0, 0.01, 0.8, -10.0, 250_000.0, 10_000.0,
                              40.0),
                    Candidate("pressure_drop", 5e3, 0.03, 0.2, -5.0, 250_000.0, 0.0, 900.0)),
        notes=("an earlier pressure-drop episode ended at 120000.0 s",))
    util = ValveDiagnosis(
        valve="utility", status="faulty",
        detection=Detection(index=2_000_032, time_s=200_003.2, threshold=1e-7,
                            peak_residual=9e-7, scale_s=0.0, rule="cusum"),
        root_cause=_rc("pneumatic_leak", "pc", "Pa", 1.0e6, -1.5e5, float("nan"), 200_000.0,
                       amb=("spring_stiffness",)),
        candidates=(Candidate("pneumatic_leak", -1.5e5, 0.01, 0.55, -3.0, 200_000.0, 0.0,
                              float("nan")),))
    return Diagnosis(log=log, plant=plant, settings=DiagnoseSettings(), valves=(proc, util),
                     traces={}, front=None, warnings=("streamed: 3 segments",),
                     baseline=(0.0, 3600.0), episodes=(ep1, ep2, ep3),
                     timeline=_timeline(rng))


@pytest.fixture(scope="module")
def streamed():
    d = streamed_diagnosis()
    return d, figmod.make_figures(d)


@pytest.fixture(scope="module")
def streamed_dir(streamed, tmp_path_factory):
    from rcatool.report.writer import write_reports
    d, figs = streamed
    out = tmp_path_factory.mktemp("streamed")
    mp = pytest.MonkeyPatch()
    try:
        mp.setattr(figmod, "make_figures", lambda _d: figs)
        write_reports(d, out)
    finally:
        mp.undo()
    return out


@pytest.fixture(scope="module")
def case_b():
    from rcatool.engine.api import diagnose
    return diagnose(str(ROOT / "sample_data" / "case_b.parquet"))


# --------------------------------------------------------------------------- schema

def test_shipped_schema_is_the_documented_one():
    """The package's contract file is a byte copy of the documented schema."""
    if not SHARED_SCHEMA.is_file():
        pytest.skip("no shared docs beside the project")
    assert SHARED_SCHEMA.read_bytes() == (ROOT / "rcatool" / "schema" /
                                          "report.schema.json").read_bytes()


def test_extended_schema_only_adds_fields():
    base, ext = load_schema(extended=False), load_schema()
    assert set(ext["properties"]) - set(base["properties"]) == {"episodes", "undetermined"}
    for key in base["properties"]:
        assert ext["properties"][key] == base["properties"][key]
    assert {k: v for k, v in ext.items() if k != "properties"} == \
        {k: v for k, v in base.items() if k != "properties"}
    assert base.get("additionalProperties", True) is not False     # so the extension is compatible
    jsonschema.Draft202012Validator.check_schema(ext)


@pytest.mark.slow
def test_streamed_report_validates(streamed, streamed_dir):
    d, _ = streamed
    rep = d.to_report()
    jsonschema.validate(rep, load_schema())
    jsonschema.validate(rep, load_schema(extended=False))     # the documented contract alone
    assert (streamed_dir / "report.json").read_text("utf-8") == report_json(rep)
    eps = rep["episodes"]
    assert [e["valve"] for e in eps] == ["process", "utility", "process"]
    assert [e["status"] for e in eps] == ["ended", "active", "active"]
    assert eps[0]["end_at"] == "2026-03-02T09:20:00+00:00"
    assert eps[1]["change_std"] is None and eps[1]["trend"][0]["change_std"] is None
    assert len(eps[0]["trend"]) == 4 and eps[0]["trend"][-1]["at"] is not None
    assert rep["estimator"] == [] and rep["source"]["t_end_s"] == T_END


@pytest.mark.slow
def test_schema_checks_episodes_and_stays_compatible(streamed, case_b):
    schema = load_schema()
    rep = streamed[0].to_report()
    assert "episodes" not in schema["required"]
    old = {k: v for k, v in rep.items() if k != "episodes"}      # reports before episodes
    jsonschema.validate(old, schema)
    for broken in (
            {"end_s": None},                      # ended without an end
            {"status": "over"},
            {"kind": "gradual"},
            {"cause": "gremlins"},
            {"trend": [{"time_s": 1.0, "estimated_change": 2.0}]},   # missing keys
            {"estimated_change": None},
            {"confidence": 1.5}):
        bad = json.loads(json.dumps(rep))
        bad["episodes"][0].update(broken)
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate(bad, schema)
    bad = json.loads(json.dumps(rep))
    bad["episodes"][1]["end_s"] = 5.0          # active with an end
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, schema)
    for key in ("onset_s", "detection_s", "end_s", "trend", "ambiguous_with"):
        bad = json.loads(json.dumps(rep))
        del bad["episodes"][0][key]
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate(bad, schema)


# --------------------------------------------------------------------------- figures

@pytest.mark.slow
def test_streamed_figures(streamed):
    d, figs = streamed
    ids = [f.id for f in figs]
    assert ids == ["fig-timeline", "fig-episode-1-process", "fig-trend-1-process",
                   "fig-episode-2-utility", "fig-trend-3-process"]
    by_id = {f.id: f for f in figs}
    assert by_id["fig-timeline"].valve is None and by_id["fig-timeline"].episode is None
    assert by_id["fig-trend-3-process"].episode == 2
    tl = by_id["fig-timeline"].svg
    assert "time [d] since 2026-03-01T00:00:00+00:00" in tl        # days on a 3.5-day record
    for text in ("#1 pressure drop", "#2 pneumatic leak (active)", "#3 stem friction (active)",
                 "process valve fault episode", "utility valve fault episode", "e_T [K]"):
        assert text in tl, text
    win = by_id["fig-episode-1-process"].svg
    for text in ("model before the change", "model with the fitted cause", "detection",
                 "Tp [degC]", "pc1 [kPa]", "flow [L/h]",
                 "time [s] from the detection at 52000.0 s (2026-03-01T14:26:40+00:00)",
                 # the incipient onset is outside the window: said, not drawn
                 "fitted onset 2000 s before the detection, at 50000.0 s "
                 "(2026-03-01T13:53:20+00:00)"):
        assert text in win, text
    win = by_id["fig-episode-2-utility"].svg
    for text in ("fitted onset", "Tu [degC]", "pc2 [kPa]"):
        assert text in win, text
    trend = by_id["fig-trend-1-process"].svg
    assert "% of nominal" in trend and "\u0394dP [kPa]" in trend and "end" in trend
    for f in figs:
        assert f.svg.startswith("<svg") and "<metadata" not in f.svg
    assert figmod.fig_timeline(d).svg == tl                        # deterministic
    # the envelope is bounded whatever the bucket count
    assert len(tl) < 600_000


def test_time_axis_units():
    from rcatool.report.format import fmt_duration
    assert fmt_duration(90.0) == "90.0 s" and fmt_duration(7200.0) == "2 h"
    assert fmt_duration(300_000.0) == "3.47 d" and fmt_duration(None) == "n/a"
    assert figmod.time_axis(120.0) == ("s", 1.0)
    assert figmod.time_axis(7200.0) == ("min", 60.0)
    assert figmod.time_axis(86_400.0) == ("h", 3600.0)
    assert figmod.time_axis(30 * 86_400.0) == ("d", 86_400.0)


@pytest.mark.slow
def test_streamed_diagnosis_with_no_episode_or_timeline_series(streamed):
    """Nothing crashes on a streamed record that found nothing (or lost a series)."""
    from rcatool.report.writer import render_reports
    d, _ = streamed
    healthy = tuple(dataclasses.replace(v, status="healthy", detection=None, root_cause=None,
                                        candidates=()) for v in d.valves)
    tl = dataclasses.replace(d.timeline, series={k: v for k, v in d.timeline.series.items()
                                                 if k != "e_T:utility"})
    d2 = dataclasses.replace(d, valves=healthy, episodes=(), timeline=tl,
                             log=dataclasses.replace(d.log, t0=None))
    files = render_reports(d2)
    assert set(files) == {"report.json", "report.md", "report.html", "figures/fig-timeline.svg"}
    assert "time [d]</" in files["figures/fig-timeline.svg"] or \
        "time [d]" in files["figures/fig-timeline.svg"]
    assert "## Episodes" not in files["report.md"]
    assert 'id="episodes"' not in files["report.html"]
    jsonschema.validate(json.loads(files["report.json"]), load_schema())


# --------------------------------------------------------------------------- markdown / html

def _table_rows(md: str, head: str) -> list[list[str]]:
    lines = md.split(head, 1)[1].splitlines()
    rows = []
    for line in lines[2:]:
        if not line.startswith("|"):
            break
        rows.append([c.strip() for c in line.strip("|").split("|")])
    return rows


@pytest.mark.slow
def test_markdown_episodes_table(streamed, streamed_dir):
    md = (streamed_dir / "report.md").read_text("utf-8")
    assert md.index("## Verdicts") < md.index("## Episodes") < md.index("## Signals")
    rows = _table_rows(md, "| \\# | Valve | Cause | Kind | Onset | Detected | Ended | Size |")
    assert len(rows) == 3
    r1, r2, r3 = rows
    assert r1[:4] == ["1", "process", "Change of pressure drop across the valve",
                      "incipient (ramp 3600 s)"]
    assert r1[4] == "50000.0 s (2026-03-01T13:53:20+00:00)"
    assert r1[6] == "120000.0 s (2026-03-02T09:20:00+00:00)"
    assert r1[7] == "+21 kPa (+35 % of 60 kPa), \u00b1 600 Pa (1\u03c3)"
    assert r1[8] == "93 %" and r1[9] == "none"
    assert r2[3] == "abrupt" and r2[6] == "still active"
    assert r2[7] == "-150 kPa (-15 % of 1 MPa)"          # no std: no "±"
    assert r2[9] == "Spring or diaphragm fault"
    assert r3[7] == "+900 N s/m (+60 % of 1500 N s/m), \u00b1 40 N s/m (1\u03c3)"
    # per-episode detail: trend table and figures, every figure exists
    assert "### Episode 1: process valve, change of pressure drop" in md
    assert "### Episode 3: process valve, stem friction" in md
    trend = _table_rows(md, "| Estimated at | Size since nominal |")
    assert trend[0] == ["52000.0 s (2026-03-01T14:26:40+00:00)",
                        "+9 kPa (+15 % of 60 kPa), \u00b1 900 Pa (1\u03c3)"]
    refs = FIG_REF.findall(md)
    assert sorted(refs) == sorted(f"figures/{f.filename}" for f in streamed[1])
    assert all((streamed_dir / r).is_file() for r in refs)
    # the header says the record was streamed; the verdicts count the episodes
    assert "streamed" in md and "3 (2 still active at the end)" in md
    assert "2 fault episodes in the record (1 ended, 1 still active)" in md
    assert "Sampling gaps" in md and "60000.0 s to 60600.0 s" in md


@pytest.mark.slow
def test_html_episodes_section(streamed, streamed_dir):
    html = (streamed_dir / "report.html").read_text("utf-8")
    assert '<a href="#episodes">Episodes</a>' in html
    sec = html.split('<section class="panel" id="episodes">', 1)[1].split(
        '<section class="panel" id="signals">', 1)[0]
    assert '<table id="episodes-table">' in sec
    table = sec.split('<table id="episodes-table">', 1)[1].split("</table>", 1)[0]
    assert table.count('<tr class="episode ended" id="episode-1-row">') == 1
    assert table.count('<tr class="episode active"') == 2
    assert table.count('<td class="end">still active</td>') == 2
    text = re.sub(r"<[^>]+>", "", table.replace("<br>", " "))      # the cells as read
    assert "120000.0 s (2026-03-02T09:20:00+00:00)" in text
    assert "+21 kPa (+35 % of 60 kPa) \u00b1 600 Pa (1\u03c3)" in text
    assert "still active" in text and "Spring or diaphragm fault" in text
    assert "<dd>+21 kPa (+35 % of 60 kPa), \u00b1 600 Pa (1\u03c3)</dd>" in sec   # detail
    for fid in ("fig-episode-1-process", "fig-trend-1-process", "fig-episode-2-utility",
                "fig-trend-3-process"):
        assert f'<figure id="{fid}"' in sec
    signals = html.split('<section class="panel" id="signals">', 1)[1].split("</section>", 1)[0]
    assert '<figure id="fig-timeline"' in signals
    assert html.count("<svg") == len(streamed[1])
    ids = re.findall(r'\bid="([^"]+)"', html)
    assert len(ids) == len(set(ids))
    for valve in ("process", "utility"):
        assert f'<article id="verdict-{valve}" class="verdict faulty"' in html
    # thresholds: no traces, and this hand-made record has no baseline object
    assert "no threshold recorded for this valve by the streamed analysis" in html
    assert "0.0 s to 300000.0 s (3.47 d), sampled every 0.1 s" in html


@pytest.mark.slow
def test_valve_healthy_after_an_ended_episode(streamed):
    """valves[] is the latest state: a repaired valve is healthy, its history in Episodes."""
    from rcatool.report.html import render_html
    from rcatool.report.text import summary_text
    d, figs = streamed
    proc = dataclasses.replace(d.valves[0], status="healthy", detection=None, root_cause=None,
                               candidates=())
    d2 = dataclasses.replace(d, valves=(proc, d.valves[1]), episodes=d.episodes[:2])
    rep = d2.to_report()
    jsonschema.validate(rep, load_schema())
    html = render_html(d2, rep, figs[:4])
    card = html.split('<article id="verdict-process"', 1)[1].split("</article>", 1)[0]
    assert "No active fault at the end of the record" in card
    assert "the last fault episode ended at 120000.0 s (2026-03-02T09:20:00+00:00)" in card
    assert "stayed inside its thresholds" not in card
    text = summary_text(rep)
    assert "episodes: 2 in the record" in text
    assert "1. process valve, change of pressure drop across the valve (incipient): onset " \
           "50000.0 s (2026-03-01T13:53:20+00:00), ended 120000.0 s" in text


@pytest.mark.slow
def test_text_summary_of_streamed_report(streamed):
    from rcatool.report.text import summary_text
    text = summary_text(streamed[0].to_report())
    assert "PROCESS" in text and "FAULTY" in text
    assert "episodes: 3 in the record" in text and "still active" in text


@pytest.mark.slow
def test_thresholds_from_the_valve_baseline_without_traces(streamed):
    from rcatool.diagnosis.detection import FlowThresholds, ScaleThreshold
    from rcatool.report.content import valve_views
    d, _ = streamed
    base = FlowThresholds(start=0, stop=36_000, scales=(ScaleThreshold(
        window_s=30.0, window_n=300, center=0.0, sigma=1e-9, threshold=2e-8, z=4.0,
        k_tol=1.5, n_eff=40.0),), corr_time_s=2.0, floor=1e-9)
    d2 = dataclasses.replace(d, valves=(dataclasses.replace(d.valves[0], baseline=base),
                                        d.valves[1]))
    v = valve_views(d2, d2.to_report())[0]
    assert v.thresholds and v.thresholds[0]["rule"] == "running median 30 s"
    assert v.thresholds[0]["threshold"] == "0.0720 L/h"


# --------------------------------------------------------------------------- short log

@pytest.mark.slow
def test_short_log_report_validates_and_shows_its_episodes(case_b):
    from rcatool.report.html import render_html
    from rcatool.report.markdown import render_markdown
    from rcatool.report.text import summary_text
    d = case_b
    assert d.timeline is None and len(d.episodes) == 2
    rep = d.to_report()
    jsonschema.validate(rep, load_schema())
    assert [e["status"] for e in rep["episodes"]] == ["active", "active"]
    assert all(len(e["trend"]) == 1 for e in rep["episodes"])
    # each episode's zoomed window is drawn; no trend (one size estimate each)
    assert all(figmod.fig_episode_window(d, i) is not None
               and figmod.fig_episode_trend(d, i) is None for i in range(len(d.episodes)))
    md = render_markdown(d, rep, [])
    rows = _table_rows(md, "| \\# | Valve | Cause | Kind | Onset | Detected | Ended | Size |")
    assert [r[1] for r in rows] == [e.valve for e in d.episodes]
    assert all(r[6] == "still active" for r in rows)
    assert rows[0][4] == f"{d.episodes[0].onset_s:.1f} s"           # no timestamps in this log
    assert "### Episode" not in md                                 # nothing more to show
    html = render_html(d, rep, [])
    assert html.count('<tr class="episode active"') == 2
    assert '<td class="end">still active</td>' in html
    # the verdict's size and the episode's are written the same way
    v = next(v for v in rep["valves"] if v["valve"] == d.episodes[1].valve)
    size = next(r[7] for r in rows if r[1] == v["valve"])
    assert f"<dt>Fault size</dt><dd>{size}</dd>" in html
    assert "episodes:" not in summary_text(rep)                    # verdicts say it all


@pytest.mark.slow
def test_real_streamed_record_renders(tmp_path):
    """The streaming engine's own Diagnosis (short record, no episode) passes every writer."""
    stream = pytest.importorskip("rcatool.engine.api")
    from rcatool.report.writer import write_reports
    d = stream.diagnose_stream(str(ROOT / "sample_data" / "case_b.parquet"))
    assert d.timeline is not None and d.front is None and not d.traces
    jsonschema.validate(d.to_report(), load_schema())
    write_reports(d, tmp_path)
    files = {p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*") if p.is_file()}
    assert {"report.json", "report.md", "report.html", "figures/fig-timeline.svg"} <= files
    assert not any("fig-temperatures" in f or "fig-flow" in f for f in files)
    md = (tmp_path / "report.md").read_text("utf-8")
    assert all((tmp_path / r).is_file() for r in FIG_REF.findall(md))
