"""The camera-effects model (render/camera/): each effect against an independent reference.

Pure numpy and OpenCV but the last CLI test (one GL frame): the time-domain integration runs on a stub
renderer whose frames are an analytic edge, so the blur and the shutter are checked against continuous
integrals, not against the sums under test.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from fidtrack.markers.structure import load_structure
from fidtrack.render.camera import optics, output, sensor
from fidtrack.render.camera.frame import apply_image_effects, render_frame, shutter_truth
from fidtrack.render.camera.motion import moving_world, subframe_count
from fidtrack.render.camera.profile import CameraProfile, Optics, Sensor, load_profile, profile_from_dict
from fidtrack.render.world import Robot, World
from fidtrack.vision.camera.model import CameraModel
from fidtrack.vision.errors import UsageError
from fidtrack.vision.geometry.transforms import apply_T, inv_T, planar_T


# ---- motion blur: a moving edge against its analytic profile --------------------------------------------
class EdgeRenderer:
    """A stand-in for SceneRenderer: a vertical dark/bright edge whose column follows the follower's yaw
    (``u = cx - fx * tan(yaw)``), each pixel its exact area coverage (what supersampling approximates)."""

    def __init__(self, cam):
        self.camera = self._render_cam = cam
        self._map_x = None
        self.ambient = self.light = 0.0
        self.passes = 0

    def edge_u(self, world):
        R = world.T_W_follower
        return self.camera.K[0, 2] - self.camera.K[0, 0] * math.tan(math.atan2(R[1, 0], R[0, 0]))

    def build_scene(self, world):
        return world

    def render_scene(self, world):
        self.passes += 1
        u = self.edge_u(world)
        j = np.arange(self.camera.width, dtype=np.float64)
        cov = np.clip(j + 0.5 - u, 0, 1)  # bright right of the edge
        row = 255.0 * (0.1 + 0.8 * cov)
        img = np.repeat(np.repeat(row[None, :, None], self.camera.height, 0), 3, 2)
        return img, np.full((self.camera.height, self.camera.width), 2.0, np.float32)

    def finish(self, color):
        return color


def _edge_profile_analytic(cols, u0, u1, samples=20001):
    """Brute force of the continuous integral: the pixel coverage averaged over the edge's path u0 -> u1."""
    us = np.linspace(u0, u1, samples)
    return np.array([np.mean(0.1 + 0.8 * np.clip(c + 0.5 - us, 0, 1)) for c in cols])


def _edge_world(spec):
    # a box well ahead gives the motion estimate something to project; the edge itself is the stub's
    from fidtrack.render.world import Box

    return World(boxes=(Box(T_W_O=planar_T(3.0, 0.0, 0.0, 0.2), extents=(0.2, 0.2, 0.4)),))


def test_motion_blur_of_a_moving_edge_matches_its_analytic_profile():
    cam = CameraModel.default().resized(160, 120)
    r = EdgeRenderer(cam)
    w2 = 2.0  # rad/s: fx * w2 * T = 125 * 2 * 0.04 = 10 px of motion
    p = CameraProfile(exposure=profile_from_dict({"exposure": {"time_s": 0.04}}).exposure)
    world_at = moving_world(_edge_world(None), (0.0, w2), None)
    fr = render_frame(r, world_at, p, np.random.default_rng(0), cam)
    u0, u1 = r.edge_u(world_at(-0.02)), r.edge_u(world_at(0.02))
    cols = np.arange(cam.width)
    ref = _edge_profile_analytic(cols, min(u0, u1), max(u0, u1))
    got = fr.linear[60, :, 0]
    assert abs(u1 - u0) == pytest.approx(10.0, rel=0.01)
    # measured max |error| 1.6e-3 of the 0.8 step (an edge position error of 0.002 px): the midpoint rule's
    # h^2 / (8 L) at the coverage's two kinks, h = 0.5 px between sub-frames, L = 10 px of motion
    assert np.max(np.abs(got - ref)) < 4e-3
    assert np.max(np.abs(got - ref)) < 0.05 * np.max(np.abs(ref - _edge_profile_analytic(cols, u0, u0, 3)))
    assert fr.subframes == subframe_count(fr.info["motion_px"], p.motion.subframe_px, p.motion.max_subframes)
    assert 19 <= fr.subframes <= 23 and r.passes == fr.subframes
    # a still scene needs one pass whatever the exposure
    r.passes = 0
    fr = render_frame(r, moving_world(_edge_world(None)), p, np.random.default_rng(0), cam)
    assert fr.subframes == 1 and r.passes == 1


