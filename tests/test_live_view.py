"""``fidtrack live --serve``: the live view in a real browser over rendered frames, its endpoints against the
JSON lines the same run writes, the counters against the run's summary, a viewer that stops reading, and
bad addresses refused in one line (exit 2)."""

from __future__ import annotations

import importlib.util
import json
import re
import socket
import subprocess
import sys
import threading
import time
import urllib.request
import warnings
from pathlib import Path

import numpy as np
import pytest

from fidtrack.vision.app.cli import main
from fidtrack.vision.app.sources import Frame, SourceEnded
from fidtrack.vision.app.view.server import LiveView, is_loopback, parse_address
from fidtrack.vision.camera.model import CameraModel
from fidtrack.vision.errors import UsageError

ROOT = Path(__file__).resolve().parents[1]
VIEW = ROOT / "vision" / "app" / "view"


def _cdp():
    path = ROOT / "bench" / "chromium_cdp.py"
    spec = importlib.util.spec_from_file_location("chromium_cdp", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


CDP = _cdp()


def _blank_folder(path: Path, n: int = 3) -> Path:
    import cv2

    path.mkdir()
    for k in range(n):
        cv2.imwrite(str(path / f"{k / 30:.6f}.png"), np.full((480, 640), 128, np.uint8))
    return path


def test_addresses_are_read_as_host_and_port():
    assert parse_address("8080") == ("127.0.0.1", 8080)
    assert parse_address("0.0.0.0:0") == ("0.0.0.0", 0)
    assert parse_address("[::1]:9000") == ("::1", 9000)
    assert parse_address("localhost:1") == ("localhost", 1)
    for bad in ("http", "127.0.0.1:", "1:70000", ":80", "[::1]"):
        with pytest.raises(UsageError):
            parse_address(bad)
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost") and is_loopback("127.1.2.3")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.4")


def _one_line_exit_2(argv, capsys, needle):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and needle in err, err
    lines = [x for x in err.splitlines() if x.startswith("fidtrack")]
    assert len(lines) == 1, err


def test_a_port_in_use_and_a_bad_host_are_one_line_exit_2_and_leave_the_output_intact(tmp_path, capsys):
    src = _blank_folder(tmp_path / "frames")
    out = tmp_path / "kept.jsonl"
    out.write_text("earlier results\n")
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen(1)
    try:
        port = busy.getsockname()[1]
        # --force: past the check that refuses to overwrite a file live did not write; the port is taken before
        # the output is opened, so even a forced run leaves it as it was
        _one_line_exit_2(["live", "--source", str(src), "--out", str(out), "--force", "--serve", f"127.0.0.1:{port}"],
                         capsys, "the port is in use")
    finally:
        busy.close()
    assert out.read_text() == "earlier results\n"
    _one_line_exit_2(["live", "--source", str(src), "--out", str(out), "--force", "--serve",
                      "no-such-host.invalid:0"], capsys, "no such host")
    _one_line_exit_2(["live", "--source", str(src), "--serve", "127.0.0.1:http"], capsys, "the port must be a number")
    _one_line_exit_2(["live", "--source", str(src), "--serve", "0", "--pace", "0"], capsys, "--pace must be > 0")
    assert out.read_text() == "earlier results\n"


def test_a_non_loopback_host_warns_once_and_the_view_stops_with_the_run(tmp_path, capsys):
    src = _blank_folder(tmp_path / "frames")
    assert main(["live", "--source", str(src), "--serve", "0.0.0.0:0"]) == 0
    err = capsys.readouterr().err
    assert err.count("anyone on that network can watch") == 1
    (url,) = re.findall(r"the live view is at (http://\S+)", err)
    with pytest.raises(OSError):  # stopped with the run: nothing listens there any more
        urllib.request.urlopen(url.replace("0.0.0.0", "127.0.0.1") + "state", timeout=2)


def _pipeline_result(spec):
    from fidtrack.markers.registry import Registry
    from fidtrack.vision.pipeline import Pipeline

    reg = Registry(spec)
    pipe = Pipeline(reg, CameraModel.default(), "lowe", filter_name="dukf")
    img = np.full((480, 640, 3), 128, np.uint8)
    return reg, img, pipe.process(img, 0.0)


