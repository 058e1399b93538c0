"""The cluster engine (vision/app/cluster.py) under eval, render, pra-curves and sweep: a run on Dask workers
(a LocalCluster of 2 processes; a scheduler and two workers started here as separate processes) writes what a
serial run writes; the serial path imports no Dask; without Dask, --workers 2 says how to install it; a sweep
killed halfway and rerun lists every cell once and computes only what was missing. Also eval's small-count
and unit honesty (issue 20, point 5)."""

from __future__ import annotations

import csv
import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fidtrack.vision.app.cli import main

REPO = Path(__file__).resolve().parents[1]
PY = sys.executable
#: frames.csv's timing columns: wall-clock, differ between any two runs; every other column must be equal
TIMING = {"ms", "detect_ms", "refine_ms", "group_ms"}  # the timing columns of frames.csv (a solve, the detection stages)
EVAL = ["--count", "8", "--side-count", "2"]


def _env(**kw):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]), **kw)
    env.pop("OPENCV_LOG_LEVEL", None)
    return env


def _rows(path: Path) -> list[dict]:
    return list(csv.DictReader(path.open()))


def _same_rows(a: Path, b: Path) -> None:
    ra, rb = _rows(a), _rows(b)
    assert len(ra) == len(rb) > 0
    assert list(ra[0]) == list(rb[0])
    for x, y in zip(ra, rb):
        assert {k: v for k, v in x.items() if k not in TIMING} == {k: v for k, v in y.items() if k not in TIMING}


@pytest.fixture(scope="module")
def serial_eval(tmp_path_factory):
    """``eval`` in one process, in a fresh interpreter (the WLS kernel's first call there, loading its numba
    cache, takes ~1 s against ~5 ms a solve after), noting which modules it imported."""
    out = tmp_path_factory.mktemp("serial") / "ev"
    code = ("import json, sys; from fidtrack.vision.app.cli import main; rc = main(['eval', '--out', sys.argv[1] + '/', "
            f"*{EVAL!r}]); print('MODULES', json.dumps(sorted(m for m in sys.modules "
            "if m.split('.')[0] in ('dask', 'distributed')))); sys.exit(rc)")
    p = subprocess.run([PY, "-c", code, str(out)], capture_output=True, text=True, timeout=600, env=_env(),
                       check=False)
    assert p.returncode == 0, p.stderr[-2000:]
    return out, p


def test_serial_eval_imports_no_dask(serial_eval):
    _, p = serial_eval
    mods = json.loads(p.stdout.split("MODULES", 1)[1].strip().splitlines()[0])
    assert mods == []


def test_eval_warns_about_empty_bins_and_joins_paths(serial_eval):
    from fidtrack.render.scenes import DIST_EDGES, HEAD_EDGES

    out, p = serial_eval
    # the bins the envelope's frames fall in, counted from frames.csv (distance and true heading of each row)
    env = [r for r in _rows(out / "frames.csv") if r["sweep"] == "envelope" and r["solver"] == "lowe"]
    cover = {(int(np.searchsorted(DIST_EDGES, float(r["distance"]), "right")) - 1,
              int(np.searchsorted(HEAD_EDGES, float(r["theta12_true"]), "right")) - 1) for r in env}
    empty = (len(DIST_EDGES) - 1) * (len(HEAD_EDGES) - 1) - len(cover)
    assert empty == 28  # 8 stratified frames cover 8 of the 36 bins
    m = re.search(r"eval: warning: (\d+) of the 36 distance x heading bins have no frame", p.stderr)
    assert m and int(m.group(1)) == empty, p.stderr[-1000:]
    assert f"{empty} of the 36" in (out / "table.md").read_text()
    assert "//" not in p.stdout and f"{out / 'table.md'}" in p.stdout  # --out given as 'DIR/'


