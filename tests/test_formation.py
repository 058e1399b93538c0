"""The formation library (vision/formation/): the file's checks, the graph, the shapes' start, the motion
profiles, the controllers, the line-of-sight geometry and the simulation loop with the truth baseline and a
scripted sensor. No rendering here (tests/test_formation_run.py renders)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from fidtrack.vision.app.cli import main
from fidtrack.vision.errors import UsageError
from fidtrack.vision.formation.graph import check_graph, depth, order
from fidtrack.vision.formation.model import Motion, load_formation
from fidtrack.vision.formation.occlusion import sight
from fidtrack.vision.formation.simulate import Seen, simulate_formation
from fidtrack.vision.camera.model import default_mount
from fidtrack.vision.track.kinematics import relative_state, unicycle_step

REPO = Path(__file__).resolve().parents[1]
FORMATIONS = REPO / "assets" / "formations"
RADIUS = 0.1 / (2 * math.sin(math.pi / 8))  # the default prism's circumradius
SIM = dict(radius=RADIUS, half_fov=math.atan(320 / 500), T_B_C=default_mount())


def _write(tmp_path, text, name="f.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


LEAD = "  - {id: 0, motion: {profile: straight, speed: 0.2}}\n"


@pytest.mark.parametrize("body, words", [
    (LEAD + "  - {id: 1, follows: 2}\n  - {id: 2, follows: 1}\n", "cycle: robots 1 -> 2 -> 1"),
    (LEAD + "  - {id: 1, follows: 9}\n", "robot 1 follows robot 9, which is not in the formation"),
    (LEAD + "  - {id: 1}\n", "robot 1 has no leader (follows) and no motion"),
    (LEAD + "  - {id: 1, follows: 0}\n  - {id: 1, follows: 0}\n", "two robots have the id 1"),
    (LEAD + "  - {id: 1, follows: 0, seperation: 1.0}\n", "unknown key 'seperation' (did you mean 'separation'?)"),
])
def test_bad_formation_files_one_line_exit_2(tmp_path, capsys, body, words):
    p = _write(tmp_path, "name: bad\nrobots:\n" + body)
    out = tmp_path / "out"
    rc = main(["formation", str(p), "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and words in err[0], err
    assert not out.exists()


def test_unknown_top_level_key_named(tmp_path, capsys):
    p = _write(tmp_path, "name: bad\nduratoin: 5\nshape: {kind: column, robots: 3}\n")
    assert main(["formation", str(p), "--out", str(tmp_path / "o")]) == 2
    assert "unknown key 'duratoin' (did you mean 'duration'?)" in capsys.readouterr().err


def test_graph_order_and_depth_by_definition():
    follows = {0: (), 1: (0,), 2: (0,), 3: (1, 2), 4: (3,)}
    o = order(follows)
    assert all(o.index(lead) < o.index(r) for r, ls in follows.items() for lead in ls)  # leaders first
    assert depth(follows) == {0: 0, 1: 1, 2: 1, 3: 2, 4: 3}
    with pytest.raises(UsageError, match="no lead robot"):
        check_graph({1: (2,), 2: (1,)})
    with pytest.raises(UsageError, match="robots 2 -> 4 -> 3 -> 2 .each follows the next"):
        check_graph({0: (), 1: (0,), 2: (4,), 3: (2,), 4: (3,)})


@pytest.mark.parametrize("name", ["wedge5", "column8"])
def test_shipped_shapes_start_in_place(name):
    """Every follower starts at its desired separation and bearing (checked with the kinematics' own relative
    state, not the placement formula)."""
    f = load_formation(FORMATIONS / f"{name}.yaml")
    poses = f.start_poses()
    for rid in f.followers:
        r = f.robot(rid)
        x = relative_state(poses[r.follows[0]], poses[rid])
        assert x == pytest.approx([r.separation, r.bearing, 0.0], abs=1e-12)
    assert len(f.ids) == (5 if name == "wedge5" else 8)


def test_diamond_two_leader_start_and_convergence(tmp_path):
    """The diamond's rear robot starts at its distances from both leaders and holds them (separation-separation,
    truth mode) after a start 0.2 m off: the control point's true world distances converge to the desired."""
    p = _write(tmp_path, "name: d\nduration: 12\nmodes: [truth]\nlead: {profile: lane-change, speed: 0.2, "
               "offset: 0.3, at: 4, duration: 5}\nshape: {kind: diamond, separation: 1.0, bearing_deg: 25}\n")
    f = load_formation(p)
    r3 = f.robot(3)
    assert r3.control == "separation-separation"
    poses = f.start_poses()
    P = poses[3][:2] + r3.offset * np.array([math.cos(poses[3][2]), math.sin(poses[3][2])])
    for lead, d in zip(r3.follows, r3.distances):
        assert np.hypot(*(poses[lead][:2] - P)) == pytest.approx(d, abs=1e-9)
    start = dict(poses)
    start[3] = poses[3] + np.array([-0.2, 0.05, 0.1])
    from dataclasses import replace

    f2 = f.with_(robots=tuple(replace(r, start=tuple(start[r.id])) for r in f.robots))
    run = simulate_formation(f2, "truth", **SIM)
    first = np.abs(run.rows[0]["followers"]["3"]["error"]["distances"]).max()
    last = run.rows[-1]
    X, Y, yaw = last["poses"]["3"]
    P = np.array([X + r3.offset * math.cos(yaw), Y + r3.offset * math.sin(yaw)])
    d_world = [np.hypot(*(np.array(last["poses"][str(lead)][:2]) - P)) for lead in r3.follows]
    assert first > 0.1
    # measured: 1e-4 m after 12 s through a lane change (gain 1/s: e^-12 of the 0.2 m start)
    assert d_world == pytest.approx(list(r3.distances), abs=2e-3)


