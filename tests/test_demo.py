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
        fig.canvas.draw()  # the offset texts are set when the ticks are drawn
        for ax in fig.axes:
            siblings = ax.get_shared_x_axes().get_siblings(ax)
            axes.append({"x": ax.get_xlabel(), "y": ax.get_ylabel(), "data": bool(ax.lines or ax.collections),
                         "x_shared": [s.get_xlabel() for s in siblings], "x_scale": ax.get_xscale(),
                         "y_scale": ax.get_yscale(), "x_offset": ax.xaxis.get_offset_text().get_text(),
                         "y_offset": ax.yaxis.get_offset_text().get_text(),
                         "x_shared_scale": [s.get_xscale() for s in siblings if s.get_xlabel()]})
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
    # where a frame's time goes, per stage, in both modes (the medians of StageStats)
    for mode in ("with regions of interest", "with the whole frame"):
        assert re.search(mode + r": per frame \(median ms\): detect [0-9.]+, refine [0-9.]+, group [0-9.]+, "
                         r"pose [0-9.]+; the loop [0-9.]+ ms", report), mode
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


def test_no_axis_has_an_offset_text_and_every_label_says_its_scale(demo):
    """No "+1e3" (or "1e-5") beside any axis of any figure the report writes: the tick labels are the values;
    an axis label says "log scale" exactly where the axis is logarithmic (the PRA panel's linear iteration
    axis said "log scale")."""
    _, saved = demo
    for fname, axes in saved:
        for ax in axes:
            assert ax["x_offset"] == "" and ax["y_offset"] == "", (fname, ax)
            for which in ("x", "y"):
                label = ax[which]
                if label:
                    assert ("log scale" in label) == (ax[f"{which}_scale"] == "log"), (fname, which, label)


def _tables(md: str):
    """Each Markdown table of the report as (header, rows), with the text around it."""
    out, lines = [], md.splitlines()
    k = 0
    while k < len(lines):
        if lines[k].startswith("|") and k + 1 < len(lines) and lines[k + 1].startswith("|---"):
            header = [c.strip() for c in lines[k].strip("|").split("|")]
            j = k + 2
            rows = []
            while j < len(lines) and lines[j].startswith("|"):
                rows.append([c.strip() for c in lines[j].strip("|").split("|")])
                j += 1
            out.append((header, rows, "\n".join(lines[j:j + 4])))
            k = j
        else:
            k += 1
    return out


def test_every_table_with_coinciding_rows_says_why(demo):
    """Two rows equal in every column but the name and the timings (ukf and ekf, ci and lowe) get a sentence
    right after the table, naming both rows and giving the reason."""
    d, _ = demo
    found = 0
    for header, rows, after in _tables((d / "report.md").read_text()):
        keep = [k for k, h in enumerate(header) if k and "ms" not in h]
        for i, a in enumerate(rows):
            for b in rows[i + 1:]:
                if all(a[k] == b[k] for k in keep):
                    found += 1
                    sentence = f"Rows {a[0]} and {b[0]} coincide in every error column to the digits shown: "
                    assert sentence in after, (a[0], b[0], after[:300])
                    assert len(after.split(sentence, 1)[1].split(".")[0]) > 40  # a reason, not just the fact
    print("coinciding row pairs:", found)


def test_the_pra_cap_and_the_trials_that_did_not_converge_are_stated(demo):
    """Wherever the report gives PRA's iterations, it gives the cap (2000 in the demo) and how many trials
    stopped there, counted here from trials.csv; the overall figures are called medians of per-case medians."""
    import csv

    d, _ = demo
    report = (d / "report.md").read_text()
    para = next(p for p in report.split("\n\n") if "pra/cold" in p)
    assert "PRA's iteration cap in this demo is 2000" in para
    assert "the median over the cases (distance bin x noise level) of each case's median over its trials" in para
    rows = [r for r in csv.DictReader(open(d / "pra_curves" / "trials.csv")) if r["solver"] == "pra"]
    bad = [r for r in rows if r["converged"] != "True"]
    if bad:
        assert f"PRA did not converge in {len(bad)} of {len(rows)} trials" in para
        assert all(int(r["iterations"]) == 2000 for r in bad)  # they stopped at the cap
        assert f"all from {min(float(r['distance']) for r in bad):.2f} m out" in para
        assert "needs at least" in para or "not borne out" in para
    else:
        assert f"PRA converged in all {len(rows)} trials" in para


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


FIRST_SCREEN = """<script>
window.addEventListener('load', () => {
  const el = [...document.querySelectorAll('body *')].find(e => e.children.length === 0 &&
                                                           e.textContent.startsWith('Run time:'));
  const h1 = document.querySelector('h1').getBoundingClientRect();
  const r = el ? el.getBoundingClientRect() : null;
  const out = document.createElement('pre'); out.id = 'fidtrack-first';
  out.textContent = JSON.stringify({text: el ? el.textContent : null, top: r && r.top, bottom: r && r.bottom,
                                    h1_bottom: h1.bottom,
                                    line: el ? parseFloat(getComputedStyle(el.parentElement).lineHeight) : null,
                                    H: window.innerHeight});
  document.body.appendChild(out);
});
</script>"""


@pytest.mark.skipif(_chromium() is None, reason="no Chromium on this machine (Debian: apt-get install chromium)")
def test_the_run_time_is_in_the_first_lines_of_the_first_screen(demo, tmp_path):
    """The README's promise: the report's first lines give the run's time. At 1280 x 900 in headless Chromium,
    "Run time: N s" (N as in report.md) is on the first screen, in the first line under the title; the
    screenshot of that first screen is written and is 1280 px wide."""
    d, _ = demo
    md = (d / "report.md").read_text()
    m = re.search(r"\*\*Run time: (\d+) s\*\*", md.split("\n## ")[0])
    assert m, md[:400]
    base = [_chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
            "--disable-component-update", "--disable-sync", "--no-first-run", "--window-size=1280,900",
            "--virtual-time-budget=10000"]
    shot = tmp_path / "first_screen.png"
    p = subprocess.run(base + [f"--user-data-dir={tmp_path / 'p1'}", f"--screenshot={shot}",
                               (d / "report.html").as_uri()], capture_output=True, text=True, timeout=120)
    import cv2

    img = cv2.imread(str(shot))
    assert img is not None and img.shape[1] == 1280, p.stderr[-1000:]
    probe = tmp_path / "probe.html"
    probe.write_text((d / "report.html").read_text().replace("</body>", FIRST_SCREEN + "</body>"))
    out = subprocess.run(base + [f"--user-data-dir={tmp_path / 'p2'}", "--dump-dom", probe.as_uri()],
                         capture_output=True, text=True, timeout=120)
    r = re.search(r'<pre id="fidtrack-first">(.*?)</pre>', out.stdout, re.S)
    assert r, out.stderr[-2000:]
    res = json.loads(r.group(1).replace("&quot;", '"').replace("&amp;", "&"))
    assert res["text"] == f"Run time: {m.group(1)} s"
    assert res["bottom"] <= res["H"]  # on the first screen
    assert res["top"] - res["h1_bottom"] < 2 * res["line"] + 30, res  # the first line under the title
