"""Camera model: intrinsics with skew, OpenCV distortion, projection, the OpenGL frustum.

Conventions (written once, here):

* Camera frame C is OpenCV's: x right, y down, z along the optical axis.
* Pixels (u, v) put the **centre** of the top-left pixel at (0, 0) (OpenCV).
  OpenGL window coordinates put that centre at (0.5, 0.5) and count y upwards
  from the bottom edge: ``x_win = u + 0.5``, ``y_win = height - (v + 0.5)``.
  Every conversion to or from OpenGL goes through :func:`_centre_to_window`.
* Intrinsics (eq. 2 of Z. Li, Y. Ma and T. Ren, "Formation Control of Multiple Mobile Robots
  Systems", the formation paper of docs/methods.md, "Sources"; with y down so beta > 0)::

      K = [[alpha, alpha * cot(theta_s), u0],
           [0,     beta / sin(theta_s),  v0],
           [0,     0,                    1 ]]

  theta_s is the angle between the sensor axes (pi/2: no skew).
* Distortion: OpenCV's model, coefficients ``(k1, k2, p1, p2[, k3[, k4, k5, k6[, s1, s2, s3, s4]]])``,
  applied to normalised coordinates before K (skew included, which
  ``cv2.projectPoints`` ignores).
* ``T_B_C`` is the camera mount on the follower: camera frame C to body frame B.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from fidtrack.vision.errors import CameraError, GeometryError
from fidtrack.vision.geometry.transforms import inv_T


def default_mount(height: float = 0.20, forward: float = 0.10) -> np.ndarray:
    """``T_B_C`` of a camera on the front of the robot, ``height`` m up, looking forward.

    C's z (optical axis) = B's x, C's x = -B's y, C's y = -B's z.
    """
    T = np.eye(4)
    T[:3, :3] = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    T[:3, 3] = (forward, 0.0, height)
    return T


def mount_text(camera: "CameraModel") -> str:
    """The camera mount ``T_B_C`` in words, and whether it is the default one (no ``T_B_C`` in the
    calibration, or the placeholder ``fidtrack calibrate`` writes), for the line every command that outputs
    distances and bearings prints."""
    x, y, z = camera.T_B_C[:3, 3]
    default = np.allclose(camera.T_B_C, default_mount())
    return (f"camera mount T_B_C: {x:.3f} m forward, {y:.3f} m left, {z:.3f} m up"
            + (" (the default mount, not a measured one: the calibration has no T_B_C or the placeholder "
               "`fidtrack calibrate` writes, so e12 and alpha12 hold only for a camera mounted there; measure "
               "it with `fidtrack calibrate mount`, docs/calibration.md step 5)" if default else ""))


@dataclass(frozen=True)
class Intrinsics:
    """The formation paper's intrinsic parameters (eq. 2): focal scales, skew angle, principal point (px)."""

    alpha: float
    beta: float
    u0: float
    v0: float
    theta_s: float = math.pi / 2

    @property
    def K(self) -> np.ndarray:
        s = math.sin(self.theta_s)
        cot = math.cos(self.theta_s) / s
        return np.array([[self.alpha, self.alpha * cot, self.u0], [0.0, self.beta / s, self.v0], [0.0, 0.0, 1.0]])

    @classmethod
    def from_K(cls, K) -> "Intrinsics":
        K = _check_K(K)
        alpha = K[0, 0]
        theta = math.atan2(alpha, K[0, 1])  # cot(theta) = K01 / alpha
        beta = K[1, 1] * math.sin(theta)
        return cls(alpha=alpha, beta=beta, u0=K[0, 2], v0=K[1, 2], theta_s=theta)


