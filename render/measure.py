"""Rendered measurements for the tracker: render -> detect -> pose -> planar, as for real frames."""

from __future__ import annotations

import numpy as np

from markers.errors import FidtrackError
from markers.registry import Registry
from markers.structure import StructureSpec
from vision.camera import CameraModel
from vision.detect import Detector
from vision.grouping import group_faces
from vision.structure_pose import solve_robot
from vision.transforms import planar_T

from .effects import Effects
from .world import Robot, World


class RenderedSource:
    """``source(t, leader, follower, x_true, rng) -> (z, R)`` from rendered frames.

    ``R`` is the pose stage's planar covariance (sized per frame), with a
    small floor; ``(None, None)`` when no face of the leader is found.
    """

    def __init__(self, renderer, camera: CameraModel, spec: StructureSpec, robot_id: int = 0,
                 effects: Effects | None = None, solver: str = "lowe", corner_sigma_px: float = 0.25):
        self.r, self.cam, self.spec, self.robot_id = renderer, camera, spec, robot_id
        self.fx = effects if effects is not None else Effects(noise_sigma=2.0, blur_sigma=0.5)
        self.reg = Registry(spec)
        self.det = Detector(registry=self.reg)
        self.solver, self.sigma = solver, corner_sigma_px
        self.T_prev = None
        self.frames = self.found = 0

    def __call__(self, t, leader, follower, x_true, rng):
        world = World(robots=(Robot(self.robot_id, planar_T(*leader), self.spec),),
                      T_W_follower=planar_T(*follower))
        fr = self.r.render(world, self.fx, rng)
        self.frames += 1
        obs = [o for o in group_faces(self.det.detect(fr.image[:, :, ::-1]).faces, self.reg, self.cam)
               if o.robot_id == self.robot_id and o.faces]
        if not obs:
            return None, None
        try:
            rp = solve_robot(obs[0], self.cam, self.solver, T_prev=self.T_prev, sigma_px=self.sigma)
        except FidtrackError:
            return None, None
        self.T_prev = rp.pose.T_cam_obj
        self.found += 1
        R = np.asarray(rp.planar_cov) + np.diag([1e-6, 1e-7, 1e-6])
        return rp.planar, R