def test_frames_a_viewer_does_not_take_are_skipped_and_counted(spec):
    from fidtrack.vision.app.live import run_summary

    reg, img, res = _pipeline_result(spec)
    view = LiveView("127.0.0.1", 0, reg, {}, run_summary)
    try:
        for n in range(1, 6):
            view.publish(Frame(img, n / 30, n - 1, str(n)), res, 0.0, None, n, 0, 0, res.counts)
        body, seq, index = view.jpeg()
        assert body[:2] == b"\xff\xd8" and seq == 5 and index == 4  # the latest, as a JPEG
        for n in range(6, 10):
            view.publish(Frame(img, n / 30, n - 1, str(n)), res, 0.0, None, n, 0, 0, res.counts)
        view.publish(Frame(None, 10 / 30, 9, "10", error="bad"), None, 0.0, None, 10, 0, 1, res.counts)
        body, seq, _ = view.jpeg(after=5)
        assert seq == 9  # the unreadable frame 10 has no image to show
        assert (view.frames_shown, view.frames_skipped) == (2, 3)  # frames 6, 7, 8 never shown
        assert view.jpeg(after=9)[1] == 9  # no newer frame: the latest after the wait
        assert view.record(view._latest) == {"frame": 9, "t": 10 / 30, "name": "10", "ok": False, "error": "bad",
                                             "timings_ms": {"image_decode": 0.0}}
    finally:
        view.finish({})


class _Log:
    """A log that says when the live view's address was printed."""

    def __init__(self):
        self.text, self.ready = "", threading.Event()

    def write(self, s):
        self.text += s
        if "http://" in s:
            self.ready.set()

    def flush(self):
        pass


class _Gated:
    """Blank frames; the first read waits until ``go`` is set (the test's viewer is in place)."""

    def __init__(self, n):
        self.n, self.i, self.go = n, 0, threading.Event()

    def read(self):
        if self.i == 0:
            assert self.go.wait(30)
            self.t_first = time.monotonic()  # after the warm-up (a cold start compiles the kernels first)
        if self.i >= self.n:
            raise SourceEnded
        self.i += 1
        return Frame(np.full((480, 640), 128, np.uint8), self.i / 30, self.i - 1, str(self.i))

    def close(self):
        pass


def test_a_viewer_that_stops_reading_does_not_stall_the_loop_and_the_server_is_read_only(spec):
    from fidtrack.vision.app.live import run_live

    src, log = _Gated(150), _Log()
    out = {}
    th = threading.Thread(target=lambda: out.update(s=run_live(src, CameraModel.default(), spec, log=log,
                                                               serve=("127.0.0.1", 0))))
    th.start()
    assert log.ready.wait(WAIT_S), f"no view address in {WAIT_S:.0f} s: {log.text}"
    url = re.search(r"(http://\S+)", log.text).group(1)
    host, port = url[len("http://"):].rstrip("/").split(":")
    stalled = []
    for path in ("/stream", "/frame.jpg?after=1000000"):  # ask, then never read a byte
        s = socket.socket()
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1024)
        s.connect((host, int(port)))
        s.sendall(f"GET {path} HTTP/1.1\r\nHost: x\r\n\r\n".encode())
        stalled.append(s)
    req = urllib.request.Request(url + "state", method="POST", data=b"{}")
    with pytest.raises(urllib.error.HTTPError) as e:  # nothing changes the run
        urllib.request.urlopen(req, timeout=5)
    assert e.value.code == 501
    with pytest.raises(urllib.error.HTTPError) as e:
        urllib.request.urlopen(url + "etc/passwd", timeout=5)
    assert e.value.code == 404
    src.go.set()
    th.join(WAIT_S)
    took = time.monotonic() - src.t_first  # from the first frame read: the compile of a cold start is not the loop's
    for s in stalled:
        s.close()
    assert not th.is_alive() and out["s"]["frames"] == 150
    assert took < 30, took  # 150 blank frames; the end waits at most END_WAIT_S for the stalled stream


def test_the_page_and_its_scripts_name_no_external_url():
    for name in ("index.html", "view.js", "view.css"):
        text = (VIEW / name).read_text()
        assert not re.search(r"(https?:)?//[a-z0-9.-]+\.[a-z]{2,}", text, re.I), name
        assert not re.search(r"\b(src|href)\s*=\s*[\"'](?!/)", text), name  # every src and href is this server's


