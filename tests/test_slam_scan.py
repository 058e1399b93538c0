"""The scan-to-map SLAM (vision/slam/scanmatch.py, mapper.py, backend.py; fidtrack slam's default front end):
the correlative search against a brute force, the matcher against the true relative pose, both pose-graph
back ends against each other and their marginals against the information they were given, a short synthetic
run against its truth (closures checked, counted), and the command's refusals (GTSAM missing: exit 3; bad
bags: exit 2)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from fidtrack.vision.slam import se2


def _room_scan(pose, n=361, seed=0):
    from fidtrack.render.laser import Laser, World, box, wall

    world = World(np.concatenate([box(0, 0, 8, 5), box(2, 1, 2.6, 1.8), wall(5, 3, 6.5, 4.2)]), np.ones(6, bool))
    las = Laser(n_beams=n, max_range=20.0)
    r = las.cast(world, pose, np.random.default_rng(seed))
    ok = np.isfinite(r)
    a = las.angles[ok]
    return np.column_stack([r[ok] * np.cos(a), r[ok] * np.sin(a)])


def test_branch_and_bound_finds_the_brute_force_maximum():
    """The branch and bound's pose and score equal an exhaustive numpy evaluation of every cell and rotation
    of the window (the same score, computed independently)."""
    from fidtrack.vision.slam.scanmatch import build_grid, correlative_search

    ref = _room_scan((3.0, 2.5, 0.3))
    pts = _room_scan((3.2, 2.4, 0.35), seed=1)
    g = build_grid(ref)
    guess = np.array([0.1, -0.05, 0.02])
    win, wth, st = 0.3, math.radians(6), math.radians(0.5)
    s = correlative_search(g, pts, guess, win, wth, st)
    n, m = int(math.ceil(win / g.res)), int(math.ceil(wth / st))
    best = (-1, None)
    H, W = g.field.shape
    for phi in guess[2] + st * np.arange(-m, m + 1):
        c, sn = math.cos(phi), math.sin(phi)
        q = pts @ np.array([[c, sn], [-sn, c]]) + guess[:2]
        ij = np.round((q - g.origin) / g.res).astype(int)
        for a in range(-n, n + 1):
            for b in range(-n, n + 1):
                i, j = ij[:, 1] + a, ij[:, 0] + b
                ok = (i >= 0) & (i < H) & (j >= 0) & (j < W)
                sc = g.field[i[ok], j[ok]].sum() / len(pts)
                if sc > best[0] + 1e-9:
                    best = (sc, np.array([guess[0] + b * g.res, guess[1] + a * g.res, phi]))
    assert s.score == pytest.approx(best[0], abs=1e-5)
    np.testing.assert_allclose(s.pose, best[1], atol=1e-9)
    assert s.evaluated < (2 * n + 1) ** 2 * (2 * m + 1)     # the bound pruned part of the window


def test_match_recovers_the_true_relative_pose_despite_a_heading_error():
    """A scan 0.2 m and 3 deg from the reference, the guess 8 deg off in heading (a bad odometry step): the
    matched pose is the truth within 1 cm and 0.1 deg (measured 0.002 m, 0.02 deg)."""
    from fidtrack.vision.slam.scanmatch import build_grid, match

    x0, x1 = np.array([3.0, 2.5, 0.3]), np.array([3.15, 2.62, 0.3 + math.radians(3)])
    ref = _room_scan(x0)
    true = se2.between(x0, x1)
    r = match(build_grid(ref), _room_scan(x1, seed=2), true + [0.1, -0.1, math.radians(8)], 0.4,
              math.radians(15))
    e = se2.between(true, r.pose)
    assert math.hypot(e[0], e[1]) < 0.01 and abs(e[2]) < math.radians(0.1), e
    assert r.inliers > 0.9 and r.score > 0.8


def _square_graph(optimizer):
    """A two-lap square, odometry-like edges with a heading bias, three loop edges from the truth."""
    from fidtrack.vision.slam.backend import PoseGraph

    truth = [np.array([0.0, 0.0, 0.0])]
    for k in range(1, 33):
        truth.append(se2.compose(truth[-1], [1.0, 0.0, math.pi / 2 if k % 4 == 0 else 0.0]))
    truth = np.array(truth)
    G = PoseGraph(optimizer)
    x = truth[0]
    C = np.diag([0.02**2, 0.02**2, 0.01**2])
    G.add_pose(x)
    for k in range(1, len(truth)):
        z = se2.between(truth[k - 1], truth[k]) + [0.0, 0.0, 0.02]
        x = se2.compose(x, z)
        G.add_pose(x)
        G.add_between(k - 1, k, z, C)
        G.update()
    for i, j in ((0, 16), (4, 20), (8, 32)):
        G.add_between(i, j, se2.between(truth[i], truth[j]), np.diag([0.01**2, 0.01**2, 0.005**2]), robust=False,
                      loop=True)
    G.update()
    return truth, G.finish()


def test_gtsam_and_gauss_newton_agree_and_their_marginals_hold_the_given_information():
    """The same graph through GTSAM and through the package's Gauss-Newton: the same optimum (within 10 um,
    the two parametrise the error differently: measured 2e-6 m) and much closer to the truth than the drifted
    chain; the
    relative covariance of the first step, before any loop, from each: the same matrix (measured within 2 %)."""
    pytest.importorskip("gtsam", reason="the GTSAM back end needs the optional gtsam package (pip install "
                                        "'fidtrack[slam]')")
    t, (xg, cg, rg) = _square_graph("gtsam")
    _, (xn, cn, rn) = _square_graph("gauss-newton")
    np.testing.assert_allclose(xg, xn, atol=1e-5)  # measured 2e-6 m
    d = np.hypot(*(xg[:, :2] - t[:, :2]).T).max()
    assert d < 0.3, d                              # measured 0.13 m; the chain alone drifts 1.7 m
    np.testing.assert_allclose(rg[0], rn[0], rtol=0.02, atol=1e-6)    # diagonal 3.5e-4, 8e-5
    assert np.all(np.linalg.eigvalsh(cg[1:]) > 0)


def test_marginal_relative_covariance_of_a_chain_is_the_factors_own():
    """A chain of between-factors only (two parallel factors per step): the relative covariance of each step
    from the marginals equals the inverse of the two factors' summed information (an independent sum)."""
    from fidtrack.vision.slam.backend import PoseGraph

    for opt in ("gtsam", "gauss-newton"):
        if opt == "gtsam":
            pytest.importorskip("gtsam", reason="needs the optional gtsam package (pip install 'fidtrack[slam]')")
        G = PoseGraph(opt)
        A, B = np.diag([0.03**2, 0.01**2, 0.02**2]), np.diag([0.05**2, 0.05**2, 0.01**2])
        x = np.zeros(3)
        G.add_pose(x)
        for k in range(1, 6):
            z = np.array([0.8, 0.1, 0.3])
            x = se2.compose(x, z)
            G.add_pose(x)
            G.add_between(k - 1, k, z, A)
            G.add_between(k - 1, k, z, B)
            G.update()
        _, _, rel = G.finish()
        want = np.linalg.inv(np.linalg.inv(A) + np.linalg.inv(B))
        for R in rel:
            np.testing.assert_allclose(R, want, rtol=0.02, atol=1e-7)      # diagonal 1e-4 to 7e-4


