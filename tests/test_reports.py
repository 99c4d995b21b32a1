"""Human-readable reports: report.json / report.md / report.html, figures, CLI --output.

Kept fast: one case-a and one healthy diagnosis per module, figures rendered
once per diagnosis; CLI tests reuse the cached diagnosis (and figures) by
monkeypatching, except one real end-to-end run.
"""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st

from rcatool.cli import cli
from rcatool.report import figures as figmod
from rcatool.report.figures import envelope, zoom_window
from rcatool.report.json import load_schema, report_json
from rcatool.report.writer import FORMATS, parse_formats, write_reports

ESC = "\x1b["
FIG_REF = re.compile(r"!\[[^\]]*\]\(([^)\s]+)\)")


# --------------------------------------------------------------------------- fixtures

def _diagnosed(tmp_path_factory, preset, name, **over):
    from rcatool.engine.api import diagnose
    from rcatool.model.simulate import scenario_preset, simulate, write_simulation
    sim = simulate(scenario_preset(preset, **over))
    path = tmp_path_factory.mktemp(name) / f"{name}.parquet"
    write_simulation(sim, path, timestamps="datetime")
    return path, diagnose(str(path))


@pytest.fixture(scope="module")
def case_a_run(tmp_path_factory):
    """(log path, diagnosis, figures) of the paper's case (a), timestamps in the log."""
    path, d = _diagnosed(tmp_path_factory, "case-a", "case_a")
    return path, d, figmod.make_figures(d)


@pytest.fixture(scope="module")
def healthy_run(tmp_path_factory):
    path, d = _diagnosed(tmp_path_factory, "healthy", "healthy", duration=120.0)
    return path, d, figmod.make_figures(d)


def _write(run, out, formats=FORMATS, monkeypatch=None):
    """write_reports with the cached figures (rendering them is what is slow)."""
    _, d, figs = run
    mp = pytest.MonkeyPatch()
    try:
        mp.setattr(figmod, "make_figures", lambda _d: figs)
        return write_reports(d, out, formats)
    finally:
        mp.undo()


@pytest.fixture(scope="module")
def case_a_dir(case_a_run, tmp_path_factory):
    out = tmp_path_factory.mktemp("reports_a")
    _write(case_a_run, out)
    return out


@pytest.fixture(scope="module")
def healthy_dir(healthy_run, tmp_path_factory):
    out = tmp_path_factory.mktemp("reports_h")
    _write(healthy_run, out)
    return out


def _files(out: Path) -> set[str]:
    return {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()}


def _use_cached(monkeypatch, run):
    """Make the CLI's diagnose return the cached diagnosis and figures."""
    _, d, figs = run
    monkeypatch.setattr("rcatool.engine.api.diagnose", lambda *a, **k: d)
    monkeypatch.setattr(figmod, "make_figures", lambda _d: figs)


# --------------------------------------------------------------------------- content

@pytest.mark.slow
def test_case_a_reports_are_complete(case_a_run, case_a_dir):
    _, d, figs = case_a_run
    files = _files(case_a_dir)
    assert {"report.json", "report.md", "report.html"} <= files
    fig_ids = {f.id for f in figs}
    assert {"fig-temperatures", "fig-flow-process", "fig-residual-process", "fig-rca-process",
            "fig-estimates-process", "fig-flow-utility", "fig-residual-utility",
            "fig-rca-utility", "fig-estimates-utility", "fig-episode-1-utility",
            "fig-episode-2-process"} == fig_ids
    assert {f"figures/{i}.svg" for i in fig_ids} <= files

    html = (case_a_dir / "report.html").read_text("utf-8")
    for valve in ("process", "utility"):
        assert re.search(rf'<article id="verdict-{valve}" class="verdict faulty"', html)
    for i in fig_ids:
        assert f'<figure id="{i}"' in html
    assert html.count("<svg") == len(fig_ids)
    # root causes in plain words, sizes in engineering units, times with timestamps
    assert "Change of pressure drop across the valve" in html
    assert "Spring or diaphragm fault" in html
    assert "+50 kPa (+83 % of 60 kPa)" in html
    assert "+1000 N/m (+16 % of 6089 N/m)" in html
    assert "2026-03-01T00:01:20" in html and "2026-03-01T00:01:00" in html
    assert "Confidence" in html and "Recommended action" in html
    from rcatool.model.faults import CAUSES
    assert CAUSES["pressure_drop"].action in html
    # reproducibility block
    rep = d.to_report()
    assert 'id="reproducibility"' in html
    for text in (rep["source"]["sha256"], rep["plant"]["config_sha256"], rep["tool_version"],
                 str(case_a_run[0]), "false_alarm_rate_per_h", "[process]"):
        assert text in html, text
    # element ids are unique across the inlined SVGs
    ids = re.findall(r'\bid="([^"]+)"', html)
    assert len(ids) == len(set(ids))


