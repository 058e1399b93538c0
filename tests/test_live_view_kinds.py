"""``fidtrack formation --serve`` and ``fidtrack slam --serve``: the same server and page as ``live --serve``
(tests/test_live_view.py), with the formation's top view and the SLAM's map. In headless Chromium over a
short run of each: the drawing changes between two screenshots a second apart; the latest value the page
shows and plots is the output file's for the step or scan it names, and ``/state`` is that line; the
counters at the end are the printed summary's; every request went to the page's own server. Without a
browser: the formation counters the view keeps as the run goes against the mode's summary (a second count
of the same rows), a viewer that stops reading, and bad input in one line, exit 2."""

from __future__ import annotations

import importlib.util
import json
import math
import re
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from fidtrack.vision.app.cli import main

ROOT = Path(__file__).resolve().parents[1]
FORMATIONS = ROOT / "assets" / "formations"


def _cdp():
    spec = importlib.util.spec_from_file_location("chromium_cdp", ROOT / "bench" / "chromium_cdp.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


CDP = _cdp()
needs_chromium = pytest.mark.skipif(CDP.chromium() is None,
                                    reason="no Chromium on this machine (Debian: apt-get install chromium)")


# --- the formation's counters against its summary -----------------------------------------------------------

class _DroppingSensor:
    """The raw mode's sensor without a camera: the true relative state as the measurement, none from step
    90 to 239 (5 s, longer than the formation's hold_s of 3 s: the follower stops, then resumes) and none
    while the leader is wholly hidden."""

    def __init__(self, form):
        self.form = form

    def observe(self, t, poses, follower, leaders, u):
        from fidtrack.vision.formation.simulate import Seen
        from fidtrack.vision.track.kinematics import relative_state

        k = int(round(t * self.form.rate))
        out = {}
        for lead in leaders:
            z = relative_state(poses[lead], poses[follower])
            out[lead] = Seen() if 90 <= k < 240 or 9.4 < t < 11.3 else Seen(z=z, R=np.eye(3) * 1e-6)
        return out


def _occlusion_raw_rows():
    from fidtrack.vision.app.formation_run import formation_context
    from fidtrack.vision.formation.model import load_formation
    from fidtrack.vision.formation.simulate import simulate_formation

    form = load_formation(FORMATIONS / "occlusion.yaml").with_(modes=("raw",))
    ctx = formation_context(form)
    rows = []
    run = simulate_formation(form, "raw", _DroppingSensor(form), radius=ctx["radius"], half_fov=ctx["half_fov"],
                             T_B_C=ctx["camera"].T_B_C, on_step=rows.append)
    return form, ctx, run, rows


def test_the_formation_views_counters_are_the_summarys_and_a_stalled_viewer_does_not_stall_the_run():
    from fidtrack.vision.app.view import server
    from fidtrack.vision.app.view.server import FormationView
    from fidtrack.vision.formation import simulate
    from fidtrack.vision.formation.simulate import summarise

    # the view counts with the summary's own outcomes and threshold, not copies that could drift
    assert server.TAKEN is simulate.TAKEN and server.WHOLLY is simulate.WHOLLY

    form, ctx, run, rows = _occlusion_raw_rows()
    assert rows == run.rows  # on_step got every row, in order
    view = FormationView("127.0.0.1", 0, {"rate_hz": form.rate})
    stalled = socket.socket()  # asks for the stream, then never reads a byte
    stalled.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1024)
    stalled.connect(("127.0.0.1", view.port))
    stalled.sendall(b"GET /stream HTTP/1.1\r\nHost: x\r\n\r\n")
    try:
        t0 = time.perf_counter()
        for k, row in enumerate(rows):
            view.publish("raw", row)
            if k in (299, len(rows) - 1):  # mid-run and at the last step: a second count of the same rows
                got = view.run_counts()["modes"]["raw"]
                want = summarise(form, rows[:k + 1], "raw", ctx["radius"])["followers"]["1"]
                c = got["followers"]["1"]
                assert got["steps"] == k + 1
                assert c["status_frames"] == want["status_frames"]
                assert (c["occlusions"], c["wholly_hidden"], c["stops"], c["events"]) == \
                    (want["occlusions"], want["wholly_hidden"], len(want["stops"]), want["events"])
                assert c["longest_gap_s"] == pytest.approx(want["longest_gap_s"], abs=1e-9)
        took = time.perf_counter() - t0
        # 601 steps and two counts: measured 0.03 s at load 14 (a stalled stream would hold a send for 5 s)
        assert took < 0.1, took
        # the run's numbers: the drop of 5 s stopped the follower once, the occlusion was counted
        assert c["stops"] == 1 and c["occlusions"] == 1 and c["wholly_hidden"] == 1
        assert c["longest_gap_s"] == pytest.approx(150 / form.rate)
        state = json.load(urllib.request.urlopen(view.url + "state", timeout=5))
        assert state == json.loads(json.dumps({"mode": "raw", **rows[-1]}))  # the steps.jsonl line
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(view.url + "frame.jpg", timeout=5)
        assert e.value.code == 404 and "no single camera image" in json.load(e.value)["error"]
    finally:
        t0 = time.perf_counter()
        view.finish({"modes": {}})
        stalled.close()
    assert time.perf_counter() - t0 < 10  # END_WAIT_S (2 s) for the stalled stream, then the server stops


