"""The figure pages rendered from ``bench/results/*.json`` alone, and the checks that keep them true.

The pages (``PAGES``) are their own templates: a figure is quoted between markers, and rendering replaces
what is between them with the results file's text, so a page differs from its rendering exactly when a
number in it was edited by hand or its results moved.

- a table: ``<!-- results NAME:TABLE -->`` on its own line, the table, ``<!-- /results -->``;
- a figure inline: ``<!--=NAME:KEY-->0.33<!--/-->`` (the figure as printed); ``NAME:KEY.verdict`` (met /
  missed), ``.target``, ``.unit``; ``NAME:@command``, ``@date``, ``@load`` (the load averages over 1, 5 and
  15 min at the start), ``@load_end`` (the same at the end), ``@runtime`` (seconds).

Commands::

    python bench/report.py                  # render every page from the results (writes the pages)
    python bench/report.py --diff           # exit 1 when a page differs from its rendering (writes nothing)
    python bench/report.py --stale          # the results older than a change to the sources they measure
    python bench/report.py --rerun stale    # rerun those benches (each one's runtime printed), then render
    python bench/report.py --rerun all      # or every bench; or --rerun quick; or --rerun bench_faults ...
    python bench/report.py --rerun stale missing   # after a merge: what changed, and what was never recorded
    python bench/report.py --check quick    # rerun the benches under a minute into a temporary folder: exit 1
                                            # when a deterministic figure moved, or a timing ratio beyond its
                                            # noise (the results and the pages are left as they are);
                                            # --jobs 2 runs two deterministic ones at once

A new bench adopts it as ``bench/record.py``'s docstring says.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results"
PAGES = ("docs/benchmarks.md", "docs/slam.md", "docs/detection.md", "docs/sweeps.md", "docs/calibration.md",
         "docs/formation.md")
SKIP = 75  # bench/record.py's SKIP: a bench whose data is absent exits with it
QUICK_S = 60.0  # a bench is "quick" when its recorded runtime is under this
#: never quick: a bench whose recorded runtime can be that of a resumed run (it read back the runs an earlier
#: invocation finished under its --out), not what a fresh run costs (its ``*_wall_s`` figures give that); and
#: bench_formation, for CI's time alone: it is a third of the quick check (47 s of 138 s), for one ratio (the
#: step time's growth from 2 to 8 robots, 25 % noise) beside 20 timings and one count; `--check bench_formation`
#: still checks it
NOT_QUICK = {"bench_formation_runs", "bench_formation"}
#: pages written with their markers whose results are not recorded yet, and why (--diff names them and skips them)
PENDING: dict[str, str] = {}

#: every bench the pages quote, with the command that writes its results (``--rerun missing`` runs those that
#: have none yet; a results file's own command takes precedence)
COMMANDS = {
    "backend_table": "bench/backend_table.py",
    "bench_calibration": "bench/bench_calibration.py --count 36 --seeds 0 1 2 3 4 5",
    "bench_camera_effects": "bench/bench_camera_effects.py --duration 4 --only profile",
    "bench_camera_effects_corners": "bench/bench_camera_effects.py --corners",
    # (a value with spaces: --rerun takes the recorded argv; this line is what to type)
    "bench_camera_effects_variants": 'bench/bench_camera_effects.py --duration 3 --only "linear output,no JPEG,no motion blur,frame-time pose"',
    "bench_dead_reckoning": "bench/bench_dead_reckoning.py", "bench_eval": "bench/bench_eval.py --count 144",
    "bench_faults": "bench/bench_faults.py", "bench_filter": "bench/bench_filter.py",
    "bench_formation": "bench/bench_formation.py --steps 20",
    "bench_formation_runs": "bench/bench_formation_runs.py",
    "bench_live_view": "bench/bench_live_view.py --frames 150 --repeats 20",
    "bench_marker_pose": "bench/bench_marker_pose.py", "bench_mount": "bench/bench_mount.py --seeds 0 1 2",
    "bench_pose": "bench/bench_pose.py", "bench_render": "bench/bench_render.py",
    "bench_render_effects": "bench/bench_render.py --noise 2 --blur 0.5",
    "bench_robustness": "bench/bench_robustness.py --frames 36 --clutter 2000",
    "bench_roi": "bench/bench_roi.py --cache /tmp/roi-cache --repeats 2 --frames-1280 120",
    "bench_rolling_shutter": "bench/bench_rolling_shutter.py --frames 45",
    "bench_slam": "bench/bench_slam.py", "bench_slam_lines": "bench/bench_slam_lines.py",
    "bench_soak": "bench/bench_soak.py --frames 3000 --every 1000",
    "bench_sweep_scale": "bench/bench_sweep_scale.py --frames 8",
    "bench_tracking": "bench/bench_tracking.py", "bench_wls": "bench/bench_wls.py --reps 15",
    "bench_workers": "bench/bench_workers.py", "known_intrinsics": "bench/known_intrinsics.py",
    "mc_nees": "bench/mc_nees.py --trials 3000 --sigma 0.5",
    "wls_robust_share": "bench/wls_robust_share.py --trials 1000",
}

BLOCK = re.compile(r"^(<!-- results (?P<ref>[\w.-]+:[\w.-]+) -->\n)(?P<body>.*?)(^<!-- /results -->$)",
                   re.M | re.S)
INLINE = re.compile(r"(<!--=(?P<ref>[\w.-]+:[@\w.-]+)-->)(?P<body>.*?)(<!--/-->)", re.S)


class ReportError(Exception):
    """A page quotes what no results file holds."""


def load_results(folder: Path = RESULTS) -> dict[str, dict]:
    """Every results file in ``folder``, by bench name."""
    return {p.stem: json.loads(p.read_text()) for p in sorted(Path(folder).glob("*.json"))}


def markdown_table(t: dict) -> str:
    """A recorded table as GitHub markdown (header, rule, rows), newline-terminated."""
    lines = ["| " + " | ".join(t["header"]) + " |", "|" + "---|" * len(t["header"])]
    lines += ["| " + " | ".join(r) + " |" for r in t["rows"]]
    return "\n".join(lines) + "\n"


def _lookup(ref: str, results: dict, page: str) -> str:
    name, key = ref.split(":", 1)
    if name not in results:
        raise ReportError(f"{page}: {ref}: no results file bench/results/{name}.json")
    doc = results[name]
    if key.startswith("@"):
        meta = {"@command": doc["command"], "@date": doc["date"][:10], "@runtime": f"{doc['runtime_s']:.0f}",
                "@load": ", ".join(f"{x:.2f}" for x in (doc["machine"].get("load_start") or [])),
                "@load_end": ", ".join(f"{x:.2f}" for x in (doc["machine"].get("load_end") or []))}
        if key not in meta:
            raise ReportError(f"{page}: {ref}: unknown field {key} (one of {', '.join(meta)})")
        return meta[key]
    key, _, attr = key.partition(".")
    fig = doc["figures"].get(key)
    if fig is None:
        raise ReportError(f"{page}: {ref}: {name} records no figure {key!r}")
    if not attr:
        return fig["text"]
    if attr == "target":
        if "target" not in fig:
            return _missing(page, ref)
        tg = fig["target"]  # a band (op "in") as "lo-hi"
        return "-".join(fig["fmt"].format(x) for x in tg) if isinstance(tg, list) else fig["fmt"].format(tg)
    if attr in ("verdict", "unit", "label", "op"):
        return str(fig.get(attr)) if fig.get(attr) is not None else _missing(page, ref)
    raise ReportError(f"{page}: {ref}: unknown attribute .{attr}")


def _missing(page: str, ref: str) -> str:
    raise ReportError(f"{page}: {ref}: the figure has no target")


def render(text: str, results: dict, page: str = "page") -> str:
    """``text`` with every marked table and figure replaced by the results' (raises ReportError on a
    reference no results file holds)."""

    def block(m):
        name, key = m["ref"].split(":", 1)
        if name not in results:
            raise ReportError(f"{page}: {m['ref']}: no results file bench/results/{name}.json")
        t = results[name]["tables"].get(key)
        if t is None:
            raise ReportError(f"{page}: {m['ref']}: {name} records no table {key!r}")
        return m.group(1) + markdown_table(t) + m.group(4)

    text = BLOCK.sub(block, text)
    return INLINE.sub(lambda m: m.group(1) + _lookup(m["ref"], results, page) + m.group(4), text)


def _render_page(root: Path, page: str, results: dict) -> tuple[str, str | None]:
    """``(page text, its rendering)``; the rendering is None for a page in :data:`PENDING` that quotes results
    not recorded yet (any other page raises ReportError)."""
    text = (root / page).read_text()
    try:
        return text, render(text, results, page)
    except ReportError:
        if page in PENDING:
            return text, None
        raise


def pending_pages(root: Path = ROOT, results: dict | None = None) -> list[str]:
    """The pages of :data:`PENDING` that cannot be rendered yet, each with why."""
    results = load_results(root / "bench" / "results") if results is None else results
    return [f"{p}: pending, not rendered: {PENDING[p]}" for p in PAGES
            if p in PENDING and _render_page(root, p, results)[1] is None]


def page_diffs(root: Path = ROOT, results: dict | None = None) -> list[str]:
    """One line per page that differs from its rendering: the page and its first differing line (a pending page
    whose results are not recorded yet is left out: :func:`pending_pages` names it)."""
    results = load_results(root / "bench" / "results") if results is None else results
    out = []
    for page in PAGES:
        text, new = _render_page(root, page, results)
        if new is None:
            continue
        if new != text:
            a, b = text.splitlines(), new.splitlines()
            i = next((k for k, (x, y) in enumerate(zip(a, b)) if x != y), min(len(a), len(b)))
            out.append(f"{page}:{i + 1}: differs from its rendering (page: {a[i] if i < len(a) else ''!r}; "
                       f"results: {b[i] if i < len(b) else ''!r}); `python bench/report.py` renders it")
    return out


def stale(root: Path = ROOT, results: dict | None = None) -> list[tuple[str, list[str], str]]:
    """The results older than their sources: ``(bench, changed files, the command that refreshes it)``."""
    results = load_results(root / "bench" / "results") if results is None else results
    out = []
    for name, doc in results.items():
        changed = []
        for f, h in doc["sources"].items():
            p = root / f
            if not p.is_file():
                changed.append(f + " (gone)")
            elif _sha(p) != h:
                changed.append(f)
        if changed:
            out.append((name, changed, doc["command"]))
    return out


def _sha(p: Path) -> str:
    import hashlib

    return hashlib.sha256(p.read_bytes()).hexdigest()


def select(which: list[str], results: dict, root: Path = ROOT) -> list[str]:
    """Bench names for ``stale``, ``quick``, ``missing`` (in :data:`COMMANDS` without results), ``all`` or
    names."""
    names = set()
    for w in which:
        if w == "all":
            names |= set(results)
        elif w == "missing":
            names |= set(COMMANDS) - set(results)
        elif w == "stale":
            names |= {s[0] for s in stale(root, results)}
        elif w == "quick":
            names |= {n for n, d in results.items() if d["runtime_s"] < QUICK_S and n not in NOT_QUICK}
        elif w in results or w in COMMANDS:
            names.add(w)
        else:
            raise ReportError(f"no results file bench/results/{w}.json (known: {', '.join(sorted(results))})")
    return sorted(names, key=lambda n: results[n]["runtime_s"] if n in results else float("inf"))


def rerun(doc: dict, out_dir: Path | None = None, root: Path = ROOT) -> tuple[int, float, str]:
    """Run a results file's command again (into ``out_dir`` when given); ``(exit code, seconds, stderr tail)``."""
    env = dict(os.environ)
    if out_dir is not None:
        env["FIDTRACK_BENCH_RESULTS"] = str(out_dir)
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, *doc["argv"]], cwd=root, env=env, capture_output=True, text=True)
    return p.returncode, time.perf_counter() - t0, (p.stderr.strip().splitlines() or [""])[-1]