@pytest.mark.slow
def test_report_json_is_the_json_report_and_validates(case_a_run, case_a_dir, healthy_dir):
    import jsonschema
    _, d, _ = case_a_run
    text = (case_a_dir / "report.json").read_text("utf-8")
    assert text == report_json(d.to_report())
    for out in (case_a_dir, healthy_dir):
        jsonschema.validate(json.loads((out / "report.json").read_text("utf-8")), load_schema())


def test_markdown_has_the_same_content_and_existing_figures(case_a_run, case_a_dir):
    md = (case_a_dir / "report.md").read_text("utf-8")
    refs = FIG_REF.findall(md)
    assert len(refs) == len(case_a_run[2])
    for ref in refs:
        assert not ref.startswith(("/", "http")), ref
        assert (case_a_dir / ref).is_file(), ref
    for text in ("FAULTY", "+50 kPa (+83 % of 60 kPa)", "Recommended action",
                 "## Reproducibility", "```toml", case_a_run[1].plant.config_sha256):
        assert text in md, text


@pytest.mark.slow
def test_healthy_report(healthy_run, healthy_dir):
    files = _files(healthy_dir)
    assert {"report.json", "report.md", "report.html"} <= files
    assert not any("rca" in f or "estimates" in f for f in files)
    html = (healthy_dir / "report.html").read_text("utf-8")
    for valve in ("process", "utility"):
        assert f'<article id="verdict-{valve}" class="verdict healthy"' in html
    assert "No fault detected" in html
    assert '<figure id="fig-temperatures"' in html
    md = (healthy_dir / "report.md").read_text("utf-8")
    assert md.count("HEALTHY") >= 2
    assert all((healthy_dir / r).is_file() for r in FIG_REF.findall(md))


@pytest.mark.parametrize("which", ["case_a_dir", pytest.param("healthy_dir", marks=pytest.mark.slow)])
def test_html_has_no_external_references(which, request):
    html = (request.getfixturevalue(which) / "report.html").read_text("utf-8")
    assert not re.search(r'\b(?:src|href)\s*=\s*["\']?\s*(?:https?:)?//', html, re.I)
    assert not re.search(r"<script[^>]*\bsrc", html, re.I)
    assert not re.search(r"<link\b", html, re.I)
    assert "@import" not in html
    assert not re.search(r"url\(\s*['\"]?\s*(?:https?:)?//", html, re.I)
    assert not re.search(r'xlink:href="(?!#)', html)   # SVG references stay in the page
    assert "<script" not in html


def test_text_from_the_data_is_escaped(case_a_run):
    from rcatool.report.html import render_html
    from rcatool.report.markdown import render_markdown
    _, d, figs = case_a_run
    evil = '<script>alert("x")</script> & <b>bold</b>'
    d2 = dataclasses.replace(d, warnings=tuple(d.warnings) + (evil,))
    html = render_html(d2, d2.to_report(), figs)
    assert "<script" not in html and "<b>bold" not in html
    assert "&lt;script&gt;alert(&quot;x&quot;)&lt;/script&gt; &amp; &lt;b&gt;" in html
    md = render_markdown(d2, d2.to_report(), figs)
    assert "<script>" not in md and r"\<script\>" in md


def test_figures_are_deterministic_svg(case_a_run):
    _, d, figs = case_a_run
    again = figmod.fig_flow(d, "process")
    first = next(f for f in figs if f.id == "fig-flow-process")
    assert again.svg == first.svg
    assert again.svg.startswith("<svg") and "<?xml" not in again.svg
    assert "<metadata" not in again.svg and "http://purl" not in again.svg
    # zoomed panel next to the full record
    assert "around the fault" in again.svg and "whole record" in again.svg


# --------------------------------------------------------------------------- helpers

