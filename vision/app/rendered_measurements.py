"""Rendered measurements for the tracker: the synthetic camera's frame of the leader through the pipeline.

``RenderedMeasurements(t, leader, follower, x_true, rng) -> (z, R)`` renders the follower camera's view
(:func:`fidtrack.render.world.render_leader`) and runs it through :class:`fidtrack.vision.pipeline.Pipeline`, the code path
of real frames.
"""

from __future__ import annotations

from pathlib import Path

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
    """

    def __init__(self, renderer, camera: CameraModel, spec: StructureSpec, robot_id: int = 0,
                 effects: Effects | None = None, solver: str = "lowe", corner_sigma_px: float | None = None,
                 save_dir=None, roi: bool = True):
        self.r, self.cam, self.spec, self.robot_id = renderer, camera, spec, robot_id
        self.fx = effects if effects is not None else CAMERA_LIKE
        self.pipeline = Pipeline(Registry(spec), camera, solver, corner_sigma_px, robots={robot_id}, roi=roi)
        self.ms: list[float] = []  # per frame: detection + refinement + grouping + pose (ms)
        self.frames = self.found = 0
        self.failures: dict[str, int] = {}
        self.roi_counts = None  # the last frame's ROI counters (None: every frame whole)
        self.save_dir = None if save_dir is None else Path(save_dir)
        if self.save_dir is not None:
            self.save_dir.mkdir(parents=True, exist_ok=True)

    def __call__(self, t, leader, follower, x_true, rng):
        img = render_leader(self.r, self.spec, self.robot_id, leader, follower, self.fx, rng)
        self.frames += 1
        if self.save_dir is not None:
            import cv2

            cv2.imwrite(str(self.save_dir / f"{t:015.9f}.png"), img)
        fr = self.pipeline.process(img, t)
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
        return (f"leader found in {self.found} of {self.frames} frames" + (f" (no measurement: {why})" if why else "")
                + roi)