# --- bad input ----------------------------------------------------------------------------------------------

def _one_line_exit_2(argv, capsys, needle):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and needle in err, err
    assert len([x for x in err.splitlines() if x.startswith("fidtrack")]) == 1, err


def test_bad_serve_options_are_one_line_exit_2_and_write_nothing(tmp_path, capsys):
    form = str(FORMATIONS / "occlusion.yaml")
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen(1)
    try:
        port = busy.getsockname()[1]
        _one_line_exit_2(["formation", form, "--out", str(tmp_path / "f1"), "--modes", "truth", "--serve",
                          f"127.0.0.1:{port}"], capsys, "the port is in use")
    finally:
        busy.close()
    _one_line_exit_2(["formation", form, "--out", str(tmp_path / "f2"), "--serve", "0", "--workers", "2"], capsys,
                     "drop --workers/--scheduler")
    _one_line_exit_2(["formation", form, "--out", str(tmp_path / "f3"), "--serve", "no-such-host.invalid:0",
                      "--modes", "truth"], capsys, "no such host")
    _one_line_exit_2(["formation", form, "--out", str(tmp_path / "f4"), "--serve", "0", "--pace", "0"], capsys,
                     "--pace must be > 0")
    # --pace without --serve: only the view sees it, so it is refused rather than ignored
    _one_line_exit_2(["formation", form, "--out", str(tmp_path / "f5"), "--modes", "truth", "--pace", "2"], capsys,
                     "give --serve [HOST:]PORT with it")
    log = _synthetic_log(tmp_path / "syn.log", 10.0)
    _one_line_exit_2(["slam", str(log), "--out", str(tmp_path / "s3"), "--optimizer", "gauss-newton", "--pace"],
                     capsys, "give --serve [HOST:]PORT with it")
    _one_line_exit_2(["slam", str(log), "--out", str(tmp_path / "s1"), "--optimizer", "gauss-newton", "--serve",
                      "1:99999"], capsys, "the port must be in 0..65535")
    _one_line_exit_2(["slam", str(log), "--out", str(tmp_path / "s2"), "--optimizer", "gauss-newton", "--serve",
                      "no-such-host.invalid:0"], capsys, "no such host")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["syn.log"]  # no output folder left behind


# --- in the browser -------------------------------------------------------------------------------------------