@pytest.fixture(scope="module")
def short_run():
    """The office floor, 120 m (one and a half laps), 3 deg/step of heading noise and slip."""
    from fidtrack.render.laser import OdometryNoise, simulate_floor

    return simulate_floor("office", 120.0, seed=3, noise=OdometryNoise(sigma_yaw=math.radians(3), slip_prob=0.1,
                                                                       slip_max=0.3))


def test_short_synthetic_run_against_its_truth(short_run, tmp_path):
    """fidtrack slam's library run on a synthetic log with its truth: ATE within 7 cm (measured 0.035 m;
    the odometry's is metres), every closure accounted for (accepted + rejected by reason = candidates), none
    of the accepted ones off the truth, the outputs written (closures.jsonl, the plots)."""
    from fidtrack.vision.app.slam_run import run_log
    from fidtrack.vision.io.scans import LaserLog, Scan
    from fidtrack.vision.slam.metrics import ate_rmse

    pytest.importorskip("gtsam", reason="the default back end needs the optional gtsam package")
    run = short_run
    scans = [Scan(r, run.laser.angles, float(t), o, run.laser.max_range) for r, o, t in
             zip(run.ranges, run.odom, run.times)]
    s = run_log(LaserLog("syn", scans, [], {}, np.zeros((0, 4))), tmp_path / "o", truth=run.truth)
    est = np.array([json.loads(x)["pose"] for x in (tmp_path / "o" / "scans.jsonl").read_text().splitlines()])
    assert ate_rmse(est, run.truth) < 0.07 and ate_rmse(run.odom, run.truth) > 2.0
    c = s["closures"]
    assert c["accepted"] > 5 and c["wrong"] == 0
    assert c["candidates"] == c["accepted"] + sum(c["rejected"].values())
    recs = [json.loads(x) for x in (tmp_path / "o" / "closures.jsonl").read_text().splitlines()]
    assert len(recs) == c["candidates"] and sum(r["accepted"] for r in recs) == c["accepted"]
    assert all(r["reason"] in c["rejected"] for r in recs if not r["accepted"])
    for f in ("graph.png", "map.png", "map.json", "trajectory.tum"):
        assert (tmp_path / "o" / f).stat().st_size > 0