def compare(old: dict, new: dict) -> list[str]:
    """What moved between two runs of one bench: deterministic figures (1e-9 relative) and exact tables
    exactly, timing ratios beyond their stated noise; absolute timings are not compared."""
    out = []
    for key, f in old["figures"].items():
        g = new["figures"].get(key)
        if g is None:
            out.append(f"{key}: no longer recorded")
            continue
        a, b = f["value"], g["value"]
        if f["kind"] == "exact":
            num = isinstance(a, (int, float)) and isinstance(b, (int, float))
            same = (math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12) or (a != a and b != b)) if num else a == b
            if not same:
                out.append(f"{key} ({f['label']}): {f['text']} -> {g['text']} (deterministic)")
        elif f["kind"] == "ratio":
            if not (b == b and a and abs(b / a - 1) <= f["noise"]):
                out.append(f"{key} ({f['label']}): {f['text']} -> {g['text']}, beyond its noise "
                           f"{100 * f['noise']:.0f} %")
    for key, t in old["tables"].items():
        if t.get("exact") and new["tables"].get(key, {}).get("rows") != t["rows"]:
            out.append(f"table {key}: its rows changed (deterministic)")
    return out


def _has_ratios(doc: dict) -> bool:
    return any(f["kind"] == "ratio" for f in doc["figures"].values())