def _start(argv):
    """The command in a subprocess, and the view's URL once it printed it."""
    p = subprocess.Popen([sys.executable, "-m", "fidtrack.vision.app.cli", *argv], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    err, t0 = "", time.monotonic()
    while "the live view is at" not in err and time.monotonic() - t0 < WAIT_S and p.poll() is None:
        err += p.stderr.readline()
    m = re.search(r"the live view is at (http://127\.0\.0\.1:\d+/) ", err)
    assert m, f"no view address printed in {time.monotonic() - t0:.0f} s: {err}"
    threading.Thread(target=p.stderr.read, daemon=True).start()  # keep the pipe drained
    return p, m.group(1)


#: how long a browser test waits for a state it reads (s): a cold start compiles the numba kernels first (~50 s
#: on this machine, more with the other core busy), then the run's first record reaches the page
WAIT_S = 240.0

#: the index of the latest record the page has (a formation's or a scan's ``k``), null before the first
LATEST_K = "(() => { const r = window.fidtrackView && window.fidtrackView.latest; return r ? r.k : null; })()"


def _canvas_png(c, canvas_id):
    import cv2

    rect = c.js(f"(() => {{ const r = document.getElementById('{canvas_id}').getBoundingClientRect();"
                " return {x: r.x, y: r.y, width: r.width, height: r.height}; })()")
    img = cv2.imdecode(np.frombuffer(c.screenshot(), np.uint8), cv2.IMREAD_GRAYSCALE)
    x, y, w, h = (int(round(rect[k])) for k in ("x", "y", "width", "height"))
    return img[y:y + h, x:x + w].astype(float)


def _watch(url, canvas_id, js_latest):
    """Open the page: two screenshots of the drawing a second apart, the latest values (``js_latest``), the
    counters at the end and every request the page made."""
    c = CDP.Chromium()
    try:
        c.goto(url)
        k_a = c.wait_for(LATEST_K, "the run's first record", WAIT_S)
        a = _canvas_png(c, canvas_id)
        c.pump(1.0)  # a second apart, and at least one newer record drawn
        c.wait_for(f"(() => {{ const k = {LATEST_K}; return k !== null && k > {k_a}; }})()",
                  f"a record after {k_a}", WAIT_S)
        b = _canvas_png(c, canvas_id)
        page = c.js(js_latest)
        state = json.load(urllib.request.urlopen(url + "state", timeout=5))
        c.wait_for("document.getElementById('status')?.textContent === 'the run ended'", "the run's end", WAIT_S)
        counters = c.js("Object.fromEntries([...document.querySelectorAll('#counters td.v, #followers td.v')]"
                        ".map((td) => [td.id, td.textContent]))")
        requests = list(c.requests)
    finally:
        c.close()
    return a, b, page, state, counters, requests


def _local_only(requests, url):
    assert requests and all(u.startswith(url) for u in requests), sorted(set(requests))


@needs_chromium
def test_the_formation_view_in_headless_chromium(tmp_path):
    """The occlusion formation, truth mode (no camera to render: the page's drawing is what is tested), 12 s
    held to twice its clock (6 s): robot 2 passes between 1 and its leader 0, wholly hiding it."""
    out = tmp_path / "occ"
    p, url = _start(["formation", str(FORMATIONS / "occlusion.yaml"), "--out", str(out), "--modes", "truth",
                     "--duration", "12", "--serve", "127.0.0.1:0", "--pace", "2", "--quiet"])
    a, b, page, state, counters, requests = _watch(url, "topview", """(() => {
        const F = window.fidtrackView.formation, panel = document.getElementById('f1-0');
        const k = Number(panel.dataset.k), rec = F.latest, pts = F.points(1, 0, 'e12');
        return {k: k, shown: document.getElementById('f1-0-e12-t').textContent, plotted: pts[pts.length - 1],
                recK: rec.k, leader: F.leaderPose(rec.poses['1'], rec.followers['1'].truth['0']),
                pose0: rec.poses['0']}; })()""")
    stdout, _ = p.communicate(timeout=WAIT_S)
    assert p.returncode == 0
    # the mean change of the top view's grey levels in a second: measured 2.7 (load 14)
    assert a.shape[0] > 300 and np.abs(a - b).mean() > 1.0, np.abs(a - b).mean()
    lines = {(r["mode"], r["k"]): r for r in map(json.loads, (out / "steps.jsonl").read_text().splitlines())}
    truth = lines[("truth", page["k"])]["followers"]["1"]["truth"]["0"]
    assert page["shown"] == f"{truth[0]:.4f}" and page["plotted"]["k"] == page["k"]
    assert page["plotted"]["truth"] == pytest.approx(truth[0], abs=1e-12)
    # the page's leader pose from the follower's pose and the relative state: the leader's true pose
    assert np.allclose(page["leader"][:2], page["pose0"][:2], atol=2e-6)  # steps.jsonl rounds to 1e-6
    assert state == lines[(state["mode"], state["k"])]  # /state: exactly the steps.jsonl line
    m = re.search(r"robot 1 \(follows 0\): .*; occlusions (\d+) \((\d+) wholly hidden\), longest gap ([\d.]+) s, "
                  r"stops (\d+)", stdout)
    assert m, stdout
    assert counters["c-truth-1-occlusions"] == f"{m[1]} ({m[2]})" and counters["c-truth-1-stops"] == m[4]
    assert counters["c-truth-1-gap"] == m[3] and counters["c-truth-steps"] == str(len(lines))
    assert m[1] == m[2] == "1"  # the run did pass the occlusion
    _local_only(requests, url)


def _synthetic_log(path: Path, length: float) -> Path:
    """A CARMEN log of the office world (render/laser.py) driven ``length`` m, one scan a second."""
    from fidtrack.render.laser import Laser, simulate_office

    run = simulate_office(length, seed=1, laser=Laser(n_beams=181))
    with open(path, "w") as fh:
        for r, o, t in zip(run.ranges, run.odom, run.times + 1000.0):
            rr = " ".join(f"{v:g}" for v in np.where(np.isfinite(r), r, 80.0))
            oo = " ".join(f"{v:g}" for v in o)
            fh.write(f"FLASER {len(r)} {rr} {oo} {oo} {t:.6f} host {t:.6f}\n")
    return path


@needs_chromium
def test_the_slam_view_in_headless_chromium(tmp_path):
    """A synthetic office log of 90 m (207 scans, the ring of 74 m revisited: loop closures), the scan front
    end with the package's Gauss-Newton graph, held to 40 times its clock (~5 s)."""
    from fidtrack.vision.io.tum import read_tum

    log = _synthetic_log(tmp_path / "office.log", 90.0)
    out = tmp_path / "slam"
    p, url = _start(["slam", str(log), "--out", str(out), "--optimizer", "gauss-newton", "--serve", "127.0.0.1:0",
                     "--pace", "40"])
    a, b, page, state, counters, requests = _watch(url, "map", """(() => {
        const S = window.fidtrackView.slam, pts = S.plotPoints('score');
        return {k: Number(document.getElementById('l-k').textContent),
                x: document.getElementById('l-x').textContent, y: document.getElementById('l-y').textContent,
                score: document.getElementById('l-score').textContent, plotted: pts[pts.length - 1],
                scans: S.points.length}; })()""")
    stdout, _ = p.communicate(timeout=WAIT_S)
    assert p.returncode == 0
    # the mean change of the map's grey levels in a second: measured 3.9 (load 14)
    assert a.shape[0] > 300 and np.abs(a - b).mean() > 1.5, np.abs(a - b).mean()
    lines = [json.loads(x) for x in (out / "scans.jsonl").read_text().splitlines()]
    front = read_tum(out / "trajectory_frontend.tum")
    k = page["k"]
    assert float(page["x"]) == pytest.approx(front[k, 1], abs=0.6e-4)  # 4 decimals shown
    assert float(page["y"]) == pytest.approx(front[k, 2], abs=0.6e-4)
    assert page["score"] == f"{lines[k]['score']:.4f}" and page["plotted"]["k"] == k
    assert page["plotted"]["x"] == lines[k]["score"]
    # /state: the scans.jsonl line of its scan, but the front end's pose for the optimised one and no cov
    ks = state["k"]
    assert {key: v for key, v in lines[ks].items() if key not in ("pose", "cov")} == \
        {key: v for key, v in state.items() if key != "pose"}
    assert np.allclose(state["pose"][:2], front[ks, 1:3], atol=1e-6)
    assert math.cos(state["pose"][2] - front[ks, 3]) == pytest.approx(1.0, abs=1e-9)
    m = re.match(r"(\d+) scans \(\d+ malformed lines skipped\), scan-to-map front end \((\d+) matched, (\d+) on "
                 r"odometry\), gauss-newton pose graph: [\d.]+ scans/s \(process time\); loop closures (\d+) accepted "
                 r"of (\d+) candidates \(rejected: ([^)]*)\)", stdout)
    assert m, stdout
    assert [counters[c] for c in ("c-scans", "c-matched", "c-accepted", "c-candidates", "c-rejected")] == \
        [m[1], m[2], m[4], m[5], m[6]]
    assert counters["c-odometry"].split()[0] == m[3] and int(m[4]) > 0 and int(m[1]) == len(lines)
    _local_only(requests, url)


def test_a_live_stream_sends_at_most_max_record_rate_records_and_counts_the_rest(spec):
    """300 frames at ~400 fps: the stream sends the newest of each send and at most MAX_RECORD_RATE a
    second; every record it does not send is counted as skipped."""
    from fidtrack.markers.registry import Registry
    from fidtrack.vision.app.live import run_summary
    from fidtrack.vision.app.sources import Frame
    from fidtrack.vision.app.view.server import MAX_RECORD_RATE, STREAM_S, LiveView
    from fidtrack.vision.camera.model import CameraModel
    from fidtrack.vision.pipeline import Pipeline

    reg = Registry(spec)
    img = np.full((480, 640, 3), 128, np.uint8)
    res = Pipeline(reg, CameraModel.default(), "lowe", filter_name="dukf").process(img, 0.0)
    view = LiveView("127.0.0.1", 0, reg, {}, run_summary)
    sent = []
    th = threading.Thread(target=view.stream, args=(sent.append,))
    th.start()
    t0 = time.perf_counter()
    for n in range(1, 301):
        view.publish(Frame(img, n / 30, n - 1, str(n)), res, 0.0, None, n, 0, 0, res.counts)
        time.sleep(0.0025)
    elapsed = time.perf_counter() - t0
    time.sleep(2 * STREAM_S)  # the last send
    view.finish({})
    th.join(10)
    ids = [int(i) for i in re.findall(rb"event: record\nid: (\d+)", b"".join(sent))]
    assert ids[-1] == 300 and ids == sorted(set(ids))  # the newest sent, none twice
    assert len(ids) + view.records_skipped == 300
    per_send = round(MAX_RECORD_RATE * STREAM_S)
    assert len(ids) <= per_send * (elapsed / STREAM_S + 3), (len(ids), elapsed)  # measured 27 of 300 in 0.85 s
    assert view.records_skipped > 150  # measured 273 (a loop 3x slower would still skip 200)


def test_every_page_file_is_served_from_the_package_and_names_no_external_url():
    from importlib import resources

    from fidtrack.vision.app.view.server import STATIC

    names = {name for name, _ in STATIC.values()}
    assert {"formation.js", "slam.js", "view.js", "index.html", "view.css"} <= names
    page = resources.files("fidtrack.vision.app.view")
    html = page.joinpath("index.html").read_text()
    for name in names:
        text = page.joinpath(name).read_text()
        assert not re.search(r"(https?:)?//[a-z0-9.-]+\.[a-z]{2,}", text, re.I), name
        assert not re.search(r"\b(src|href)\s*=\s*[\"'](?!/)", text), name  # every src and href is this server's
        if name.endswith((".js", ".css")):
            assert f'"/{name}"' in html, name  # the page loads it
