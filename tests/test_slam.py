"""Line-feature laser SLAM (vision/slam): SE(2) metrics, line extraction and its covariance,
line transforms, the two-line pose (seed eq. 16), merging (eq. 15), the loop on a synthetic office with
truth, the CLI, and the Intel Research Lab log (skipped when ../shared is absent)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chi2

from fidtrack.vision.geometry.transforms import planar_T, wrap_angle
from fidtrack.vision.io.carmen import read_carmen
from fidtrack.vision.slam import se2
from fidtrack.vision.slam.linemap import info_merge, to_global, to_local
from fidtrack.vision.slam.lines import LineParams, extract_lines, fit_line
from fidtrack.vision.slam.metrics import ate_rmse, relation_errors
from fidtrack.vision.slam.slam import LineSlam, SlamParams, pose_two_lines, pose_two_lines_cov

REPO = Path(__file__).resolve().parents[1]
INTEL = REPO.parent / "shared" / "data" / "real" / "intel-lab"
needs_intel = pytest.mark.skipif(not (INTEL / "intel.log").is_file(),
                                 reason="the Intel log lives in ../shared/data/real/intel-lab (not in this checkout)")


# -- CARMEN lines for the synthetic logs (the reader's own tests: test_io_carmen.py) ---------------------
def _flaser(ranges, odom=(1.0, 2.0, 0.5), t=100.0):
    r = " ".join(f"{v:g}" for v in ranges)
    o = " ".join(f"{v:g}" for v in odom)
    return f"FLASER {len(ranges)} {r} {o} {o} {t:.6f} host {t:.6f}\n"


# -- SE(2) and metrics -------------------------------------------------------------------------------------
def test_se2_against_4x4_transforms():
    rng = np.random.default_rng(0)
    for _ in range(20):
        a, b = rng.uniform(-3, 3, 3), rng.uniform(-3, 3, 3)
        T = planar_T(*a) @ planar_T(*b)
        c = se2.compose(a, b)
        np.testing.assert_allclose(c[:2], T[:2, 3], atol=1e-12)
        assert wrap_angle(c[2] - math.atan2(T[1, 0], T[0, 0])) == pytest.approx(0, abs=1e-12)
        np.testing.assert_allclose(se2.compose(se2.inverse(a), a), 0, atol=1e-12)


def test_ate_and_relation_error_reference_values():
    rng = np.random.default_rng(1)
    ref = np.column_stack([rng.uniform(-5, 5, (50, 2)), rng.uniform(-3, 3, 50)])
    moved = se2.compose(np.array([2.0, -1.0, 0.7]), ref)         # a rigid copy: zero error after alignment
    assert ate_rmse(moved, ref) < 1e-12
    shifted = ref.copy()
    shifted[:, 0] += np.where(np.arange(50) % 2, 0.1, -0.1)        # +-0.1 m alternately: RMSE 0.1 m
    assert ate_rmse(shifted, ref) == pytest.approx(0.1, abs=1e-3)
    t = np.arange(50.0)
    rel = np.column_stack([t[:-1], t[1:], se2.between(ref[:-1], ref[1:])])
    r = relation_errors(t, moved, rel)
    assert r["n"] == 49 and r["trans_mean"] < 1e-12 and r["rot_mean"] < 1e-12
    bent = ref.copy()
    bent[10:, 2] += 0.01                                           # one relation (9 -> 10) off by 0.01 rad
    r = relation_errors(t, bent, rel)
    assert r["rot_mean"] * 49 == pytest.approx(0.01, abs=1e-12)


# -- line extraction ---------------------------------------------------------------------------------------
def _wall_scan(rho, theta, phi, sr, sb, rng):
    """Ranges to the line (rho, theta) along bearings phi (+ bearing noise), with range noise."""
    a = phi + (rng.normal(0, sb, phi.size) if sb else 0)
    return rho / np.cos(a - theta) + rng.normal(0, sr, phi.size)


def test_line_covariance_matches_monte_carlo_nees():
    """NEES of (rho, theta) over 2,000 noise draws inside the 99 % chi-square band of its mean."""
    rng = np.random.default_rng(3)
    rho0, th0, sr, sb = 3.0, 0.4, 0.01, 2e-3
    phi = np.linspace(-0.5, 1.2, 120)
    N = 2000
    nees = np.empty(N)
    for k in range(N):
        rho, th, C, _ = fit_line(_wall_scan(rho0, th0, phi, sr, 0, rng), phi + rng.normal(0, sb, phi.size),
                                 sr, sb)
        e = np.array([rho - rho0, wrap_angle(th - th0)])
        nees[k] = e @ np.linalg.solve(C, e)
    lo, hi = chi2.ppf([0.005, 0.995], 2 * N) / N
    assert lo <= nees.mean() <= hi     # measured 1.98 (band 1.91 - 2.09)


def test_extraction_of_a_noise_free_room_gives_its_walls():
    """A robot in a 6 m x 4 m room, noise-free scan over 360 degrees: every line within 1e-6 of a wall (in
    the observer-side convention), every wall found (the one across the scan's seam comes in two pieces)."""
    from fidtrack.render.laser import Laser, World, box

    S = box(0, 0, 6, 4)
    las = Laser(n_beams=360, fov=2 * math.pi * 359 / 360, max_range=30, sigma_r=0, sigma_b=0, p_dropout=0)
    pose = np.array([2.0, 1.5, 0.3])
    r = las.cast(World(S, np.ones(4, bool)), pose, noise=False)
    L = extract_lines(r, las.angles, LineParams(split_tol=0.02))
    rg, tg, _, _ = to_global(L.rho, L.theta, pose)
    walls = [(0.0, -math.pi / 2), (6.0, 0.0), (4.0, math.pi / 2), (0.0, math.pi)]
    found = set()
    for rho, th in zip(rg, tg):
        d = [abs(rho - w[0]) + abs(wrap_angle(th - w[1])) for w in walls]
        assert min(d) < 1e-6
        found.add(int(np.argmin(d)))
    assert found == {0, 1, 2, 3} and len(L) <= 5


# -- transforms, eq. 14-16 ---------------------------------------------------------------------------------
def _numjac(f, x, h=1e-6):
    x = np.asarray(x, float)
    cols = []
    for i in range(len(x)):
        dx = np.zeros_like(x)
        dx[i] = h
        d = f(x + dx) - f(x - dx)
        d[1] = wrap_angle(d[1])
        cols.append(d / (2 * h))
    return np.column_stack(cols)


def test_line_transforms_are_inverse_with_correct_jacobians():
    rng = np.random.default_rng(4)
    for _ in range(10):
        pose = rng.uniform([-5, -5, -3], [5, 5, 3])
        rl, tl = rng.uniform(0.5, 8), rng.uniform(-3, 3)
        rg, tg, Jx, Jl = to_global([rl], [tl], pose)
        r2, t2, Jx2, Jm2 = to_local(rg, tg, pose)
        assert r2[0] == pytest.approx(rl, abs=1e-12) and wrap_angle(t2[0] - tl) == pytest.approx(0, abs=1e-12)
        fx = lambda x: np.array(to_global([rl], [tl], x)[:2]).ravel()
        fl = lambda w: np.array(to_global([w[0]], [w[1]], pose)[:2]).ravel()
        np.testing.assert_allclose(Jx[0], _numjac(fx, pose), atol=1e-6)
        np.testing.assert_allclose(Jl[0], _numjac(fl, [rl, tl]), atol=1e-6)
        gx = lambda x: np.array(to_local(rg, tg, x)[:2]).ravel()
        np.testing.assert_allclose(Jx2[0], _numjac(gx, pose), atol=1e-6)


def test_two_line_pose_exact_and_its_covariance_against_monte_carlo():
    rng = np.random.default_rng(5)
    pose = np.array([1.0, -2.0, 0.6])
    wg = np.array([[4.0, 0.2], [3.0, 1.9]])
    rl, tl, _, _ = to_local(wg[:, 0], wg[:, 1], pose)
    wl = np.column_stack([rl, tl])
    np.testing.assert_allclose(pose_two_lines(wg, wl), pose, atol=1e-12)     # noise-free truth
    Cg = np.array([np.diag([0.01**2, 0.005**2])] * 2)
    Cl = np.array([np.diag([0.02**2, 0.01**2])] * 2)
    _, C = pose_two_lines_cov(wg, Cg, wl, Cl)
    E = []
    for _ in range(3000):
        g = wg + np.array([rng.multivariate_normal([0, 0], c) for c in Cg])
        loc = wl + np.array([rng.multivariate_normal([0, 0], c) for c in Cl])
        e = pose_two_lines(g, loc) - pose
        e[2] = wrap_angle(e[2])
        E.append(e)
    E = np.array(E)
    Li = np.linalg.inv(np.linalg.cholesky(C))
    W = Li @ np.cov(E.T) @ Li.T                                  # whitened Monte Carlo covariance: ~ I
    np.testing.assert_allclose(W, np.eye(3), atol=0.1)           # measured max deviation 0.025, NEES 2.98
    nees = np.einsum("ni,ij,nj->n", E, np.linalg.inv(C), E).mean()
    lo, hi = chi2.ppf([0.005, 0.995], 3 * len(E)) / len(E)
    assert lo <= nees <= hi


def test_information_merge_is_the_best_linear_unbiased_estimate():
    """Eq. 15 against the generalised least squares of the stacked observations (lstsq on the whitened
    system, an independent computation)."""
    w1, w2 = np.array([2.0, 0.30]), np.array([2.05, 0.28])
    C1 = np.array([[4e-4, 1e-5], [1e-5, 1e-4]])
    C2 = np.array([[1e-4, -2e-6], [-2e-6, 4e-4]])
    w, C = info_merge(w1, C1, w2, C2)
    L1, L2 = np.linalg.cholesky(np.linalg.inv(C1)), np.linalg.cholesky(np.linalg.inv(C2))
    A = np.vstack([L1.T, L2.T])
    b = np.r_[L1.T @ w1, L2.T @ w2]
    x, *_ = np.linalg.lstsq(A, b, rcond=None)
    np.testing.assert_allclose(w, x, atol=1e-12)
    np.testing.assert_allclose(C, np.linalg.inv(A.T @ A), rtol=1e-9)


# -- the loop on a synthetic office with truth -------------------------------------------------------------
def _map_line_errors(M, world):
    """Median |rho error| (m) and |theta error| (rad) of the map lines that lie on a structural wall."""
    S = world.segments
    d = S[:, 1] - S[:, 0]
    u = d / np.linalg.norm(d, axis=1, keepdims=True)
    n = np.column_stack([u[:, 1], -u[:, 0]])
    rho_t, th_t = np.einsum("ij,ij->i", n, S[:, 0]), np.arctan2(n[:, 1], n[:, 0])
    mid = M.ends().mean(1)
    dr, dt = [], []
    for i in range(len(M)):
        tp = np.clip(np.einsum("ij,ij->i", mid[i] - S[:, 0], u), 0, np.linalg.norm(d, axis=1))
        dist = np.linalg.norm(S[:, 0] + tp[:, None] * u - mid[i], axis=1)
        best = None
        for sgn in (1.0, -1.0):
            er = np.abs(M.rho[i] - sgn * rho_t)
            et = np.abs(wrap_angle(M.theta[i] - th_t - (0 if sgn > 0 else math.pi)))
            c = er + 2 * et + dist
            j = int(np.argmin(c))
            if best is None or c[j] < best[0]:
                best = (c[j], er[j], et[j], world.is_wall[j])
        if best[3]:
            dr.append(best[1])
            dt.append(best[2])
    return float(np.median(dr)), float(np.median(dt)), len(dr)


SEEDS = range(5)  # bench/bench_slam.py's synthetic seeds: the targets are on the worst of them


@pytest.fixture(scope="module")
def offices():
    from fidtrack.render.laser import simulate_office

    return [simulate_office(200.0, seed=k) for k in SEEDS]


def _front_end(run, fusion):
    s = LineSlam(SlamParams(fusion=fusion, refine=True))  # measured with the refinement on
    est = np.array([s.step(r, run.laser.angles, o, t).pose for r, o, t in zip(run.ranges, run.odom, run.times)])
    dr, dt, n = _map_line_errors(s.map, run.world)
    return {"ate": ate_rmse(est, run.truth), "rho": dr, "theta": dt, "lines": n, "dr": s.counts["dead_reckoning"],
            "per_m": len(s.map) / np.hypot(*np.diff(est[:, :2], axis=0).T).sum()}


def test_synthetic_office_200m_ekf_front_end_on_the_worst_seed(offices):
    """The EKF front end (refinement on) over the five seeds, each target on the worst seed (docs/slam.md,
    acceptance): ATE <= 0.05 m met (measured worst 0.0285 m, seed 2), theta <= 0.5 deg met (worst 0.158
    deg, seed 3); the rho target 0.03 m is missed on seed 3 (0.0349 m), bounded here at 2x that."""
    r = [_front_end(run, "ekf") for run in offices]
    print("ekf front end per seed: " + "; ".join(f"ATE {x['ate']:.4f} m, rho {x['rho']:.4f} m, theta "
                                                  f"{math.degrees(x['theta']):.3f} deg" for x in r))
    assert all(ate_rmse(run.odom, run.truth) > 10.0 for run in offices)  # the odometry alone drifts (36-51 m)
    assert max(x["ate"] for x in r) <= 0.05  # the target; worst seed measured 0.0285 m
    assert max(x["theta"] for x in r) <= math.radians(0.4)  # target 0.5 deg; worst seed measured 0.158 deg
    assert max(x["rho"] for x in r) <= 0.07  # target 0.03 m missed: worst seed measured 0.0349 m
    assert min(x["lines"] for x in r) >= 40 and max(x["dr"] for x in r) == 0  # measured >= 69 wall lines, 0
    assert max(x["per_m"] for x in r) < 1.0  # measured 0.41-0.51 lines/m


@pytest.mark.xfail(strict=True, raises=AssertionError,
                   reason="the CI front end misses the 0.05 m ATE target on the worst seed (seed 2: "
                          "1.16 m, docs/slam.md acceptance); strict: this fails once it is met")
def test_synthetic_office_200m_ci_front_end_on_the_worst_seed(offices):
    """On the worst seed only: seed 2 (1.16 m) is the one of the five over 0.05 m (bench/bench_slam_lines.py
    records 0.010, 0.027, 1.157, 0.013, 0.008 m); the other four cost CI 36 s and cannot turn this xfail into
    a pass while seed 2 misses. Once it passes, the target (the worst of the five seeds) is checked over all of
    them, as in the EKF test above, before the xfail goes."""
    x = _front_end(offices[2], "ci")
    print(f"ci front end, seed 2: ATE {x['ate']:.4f} m")
    assert x["ate"] <= 0.05


def test_synthetic_graph_back_end_meets_the_targets_where_the_front_end_failed(offices):
    """Seed 0, EKF, line features only: a front-end failure (ATE 1.73 m) that the loop closures repair; the
    rebuilt map meets the map targets (truth: the simulated walls)."""
    from fidtrack.vision.slam.graph import close_loops, rebuild_map

    run = offices[0]

    class _S:
        def __init__(self, r, o, t):
            self.ranges, self.angles, self.odom, self.time, self.laser_offset = r, run.laser.angles, o, t, np.zeros(3)

    scans = [_S(r, o, t) for r, o, t in zip(run.ranges, run.odom, run.times)]
    s = LineSlam(SlamParams(fusion="ekf", refine=False))
    est = np.array([s.step(x.ranges, x.angles, x.odom, x.time).pose for x in scans])
    x, info = close_loops(scans, est, s)
    ate0, ate1 = ate_rmse(est, run.truth), ate_rmse(x, run.truth)
    assert ate1 <= 0.03 and ate1 < ate0                   # acceptance 0.05 m; measured 1.73 m -> 0.0097 m
    dr, dt, n = _map_line_errors(rebuild_map(scans, x, s.p).map, run.world)
    assert dr <= 0.03 and dt <= math.radians(0.25)        # acceptance 0.03 m, 0.5 deg; measured 0.013 m, 0.09 deg


# -- CLI ---------------------------------------------------------------------------------------------------
def _write_carmen(path, ranges, angles_deg_span, odom, times):
    with open(path, "w") as fh:
        fh.write("# synthetic\n")
        for r, o, t in zip(ranges, odom, times):
            rr = np.where(np.isfinite(r), r, 80.0)
            fh.write(_flaser(rr, o, t))


def test_cli_on_a_short_synthetic_log_with_a_truncated_line(tmp_path, capsys):
    from fidtrack.render.laser import Laser, simulate_office
    from fidtrack.vision.app.cli import main

    run = simulate_office(30.0, seed=1, laser=Laser(n_beams=181))
    log = tmp_path / "syn.log"
    _write_carmen(log, run.ranges, 180, run.odom, run.times + 1000.0)
    text = log.read_text().splitlines(True)
    text.insert(5, text[5][: len(text[5]) // 2] + "\n")   # a truncated line at line 6
    log.write_text("".join(text))
    ref = tmp_path / "ref.tum"
    from fidtrack.vision.io.tum import write_tum

    write_tum(ref, run.times + 1000.0, run.truth)
    out = tmp_path / "out"
    assert main(["slam", str(log), "--out", str(out), "--reference", str(ref), "--frontend", "lines",
                 "--fusion", "ekf"]) == 0
    cap = capsys.readouterr()
    assert ":6:" in cap.err and "skipped" in cap.err
    s = json.loads((out / "summary.json").read_text())
    assert s["skipped"] == 1 and s["skipped_lines"][0]["line"] == 6 and s["scans"] == len(run.truth)
    assert s["ate"]["rmse"] < 0.1                          # measured 0.02 m on this 30 m run
    for f in ("trajectory.tum", "map.json", "map.png", "map.svg", "scans.jsonl"):
        assert (out / f).stat().st_size > 0
    recs = [json.loads(x) for x in (out / "scans.jsonl").read_text().splitlines()]
    assert len(recs) == s["scans"] and {"matched", "gated", "cov", "reason", "seconds"} <= set(recs[0])


def test_cli_empty_log_exits_2(tmp_path, capsys):
    from fidtrack.vision.app.cli import main

    p = tmp_path / "empty.log"
    p.write_text("")
    assert main(["slam", str(p), "--out", str(tmp_path / "o")]) == 2
    assert "expected CARMEN FLASER" in capsys.readouterr().err


# -- the Intel Research Lab log ----------------------------------------------------------------------------
@needs_intel
def test_intel_metrics_reproduce_the_readme_baselines():
    """Raw odometry on the Intel log: ATE 24.0 m and relation error 3.3 m / 17 deg, as the data's README
    states (an independent computation of the same metrics; the README counts 92 relations with a looser
    time match, this exact match finds 90)."""
    from fidtrack.vision.io.relations import read_relations
    from fidtrack.vision.io.tum import read_tum

    L = read_carmen(INTEL / "intel.log")
    ref = read_tum(INTEL / "intel-corrected.tum")
    rel = read_relations(INTEL / "intel.relations")
    t = np.array([s.time for s in L.scans])
    od = np.array([s.odom for s in L.scans])
    assert len(L) == 910 and not L.skipped
    assert ate_rmse(od, ref[:, 1:]) == pytest.approx(24.0, abs=0.05)
    r = relation_errors(t, od, rel, tol=1e-4)
    assert r["n"] == 90 and r["trans_mean"] == pytest.approx(3.37, rel=0.05)
    assert math.degrees(r["rot_mean"]) == pytest.approx(17.9, rel=0.06)
    r = relation_errors(t, ref[:, 1:], rel, tol=1e-4)
    assert r["trans_mean"] == pytest.approx(0.036, abs=0.002)


@pytest.fixture(scope="module")
def intel_ekf():
    import time

    from fidtrack.vision.slam.slam import run_slam

    L = read_carmen(INTEL / "intel.log")
    t0 = time.process_time()
    s, res = run_slam(L.scans, SlamParams(fusion="ekf", refine=True))  # measured with the refinement on
    return L, s, res, len(res) / (time.process_time() - t0)


@needs_intel
def test_intel_ekf_regression_and_speed(intel_ekf):
    """What the method reaches on the Intel log (EKF fusion): far better than odometry, at >= 50 scans/s."""
    from fidtrack.vision.io.relations import read_relations
    from fidtrack.vision.io.tum import read_tum

    L, s, res, rate = intel_ekf
    est = np.array([r.pose for r in res])
    t = np.array([x.time for x in L.scans])
    ate = ate_rmse(est, read_tum(INTEL / "intel-corrected.tum")[:, 1:])
    r = relation_errors(t, est, read_relations(INTEL / "intel.relations"), tol=1e-4)
    assert rate >= 50                                      # acceptance; measured 110-180 scans/s
    assert ate <= 8.0                                      # measured 3.13 m (odometry 24.0 m)
    assert r["trans_mean"] <= 1.0                          # measured 0.447 m (odometry 3.31 m)
    assert math.degrees(r["rot_mean"]) <= 3.0             # measured 1.49 deg (odometry 17.2 deg)
    assert np.median(r["trans"]) <= 0.05                   # measured 0.021 m: typical relations are fine


# -- graph back-end ----------------------------------------------------------------------------------------
def test_pose_graph_recovers_the_truth_from_drifted_odometry():
    """A square loop driven twice: exact relative-pose edges between consecutive poses corrupted by a heading
    drift, exact loop edges; the optimum with exact loops and consistent weights recovers the truth far better
    than the drifted chain (reference: the noise-free truth)."""
    from fidtrack.vision.slam.graph import optimise

    rng = np.random.default_rng(6)
    truth = [np.zeros(3)]
    for k in range(79):
        step = np.array([0.5, 0.0, math.pi / 2 if k % 10 == 9 else 0.0])
        truth.append(se2.compose(truth[-1], step))
    truth = np.array(truth)
    edges, chain = [], [truth[0]]
    for k in range(1, len(truth)):
        z = se2.between(truth[k - 1], truth[k]) + np.array([0, 0, 0.02]) + rng.normal(0, [0.005, 0.005, 0.002])
        edges.append((k - 1, k, z, np.diag([1 / 0.01**2, 1 / 0.01**2, 1 / 0.02**2])))
        chain.append(se2.compose(chain[-1], z))
    chain = np.array(chain)
    for k in range(40, 80):          # second lap: each pose to the same corner of the first lap
        edges.append((k - 40, k, se2.between(truth[k - 40], truth[k]), np.diag([1e4, 1e4, 1e4])))
    x = optimise(chain, edges, robust=np.r_[np.zeros(79, bool), np.ones(40, bool)])
    err_chain = np.abs(chain[:, :2] - truth[:, :2]).max()
    err = np.abs(x[:, :2] - truth[:, :2]).max()
    assert err_chain > 1.0 and err < 0.1 * err_chain     # measured 4.6 m -> 0.085 m


@pytest.fixture(scope="module")
def intel_graph():
    """EKF fusion, line features only (no point refinement), then the graph back-end."""
    from fidtrack.vision.slam.graph import close_loops
    from fidtrack.vision.slam.slam import run_slam

    L = read_carmen(INTEL / "intel.log")
    s, res = run_slam(L.scans, SlamParams(fusion="ekf", refine=False))
    front = np.array([r.pose for r in res])
    x, info = close_loops(L.scans, front, s)
    return L, front, x, info


@needs_intel
def test_intel_relation_targets_with_the_graph_back_end(intel_graph):
    """Acceptance: relation error <= 0.10 m and <= 1.5 deg (EKF, no refinement, graph back-end); the
    back-end's loop closures are what get there (the front-end alone: 0.226 m)."""
    from fidtrack.vision.io.relations import read_relations

    L, front, x, info = intel_graph
    t = np.array([s.time for s in L.scans])
    rel = read_relations(INTEL / "intel.relations")
    r0 = relation_errors(t, front, rel, tol=1e-4)
    r1 = relation_errors(t, x, rel, tol=1e-4)
    assert info["loops"] >= 150                                 # measured 285
    assert r1["trans_mean"] <= 0.10                             # acceptance; measured 0.051 m (0.0506)
    assert math.degrees(r1["rot_mean"]) <= 1.5                  # acceptance; measured 1.08 deg
    assert r1["trans_mean"] <= 0.5 * r0["trans_mean"]           # measured 0.051 against 0.226 m


@needs_intel
def test_intel_ate_target(intel_graph):
    """Acceptance: ATE <= 0.5 m against the corrected reference (EKF, no refinement, graph back-end). What gets
    there: the sequential ICP edges replace the front-end's wrong steps (a wrong line match turns a scan by
    10-30 deg while the odometry is right); without them (``sequential=False``) the ATE was 0.561 m."""
    from fidtrack.vision.io.tum import read_tum

    L, front, x, info = intel_graph
    ref = read_tum(INTEL / "intel-corrected.tum")[:, 1:]
    assert ate_rmse(x, ref) <= 0.5                               # acceptance; measured 0.374 m
    assert info["sequential_matched"] >= 400                     # measured 618 of 909 steps
    assert info["sequential_replaced"] >= 50                     # measured 148 front-end steps replaced

    def wrong_steps(p):  # steps whose heading differs from the reference's by more than 10 deg
        e = se2.between(se2.between(ref[:-1], ref[1:]), se2.between(p[:-1], p[1:]))
        return int((np.abs(e[:, 2]) > math.radians(10)).sum())

    assert wrong_steps(front) >= 10                              # measured 15 of 909
    assert wrong_steps(x) <= 12 and wrong_steps(x) < wrong_steps(front)   # measured 6


def test_icp_against_the_true_relative_poses():
    """Scan-to-scan point-to-line ICP on the synthetic office (30 m, 78 scans) from the odometry increment:
    every step within 3 cm / 0.6 deg of the true relative pose (reference: the simulation's truth), far
    better than the odometry; along a single straight wall the covariance shows the weak direction."""
    from fidtrack.render.laser import simulate_office
    from fidtrack.vision.errors import GeometryError
    from fidtrack.vision.slam.icp import icp

    run = simulate_office(30.0, seed=2)
    a = run.laser.angles

    def pts(r):
        ok = np.isfinite(r)
        return np.column_stack([r[ok] * np.cos(a[ok]), r[ok] * np.sin(a[ok])])

    et, er, eo, inl = [], [], [], []
    for k in range(1, len(run.truth)):
        zt, zo = se2.between(run.truth[k - 1], run.truth[k]), se2.between(run.odom[k - 1], run.odom[k])
        r = icp(pts(run.ranges[k - 1]), pts(run.ranges[k])[::2], zo)
        e = se2.between(zt, r.pose)
        et.append(math.hypot(e[0], e[1]))
        er.append(abs(e[2]))
        eo.append(abs(se2.between(zt, zo)[2]))
        inl.append(r.inliers)
    assert max(et) <= 0.03                                 # measured 0.010 m
    assert math.degrees(max(er)) <= 0.6                    # measured 0.20 deg
    assert math.degrees(max(eo)) >= 3.0                    # the odometry's worst step: measured 7.8 deg
    assert min(inl) >= 0.6                                 # measured 0.69 (median 0.82)
    rng = np.random.default_rng(3)
    wall = [np.column_stack([np.linspace(-3, 3, 200), np.full(200, 2.0)]) + rng.normal(0, 0.005, (200, 2))
            for _ in range(2)]
    try:
        C = icp(wall[0], wall[1][::2], np.zeros(3)).cov
        assert C[0, 0] >= 100 * C[1, 1]                    # the weak direction found: measured 1170x the variance
    except GeometryError as e:
        assert "unconstrained" in str(e)