@pytest.fixture(scope="module")
def rendered_run(tmp_path_factory, renderer, spec):
    """A rendered leader-follower run (2 s, 61 frames at 30 Hz) as a folder of frames named by their times."""
    from fidtrack.vision.app.rendered_measurements import RenderedMeasurements
    from fidtrack.vision.app.track_run import run_track
    from fidtrack.vision.track.scenarios import load_scenario

    base = tmp_path_factory.mktemp("view")
    cam = CameraModel.default()
    with warnings.catch_warnings():  # a 2 s run has no "late" part for track's own scores: not what is tested here
        warnings.simplefilter("ignore", RuntimeWarning)
        run_track(load_scenario("standard").with_(duration=2.0), base / "trk", ("dukf",),
                  source=RenderedMeasurements(renderer, cam, spec, save_dir=base / "frames"), plots=False)
    return base / "frames"


#: how long the browser test waits for a state it reads (s): a cold start compiles the numba kernels first
#: (~50 s on this machine, more with the other core busy)
WAIT_S = 240.0

#: the index of the frame the page shows, once it also has a record (null before)
SHOWN = ("(() => { const v = window.fidtrackView, f = document.getElementById('frame'), i = f && f.dataset.frame;"
         " return v && v.latest && document.getElementById('robot-0') && i !== undefined ? i : null; })()")


def _frame_png(png: bytes, rect: dict) -> np.ndarray:
    import cv2

    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_GRAYSCALE)
    x, y, w, h = (int(round(rect[k])) for k in ("x", "y", "width", "height"))
    return img[y:y + h, x:x + w].astype(float)


