"""The pose graph: GTSAM (Pose2 factors, robust noise models, iSAM2, marginal covariances), or the package's
own Gauss-Newton (:func:`fidtrack.vision.slam.graph.optimise`) when asked for by name.

Variables are the scan poses ``x_k = (x, y, phi)`` (m, rad) in W; factors are a prior on ``x_0`` and
between-factors ``z_ab`` (pose b in the frame of pose a) with covariance ``C`` (3, 3) in the order
``(x, y, phi)``, residual ``r = z^-1 (+) (x_a^-1 (+) x_b)`` (GTSAM: ``BetweenFactorPose2``, whose error is
``Logmap(z^-1 x_a^-1 x_b)``, equal to first order). A robust factor is Cauchy-weighted on its whitened
error, ``w = 1 / (1 + m^2 / k^2)`` with ``m^2 = r^T C^-1 r`` and ``k = 3`` (both back ends): a wrong
closure that slips through the verification then pulls with a weight that falls as its residual grows.

GTSAM is an optional package (``pip install 'fidtrack[slam]'``); :func:`require_gtsam` raises
:class:`fidtrack.vision.errors.PackageError` (exit 3) with that line when it is missing.
"""

from __future__ import annotations

import numpy as np

from fidtrack.vision.errors import GeometryError, PackageError

from . import se2

#: the Cauchy kernel's scale on the whitened error (sd)
ROBUST_K = 3.0
INSTALL = "pip install 'fidtrack[slam]'"


def require_gtsam():
    """The ``gtsam`` module, or PackageError (exit 3) naming the install line."""
    try:
        import gtsam
    except ImportError as e:
        raise PackageError(f"the pose graph needs GTSAM, which is not installed ({e}): {INSTALL}, "
                                     "or --optimizer gauss-newton for the package's own optimiser") from None
    return gtsam


