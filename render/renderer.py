"""The synthetic camera: one pyrender OffscreenRenderer per process, a K-exact projection.

pyrender's IntrinsicsCamera has no skew, so the projection matrix is built
from the camera model (:meth:`fidtrack.vision.camera.model.CameraModel.projection_matrix`),
which also places OpenGL's pixel centres where OpenCV's are. Edges are
antialiased by supersampling (render ``supersample`` times larger, average
each block down: :meth:`CameraModel.scaled` keeps K exact); codes use nearest
texture filtering. A distorted camera is rendered as a pinhole on a padded
canvas and remapped through the distortion model.
"""

from __future__ import annotations

import atexit
import functools
import time
from dataclasses import dataclass, field

import numpy as np

from fidtrack.vision.camera.model import CameraModel
from fidtrack.vision.geometry.transforms import T_GL_CV

from . import meshes
from .effects import Effects, apply_effects
from fidtrack.vision.errors import GLUnavailableError, RenderError
from .platform import choose_platform, import_pyrender
from .truth import frame_truth
from .world import World


@dataclass
class Frame:
    """One rendered frame: ``image`` (H, W, 3) uint8 RGB, ``depth`` (pinhole render, metres or 0),
    ``truth`` (see :mod:`fidtrack.render.truth`), and per-stage timings in seconds."""

    image: np.ndarray
    depth: np.ndarray
    truth: dict
    timings: dict = field(default_factory=dict)


@functools.lru_cache(maxsize=1)
def _k_camera_class():
    pr = import_pyrender()

    class KCamera(pr.camera.Camera):
        """A pyrender camera whose projection matrix is given (full K, skew included)."""

        def __init__(self, P: np.ndarray, width: int, height: int, znear: float, zfar: float):
            super().__init__(znear=znear, zfar=zfar)
            self._P, self._w, self._h = P, width, height

        def get_projection_matrix(self, width=None, height=None):
            if (width, height) != (self._w, self._h):
                raise RenderError(f"viewport {width}x{height} differs from the camera's {self._w}x{self._h}")
            return self._P

    return KCamera


def _padded_pinhole(cam: CameraModel) -> tuple[CameraModel, np.ndarray, np.ndarray]:
    """A distortion-free camera whose image covers every ray of ``cam``, and the remap tables."""
    W, H = cam.width, cam.height
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    xy = cam.pixels_to_normalised(np.stack([u.ravel(), v.ravel()], 1))
    K = cam.K
    pu = K[0, 0] * xy[:, 0] + K[0, 1] * xy[:, 1] + K[0, 2]
    pv = K[1, 1] * xy[:, 1] + K[1, 2]
    u0, u1 = int(np.floor(pu.min())) - 2, int(np.ceil(pu.max())) + 2
    v0, v1 = int(np.floor(pv.min())) - 2, int(np.ceil(pv.max())) + 2
    Kp = K.copy()
    Kp[0, 2] -= u0
    Kp[1, 2] -= v0
    pin = cam.with_(K=Kp, dist=np.zeros(0), width=u1 - u0 + 1, height=v1 - v0 + 1)
    map_x = (pu - u0).reshape(H, W).astype(np.float32)
    map_y = (pv - v0).reshape(H, W).astype(np.float32)
    return pin, map_x, map_y