def test_eval_bins_give_e12_in_percent_and_no_compile_time(serial_eval):
    out, _ = serial_eval
    rows = [r for r in _rows(out / "frames.csv") if r["sweep"] == "envelope" and r.get("e12_err")]
    table = _rows(out / "table.csv")
    assert "e12_err_pct_median" in table[0] and "e12_err_rel_median" not in table[0]
    # one bin recomputed from the frames: the median |e12 error| in % of e12
    b = next(t for t in table if t["solver"] == "lowe")
    lo, hi = map(float, b["distance"].split("-"))
    h0, h1 = (float(x) for x in b["heading_deg"].split(".."))
    sel = [r for r in rows if r["solver"] == "lowe" and lo <= float(r["distance"]) < hi
           and h0 <= math.degrees(float(r["theta12_true"])) <= h1]
    want = 100 * np.median([abs(float(r["e12_err"])) / float(r["e12_true"]) for r in sel])
    assert float(b["e12_err_pct_median"]) == pytest.approx(want, abs=1e-3)
    summary = json.loads((out / "summary.json").read_text())
    assert float(b["e12_err_pct_median"]) < 5 * 100 * summary["solvers"]["lowe"]["e12_rel_err_p95"] + 1e-3
    # the WLS kernel's first call in a process (numba compile or cache load: ~940 ms here) is no solve: no
    # WLS solve takes compile-like time (measured: max 11 ms, median 7 ms under load; with four test runs on two
    # cores single solves reach ~60 ms, so the bound is the compile's scale, not the machine's load)
    wls = np.array([float(r["ms"]) for r in rows if r["solver"] == "wls"])
    assert len(wls) and wls.max() < max(20 * float(np.median(wls)), 300), wls
    wls_bins = [float(t["ms_median"]) for t in table if t["solver"] == "wls"]
    # ms; a bin with the compile reported ~1500 ms. Relative to the bins' median, not a wall-clock bound: under
    # load every bin is slower alike (measured: 28-116 ms on a loaded machine, about 10 ms quiet)
    assert max(wls_bins) < max(10 * float(np.median(wls_bins)), 100), wls_bins


