"""Screenshots of the live view of ``fidtrack formation --serve`` and ``fidtrack slam --serve``, for
docs/commands.md (docs/images/formation_view.png, docs/images/slam_view.png).

* the formation: ``assets/formations/occlusion.yaml`` in vision mode, 12 s held to its clock, shot when the
  page shows t >= 10 s (robot 2 wholly hides robot 0 from robot 1 from 9.33 s to 11.33 s);
* the SLAM: a synthetic CARMEN log of the office world (render/laser.py, 90 m, 207 scans, its ring of 74 m
  driven once and revisited), the scan front end with the package's Gauss-Newton graph, held to 40 times
  its clock, shot once the page shows scan 190 or later (after the loop closures of the revisit).

Each PNG is the page's top part (the drawing, the counters, the first plots), scaled to 1000 px wide.

    python bench/view_screenshots.py [--out docs/images] [--only formation|slam]
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))


def _start(argv):
    p = subprocess.Popen([sys.executable, "-m", "fidtrack.vision.app.cli", *argv], stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE, text=True)
    err = ""
    while "the live view is at" not in err:
        line = p.stderr.readline()
        if not line:
            raise SystemExit(f"the command ended before serving: {err}")
        err += line
    threading.Thread(target=p.stderr.read, daemon=True).start()
    return p, re.search(r"(http://\S+/) ", err).group(1)


def _shoot(url: str, ready: str, path: Path, height: int, timeout: float = 600.0) -> None:
    """Open ``url``, wait until the JavaScript expression ``ready`` is true, and write the page's top
    ``height`` px, scaled to 1000 px wide, to ``path``."""
    import cv2

    from chromium_cdp import Chromium

    c = Chromium(1400, height)
    try:
        c.goto(url)
        t0 = time.monotonic()
        while not c.js(f"(() => {{ try {{ return Boolean({ready}); }} catch (e) {{ return false; }} }})()"):
            if time.monotonic() - t0 > timeout:
                raise SystemExit(f"the page never got to {ready}")
            c.pump(0.25)
        c.pump(0.5)  # the drawing of that record
        png = c.screenshot({"x": 0, "y": 0, "width": 1400, "height": height})
    finally:
        c.close()
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    img = cv2.resize(img, (1000, round(img.shape[0] * 1000 / img.shape[1])), interpolation=cv2.INTER_AREA)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), img, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    print(f"wrote {path} ({path.stat().st_size // 1024} KB)")


def formation(out: Path) -> None:
    with tempfile.TemporaryDirectory() as d:
        p, url = _start(["formation", str(ROOT / "assets" / "formations" / "occlusion.yaml"), "--out",
                         str(Path(d) / "occ"), "--modes", "vision", "--duration", "12", "--serve", "127.0.0.1:0",
                         "--pace", "1", "--quiet"])
        try:
            _shoot(url, "window.fidtrackView.formation.latest.t >= 10.0", out / "formation_view.png", 1160)
        finally:
            p.wait(timeout=600)


def slam(out: Path) -> None:
    from fidtrack.render.laser import Laser, simulate_office

    with tempfile.TemporaryDirectory() as d:
        log = Path(d) / "office.log"
        run = simulate_office(90.0, seed=1, laser=Laser(n_beams=181))
        with open(log, "w") as fh:
            for r, o, t in zip(run.ranges, run.odom, run.times + 1000.0):
                rr = " ".join(f"{v:g}" for v in np.where(np.isfinite(r), r, 80.0))
                oo = " ".join(f"{v:g}" for v in o)
                fh.write(f"FLASER {len(r)} {rr} {oo} {oo} {t:.6f} host {t:.6f}\n")
        p, url = _start(["slam", str(log), "--out", str(Path(d) / "slam"), "--optimizer", "gauss-newton",
                         "--serve", "127.0.0.1:0", "--pace", "40"])
        try:
            _shoot(url, "window.fidtrackView.slam.latest.k >= 190", out / "slam_view.png", 1020)
        finally:
            p.wait(timeout=600)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "images")
    ap.add_argument("--only", choices=("formation", "slam"), default=None)
    a = ap.parse_args(argv)
    if a.only in (None, "formation"):
        formation(a.out)
    if a.only in (None, "slam"):
        slam(a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
