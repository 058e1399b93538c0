"""fidtrack formation end to end, rendered: a follower whose leader a crossing robot hides for 2 s bridges
the gap on prediction and re-locks (checked against a hand-built line-of-sight geometry), stops when the
hiding outlasts hold_s, sees robots that are not its leader; the outputs; and the same summary.json on one
process and on two Dask workers (a LocalCluster, as tests/test_cluster.py starts it)."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest

from fidtrack.vision.app.cli import main

R = 0.1 / (2 * math.sin(math.pi / 8))  # the prism's circumradius (m)
V_LAT = 0.086  # the crosser's sideways speed (m/s) relative to the pair: robot 0 wholly hidden 2.0 s
Y0 = 0.458  # its start, left of the line of sight (m): it crosses it at Y0 / V_LAT = 5.3 s
AHEAD = 0.3  # its centre ahead of the follower's camera (m)


def _crossing(tmp_path, hold_s: float, duration: float, name="cross.yaml"):
    """Robot 1 follows robot 0 at 1.0 m, both along +X at 0.2 m/s; robot 2 drives AHEAD m ahead of robot 1's
    camera at the same forward speed, drifting right at V_LAT from Y0."""
    yaw, v = math.atan2(-V_LAT, 0.2), math.hypot(V_LAT, 0.2)
    p = tmp_path / name
    p.write_text(f"name: cross\nduration: {duration}\nrate: 30\nhold_s: {hold_s}\nskip_s: 1.0\nmodes: [vision]\n"
                 "robots:\n  - {id: 0, start: [1.0, 0, 0], motion: {profile: straight, speed: 0.2}}\n"
                 "  - {id: 1, start: [0, 0, 0], follows: 0, separation: 1.0}\n"
                 f"  - {{id: 2, start: [{0.1 + AHEAD}, {Y0}, {yaw!r}], motion: {{profile: straight, speed: {v!r}}}}}\n")
    return p


def _hand_built_hidden_window():
    """When robot 2 wholly hides robot 0 from robot 1's camera, by hand: the camera 0.1 m ahead of robot 1's
    centre sees robot 0 at 0.9 m (half-angle asin(R/0.9)) and robot 2's centre AHEAD m ahead at y(t) = Y0 -
    V_LAT t (half-angle asin(R/d)); robot 0 is wholly hidden while robot 2's interval holds robot 0's."""
    ts = np.arange(0, 10, 1 / 30)
    y = Y0 - V_LAT * ts
    d = np.hypot(AHEAD, y)
    inside = np.abs(np.arctan2(y, AHEAD)) + math.asin(R / 0.9) <= np.arcsin(R / d)
    k = np.flatnonzero(inside)
    return ts[k[0]], ts[k[-1]]


def _steps(out):
    return [json.loads(x) for x in (out / "steps.jsonl").read_text().splitlines()]


@pytest.fixture(scope="module")
def bridged(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("bridge")
    out = tmp / "out"
    rc = main(["formation", str(_crossing(tmp, hold_s=3.0, duration=8.5)), "--out", str(out), "--quiet"])
    assert rc == 0
    return out


def test_hidden_leader_bridged_by_prediction_and_relocked(bridged):
    s = json.loads((bridged / "summary.json").read_text())
    f = s["modes"]["vision"]["followers"]["1"]
    ev = f["leaders_seen"]["0"]["hidden_events"]
    assert len(ev) == 1
    t0, t1 = _hand_built_hidden_window()
    assert t1 - t0 == pytest.approx(2.0, abs=0.1)  # the geometry hides it for 2 s
    # within 3 frames: the follower's true place drifts a few mm from the hand-built one under vision control
    assert ev[0]["t0"] == pytest.approx(t0, abs=0.1) and ev[0]["t1"] == pytest.approx(t1, abs=0.1)
    rows = [r["followers"]["1"] for r in _steps(bridged)]
    ts = np.array([r["t"] for r in _steps(bridged)])
    hidden = (ts >= t0) & (ts <= t1)
    # no measurement of robot 0 while it is wholly hidden; the follower predicts, never stops
    assert all(rows[i]["meas"]["0"] is None for i in np.flatnonzero(hidden))
    assert {rows[i]["status"] for i in np.flatnonzero(hidden)} == {"predicting"}
    assert f["stops"] == [] and f["status_frames"]["stopped"] == 0
    assert ev[0]["relock_frames"] is not None and ev[0]["relock_frames"] <= 3
    # the separation error while it is hidden, the state carried on at the leader's mean velocity of the 2 s
    # before (LeaderVelocity): measured 0.88 mm RMS here, 0.30x a steady 2.91 mm that still holds the start-up
    # transient (with the filter's own prediction, velocity_window_s 0: 8.4 mm, 1.9x); issue 28's bound is 2x
    assert ev[0]["separation_rms_m"] < 0.0025
    assert ev[0]["separation_over_steady"] < 0.9
    # the measurement, when there is one, is robot 0's (not robot 2's, also in view): within 2 cm of the truth
    m = [(r["meas"]["0"], r["truth"]["0"]) for r in rows if r["meas"]["0"] is not None]
    assert len(m) > 100
    assert max(abs(z[0] - x[0]) for z, x in m) < 0.02
    assert any(2 in r["in_frame"] for r in rows)  # robot 2 was decoded too, and left out by its id
    for name in ("summary.json", "steps.jsonl", "formation.json", "topview.png", "errors.png", "occlusions.png",
                 "report.html", "report.md"):
        assert (bridged / name).is_file(), name


def test_hidden_longer_than_hold_stops_and_says_so(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["formation", str(_crossing(tmp_path, hold_s=1.0, duration=6.0)), "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    s = json.loads((out / "summary.json").read_text())
    f = s["modes"]["vision"]["followers"]["1"]
    t0, _ = _hand_built_hidden_window()
    assert len(f["stops"]) == 1
    # the stop comes hold_s after the last measurement, itself at or before the leader was wholly hidden
    assert t0 + 1.0 - 0.5 <= f["stops"][0]["t"] <= t0 + 1.0 + 0.1
    assert "not measured for" in f["stops"][0]["reason"] and "(limit 1 s)" in f["stops"][0]["reason"]
    rows = [r["followers"]["1"] for r in _steps(out)]
    assert any(r["status"] == "stopped" for r in rows)
    assert any(e.startswith("stopping: robot 0 not measured") for r in rows for e in r["events"])
    assert "stops 1" in printed


def test_same_summary_on_one_process_and_two_dask_workers(tmp_path):
    pytest.importorskip("distributed", reason="the cluster test needs dask[distributed] (the test extra)")
    p = tmp_path / "pair.yaml"
    p.write_text("name: pair\nduration: 1.2\nskip_s: 0.2\nmodes: [vision, truth, raw]\nrobots:\n"
                 "  - {id: 0, start: [1.0, 0.1, 0.2], motion: {profile: lane-change, speed: 0.2, at: 0.2, "
                 "duration: 1.0, offset: 0.05}}\n  - {id: 1, follows: 0, separation: 1.0, start: [0, 0, 0]}\n")
    outs = []
    for w in ("1", "2"):
        outs.append(tmp_path / f"w{w}")
        assert main(["formation", str(p), "--out", str(outs[-1]), "--workers", w, "--quiet"]) == 0
    a, b = (json.loads((o / "summary.json").read_text()) for o in outs)
    assert a["timings"]["workers"] == 1 and b["timings"]["workers"] == 2
    a.pop("timings"), b.pop("timings")
    assert a == b
    assert (outs[0] / "steps.jsonl").read_bytes() == (outs[1] / "steps.jsonl").read_bytes()


def test_formation_sweep_same_on_dask_and_cells_by_definition(tmp_path, capsys):
    """A formation sweep (truth mode: no rendering) over seeds, sizes and speeds: one cell per combination,
    each with the robots its size asks for, the error growing with the lead's speed; the same summary.json
    on one process and on two Dask workers."""
    pytest.importorskip("distributed", reason="the cluster test needs dask[distributed] (the test extra)")
    from pathlib import Path

    wedge = Path(__file__).resolve().parents[1] / "assets" / "formations" / "wedge5.yaml"
    cfg = tmp_path / "sweep.yaml"
    cfg.write_text(f"name: fs\nformation: {wedge}\nduration: 8\nmodes: [truth]\nseed: [0, 1]\nrobots: [3, 5]\n"
                   "speed: [0.5, 1.0]\n")
    outs = []
    for w in ("1", "2"):
        outs.append(tmp_path / f"w{w}")
        assert main(["sweep", str(cfg), "--out", str(outs[-1]), "--workers", w]) == 0
    assert "8 formation cells, 8 runs" in capsys.readouterr().out
    a, b = (json.loads((o / "summary.json").read_text()) for o in outs)
    a.pop("timings"), b.pop("timings")
    assert a == b
    cells = a["cells"]
    assert len(cells) == 8
    for c in cells:
        assert len(c["modes"]["truth"]["followers"]) == c["values"]["robots"] - 1
    slow = [c for c in cells if c["values"]["speed"] == 0.5]
    fast = [c for c in cells if c["values"]["speed"] == 1.0]
    rms = lambda c: max(f["separation_rmse_m"] for f in c["modes"]["truth"]["followers"].values())  # noqa: E731
    assert min(map(rms, fast)) > max(map(rms, slow))  # measured: 0.28 mm against 0.08 mm
    assert (outs[0] / "table.md").is_file() and (outs[0] / "table.csv").is_file()


@pytest.mark.parametrize("dist", [None, (-0.3, 0.08, 0.0, 0.0, 0.0), (0.25, 0.0, 0.0, 0.0, 0.0)],
                         ids=["pinhole", "barrel", "pincushion"])
def test_robots_out_of_view_left_out_of_the_scene_change_no_pixel(renderer, dist):
    """The formation sensor leaves out of the scene every robot wholly outside a follower's view cone: the
    frame equals, pixel for pixel, the one rendered with every robot, with robots all around, beside the view
    and straddling its side edges (partly in view: a cone drawn too narrow would drop them), through a
    pinhole and through distorting lenses (the renderer draws a padded pinhole and remaps); and robots are in
    fact left out."""
    from fidtrack.assets import ASSET_DIR
    from fidtrack.vision.app.formation_run import RenderedFormationSensor, formation_context
    from fidtrack.vision.formation.model import load_formation

    form = load_formation(ASSET_DIR / "formations" / "wedge5.yaml")
    ctx = formation_context(form)
    if dist is not None:
        ctx = {**ctx, "camera": ctx["camera"].with_(dist=np.array(dist))}
    cam = ctx["camera"]
    cam0, ss0 = renderer.camera, renderer.supersample
    renderer.set_camera(cam, supersample=form.supersample)
    try:
        sensor = RenderedFormationSensor(renderer, ctx, form, "raw")
        # the horizontal half-angles of the view at the image's mid-row (undistorted), left and right
        mid = cam.pixels_to_normalised(np.array([[-0.5, cam.height / 2], [cam.width - 0.5, cam.height / 2]]))
        edges = np.arctan(mid[:, 0])
        rng = np.random.default_rng(5)
        checked = 0
        for trial in range(12):
            poses = {0: (0.0, 0.0, 0.0)}
            for rid in form.ids[1:]:
                d = rng.uniform(0.6, 2.5)
                if trial % 3 == 0:  # anywhere around
                    a = rng.uniform(-np.pi, np.pi)
                elif trial % 3 == 1:  # beside the view
                    a = rng.choice([-1, 1]) * rng.uniform(0.5, 0.8)
                else:  # straddling a side edge: its centre within its footprint's half-angle of the edge
                    edge = -edges[rng.choice([0, 1])]  # the edge's bearing, left positive (camera x is right)
                    a = edge + rng.uniform(-1, 1) * np.arcsin(ctx["radius"] / d)
                # the camera sits at the mount ahead of the body centre: aim from it, not from the centre
                x_c = ctx["camera"].T_B_C[0, 3]
                poses[rid] = (x_c + d * math.cos(a), d * math.sin(a), rng.uniform(-np.pi, np.pi))
            before = sensor.culled
            culled = sensor.render(poses, 0, np.random.default_rng(trial))
            full = sensor.render(poses, 0, np.random.default_rng(trial), cull=False)
            assert np.array_equal(culled, full), f"trial {trial}: the culled frame differs"
            checked += sensor.culled - before
    finally:
        renderer.set_camera(cam0, supersample=ss0)
    assert checked >= 10, checked
