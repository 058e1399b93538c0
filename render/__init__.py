"""The synthetic sensors: pyrender scenes of robots with structures (and calibration boards), ground truth.

Imports markers, fidtrack.vision.geometry and fidtrack.vision.camera only. The only package that imports pyrender / OpenGL,
and only when a renderer is made (:func:`fidtrack.render.platform.choose_platform` runs first).
"""

from .effects import Effects, apply_effects
from fidtrack.vision.errors import GLUnavailableError, RenderError
from .world import Board, Box, LooseMarker, Robot, World

__all__ = ["Board", "Box", "Effects", "GLUnavailableError", "LooseMarker", "RenderError", "Robot", "SceneRenderer",
           "World", "apply_effects"]


def __getattr__(name):
    if name == "SceneRenderer":
        from .renderer import SceneRenderer

        return SceneRenderer
    raise AttributeError(name)
