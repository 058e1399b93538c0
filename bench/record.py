"""A bench's figures written to ``bench/results/<script>.json``, so that the pages quoting them cannot go stale.

What a results file holds: the commit (and whether the tree was dirty), the date, the machine (host, cores,
load average at the start and at the end), the command line, the runtime, every figure the bench prints
(its value, unit, how it is printed, its target and the verdict computed here, and whether it is exact,
a timing, or a timing ratio with its stated noise), the tables it prints, and the source files it
exercises with their SHA-256.

Which sources: recorded automatically, every file of this repository that Python imported during the run
(``sys.modules``: the fidtrack modules the bench reached, the bench script and its bench helpers), plus any
the bench declares with :meth:`Results.measures` (modules run in a subprocess, data files). Automatic
rather than a hand-kept list because a list goes stale the way the numbers did: a bench that starts
calling a new module records it without anyone remembering to; the cost is that a module imported only
incidentally (a package ``__init__``) also marks the results stale when it changes, which errs on the safe
side. ``tests/test_bench_results.py`` fails when a recorded hash no longer matches the file, naming the
results and the command that refreshes them; ``python bench/report.py --rerun stale`` reruns exactly those.

How a bench adopts it (two calls; the script keeps printing what it printed)::

    from record import Results              # bench/ is on sys.path when a bench script runs (a script
                                            # whose helpers the tests load imports it inside main())

    res = Results(__file__)                 # at the start of main(): the clock and the command line
    ...
    res.figure("dukf_ms", t * 1e3, "DUKF one step", unit="ms", fmt="{:.2f}", target=1.0, op="<=",
               kind="timing")               # one call per printed number
    res.table("steps", ["filter", "ms"], [["dukf", "0.33"], ...])   # a printed table, as strings
    res.write()                             # bench/results/<script>.json

``kind`` says what ``python bench/report.py --check quick`` may compare on a rerun: ``"exact"`` (the
default: a deterministic figure, which must come out the same to 1e-9 relative), ``"ratio"`` (a timing
ratio measured in one process, which must stay within ``noise``, relative), ``"timing"`` (an absolute
time: load-dependent, recorded, not compared). Then quote the figures on a page between markers (see
``bench/report.py``) and run ``python bench/report.py``.

A bench that needs data outside the repository (``../shared``) and finds none prints why and exits with
:data:`SKIP` (75): the quick check then says it was skipped rather than failing.

``FIDTRACK_BENCH_RESULTS`` (a folder) redirects the writes (the quick check reruns into a temporary one).
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results"
KINDS = ("exact", "ratio", "timing")
#: the exit code of a bench that cannot run here for want of its data (``../shared``): the quick check skips it
SKIP = 75
OPS = {"<=": lambda v, t: v <= t, ">=": lambda v, t: v >= t, "<": lambda v, t: v < t, ">": lambda v, t: v > t,
       "==": lambda v, t: v == t, "in": lambda v, t: t[0] <= v <= t[1]}


def results_dir() -> Path:
    """The folder results are written to: ``$FIDTRACK_BENCH_RESULTS`` or ``bench/results``."""
    return Path(os.environ.get("FIDTRACK_BENCH_RESULTS") or RESULTS)


def sha256(path: Path) -> str:
    """The SHA-256 of a file's bytes, hex."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _repo_file(path) -> str | None:
    """``path`` relative to the repository's root when it is a file inside it (not a venv), else None."""
    try:
        p = Path(path).resolve()
        rel = p.relative_to(ROOT)
    except (TypeError, ValueError, OSError):
        return None
    if not p.is_file() or rel.parts[0].startswith(".") or "site-packages" in rel.parts:
        return None
    return rel.as_posix()


def imported_sources() -> list[str]:
    """Every file of this repository among the loaded modules (``sys.modules``), relative to the root."""
    out = set()
    for m in list(sys.modules.values()):
        f = _repo_file(getattr(m, "__file__", None) or "")
        if f and f.endswith(".py"):
            out.add(f)
    return sorted(out)


def _git(*args: str) -> str:
    try:
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, timeout=20).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


def verdict(value: float, target: float | None, op: str) -> str | None:
    """``"met"`` or ``"missed"`` for ``value op target``; None without a target or for a non-finite value
    (``"missed"``)."""
    if target is None:
        return None
    if not (isinstance(value, (int, float)) and math.isfinite(value)):
        return "missed"
    return "met" if OPS[op](value, target) else "missed"


