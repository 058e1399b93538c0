"""The main job end to end (``fidtrack demo``, a 2 s run here; the README's command runs 5 s): every section,
every plot with units on both axes, and the HTML page checked in a real headless browser."""

from __future__ import annotations

import base64
import json
import re
import shutil
import subprocess

import numpy as np
import pytest

from fidtrack.vision.app.cli import main
from fidtrack.vision.app.reports.document import Figure, Para, Report, Section, Table, Terms

UNIT = re.compile(r"\([^)]+\)")


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """One demo run; every axes of every figure it saves is recorded (labels, whether it holds data)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure as MplFigure

    saved, orig = [], MplFigure.savefig

    def record(fig, fname, *a, **k):
        axes = []
        for ax in fig.axes:
            siblings = ax.get_shared_x_axes().get_siblings(ax)
            axes.append({"x": ax.get_xlabel(), "y": ax.get_ylabel(), "data": bool(ax.lines or ax.collections),
                         "x_shared": [s.get_xlabel() for s in siblings]})
        saved.append((str(fname), axes))
        return orig(fig, fname, *a, **k)

    d = tmp_path_factory.mktemp("demo") / "out"
    mp = pytest.MonkeyPatch()
    mp.setattr(MplFigure, "savefig", record)
    try:
        assert main(["demo", "--out", str(d), "--duration", "2", "--quiet"]) == 0
    finally:
        mp.undo()
    return d, saved


def test_demo_writes_a_complete_report(demo):
    d, _ = demo
    report = (d / "report.md").read_text()
    for section in ("## 1. Tracking", "## 2. Pose solvers", "## 3. PRA convergence curves",
                    "## 4. Render-and-detect scenes", "## 5. Frames"):
        assert section in report
    for name in ("| dukf |", "| ukf |", "| ekf |", "| lowe |", "| pra |", "| wls |", "| ci |"):
        assert name in report
    for img in re.findall(r"!\[[^]]*\]\(([^)]+)\)", report):  # every plot the report links exists
        assert (d / img).stat().st_size > 5_000, img
    assert len(re.findall(r"!\[", report)) >= 7
    assert "leader found in 61 of 61 frames" in report
    assert "RMSE after the first 0.667 s" in report  # not "1.66667 s"
    assert re.search(r"ms per frame with regions of interest and [0-9.]+ ms with the whole frame", report)
    for term in ("**e12**", "**alpha12**", "**theta12**", "**NEES**", "**gated**"):  # defined on first use
        assert term in report


def test_demo_statements_follow_the_run(demo):
    """The scene rows say "no distractor markers" where the scenes have none, and count them where they do."""
    d, _ = demo
    report = (d / "report.md").read_text()
    env = next(line for line in report.splitlines() if line.startswith("| envelope |"))
    rnd = next(line for line in report.splitlines() if line.startswith("| random |"))
    assert "no distractor markers" in env
    truth = [json.loads(x) for x in (d / "scenes" / "random" / "truth.jsonl").read_text().splitlines()]
    n_distractors = sum(m["visible"] for r in truth for m in r["markers"] if m["robot_id"] is None)
    assert n_distractors > 0 and f"of {n_distractors} visible distractors" in rnd


def test_every_plot_has_units_on_both_axes(demo):
    _, saved = demo
    assert len(saved) >= 6
    for fname, axes in saved:
        for ax in axes:
            if not ax["data"]:
                continue
            assert UNIT.search(ax["y"]), (fname, ax["y"])
            assert any(UNIT.search(x) for x in ax["x_shared"]), (fname, ax["x"])


def test_report_tiles_are_large_enough_to_read(demo):
    """The tiles are crops shown at 480x360 or more, not 320x240 thumbnails of whole frames."""
    import cv2

    d, _ = demo
    for name in ("sequence_frames.png", "scene_frames.png"):
        img = cv2.imread(str(d / name))
        assert img.shape[1] >= 2 * 480 and img.shape[0] >= 3 * 360, (name, img.shape)


def test_html_embeds_every_figure(demo):
    d, _ = demo
    page = (d / "report.html").read_text()
    md = (d / "report.md").read_text()
    figures = re.findall(r"!\[[^]]*\]\(([^)]+)\)", md)
    data = re.findall(r'src="data:image/png;base64,([^"]+)"', page)
    assert len(data) == len(figures)
    for b64, path in zip(data, figures):
        assert base64.b64decode(b64) == (d / path).read_bytes()
    assert "src=\"http" not in page and "<script" not in page  # self-contained, no network


def test_document_escapes_and_marks_inline_text(tmp_path):
    import cv2

    cv2.imwrite(str(tmp_path / "a.png"), np.full((20, 30, 3), 128, np.uint8))
    rep = Report("T <1>", "intro `x<y` and **bold**",
                 [Section("S", "lede", [Para("a & b"), Terms([("e12", "distance")]), Table(["h"], [["<td>"]]),
                                        Figure("a.png", "alt", "cap")])])
    page = rep.to_html(tmp_path)
    assert "<code>x&lt;y</code>" in page and "<strong>bold</strong>" in page and "a &amp; b" in page
    assert "<td>&lt;td&gt;</td>" in page and "<dt>e12</dt>" in page
    md = rep.to_markdown()
    assert "![alt](a.png)" in md and "| <td> |" in md and "- **e12**: distance" in md


CHECK = """<script>
window.addEventListener('load', () => {
  const W = window.innerWidth;
  const bad = [...document.images].filter(i => !(i.complete && i.naturalWidth > 0)).map(i => i.alt);
  const wide = [...document.querySelectorAll('body *')]
    .filter(e => e.getBoundingClientRect().right > W + 0.5).map(e => e.tagName + ' ' + e.className);
  const out = document.createElement('pre'); out.id = 'fidtrack-check';
  out.textContent = JSON.stringify({W, scrollW: document.documentElement.scrollWidth,
                                    images: document.images.length, bad, wide: wide.slice(0, 20)});
  document.body.appendChild(out);
});
</script>"""


def _chromium():
    for name in ("chromium", "chromium-browser", "google-chrome"):
        if shutil.which(name):
            return shutil.which(name)
    return None


@pytest.mark.skipif(_chromium() is None, reason="no Chromium on this machine (Debian: apt-get install chromium); "
                                                 "the HTML layout check needs a real browser")
def test_html_report_in_headless_chromium(demo, tmp_path):
    """At 1280 px: every image decodes, no element reaches past the window's width (no horizontal overflow).
    The check runs in a copy of the page with a script added; the report itself has no script."""
    d, _ = demo
    page = (d / "report.html").read_text().replace("</body>", CHECK + "</body>")
    probe = tmp_path / "probe.html"
    probe.write_text(page)
    out = subprocess.run([_chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                          "--no-first-run", "--disable-background-networking", "--disable-component-update",
                          "--disable-sync", f"--user-data-dir={tmp_path / 'profile'}", "--window-size=1280,1000",
                          "--virtual-time-budget=10000", "--dump-dom", probe.as_uri()],
                         capture_output=True, text=True, timeout=120)
    m = re.search(r'<pre id="fidtrack-check">(.*?)</pre>', out.stdout, re.S)
    assert m, out.stderr[-2000:]
    res = json.loads(m.group(1).replace("&quot;", '"').replace("&amp;", "&"))
    assert res["W"] == 1280
    assert res["images"] >= 7 and res["bad"] == []
    assert res["wide"] == [] and res["scrollW"] <= 1280, res