def test_figure_eight_closes_and_lane_change_offsets():
    """The figure eight returns to its start after one period (two loops), the lane change moves sideways by
    its offset (both by integrating the unicycle, not the profile's formula)."""
    m = Motion("figure-eight", speed=0.3, radius=1.5)
    T = 2 * 2 * math.pi * 1.5 / 0.3
    n = 6000
    p = np.zeros(3)
    far = 0.0
    for k in range(n):
        p = unicycle_step(p, *m.vw(k * T / n), T / n)
        far = max(far, abs(p[1]))
    assert np.hypot(p[0], p[1]) < 2e-3 and far == pytest.approx(3.0, abs=0.01)  # two loops of 1.5 m radius
    lc = Motion("lane-change", speed=0.3, offset=0.2, at=1.0, duration=6.0)
    p = np.zeros(3)
    for k in range(800):
        p = unicycle_step(p, *lc.vw(k * 0.01), 0.01)
    # measured: 0.1975 m (sin(psi) < psi for the 0.22 rad peak heading) and heading back to 0
    assert p[1] == pytest.approx(0.2, rel=0.03) and abs(p[2]) < 1e-9


def _rays_hidden(cam, leader, occluder, r, n=4001):
    """Brute force: the fraction of rays through the leader's disc that meet the occluder's disc first."""
    c = np.array(cam[:2])
    b0 = math.atan2(leader[1] - c[1], leader[0] - c[0])
    h = math.asin(r / np.hypot(leader[0] - c[0], leader[1] - c[1]))
    hit = 0
    for b in np.linspace(b0 - h, b0 + h, n)[1:-1]:
        u = np.array([math.cos(b), math.sin(b)])

        def first(p):
            q = np.asarray(p[:2]) - c
            tc = q @ u
            d2 = q @ q - tc**2
            return tc - math.sqrt(r * r - d2) if d2 <= r * r and tc > 0 else math.inf

        hit += first(occluder) < first(leader)
    return hit / (n - 2)


