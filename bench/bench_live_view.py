"""What the live view costs the loop: ``fidtrack live``'s per-frame time with and without ``--serve``.

One process, the same rendered frames (the ``standard`` scenario at 640x480, held in memory so no disk read
differs between runs), the same loop (:func:`fidtrack.vision.app.live.run_live`). Three kinds of run,
interleaved ``--repeats`` times so a slow spell of the machine falls on every kind:

* **plain**: no ``--serve``;
* **viewer**: ``--serve 127.0.0.1:0`` with a viewer attached: a separate process (as a browser is) that reads
  the record stream and fetches ``/frame.jpg?after=SEQ`` as fast as the server gives frames, so the server
  draws the overlay and encodes a JPEG for every frame it can;
* **stalled**: ``--serve`` with a viewer that asks for the stream and a frame and then never reads a byte.

The per-frame loop time is the time between two reads of the source (everything the loop does for one
frame). Printed: the median per kind, the ratios to plain (target <= 1.05), what the viewer received (frames,
records) and what the server counted as skipped, and whether each run ended (a stalled viewer must not
stall it).

    python bench/bench_live_view.py [--frames 150] [--repeats 3]
    python bench/bench_live_view.py --screenshot docs/images/live_view.png   # the page, for docs/commands.md
"""

from __future__ import annotations

import argparse
import re
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

VIEWER = r"""
import http.client, sys, threading
host, port = sys.argv[1], int(sys.argv[2])
got = {"frames": 0, "records": 0}
def frames():
    seq = -1
    c = http.client.HTTPConnection(host, port, timeout=10)
    while True:
        try:
            c.request("GET", f"/frame.jpg?after={seq}")
            r = c.getresponse()
            body = r.read()
        except Exception:
            return
        if r.status == 200:
            s = int(r.getheader("X-Fidtrack-Seq"))
            got["frames"] += s != seq
            seq = s
c = http.client.HTTPConnection(host, port, timeout=30)
c.request("GET", "/stream")
r = c.getresponse()
print("ready", flush=True)
threading.Thread(target=frames, daemon=True).start()
while True:
    line = r.readline()
    if not line or line.startswith(b"event: end"):
        break
    got["records"] += line.startswith(b"event: record")
print(got["frames"], got["records"], flush=True)
"""


class MemorySource:
    """The frames in memory; the time of every read is kept (the per-frame loop time is their difference).
    The first read waits for ``go``."""

    def __init__(self, frames):
        self.frames, self.i, self.reads, self.cpu, self.go = frames, 0, [], [], threading.Event()

    def read(self):
        from fidtrack.vision.app.sources import Frame, SourceEnded

        if self.i == 0:
            self.go.wait(120)
        self.reads.append(time.perf_counter())
        self.cpu.append(time.thread_time())  # the loop thread's own CPU time: blind to a busy machine's pauses
        if self.i >= len(self.frames):
            raise SourceEnded
        t, img = self.frames[self.i]
        self.i += 1
        return Frame(img, t, self.i - 1, f"{self.i - 1:06d}")

    def close(self):
        pass


class Log:
    def __init__(self):
        self.text, self.url = "", threading.Event()

    def write(self, s):
        self.text += s
        if "http://" in s:
            self.url.set()

    def flush(self):
        pass


def render_frames(n: int):
    from fidtrack.vision.app.sources import RenderSource

    src = RenderSource("standard")
    out = []
    try:
        for _ in range(n):
            f = src.read()
            out.append((f.t, f.image))
    finally:
        src.close()
    return out