def check(names: list[str], results: dict, root: Path = ROOT, jobs: int = 1) -> int:
    """Rerun ``names`` into a temporary folder and compare; prints one line per bench as each ends; 0 when none
    moved. The benches whose figures are all deterministic run ``jobs`` at once (each its own process and
    folder, the longest started first); a bench with a timing ratio then runs alone: another bench's load
    moved two of them beyond their noise (bench_filter's UKF ratio 1.26 -> 1.84, bench_formation's growth
    9.65 -> 12.09 with two at once)."""
    from concurrent.futures import ThreadPoolExecutor, as_completed

    bad = 0
    with tempfile.TemporaryDirectory(prefix="fidtrack-check-") as tmp:
        def one(n):
            out = Path(tmp) / n
            out.mkdir()
            return (n, out, *rerun(results[n], out, root))

        def report(n, out, code, dt, err):
            path = out / f"{n}.json"
            if code == SKIP:
                print(f"{n}: skipped, its data is absent here ({err})", flush=True)
                return 0
            if code != 0 or not path.exists():
                print(f"{n}: FAILED, exit {code} after {dt:.1f} s: {err}", flush=True)
                return 1
            moved = compare(results[n], json.loads(path.read_text()))
            print(f"{n}: {'MOVED' if moved else 'same'} ({dt:.1f} s, recorded {results[n]['runtime_s']:.1f} s)",
                  flush=True)
            for m in moved:
                print(f"  {m}", flush=True)
            return int(bool(moved))

        exact = sorted((n for n in names if not _has_ratios(results[n])), key=lambda n: -results[n]["runtime_s"])
        with ThreadPoolExecutor(max(1, int(jobs))) as pool:
            for fut in as_completed([pool.submit(one, n) for n in exact]):
                bad += report(*fut.result())
        for n in names:
            if _has_ratios(results[n]):
                bad += report(*one(n))
    return 1 if bad else 0


