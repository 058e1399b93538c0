"""What the live view costs the loop: ``fidtrack live``'s per-frame time with and without ``--serve``.

One process, the same rendered frames (the ``standard`` scenario at 640x480, held in memory so no disk read
differs between runs), the same loop (:func:`fidtrack.vision.app.live.run_live`). Three kinds of run,
interleaved ``--repeats`` times in a mirrored order so a slow spell of the machine falls on every kind
(:func:`measure`):

* **plain**: no ``--serve``;
* **viewer**: ``--serve 127.0.0.1:0`` with a viewer attached: a separate process (as a browser is) that reads
  the record stream and fetches ``/frame.jpg?after=SEQ`` as fast as the server gives frames, so the server
  draws the overlay and encodes a JPEG for every frame it can;
* **stalled**: ``--serve`` with a viewer that asks for the stream and a frame and then never reads a byte.

The per-frame loop time is the time between two reads of the source (everything the loop does for one
frame). Printed: the median per kind, the ratios to plain (target <= 1.05) with their spread over the
repeats (quartiles, range, a bootstrap 90 % interval of the median), the same for the loop thread's CPU
time, what the viewer received (frames, records), whether each run ended (a stalled viewer must not stall
it) and the load average before and after.

    python bench/bench_live_view.py [--frames 150] [--repeats 5]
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
import http.client, sys, threading, time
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
c0 = time.process_time()
threading.Thread(target=frames, daemon=True).start()
while True:
    line = r.readline()
    if not line or line.startswith(b"event: end"):
        break
    got["records"] += line.startswith(b"event: record")
print(got["frames"], got["records"], time.process_time() - c0, flush=True)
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
    c0 = time.process_time()
    src.go.set()
    th.join(600)
    c1 = time.process_time()
    loop_cpu = src.cpu[-1] - src.cpu[0]
    out = {"ended": not th.is_alive(), "wall_s": time.perf_counter() - t0,
           "loop_ms": 1000 * np.diff(np.array(src.reads[:len(frames)])),
           "cpu_ms": 1000 * np.diff(np.array(src.cpu[:len(frames)])),
           # the process's CPU time but the loop thread's: the server's threads (and the loop's start and end)
           "others_cpu_ms": 1000 * max(0.0, (c1 - c0) - loop_cpu) / len(frames)}
    if viewer is not None:
        got = viewer.communicate(timeout=60)[0].split()
        out["viewer_frames"], out["viewer_records"] = int(got[0]), int(got[1])
        out["viewer_cpu_ms"] = 1000 * float(got[2]) / len(frames)  # its CPU from "ready" on, on the loop's machine
    for s in stalled:
        s.close()
    return out


def costs(frames, spec, cam) -> dict:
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


KINDS = ("plain", "viewer", "stalled")


def _spread(x, seed: int = 0) -> dict:
    """The median of ``x``, its quartiles, its range and a bootstrap 90 % interval of the median."""
    x = np.asarray(x, float)
    rng = np.random.default_rng(seed)
    boot = np.median(rng.choice(x, size=(2000, len(x))), axis=1) if len(x) > 1 else x
    return {"median": float(np.median(x)), "q25": float(np.percentile(x, 25)), "q75": float(np.percentile(x, 75)),
            "min": float(x.min()), "max": float(x.max()), "ci90": [float(np.percentile(boot, 5)),
                                                                  float(np.percentile(boot, 95))], "n": len(x)}


def load_average() -> list[float] | None:
    try:
        return [float(v) for v in open("/proc/loadavg").read().split()[:3]]
    except OSError:
        return None


def measure(frames, spec, cam, repeats: int) -> dict:
    """The loop's per-frame time of each kind, interleaved so that a busy machine's slow spells fall on every
    kind alike, and the ratios to plain with their spread.

    Each repeat runs the kinds in a mirrored order, ``plain viewer stalled stalled viewer plain`` (the next
    repeat starting from the other end), so each kind's two runs are centred on the same moment and a
    drift of the machine's load within the repeat cancels. A repeat's ratio for a kind is the mean of its two
    runs' median per-frame times over the mean of plain's two; the result is the median of the repeats'
    ratios, their quartiles and range, and a bootstrap 90 % interval of that median: a ratio whose interval
    holds 1.0 is not told apart from no cost. The loop thread's own CPU time (``time.thread_time``, blind to
    the time it waits for the interpreter's lock or for a core) is paired the same way.

    Returns
    -------
    dict
        ``median_ms`` (per kind, over every frame of every run), ``ratio`` and ``cpu_ratio`` (per kind:
        :func:`_spread` of the repeats' ratios), ``ended`` (per kind: every run ended), ``viewer`` (frames
        and records the viewer received, out of ``frames_offered``, and ``cpu_ms`` the viewer process's CPU
        time per frame while the run goes: on this machine, not a laptop's, it takes a core's time from the
        loop),
        ``wall_s`` (per kind, mean per run), ``cpu_ms`` (per kind, the loop thread's CPU per frame, median),
        ``others_cpu_ms`` (per kind, the median over its runs of the CPU time of the process's other threads
        than the loop's, per frame: the server's own work, which a busy machine does not inflate),
        ``load_before`` / ``load_after`` (the load average).
    """
    load0 = load_average()
    runs = {k: [] for k in KINDS}
    order = KINDS + KINDS[::-1]
    one_run(frames[:20], "plain", spec, cam)  # warm-up (compiled kernels, caches)
    one_run(frames[:20], "viewer", spec, cam)
    ratio = {k: [] for k in KINDS}
    cpu = {k: [] for k in KINDS}
    for r in range(repeats):
        got = {k: [] for k in KINDS}
        for k in (order if r % 2 == 0 else order[::-1]):
            x = one_run(frames, k, spec, cam)
            got[k].append(x)
            runs[k].append(x)
        base = np.mean([np.median(x["loop_ms"]) for x in got["plain"]])
        base_cpu = np.mean([np.median(x["cpu_ms"]) for x in got["plain"]])
        for k in KINDS:
            ratio[k].append(np.mean([np.median(x["loop_ms"]) for x in got[k]]) / base)
            cpu[k].append(np.mean([np.median(x["cpu_ms"]) for x in got[k]]) / base_cpu)
    return {"median_ms": {k: float(np.median(np.concatenate([x["loop_ms"] for x in runs[k]]))) for k in KINDS},
            "ratio": {k: _spread(ratio[k]) for k in KINDS}, "cpu_ratio": {k: _spread(cpu[k]) for k in KINDS},
            "ended": {k: all(x["ended"] for x in runs[k]) for k in KINDS},
            "viewer": {"frames": sum(x["viewer_frames"] for x in runs["viewer"]),
                       "records": sum(x["viewer_records"] for x in runs["viewer"]),
                       "frames_offered": len(runs["viewer"]) * len(frames),
                       "cpu_ms": float(np.median([x["viewer_cpu_ms"] for x in runs["viewer"]]))},
            "wall_s": {k: float(np.mean([x["wall_s"] for x in runs[k]])) for k in KINDS},
            "cpu_ms": {k: float(np.median(np.concatenate([x["cpu_ms"] for x in runs[k]]))) for k in KINDS},
            "others_cpu_ms": {k: float(np.median([x["others_cpu_ms"] for x in runs[k]])) for k in KINDS},
            "repeats": repeats, "load_before": load0, "load_after": load_average()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--repeats", type=int, default=5)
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
    print(f"{len(frames)} rendered frames of the standard scenario at {w}x{h}, {a.repeats} repeats of the kinds "
          "in a mirrored order (plain viewer stalled stalled viewer plain)")
    for k, v in costs(frames, spec, cam).items():
        res.figure(f"server_{k}_ms", v, f"the server's work per frame taken: {k}, median", unit="ms", fmt="{:.2f}",
                   kind="timing")
    res.figure("frames", len(frames), "rendered frames per run", fmt="{:d}")
    res.figure("repeats", a.repeats, "repeats of the mirrored order", fmt="{:d}")
    m = measure(frames, spec, cam, a.repeats)
    for k in KINDS:
        q, c = m["ratio"][k], m["cpu_ratio"][k]
        extra = ""
        if k == "viewer":
            v = m["viewer"]
            extra = (f"; the viewer received {v['frames']} of {v['frames_offered']} frames as JPEG (the rest "
                     f"skipped) and {v['records']} records, its own CPU {v['cpu_ms']:.3f} ms a frame (on the loop's "
                     "machine)")
        print(f"{k:8s} median per-frame loop time {m['median_ms'][k]:7.2f} ms; ratio to plain {q['median']:.3f} "
              f"(quartiles {q['q25']:.3f}-{q['q75']:.3f}, range {q['min']:.3f}-{q['max']:.3f}, 90 % interval of the "
              f"median {q['ci90'][0]:.3f}-{q['ci90'][1]:.3f}, {q['n']} repeats); the loop thread's CPU ratio "
              f"{c['median']:.3f} ({c['ci90'][0]:.3f}-{c['ci90'][1]:.3f}); runs ended: {m['ended'][k]}; wall "
              f"{m['wall_s'][k]:.2f} s per run; the other threads' CPU {m['others_cpu_ms'][k]:.3f} ms a frame{extra}")
    fmt = lambda v: " ".join(f"{x:.2f}" for x in v) if v else "?"  # noqa: E731
    print(f"load average {fmt(m['load_before'])} before, {fmt(m['load_after'])} after, on "
          f"{__import__('os').cpu_count()} cores (a loaded machine: the stalled and plain ratios differ by noise "
          "and by the server's idle wake-ups alone)")
    ok = m["ratio"]["viewer"]["median"] <= 1.05 and all(m["ended"].values())
    print(f"target (viewer / plain <= 1.05, every run ended): {'met' if ok else 'not met'} (the median of the "
          f"repeats' ratios; its 90 % interval {m['ratio']['viewer']['ci90'][0]:.3f}-"
          f"{m['ratio']['viewer']['ci90'][1]:.3f})")
    for k in KINDS:
        res.figure(f"{k}_ms", m["median_ms"][k], f"{k}: median per-frame loop time", unit="ms", fmt="{:.2f}",
                   kind="timing")
        res.figure(f"{k}_cpu_ms", m["cpu_ms"][k], f"{k}: the loop thread's CPU per frame, median", unit="ms",
                   fmt="{:.2f}", kind="timing")
        res.figure(f"{k}_others_cpu_ms", m["others_cpu_ms"][k], f"{k}: the other threads' CPU per frame",
                   unit="ms", fmt="{:.3f}", kind="timing")
        res.figure(f"{k}_ended", str(m["ended"][k]), f"{k}: every run ended")
        if k != "plain":
            q = m["ratio"][k]
            res.figure(f"{k}_ratio", q["median"], f"{k}: the median of the repeats' loop-time ratios to plain",
                       fmt="{:.3f}", kind="ratio", noise=0.15, **({"target": 1.05, "op": "<="} if k == "viewer" else {}))
            res.figure(f"{k}_ratio_lo", q["ci90"][0], f"{k}: that median's 90 % interval, low", fmt="{:.3f}",
                       kind="timing")
            res.figure(f"{k}_ratio_hi", q["ci90"][1], f"{k}: that median's 90 % interval, high", fmt="{:.3f}",
                       kind="timing")
            res.figure(f"{k}_cpu_ratio", m["cpu_ratio"][k]["median"], f"{k}: the loop thread's CPU over plain's",
                       fmt="{:.3f}", kind="ratio", noise=0.15)
    v = m["viewer"]
    res.figure("viewer_frames", v["frames"], "frames the viewer received as JPEG, all repeats", fmt="{:d}", kind="timing")
    res.figure("viewer_offered", v["frames_offered"], "frames the loop ran beside the viewer, all repeats", fmt="{:d}")
    res.figure("viewer_records", v["records"], "records the viewer received, all repeats", fmt="{:d}", kind="timing")
    res.write()
    return 0


if __name__ == "__main__":
    sys.exit(main())