@pytest.mark.parametrize("y", [0.0, 0.05, 0.12, 0.2, 0.3, -0.16])
def test_sight_matches_ray_casting(y):
    cam = (0.0, 0.0, 0.0)
    leader, occ = (2.0, 0.0, 0.0), (1.0, y, 0.0)
    s = sight(cam, leader, {7: occ}, RADIUS, math.radians(30))
    assert s.hidden == pytest.approx(_rays_hidden(cam, leader, occ, RADIUS), abs=2e-3)
    assert (7 in s.occluders) == (s.hidden > 0)
    assert s.out_of_view == 0.0 and s.visible == pytest.approx(1 - s.hidden, abs=1e-12)
    # the field of view's edge through the leader's centre: half of it out of view
    off = sight((0.0, 0.0, math.radians(30)), leader, {}, RADIUS, math.radians(30))
    assert off.out_of_view == pytest.approx(0.5, abs=1e-12) and off.visible == pytest.approx(0.5, abs=1e-12)


def test_truth_mode_error_decays_at_the_controller_rate(tmp_path):
    """A column follower started 0.3 m too far closes the gap as e - e_d = 0.3 exp(-k_e t) (k_e = 1/s), the
    controller's design, seen in the true world poses."""
    p = _write(tmp_path, "name: c\nduration: 4\nskip_s: 1\nmodes: [truth]\nrobots:\n"
               "  - {id: 0, start: [1.3, 0, 0], motion: {profile: straight, speed: 0.2}}\n"
               "  - {id: 1, start: [0, 0, 0], follows: 0, separation: 1.0}\n")
    run = simulate_formation(load_formation(p), "truth", **SIM)
    for row in run.rows[::15]:
        assert row["followers"]["1"]["error"]["separation"] == pytest.approx(0.3 * math.exp(-row["t"]), abs=2e-3)


class _Blind:
    """A scripted sensor: the true relative state as the measurement and the estimate until ``t_off``; after it
    no measurement, and the last estimate held (a filter's prediction, as the pipeline's would give)."""

    def __init__(self, t_off):
        self.t_off, self.last = t_off, {}

    def observe(self, t, poses, follower, leaders, u):
        out = {}
        for lead in leaders:
            if t < self.t_off:
                x = relative_state(poses[lead], poses[follower])
                out[lead] = self.last[lead] = Seen(z=x, R=np.eye(3) * 1e-6, x=x, w=np.array([0.2, 0.0]),
                                                   outcome="accepted")
            else:
                out[lead] = Seen(x=self.last[lead].x, w=self.last[lead].w, outcome="no measurement")
        return out


@pytest.mark.parametrize("mode", ["vision", "raw"])
def test_a_follower_that_loses_its_leader_predicts_then_stops(tmp_path, mode):
    """Leader last measured at 29/30 s, hold_s = 0.5 s: the follower predicts (vision: the filter's last
    state; raw: the last measurement) while the gap is within 0.5 s, stops at the first step past it (1.5 s,
    0.533 s after), slowing at stop_decel (0.4 m/s^2) from its 0.2 m/s, and the step and the summary say so."""
    p = _write(tmp_path, "name: s\nduration: 3\nskip_s: 0.5\nhold_s: 0.5\nstop_decel: 0.4\nrobots:\n"
               "  - {id: 0, start: [1, 0, 0], motion: {profile: straight, speed: 0.2}}\n"
               "  - {id: 1, start: [0, 0, 0], follows: 0, separation: 1.0}\n")
    f = load_formation(p)
    run = simulate_formation(f, mode, _Blind(1.0), **SIM)
    by_t = {round(r["t"], 4): r["followers"]["1"] for r in run.rows}
    assert by_t[0.9667]["status"] == "tracking" and by_t[1.2]["status"] == "predicting"
    assert by_t[1.4667]["status"] == "predicting" and by_t[1.5]["status"] == "stopped"
    assert any(e.startswith("stopping: robot 0 not measured for 0.533 s (limit 0.5 s)") for e in by_t[1.5]["events"])
    v0 = by_t[1.4667]["control"][0]  # its last command before the stop (0.2 m/s give or take the prediction)
    assert v0 == pytest.approx(0.2, abs=0.01)
    for t in (1.5, 1.6667, 1.8667, 2.5):  # v = v0 - 0.4 (t - 1.5 + 1/30) from the first stopped step on
        assert by_t[t]["control"][0] == pytest.approx(max(v0 - 0.4 * (t - 1.5 + 1 / 30), 0.0), abs=1e-4)  # t rounded to 1e-4
        assert by_t[t]["control"][1] == 0.0
    s = run.summary["followers"]["1"]
    assert len(s["stops"]) == 1 and s["stops"][0]["t"] == pytest.approx(1.5, abs=1e-3)
    assert s["longest_gap_s"] == pytest.approx(2.0, abs=0.04)