def one_run(frames, kind: str, spec, cam) -> dict:
    from fidtrack.vision.app.live import run_live

    src, log = MemorySource(frames), Log()
    res, viewer, stalled = {}, None, []
    serve = None if kind == "plain" else ("127.0.0.1", 0)
    th = threading.Thread(target=lambda: res.update(s=run_live(src, cam, spec, log=log, serve=serve,
                                                               odometry=(np.zeros(1), np.zeros((1, 2))))))
    th.start()
    if serve is not None:
        assert log.url.wait(60)
        host, port = re.search(r"http://([\d.]+):(\d+)/", log.text).groups()
        if kind == "viewer":
            viewer = subprocess.Popen([sys.executable, "-c", VIEWER, host, port], stdout=subprocess.PIPE, text=True)
            assert viewer.stdout.readline().strip() == "ready"
        else:
            for path in ("/stream", "/frame.jpg?after=1000000000"):
                s = socket.socket()
                s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1024)
                s.connect((host, int(port)))
                s.sendall(f"GET {path} HTTP/1.1\r\nHost: x\r\n\r\n".encode())
                stalled.append(s)
    t0 = time.perf_counter()
    src.go.set()
    th.join(600)
    out = {"ended": not th.is_alive(), "wall_s": time.perf_counter() - t0,
           "loop_ms": 1000 * np.diff(np.array(src.reads[:len(frames)])),
           "cpu_ms": 1000 * np.diff(np.array(src.cpu[:len(frames)]))}
    if viewer is not None:
        got = viewer.communicate(timeout=60)[0].split()
        out["viewer_frames"], out["viewer_records"] = int(got[0]), int(got[1])
    for s in stalled:
        s.close()
    return out


def costs(frames, spec, cam) -> None:
    """What the server does for a frame a viewer takes, timed on these frames (median ms): the overlay, the
    JPEG, and a record's ``to_record`` + ``json.dumps``."""
    import json

    import cv2

    from fidtrack.markers.registry import Registry
    from fidtrack.vision.app.annotate import annotate_result
    from fidtrack.vision.app.view.server import JPEG_QUALITY
    from fidtrack.vision.pipeline import Pipeline

    reg = Registry(spec)
    pipe = Pipeline(reg, cam, "lowe", filter_name="dukf", roi=True, rescale_camera=True)
    t = {"overlay": [], "jpeg": [], "record": []}
    for k, (ts, img) in enumerate(frames[:60]):
        res = pipe.process(img, ts)
        t0 = time.perf_counter()
        out = annotate_result(img, res, reg)
        t1 = time.perf_counter()
        cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
        t2 = time.perf_counter()
        json.dumps(res.to_record(k, str(k), 0.0))
        t3 = time.perf_counter()
        for key, v in zip(t, (t1 - t0, t2 - t1, t3 - t2)):
            t[key].append(1000 * v)
    print("the server's work, median ms: " + ", ".join(f"{k} {np.median(v):.2f}" for k, v in t.items()))
    return {k: float(np.median(v)) for k, v in t.items()}


