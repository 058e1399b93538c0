"""``fidtrack demo``: the main job on the embedded default, as far as it exists.

Now: renders a small set of scenes (envelope sweep and random multi-robot
scenes) with ground truth, detects and groups the faces, solves each robot's
pose with Lowe and PRA, and writes ``report.md`` with the ground truth, the
detection figures (recall, corner error against the camera model, time per
frame), the planar errors of both solvers and annotated frames. The tracking
stage adds its section here when it lands.
"""

from __future__ import annotations

import json
import time
from pathlib import Path


def add_arguments(p):
    p.add_argument("--out", default="fidtrack-demo", help="report folder (default: ./fidtrack-demo)")
    p.add_argument("--seed", type=int, default=0)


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
    from markers.registry import Registry
    from vision.annotate import annotate
    from vision.detect import Detector
    from vision.grouping import group_faces

    from vision.structure_pose import solve_robot
    from vision.transforms import wrap_angle

    registry = Registry(spec)
    det = Detector(registry=registry)
    lines = ["# fidtrack demo", "", f"Camera: {cam.width}x{cam.height}, fx = {cam.K[0, 0]:g} px; structure "
             f"{spec.name} ({spec.faces_per_robot} faces, {spec.family}, code {spec.code_size * 1000:g} mm); "
             f"detector backend {det.backend_name}.",
             f"Rendered {sum(sets.values())} frames (noise sigma 2, blur 0.5 px) in {elapsed:.1f} s.", ""]
    tiles = []
    for name in sets:
        lines += [f"## {name}", "", "| frame | robot | e12 (m) | alpha12 (deg) | theta12 (deg) | visible faces "
                  "| decoded faces | flagged | Lowe: e12 / alpha12 / theta12 error (mm, deg, deg) | PRA: same |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        visible = decoded = 0
        errs, ms, unknown = [], [], 0
        for raw in (out / name / "truth.jsonl").read_text().splitlines():
            rec = json.loads(raw)
            img = cv2.imread(str(out / name / rec["image"]))
            t1 = time.perf_counter()
            d = det.detect(img)
            groups = {g.robot_id: g for g in group_faces(d.faces, registry, cam)}
            ms.append(1000 * (time.perf_counter() - t1))
            got = {f.marker_id: f for f in d.faces}
            unknown += len(d.unknown)
            for m in rec["markers"]:
                if m["visible"] and m["robot_id"] is not None:
                    visible += 1
                    if m["marker_id"] in got:
                        decoded += 1
                        errs += list(np.linalg.norm(got[m["marker_id"]].corners - np.asarray(m["corners"]), axis=1))
            tiles.append(annotate(img, [f.to_dict() for f in d.faces]))
            for rb in rec["robots"]:
                p = rb["planar"]
                g = groups.get(rb["robot_id"])
                errs_txt = []
                for solver in ("lowe", "pra"):
                    if g is None or not g.faces:
                        errs_txt.append("-")
                        continue
                    z = solve_robot(g, cam, solver).planar
                    errs_txt.append(f"{1000 * (z[0] - p['e12']):+.1f} / "
                                    f"{np.degrees(wrap_angle(z[1] - p['alpha12'])):+.3f} / "
                                    f"{np.degrees(wrap_angle(z[2] - p['theta12'])):+.2f}")
                lines.append(f"| {rec['image']} | {rb['robot_id']} | {p['e12']:.3f} | "
                             f"{np.degrees(p['alpha12']):.1f} | {np.degrees(p['theta12']):.1f} | "
                             f"{', '.join(map(str, rb['faces'])) or '-'} | "
                             f"{', '.join(map(str, g.face_indices)) if g else '-'} | "
                             f"{', '.join(str(f.face_index) for f, _ in g.flagged) if g and g.flagged else '-'} | "
                             f"{errs_txt[0]} | {errs_txt[1]} |")
        lines += ["", f"Detection: {decoded} of {visible} visible robot faces decoded "
                  f"({100 * decoded / max(visible, 1):.1f} %), {unknown} unknown (distractor) ids; corner error "
                  f"against the camera model median {np.median(errs) if errs else float('nan'):.3f} px, "
                  f"95th percentile {np.percentile(errs, 95) if errs else float('nan'):.3f} px; "
                  f"{np.mean(ms):.1f} ms per frame (detection + grouping).", ""]
    h, w = tiles[0].shape[:2]
    cols = 6
    rows = -(-len(tiles) // cols)
    sheet = np.full((rows * h // 2, cols * w // 2, 3), 255, np.uint8)
    for k, t in enumerate(tiles):
        rr, cc = divmod(k, cols)
        sheet[rr * h // 2:(rr + 1) * h // 2, cc * w // 2:(cc + 1) * w // 2] = cv2.resize(t, (w // 2, h // 2),
                                                                                       interpolation=cv2.INTER_AREA)
    cv2.imwrite(str(out / "frames.png"), sheet)
    lines += ["## Frames", "", "Detected faces (green: robot faces, red: unknown ids; blue dot: corner TL).",
              "", "![frames](frames.png)", ""]
    (out / "report.md").write_text("\n".join(lines))
    print(f"demo report: {(out / 'report.md').resolve()}")
    return 0