def test_rolling_shutter_rows_see_the_edge_where_it_is_at_their_read_out_time():
    cam = CameraModel.default().resized(160, 120)
    r = EdgeRenderer(cam)
    ld = 200e-6  # 120 rows: 23.8 ms from the first row to the last
    p = CameraProfile(exposure=profile_from_dict({"exposure": {"time_s": 0.0}}).exposure,
                      shutter=profile_from_dict({"shutter": {"line_delay_s": ld}}).shutter)
    world_at = moving_world(_edge_world(None), (0.0, 2.0), None)
    fr = render_frame(r, world_at, p, np.random.default_rng(0), cam)
    for row in (0, 30, 59, 90, 119):
        t_row = (row - (cam.height - 1) / 2) * ld
        u = r.edge_u(world_at(t_row))
        prof = fr.linear[row, :, 0]
        # the edge's column where the profile crosses half-way (0.5) against where the edge is at the row's time
        u_half = _crossing(prof)
        # measured |error| <= 0.03 px (the sub-frames are 0.5 px apart, rows interpolate between two)
        assert abs(u_half - u) < 0.1, (row, u_half, u)


def _crossing(prof, level=0.5):
    """The edge position of a sharp-edge profile: pixel j covers ``j + 0.5 - u`` of its width when the edge
    is at ``u`` inside it, so ``u = j + 0.5 - (prof[j] - 0.1) / 0.8``."""
    j = int(np.argmax(prof > level))
    return j + 0.5 - (prof[j] - 0.1) / 0.8


def test_rolling_shutter_corner_truth_is_the_projection_at_each_rows_time(spec_leader):
    cam, spec, world = spec_leader
    ld = 30e-6
    world_at = moving_world(world, (0.2, 0.8), (0.3, 1.0))
    got = shutter_truth(world_at, cam, ld)
    # brute force: for each corner, the time t where the row read at t is the corner's row, by bisection of
    # g(t) = t_row(v(t)) - t (decreasing: dv/dt * line delay is far below 1)
    n_checked = 0
    for f, (uv, tt) in enumerate(got):
        if uv is None:
            continue
        for c in range(4):
            def proj(t):
                w = world_at(t)
                T_C_B = inv_T(w.T_W_follower @ cam.T_B_C) @ w.robots[0].T_W_B
                return cam.project(apply_T(T_C_B, spec.code_corners(f)[c:c + 1]))[0]

            lo, hi = -0.02, 0.02
            for _ in range(50):
                mid = 0.5 * (lo + hi)
                if (proj(mid)[1] - (cam.height - 1) / 2) * ld - mid > 0:
                    lo = mid
                else:
                    hi = mid
            assert tt[c] == pytest.approx(lo, abs=1e-9)  # measured 1e-12 s
            assert np.allclose(uv[c], proj(lo), atol=1e-4)  # measured 1e-9 px
            n_checked += 1
    assert n_checked >= 8


@pytest.fixture
def spec_leader():
    spec = load_structure()
    cam = CameraModel.default()
    world = World(robots=(Robot(spec.robot_ids[0], planar_T(1.0, 0.05, 2.5), spec),), T_W_follower=np.eye(4))
    return cam, spec, world


# ---- the sensor ---------------------------------------------------------------------------------------------
def test_shot_noise_variance_follows_the_mean_signal_in_electrons():
    s = Sensor(white_e_per_s=1e5, full_well_e=20000, read_noise_e=3.0, gain_dn_per_e=0.5, black_level_dn=40,
               adc_bits=14)
    rng = np.random.default_rng(1)
    for level in (0.05, 0.2, 0.6):
        L = np.full((400, 500), level, np.float32)
        dn = sensor.expose(L, s, 0.1, rng).astype(np.float64)
        e = (dn - s.black_level_dn) / s.gain_dn_per_e  # back to electrons
        mean, var = e.mean(), e.var()
        # Poisson: variance = mean, plus the read noise and the ADC's step (1 / gain)^2 / 12
        expect = mean + s.read_noise_e**2 + (1 / s.gain_dn_per_e) ** 2 / 12
        assert var == pytest.approx(expect, rel=0.02)  # measured within 0.4 %
    # the full well clips: a white frame at 10x the well reads the well
    dn = sensor.expose(np.ones((50, 50), np.float32), s, 2.0, rng)
    assert np.all(dn == round(s.full_well_e * s.gain_dn_per_e + s.black_level_dn))