@dataclass(frozen=True)
class Frustum:
    """An OpenGL (glFrustum) viewing volume and the viewport it maps to.

    ``left, right, bottom, top`` are signed coordinates on the near plane, in
    the OpenGL camera frame (x right, y up, looking down -z), metres.
    ``skew`` is K[0, 1] in pixels: glFrustum cannot express it, the
    projection matrix can (its [0, 1] entry).
    """

    near: float
    far: float
    left: float
    right: float
    bottom: float
    top: float
    width: int
    height: int
    skew: float = 0.0

    def projection_matrix(self) -> np.ndarray:
        """The 4x4 OpenGL projection matrix (glFrustum, plus the skew term)."""
        n, f, l, r, b, t = self.near, self.far, self.left, self.right, self.bottom, self.top
        P = np.zeros((4, 4))
        P[0, 0] = 2 * n / (r - l)
        P[0, 1] = -2 * self.skew / self.width
        P[0, 2] = (r + l) / (r - l)
        P[1, 1] = 2 * n / (t - b)
        P[1, 2] = (t + b) / (t - b)
        P[2, 2] = -(f + n) / (f - n)
        P[2, 3] = -2 * f * n / (f - n)
        P[3, 2] = -1.0
        return P

    @classmethod
    def from_projection_matrix(cls, P, width: int, height: int) -> "Frustum":
        P = np.asarray(P, float)
        if P.shape != (4, 4) or not np.all(np.isfinite(P)):
            raise CameraError("a projection matrix must be a finite 4x4 array")
        if abs(P[3, 2] + 1) > 1e-12 or P[0, 0] <= 0 or P[1, 1] <= 0:
            raise CameraError("not a perspective OpenGL projection matrix (P[3,2] must be -1, P[0,0], P[1,1] > 0)")
        n = P[2, 3] / (P[2, 2] - 1)
        f = P[2, 3] / (P[2, 2] + 1)
        r_minus_l = 2 * n / P[0, 0]
        r_plus_l = P[0, 2] * r_minus_l
        t_minus_b = 2 * n / P[1, 1]
        t_plus_b = P[1, 2] * t_minus_b
        return cls(near=n, far=f, left=(r_plus_l - r_minus_l) / 2, right=(r_plus_l + r_minus_l) / 2,
                   bottom=(t_plus_b - t_minus_b) / 2, top=(t_plus_b + t_minus_b) / 2,
                   width=int(width), height=int(height), skew=-P[0, 1] * width / 2)


def _centre_to_window(width: int, height: int, u, v):
    """OpenCV pixel coordinates -> OpenGL window coordinates (the one place this lives)."""
    return np.asarray(u) + 0.5, height - (np.asarray(v) + 0.5)


def _window_to_centre(width: int, height: int, xw, yw):
    return np.asarray(xw) - 0.5, height - np.asarray(yw) - 0.5


def _check_K(K) -> np.ndarray:
    try:
        K = np.asarray(K, dtype=float)
    except (TypeError, ValueError):
        raise CameraError("camera matrix K must be numeric") from None
    if K.shape == (9,):
        K = K.reshape(3, 3)
    if K.shape != (3, 3):
        raise CameraError(f"camera matrix K must be 3x3, got shape {K.shape}")
    if not np.all(np.isfinite(K)):
        raise CameraError("camera matrix K has NaN or inf entries")
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise CameraError(f"focal lengths must be positive, got fx={K[0, 0]}, fy={K[1, 1]}")
    if abs(K[1, 0]) > 1e-12 or abs(K[2, 0]) > 1e-12 or abs(K[2, 1]) > 1e-12 or abs(K[2, 2] - 1) > 1e-12:
        raise CameraError("camera matrix K must be upper triangular with K[2,2] = 1")
    return K


_DIST_LENGTHS = (0, 4, 5, 8, 12)


