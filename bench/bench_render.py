"""Frames per second of ``fidtrack render`` against a bare pyrender loop over the same scenes.

Both run in this process on the same OffscreenRenderer size (the supersampled
render size). Ours includes everything ``fidtrack render`` does per frame:
scene assembly, the GL pass, downsampling, effects, ground truth from the
depth buffer, PNG and JSON writing. The bare loop only calls
``OffscreenRenderer.render`` on pre-built scenes.

    python bench/bench_render.py [--frames 60] [--supersample 2]
"""

from __future__ import annotations

import argparse
import tempfile
import time

from record import Results

from fidtrack.markers.structure import load_structure
from fidtrack.render.effects import Effects
from fidtrack.render.renderer import SceneRenderer
from fidtrack.render.scenes import envelope_world
from fidtrack.vision.app.render_run import render_to_dir
from fidtrack.vision.camera.model import CameraModel


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--supersample", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--noise", type=float, default=0.0, help="as fidtrack render --noise (default: none)")
    ap.add_argument("--blur", type=float, default=0.0, help="as fidtrack render --blur (default: none)")
    a = ap.parse_args()
    res = Results(__file__, "bench_render" + ("_effects" if a.noise or a.blur else ""))
    cam, spec = CameraModel.default(), load_structure()
    fx = Effects(noise_sigma=a.noise, blur_sigma=a.blur)
    with SceneRenderer(cam, supersample=a.supersample) as r:
        scenes = [r.build_scene(envelope_world(i, 0, cam, spec)) for i in range(a.frames)]
        r.render_scene(scenes[0])  # warm up: context, shaders, textures
        ours, bare = [], []
        for rep in range(a.repeats):
            t0 = time.perf_counter()
            for sc in scenes:
                r.render_scene(sc)
            bare.append(time.perf_counter() - t0)
            with tempfile.TemporaryDirectory() as d:
                t0 = time.perf_counter()
                render_to_dir(d, "envelope", a.frames, 0, cam, spec, fx, supersample=a.supersample, renderer=r)
                ours.append(time.perf_counter() - t0)
    fps_ours, fps_bare = a.frames / min(ours), a.frames / min(bare)
    print(f"frames: {a.frames} (640x480 output, rendered at {640 * a.supersample}x{480 * a.supersample}), "
          f"best of {a.repeats}; effects: noise {a.noise}, blur {a.blur}")
    print(f"bare pyrender loop : {fps_bare:6.2f} fps")
    print(f"fidtrack render    : {fps_ours:6.2f} fps")
    print(f"overhead           : {100 * (fps_bare / fps_ours - 1):5.1f} %  (target <= 15 %)")
    res.figure("frames", a.frames, "frames", fmt="{:d}")
    res.figure("bare_fps", fps_bare, "bare pyrender loop", unit="fps", fmt="{:.2f}", kind="timing")
    res.figure("ours_fps", fps_ours, "fidtrack render", unit="fps", fmt="{:.2f}", kind="timing")
    res.figure("overhead_pct", 100 * (fps_bare / fps_ours - 1), "fidtrack render's overhead over the bare loop",
               unit="%", fmt="{:.1f}", target=15.0, kind="timing")
    res.write()


if __name__ == "__main__":
    main()