def test_auto_exposure_meters_the_target_and_reacts_after_its_delay():
    s = Sensor(white_e_per_s=1e5, full_well_e=1e6, gain_dn_per_e=0.04, adc_bits=12)
    a = profile_from_dict({"exposure": {"auto": {"target": 0.4, "delay_frames": 2, "rate": 1.0,
                                                 "min_s": 1e-5, "max_s": 10.0}}}).exposure.auto
    L = np.full((40, 40), 0.3, np.float32)
    # unclipped linear output: level = L * rate * t * gain / range, so t* = target * range / (L rate gain)
    t_star = 0.4 * 4095 / (0.3 * 1e5 * 0.04)
    assert sensor.metered_exposure(L, s, a, 1.0) == pytest.approx(t_star, rel=1e-6)
    ae = sensor.ExposureControl(a, 0.01)
    ts = []
    for k in range(8):
        t = ae.next_exposure()
        ts.append(t)
        ae.observe(sensor.mean_level(L, s, t, 1.0))
    # frames 0-2 keep the start value (the statistics of frame k act on frame k + 3), then one full step
    assert ts[:3] == [0.01] * 3 and ts[3] == pytest.approx(t_star, rel=1e-6) and ae.changes >= 1


def test_vignetting_falls_to_its_value_at_the_corner():
    V = sensor.vignetting((101, 201), 0.4)
    assert V[50, 100] == pytest.approx(1.0) and V[0, 0] == pytest.approx(0.6, abs=1e-6)


# ---- optics ------------------------------------------------------------------------------------------------
def test_defocus_is_the_thin_lens_circle_of_confusion():
    o = Optics(f_number=1.0, focus_m=3.0, pixel_pitch_m=6e-6)
    fx = 500.0
    f = fx * o.pixel_pitch_m
    for d in (0.2, 0.3):
        # the lens equation: image distances, the aperture f / N, the blur circle where the sensor sits
        v_d, v_s = 1 / (1 / f - 1 / d), 1 / (1 / f - 1 / o.focus_m)
        c_ref = (f / o.f_number) * abs(v_d - v_s) / v_d / o.pixel_pitch_m
        c = float(optics.coc_px(np.array([d]), fx, o)[0])
        assert c == pytest.approx(c_ref, rel=1e-6)  # float32
        img = np.zeros((80, 120), np.float32)
        img[:, 60:] = 1.0
        out = optics.defocus(img, np.full(img.shape, c, np.float32))
        lsf = np.diff(out[40, :])
        x = np.arange(len(lsf))
        m = (lsf * x).sum() / lsf.sum()
        var = (lsf * (x - m) ** 2).sum() / lsf.sum()
        # a uniform disk of radius R projects onto a line with variance R^2 / 4; the pixels add 1/12
        assert c_ref > 4
        assert var == pytest.approx((c_ref / 2) ** 2 / 4 + 1 / 12, rel=0.06)  # measured -1.0 % and +2.8 %


# ---- output ------------------------------------------------------------------------------------------------
def test_jpeg_matches_opencvs_encoder_at_the_same_quality():
    import cv2

    rng = np.random.default_rng(3)
    img = cv2.GaussianBlur((rng.random((120, 160, 3)) * 255).astype(np.uint8), (0, 0), 2.0)
    img[40:80, 50:110] = 255
    for q in (30, 75, 95):
        ours = output.jpeg(img, q).astype(np.float64)
        ok, buf = cv2.imencode(".jpg", img[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, q])
        ref = cv2.imdecode(buf, cv2.IMREAD_COLOR)[:, :, ::-1].astype(np.float64)
        e_ours, e_ref = np.abs(ours - img).mean(), np.abs(ref - img).mean()
        assert e_ours == pytest.approx(e_ref, rel=0.08)  # measured within 3 %
        assert np.abs(ours - ref).mean() < 0.25 * e_ref  # measured 0.1 x


def test_bayer_mosaic_and_demosaic_keep_a_flat_colour():
    rgb = np.empty((16, 16, 3), np.uint16)
    rgb[...] = (900, 400, 100)
    out = output.demosaic(output.mosaic(rgb))
    assert np.all(out[2:-2, 2:-2] == rgb[2:-2, 2:-2])


def test_image_effects_on_a_flat_field_give_the_expected_grey():
    cam = CameraModel.default().resized(64, 48)
    p = profile_from_dict({"sensor": {"white_e_per_s": 1e5, "full_well_e": 1e5, "gain_dn_per_e": 0.04,
                                      "adc_bits": 12}, "exposure": {"time_s": 0.5}, "output": {"gamma": 2.0}})
    img, info = apply_image_effects(np.full((48, 64, 3), 0.25, np.float32), None, cam, p, np.random.default_rng(0))
    # 0.25 * 1e5 * 0.5 e- = 12500 e- -> 500 DN of 4095 -> 0.1221 -> ** (1 / 2) = 0.3494 -> 89.1 grey
    assert img.mean() == pytest.approx(255 * math.sqrt(12500 * 0.04 / 4095), abs=0.5)
    assert info["exposure_s"] == 0.5 and info["saturated"] == 0