def _buckets(n, nb):
    w = -(-n // nb)
    return [(a, min(a + w, n)) for a in range(0, n, w)]


def test_envelope_keeps_min_and_max_of_every_bucket():
    rng = np.random.default_rng(1)
    n, nb = 100_003, 500
    t = np.arange(n) * 0.1
    y = rng.normal(size=n)
    spikes = rng.choice(n, 20, replace=False)
    y[spikes] = rng.choice([-50.0, 50.0], 20)
    te, ye = envelope(t, y, nb)
    assert te.size <= 2 * nb and te.size == ye.size
    assert np.all(np.diff(te) >= 0)
    for a, b in _buckets(n, nb):
        inside = (te >= t[a]) & (te <= t[b - 1])
        assert ye[inside].min() == y[a:b].min()
        assert ye[inside].max() == y[a:b].max()
    assert set(np.round(y[spikes], 6)) <= set(np.round(ye, 6))
    # short records are returned unchanged
    te, ye = envelope(t[:800], y[:800], nb)
    assert np.array_equal(te, t[:800]) and np.array_equal(ye, y[:800])


def test_envelope_gaps_stay_gaps():
    t = np.arange(1000.0)
    y = np.sin(t)
    y[300:420] = np.nan
    te, ye = envelope(t, y, 50)   # buckets of 20: 300-419 all NaN
    assert np.isnan(ye[(te >= 300) & (te < 420)]).all()
    assert np.isfinite(ye[te < 300]).all()


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-1e6, 1e6), min_size=1, max_size=400), st.integers(1, 60))
def test_envelope_property(values, nb):
    y = np.array(values)
    t = np.arange(y.size, dtype=float)
    te, ye = envelope(t, y, nb)
    assert te.size <= max(2 * nb, y.size)
    assert ye.min() == y.min() and ye.max() == y.max()
    if y.size > 2 * nb:
        for a, b in _buckets(y.size, nb):
            inside = (te >= a) & (te <= b - 1)
            assert ye[inside].min() == y[a:b].min() and ye[inside].max() == y[a:b].max()


def test_zoom_window():
    assert zoom_window(80.0, 80.2, 120.0) == (70.0, 110.2)
    assert zoom_window(None, 5.0, 20.0) == (0.0, 20.0)
    assert zoom_window(None, None, 20.0) is None


def test_parse_formats():
    assert parse_formats(None) == FORMATS and parse_formats(()) == FORMATS
    assert parse_formats(["html,json"]) == ("json", "html")
    assert parse_formats(["md", "json"]) == ("json", "md")
    with pytest.raises(ValueError, match="pdf"):
        parse_formats(["pdf"])


# --------------------------------------------------------------------------- CLI

def test_cli_output_end_to_end_json_matches(case_a_run, tmp_path):
    """One real run: --json and --output together; report.json is exactly the --json output."""
    log = case_a_run[0]
    out = tmp_path / "out"
    res = CliRunner().invoke(cli, ["diagnose", str(log), "--json", "--output", str(out),
                                   "--format", "json"])
    assert res.exit_code == 0, (res.output, res.exception)
    assert res.stdout == (out / "report.json").read_text("utf-8")
    assert _files(out) == {"report.json"}
    assert "wrote" in res.stderr


def test_cli_output_writes_all_and_prints_summary(case_a_run, tmp_path, monkeypatch):
    _use_cached(monkeypatch, case_a_run)
    out = tmp_path / "deep" / "out"
    res = CliRunner().invoke(cli, ["diagnose", str(case_a_run[0]), "--output", str(out)])
    assert res.exit_code == 0, (res.output, res.exception)
    files = _files(out)
    assert {"report.json", "report.md", "report.html"} <= files
    assert sum(f.startswith("figures/") for f in files) == len(case_a_run[2])
    assert "PROCESS" in res.stdout and "FAULTY" in res.stdout   # terminal summary still printed
    assert ESC not in res.output                                 # not a TTY: no colour
    assert not [f for f in files if ".tmp" in f or f.startswith(".")]


def test_cli_format_subsets(case_a_run, tmp_path, monkeypatch):
    _use_cached(monkeypatch, case_a_run)
    log = str(case_a_run[0])
    r = CliRunner()
    res = r.invoke(cli, ["diagnose", log, "--output", str(tmp_path / "md"), "--format", "md"])
    assert res.exit_code == 0, res.output
    files = _files(tmp_path / "md")
    assert "report.md" in files and not {"report.json", "report.html"} & files
    assert files - {"report.md"} == {f"figures/{f.id}.svg" for f in case_a_run[2]}
    res = r.invoke(cli, ["diagnose", log, "-o", str(tmp_path / "jh"), "--format", "json",
                         "--format", "html"])
    assert res.exit_code == 0, res.output
    assert _files(tmp_path / "jh") == {"report.json", "report.html"}   # html inlines figures


@pytest.mark.parametrize("args", [["--format", "pdf", "--output", "X"], ["--format", "md"]])
def test_cli_bad_format_exit_2(case_a_run, tmp_path, monkeypatch, args):
    _use_cached(monkeypatch, case_a_run)
    args = [a if a != "X" else str(tmp_path / "x") for a in args]
    res = CliRunner().invoke(cli, ["diagnose", str(case_a_run[0]), *args])
    assert res.exit_code == 2
    assert "--format" in res.output
    assert not (tmp_path / "x").exists()