@pytest.mark.skipif(CDP.chromium() is None, reason="no Chromium on this machine (Debian: apt-get install chromium)")
def test_live_view_in_headless_chromium(rendered_run, tmp_path):
    """The page over a run of rendered frames (played at 0.2x their rate, so the run lasts ~10 s, time for a
    slow browser start): the frame changes between two screenshots a second apart; the latest e12 it plots
    and writes is the JSON line's of the frame it names, and ``/state`` is that frame's JSON line; its
    counters at the end are the summary's; every request it made went to its own server."""
    out = tmp_path / "live.jsonl"
    p = subprocess.Popen([sys.executable, "-m", "fidtrack.vision.app.cli", "live", "--source", str(rendered_run),
                          "--serve", "127.0.0.1:0", "--pace", "0.2", "--out", str(out)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    err = ""
    t0 = time.monotonic()
    while "the live view is at" not in err and time.monotonic() - t0 < WAIT_S and p.poll() is None:
        err += p.stderr.readline()
    m = re.search(r"the live view is at (http://127\.0\.0\.1:\d+/) ", err)
    assert m, f"no view address printed in {time.monotonic() - t0:.0f} s: {err}"
    url = m.group(1)
    threading.Thread(target=p.stderr.read, daemon=True).start()  # keep the pipe drained
    c = CDP.Chromium()
    try:
        c.goto(url)
        a_index = int(c.wait_for(SHOWN, "a first frame and its record", WAIT_S))
        rect = c.js("(() => { const r = document.getElementById('frame').getBoundingClientRect();"
                    " return {x: r.x, y: r.y, width: r.width, height: r.height}; })()")
        a = _frame_png(c.screenshot(), rect)
        c.pump(1.0)  # a second apart, and a newer frame drawn
        b_index = int(c.wait_for(f"(() => {{ const i = {SHOWN}; return i !== null && Number(i) > {a_index} ? i : null; }})()",
                                f"a frame after {a_index}", WAIT_S))
        b = _frame_png(c.screenshot(), rect)
        assert a.shape[0] > 200
        assert b_index > a_index and np.abs(a - b).mean() > 0.05, (a_index, b_index, np.abs(a - b).mean())
        page = c.js("(() => { const v = window.fidtrackView, pts = v.points(0, 'e12'), last = pts[pts.length - 1];"
                    " return {frame: Number(document.getElementById('robot-0').dataset.frame),"
                    " z: document.getElementById('r0-e12-z').textContent,"
                    " x: document.getElementById('r0-e12-x').textContent, plotted: last}; })()")
        state = json.load(urllib.request.urlopen(url + "state", timeout=5))
        c.wait_for("document.getElementById('status')?.textContent === 'the run ended'", "the run's end", WAIT_S)
        counters = c.js("Object.fromEntries([...document.querySelectorAll('#counters td.v')]"
                        ".map((td) => [td.id, td.textContent]))")
        requests = list(c.requests)
    finally:
        c.close()
    stdout, _ = p.communicate(timeout=WAIT_S)
    assert p.returncode == 0
    lines = {r["frame"]: r for r in map(json.loads, out.read_text().splitlines())}
    # the page's latest e12, written and plotted, is the JSON line's of that frame (4 decimals shown)
    rec = lines[page["frame"]]["robots"][0]
    assert page["z"] == f"{rec['measurement']['z'][0]:.4f}" and page["x"] == f"{rec['filter']['x'][0]:.4f}"
    assert page["plotted"]["frame"] == page["frame"]
    assert page["plotted"]["z"] == pytest.approx(rec["measurement"]["z"][0], abs=1e-12)
    assert page["plotted"]["x"] == pytest.approx(rec["filter"]["x"][0], abs=1e-12)
    assert state == lines[state["frame"]]  # /state: exactly the JSON line
    # the counters at the end are the summary's
    summary = stdout.strip().splitlines()[-1]
    m = re.match(r"live: (\d+) frames \((\d+) with a robot, (\d+) unreadable\), [\d.]+ fps, \d+ retried reads, "
                 r"(\d+) failed solves, (\d+) gated and (\d+) re-locked measurements, (\d+) refused, (\d+) Joseph-form "
                 r"updates, filter resets: ([^;]+);", summary)
    assert m, summary
    assert [counters[k] for k in ("c-frames", "c-frames-with-robot", "c-unreadable", "c-failed", "c-gated",
                                  "c-relocked", "c-refused", "c-joseph", "c-resets")] == list(m.groups())
    assert int(counters["c-frames"]) == len(lines) == len(list(rendered_run.iterdir()))
    roi = re.search(r"regions of interest: (\d+) frames searched in ROIs, (\d+) whole, (\d+) reduced-resolution "
                    r"scans, (\d+) fall-backs", summary)
    assert counters["c-roi"] == f"{roi[1]} / {roi[2]} / {roi[3]}" and counters["c-fallbacks"].split()[0] == roi[4]
    assert int(counters["c-shown"]) >= 2 and int(counters["c-shown"]) + int(counters["c-skipped"]) <= len(lines)
    # no request left the machine: every URL the page asked for is its own server's
    assert requests and all(u.startswith(url) or u.startswith("blob:" + url.rstrip("/")) for u in requests), \
        sorted(set(requests))


def test_a_failed_encode_a_bad_after_and_head_stream_are_answered_as_such(spec, monkeypatch):
    """Against a running view, by plain requests: a frame cv2.imencode refuses is a 500 with the reason,
    counted once in ``/run``; a malformed ``?after=`` a 400 with the reason; ``HEAD /stream`` the headers
    only (the connection closes at once rather than streaming the run's records)."""
    import cv2

    from fidtrack.vision.app.live import run_summary

    reg, img, res = _pipeline_result(spec)
    view = LiveView("127.0.0.1", 0, reg, {}, run_summary)
    try:
        for n in range(1, 4):
            view.publish(Frame(img, n / 30, n - 1, str(n)), res, 0.0, None, n, 0, 0, res.counts)
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(view.url + "frame.jpg?after=three", timeout=5)
        assert e.value.code == 400 and "'three'" in json.load(e.value)["error"]
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(view.url + "frame.jpg?after=", timeout=5)
        assert e.value.code == 400
        monkeypatch.setattr(cv2, "imencode", lambda *a, **k: (False, None))
        for _ in range(2):  # the same frame asked twice: counted once
            with pytest.raises(urllib.error.HTTPError) as e:
                urllib.request.urlopen(view.url + "frame.jpg", timeout=5)
            assert e.value.code == 500 and "frame 2 could not be encoded" in json.load(e.value)["error"]
        counts = json.load(urllib.request.urlopen(view.url + "run", timeout=5))["view"]
        assert counts["frames_unencodable"] == 1 and counts["frames_shown"] == 0
        monkeypatch.undo()
        view.publish(Frame(img, 4 / 30, 3, "4"), res, 0.0, None, 4, 0, 0, res.counts)
        body = urllib.request.urlopen(view.url + "frame.jpg", timeout=5).read()
        assert body[:2] == b"\xff\xd8" and view.frames_shown == 1  # the next frame encodes again
        s = socket.create_connection(("127.0.0.1", view.port), timeout=5)
        s.sendall(b"HEAD /stream HTTP/1.1\r\nHost: x\r\n\r\n")
        got = b""
        while chunk := s.recv(4096):  # the server closes after the headers (socket.timeout if it streamed)
            got += chunk
        s.close()
        head, _, body = got.partition(b"\r\n\r\n")
        assert head.startswith(b"HTTP/1.1 200") and b"text/event-stream" in head and body == b"", got
    finally:
        view.finish({})