def _light(pr, L: dict):
    """A pyrender light and its pose from a profile's light: ``kind`` directional (``direction``: where the light
    travels, world frame) or point (``position``, m), ``intensity`` (directional: W/m^2 as pyrender's; point: W)."""
    kind = L.get("kind", "directional")
    T = np.eye(4)
    if kind == "point":
        T[:3, 3] = np.asarray(L["position"], float)
        return pr.PointLight(color=np.ones(3), intensity=float(L["intensity"])), T
    d = np.asarray(L["direction"], float)
    z = -d / np.linalg.norm(d)  # a pyrender light shines along its -z
    x = np.cross([0.0, 0.0, 1.0], z) if abs(z[2]) < 0.99 else np.array([1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    T[:3, :3] = np.stack([x, np.cross(z, x), z], 1)
    return pr.DirectionalLight(color=np.ones(3), intensity=float(L["intensity"])), T


class _GLContext:
    """One OffscreenRenderer per render size, shared by every SceneRenderer of the process and kept
    until it exits.

    pyrender's EGL platform terminates the EGL display when a renderer is
    deleted, which breaks every other renderer of the process, and deleting,
    re-creating or resizing OffscreenRenderers within a process has aborted
    it (Mesa llvmpipe): so none is deleted or resized before exit. Meshes and
    textures bind to the context that first drew them and are cached here.
    """

    _by_size: dict = {}

    def __init__(self, pr, width: int, height: int):
        self.r = pr.OffscreenRenderer(width, height)
        self.meshes: dict = {}

    @classmethod
    def acquire(cls, pr, width: int, height: int) -> "_GLContext":
        key = (int(width), int(height))
        if key not in cls._by_size:
            cls._by_size[key] = cls(pr, *key)
        return cls._by_size[key]

    @classmethod
    def _shutdown(cls) -> None:
        ctxs, cls._by_size = list(cls._by_size.values()), {}
        for ctx in ctxs:
            ctx.meshes.clear()
            try:
                ctx.r.delete()
            except Exception:  # the process is ending; nothing to save
                pass


atexit.register(_GLContext._shutdown)


class SceneRenderer:
    """Renders :class:`~fidtrack.render.world.World` frames through a :class:`~fidtrack.vision.camera.model.CameraModel`.

    All SceneRenderers of a process share one OpenGL context (creating
    OffscreenRenderers repeatedly is slow and has failed for others); call
    :meth:`close` or use it as a context manager; the context itself is kept
    until the process exits.

    Parameters
    ----------
    camera : CameraModel
        The output camera (size, K with skew, distortion, mount).
    supersample : int
        Render this many times larger and box-average down (antialiasing).
    near, far : float
        Clipping planes, metres.
    """

    def __init__(self, camera: CameraModel, supersample: int = 2, near: float = 0.02, far: float = 60.0,
                 ambient: float = 0.35, light: float = 3.0):
        self.supersample = int(supersample)
        if self.supersample < 1:
            raise RenderError("supersample must be >= 1")
        self.near, self.far = near, far
        self.ambient, self.light = ambient, light
        #: the camera-effects model's lighting (render/camera/frame.py sets them from a profile): extra lights
        #: (dicts: kind directional|point, intensity, direction or position in the world frame), cast shadows,
        #: the faces' roughness (1: matte paper; lower: laminated, with glare)
        self.extra_lights: tuple = ()
        self.shadows = False
        self.face_roughness = 1.0
        platform = choose_platform()
        self._pr = import_pyrender()
        self._ctx = None
        self.set_camera(camera)
        try:
            self._ctx = _GLContext.acquire(self._pr, self._render_cam.width, self._render_cam.height)
        except Exception as e:  # pyrender raises a variety of errors when no context can be made
            raise GLUnavailableError(
                f"cannot create an OpenGL context on platform {platform!r} ({type(e).__name__}: {e}); "
                "install Mesa's EGL (libegl-mesa0 libgl1-mesa-dri) or OSMesa (libosmesa6)") from None

    def set_camera(self, camera: CameraModel, supersample: int | None = None) -> None:
        """Switch to another camera (and supersampling), keeping the one OpenGL context (resized if needed)."""
        if supersample is not None:
            if int(supersample) < 1:
                raise RenderError("supersample must be >= 1")
            self.supersample = int(supersample)
        self.camera = camera
        self._hi = camera.scaled(self.supersample)
        if self._hi.has_distortion:
            self._render_cam, self._map_x, self._map_y = _padded_pinhole(self._hi)
        else:
            self._render_cam, self._map_x, self._map_y = self._hi, None, None
        P = self._render_cam.projection_matrix(self.near, self.far)
        self._pr_camera = _k_camera_class()(P, self._render_cam.width, self._render_cam.height, self.near, self.far)
        if self._ctx is not None:
            self._ctx = _GLContext.acquire(self._pr, self._render_cam.width, self._render_cam.height)

    # ---- scene building --------------------------------------------------
    def build_scene(self, world: World):
        """A pyrender.Scene for ``world`` (meshes are cached and shared between frames)."""
        pr = self._pr
        scene = pr.Scene(ambient_light=np.full(3, self.ambient), bg_color=(*world.background, 1.0))
        if world.ground:
            scene.add(self._mesh(meshes.ground_mesh, tuple(world.ground_color)))
        gloss = () if self.face_roughness == 1.0 else (float(self.face_roughness),)
        for rb in world.robots:
            scene.add(self._mesh(meshes.robot_mesh, rb.spec, rb.robot_id, tuple(rb.body_color), *gloss), pose=rb.T_W_B)
        for bx in world.boxes:
            scene.add(self._mesh(meshes.box_mesh, tuple(bx.extents), tuple(bx.color)), pose=bx.T_W_O)
        for lm in world.loose_markers:
            scene.add(self._mesh(meshes.loose_marker_mesh, lm.family, lm.marker_id, lm.code_size, lm.card_size),
                      pose=lm.T_W_M)
        if world.boards:
            from .calibration import board_mesh

            for bd in world.boards:
                scene.add(self._mesh(board_mesh, bd.spec), pose=bd.T_W_board)
        T_W_C = world.T_W_follower @ self.camera.T_B_C
        T_W_gl = T_W_C @ T_GL_CV
        scene.add(self._pr_camera, pose=T_W_gl)
        # a head light along the optical axis and a key light from above-behind the camera
        scene.add(pr.DirectionalLight(color=np.ones(3), intensity=self.light), pose=T_W_gl)
        key = np.eye(4)
        c, s = np.cos(np.radians(50)), np.sin(np.radians(50))
        key[:3, :3] = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
        scene.add(pr.DirectionalLight(color=np.ones(3), intensity=self.light * 0.4), pose=T_W_C @ T_GL_CV @ key)
        for L in self.extra_lights:
            light, pose = _light(pr, L)
            scene.add(light, pose=pose)
        return scene

    def _mesh(self, build, *key):
        cache = self._ctx.meshes
        k = (build.__name__, *key)
        m = cache.get(k)
        if m is None:
            if len(cache) > 2000:  # random clutter makes many one-off boxes: keep the cache bounded
                cache.clear()
            m = cache[k] = build(*key)
        return m

    # ---- rendering -------------------------------------------------------
    def render_scene(self, scene) -> tuple[np.ndarray, np.ndarray]:
        """Raw pyrender pass: (colour, depth) of the render camera."""
        if self._ctx is None:
            raise RenderError("this renderer is closed")
        if self.shadows:
            f = self._pr.RenderFlags
            try:
                return self._ctx.r.render(scene, flags=f.SHADOWS_DIRECTIONAL | f.SHADOWS_POINT)
            except Exception as e:  # pyrender's shadow maps need what some GL platforms (Mesa's llvmpipe) lack
                raise RenderError(f"cast shadows failed on this OpenGL platform ({type(e).__name__}); set "
                                  "lighting.shadows: false in the camera profile") from None
        return self._ctx.r.render(scene)

    def finish(self, color: np.ndarray) -> np.ndarray:
        """Render-camera colour -> output image (distortion remap, block average)."""
        import cv2

        if self._map_x is not None:
            color = cv2.remap(color, self._map_x, self._map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        if self.supersample > 1:
            color = cv2.resize(color, (self.camera.width, self.camera.height), interpolation=cv2.INTER_AREA)
        return np.ascontiguousarray(color)

    def render(self, world: World, effects: Effects | None = None, rng: np.random.Generator | None = None) -> Frame:
        """Render one frame with its ground truth."""
        t0 = time.perf_counter()
        scene = self.build_scene(world)
        t1 = time.perf_counter()
        color, depth = self.render_scene(scene)
        t2 = time.perf_counter()
        image = self.finish(color)
        if effects is not None:
            image = apply_effects(image, effects, rng)
        t3 = time.perf_counter()
        truth = frame_truth(world, self.camera, depth, self._render_cam)
        t4 = time.perf_counter()
        return Frame(image=image, depth=depth, truth=truth,
                     timings={"scene": t1 - t0, "gl": t2 - t1, "image": t3 - t2, "truth": t4 - t3})

    def close(self) -> None:
        self._ctx = None  # the shared context stays for the process's other renderers (see _GLContext)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass
