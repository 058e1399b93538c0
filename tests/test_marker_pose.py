"""One marker seen alone: IPPE's candidates refined to the reprojection-error minimum, checked against an
independent minimiser and on the real turntable photos."""

import numpy as np
import pytest

from tests.conftest import REPO, SHARED
from fidtrack.vision.camera.model import CameraModel
from fidtrack.vision.detect.ippe import marker_object_points
from fidtrack.vision.geometry.so3 import exp_so3
from fidtrack.vision.geometry.transforms import apply_T, make_T
from fidtrack.vision.pose.marker import marker_pose


def test_refined_candidates_sit_at_the_reprojection_minimum(rng):
    """scipy's least_squares on the 8 pixel residuals, started at the truth, finds the same pose."""
    from scipy.optimize import least_squares

    cam = CameraModel.default()
    P = marker_object_points(0.08)
    worse = 0
    for _ in range(20):
        T = make_T(exp_so3([rng.uniform(-0.6, 0.6), rng.uniform(-0.9, 0.9), rng.uniform(-0.3, 0.3)]),
                   [rng.uniform(-0.2, 0.2), rng.uniform(-0.1, 0.1), rng.uniform(0.5, 1.5)])
        uv = cam.project(apply_T(T, P)) + rng.normal(0, 0.5, (4, 2))
        best = marker_pose(uv, cam, 0.08)[0]
        ippe = marker_pose(uv, cam, 0.08, refine=False)[0]

        def res(p):
            return (cam.project(apply_T(make_T(exp_so3(p[:3]) @ T[:3, :3], T[:3, 3] + p[3:]), P)) - uv).ravel()

        ref = least_squares(res, np.zeros(6), xtol=1e-14, ftol=1e-14).fun
        rms_ref = float(np.sqrt(np.mean(ref.reshape(4, 2) ** 2 @ [1, 1])))
        assert best.rms_px <= ippe.rms_px + 1e-9
        worse += best.rms_px > rms_ref + 1e-6  # a different local minimum (the other candidate) would show here
    assert worse == 0


@pytest.mark.skipif(not (SHARED / "data" / "real" / "dt-rotation").is_dir(),
                    reason="the real turntable photos are in ../shared/data/real/dt-rotation (absent here)")
def test_turntable_heading_refined_beats_ippe_and_matches_apriltag3():
    import importlib.util

    path = REPO / "bench" / "bench_marker_pose.py"
    spec = importlib.util.spec_from_file_location("bench_marker_pose", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    m = mod.run(SHARED / "data" / "real" / "dt-rotation")["mae"]
    # measured (python bench/bench_marker_pose.py prints the same): IPPE 3.167, refined 2.235, AprilTag 3
    # 2.246 deg: the refinement gains 0.93 deg, and the target docs/benchmarks.md calls met (not above
    # AprilTag 3's) holds by 0.011 deg on these deterministic photos
    assert m["fidtrack"] < m["ippe"] - 0.5
    assert m["fidtrack"] <= m["apriltag3"]
    assert abs(m["fidtrack"] - m["apriltag3"]) < 0.03
