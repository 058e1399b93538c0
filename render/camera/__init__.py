"""The camera-effects model: a camera that fails like a real one (docs/methods.md, "The camera-effects model").

``profile`` (the YAML camera profile), ``motion`` (sub-frames across the exposure), ``shutter`` (the rolling
shutter), ``sensor`` (electrons, noise, full well, ADC, vignetting, auto-exposure), ``optics`` (thin-lens
defocus), ``output`` (Bayer, downsampling, gamma, JPEG); the entry points are in ``frame``:
:func:`apply_image_effects` and :func:`render_frame`. Pure numpy and OpenCV (no GL) but ``render_frame``,
which takes a :class:`fidtrack.render.renderer.SceneRenderer`.
"""

from .frame import CameraFrame, CameraSequence, apply_image_effects, effects_rng, render_frame, sensor_camera
from .motion import moving_world, subframe_count, unicycle_increment
from .profile import CameraProfile, load_profile, profile_from_dict

__all__ = ["CameraFrame", "CameraProfile", "CameraSequence", "apply_image_effects", "effects_rng", "load_profile",
           "moving_world", "profile_from_dict", "render_frame", "sensor_camera", "subframe_count",
           "unicycle_increment"]
