"""The synthetic 2-D laser (render/laser.py): ray casting against analytic ranges, noise statistics,
dropouts, maximum range, scripted path and odometry drift."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from fidtrack.render.laser import Laser, OdometryNoise, World, box, loop_path, odometry_from_path, office_world, ray_cast


def _box_world(w=10.0, h=6.0):
    S = box(0, 0, w, h)
    return World(S, np.ones(len(S), bool))


def test_ray_cast_matches_the_analytic_box_ranges():
    """Inside a w x h box the range along bearing a from (x, y) is min over the walls of the positive
    distances to x = 0, x = w, y = 0, y = h (brute-force reference)."""
    w, h = 10.0, 6.0
    S = box(0, 0, w, h)
    rng = np.random.default_rng(1)
    for _ in range(20):
        o = rng.uniform([0.5, 0.5], [w - 0.5, h - 0.5])
        a = rng.uniform(-math.pi, math.pi, 50)
        c, s = np.cos(a), np.sin(a)
        with np.errstate(divide="ignore"):
            cand = np.stack([np.where(c > 0, (w - o[0]) / c, np.inf), np.where(c < 0, -o[0] / c, np.inf),
                             np.where(s > 0, (h - o[1]) / s, np.inf), np.where(s < 0, -o[1] / s, np.inf)])
        want = cand.min(0)
        np.testing.assert_allclose(ray_cast(S, o, a, 100.0), want, rtol=0, atol=1e-9)


def test_noise_dropouts_and_max_range():
    world = _box_world(40.0, 6.0)
    las = Laser(n_beams=361, max_range=20.0, sigma_r=0.01, sigma_b=0.0, p_dropout=0.05)
    pose = np.array([3.0, 3.0, 0.0])
    clean = las.cast(world, pose, noise=False)
    rng = np.random.default_rng(2)
    R = np.array([las.cast(world, pose, rng) for _ in range(200)])
    ok = np.isfinite(clean)
    # beams towards the far wall (37 m) exceed the 20 m maximum: no return
    assert np.isnan(clean[las.angles.size // 2]) and not ok.all()
    assert np.all(clean[ok] < 20.0)
    d = (R - clean)[:, ok]
    frac_drop = np.isnan(d).mean()
    assert frac_drop == pytest.approx(0.05, abs=0.01)             # measured 0.050
    assert np.nanstd(d) == pytest.approx(0.01, rel=0.05)          # measured 0.0100


def test_office_path_is_continuous_and_long_enough():
    P = loop_path(200.0)
    steps = np.hypot(*np.diff(P[:, :2], axis=0).T)
    turns = np.abs(np.angle(np.exp(1j * np.diff(P[:, 2]))))
    assert steps.sum() >= 195.0 and steps.max() <= 0.51 and turns.max() <= math.radians(15) + 1e-9
    world = office_world(0)
    # the path stays inside the corridor ring: every pose at least 0.5 m from every segment
    a = np.linspace(-math.pi, math.pi, 72, endpoint=False)
    near = min(np.nanmin(ray_cast(world.segments, p[:2], a, 100.0)) for p in P[::5])
    assert near > 0.4   # measured 0.497 (a cabinet beside the path)


def test_odometry_drift_matches_its_model():
    """Noise-free odometry integrates back to the truth; the default model's heading drift per metre is
    recovered by regression of the per-step heading error on the step length (independent of the code)."""
    P = loop_path(200.0)
    exact = odometry_from_path(P, np.random.default_rng(0), OdometryNoise(1.0, 0.0, 0.0, 0.0, 0.0))
    np.testing.assert_allclose(exact[:, :2], P[:, :2], atol=1e-9)
    O = odometry_from_path(P, np.random.default_rng(0))
    dth_o = np.angle(np.exp(1j * np.diff(O[:, 2])))
    dth_t = np.angle(np.exp(1j * np.diff(P[:, 2])))
    d = np.hypot(*np.diff(P[:, :2], axis=0).T)
    A = np.column_stack([d, dth_t])
    coef = np.linalg.lstsq(A, dth_o - dth_t, rcond=None)[0]
    resid = dth_o - dth_t - A @ coef
    assert coef[0] == pytest.approx(-0.065, abs=0.01)              # measured -0.0624 (441 steps)
    assert resid.std() == pytest.approx(math.radians(3.0), rel=0.15)  # measured 2.99 deg


def test_the_laser_does_not_import_pyrender():
    code = ("import sys, json, fidtrack.render.laser\n"
            "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in ('pyrender', 'OpenGL'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert json.loads(out.stdout) == []