def write_pages(root: Path = ROOT, results: dict | None = None) -> list[str]:
    """Render every page in place; returns the pages that changed."""
    results = load_results(root / "bench" / "results") if results is None else results
    changed = []
    for page in PAGES:
        text, new = _render_page(root, page, results)
        if new is not None and new != text:
            (root / page).write_text(new)
            changed.append(page)
    return changed


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--diff", action="store_true", help="exit 1 when a page differs from its rendering")
    g.add_argument("--stale", action="store_true", help="list the results older than their sources")
    g.add_argument("--rerun", nargs="+", metavar="WHICH", help="stale, quick, missing, all or bench names")
    g.add_argument("--check", nargs="+", metavar="WHICH", help="quick (or names): rerun and compare")
    ap.add_argument("--jobs", type=int, default=None, metavar="N",
                    help="with --check: run N deterministic benches at once; one with a timing ratio runs alone "
                         "(default 1)")
    ap.add_argument("--root", type=Path, default=ROOT, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    root = a.root
    try:
        if a.jobs is not None and not a.check:
            raise ReportError("--jobs goes with --check (the reruns of --rerun write bench/results one at a time)")
        results = load_results(root / "bench" / "results")
        if a.diff:
            d = page_diffs(root, results)
            for line in pending_pages(root, results):
                print(line)
            print("\n".join(d) if d else "every page matches its rendering")
            return 1 if d else 0
        if a.stale:
            s = stale(root, results)
            for name, files, cmd in s:
                print(f"{name}: stale ({', '.join(files[:4])}{' ...' if len(files) > 4 else ''} changed); "
                      f"refresh: {cmd}")
            print(f"{len(s)} of {len(results)} results stale" + ("; `python bench/report.py --rerun stale` "
                                                                  "refreshes them" if s else ""))
            return 1 if s else 0
        if a.check:
            names = select(a.check, results, root)
            jobs = 1 if a.jobs is None else a.jobs
            if jobs < 1:
                raise ReportError(f"--jobs must be at least 1 (got {jobs})")
            print(f"rerunning {len(names)} bench(es) (the deterministic ones {jobs} at once): {', '.join(names)}",
                  flush=True)
            return check(names, results, root, jobs)
        if a.rerun:
            names = select(a.rerun, results, root)
            total, failed = time.perf_counter(), []
            for n in names:
                doc = results.get(n) or {"argv": COMMANDS[n].split(), "command": "python " + COMMANDS[n]}
                code, dt, err = rerun(doc, None, root)
                print(f"{n}: exit {code}, {dt:.1f} s ({doc['command']})" + (f": {err}" if code else ""), flush=True)
                failed += [n] if code else []
            print(f"{len(names)} bench(es) rerun in {time.perf_counter() - total:.0f} s"
                  + (f"; FAILED: {', '.join(failed)}" if failed else ""))
            results = load_results(root / "bench" / "results")
        changed = write_pages(root, results)
        print(f"rendered {len(PAGES)} pages from {len(results)} results files; changed: {', '.join(changed) or 'none'}")
        return 1 if a.rerun and failed else 0
    except ReportError as e:
        print(f"report: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
