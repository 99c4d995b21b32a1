"""report.html in a real browser: headless Chromium, networking disabled.

The page must render offline (everything inline): the screenshot is not blank
and the DOM holds the figures and both verdicts. Skipped only when no Chromium
is installed (CI installs it: ``apt-get install chromium``).
"""

from __future__ import annotations

import re
import shutil
import subprocess

import pytest

CHROMIUM = next((p for p in (shutil.which("chromium"), shutil.which("chromium-browser"),
                             shutil.which("google-chrome")) if p), None)

pytestmark = pytest.mark.skipif(CHROMIUM is None,
                                reason="Chromium not installed (apt-get install chromium)")


def _chromium(args, profile, timeout=90):
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
           "--no-first-run", "--disable-background-networking", "--disable-component-update",
           "--disable-sync", "--disable-extensions", "--hide-scrollbars", "--mute-audio",
           f"--user-data-dir={profile}",
           # every network request goes to a dead proxy: an external resource cannot load
           "--proxy-server=127.0.0.1:9", "--proxy-bypass-list=<-loopback>", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, check=False)


@pytest.fixture(scope="module")
def html_report(tmp_path_factory):
    from rcatool.engine.api import diagnose
    from rcatool.report.writer import write_reports
    from rcatool.model.simulate import scenario_preset, simulate
    d = diagnose(simulate(scenario_preset("case-a")).log)
    out = tmp_path_factory.mktemp("browser")
    write_reports(d, out, ["html"])
    return out / "report.html"


@pytest.mark.slow
def test_report_renders_offline(html_report, tmp_path):
    from PIL import Image
    url = html_report.resolve().as_uri()
    dom = _chromium(["--dump-dom", url], tmp_path / "p1")
    assert dom.returncode == 0, dom.stderr[-2000:]
    html = dom.stdout
    for valve in ("process", "utility"):
        assert re.search(rf'<article id="verdict-{valve}" class="verdict faulty"', html)
    figs = re.findall(r'<figure id="(fig-[\w-]+)"', html)
    assert {"fig-temperatures", "fig-flow-process", "fig-residual-utility",
            "fig-rca-process", "fig-estimates-utility"} <= set(figs)
    assert html.count("<svg") >= len(figs)

    shot = tmp_path / "shot.png"
    res = _chromium([f"--screenshot={shot}", "--window-size=1280,2000", url], tmp_path / "p2")
    assert res.returncode == 0 and shot.is_file(), res.stderr[-2000:]
    img = Image.open(shot).convert("RGB")
    assert img.size == (1280, 2000)
    colours = img.getcolors(maxcolors=1 << 20)
    assert colours is not None and len(colours) > 50, "screenshot looks blank"
    white = sum(c for c, rgb in colours if min(rgb) >= 245)
    assert white < 0.9 * img.size[0] * img.size[1], "screenshot is nearly all white"
    # the red verdict banners and the dark header are painted
    px = img.load()
    reds = sum(1 for x in range(0, 1280, 4) for y in range(0, 700, 4)
               if px[x, y][0] > 150 and px[x, y][1] < 80 and px[x, y][2] < 80)
    assert reds > 20, "no red verdict styling visible"
    assert max(px[10, 10]) < 60, "header band not dark"


# =========================================================================== batch overview page

#: Injected at the end of a copy of the page (after its own script): it records what the page
#: shows, clicks the "faulty" status filter, and writes the findings into <pre id="probe">.
_PROBE = """<img id="rogue" src="http://rcatool-test.invalid/pixel.png" alt="">
<script>
(function () {
  var out = {violations: []};
  document.addEventListener("securitypolicyviolation", function (e) {
    out.violations.push(e.violatedDirective + " " + e.blockedURI);
  });
  function rows() { return Array.prototype.slice.call(document.querySelectorAll("#units tbody tr")); }
  out.first_render_ms = window.rcatoolTable.since_navigation_ms;
  out.strip_cells = document.querySelectorAll("#timeline-svg .strip rect").length;
  out.episodes = Array.prototype.map.call(document.querySelectorAll("#timeline-svg g.episode"),
    function (g) {
      return g.getAttribute("class").replace("episode ", "") + " " + g.dataset.valve + " " +
        g.dataset.cause;
    });
  out.work = Array.prototype.map.call(document.querySelectorAll("#worklist tr.work"),
    function (t) { return t.dataset.valve + " " + t.dataset.cause; });
  out.table_visible = !document.getElementById("table-js").hidden;
  out.before = rows().length;
  out.before_classes = rows().map(function (r) { return r.className; });
  out.matching_before = window.rcatoolTable.matching;
  document.querySelector('#f-status button[data-status="faulty"]').click();
  out.after = rows().length;
  out.after_classes = rows().map(function (r) { return r.className; });
  out.matching_after = window.rcatoolTable.matching;
  out.counter = document.getElementById("table-count").textContent;
  var sel = document.getElementById("f-valve");
  sel.value = "utility"; sel.dispatchEvent(new Event("change"));
  out.utility_faulty = window.rcatoolTable.matching;
  window.addEventListener("load", function () {
    var nav = performance.getEntriesByType("navigation")[0];
    out.dom_content_loaded_ms = nav.domContentLoadedEventEnd;
    out.resources = performance.getEntriesByType("resource").map(function (r) { return r.name; });
    out.rogue_loaded = document.getElementById("rogue").naturalWidth > 0;
    var pre = document.createElement("pre");
    pre.id = "probe";
    pre.textContent = JSON.stringify(out);
    document.body.appendChild(pre);
  });
})();
</script>"""


