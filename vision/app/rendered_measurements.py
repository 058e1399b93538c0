"""Rendered measurements for the tracker: the synthetic camera's frame of the leader through the pipeline.

``RenderedMeasurements(t, leader, follower, x_true, rng) -> (z, R)`` renders the follower camera's view
(:func:`fidtrack.render.world.render_leader`) and runs it through :class:`fidtrack.vision.pipeline.Pipeline`, the code path
of real frames.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from fidtrack.markers.registry import Registry
from fidtrack.markers.structure import StructureSpec
from fidtrack.render.effects import CAMERA_LIKE, Effects
from fidtrack.render.world import render_leader
from fidtrack.vision.camera.model import CameraModel
from fidtrack.vision.pipeline import Pipeline


class RenderedMeasurements:
    """``source(t, leader, follower, x_true, rng) -> (z, R)`` from rendered frames.

    ``R`` is the pose stage's planar covariance (sized per frame), with a small floor; ``(None, None)``
    when no face of the leader is found or its solve fails (counted in ``frames - found``). The corner
    noise behind it is ``corner_sigma_px`` when given, else (default) each face's predicted sigma
    (:mod:`fidtrack.vision.pose.corner_noise`); with each solve's residual estimate instead (the earlier default)
    the standard scenario's filtered / raw alpha12 was 0.49-0.56, with the model it is 0.65 (README,
    "Tracking"), while the model's covariance is the consistent one on the envelope (NEES 3.05 against 3.8
    for a residual-updated scale). ``save_dir``: every rendered frame as ``<t seconds>.png``, a folder
    ``fidtrack live`` can run on. ``roi``: the pipeline searches the leader in a region of interest
    around its predicted faces (:class:`fidtrack.vision.pipeline.RoiConfig`), as ``fidtrack live`` does; False:
    every frame whole, at full resolution.

    ``profile`` (:class:`fidtrack.render.camera.CameraProfile`): frames rendered through the camera-effects
    model instead of ``effects`` (:class:`fidtrack.render.camera.CameraSequence`: motion blur and the rolling
    shutter from the run's own motion, auto-exposure with its delay, the image effects); the velocities over
    a frame are those since the previous frame (the first frame is rendered still). ``t`` is then the middle
    row's read-out time, and with a rolling shutter the pipeline runs its own DUKF and solves shutter-aware
    (:mod:`fidtrack.vision.pose.shutter`, the motion from that filter and the follower's motion since the
    previous frame; ``shutter_aware=False``: the frame-time pose, for comparison). ``renderer`` must then be
    for ``sensor_camera(camera, profile)``.
    """

    def __init__(self, renderer, camera: CameraModel, spec: StructureSpec, robot_id: int = 0,
                 effects: Effects | None = None, solver: str = "lowe", corner_sigma_px: float | None = None,
                 save_dir=None, roi: bool = True, profile=None, seed: int = 0, shutter_aware: bool = True):
        self.r, self.cam, self.spec, self.robot_id = renderer, camera, spec, robot_id
        self.fx = effects if effects is not None else CAMERA_LIKE
        self.profile, self.seq, self._prev = profile, None, None
        kw = {}
        if profile is not None:
            from fidtrack.render.camera import CameraSequence

            self.seq = CameraSequence(renderer, profile, camera, seed=seed)
            if profile.shutter.line_delay_s > 0 and shutter_aware:
                from fidtrack.vision.pose.shutter import RollingShutter

                kw = {"filter_name": "dukf", "shutter": RollingShutter(profile.shutter.line_delay_s, camera.height)}
        self.pipeline = Pipeline(Registry(spec), camera, solver, corner_sigma_px, robots={robot_id}, roi=roi, **kw)
        self.ms: list[float] = []  # per frame: detection + refinement + grouping + pose (ms)
        self.frames = self.found = 0
        self.failures: dict[str, int] = {}
        self.roi_counts = None  # the last frame's ROI counters (None: every frame whole)
        self.save_dir = None if save_dir is None else Path(save_dir)
        if self.save_dir is not None:
            self.save_dir.mkdir(parents=True, exist_ok=True)

    def _render_profile(self, t, leader, follower):
        """The frame through the camera-effects model, and the follower's (v2, w2) since the last frame."""
        from fidtrack.render.camera import moving_world
        from fidtrack.render.world import Robot, World
        from fidtrack.vision.geometry.transforms import planar_T

        vw1 = vw2 = (0.0, 0.0)
        if self._prev is not None:
            t0, l0, f0 = self._prev
            vw1, vw2 = _arc_velocity(l0, leader, t - t0), _arc_velocity(f0, follower, t - t0)
        self._prev = (t, np.array(leader, float), np.array(follower, float))
        world = World(robots=(Robot(self.robot_id, planar_T(*leader), self.spec),), T_W_follower=planar_T(*follower))
        fr = self.seq.frame(moving_world(world, vw2, vw1), t, self.frames)
        return np.ascontiguousarray(fr.image[:, :, ::-1]), vw2

    def __call__(self, t, leader, follower, x_true, rng):
        u = (0.0, 0.0)
        if self.seq is not None:
            img, u = self._render_profile(t, leader, follower)
        else:
            img = render_leader(self.r, self.spec, self.robot_id, leader, follower, self.fx, rng)
        self.frames += 1
        if self.save_dir is not None:
            import cv2

            cv2.imwrite(str(self.save_dir / f"{t:015.9f}.png"), img)
        fr = self.pipeline.process(img, t, u)
        self.ms.append(1000 * sum(fr.timings.values()))
        self.roi_counts = fr.counts["roi"]
        res = fr.robot(self.robot_id)
        if res is None or res.pose is None:
            why = "leader not found" if res is None else res.error
            self.failures[why] = self.failures.get(why, 0) + 1
            return None, None
        self.found += 1
        return res.z, res.R

    def report(self) -> str:
        """``found N of M frames`` and why the others gave no measurement."""
        why = "; ".join(f"{n} {k}" for k, n in sorted(self.failures.items()))
        c = self.roi_counts
        roi = ("" if c is None else
               f"; regions of interest: {c['roi_frames']} frames in ROIs, {c['full_frames']} "
               f"whole, {c['verified_frames']} verified, {c['box_decodes']} box decodes"
               + "".join(f" ({n} x {k})" for k, n in sorted(c['box_decode_reasons'].items()))
               + f", {c['fallbacks']} fall-backs"
               + "".join(f", {n} x {k}" for k, n in sorted(c['fallback_reasons'].items())))
        fx = ""
        if self.seq is not None:
            k = self.seq.counts
            fx = (f"; camera profile {self.profile.name}: {k['subframes'] / max(k['frames'], 1):.1f} sub-frames and "
                  f"{1000 * k['render_s'] / max(k['frames'], 1):.0f} ms a frame, {k['exposure_changes']} exposure "
                  "changes")
            sc = self.pipeline.counts().get("shutter")
            if sc is not None:
                fx += "; poses: " + ", ".join(f"{n} {k_}" for k_, n in sorted(sc.items()))
        return (f"leader found in {self.found} of {self.frames} frames" + (f" (no measurement: {why})" if why else "")
                + roi + fx)


def _arc_velocity(p0, p1, dt: float) -> tuple[float, float]:
    """The constant ``(v, w)`` (m/s, rad/s) that moves the unicycle pose ``p0`` (X, Y, yaw) to ``p1`` in ``dt``
    along an arc (forward motion)."""
    if dt <= 0:
        return 0.0, 0.0
    dth = math.atan2(math.sin(p1[2] - p0[2]), math.cos(p1[2] - p0[2]))
    chord = math.hypot(p1[0] - p0[0], p1[1] - p0[1])
    v = chord / dt if abs(dth) < 1e-9 else chord / dt * (dth / 2) / math.sin(dth / 2)
    fwd = (p1[0] - p0[0]) * math.cos(p0[2] + dth / 2) + (p1[1] - p0[1]) * math.sin(p0[2] + dth / 2)
    return (v if fwd >= 0 else -v), dth / dt
