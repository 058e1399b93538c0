"""The figure pages against the bench results they are rendered from (``bench/report.py``,
``bench/record.py``): a page edited by hand fails, results older than a change to a source they measure
fail (naming them and the command that refreshes them), and the quick rerun's comparison fails on a
moved figure. The planted edits are made in temporary copies, never in the repository."""

import importlib.util
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _load(name):
    spec = importlib.util.spec_from_file_location(f"bench_{name}", ROOT / "bench" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


report = _load("report")
record = _load("record")


def test_every_page_matches_its_rendering():
    diffs = report.page_diffs(ROOT)
    assert not diffs, "\n".join(diffs)


def test_no_results_older_than_the_sources_they_measure():
    s = report.stale(ROOT)
    assert not s, "stale bench results:\n" + "\n".join(
        f"  bench/results/{n}.json: {', '.join(files[:5])} changed; refresh: {cmd}" for n, files, cmd in s) + (
        "\n(all of them: python bench/report.py --rerun stale)")


def test_every_results_file_is_quoted_and_well_formed():
    results = report.load_results()
    assert results, "no bench results"
    text = "".join((ROOT / p).read_text() for p in report.PAGES)
    for name, doc in results.items():
        assert doc["bench"] == name and doc["command"].startswith("python bench/"), name
        assert doc["sources"] and all((ROOT / f).is_file() for f in doc["sources"]), name
        assert f"{name}:" in text, f"bench/results/{name}.json is quoted on no page"
        for key, f in doc["figures"].items():
            assert f["kind"] in record.KINDS, (name, key)
            if "target" in f:  # the verdict is the one computed from the value
                assert f["verdict"] == record.verdict(f["value"], f["target"], f["op"]), (name, key)


def _copy(tmp_path):
    """The pages, bench/ and the measured sources in a temporary root."""
    for d in ("bench", "docs"):
        shutil.copytree(ROOT / d, tmp_path / d, ignore=shutil.ignore_patterns("__pycache__"))
    for doc in report.load_results().values():
        for f in doc["sources"]:
            (tmp_path / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy(ROOT / f, tmp_path / f)
    return tmp_path


def test_a_hand_edited_figure_fails_the_page_check(tmp_path):
    root = _copy(tmp_path)
    page = root / "docs" / "benchmarks.md"
    text = page.read_text()
    i = text.index("<!--=bench_faults:synthetic_ekf-->")
    j = text.index("<!--/-->", i)
    page.write_text(text[:i] + "<!--=bench_faults:synthetic_ekf-->17" + text[j:])
    diffs = report.page_diffs(root)
    assert len(diffs) == 1 and diffs[0].startswith("docs/benchmarks.md:") and "17" in diffs[0]
    # and the command fails the same way, exit 1, the page named
    p = subprocess.run([sys.executable, str(ROOT / "bench" / "report.py"), "--diff", "--root", str(root)],
                       capture_output=True, text=True)
    assert p.returncode == 1 and "docs/benchmarks.md" in p.stdout
    # rendering puts the recorded figure back
    assert report.main(["--root", str(root)]) == 0 and report.page_diffs(root) == []


def test_a_changed_measured_source_makes_its_results_stale(tmp_path):
    root = _copy(tmp_path)
    # the copy's bench_faults results made fresh (the repository's may be stale right now), then the plant
    path = root / "bench" / "results" / "bench_faults.json"
    doc = json.loads(path.read_text())
    doc["sources"] = {f: record.sha256(root / f) for f in doc["sources"]}
    path.write_text(json.dumps(doc))
    assert "bench_faults" not in {n for n, _, _ in report.stale(root)}
    src = root / "vision" / "track" / "filters" / "ekf.py"
    assert "vision/track/filters/ekf.py" in doc["sources"]
    src.write_text(src.read_text() + "\n# a planted edit\n")
    s = report.stale(root)
    names = {n for n, _, _ in s}
    assert "bench_faults" in names
    n, files, cmd = next(x for x in s if x[0] == "bench_faults")
    assert files == ["vision/track/filters/ekf.py"] and cmd == "python bench/bench_faults.py"
    p = subprocess.run([sys.executable, str(ROOT / "bench" / "report.py"), "--stale", "--root", str(root)],
                       capture_output=True, text=True)
    assert p.returncode == 1 and "bench_faults: stale (vision/track/filters/ekf.py changed); refresh: python " \
        "bench/bench_faults.py" in p.stdout
    # a source no bench imports changes nothing
    other = root / "bench" / "report.py"
    other.write_text(other.read_text() + "\n# another\n")
    assert {x[0] for x in report.stale(root)} == names


def test_the_comparison_fails_on_a_moved_deterministic_figure_and_a_ratio_beyond_its_noise():
    old = {"figures": {"n": {"value": 0, "text": "0", "label": "failures", "kind": "exact"},
                       "r": {"value": 1.27, "text": "1.27", "label": "ratio", "kind": "ratio", "noise": 0.25},
                       "t": {"value": 0.33, "text": "0.33", "label": "ms", "kind": "timing"}},
           "tables": {}}
    same = json.loads(json.dumps(old))
    same["figures"]["r"]["value"] = 1.27 * 1.2  # within its 25 %
    same["figures"]["t"]["value"] = 3.3  # an absolute timing: load, not compared
    assert report.compare(old, same) == []
    moved = json.loads(json.dumps(same))
    moved["figures"]["n"].update(value=2, text="2")
    moved["figures"]["r"]["value"] = 1.27 * 1.3
    out = report.compare(old, moved)
    assert len(out) == 2 and out[0].startswith("n (failures): 0 -> 2") and "beyond its noise 25 %" in out[1]


def test_check_quick_reruns_and_fails_on_a_planted_change(tmp_path):
    """The real rerun of one bench (bench_faults at a small size) against its results file: the
    true file passes (exit 0); with one deterministic figure planted, exit 1 and the figure named; the
    results file is left as it was."""
    import os

    root = _copy(tmp_path)
    res = root / "bench" / "results"
    shutil.rmtree(res)
    cmd = [sys.executable, "bench/bench_faults.py", "--poses", "50", "--hostile", "5"]
    subprocess.run(cmd, cwd=root, env={**os.environ, "FIDTRACK_BENCH_RESULTS": str(res)}, check=True,
                   capture_output=True)
    path = res / "bench_faults.json"
    doc = json.loads(path.read_text())
    assert doc["command"] == "python bench/bench_faults.py --poses 50 --hostile 5"
    # "quick" is a recorded runtime under a minute (this small run is, on a machine that is not saturated)
    assert report.select(["quick"], {"a": {**doc, "runtime_s": 59.0}, "b": {**doc, "runtime_s": 61.0}}) == ["a"]
    # --jobs 2 as CI runs it (bench_faults' figures are deterministic: it goes through the pool)
    check = [sys.executable, str(root / "bench" / "report.py"), "--check", "bench_faults", "--jobs", "2",
             "--root", str(root)]
    p = subprocess.run(check, capture_output=True, text=True)
    assert p.returncode == 0 and "bench_faults: same" in p.stdout, p.stdout + p.stderr
    doc["figures"]["synthetic_ekf"].update(value=17, text="17")
    path.write_text(json.dumps(doc))
    p = subprocess.run(check, capture_output=True, text=True)
    assert p.returncode == 1 and "bench_faults: MOVED" in p.stdout and "synthetic_ekf" in p.stdout, p.stdout
    assert json.loads(path.read_text())["figures"]["synthetic_ekf"]["value"] == 17  # left as it was


@pytest.mark.parametrize("page", report.PAGES)
def test_verdicts_on_the_pages_come_from_results(page):
    """Every "met" / "missed" / "not met" on a figure page is inside a marker that renders it (the pending pages
    too: they are written with their markers, waiting only for results)."""
    import re

    text = report.INLINE.sub("", report.BLOCK.sub("", (ROOT / page).read_text()))
    hits = [ln for ln in text.splitlines() if re.search(r"\b(met|missed|MET)\b", ln)]
    assert not hits, f"{page}: a verdict not from a results file:\n" + "\n".join(hits[:5])


def test_a_reference_no_results_file_holds_is_refused():
    with pytest.raises(report.ReportError, match="no results file bench/results/nope.json"):
        report.render("x <!--=nope:a-->1<!--/--> y", {}, "p.md")
    with pytest.raises(report.ReportError, match="records no figure 'b'"):
        report.render("<!--=r:b-->1<!--/-->", {"r": {"figures": {}, "tables": {}}}, "p.md")


def test_a_pending_page_waits_for_its_results_and_no_other_page_does(tmp_path, monkeypatch):
    """A page of PENDING that quotes results not recorded yet is named as pending and is no diff; once its
    results exist it is compared like any other; a page not in PENDING that quotes them is refused."""
    (tmp_path / "docs").mkdir()
    (tmp_path / "bench" / "results").mkdir(parents=True)
    (tmp_path / "docs" / "a.md").write_text("<!--=later:k-->x<!--/-->\n")
    monkeypatch.setattr(report, "PAGES", ("docs/a.md",))
    monkeypatch.setattr(report, "PENDING", {"docs/a.md": "waits for later"})
    assert report.page_diffs(tmp_path) == []
    assert report.pending_pages(tmp_path) == ["docs/a.md: pending, not rendered: waits for later"]
    later = {"later": {"figures": {"k": {"text": "7"}}, "tables": {}}}
    assert len(report.page_diffs(tmp_path, later)) == 1 and report.pending_pages(tmp_path, later) == []
    monkeypatch.setattr(report, "PENDING", {})
    with pytest.raises(report.ReportError, match="no results file bench/results/later.json"):
        report.page_diffs(tmp_path)


@pytest.mark.parametrize("value, verdict", [(2.40, "missed"), (2.41, "met"), (3.0, "met"), (3.65, "met"),
                                            (3.66, "missed"), (float("nan"), "missed")])
def test_a_band_target_is_met_inside_it_only_and_rendered_as_lo_hi(value, verdict):
    """A NEES against its 95 % band (op "in"): met on and inside both ends, missed on either side (a one-sided
    test would call 2.02 against 2.41-3.65 met); the page shows the band as lo-hi."""
    res = record.Results(str(ROOT / "bench" / "bench_faults.py"))
    f = res.figure("nees", value, "mean NEES", fmt="{:.2f}", target=(2.41, 3.65), op="in")
    assert f["verdict"] == verdict and f["target"] == [2.41, 3.65]
    doc = {"n": {"figures": {"nees": f}, "tables": {}}}
    assert report.render("<!--=n:nees.target-->x<!--/-->", doc) == "<!--=n:nees.target-->2.41-3.65<!--/-->"
    with pytest.raises(ValueError, match="band"):
        res.figure("one_sided", value, "x", target=3.65, op="in")
    with pytest.raises(ValueError, match="band"):
        res.figure("band_with_le", value, "x", target=(2.41, 3.65), op="<=")


def test_check_runs_deterministic_benches_side_by_side_and_a_ratio_bench_alone(monkeypatch):
    """``--check --jobs 2``: all-deterministic benches overlap; a bench with a timing ratio never has another
    bench running beside it (another bench's load moved two ratios beyond their noise)."""
    import time as _time

    spans = {}

    def fake_rerun(doc, out_dir, root=None):
        t0 = _time.perf_counter()
        _time.sleep(0.2)
        (out_dir / f"{doc['name']}.json").write_text(json.dumps(doc))
        spans[doc["name"]] = (t0, _time.perf_counter())
        return 0, 0.2, ""

    def doc(name, kind):
        return {"name": name, "runtime_s": 1.0, "tables": {},
                "figures": {"x": {"kind": kind, "value": 1.0, "text": "1", "label": "x", "noise": 0.2}}}

    def beside(n):
        a, b = spans[n]
        return {m for m, (c, d) in spans.items() if m != n and c < b and a < d}

    results = {n: doc(n, "exact") for n in "abc"} | {"r": doc("r", "ratio"), "q": doc("q", "ratio")}
    monkeypatch.setattr(report, "rerun", fake_rerun)
    assert report.check(sorted(results), results, jobs=2) == 0
    assert beside("r") == set() and beside("q") == set()  # alone
    assert all(beside(n) for n in "ab")  # the deterministic ones overlapped
