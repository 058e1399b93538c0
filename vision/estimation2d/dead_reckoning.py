"""Skid-steer dead reckoning with gyro fusion (eq. 1-6 of the outdoor SLAM paper).

G. C. Anousaki and K. J. Kyriakopoulos, "Simultaneous localization and map-building in outdoors
semi-structured environments", 5th IFAC/EURON Symposium on Intelligent Autonomous Vehicles, 2004.

The follower's own velocities for the tracker, ``u = (v2, w2)``, from its wheel
encoders and a gyro.

* **Linear terrain model** (eq. 1): ``(u_lateral, u_forward, w)^T = A (u_right, u_left)^T``
  with A (3, 2) terrain dependent. The paper's cement values (eq. 3) are
  ``[[-0.0407, 0.0428], [0.4673, 0.5263], [0.0178, -0.0178]]``; we read them as
  side speeds and body speeds in cm/s and the yaw rate in rad/s (the forward row
  sums to ~1; the yaw row then is an effective track of 0.56 m, a skid-steered
  Pioneer 2-AT's 0.4 m track widened by slip). :data:`A_CEMENT` is that matrix
  in SI units (m/s in, m/s and rad/s out): the yaw row times 100. Axes: forward
  along the robot's x, lateral along its y (left), yaw counter-clockwise.
* **Fitting** A by least squares from logged side speeds and true body
  velocities (:func:`fit_terrain_matrix`).
* **Gyro fusion** (eq. 5-6): over a sliding buffer of recent samples (the paper
  uses 0.4 s), the means and variances of the model's yaw rate and the gyro's;
  when they are consistent, ``(w1 - w2)^2 / (P1 + P2) <= gate`` (eq. 6, read as
  Durrant-Whyte's test with ``gate = 1``), the information-form fusion (eq. 5);
  otherwise the one of smaller variance.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from fidtrack.vision.errors import GeometryError

#: Cement (the outdoor SLAM paper's eq. 3) in SI units:
#: (u_lateral, u_forward [m/s], w [rad/s]) = A_CEMENT @ (u_right, u_left) [m/s]
A_CEMENT = np.array([[-0.0407, 0.0428], [0.4673, 0.5263], [1.78, -1.78]])


def body_velocity(A: np.ndarray, u_right, u_left) -> np.ndarray:
    """``(u_lateral, u_forward, w)`` (..., 3) from side speeds by the linear model (eq. 1)."""
    U = np.stack(np.broadcast_arrays(np.asarray(u_right, float), np.asarray(u_left, float)), axis=-1)
    return U @ np.asarray(A, float).T


def fit_terrain_matrix(wheels, body) -> np.ndarray:
    """Least-squares A (3, 2) from logged side speeds ``wheels`` (N, 2: right, left) and body velocities
    ``body`` (N, 3: lateral, forward, yaw rate). Refuses fewer than 3 samples or side speeds that never
    differ (no turning: the yaw row is then undetermined)."""
    W, B = np.asarray(wheels, float), np.asarray(body, float)
    if W.ndim != 2 or W.shape[1] != 2 or B.shape != (len(W), 3):
        raise GeometryError(f"fit needs wheels (N, 2) and body (N, 3); got {W.shape} and {B.shape}")
    if len(W) < 3 or not (np.all(np.isfinite(W)) and np.all(np.isfinite(B))):
        raise GeometryError("fit needs at least 3 finite samples")
    s = np.linalg.svd(W, compute_uv=False)
    if s[-1] <= 1e-9 * s[0]:
        raise GeometryError("fit: the side speeds are collinear (drive straight and turning both)")
    X, *_ = np.linalg.lstsq(W, B, rcond=None)
    return X.T


@dataclass
class Odometry:
    """One fused output: forward speed ``v`` (m/s), yaw rate ``w`` (rad/s), their 2x2 covariance, and
    which yaw source was used (``"fused"``, ``"model"`` or ``"gyro"``)."""

    v: float
    w: float
    cov: np.ndarray
    source: str


class DeadReckoning:
    """Sliding-buffer fusion of the skid-steer model and a gyro (eq. 5-6).

    Parameters
    ----------
    A : (3, 2) terrain matrix (SI; default :data:`A_CEMENT`).
    window : samples in the buffer (means and variances are taken over it).
    gate : consistency bound of eq. 6 on ``(w_model - w_gyro)^2 / (P_model + P_gyro)``.
    min_var : floor on each variance (a constant signal has zero sample variance).
    """

    def __init__(self, A: np.ndarray | None = None, window: int = 20, gate: float = 1.0, min_var: float = 1e-8):
        self.A = A_CEMENT.copy() if A is None else np.asarray(A, float)
        if self.A.shape != (3, 2):
            raise GeometryError(f"the terrain matrix must be (3, 2), got {self.A.shape}")
        if window < 2:
            raise GeometryError("the buffer needs at least 2 samples")
        self.gate, self.min_var = float(gate), float(min_var)
        self.buf = deque(maxlen=int(window))
        self.counts = {"fused": 0, "model": 0, "gyro": 0}

    def step(self, u_right: float, u_left: float, gyro_w: float | None) -> Odometry:
        """Add one sample (side speeds in m/s, gyro yaw rate in rad/s or None) and return the estimate."""
        vals = (u_right, u_left) + (() if gyro_w is None else (gyro_w,))
        if not np.all(np.isfinite(vals)) or np.any(np.abs(vals) > 100):
            raise GeometryError("dead reckoning: side speeds (m/s) and gyro rate (rad/s) must be finite, within 100")
        _, v_fwd, w_model = body_velocity(self.A, u_right, u_left)
        self.buf.append((v_fwd, w_model, np.nan if gyro_w is None else float(gyro_w)))
        a = np.array(self.buf)
        n = len(a)
        v, vv = a[:, 0].mean(), max(a[:, 0].var(ddof=1) if n > 1 else 0.0, self.min_var)
        w1, P1 = a[:, 1].mean(), max(a[:, 1].var(ddof=1) if n > 1 else 0.0, self.min_var)
        g = a[:, 2][np.isfinite(a[:, 2])]
        if len(g) < 2:
            src, w, Pw = "model", w1, P1
        else:
            w2, P2 = g.mean(), max(g.var(ddof=1), self.min_var)
            if (w1 - w2) ** 2 / (P1 + P2) <= self.gate:           # eq. 6: consistent
                Pw = 1.0 / (1.0 / P1 + 1.0 / P2)                  # eq. 5
                w, src = Pw * (w1 / P1 + w2 / P2), "fused"
            elif P2 < P1:
                src, w, Pw = "gyro", w2, P2
            else:
                src, w, Pw = "model", w1, P1
        self.counts[src] += 1
        return Odometry(float(v), float(w), np.diag([vv / n, Pw / n]), src)


@dataclass
class WheelGyroSim:
    """Simulated sensors of a skid-steered follower: side speeds under slip, and a gyro with bias and noise.

    The true terrain ``A_true`` maps side speeds to body motion; the side speeds realising a commanded
    ``(v, w)`` are its least-squares inverse, then each is perturbed by multiplicative slip noise
    (``slip_std``) and encoder noise. The gyro reads ``w + bias + N(0, gyro_std^2)``.
    """

    A_true: np.ndarray
    slip_std: float = 0.05
    encoder_std: float = 0.002
    gyro_bias: float = 0.002
    gyro_std: float = 0.01

    def sample(self, v: float, w: float, rng) -> tuple[float, float, float]:
        """(u_right, u_left, gyro_w) for a true body motion (v forward, w yaw rate)."""
        Ar = self.A_true[1:, :]  # forward and yaw rows
        u = np.linalg.solve(Ar, np.array([v, w]))
        u = u * (1 + rng.normal(0, self.slip_std, 2)) + rng.normal(0, self.encoder_std, 2)
        return float(u[0]), float(u[1]), float(w + self.gyro_bias + rng.normal(0, self.gyro_std))