class PoseGraph:
    """A pose graph grown scan by scan. ``optimizer`` is ``"gtsam"`` (iSAM2 while growing, a final
    Levenberg-Marquardt, GTSAM's marginals) or ``"gauss-newton"`` (the package's sparse Gauss-Newton, batch,
    re-run when a loop factor arrives; marginals from the inverse of its information matrix).

    ``counts``: ``factors``, ``robust``, ``optimisations`` (batch runs or iSAM2 updates with a loop factor).
    """

    def __init__(self, optimizer: str = "gtsam"):
        if optimizer not in ("gtsam", "gauss-newton"):
            raise GeometryError(f"unknown optimizer {optimizer!r}; use gtsam or gauss-newton")
        self.optimizer = optimizer
        self._buf = np.zeros((64, 3))
        self.n = 0
        self.edges = []                      # (a, b, z, C, robust)
        self.counts = {"factors": 0, "robust": 0, "optimisations": 0}
        self._loop_pending = False
        if optimizer == "gtsam":
            g = require_gtsam()
            self.g = g
            p = g.ISAM2Params()
            p.setRelinearizeThreshold(0.01)
            p.relinearizeSkip = 1
            self.isam = g.ISAM2(p)
            self._new = g.NonlinearFactorGraph()
            self._vals = g.Values()

    @property
    def x(self) -> np.ndarray:
        """(N, 3) the current pose estimates (a view)."""
        return self._buf[:self.n]

    @x.setter
    def x(self, value) -> None:
        value = np.asarray(value, float)
        self._buf[:len(value)] = value

    # -- building -------------------------------------------------------------------------------------------
    def add_pose(self, guess) -> int:
        """Add the next pose with its initial value (3,); returns its index."""
        k = self.n
        if k == len(self._buf):
            self._buf = np.vstack([self._buf, np.zeros((max(64, k), 3))])
        self._buf[k] = guess
        self.n = k + 1
        if self.optimizer == "gtsam":
            self._vals.insert(k, self.g.Pose2(*map(float, guess)))
            if k == 0:
                noise = self.g.noiseModel.Diagonal.Sigmas(np.array([1e-3, 1e-3, 1e-4]))
                self._new.add(self.g.PriorFactorPose2(0, self.g.Pose2(*map(float, guess)), noise))
        return k

    def add_between(self, a: int, b: int, z, C, robust: bool = False, loop: bool = False) -> None:
        """A between-factor ``z`` (3,) with covariance ``C`` (3, 3); Cauchy-weighted when ``robust``."""
        z, C = np.asarray(z, float), np.asarray(C, float)
        self.edges.append((a, b, z, C, robust))
        self.counts["factors"] += 1
        self.counts["robust"] += int(robust)
        self._loop_pending |= loop
        if self.optimizer == "gtsam":
            g = self.g
            nm = g.noiseModel.Gaussian.Covariance((C + C.T) / 2)
            if robust:
                nm = g.noiseModel.Robust.Create(g.noiseModel.mEstimator.Cauchy.Create(ROBUST_K), nm)
            self._new.add(g.BetweenFactorPose2(a, b, g.Pose2(*map(float, z)), nm))

    # -- solving --------------------------------------------------------------------------------------------
    def update(self) -> None:
        """Fold the new factors in: an iSAM2 update (three when a loop factor came), or a batch Gauss-Newton
        when a loop factor came (otherwise the new pose keeps its initial value)."""
        if self.optimizer == "gtsam":
            self.isam.update(self._new, self._vals)
            self._new = self.g.NonlinearFactorGraph()
            self._vals = self.g.Values()
            if self._loop_pending:
                for _ in range(2):
                    self.isam.update()
                self.counts["optimisations"] += 1
                self.x = self._values(self.isam.calculateEstimate())
            else:
                k = len(self.x) - 1
                p = self.isam.calculateEstimatePose2(k)
                self.x[k] = (p.x(), p.y(), p.theta())
        elif self._loop_pending:
            self.x = self._gauss_newton()
            self.counts["optimisations"] += 1
        self._loop_pending = False

    def _values(self, vals) -> np.ndarray:
        out = np.empty((len(self.x), 3))
        for k in range(len(self.x)):
            p = vals.atPose2(k)
            out[k] = (p.x(), p.y(), p.theta())
        return out

    def _gauss_newton(self, hessian: bool = False):
        from .graph import optimise

        edges = [(a, b, z, np.linalg.inv(C)) for a, b, z, C, _ in self.edges]
        robust = np.array([e[4] for e in self.edges], bool)
        return optimise(self.x, edges, robust=robust, iterations=20, return_hessian=hessian)

    def finish(self):
        """Final optimisation; returns ``(poses (N, 3), marginal covariances (N, 3, 3) in W, covariances of the
        consecutive relative poses (N - 1, 3, 3) in their own frames)`` (the latter from the joint marginal of
        each pair, ``J [[P_aa, P_ab], [P_ba, P_bb]] J^T`` with J the Jacobian of ``x_a^-1 (+) x_b``)."""
        N = len(self.x)
        if self.optimizer == "gtsam":
            g = self.g
            if self._new.size() or not self._vals.empty():
                self.isam.update(self._new, self._vals)
                self._new, self._vals = g.NonlinearFactorGraph(), g.Values()
            graph, init = self.isam.getFactorsUnsafe(), self.isam.calculateEstimate()
            lm = g.LevenbergMarquardtOptimizer(graph, init, g.LevenbergMarquardtParams())
            vals = lm.optimize()
            self.counts["optimisations"] += 1
            self.x = self._values(vals)
            marg = g.Marginals(graph, vals)
            # GTSAM's marginals are in each pose's own frame (x (+) d); written in W: T C T^T, T = R(phi) (+) 1
            cov = np.array([_rot(self.x[k][2]) @ marg.marginalCovariance(k) @ _rot(self.x[k][2]).T
                            for k in range(N)])
            rel = np.zeros((max(N - 1, 0), 3, 3))
            for k in range(1, N):
                kv = g.KeyVector()
                kv.append(k - 1)
                kv.append(k)
                J = marg.jointMarginalCovariance(kv).fullMatrix()
                rel[k - 1] = _relative_cov(self.x[k - 1], self.x[k], J)
            return self.x.copy(), cov, rel
        x, H = self._gauss_newton(hessian=True)
        self.x = x
        self.counts["optimisations"] += 1
        full = np.zeros((3 * N, 3 * N))
        full[3:, 3:] = np.linalg.inv(H.toarray())
        full[:3, :3] = np.diag([1e-3, 1e-3, 1e-4]) ** 2
        cov = np.array([full[3 * k:3 * k + 3, 3 * k:3 * k + 3] for k in range(N)])
        rel = []
        for k in range(1, N):
            D = np.zeros((6, 6))
            D[:3, :3], D[3:, 3:] = _rot(x[k - 1][2]).T, _rot(x[k][2]).T     # W -> each pose's own frame
            rel.append(_relative_cov(x[k - 1], x[k], D @ full[3 * k - 3:3 * k + 3, 3 * k - 3:3 * k + 3] @ D.T))
        rel = np.array(rel).reshape(-1, 3, 3)
        return x.copy(), cov, rel


def _rot(phi) -> np.ndarray:
    """(3, 3) ``R(phi) (+) 1``: a perturbation in a pose's own frame to W."""
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _relative_cov(xa, xb, J6) -> np.ndarray:
    """(3, 3) covariance of ``z = x_a^-1 (+) x_b`` in z's own frame (the frame of a between-factor's error)
    from the (6, 6) joint covariance of (x_a, x_b), each perturbed in its own frame (``x (+) d``): to first
    order ``z' = (-d_a) (+) z (+) d_b``, ``d z' = -Ad(z^-1) d_a + d_b``."""
    z = se2.between(xa, xb)
    c, s = np.cos(z[2]), np.sin(z[2])
    Rt = np.array([[c, s], [-s, c]])
    A = np.zeros((3, 3))
    A[:2, :2] = -Rt
    A[:2, 2] = Rt @ np.array([z[1], -z[0]])
    A[2, 2] = -1.0
    J = np.hstack([A, np.eye(3)])
    C = J @ J6 @ J.T
    return (C + C.T) / 2
