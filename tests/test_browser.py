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