def test_string_stability_is_the_ratio_of_link_rms(tmp_path):
    p = _write(tmp_path, "name: c\nduration: 8\nskip_s: 1\nmodes: [truth]\nlead: {profile: figure-eight, "
               "speed: 0.3, radius: 1.5}\nshape: {kind: column, robots: 4, separation: 0.5}\n")
    f = load_formation(p)
    run = simulate_formation(f, "truth", **SIM)
    late = [r for r in run.rows if r["t"] > 1]

    def rms(rid):
        return math.sqrt(np.mean([r["followers"][str(rid)]["error"]["separation"] ** 2 for r in late]))

    links = {(x["leader"], x["follower"]): x["separation_ratio"] for x in run.summary["string_stability"]}
    assert set(links) == {(1, 2), (2, 3)}
    assert links[(1, 2)] == pytest.approx(rms(2) / rms(1), rel=1e-9)
    assert links[(2, 3)] == pytest.approx(rms(3) / rms(2), rel=1e-9)


def test_leader_velocity_window_mean_and_bridge_against_exact_arcs():
    """LeaderVelocity: (1) window 0, or a frame whose measurement was taken, gives the filter's own x and w;
    the window's mean weighs each estimate by its Pw, leaves gated frames out, starts anew with a new filter;
    (2) on a leader at constant (v1, w1) whose estimates scatter white (sigma 5 mm/s, 0.02 rad/s), the velocity
    carried across a gap (the 1 s window's mean) errs by about sigma / sqrt(30) (Monte Carlo over 400 trials:
    the RMS within 0.7-1.4x of it), the last estimate by sigma; (3) across a gap with exact estimates, the
    carried relative state equals the true one from exact unicycle arcs of both robots (RK4 against the
    arcs: 1e-7); (4) the next measurement taken replaces it."""
    from fidtrack.vision.formation.simulate import LeaderVelocity

    dt, v1, w1, u = 1 / 30, 0.3, 0.2, (0.25, -0.1)
    x0 = np.array([1.0, 0.1, 0.05])
    same = LeaderVelocity(0.0).estimate("k", 0.0, Seen(x=x0, w=np.array([0.31, 0.19]), outcome="gated"), u, dt)
    assert np.array_equal(same[0], x0) and np.array_equal(same[1], [0.31, 0.19])
    same = LeaderVelocity(1.0).estimate("k", 0.0, Seen(x=x0, w=np.array([0.31, 0.19]), outcome="accepted"), u, dt)
    assert np.array_equal(same[0], x0) and np.array_equal(same[1], [0.31, 0.19])

    lv = LeaderVelocity(1.0)  # a converging filter's first estimate (its prior, Pw large) weighs little
    lv.estimate("k", 0.0, Seen(x=x0, w=np.zeros(2), Pw=np.eye(2) * 0.25, outcome="started"), u, dt)
    for k in range(1, 30):
        lv.estimate("k", k * dt, Seen(x=x0, w=np.array([v1, w1]), Pw=np.eye(2) * 1e-5, outcome="accepted"), u, dt)
    w_b = lv.estimate("k", 1.0, Seen(x=x0, w=np.zeros(2), Pw=np.eye(2) * 1e-6, outcome="gated"), u, dt)[1]
    np.testing.assert_allclose(w_b, [v1, w1], rtol=1e-4)  # and a gated frame's estimate is not in the window
    lv = LeaderVelocity(1.0)  # a frame whose measurement is 1000x less precise (R) weighs 1000x less
    for k in range(30):
        good = k % 2 == 0
        lv.estimate("k", k * dt, Seen(x=x0, w=np.array([v1, w1]) + (0 if good else 0.05),
                                      R=np.eye(3) * (1e-6 if good else 1e-3), Pw=np.eye(2) * 1e-5,
                                      outcome="accepted"), u, dt)
    w_b = lv.estimate("k", 1.0, Seen(x=x0, w=np.zeros(2), outcome="none"), u, dt)[1]
    np.testing.assert_allclose(w_b, np.array([v1, w1]) + 0.05 * 15 / 15015, rtol=1e-9)
    lv.estimate("k", 1.1, Seen(x=x0, w=np.array([0.1, 0.0]), Pw=np.eye(2), outcome="relocked"), u, dt)
    np.testing.assert_allclose(lv.estimate("k", 1.2, Seen(x=x0, w=np.zeros(2), outcome="none"), u, dt)[1],
                               [v1, w1], rtol=1e-3)  # the re-locked filter's estimate, Pw inflated, weighs little
    lv.estimate("k", 1.3, Seen(x=x0, w=np.array([0.1, 0.0]), Pw=np.eye(2), outcome="started"), u, dt)
    assert np.array_equal(lv.estimate("k", 1.4, Seen(x=x0, w=np.zeros(2), outcome="none"), u, dt)[1], [0.1, 0.0])

    rng = np.random.default_rng(3)
    sig = np.array([0.005, 0.02])
    err_mean, err_last = [], []
    for _ in range(400):
        lv = LeaderVelocity(1.0)
        for k in range(60):  # 2 s of frames, each taken
            w = np.array([v1, w1]) + sig * rng.standard_normal(2)
            lv.estimate("k", k * dt, Seen(x=x0, w=w, outcome="accepted"), u, dt)
        _, w_bar = lv.estimate("k", 2.0, Seen(x=x0, w=w, outcome="none"), u, dt)
        err_mean.append(w_bar - [v1, w1])
        err_last.append(w - [v1, w1])
    rms_mean = np.sqrt(np.mean(np.square(err_mean), axis=0))
    assert np.all(rms_mean / (sig / np.sqrt(30)) > 0.7) and np.all(rms_mean / (sig / np.sqrt(30)) < 1.4), rms_mean
    assert np.all(np.sqrt(np.mean(np.square(err_last), axis=0)) > 3 * rms_mean)

    lead, fol = np.array([1.0, 0.2, 0.1]), np.array([0.0, 0.0, 0.0])
    lv = LeaderVelocity(1.0)
    w_true = np.array([v1, w1])
    for k in range(30):  # tracking: the true state, the true velocity
        lv.estimate("k", k * dt, Seen(x=relative_state(lead, fol), w=w_true, outcome="accepted"), u, dt)
        lead, fol = unicycle_step(lead, v1, w1, dt), unicycle_step(fol, *u, dt)
    stale = relative_state(lead, fol) + [0.03, 0.02, -0.02]  # what a filter's prediction might say
    for k in range(30, 90):  # 2 s without a measurement
        x_b, w_b = lv.estimate("k", k * dt, Seen(x=stale, w=w_true + 0.05, outcome="no measurement"), u, dt)
        x_true = relative_state(lead, fol)
        np.testing.assert_allclose(x_b, x_true, atol=1e-7)
        np.testing.assert_allclose(w_b, w_true, atol=1e-12)
        lead, fol = unicycle_step(lead, v1, w1, dt), unicycle_step(fol, *u, dt)
    back = np.array([0.9, 0.0, 0.0])
    assert np.array_equal(lv.estimate("k", 3.0, Seen(x=back, w=w_true, outcome="accepted"), u, dt)[0], back)