def probe_page(page, tmp_path, tag="p"):
    """Open a copy of ``page`` (beside it: same relative links) with the probe; (findings, netlog)."""
    import json
    html = page.read_text()
    i = html.rindex("</body>")
    copy = page.with_name(f"probe-{tag}.html")
    copy.write_text(html[:i] + _PROBE + html[i:])
    netlog = tmp_path / f"netlog-{tag}.json"
    res = _chromium([f"--log-net-log={netlog}", "--net-log-capture-mode=Default",
                     "--virtual-time-budget=5000", "--dump-dom", copy.resolve().as_uri()],
                    tmp_path / f"profile-{tag}")
    assert res.returncode == 0, res.stderr[-2000:]
    m = re.search(r'<pre id="probe">(.*?)</pre>', res.stdout, re.S)
    assert m, "the probe did not report: " + res.stdout[-2000:]
    import html as html_mod
    return json.loads(html_mod.unescape(m.group(1))), netlog.read_text() if netlog.exists() else ""


@pytest.fixture(scope="module")
def batch_page(tmp_path_factory):
    """An overview page of 3 simulated-month days + 240 hourly units + 1 unreadable file."""
    import datetime as dt

    from batch_synth import T0, episode, month_batch, unit
    from rcatool.report.batch_index import write_index
    out = tmp_path_factory.mktemp("batch-page")
    rows, ovs = month_batch(str(out / "plant"))
    for h in range(240):
        t0 = T0 + dt.timedelta(days=3, hours=h)
        uid = f"later{h:03d}"
        eps = []
        if h % 10 == 4:          # a pressure-drop change repaired within the hour
            eps.append(episode("process", "pressure_drop", 900.0, -1e4, end_s=2400.0, t0=t0))
        friction = h % 80 == 40  # stem friction growing, still there at the end
        if friction:
            eps.append(episode("utility", "stem_friction", 1200.0, 100.0, t0=t0))
        r, ov = unit(uid, str(out / "plant" / f"date={t0:%Y-%m-%d}" / f"h{h:03d}.parquet"), t0=t0,
                     end_s=3599.9, partitions=f"date={t0:%Y-%m-%d}",
                     faulty={"utility": ("stem_friction", 100.0)} if friction else None,
                     episodes=eps,
                     warnings=["utility valve: 1 alarm(s) not confirmed by the offline fit"])
        rows += r
        ovs[uid] = ov
    r, ov = unit("bad", str(out / "plant" / "bad.csv"), start_s=None, error_kind="input",
                 error="bad.csv: file content is a PNG image, not a CSV text file")
    rows += r
    ovs["bad"] = ov
    path = out / "index.html"
    write_index(rows, out, path, overviews=ovs, root=str(out / "plant"))
    return path


@pytest.mark.slow
def test_batch_overview_in_chromium_filters_and_stays_offline(batch_page, tmp_path):
    found, netlog = probe_page(batch_page, tmp_path)
    print(f"\nbatch overview, {found['matching_before']} units: DOMContentLoaded "
          f"{found['dom_content_loaded_ms']:.0f} ms, first table render at "
          f"{found['first_render_ms']:.0f} ms after navigation start")
    # the timeline, the work list and the table are there
    assert found["strip_cells"] >= 2 * 3
    assert {"ended process pressure_drop", "open process spring_stiffness",
            "open utility pneumatic_leak"} <= set(found["episodes"])
    assert found["work"] == ["process spring_stiffness", "utility pneumatic_leak",
                             "utility stem_friction"]
    assert found["table_visible"]
    assert found["matching_before"] == 3 + 240 + 1 and found["before"] == 100
    assert {"faulty", "healthy"} <= set(found["before_classes"])
    # a filter click changes the visible rows: only faulty units remain
    assert found["matching_after"] == 2 + 3
    assert found["after"] == 5 and set(found["after_classes"]) == {"faulty"}
    assert found["counter"].startswith("Showing 1–5 of 5 matching units")
    assert found["utility_faulty"] == 1 + 3
    # no request leaves the page: it fetches nothing, and the page's policy blocks even the
    # probe's rogue image before it reaches the network (a request a file:// page starts has
    # initiator "null" in the net log; Chromium's own background requests have none)
    assert [r for r in found["resources"] if "rcatool-test.invalid" not in r] == []
    assert not found["rogue_loaded"]
    assert any(v.startswith("img-src") and "rcatool-test.invalid" in v
               for v in found["violations"])
    assert netlog, "Chromium wrote no net log"
    assert "rcatool-test.invalid" not in netlog
    assert '"initiator":"null"' not in netlog
