"""A long run of ``fidtrack live``: does memory, per-frame time or the JSON writer's cost grow with the run?

The frames are made on the fly, never stored: a grey 640x480 follower camera (the default camera without
distortion, on the default mount) sees three robots of the default structure ahead, each swaying and turning
slowly, each entering and leaving the view on its own schedule (segments of 8 s at 30 Hz; in each segment
one of the three is away, so the tracking regions, the filters' losses, resets and restarts all come and go
through the run). A frame is composed with OpenCV, not rendered: each visible face's texture
(:func:`fidtrack.markers.textures.face_texture`) warped by its homography onto a mid-grey background with a
fixed noise pattern, back faces culled, far faces first. That costs ~1 ms a frame and no GL, so the run's
memory is the loop's.

The loop is :func:`fidtrack.vision.app.live.run_live` as ``fidtrack live`` runs it (ROI mode, the DUKF, one
JSON line per frame written and flushed to ``--out``). Per frame the loop's time is what passes from the
moment a frame is handed over to the moment the next one is asked for (the pipeline, the record, the JSON
line written), the frame's composition excluded. Every ``--every`` frames one line: the frames so far, the
window's per-frame p50 / p90 / p99 / max (ms) and the resident memory (MB, ``/proc/self/statm``); at the end
the acceptance of issue 32 computed: resident memory at the end within 5 % of its value at the first
checkpoint, p99 at the end within 1.1x of the first checkpoint's, one JSON line per frame, exit 0.

    python bench/bench_soak.py --frames 100000 [--every 10000] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

SEGMENT_S = 8.0  # seconds between changes of who is in view
RATE = 30.0  # frames per second
ROBOTS = (0, 1, 2)


def robot_pose(rid: int, t: float) -> tuple[float, float, float]:
    """World pose (x, y, yaw) of robot ``rid`` at ``t`` (s), the truth of the run: ahead of the follower (which
    stays at the origin) in its own lane, swaying and turning slowly. Not a unicycle's path (it slides
    sideways): the filters take part of it as manoeuvres, so gates and re-locks belong to the soak too."""
    x = 1.1 + 0.25 * rid + 0.15 * math.sin(0.21 * t + rid)
    y = 0.36 * (rid - 1) + 0.05 * math.sin(0.37 * t + 2 * rid)
    yaw = 0.5 * math.sin(0.13 * t + 1.7 * rid)
    return x, y, yaw


def present(rid: int, t: float) -> bool:
    """Robot ``rid`` is in view at ``t``: in segment s, robot ``s % 3`` is away."""
    return int(t // SEGMENT_S) % len(ROBOTS) != rid


class SoakSource:
    """A frame source (``read()`` -> :class:`fidtrack.vision.app.sources.Frame`) composing frames on the fly,
    ``n`` of them; ``times`` (the loop's time per frame, s) and ``make_s`` (the composition's) as it goes."""

    def __init__(self, camera, spec, n: int, seed: int = 0):
        import cv2

        from fidtrack.markers.textures import face_texture

        self.cv2, self.camera, self.spec, self.n, self.k = cv2, camera, spec, n, 0
        self.T_C_B2 = np.linalg.inv(camera.T_B_C)  # the follower's body is the world frame
        self.tex = {(r, f): face_texture(spec, r, f, px_per_m=1500.0) for r in ROBOTS
                    for f in range(spec.faces_per_robot)}
        rng = np.random.default_rng(seed)
        self.background = np.clip(128 + rng.normal(0, 2.0, (camera.height, camera.width)), 0, 255).astype(np.uint8)
        self.noise = rng.normal(0, 1.5, (camera.height, camera.width)).astype(np.int16)
        self.times: list[float] = []
        self.make_s = 0.0
        self._handed = None
        self.retries = 0

    def compose(self, t: float) -> np.ndarray:
        """The grey frame at ``t``: every present robot's faces that look at the camera, far ones first."""
        from fidtrack.vision.geometry.transforms import planar_T

        cv2, cam, spec = self.cv2, self.camera, self.spec
        img = self.background.copy()
        faces = []
        for rid in ROBOTS:
            if not present(rid, t):
                continue
            T_C_B = self.T_C_B2 @ planar_T(*robot_pose(rid, t))
            for f in range(spec.faces_per_robot):
                P = spec.face_corners(f) @ T_C_B[:3, :3].T + T_C_B[:3, 3]
                n_C = T_C_B[:3, :3] @ spec.face_normal(f)
                if float(n_C @ P.mean(axis=0)) >= 0 or np.any(P[:, 2] <= 0.05):
                    continue  # a back face, or behind the camera
                faces.append((float(P[:, 2].mean()), rid, f, cam.project(P)))
        h, w = img.shape
        for _, rid, f, uv in sorted(faces, reverse=True):
            tex = self.tex[(rid, f)]
            th, tw = tex.shape
            src = np.float32([[-0.5, -0.5], [tw - 0.5, -0.5], [tw - 0.5, th - 0.5], [-0.5, th - 0.5]])
            x0, y0 = np.floor(uv.min(axis=0)).astype(int) - 1
            x1, y1 = np.ceil(uv.max(axis=0)).astype(int) + 2
            x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
            if x1 - x0 < 4 or y1 - y0 < 4:
                continue
            H = cv2.getPerspectiveTransform(src, np.float32(uv - [x0, y0]))
            size = (int(x1 - x0), int(y1 - y0))
            warped = cv2.warpPerspective(tex, H, size, flags=cv2.INTER_LINEAR)
            mask = cv2.warpPerspective(np.full_like(tex, 255), H, size, flags=cv2.INTER_LINEAR)
            roi = img[y0:y1, x0:x1]
            a = mask.astype(np.uint16)
            roi[:] = ((warped.astype(np.uint16) * a + roi.astype(np.uint16) * (255 - a) + 127) // 255).astype(np.uint8)
        return np.clip(img.astype(np.int16) + np.roll(self.noise, self.k * 7, axis=1), 0, 255).astype(np.uint8)

    def read(self):
        from fidtrack.vision.app.sources import Frame, SourceEnded

        now = time.perf_counter()
        if self._handed is not None:
            self.times.append(now - self._handed)
        if self.k >= self.n:
            raise SourceEnded
        t = self.k / RATE
        img = self.compose(t)
        fr = Frame(img, t, self.k, f"{t:.6f}")
        self.k += 1
        self._handed = time.perf_counter()
        self.make_s += self._handed - now
        return fr

    def close(self) -> None:
        pass


def rss_mb() -> float:
    """This process's resident memory now (MB), from ``/proc/self/statm`` (nan where there is none)."""
    try:
        pages = int(Path("/proc/self/statm").read_text().split()[1])
    except (OSError, IndexError, ValueError):
        return float("nan")
    return pages * os.sysconf("SC_PAGE_SIZE") / 1e6


class Checkpoints:
    """Every ``every`` frames: the window's per-frame percentiles and the resident memory, printed as one line."""

    def __init__(self, source: SoakSource, every: int, file=None):
        self.source, self.every, self.file, self.rows, self._done = source, every, file, [], 0

    def __call__(self) -> bool:
        """Checked by the loop before each frame (its ``stop``): records a checkpoint when one is due; never stops."""
        times = self.source.times
        while len(times) >= self._done + self.every:
            w = np.asarray(times[self._done:self._done + self.every]) * 1e3
            self._done += self.every
            row = {"frames": self._done, "p50_ms": float(np.percentile(w, 50)), "p90_ms": float(np.percentile(w, 90)),
                   "p99_ms": float(np.percentile(w, 99)), "max_ms": float(w.max()), "rss_mb": rss_mb()}
            self.rows.append(row)
            print(f"soak: {row['frames']} frames: per frame p50 {row['p50_ms']:.2f} ms, p90 {row['p90_ms']:.2f}, "
                  f"p99 {row['p99_ms']:.2f}, max {row['max_ms']:.1f}; resident memory {row['rss_mb']:.1f} MB",
                  file=self.file or sys.stdout, flush=True)
        return False


def soak(frames: int, every: int, out_dir: Path, file=None) -> dict:
    """Run the loop over ``frames`` composed frames; return the checkpoints, the summary of ``run_live`` and the
    acceptance (``rss_growth``: end / first checkpoint's RSS, ``p99_growth``: the same for p99, ``lines``)."""
    from fidtrack.markers.structure import load_structure
    from fidtrack.vision.app.live import run_live
    from fidtrack.vision.camera.model import CameraModel

    cam0 = CameraModel.default()
    cam = CameraModel(K=cam0.K, dist=np.zeros(5), width=cam0.width, height=cam0.height, T_B_C=cam0.T_B_C)
    spec = load_structure()
    out_dir.mkdir(parents=True, exist_ok=True)
    src = SoakSource(cam, spec, frames)
    cp = Checkpoints(src, every, file)
    t0 = time.perf_counter()
    summary = run_live(src, cam, spec, out=out_dir / "soak.jsonl", log=None, stop=cp)
    cp()  # the last frame's time was taken by the read that ended the source
    wall = time.perf_counter() - t0
    with open(out_dir / "soak.jsonl") as fh:
        lines = sum(1 for _ in fh)
    first, last = (cp.rows[0], cp.rows[-1]) if cp.rows else ({}, {})
    report = {"frames": frames, "every": every, "checkpoints": cp.rows, "lines": lines, "wall_s": wall,
              "compose_s": src.make_s, "summary": summary,
              "rss_growth": last.get("rss_mb", math.nan) / first.get("rss_mb", math.nan) if cp.rows else math.nan,
              "p99_growth": last.get("p99_ms", math.nan) / first.get("p99_ms", math.nan) if cp.rows else math.nan}
    (out_dir / "soak_report.json").write_text(json.dumps(report, indent=1, default=float))
    return report


def record_report(rec, a, r) -> None:
    """The printed figures of a soak into ``rec`` (bench/record.py's Results)."""
    rec.figure("frames", a.frames, "frames", fmt="{:,}")
    rec.figure("every", a.every, "frames between checkpoints", fmt="{:,}")
    rec.table("checkpoints", ["frames", "p50 ms", "p90 ms", "p99 ms", "max ms", "resident memory MB"],
              [[f"{c['frames']:,}", f"{c['p50_ms']:.2f}", f"{c['p90_ms']:.2f}", f"{c['p99_ms']:.2f}",
                f"{c['max_ms']:.1f}", f"{c['rss_mb']:.1f}"] for c in r["checkpoints"]])
    rec.figure("wall_s", r["wall_s"], "wall clock of the run", unit="s", fmt="{:.0f}", kind="timing")
    rec.figure("compose_s", r["compose_s"], "of which composing the frames", unit="s", fmt="{:.0f}", kind="timing")
    rec.figure("with_robot", r["summary"]["frames_with_robot"], "frames with a robot", fmt="{:,}")
    resets = r["summary"]["resets"]  # by reason
    rec.figure("resets", sum(resets.values()) if isinstance(resets, dict) else resets, "filter resets, all reasons",
               fmt="{:d}")
    if r["checkpoints"]:
        last = r["checkpoints"][-1]
        rec.figure("p50_ms", last["p50_ms"], "per-frame p50 over the last window", unit="ms", fmt="{:.2f}",
                   kind="timing")
        rec.figure("p99_ms", last["p99_ms"], "per-frame p99 over the last window", unit="ms", fmt="{:.2f}",
                   kind="timing")
        rec.figure("rss_mb", last["rss_mb"], "resident memory at the end", unit="MB", fmt="{:.1f}", kind="timing")
    rec.figure("rss_growth", r["rss_growth"], "resident memory at the end over the first checkpoint's", unit="x",
               fmt="{:.3f}", target=1.05, op="<=", kind="ratio", noise=0.1)
    rec.figure("p99_growth", r["p99_growth"], "p99 per frame at the end over the first checkpoint's", unit="x",
               fmt="{:.3f}", target=1.1, op="<=", kind="timing")
    rec.figure("lines", r["lines"], "JSON lines written", fmt="{:,}", target=a.frames, op="==")


def main(argv=None, record: bool = False) -> int:
    """The soak; ``record`` (when run as a script) writes bench/results/bench_soak.json."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=100_000)
    p.add_argument("--every", type=int, default=10_000, help="frames between checkpoints")
    p.add_argument("--out", default=None, help="folder of soak.jsonl and soak_report.json (default: a temp folder)")
    a = p.parse_args(argv)
    if record:
        from record import Results  # bench/ is on sys.path when this script runs

        rec = Results(__file__)
    import cv2

    cv2.setNumThreads(1)
    out = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="fidtrack-soak-"))
    print(f"soak: {a.frames} frames, a checkpoint every {a.every}, lines in {out / 'soak.jsonl'}; load "
          f"{os.getloadavg()[0]:.1f}", flush=True)
    r = soak(a.frames, a.every, out)
    ok_lines = r["lines"] == a.frames
    print(f"soak: {r['frames']} frames in {r['wall_s']:.0f} s ({r['compose_s']:.0f} s composing them), "
          f"{r['summary']['frames_with_robot']} with a robot, resets {r['summary']['resets']}; load "
          f"{os.getloadavg()[0]:.1f}")
    print(f"resident memory at the end / at {a.every} frames: {r['rss_growth']:.3f} (target <= 1.05: "
          f"{'met' if r['rss_growth'] <= 1.05 else 'not met'})")
    print(f"p99 per frame at the end / at {a.every} frames: {r['p99_growth']:.3f} (target <= 1.1: "
          f"{'met' if r['p99_growth'] <= 1.1 else 'not met'})")
    print(f"JSON lines: {r['lines']} for {a.frames} frames ({'met' if ok_lines else 'not met'})")
    if record:
        record_report(rec, a, r)
        rec.write()
    return 0 if ok_lines else 1


if __name__ == "__main__":
    sys.exit(main(record=True))
