"""``fidtrack demo``: the main job on the embedded default, as far as it exists.

Now: renders a small set of scenes (envelope sweep and random multi-robot
scenes) with ground truth, draws the true face corners and ids on them, and
writes ``report.md`` with what was rendered. Later stages (detection, pose,
tracking) add their sections here as they land.
"""

from __future__ import annotations

import json
import time
from pathlib import Path


def add_arguments(p):
    p.add_argument("--out", default="fidtrack-demo", help="report folder (default: ./fidtrack-demo)")
    p.add_argument("--seed", type=int, default=0)


def _annotate(img, rec):
    import cv2
    import numpy as np

    out = cv2.cvtColor(img, cv2.COLOR_BGR2RGB) if img.ndim == 3 else cv2.cvtColor(img, cv2.COLOR_GRAY2RGB)
    out = cv2.cvtColor(out, cv2.COLOR_RGB2BGR)
    for m in rec["markers"]:
        if not m["visible"] or m["corners"] is None:
            continue
        c = np.asarray(m["corners"])
        col = (0, 200, 0) if m.get("robot_id") is not None else (0, 0, 230)
        cv2.polylines(out, [np.rint(c * 4).astype(np.int32)], True, col, 1, cv2.LINE_AA, shift=2)
        cv2.circle(out, tuple(np.rint(c[0]).astype(int)), 3, (255, 0, 0), -1)
        cv2.putText(out, str(m["marker_id"]), tuple(np.rint(c.mean(0)).astype(int)), cv2.FONT_HERSHEY_SIMPLEX,
                    0.4, col, 1, cv2.LINE_AA)
    return out


def run(args) -> int:
    import cv2
    import numpy as np

    from markers.structure import load_structure
    from render.effects import Effects
    from render.renderer import SceneRenderer
    from render.run import render_to_dir
    from vision.camera import CameraModel

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cam, spec = CameraModel.default(), load_structure()
    t0 = time.perf_counter()
    sets = {"envelope": 12, "random": 6}
    with SceneRenderer(cam) as r:
        for name, n in sets.items():
            render_to_dir(out / name, name, n, args.seed, cam, spec, Effects(noise_sigma=2.0, blur_sigma=0.5),
                          renderer=r)
    elapsed = time.perf_counter() - t0
    lines = ["# fidtrack demo", "", f"Camera: {cam.width}x{cam.height}, fx = {cam.K[0, 0]:g} px; structure "
             f"{spec.name} ({spec.faces_per_robot} faces, {spec.family}, code {spec.code_size * 1000:g} mm).",
             f"Rendered {sum(sets.values())} frames in {elapsed:.1f} s.", ""]
    tiles = []
    for name in sets:
        lines += [f"## {name}", "", "| frame | robot | e12 (m) | alpha12 (deg) | theta12 (deg) | visible faces |",
                  "|---|---|---|---|---|---|"]
        for raw in (out / name / "truth.jsonl").read_text().splitlines():
            rec = json.loads(raw)
            img = cv2.imread(str(out / name / rec["image"]))
            tiles.append(_annotate(img, rec))
            for rb in rec["robots"]:
                p = rb["planar"]
                lines.append(f"| {rec['image']} | {rb['robot_id']} | {p['e12']:.3f} | "
                             f"{np.degrees(p['alpha12']):.1f} | {np.degrees(p['theta12']):.1f} | "
                             f"{', '.join(map(str, rb['faces'])) or '-'} |")
        lines.append("")
    h, w = tiles[0].shape[:2]
    cols = 6
    rows = -(-len(tiles) // cols)
    sheet = np.full((rows * h // 2, cols * w // 2, 3), 255, np.uint8)
    for k, t in enumerate(tiles):
        rr, cc = divmod(k, cols)
        sheet[rr * h // 2:(rr + 1) * h // 2, cc * w // 2:(cc + 1) * w // 2] = cv2.resize(t, (w // 2, h // 2),
                                                                                       interpolation=cv2.INTER_AREA)
    cv2.imwrite(str(out / "frames.png"), sheet)
    lines += ["## Frames", "", "True code corners (green: robot faces, red: distractors; blue dot: corner TL).",
              "", "![frames](frames.png)", ""]
    (out / "report.md").write_text("\n".join(lines))
    print(f"demo report: {(out / 'report.md').resolve()}")
    return 0