def screenshot(path: Path, n: int) -> None:
    """The page over a paced run of ``n`` rendered frames, 4 s in, as a PNG at ``path``."""
    import cv2

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from chromium_cdp import Chromium

    with tempfile.TemporaryDirectory() as d:
        for t, img in render_frames(n):
            cv2.imwrite(str(Path(d) / f"{t:012.6f}.png"), img)
        p = subprocess.Popen([sys.executable, "-m", "fidtrack.vision.app.cli", "live", "--source", d, "--serve",
                              "127.0.0.1:0", "--pace", "0.5"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                             text=True)
        err = ""
        while "the live view is at" not in err:
            err += p.stderr.readline()
        url = re.search(r"(http://\S+/) ", err).group(1)
        threading.Thread(target=p.stderr.read, daemon=True).start()
        c = Chromium(1400, 1180)
        try:
            c.goto(url)
            c.pump(4.0)
            h = c.js("document.documentElement.scrollHeight")
            png = c.screenshot({"x": 0, "y": 0, "width": 1400, "height": h})
        finally:
            c.close()
        p.wait(timeout=120)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(png)
    print(f"wrote {path} (the page of fidtrack live --serve over {n} rendered frames, 4 s in)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--screenshot", type=Path, default=None, metavar="PNG",
                    help="instead: a screenshot of the page over a paced run (docs/images/live_view.png)")
    a = ap.parse_args(argv)
    if a.screenshot is not None:
        screenshot(a.screenshot, a.frames)
        return 0
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from record import Results

    res = Results(__file__)
    res.measures("fidtrack.vision.app.view.server")
    from fidtrack.markers.structure import load_structure
    from fidtrack.vision.camera.model import CameraModel

    frames = render_frames(a.frames)
    spec, cam = load_structure(), CameraModel.default()
    h, w = frames[0][1].shape[:2]
    print(f"{len(frames)} rendered frames of the standard scenario at {w}x{h}, {a.repeats} repeats per kind, "
          "interleaved")
    for k, v in costs(frames, spec, cam).items():
        res.figure(f"server_{k}_ms", v, f"the server's work per frame taken: {k}, median", unit="ms", fmt="{:.2f}",
                   kind="timing")
    res.figure("frames", len(frames), "rendered frames per run", fmt="{:d}")
    res.figure("repeats", a.repeats, "repeats per kind", fmt="{:d}")
    kinds = ("plain", "viewer", "stalled")
    runs = {k: [] for k in kinds}
    one_run(frames[:20], "plain", spec, cam)  # warm-up (compiled kernels, caches)
    for r in range(a.repeats):
        for k in (kinds if r % 2 == 0 else kinds[::-1]):
            runs[k].append(one_run(frames, k, spec, cam))
    med = {k: float(np.median(np.concatenate([x["loop_ms"] for x in runs[k]]))) for k in kinds}
    cpu = {k: float(np.median(np.concatenate([x["cpu_ms"] for x in runs[k]]))) for k in kinds}
    # each repeat's runs follow one another within seconds: their ratio sees the same machine
    pair = {k: float(np.median([np.median(x["loop_ms"]) / np.median(p["loop_ms"])
                                for x, p in zip(runs[k], runs["plain"])])) for k in kinds}
    for k in kinds:
        ended = all(x["ended"] for x in runs[k])
        extra = ""
        if k == "viewer":
            fr = sum(x["viewer_frames"] for x in runs[k])
            rec = sum(x["viewer_records"] for x in runs[k])
            extra = (f"; the viewer received {fr} of {a.repeats * len(frames)} frames as JPEG (the rest skipped) "
                     f"and {rec} records")
        print(f"{k:8s} median per-frame loop time {med[k]:7.2f} ms, ratio to plain {med[k] / med['plain']:.3f} "
              f"(median of the repeats' ratios {pair[k]:.3f}); the loop thread's CPU {cpu[k]:.2f} ms a frame, "
              f"ratio {cpu[k] / cpu['plain']:.3f}; runs ended: {ended}; wall "
              f"{np.mean([x['wall_s'] for x in runs[k]]):.2f} s per run{extra}")
        res.figure(f"{k}_ms", med[k], f"{k}: median per-frame loop time", unit="ms", fmt="{:.2f}", kind="timing")
        res.figure(f"{k}_cpu_ms", cpu[k], f"{k}: the loop thread's CPU per frame, median", unit="ms", fmt="{:.2f}",
                   kind="timing")
        res.figure(f"{k}_ended", str(ended), f"{k}: every run ended")
        if k != "plain":
            res.figure(f"{k}_ratio", med[k] / med["plain"], f"{k}: median loop time over plain's", fmt="{:.3f}",
                       kind="ratio", noise=0.15, **({"target": 1.05, "op": "<="} if k == "viewer" else {}))
            res.figure(f"{k}_pair_ratio", pair[k], f"{k}: the median of the repeats' ratios to plain", fmt="{:.3f}",
                       kind="ratio", noise=0.15)
            res.figure(f"{k}_cpu_ratio", cpu[k] / cpu["plain"], f"{k}: the loop thread's CPU over plain's",
                       fmt="{:.3f}", kind="ratio", noise=0.15)
        if k == "viewer":
            res.figure("viewer_frames", fr, "frames the viewer received as JPEG, all repeats", fmt="{:d}",
                       kind="timing")
            res.figure("viewer_offered", a.repeats * len(frames), "frames the loop ran, all repeats", fmt="{:d}")
            res.figure("viewer_records", rec, "records the viewer received, all repeats", fmt="{:d}", kind="timing")
    try:
        load = " ".join(open("/proc/loadavg").read().split()[:3])
    except OSError:
        load = "?"
    print(f"load average {load} on {__import__('os').cpu_count()} cores (a loaded machine: compare the two stalled "
          "and plain ratios, which differ by noise alone)")
    ok = med["viewer"] / med["plain"] <= 1.05 and all(x["ended"] for k in kinds for x in runs[k])
    print(f"target (viewer / plain <= 1.05, every run ended): {'met' if ok else 'not met'}")
    res.figure("target", "met" if ok else "not met", "viewer / plain <= 1.05 and every run ended")
    res.write()
    return 0


if __name__ == "__main__":
    sys.exit(main())