def test_slam_without_gtsam_exits_3_naming_the_install_line(tmp_path, capsys, monkeypatch):
    import sys

    from fidtrack.vision.app.cli import main

    monkeypatch.setitem(sys.modules, "gtsam", None)        # import gtsam -> ImportError
    log = tmp_path / "x.log"
    log.write_text("FLASER 3 1 1 1 0 0 0 0 0 0 1.0 h 1.0\n")
    assert main(["slam", str(log), "--out", str(tmp_path / "o")]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install 'fidtrack[slam]'" in err[0] and "gauss-newton" in err[0]
    assert not (tmp_path / "o").exists()


def _bag(path, scans=True, odom=True, short=False):
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    LS, OD, IM = T["sensor_msgs/msg/LaserScan"], T["nav_msgs/msg/Odometry"], T["std_msgs/msg/String"]
    H, Tm = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    g = {k: T[f"geometry_msgs/msg/{k}"] for k in ("PoseWithCovariance", "Pose", "Point", "Quaternion",
                                                  "TwistWithCovariance", "Twist", "Vector3")}
    with Writer(path, version=8) as w:
        cs = w.add_connection("/scan", LS.__msgtype__, typestore=ts) if scans else \
            w.add_connection("/chatter", IM.__msgtype__, typestore=ts)
        co = w.add_connection("/odom", OD.__msgtype__, typestore=ts) if odom else None
        for k in range(3):
            st = Tm(sec=10 + k, nanosec=0)
            if scans:
                n = 3 if short else 4
                m = LS(header=H(stamp=st, frame_id="laser"), angle_min=-1.0, angle_max=0.5, angle_increment=0.5,
                       time_increment=0.0, scan_time=0.0, range_min=0.05, range_max=30.0,
                       ranges=np.ones(n, np.float32), intensities=np.zeros(0, np.float32))
                w.write(cs, (10 + k) * 10**9, ts.serialize_cdr(m, LS.__msgtype__))
            else:
                w.write(cs, (10 + k) * 10**9, ts.serialize_cdr(IM(data="hi"), IM.__msgtype__))
            if co is not None:
                v0 = g["Vector3"](x=0.0, y=0.0, z=0.0)
                od = OD(header=H(stamp=st, frame_id="odom"), child_frame_id="base",
                        pose=g["PoseWithCovariance"](pose=g["Pose"](position=g["Point"](x=0.1 * k, y=0.0, z=0.0),
                                                                    orientation=g["Quaternion"](x=0.0, y=0.0, z=0.0,
                                                                                                w=1.0)),
                                                     covariance=np.zeros(36)),
                        twist=g["TwistWithCovariance"](twist=g["Twist"](linear=v0, angular=v0),
                                                       covariance=np.zeros(36)))
                w.write(co, (10 + k) * 10**9, ts.serialize_cdr(od, OD.__msgtype__))


@pytest.mark.parametrize("kind, words", [("no laser", "no sensor_msgs/LaserScan topic"),
                                         ("no odometry", "no nav_msgs/Odometry message"),
                                         ("short", "has 3 ranges, fewer than the 4 its angles state")])
def test_slam_refuses_a_bad_bag_in_one_line(tmp_path, capsys, kind, words):
    pytest.importorskip("rosbags", reason="ROS bags need the optional 'rosbags' package (pip install fidtrack[ros])")
    from fidtrack.vision.app.cli import main

    bag = tmp_path / "bag"
    _bag(bag, scans=kind != "no laser", odom=kind != "no odometry", short=kind == "short")
    assert main(["slam", str(bag), "--out", str(tmp_path / "o"), "--optimizer", "gauss-newton"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0], err


@pytest.mark.parametrize("extra", [["--fusion", "ci"], ["--refine"], ["--joint-compatibility"]])
def test_slam_refuses_line_loop_options_with_the_scan_front_end(tmp_path, capsys, extra):
    """``--fusion``, ``--refine`` and ``--joint-compatibility`` belong to ``--frontend lines``: with the default
    scan front end they would do nothing, so they are refused in one line (exit 2) before any output is made."""
    from fidtrack.vision.app.cli import main

    log = tmp_path / "x.log"
    log.write_text("")
    out = tmp_path / "o"
    assert main(["slam", str(log), "--out", str(out), "--optimizer", "gauss-newton", *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and extra[0] in err[0] and "--frontend lines" in err[0], err
    assert not out.exists()