def test_downsampled_sensor_averages_to_the_output_size():
    cam = CameraModel.default().resized(32, 24)
    p = profile_from_dict({"output": {"downsample": 2}})
    lin = np.zeros((48, 64, 3), np.float32)
    lin[:, 32:] = 1.0
    img, _ = apply_image_effects(lin, None, cam, p, np.random.default_rng(0))
    assert img.shape == (24, 32, 3) and img[0, 15, 0] == 0 and img[0, 16, 0] == 255


# ---- profiles ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["webcam", "machine-vision", "harsh"])
def test_shipped_profiles_load(name):
    p = load_profile(name)
    assert p.name == name and p.sensor.white_e_per_s > 0


def test_a_profile_refuses_an_unknown_key_by_name(tmp_path):
    f = tmp_path / "p.yaml"
    f.write_text("sensor:\n  read_noise: 3\n")
    with pytest.raises(UsageError, match=r"unknown key sensor\.'read_noise' \(did you mean 'read_noise_e'\?\)"):
        load_profile(f)
    f.write_text("shuter: {line_delay_s: 1.0e-5}\n")
    with pytest.raises(UsageError, match="unknown key 'shuter'"):
        load_profile(f)
    f.write_text("output: {jpeg_quality: 0}\n")
    with pytest.raises(UsageError, match="jpeg_quality"):
        load_profile(f)