def test_eval_local_cluster_of_two_equals_serial(serial_eval, tmp_path):
    out, _ = serial_eval
    assert main(["eval", "--out", str(tmp_path / "ev"), *EVAL, "--workers", "2"]) == 0
    _same_rows(out / "frames.csv", tmp_path / "ev" / "frames.csv")
    # the frames the workers rendered are the serial run's, byte for byte
    name = "envelope_000005.png"
    assert (out / "frames" / name).read_bytes() == (tmp_path / "ev" / "frames" / name).read_bytes()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_eval_on_a_scheduler_with_two_worker_processes(serial_eval, tmp_path):
    distributed = pytest.importorskip("distributed", reason="the cluster extra is not installed")
    out, _ = serial_eval
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    dask = str(Path(PY).parent / "dask")  # the `dask` command of the environment's distributed
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                              env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        time.sleep(1.0)
        for _ in range(2):
            procs.append(subprocess.Popen([dask, "worker", addr, "--nworkers", "1",
                                           "--nthreads", "1", "--no-dashboard"], env=_env(),
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        with distributed.Client(addr, timeout="60s") as c:
            c.wait_for_workers(2, timeout=120)
            assert len(c.scheduler_info()["workers"]) == 2
        assert main(["eval", "--out", str(tmp_path / "ev"), *EVAL, "--scheduler", addr]) == 0
        _same_rows(out / "frames.csv", tmp_path / "ev" / "frames.csv")
    finally:
        for p in reversed(procs):
            p.send_signal(signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def test_workers_without_dask_say_how_to_install(monkeypatch, tmp_path, capsys):
    for name in ("distributed", "dask"):
        monkeypatch.setitem(sys.modules, name, None)  # import raises ImportError, as when not installed
    for cmd in (["eval", "--count", "2", "--side-count", "0"], ["render", "--count", "2"],
                ["pra-curves", "--trials", "1"]):
        assert main([*cmd, "--out", str(tmp_path / cmd[0]), "--workers", "2"]) == 3
        err = capsys.readouterr().err
        assert f"fidtrack {cmd[0]}: error:" in err and "pip install -e '.[cluster]'" in err, err
    assert main(["eval", "--out", str(tmp_path / "x"), "--workers", "0"]) == 2


@pytest.fixture(scope="module")
def local_cluster():
    """A LocalCluster of 2 worker processes shared by the render and pra-curves tests (``--scheduler``)."""
    distributed = pytest.importorskip("distributed", reason="the cluster extra is not installed")
    import logging

    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=logging.ERROR) as lc:
        yield lc.scheduler_address


def test_render_and_pra_curves_on_two_workers_equal_serial(tmp_path, local_cluster):
    for k, extra in ((1, []), (2, ["--scheduler", local_cluster])):
        assert main(["render", "--out", str(tmp_path / f"r{k}"), "--count", "3", "--noise", "2", *extra]) == 0
        assert main(["pra-curves", "--out", str(tmp_path / f"p{k}"), "--trials", "1", "--max-iter", "100",
                     *extra]) == 0
    t1, t2 = ({json.loads(line)["frame"]: json.loads(line) for line in (tmp_path / d / "truth.jsonl").open()}
              for d in ("r1", "r2"))
    assert t1 == t2 and len(t1) == 3
    for rec in t1.values():
        assert (tmp_path / "r1" / rec["image"]).read_bytes() == (tmp_path / "r2" / rec["image"]).read_bytes()
    assert (tmp_path / "p1" / "trials.csv").read_text() == (tmp_path / "p2" / "trials.csv").read_text()
    assert (tmp_path / "p1" / "curves.csv").read_text() == (tmp_path / "p2" / "curves.csv").read_text()


SMALL = """name: small
frames: 2
scenes: [envelope, far, clutter]
family: [DICT_4X4_50, tag36h11]
code_size: quiet-zone
noise: [0.0, 2.0]
solvers: [lowe]
chunk: 1
"""


def test_sweep_killed_halfway_and_rerun_lists_every_cell_once(tmp_path):
    cfg = tmp_path / "small.yaml"
    cfg.write_text(SMALL)
    out = tmp_path / "sw"
    store = out / "frames.jsonl"
    p = subprocess.Popen([PY, "-m", "fidtrack.vision.app.cli", "sweep", str(cfg), "--out", str(out)], env=_env(),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        t0 = time.time()
        while time.time() - t0 < 300 and p.poll() is None:
            if store.exists() and len(store.read_text().splitlines()) >= 10:
                break
            time.sleep(0.05)
        assert p.poll() is None, "the sweep ended before it could be killed"
        p.kill()
    finally:
        p.wait()
    before = [json.loads(line) for line in store.read_text().splitlines() if line.strip()]
    n_before = sum(len(r["frames"]) for r in before)
    assert 10 <= n_before < 24
    # the rerun on a LocalCluster of 2: the engine changes, the cells and their ids do not
    r = subprocess.run([PY, "-m", "fidtrack.vision.app.cli", "sweep", str(cfg), "--out", str(out), "--workers", "2"], env=_env(),
                       capture_output=True, text=True, timeout=600, check=False)
    assert r.returncode == 0, r.stderr[-2000:]
    assert f"{24 - n_before} frames computed" in r.stdout, r.stdout
    seen: dict = {}
    for line in store.read_text().splitlines():
        rec = json.loads(line)
        for f in rec["frames"]:
            seen[(rec["cell"], f["i"])] = seen.get((rec["cell"], f["i"]), 0) + 1
    assert len(seen) == 24 and set(seen.values()) == {1}  # each frame of each cell computed once
    ids = [c["id"] for c in json.loads((out / "sweep.json").read_text())["cells"]]
    table = _rows(out / "table.csv")
    assert sorted(t["cell"] for t in table) == sorted(ids) and len(set(ids)) == 12
    assert {(t["scenes"], t["family"], t["noise"]) for t in table} == {
        (s, f, n) for s in ("envelope", "far", "clutter") for f in ("DICT_4X4_50", "tag36h11") for n in ("0.0", "2.0")}
    for t in table:  # the scores against the truth: the envelope is the detector's home ground
        if t["scenes"] == "envelope":
            assert float(t["face_recall"]) == 1.0 and float(t["robot_rate"]) == 1.0
            print(f"{t['cell']}: e12 error median {t['e12_err_pct_median']} %")
            assert float(t["e12_err_pct_median"]) < 0.02  # % of e12; measured <= 0.0073 (`-s` prints each cell's)
        if t["scenes"] == "clutter":
            assert int(t["visible_faces"]) == 0 and int(t["wrong_ids"]) == 0
    for axis in ("scenes", "family", "noise"):
        assert (out / f"plot_{axis}.png").stat().st_size > 1000


def test_sweep_config_refuses_unknown_keys(tmp_path, capsys):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("frames: 2\nfamilly: [tag36h11]\n")
    assert main(["sweep", str(cfg), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "unknown key 'familly' (did you mean 'family'?)" in err
    assert "known keys: scenes, family, code_size" in err
    cfg.write_text("scenes: [envelope, moon]\n")
    assert main(["sweep", str(cfg), "--out", str(tmp_path / "o")]) == 2
    assert "unknown scene set 'moon'" in capsys.readouterr().err


def test_family_study_config_has_twelve_cells():
    from fidtrack.vision.app.sweep import cells, load_sweep

    cfg = load_sweep(REPO / "assets" / "sweeps" / "family_study.yaml")
    cs = cells(cfg)
    assert len(cs) == 12 and len({c["id"] for c in cs}) == 12
    from fidtrack.markers.families import get_family

    for c in cs:  # the quiet-zone rule: the margin around the code is one code cell wide (to the micrometre)
        sp = c["spec"]
        assert sp.family == c["values"]["family"]
        cell = sp.code_size / get_family(sp.family).cells
        assert (sp.face_width - sp.code_size) / 2 == pytest.approx(cell, abs=2e-6)


def test_pra_curves_plot_has_f_and_e_on_their_own_axes_and_the_legend_outside():
    from fidtrack.vision.app.reports.convergence import curves_figure
    from fidtrack.vision.pose.convergence import DIST_BINS

    n = 20
    med = {"objective": np.geomspace(1, 1e-6, n), "rms_px": np.geomspace(5, 0.5, n),
           "rot_err": np.geomspace(0.1, 1e-3, n), "trans_err": np.geomspace(0.1, 1e-3, n)}
    curves = {(f"{a:g}-{b:g}", 0.5, st, s): med for a, b in DIST_BINS for st in ("cold", "warm")
              for s in ("pra", "lowe")}
    fig = curves_figure(curves, 0.5)
    fig.canvas.draw()
    labels = [ax.get_ylabel() for ax in fig.axes]
    f_ax = [a for a, lab in zip(fig.axes, labels) if "F" in lab]
    e_ax = [a for a, lab in zip(fig.axes, labels) if "E" in lab and "error" not in lab]
    assert len(f_ax) == 1 and "m^2" in f_ax[0].get_ylabel() and "px" not in f_ax[0].get_ylabel()
    assert len(e_ax) == 1 and "px^2" in e_ax[0].get_ylabel() and "m^2" not in e_ax[0].get_ylabel()
    assert len(f_ax[0].get_lines()) == 8 and len(e_ax[0].get_lines()) == 8  # 4 bins x 2 starts each
    leg = fig.legends[0].get_window_extent()
    for ax in fig.axes:
        assert not leg.overlaps(ax.get_window_extent()), ax.get_ylabel()