class Results:
    """The figures of one bench run, written as ``bench/results/<name>.json`` by :meth:`write`.

    Parameters
    ----------
    script : str
        The bench script's ``__file__``; its stem names the results file unless ``name`` is given.
    name : str, optional
        The results file's name (a bench with modes that measure different things writes one per mode).
    """

    def __init__(self, script: str, name: str | None = None):
        self.script = Path(script).resolve()
        self.name = name or self.script.stem
        self.t0 = time.perf_counter()
        self.load_start = _load()
        self.argv = [_repo_file(self.script) or str(self.script), *sys.argv[1:]]
        self.figures: dict[str, dict] = {}
        self.tables: dict[str, dict] = {}
        self.extra: set[str] = set()

    def figure(self, key: str, value, label: str, *, unit: str = "", fmt: str = "{:.3g}", target=None,
               op: str = "<=", kind: str = "exact", noise: float | None = None) -> dict:
        """Record one printed figure; returns its record (with ``text``, the value as printed, and ``verdict``).

        Parameters
        ----------
        key : str
            Unique within the bench; pages quote it as ``<name>:<key>``.
        value : float or int or str
            The number (a string for a non-numeric figure, always ``"exact"``).
        label : str
            What it is, in words.
        unit, fmt : str
            Its unit, and how it is printed (``str.format``).
        target : float or (float, float), optional
            The target; the verdict is ``value op target``; for ``op="in"`` a band ``(lo, hi)``, met when
            ``lo <= value <= hi`` (a NEES inside its 95 % band).
        op : {"<=", ">=", "<", ">", "==", "in"}
        kind : {"exact", "ratio", "timing"}
            See the module's docstring.
        noise : float, optional
            For ``"ratio"``: the relative change a rerun may show (e.g. 0.25 for 25 %).
        """
        if key in self.figures:
            raise ValueError(f"figure {key!r} recorded twice")
        if kind not in KINDS:
            raise ValueError(f"kind {kind!r} is not one of {KINDS}")
        if kind == "ratio" and noise is None:
            raise ValueError(f"figure {key!r}: a ratio needs its stated noise")
        if op not in OPS:
            raise ValueError(f"op {op!r} is not one of {list(OPS)}")
        if target is not None and (op == "in") != isinstance(target, (tuple, list)):
            raise ValueError(f"figure {key!r}: op 'in' takes a band (lo, hi) and only it does")
        if hasattr(value, "item"):
            value = value.item()
        text = fmt.format(value) if not isinstance(value, str) else value
        rec = {"value": value, "text": text, "label": label, "unit": unit, "fmt": fmt, "kind": kind}
        if noise is not None:
            rec["noise"] = noise
        if target is not None:
            target = [float(x) for x in target] if op == "in" else target
            rec.update(target=target, op=op, verdict=verdict(value, target, op))
        self.figures[key] = rec
        return rec

    def table(self, key: str, header: list[str], rows: list[list], *, exact: bool = False) -> None:
        """Record a printed table (cells as printed: strings); ``exact`` when every cell is deterministic
        (the quick check then compares the rows)."""
        if key in self.tables:
            raise ValueError(f"table {key!r} recorded twice")
        self.tables[key] = {"header": [str(h) for h in header], "rows": [[str(c) for c in r] for r in rows],
                            "exact": exact}

    def measures(self, *items: str) -> None:
        """Declare sources the run does not import: module names (``fidtrack.vision.app.live``, for a
        subprocess) or file paths (data)."""
        import importlib.util

        for it in items:
            f = _repo_file(it)
            if f is None:
                spec = importlib.util.find_spec(it)
                f = _repo_file(spec.origin) if spec and spec.origin else None
            if f is None:
                raise ValueError(f"{it!r} is neither a module nor a file of this repository")
            self.extra.add(f)

    def write(self) -> Path:
        """Write the results file; returns its path."""
        # bench/record.py records and measures nothing: a change to it does not make every result stale
        files = sorted((set(imported_sources()) | self.extra | {_repo_file(self.script)}) - {None, "bench/record.py"})
        doc = {
            "bench": self.name,
            "command": "python " + " ".join(self.argv),
            "argv": self.argv,
            "commit": _git("rev-parse", "HEAD"),
            "dirty": bool(_git("status", "--porcelain", "--untracked-files=no")),
            "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "machine": {"host": platform.node(), "cpus": os.cpu_count(), "python": platform.python_version(),
                        "platform": platform.platform(), "load_start": self.load_start, "load_end": _load()},
            "runtime_s": round(time.perf_counter() - self.t0, 2),
            "figures": self.figures,
            "tables": self.tables,
            "sources": {f: sha256(ROOT / f) for f in files},
        }
        d = results_dir()
        d.mkdir(parents=True, exist_ok=True)
        path = d / f"{self.name}.json"
        path.write_text(json.dumps(doc, indent=1, sort_keys=False) + "\n")
        print(f"results: {path} ({doc['runtime_s']:.1f} s)", file=sys.stderr)
        return path


def _load() -> list[float] | None:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None