def test_render_effects_cli_refuses_a_bad_profile_and_writes_nothing(tmp_path, capsys):
    from fidtrack.vision.app.cli import main

    f = tmp_path / "p.yaml"
    f.write_text("optics: {f_numbr: 2}\n")
    out = tmp_path / "out"
    assert main(["render", "--out", str(out), "--count", "1", "--effects", str(f)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown key optics.'f_numbr'" in err[0] and "f_number" in err[0]
    assert not out.exists() or not any(out.iterdir())
    assert main(["track", "--out", str(tmp_path / "t"), "--effects", "webcam"]) == 2
    assert "--effects needs --measurements render" in capsys.readouterr().err
    assert main(["eval", "--out", str(tmp_path / "e"), "--count", "1", "--effects", str(f)]) == 2
    assert "unknown key optics.'f_numbr'" in capsys.readouterr().err
    assert main(["render", "--out", str(tmp_path / "r"), "--effects", "no-such-camera"]) == 2
    err = capsys.readouterr().err
    assert "no camera profile 'no-such-camera'" in err and "webcam" in err and "harsh" in err
    assert main(["render", "--out", str(tmp_path / "r2"), "--effects", "webcam", "--noise", "3"]) == 2
    assert "without --noise" in capsys.readouterr().err
    for bad, words in (("sensor: {read_noise_e: 20}\n", "sensor.read_noise_e given without sensor.white_e_per_s"),
                       ("sensor: {white_e_per_s: 1.0e+6, read_noise_e: -5}\n", "read_noise_e >= 0"),
                       ("sensor: {white_e_per_s: 1.0e+6, full_well_e: 0}\n", "full_well_e > 0")):
        f.write_text(bad)  # a sensor setting that would do nothing, or an impossible one: refused, not ignored
        assert main(["render", "--out", str(tmp_path / "r3"), "--count", "1", "--effects", str(f)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and words in err[0], (bad, err)


def test_render_effects_cli_writes_the_profiles_truth(tmp_path, capsys):
    """One GL frame of the envelope through the webcam profile with a turning follower (sub-frames, the
    rolling shutter's per-corner truth), against the frame's own time-zero truth."""
    from fidtrack.vision.app.cli import main

    prof = load_profile("webcam").to_dict()
    prof["motion"].update(follower_w=0.5)
    import yaml

    f = tmp_path / "turning.yaml"
    f.write_text(yaml.safe_dump(prof))
    out = tmp_path / "out"
    assert main(["render", "--out", str(out), "--count", "1", "--effects", str(f), "--supersample", "1"]) == 0
    rec = json.loads((out / "truth.jsonl").read_text().splitlines()[0])
    fx = rec["camera_effects"]
    assert fx["profile"] == "webcam" and fx["line_delay_s"] == 30e-6 and fx["subframes"] >= 3
    vis = [m for m in rec["markers"] if m["visible"]]
    assert vis and all(len(m["corners_shutter"]) == 4 and len(m["corner_times_s"]) == 4 for m in vis)
    # the reference: each corner of the time-zero pose seen from the camera after the follower's turn by
    # w * t about its own origin (the camera sits 0.10 m ahead of it: the turn also moves it sideways)
    cam = CameraModel.default()
    spec = load_structure()
    T_cr = np.array(rec["robots"][0]["T_cam_robot"])
    for m in vis:
        for c, t in enumerate(m["corner_times_s"]):
            th = 0.5 * t
            M2 = np.eye(4)
            M2[:2, :2] = [[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]]
            X = apply_T(inv_T(cam.T_B_C) @ inv_T(M2) @ cam.T_B_C @ T_cr, spec.code_corners(m["face_index"])[c:c + 1])
            assert np.allclose(cam.project(X)[0], m["corners_shutter"][c], atol=2e-3)  # measured 1e-4 px (rounding)
    assert json.loads((out / "render.json").read_text())["profile"]["name"] == "webcam"


# ---- lighting (GL) -----------------------------------------------------------------------------------------
def _card_scene(spec, box=False):
    from fidtrack.render.scenes import card_rotation
    from fidtrack.render.world import Box, LooseMarker
    from fidtrack.vision.geometry.transforms import make_T

    cam = CameraModel.default().resized(160, 120)
    cx = cam.T_B_C[0, 3]
    card = LooseMarker(T_W_M=make_T(card_rotation(math.pi), (cx + 1.0, 0.0, 0.2)), marker_id=3, family=spec.family,
                       code_size=0.05, card_size=0.30)
    boxes = (Box(T_W_O=planar_T(cx + 0.8, -0.02, 0.0, 0.2), extents=(0.04, 0.04, 0.04)),) if box else ()
    return cam, World(loose_markers=(card,), boxes=boxes, ground=False, background=(0, 0, 0))


def test_a_profiles_lights_light_the_faces():
    """A profile's directional light alone (no ambient, no head light) lights a white card head on to pyrender's
    Lambertian ``albedo * I / pi``; the same light 60 deg off lights it less; cast shadows render, or are refused
    in one line where the GL platform cannot draw them."""
    from fidtrack.render.renderer import SceneRenderer
    from fidtrack.vision.errors import RenderError

    spec = load_structure()
    cam, world = _card_scene(spec)
    r = SceneRenderer(cam, supersample=1)
    base = {"ambient": 0.0, "light": 0.0}
    lum = {}
    for deg in (0, 60):
        a = math.radians(deg)
        p = profile_from_dict({"lighting": {**base, "lights": [{"kind": "directional", "intensity": 3.0,
                                                                "direction": [math.cos(a), math.sin(a), 0.0]}]}})
        fr = render_frame(r, moving_world(world), p, np.random.default_rng(0), cam)
        lum[deg] = float(np.median(fr.linear[60, 63:70, 1]))  # the card's white border, left of the code
    assert lum[0] == pytest.approx(3.0 / math.pi, rel=0.01)  # measured 0.949 against 0.955
    # measured 0.694: brighter than Lambert's cos 60 = 0.5 of the head-on value (pyrender's shading; a finding)
    assert 0.3 * lum[0] < lum[60] < 0.9 * lum[0]
    cam, world = _card_scene(spec, box=True)
    p = profile_from_dict({"lighting": {**base, "shadows": True, "lights": [
        {"kind": "directional", "intensity": 3.0, "direction": [1.0, 0.0, 0.0]}]}})
    try:
        fr = render_frame(r, moving_world(world), p, np.random.default_rng(0), cam)
    except RenderError as e:
        assert "cast shadows failed on this OpenGL platform" in str(e) and "\n" not in str(e)
    else:
        assert fr.linear[60, 63:70, 1].min() > 0.5  # the card beside the box's shadow stays lit
    r.close()


def test_a_sweep_with_a_profile_renders_every_cell_through_it():
    """``fidtrack sweep --effects``: each cell carries the profile, and its id (what a rerun resumes by) differs
    from the same cell without one, so the two never mix in one folder."""
    from dataclasses import replace
    from pathlib import Path

    from fidtrack.vision.app.sweep import cells, load_sweep

    cfg = load_sweep(sorted(Path(__file__).resolve().parents[1].joinpath("assets", "sweeps").glob("*.yaml"))[0])
    plain = cells(cfg)
    prof = load_profile("webcam")
    fx = cells(replace(cfg, profile=prof))
    assert all(c["profile"] is None for c in plain) and all(c["profile"] is prof for c in fx)
    assert {c["id"] for c in plain}.isdisjoint({c["id"] for c in fx})
