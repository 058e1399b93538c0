"""pra-curves, eval and detect --calib --structure: files written, final poses right, both starts measured."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from fidtrack.assets import DEFAULT_CAMERA, DEFAULT_STRUCTURE
from fidtrack.vision.app.cli import main


def test_pra_curves_writes_curves_and_summary(tmp_path, capsys):
    out = tmp_path / "curves"
    assert main(["pra-curves", "--out", str(out), "--trials", "1", "--max-iter", "6000", "--seed", "3"]) == 0
    s = json.loads((out / "summary.json").read_text())
    starts = {(c["solver"], c["start"]) for c in s["cases"]}
    assert starts == {("pra", "cold"), ("pra", "warm"), ("lowe", "cold"), ("lowe", "warm")}
    assert {c["noise_px"] for c in s["cases"]} == {0.0, 0.5, 1.0} and len({c["dist_bin"] for c in s["cases"]}) == 4
    rows = list(csv.DictReader((out / "trials.csv").open()))
    for r in rows:
        if float(r["noise_px"]) == 0.0:  # noise-free: both solvers end at the true pose
            tol = 1e-4 if r["solver"] == "pra" else 1e-8
            assert float(r["rot_err_deg"]) < tol and float(r["trans_err_m"]) < tol, r
        else:
            assert float(r["rot_err_deg"]) < 10 and float(r["trans_err_m"]) < 0.1, r
    lowe_its = [int(r["iterations"]) for r in rows if r["solver"] == "lowe"]
    pra_its = [int(r["iterations"]) for r in rows if r["solver"] == "pra"]
    assert np.median(pra_its) > 10 * np.median(lowe_its)  # the seed's claim, measured
    assert len(list(out.glob("curves_noise_*px.png"))) == 3
    curves = list(csv.DictReader((out / "curves.csv").open()))
    assert {r["start"] for r in curves} == {"cold", "warm"}
    assert "median iterations" in capsys.readouterr().out


def test_eval_writes_tables_and_meets_the_accuracy_targets(tmp_path, capsys):
    out = tmp_path / "ev"
    assert main(["eval", "--out", str(out), "--count", "36", "--side-count", "36"]) == 0
    s = json.loads((out / "summary.json").read_text())
    # where a frame's time goes: the summary's stage medians are frames.csv's (each frame once; pose per solver),
    # and the command prints them
    every = list(csv.DictReader((out / "frames.csv").open()))
    once = {(r["sweep"], r["image"]): r for r in every}
    for k in ("detect", "refine", "group"):
        assert s["stages_ms"][k] == pytest.approx(np.median([float(r[f"{k}_ms"]) for r in once.values()]))
    assert s["stages_ms"]["pose_lowe"] == pytest.approx(
        np.median([float(r["ms"]) for r in every if r["solver"] == "lowe" and r.get("ms")]))
    printed = [x for x in capsys.readouterr().out.splitlines() if x.startswith("eval: per frame (median ms): ")]
    assert len(printed) == 1 and "; pose, per solver: lowe " in printed[0], printed
    for name in ("lowe", "pra", "wls", "sqpnp", "iterative"):
        v = s["solvers"][name]
        side = v["single_face"]["side"]
        assert side["frames"] >= 18  # the side sweep sees one face in most frames (none in the rest)
        assert side["theta_within_10deg"] >= 0.99
        assert v["detection_rate"] == 1.0
        # the medians within about 2.5x of the worst solver's measured on these 36 frames (lowe, pra, wls, sqpnp,
        # iterative): e12 1.2e-4-1.9e-4 of e12, alpha12 0.0024-0.0041 deg, theta12 0.019-0.023 deg (the
        # targets, 1 %, 0.3 deg and 2 deg, are far above)
        assert v["e12_rel_err_median"] <= 5e-4
        assert v["alpha12_err_deg_median"] <= 0.01
        assert v["theta12_err_deg_median"] <= 0.06
        assert len(v["rmse_over_sqrt_crlb"]) == 6
    # the targets docs/benchmarks.md calls met, here on 36 frames: Lowe's e12 p95 <= 0.10 % of e12 (measured
    # 0.063 %), and the mean planar NEES of lowe, wls and ci inside the 95 % band (measured 2.43, 2.79, 2.43 in
    # 2.25-3.85)
    lowe = s["solvers"]["lowe"]
    assert lowe["e12_rel_err_p95"] <= 0.001
    for name in ("lowe", "wls", "ci"):
        n = s["solvers"][name]["nees_planar"]["all"]
        assert n["band95"][0] <= n["mean"] <= n["band95"][1], (name, n["mean"], n["band95"])
    for f in ("table.md", "table.csv", "frames.csv", "errors_vs_distance.png"):
        assert (out / f).stat().st_size > 100
    assert "| lowe |" in (out / "table.md").read_text()
    assert "| lowe | fidtrack | side |" in (out / "table.md").read_text()
    # the computed targets: each verdict is its measured value against its limit, as frames.csv gives it
    rows = [r for r in csv.DictReader((out / "frames.csv").open()) if r["solver"] == "lowe"
            and r["sweep"] == "envelope" and r.get("e12_err")]
    t = {x["target"]: x for x in s["targets"]}
    p95 = np.percentile(np.abs([float(r["theta12_err_deg"]) for r in rows]), 95)
    th = t["theta12 error p95 <= 0.15 deg"]
    assert th["measured"] == pytest.approx(p95) and th["met"] == (p95 <= 0.15)
    assert th["below_crlb"] == (0.15 < th["crlb"])
    assert "## Targets (computed)" in (out / "table.md").read_text()
    # the bound at the truth against Lowe's own covariance at its estimate (two computations of the same
    # information, at different poses): measured median ratio 1.0002 on 144 frames (5-95 %: 0.999-1.08)
    ratio = np.median([float(r["sd_theta12_deg"]) / float(r["crlb_sd_theta12_deg"]) for r in rows])
    assert 0.97 <= ratio <= 1.03, ratio


def test_detect_with_calib_and_structure_adds_robot_poses(renderer, spec, tmp_path):
    from fidtrack.vision.app.render_run import render_to_dir
    from fidtrack.vision.camera.model import CameraModel
    from fidtrack.vision.geometry.transforms import wrap_angle

    frames = tmp_path / "f"
    renderer.set_camera(CameraModel.default())
    render_to_dir(frames, "envelope", 12, 9, CameraModel.default(), spec, renderer=renderer)
    out = tmp_path / "d.jsonl"
    assert main(["detect", str(frames), "--calib", str(DEFAULT_CAMERA), "--structure", str(DEFAULT_STRUCTURE),
                 "--out", str(out)]) == 0
    truth = {json.loads(l)["image"]: json.loads(l) for l in (frames / "truth.jsonl").read_text().splitlines()}
    for line in out.read_text().splitlines():
        r = json.loads(line)
        rb = r["robots"][0]
        t = truth[r["image"].split("/")[-1]]["robots"][0]["planar"]
        assert rb["solver"] == "lowe" and rb["converged"]
        assert abs(rb["planar"]["e12"] - t["e12"]) < 0.01 * t["e12"]
        assert abs(math.degrees(wrap_angle(rb["planar"]["theta12"] - t["theta12"]))) < 2
        cov = np.asarray(rb["planar_cov"])
        assert cov.shape == (3, 3) and np.all(np.linalg.eigvalsh(cov) > 0)
        assert np.asarray(rb["T_cam_robot"]).shape == (4, 4)


def test_the_bound_against_a_finite_difference_jacobian(spec):
    """``crlb()`` (the eval's "at the CRLB" column, and the sd / CRLB ratio above) and the solvers' covariances
    take their Jacobian from ``residuals_and_jacobian``; here the Fisher information is built from OpenCV's
    ``projectPoints`` differentiated by central differences over the same parameters (a left rotation
    perturbation, then the translation), so a wrong analytic Jacobian fails. Measured: largest relative
    difference of the bound's diagonal 1.7e-9 over these poses (`-s` prints it); the bound is 1e-6."""
    import cv2

    from fidtrack.vision.camera.model import CameraModel
    from fidtrack.vision.geometry.transforms import inv_T, planar_T
    from fidtrack.vision.pose.crlb import crlb

    cam = CameraModel.default()
    assert cam.K[0, 1] == 0  # projectPoints has no skew
    rng = np.random.default_rng(4)
    P = np.concatenate([spec.code_corners(f) for f in (1, 2, 3)])
    worst = 0.0
    for _ in range(6):
        T = inv_T(cam.T_B_C) @ planar_T(0.3 + rng.uniform(0.5, 2.0), rng.uniform(-0.2, 0.2), rng.uniform(-0.5, 0.5))

        def uv(p, T=T):
            R = cv2.Rodrigues(p[:3])[0] @ T[:3, :3]
            return cv2.projectPoints(P, cv2.Rodrigues(R)[0], T[:3, 3] + p[3:], cam.K, None)[0].reshape(-1)

        h = 1e-6
        J = np.column_stack([(uv(h * e) - uv(-h * e)) / (2 * h) for e in np.eye(6)])
        ref = np.linalg.inv(J.T @ J) * 0.5**2
        C = crlb(T, P, cam, 0.5)
        worst = max(worst, float(np.max(np.abs(np.diag(C) / np.diag(ref) - 1))))
        np.testing.assert_allclose(C, ref, rtol=1e-6, atol=1e-6 * np.abs(ref).max())
    print(f"largest relative difference of the bound's diagonal: {worst:.1e}")