@dataclass(frozen=True, eq=False)
class CameraModel:
    """A calibrated camera: K, distortion, image size, and its mount on the robot.

    Parameters
    ----------
    K : (3, 3) array
        Intrinsic matrix (pixels; centre of the top-left pixel at (0, 0)).
    dist : (0|4|5|8|12,) array
        OpenCV distortion coefficients.
    width, height : int
        Image size in pixels.
    T_B_C : (4, 4) array
        Camera frame C to the follower's body frame B.
    name : str
        Free-form name.
    """

    K: np.ndarray
    width: int
    height: int
    dist: np.ndarray = field(default_factory=lambda: np.zeros(0))
    T_B_C: np.ndarray = field(default_factory=default_mount)
    name: str = "camera"

    def __post_init__(self):
        K = _check_K(self.K)
        try:
            dist = np.asarray(self.dist, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise CameraError("distortion coefficients must be numeric") from None
        if dist.size not in _DIST_LENGTHS:
            raise CameraError(f"distortion needs 4, 5, 8 or 12 coefficients (OpenCV), got {dist.size}")
        if not np.all(np.isfinite(dist)):
            raise CameraError("distortion coefficients have NaN or inf")
        if np.all(dist == 0):
            dist = np.zeros(0)
        for key in ("width", "height"):
            v = getattr(self, key)
            if isinstance(v, bool) or int(v) != v or int(v) <= 0:
                raise CameraError(f"image {key} must be a positive integer, got {v!r}")
        T = np.asarray(self.T_B_C, dtype=float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise CameraError("camera mount T_B_C must be a finite 4x4 matrix")
        if not np.allclose(T[3], [0, 0, 0, 1]):
            raise CameraError(f"camera mount T_B_C's last row is {np.round(T[3], 6).tolist()}, not [0, 0, 0, 1] "
                              "(a 4x4 rigid transform: rotation and translation above, 0 0 0 1 below)")
        R = T[:3, :3]
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise CameraError("camera mount T_B_C must be a rigid transform (orthonormal R, det +1)")
        for name, val in (("K", K), ("dist", dist), ("T_B_C", T)):
            val = val.copy()
            val.setflags(write=False)
            object.__setattr__(self, name, val)
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))

    # ---- constructors -----------------------------------------------------
    @classmethod
    def from_intrinsics(cls, intr: Intrinsics, width: int, height: int, **kw) -> "CameraModel":
        return cls(K=intr.K, width=width, height=height, **kw)

    @classmethod
    def default(cls) -> "CameraModel":
        """The envelope's camera: 640x480, fx = fy = 500 px, principal point at the image centre,
        0.20 m up on the front of the follower, looking forward."""
        return cls(K=np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]]), width=640, height=480,
                   name="default")

    def with_(self, **changes) -> "CameraModel":
        return replace(self, **changes)

    # ---- properties ---------------------------------------------------------
    @property
    def intrinsics(self) -> Intrinsics:
        return Intrinsics.from_K(self.K)

    @property
    def T_C_B(self) -> np.ndarray:
        return inv_T(self.T_B_C)

    @property
    def has_distortion(self) -> bool:
        return self.dist.size > 0

    @property
    def size(self) -> tuple[int, int]:
        return self.width, self.height

    # ---- projection -----------------------------------------------------
    def distort(self, xy: np.ndarray) -> np.ndarray:
        """Apply the distortion to (N, 2) normalised coordinates."""
        xy = np.asarray(xy, float)
        if not self.has_distortion:
            return xy.copy()
        d = np.zeros(12)
        d[: self.dist.size] = self.dist
        k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4 = d
        x, y = np.ascontiguousarray(xy[..., 0]), np.ascontiguousarray(xy[..., 1])
        r2 = x * x + y * y
        # terms whose coefficients are all zero are skipped (same values, fewer passes over large grids)
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        if k4 or k5 or k6:
            radial /= 1 + r2 * (k4 + r2 * (k5 + r2 * k6))
        xd = x * radial
        yd = y * radial
        if p1 or p2:
            xy2 = 2 * x * y
            xd += p1 * xy2 + p2 * (r2 + 2 * x * x)
            yd += p1 * (r2 + 2 * y * y) + p2 * xy2
        if s1 or s2 or s3 or s4:
            r4 = r2 * r2
            xd += s1 * r2 + s2 * r4
            yd += s3 * r2 + s4 * r4
        return np.stack([xd, yd], axis=-1)

    def undistort_normalised(self, xy_d: np.ndarray, tol: float = 1e-13, max_iter: int = 50) -> np.ndarray:
        """Invert :meth:`distort` on (N, 2) normalised coordinates.

        Newton's method on ``distort(xy) = xy_d`` with a central-difference
        Jacobian, started at ``xy_d``; converges to ``tol`` in a few steps for
        any physical lens. Points where it does not converge give NaN.
        """
        xy_d = np.asarray(xy_d, float).reshape(-1, 2)
        if not self.has_distortion or xy_d.size == 0:
            return xy_d.copy()
        xy = xy_d.copy()
        h = 1e-7
        ex, ey = np.array([h, 0.0]), np.array([0.0, h])
        for _ in range(max_iter):
            r = self.distort(xy) - xy_d
            if np.nanmax(np.abs(r)) < tol:
                break
            jx = (self.distort(xy + ex) - self.distort(xy - ex)) / (2 * h)
            jy = (self.distort(xy + ey) - self.distort(xy - ey)) / (2 * h)
            det = jx[:, 0] * jy[:, 1] - jy[:, 0] * jx[:, 1]
            with np.errstate(divide="ignore", invalid="ignore"):
                dx = (jy[:, 1] * r[:, 0] - jy[:, 0] * r[:, 1]) / det
                dy = (-jx[:, 1] * r[:, 0] + jx[:, 0] * r[:, 1]) / det
            xy = xy - np.column_stack([dx, dy])
        bad = ~(np.abs(self.distort(xy) - xy_d).max(axis=1) < 1e-9)
        xy[bad] = np.nan
        return xy

    def project(self, points_C) -> np.ndarray:
        """Project (N, 3) points in the camera frame to (N, 2) pixels.

        Points with ``z <= 0`` (at or behind the camera centre) give NaN.
        """
        P = np.asarray(points_C, float)
        if P.ndim != 2 or P.shape[1] != 3:
            raise GeometryError(f"points must be an (N, 3) array, got shape {P.shape}")
        z = P[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = P[:, :2] / z[:, None]
        xy[~(z > 0)] = np.nan
        return self.normalised_to_pixels(self.distort(xy))

    def normalised_to_pixels(self, xy: np.ndarray) -> np.ndarray:
        """Distorted normalised coordinates (N, 2) -> pixels, through K (skew included)."""
        xy = np.asarray(xy, float)
        K = self.K
        u = K[0, 0] * xy[..., 0] + K[0, 1] * xy[..., 1] + K[0, 2]
        v = K[1, 1] * xy[..., 1] + K[1, 2]
        return np.stack([u, v], axis=-1)

    def pixels_to_normalised(self, uv, undistort: bool = True) -> np.ndarray:
        """(N, 2) pixels -> (N, 2) normalised image coordinates (undistorted by default)."""
        uv = np.asarray(uv, float)
        if uv.ndim != 2 or uv.shape[1] != 2:
            raise GeometryError(f"pixels must be an (N, 2) array, got shape {uv.shape}")
        K = self.K
        y = (uv[:, 1] - K[1, 2]) / K[1, 1]
        x = (uv[:, 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
        xy = np.stack([x, y], axis=-1)
        return self.undistort_normalised(xy) if undistort else xy

    def unproject(self, uv, depth=None) -> np.ndarray:
        """Pixels (N, 2) -> rays (N, 3) with z = 1, or points at the given depths (z, metres)."""
        xy = self.pixels_to_normalised(uv)
        rays = np.concatenate([xy, np.ones((xy.shape[0], 1))], axis=1)
        if depth is None:
            return rays
        return rays * np.asarray(depth, float).reshape(-1, 1)

    def in_image(self, uv, margin: float = 0.0) -> np.ndarray:
        """Boolean mask of (N, 2) pixels inside the image (pixel edges at -0.5 and size - 0.5)."""
        uv = np.asarray(uv, float)
        lo = -0.5 + margin
        with np.errstate(invalid="ignore"):
            return ((uv[:, 0] >= lo) & (uv[:, 0] <= self.width - 0.5 - margin)
                    & (uv[:, 1] >= lo) & (uv[:, 1] <= self.height - 0.5 - margin))

    # ---- resampling ---------------------------------------------------------
    def scaled(self, factor: int) -> "CameraModel":
        """The same camera on a sensor ``factor`` times finer (for supersampling).

        Averaging each ``factor x factor`` block of the fine image gives this
        camera's pixel: fine-pixel centre ``factor * (u + 0.5) - 0.5``.
        """
        s = int(factor)
        if s < 1:
            raise CameraError(f"scale factor must be a positive integer, got {factor}")
        return self.resized(self.width * s, self.height * s)

    def resized(self, width: int, height: int) -> "CameraModel":
        """The same camera (same field of view) on an image of ``width x height`` pixels.

        K scales with the image; the principal point moves with pixel centres (the centre of the top-left
        pixel stays at (0, 0)): ``u' = s (u + 0.5) - 0.5``. The aspect ratio must be kept.
        """
        if width <= 0 or height <= 0:
            raise CameraError(f"image size must be positive, got {width}x{height}")
        sx, sy = width / self.width, height / self.height
        if abs(sx - sy) > 1e-9:
            raise CameraError(f"{width}x{height} does not keep the camera's aspect ratio {self.width}x{self.height}")
        K = self.K.copy()
        K[0, :2] *= sx
        K[1, 1] *= sy
        K[0, 2] = sx * (K[0, 2] + 0.5) - 0.5
        K[1, 2] = sy * (K[1, 2] + 0.5) - 0.5
        return replace(self, K=K, width=int(width), height=int(height))

    # ---- OpenGL -------------------------------------------------------------
    def frustum(self, near: float = 0.01, far: float = 100.0) -> Frustum:
        """The OpenGL frustum whose viewport reproduces this K exactly (the formation paper's eq. 3-4)."""
        if not (0 < near < far):
            raise CameraError(f"need 0 < near < far, got near={near}, far={far}")
        K, W, H = self.K, self.width, self.height
        cxw, _ = _centre_to_window(W, H, K[0, 2], 0.0)
        cyc = K[1, 2] + 0.5  # principal point measured down from the top edge
        fx, fy = K[0, 0], K[1, 1]
        return Frustum(near=near, far=far, left=-cxw * near / fx, right=(W - cxw) * near / fx,
                       bottom=-(H - cyc) * near / fy, top=cyc * near / fy, width=W, height=H, skew=K[0, 1])

    def projection_matrix(self, near: float = 0.01, far: float = 100.0) -> np.ndarray:
        """4x4 OpenGL projection matrix equal to this K on a ``width x height`` viewport."""
        return self.frustum(near, far).projection_matrix()

    @classmethod
    def from_frustum(cls, fr: Frustum, **kw) -> "CameraModel":
        """The K that a frustum and viewport give (the formation paper's eq. 4 with y down, pixel centres at 0)."""
        W, H, n = fr.width, fr.height, fr.near
        fx = n * W / (fr.right - fr.left)
        fy = n * H / (fr.top - fr.bottom)
        cxw = -fr.left * W / (fr.right - fr.left)
        cyw = -fr.bottom * H / (fr.top - fr.bottom)  # principal point in window coords (y up)
        u0, v0 = _window_to_centre(W, H, cxw, cyw)
        K = np.array([[fx, fr.skew, float(u0)], [0.0, fy, float(v0)], [0.0, 0.0, 1.0]])
        return cls(K=K, width=W, height=H, **kw)

    @classmethod
    def from_projection_matrix(cls, P, width: int, height: int, **kw) -> "CameraModel":
        return cls.from_frustum(Frustum.from_projection_matrix(P, width, height), **kw)

    def to_dict(self) -> dict:
        return {"name": self.name, "width": self.width, "height": self.height, "K": self.K.tolist(),
                "dist": self.dist.tolist(), "T_B_C": self.T_B_C.tolist()}