@pytest.mark.slow
@pytest.mark.parametrize("existing", [False, True])
def test_cli_failed_figure_leaves_nothing(case_a_run, tmp_path, monkeypatch, existing):
    _, d, _ = case_a_run
    monkeypatch.setattr("rcatool.engine.api.diagnose", lambda *a, **k: d)

    def boom(*a, **k):
        raise RuntimeError("figure backend exploded")
    monkeypatch.setattr(figmod, "fig_rca", boom)
    out = tmp_path / "out"
    if existing:
        out.mkdir()
    res = CliRunner().invoke(cli, ["diagnose", str(case_a_run[0]), "--output", str(out)])
    assert res.exit_code == 4
    assert "could not write the reports" in res.stderr and "exploded" in res.stderr
    assert "Traceback" not in res.output
    left = [p for p in out.rglob("*")] if out.exists() else []
    assert left == []


def test_failed_write_rolls_back(case_a_run, tmp_path, monkeypatch):
    """A write failing half-way removes what this run created; no temp file remains."""
    import rcatool.report.writer as writer
    real = writer.atomic_write_text

    def flaky(path, text):
        if Path(path).name == "report.html":
            raise OSError(28, "No space left on device")
        real(path, text)
    monkeypatch.setattr(writer, "atomic_write_text", flaky)
    out = tmp_path / "out"
    out.mkdir()
    (out / "report.json").write_text("old", "utf-8")   # a previous run's file is kept
    with pytest.raises(OSError):
        _write(case_a_run, out)
    assert _files(out) == {"report.json"}
    assert (out / "report.json").read_text("utf-8") == "old"


def test_cli_unwritable_output_exit_2(case_a_run, tmp_path, monkeypatch):
    _use_cached(monkeypatch, case_a_run)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    res = CliRunner().invoke(cli, ["diagnose", str(case_a_run[0]), "--output",
                                   str(blocker / "sub"), "--format", "json"])
    assert res.exit_code == 2, res.output
    assert "could not write the reports" in res.stderr


# --------------------------------------------------------------------------- colour

def test_summary_colour_only_on_a_tty_and_never_with_no_color(case_a_run, monkeypatch):
    from rcatool.report.text import summary_text, use_colour

    class Tty:
        def isatty(self):
            return True

    class Pipe:
        def isatty(self):
            return False

    monkeypatch.delenv("NO_COLOR", raising=False)
    assert use_colour(Tty()) and not use_colour(Pipe())
    monkeypatch.setenv("NO_COLOR", "1")
    assert not use_colour(Tty())
    monkeypatch.setenv("NO_COLOR", "")
    assert use_colour(Tty())          # no-color.org: only a non-empty value disables
    rep = case_a_run[1].to_report()
    assert ESC in summary_text(rep, colour=True)
    assert ESC not in summary_text(rep, colour=False)


@pytest.mark.parametrize("no_color", [None, "1"])
def test_cli_summary_honours_no_color_on_a_tty(case_a_run, monkeypatch, no_color):
    """The CLI colours through use_colour: on a (pretend) TTY only without NO_COLOR."""
    _use_cached(monkeypatch, case_a_run)
    import rcatool.report.text as text
    real = text.use_colour

    class Tty:
        def isatty(self):
            return True
    monkeypatch.setattr(text, "use_colour", lambda stream: real(Tty()))
    if no_color is None:
        monkeypatch.delenv("NO_COLOR", raising=False)
    else:
        monkeypatch.setenv("NO_COLOR", no_color)
    res = CliRunner().invoke(cli, ["diagnose", str(case_a_run[0])], color=True)
    assert res.exit_code == 0 and "FAULTY" in res.stdout
    assert (ESC in res.stdout) == (no_color is None)


# --------------------------------------------------------------------------- other verdicts

def test_undetermined_and_non_flow_detection_render(case_a_run):
    """Amber verdict with its notes; a temperature-residual detection shows kelvin, not L/h."""
    from rcatool.report.html import render_html
    from rcatool.report.markdown import render_markdown
    _, d, figs = case_a_run
    proc, util = d.valves
    und = dataclasses.replace(proc, status="undetermined", detection=None, root_cause=None,
                              candidates=(), notes=("segment too short for pressure_drop",))
    det = dataclasses.replace(util.detection, rule="output_error", unit="K", threshold=0.12,
                              peak_residual=0.32)
    rc = dataclasses.replace(util.root_cause, ambiguous_with=("pneumatic_leak",),
                             commands_moved=False)
    d2 = dataclasses.replace(d, valves=(und, dataclasses.replace(util, detection=det,
                                                                 root_cause=rc)))
    rep = d2.to_report()
    html = render_html(d2, rep, figs)
    assert '<article id="verdict-process" class="verdict undetermined"' in html
    assert "The data cannot decide" in html
    assert "segment too short for change of pressure drop across the valve" in html
    assert "residual peak 0.32 K vs threshold 0.12 K" in html
    assert 'class="callout ambiguity"' in html and "step test" in html
    assert "pneumatic_leak" not in html.split('id="reproducibility"')[0]  # ids in plain words
    md = render_markdown(d2, rep, figs)
    assert "UNDETERMINED" in md and "**Ambiguity.**" in md
