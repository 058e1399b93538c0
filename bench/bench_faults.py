"""Runs that never die: jumpy sequences through the filters and through ``fidtrack live``.

1. Synthetic: N independent envelope-like measurements (e 0.3-2 m, bearing +-0.5 rad, heading +-1.5 rad,
   the pose stage's R) fed to each filter at camera-like time steps; prints the numerical failures (each
   one a reset in the pipeline).
2. Hostile: sequences of 16 steps far outside what a camera delivers (:func:`hostile_steps`); prints how many
   of them break each filter numerically. A measurement, not a check: which sequences break a filter depends
   on the processor's and the BLAS build's floating-point path (the tests construct their failure instead).
3. Rendered (``--rendered N``): N independent envelope frames rendered, shuffled, with 10 % corrupt files
   among them, run through ``fidtrack live``; prints the exit code, lines, unreadable lines and resets.

    python bench/bench_faults.py                  # synthetic, 1,000 poses; hostile, 1,000 sequences
    python bench/bench_faults.py --rendered 1000  # and the rendered folder (about 4 min here)
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np


def synthetic(n: int, seed: int = 1) -> dict:
    from fidtrack.vision.track.filters import FILTERS, FilterError, make_filter

    out = {}
    for name in FILTERS:
        rng = np.random.default_rng(seed)
        f, fails = make_filter(name, [1.0, 0.0, 0.0]), 0
        for _ in range(n):
            z = None
            try:
                f.predict((0.0, 0.0), rng.choice([0.0, 0.001, 1 / 30]))
                e = rng.uniform(0.3, 2.0)
                z = np.array([e, rng.uniform(-0.5, 0.5), rng.uniform(-1.5, 1.5)])
                f.update(z, np.diag([1e-6 + (1e-4 * e**2) ** 2, 1e-7 + 1e-8, 2e-6]))
            except FilterError:
                fails += 1
                f = make_filter(name, z if z is not None else [1.0, 0.0, 0.0])
        out[name] = fails
    return out


def hostile_steps(rng, n: int = 8):
    """``n`` random steps ``(u, dt, z, R)`` far outside what a camera delivers (ranges of 0.01-1000 m, R from
    1e-15 to 100, correlated); dt on a 1/1024 s grid, so times add up exactly. Steps whose R is not positive
    definite are left out."""
    for _ in range(n):
        u = (rng.uniform(-1, 1), rng.uniform(-2, 2))
        dt = max(round(10 ** rng.uniform(-3, 0.5) * 1024), 1) / 1024
        z = np.array([10 ** rng.uniform(-2, 3), rng.uniform(-3, 3), rng.uniform(-3, 3)])
        c, s = rng.uniform(-1, 1), 10 ** rng.uniform(-15, 2, 3)
        R = np.diag(np.sqrt(s)) @ np.array([[1, c, 0], [c, 1, 0], [0, 0, 1.0]]) @ np.diag(np.sqrt(s))
        R += 1e-30 * np.eye(3)
        try:
            np.linalg.cholesky(R)
        except np.linalg.LinAlgError:
            continue
        yield u, dt, z, R


def hostile(sequences: int = 1000, steps: int = 16, seed: int = 0) -> dict:
    """Per filter: how many of ``sequences`` hostile sequences break it (a FilterError) and the first that does."""
    from fidtrack.vision.track.filters import FILTERS, FilterError, make_filter

    out = {}
    for name in FILTERS:
        rng, broken, first = np.random.default_rng(seed), 0, None
        for i in range(sequences):
            f = make_filter(name, [1.0, 0.0, 0.0])
            for u, dt, z, R in hostile_steps(rng, steps):
                try:
                    f.predict(u, dt)
                    f.update(z, R)
                except FilterError:
                    broken += 1
                    first = i if first is None else first
                    break
        out[name] = {"broken": broken, "first": first}
    return out


def _live(folder: Path, out: Path) -> dict:
    p = subprocess.run([sys.executable, "-m", "fidtrack.vision.app.cli", "live", "--source", str(folder), "--out", str(out)],
                       capture_output=True, text=True)
    lines = [json.loads(x) for x in out.read_text().splitlines()] if out.exists() else []
    resets = sum(e.startswith("filter reset") for r in lines if r.get("ok") for rb in r["robots"]
                 for e in rb.get("events", []))
    return {"exit": p.returncode, "files": sum(1 for _ in folder.glob("*.png")), "lines": len(lines),
            "unreadable_lines": sum(not r["ok"] for r in lines), "resets_on_lines": resets,
            "summary": p.stdout.strip().splitlines()[-1] if p.stdout.strip() else p.stderr.strip()[-300:]}


def rendered(n: int, seed: int = 5) -> dict:
    """``fidtrack live`` over N rendered envelope frames as rendered, and shuffled with 10 % corrupt files."""
    from fidtrack.markers.structure import load_structure
    from fidtrack.render.effects import CAMERA_LIKE
    from fidtrack.vision.app.render_run import render_to_dir
    from fidtrack.vision.camera.model import CameraModel

    tmp = Path(tempfile.mkdtemp(prefix="fidtrack-faults-"))
    try:
        render_to_dir(tmp / "env", "envelope", n, seed, CameraModel.default(), load_structure(), CAMERA_LIKE)
        d = tmp / "mixed"
        d.mkdir()
        for k, i in enumerate(np.random.default_rng(3).permutation(n)):
            shutil.copy(tmp / "env" / f"envelope_{i:06d}.png", d / f"f{k:05d}_ok.png")
        for k in range(max(1, n // 10)):
            (d / f"f{k * 10 + 5:05d}_bad.png").write_bytes(b"\x89PNG\r\n\x1a\n" + os.urandom(300))
        return {"as rendered": _live(tmp / "env", tmp / "a.jsonl"), "shuffled, 10 % corrupt": _live(d, tmp / "b.jsonl")}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=1000)
    ap.add_argument("--hostile", type=int, default=1000, metavar="N", help="hostile sequences of 16 steps")
    ap.add_argument("--rendered", type=int, default=0, metavar="N")
    from record import Results  # here, not at the top: the tests load this script's helpers

    a = ap.parse_args()
    res = Results(__file__, "bench_faults" + (f"_rendered" if a.rendered else ""))
    s = synthetic(a.poses)
    print(f"synthetic: {a.poses} independent envelope poses, numerical failures (each a reset): "
          + ", ".join(f"{k} {v}" for k, v in s.items()))
    res.figure("poses", a.poses, "independent envelope poses", fmt="{:,}")
    for k, v in s.items():
        res.figure(f"synthetic_{k}", v, f"{k}: numerical failures on the synthetic poses", fmt="{:d}")
    if a.hostile:
        h = hostile(a.hostile)
        print(f"hostile: {a.hostile} sequences of 16 steps, how many break each filter (this processor and BLAS; "
              f"OPENBLAS_CORETYPE={os.environ.get('OPENBLAS_CORETYPE', 'unset')}): "
              + ", ".join(f"{k} {v['broken']}" for k, v in h.items()))
        res.figure("hostile", a.hostile, "hostile sequences of 16 steps", fmt="{:,}")
        for k, v in h.items():
            res.figure(f"hostile_{k}", v["broken"], f"{k}: hostile sequences that break it", fmt="{:d}")
    if a.rendered:
        res.measures("fidtrack.vision.app.live", "fidtrack.vision.app.commands.live_cmd", "fidtrack.vision.pipeline")
        for name, r in rendered(a.rendered).items():
            ok = r["exit"] == 0 and r["lines"] == r["files"]
            tag = "plain" if name == "as rendered" else "mixed"
            res.figure(f"{tag}_files", r["files"], f"{name}: files", fmt="{:d}")
            res.figure(f"{tag}_lines", r["lines"], f"{name}: lines written", fmt="{:d}")
            res.figure(f"{tag}_unreadable", r["unreadable_lines"], f"{name}: unreadable lines", fmt="{:d}")
            res.figure(f"{tag}_resets", r["resets_on_lines"], f"{name}: resets on the lines", fmt="{:d}")
            res.figure(f"{tag}_one_line_per_file", int(ok), f"{name}: one line per file and exit 0", fmt="{:d}",
                       target=1, op="==")
            print(f"rendered, {name}: {r['files']} files ({r['unreadable_lines']} unreadable lines), exit {r['exit']}, "
                  f"{r['lines']} lines, {r['resets_on_lines']} resets on the lines; one line per file and exit 0: "
                  f"{'met' if ok else 'NOT met'}")
            print(f"  live: {r['summary']}")
    res.write()

if __name__ == "__main__":
    main()
