"""The SLAM loop (Anousaki & Kyriakopoulos 2004, Fig. 1): predict, extract, match, pose, fuse, update.

Per scan k, with the fused pose ``x_{k-1}, P_{k-1}`` of the previous scan:

1. Prediction (dead reckoning): the odometry increment ``u = odom_{k-1} (-) odom_k`` composed on the
   estimate, ``x- = x_{k-1} (+) u``, ``P- = Ja P Ja^T + Ju Q(u) Ju^T`` with ``Q(u)`` diagonal,
   ``sd_xy = a0 + a1 d``, ``sd_yaw = b0 + b1 d + b2 |dyaw|`` (``d`` the step length).
2. Line extraction in the robot frame (:mod:`fidtrack.vision.slam.lines`).
3. Matching to the visible map (seed section 5): each map line seen from the pose estimate is predicted in
   the robot frame (:func:`fidtrack.vision.slam.linemap.to_local`); innovation ``nu = w_L - h(w_G, x)``, covariance
   ``S = Jx P Jx^T + Jm C_G Jm^T + C_L``; a pair is compatible when ``nu^T S^-1 nu <= chi2_2(gate)`` and the
   segments overlap along the line (within ``overlap_margin``). A local line with two compatible map lines
   whose distances differ by less than ``ambiguity_margin`` is ambiguous and not used (counted); a map
   line claimed by two local lines goes to the nearer one.
4. Pose from the matches (seed eq. 16 for two lines; for three or more the WLS planar pose from lines,
   :func:`fidtrack.vision.estimation2d.wls.wls_pose`, in the frame of the prediction), with its covariance.
5. Fusion: covariance intersection (seed eq. 17, :func:`fidtrack.vision.estimation2d.covariance_intersection`),
   or, with ``fusion="ekf"``, an iterated EKF update of the pose with all matched lines (measurement model
   of step 3). Steps 3-5 repeat ``iterations`` times, re-matching at the new pose.
6. Map update (seed section 7): the local lines at the fused pose (eq. 14) are merged into their matched
   map lines in information form (eq. 15) or added as new lines; every ``merge_every`` scans collinear
   neighbours are merged, and lines seen only once and not again within ``prune_after`` scans are pruned.

Every scan reports why it did what it did (``reason``): gated and ambiguous matches, failed pose solves,
inconsistent map poses and fallbacks to dead reckoning are counted, never silent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.stats import chi2

from fidtrack.vision.errors import GeometryError
from fidtrack.vision.estimation2d.covariance_intersection import covariance_intersection
from fidtrack.vision.estimation2d.wls import Features, wls_pose
from fidtrack.vision.geometry.transforms import wrap_angle

from . import se2
from .linemap import LineMap, extent, points_to_global, to_global, to_local
from .lines import LineParams, LineSet, extract_lines


@dataclass
class SlamParams:
    """Parameters (metres, radians).

    The defaults are ``fidtrack slam``'s (``fusion="ekf"``, ``refine=False``, ``joint_compatibility=False``):
    the configuration that meets the targets on the Intel log (docs/slam.md); ``tests/test_cli_ux.py`` holds
    the two equal.

    fusion : ``"ekf"`` (an iterated EKF update, the default) or ``"ci"`` (covariance intersection, seed eq. 17).
    odo_a0, odo_a1 : translation sd per step ``a0 + a1 d`` (m, m/m).
    odo_b0, odo_b1, odo_b2 : heading sd per step ``b0 + b1 d + b2 |dyaw|`` (rad, rad/m, rad/rad).
    gate : chi-square probability of the association gate (2 dof).
    ambiguity_margin : a second compatible map line within this Mahalanobis distance (squared) of the
        best makes the match ambiguous.
    overlap_margin : segments must overlap along the line within this margin (m).
    consistency : chi-square probability (3 dof) for the map pose to be consistent with the prediction.
    iterations : match-pose-fuse rounds per scan.
    min_range_line : a map line closer than this to the prediction's origin is not used for the WLS (m).
    max_visible_range : map lines farther than this are not visible (m).
    merge_every, merge_gate, merge_gap : collinear merging cadence (scans), chi-square value, gap (m).
    prune_after : a line seen once is pruned when not seen again within this many scans.
    map_cov_floor : (sd rho [m], sd theta [rad]) floor of a map line's covariance (walls are not ideal lines).
    joint_compatibility : drop matches (largest distance first) until the set is jointly compatible
        (chi-square ``gate`` with 2n dof on the joint innovation, the pose uncertainty shared). Off by
        default: with the map's overconfident covariances it drops valid matches (measured worse on the
        synthetic office and on the Intel log, docs/slam.md).
    refine : after the line steps, refine the map pose with the scan's points against the visible map
        segments (point-to-line distances, Gauss-Newton; see :meth:`LineSlam._points_pose`). Off by default:
        on the Intel log it keeps the relation targets but triples the absolute error (docs/slam.md).
    point_sigma : sd of a point's distance to its map line beyond the map's own uncertainty (m).
    point_gate : largest point-to-segment distance for a point to be associated (m), shrunk to 3 sd of
        the current estimate after the first round (never below 2 ``point_sigma``).
    point_iterations : re-association rounds.       point_stride : use every n-th valid beam.
    """

    fusion: str = "ekf"
    odo_a0: float = 0.02
    odo_a1: float = 0.10
    odo_b0: float = 0.05
    odo_b1: float = 0.10
    odo_b2: float = 0.10
    gate: float = 0.99
    ambiguity_margin: float = 4.0
    overlap_margin: float = 0.5
    consistency: float = 0.999
    iterations: int = 3
    min_range_line: float = 0.2
    max_visible_range: float = 30.0
    merge_every: int = 10
    merge_gate: float = 9.21
    merge_gap: float = 0.3
    prune_after: int = 10
    map_cov_floor: tuple = (0.003, math.radians(0.1))
    joint_compatibility: bool = False
    refine: bool = False
    point_sigma: float = 0.03
    point_gate: float = 0.3
    point_iterations: int = 6
    point_stride: int = 2
    refine_min_matches: int = 0
    lines: LineParams = field(default_factory=LineParams)


@dataclass
class StepResult:
    """What one scan did (all counts per scan; pose in W, metres and radians)."""

    k: int
    time: float
    pose: np.ndarray
    cov: np.ndarray
    n_lines: int
    n_visible: int
    n_matched: int
    n_gated: int
    n_ambiguous: int
    n_new: int
    pose_source: str          # "map" (fused with the map pose), "dr" (dead reckoning only), "init"
    reason: str               # "" or why the map pose was not used
    note: str = ""            # e.g. why the point refinement was not used while the line pose was
    map_size: int = 0

    def as_dict(self) -> dict:
        return {"k": self.k, "time": self.time, "pose": [float(v) for v in self.pose],
                "cov": np.asarray(self.cov).round(12).tolist(), "lines": self.n_lines, "visible": self.n_visible,
                "matched": self.n_matched, "gated": self.n_gated, "ambiguous": self.n_ambiguous, "new": self.n_new,
                "source": self.pose_source, "reason": self.reason, "note": self.note, "map_lines": self.map_size}


def odometry_increment_cov(u, p: SlamParams) -> np.ndarray:
    """(3, 3) covariance of an odometry increment ``u = (dx, dy, dyaw)`` (robot frame)."""
    d = math.hypot(u[0], u[1])
    sxy = p.odo_a0 + p.odo_a1 * d
    syaw = p.odo_b0 + p.odo_b1 * d + p.odo_b2 * abs(u[2])
    return np.diag([sxy**2, sxy**2, syaw**2])


def unified(rho, th, C):
    """Unified vector ``rho (cos th, sin th)`` (Borges & Aldon) and its (2, 2) covariance from (rho, th)'s."""
    c, s = math.cos(th), math.sin(th)
    J = np.array([[c, -rho * s], [s, rho * c]])
    return np.array([rho * c, rho * s]), J @ C @ J.T


def pose_two_lines(wg, wl):
    """Seed eq. 16: the robot pose from two matched non-parallel lines.

    ``wg``, ``wl`` : (2, 2) world and robot-frame ``(rho, theta)`` of lines i and j. The heading is
    ``theta_G - theta_L`` (the mean over both lines, angles wrapped); the position solves
    ``rho_G - rho_L = x cos theta_G + y sin theta_G`` for both lines (the seed's closed form).
    """
    d0 = wrap_angle(float(wg[0, 1] - wl[0, 1]))
    d1 = d0 + wrap_angle(float(wg[1, 1] - wl[1, 1] - d0))
    phi = wrap_angle(0.5 * (d0 + d1))
    A = np.array([[math.cos(wg[0, 1]), math.sin(wg[0, 1])], [math.cos(wg[1, 1]), math.sin(wg[1, 1])]])
    b = np.array([wg[0, 0] - wl[0, 0], wg[1, 0] - wl[1, 0]])
    xy = np.linalg.solve(A, b)
    return np.array([xy[0], xy[1], phi])


def pose_two_lines_cov(wg, Cg, wl, Cl):
    """(pose (3,), cov (3, 3)) of :func:`pose_two_lines` with its covariance by central differences."""
    x0 = pose_two_lines(wg, wl)
    v = np.r_[wg.ravel(), wl.ravel()]
    C = np.zeros((8, 8))
    C[0:2, 0:2], C[2:4, 2:4], C[4:6, 4:6], C[6:8, 6:8] = Cg[0], Cg[1], Cl[0], Cl[1]
    J = np.zeros((3, 8))
    for i in range(8):
        h = 1e-6
        vp, vm = v.copy(), v.copy()
        vp[i] += h
        vm[i] -= h
        a, b = pose_two_lines(vp[:4].reshape(2, 2), vp[4:].reshape(2, 2)), \
            pose_two_lines(vm[:4].reshape(2, 2), vm[4:].reshape(2, 2))
        dd = a - b
        dd[2] = wrap_angle(float(dd[2]))
        J[:, i] = dd / (2 * h)
    return x0, J @ C @ J.T


class LineSlam:
    """Line-feature SLAM state: the pose estimate, its covariance and the global map."""

    def __init__(self, params: SlamParams | None = None):
        self.p = params or SlamParams()
        if self.p.fusion not in ("ci", "ekf"):
            raise GeometryError(f"unknown fusion {self.p.fusion!r}; use ci or ekf")
        self.map = LineMap(self.p.map_cov_floor)
        self.x = None
        self.P = None
        self.odom_prev = None
        self.k = -1
        self.gate2 = float(chi2.ppf(self.p.gate, 2))
        self.cons3 = float(chi2.ppf(self.p.consistency, 3))
        self.counts = {"scans": 0, "fused": 0, "dead_reckoning": 0, "no_lines": 0, "too_few_matches": 0,
                       "pose_failed": 0, "inconsistent": 0, "parallel": 0, "gated": 0, "ambiguous": 0,
                       "matched": 0, "added": 0, "merged_collinear": 0, "pruned": 0, "refine_failed": 0,
                       "jc_dropped": 0}

    # -- association --------------------------------------------------------------------------------------
    def _visible(self, x):
        M = self.map
        if len(M) == 0:
            return np.zeros(0, int)
        rl, _, _, _ = to_local(M.rho, M.theta, x)
        E = M.ends()
        c, s = math.cos(x[2]), math.sin(x[2])
        d = E - x[:2]
        loc_x = c * d[..., 0] + s * d[..., 1]           # forward coordinate of both end points
        dist = np.abs(rl)
        vis = (rl > self.p.min_range_line) & (loc_x.max(1) > -0.5) & (dist < self.p.max_visible_range)
        # nearest point of the segment within range
        tt = extent(M.rho, M.theta, np.broadcast_to(x[:2], (len(M), 2)))
        tc = np.clip(tt, M.t0, M.t1)
        near = np.hypot(dist, tt - tc)
        vis &= near < self.p.max_visible_range
        return np.flatnonzero(vis)

    def _associate(self, L: LineSet, x, P, vis):
        """(pairs list of (local i, map j, d2), n_gated, n_ambiguous, dup list of (i, j))."""
        if len(L) == 0 or len(vis) == 0:
            return [], len(L), 0, []
        M = self.map
        rl, tl, Jx, Jm = to_local(M.rho[vis], M.theta[vis], x)
        S = (Jx @ P @ Jx.transpose(0, 2, 1))[None] + (Jm @ M.cov[vis] @ Jm.transpose(0, 2, 1))[None] \
            + L.cov[:, None]
        nu = np.stack([L.rho[:, None] - rl[None], wrap_angle(L.theta[:, None] - tl[None])], axis=-1)
        det = S[..., 0, 0] * S[..., 1, 1] - S[..., 0, 1] ** 2
        d2 = (S[..., 1, 1] * nu[..., 0] ** 2 - 2 * S[..., 0, 1] * nu[..., 0] * nu[..., 1]
              + S[..., 0, 0] * nu[..., 1] ** 2) / det
        # overlap along the line: local end points at the pose estimate, on the map line
        eg = points_to_global(L.ends, x)                                   # (nL, 2, 2)
        th = M.theta[vis]
        t_loc = -np.sin(th)[None, :, None] * eg[:, None, :, 0] + np.cos(th)[None, :, None] * eg[:, None, :, 1]
        sd_pos = math.sqrt(max(P[0, 0], P[1, 1]))
        mrg = self.p.overlap_margin + 3 * sd_pos
        ov = (t_loc.max(-1) >= M.t0[vis][None] - mrg) & (t_loc.min(-1) <= M.t1[vis][None] + mrg)
        d2 = np.where(ov, d2, np.inf)
        pairs, gated, amb = [], 0, 0
        best = {}
        for i in range(len(L)):
            ok = np.flatnonzero(d2[i] <= self.gate2)
            if len(ok) == 0:
                gated += 1
                continue
            o = ok[np.argsort(d2[i, ok])]
            if len(o) > 1 and d2[i, o[1]] - d2[i, o[0]] < self.p.ambiguity_margin:
                # two candidates: ambiguous unless they are one line (compatible with each other)
                a, b = vis[o[0]], vis[o[1]]
                v = np.array([M.rho[a] - M.rho[b], wrap_angle(float(M.theta[a] - M.theta[b]))])
                if v @ np.linalg.solve(M.cov[a] + M.cov[b], v) > self.p.merge_gate:
                    amb += 1
                    continue
            j = int(vis[o[0]])
            if j not in best or d2[i, o[0]] < best[j][2]:
                best[j] = (i, j, float(d2[i, o[0]]))
        pairs = sorted(best.values())
        used = {p[0] for p in pairs}
        dup = []
        for i in range(len(L)):  # local lines that matched a map line already taken: same line, not new
            if i in used:
                continue
            ok = np.flatnonzero(d2[i] <= self.gate2)
            if len(ok):
                j = int(vis[ok[np.argmin(d2[i, ok])]])
                if j in best:
                    dup.append((i, j))
        return pairs, gated, amb, dup

    def _joint_compatible(self, L: LineSet, pairs, x, P):
        """Joint compatibility of the matched pairs at the pose estimate: the joint innovation
        ``nu (2n,)`` with the full covariance ``S = H P H^T + blockdiag(Jm C_G Jm^T + C_L)`` (the pose's
        uncertainty is shared by all pairs) must satisfy ``nu^T S^-1 nu <= chi2_2n(gate)``; while it does
        not, the pair with the largest individual distance is dropped. Returns ``(pairs, n_dropped)``."""
        M = self.map
        pairs = list(pairs)
        dropped = 0
        while len(pairs) >= 2:
            li = np.array([q[0] for q in pairs])
            mj = np.array([q[1] for q in pairs])
            rl, tl, Jx, Jm = to_local(M.rho[mj], M.theta[mj], x)
            n = len(li)
            H = Jx.reshape(-1, 3)
            R = np.zeros((2 * n, 2 * n))
            Cm = Jm @ M.cov[mj] @ Jm.transpose(0, 2, 1) + L.cov[li]
            for a in range(n):
                R[2 * a:2 * a + 2, 2 * a:2 * a + 2] = Cm[a]
            nu = np.column_stack([L.rho[li] - rl, wrap_angle(L.theta[li] - tl)]).ravel()
            S = H @ P @ H.T + R
            if nu @ np.linalg.solve(S, nu) <= float(chi2.ppf(self.p.gate, 2 * n)):
                break
            worst = int(np.argmax([q[2] for q in pairs]))
            pairs.pop(worst)
            dropped += 1
        return pairs, dropped

    # -- pose from matches --------------------------------------------------------------------------------
    def _map_pose(self, L: LineSet, pairs, x_ref):
        """(pose, cov) from matched lines, or raises GeometryError with the reason."""
        M = self.map
        li = np.array([p[0] for p in pairs])
        mj = np.array([p[1] for p in pairs])
        rp, tp, _, Jm = to_local(M.rho[mj], M.theta[mj], x_ref)           # map lines in the prediction frame
        Cp = Jm @ M.cov[mj] @ Jm.transpose(0, 2, 1)
        if len(pairs) == 2:
            if abs(math.sin(tp[0] - tp[1])) < math.sin(math.radians(15)):
                raise GeometryError("two matched lines are (nearly) parallel")
            z, C = pose_two_lines_cov(np.column_stack([rp, tp]), Cp, np.column_stack([L.rho[li], L.theta[li]]),
                                      L.cov[li])
        else:
            keep = rp > self.p.min_range_line
            if keep.sum() < 3:
                raise GeometryError("fewer than three usable matched lines")
            fg, fl, cg, cl = [], [], [], []
            for a in np.flatnonzero(keep):
                f, c = unified(rp[a], tp[a], Cp[a])
                g, d = unified(L.rho[li[a]], L.theta[li[a]], L.cov[li[a]])
                fg.append(f), cg.append(c), fl.append(g), cl.append(d)
            cg, cl = np.array(cg), np.array(cl)
            w = 1.0 / np.array([np.trace(a + b) for a, b in zip(cg, cl)])
            F = Features(np.array(fg), np.array(fl), np.ones(len(fg), bool), w, cg, cl)
            r = wls_pose(F, phi_pred=0.0)
            z, C = np.array([r.t[0], r.t[1], r.phi]), r.covariance
            if not np.all(np.isfinite(C)) or np.linalg.eigvalsh((C + C.T) / 2).min() <= 0:
                raise GeometryError("WLS pose covariance is not positive definite (degenerate lines)")
        _, Jb = se2.compose_jacobians(x_ref, z)
        return se2.compose(x_ref, z), Jb @ C @ Jb.T

    def _ekf(self, L: LineSet, pairs, x_pred, P_pred):
        """Iterated EKF update of the pose with the matched lines (measurement model of step 3)."""
        M = self.map
        li = np.array([p[0] for p in pairs])
        mj = np.array([p[1] for p in pairs])
        z = np.column_stack([L.rho[li], L.theta[li]]).ravel()
        x = x_pred.copy()
        for _ in range(3):
            rl, tl, Jx, Jm = to_local(M.rho[mj], M.theta[mj], x)
            H = Jx.reshape(-1, 3)
            R = np.zeros((2 * len(li), 2 * len(li)))
            Cm = Jm @ M.cov[mj] @ Jm.transpose(0, 2, 1) + L.cov[li]
            for a in range(len(li)):
                R[2 * a:2 * a + 2, 2 * a:2 * a + 2] = Cm[a]
            h = np.column_stack([rl, tl]).ravel()
            nu = z - h
            nu[1::2] = wrap_angle(nu[1::2])
            dx = x_pred - x
            dx[2] = wrap_angle(float(dx[2]))
            S = H @ P_pred @ H.T + R
            K = P_pred @ H.T @ np.linalg.inv(S)
            step = K @ (nu - H @ dx)
            x_new = x_pred + step
            x_new[2] = wrap_angle(float(x_new[2]))
            conv = np.abs(se2.between(x, x_new)).max() < 1e-7
            x = x_new
            if conv:
                break
        Pn = (np.eye(3) - K @ H) @ P_pred
        return x, (Pn + Pn.T) / 2

    def _points_pose(self, pts, x0, P0, prior=None):
        """Pose from scan points (K, 2, robot frame) against the visible map segments.

        Each point ``q`` (in W at the pose, ``p = R(phi) q + t``) is associated with the nearest visible map
        segment (perpendicular distance below the gate, its foot within the segment +-0.2 m); the residual
        ``e = n . p - rho`` has variance ``point_sigma^2 + [-1, d . p] C_m [-1, d . p]^T``. Gauss-Newton on
        ``sum e^2 / var`` (plus ``(x - x_prior)^T P_prior^-1 (x - x_prior)`` when ``prior = (x, P)`` is
        given: the iterated EKF), Huber-weighted at 2 sd, re-associating each round.

        Returns ``(pose (3,), cov (3, 3), n_points)``; raises GeometryError when fewer than 10 points are
        associated or the points leave a direction unconstrained (no prior).
        """
        p, M = self.p, self.map
        vis = self._visible(x0)
        if len(vis) == 0:
            raise GeometryError("no visible map line for the points")
        E = M.ends()[vis]                                   # (V, 2, 2)
        rho, th = M.rho[vis], M.theta[vis]
        n = np.column_stack([np.cos(th), np.sin(th)])
        x = np.array(x0, float)
        sd0 = math.sqrt(max(P0[0, 0], P0[1, 1]))
        sdy = math.sqrt(P0[2, 2])
        rr = np.hypot(pts[:, 0], pts[:, 1])
        gate = np.minimum(p.point_gate, np.maximum(2 * p.point_sigma, 3 * (sd0 + rr * sdy)))
        H_used = None
        for it in range(p.point_iterations):
            c, s = math.cos(x[2]), math.sin(x[2])
            pw = np.column_stack([x[0] + c * pts[:, 0] - s * pts[:, 1], x[1] + s * pts[:, 0] + c * pts[:, 1]])
            e_all = pw @ n.T - rho[None]                    # (K, V) signed distance to the infinite lines
            t_all = pw @ np.column_stack([-n[:, 1], n[:, 0]]).T
            t0 = np.minimum(extent(rho, th, E[:, 0]), extent(rho, th, E[:, 1]))
            t1 = np.maximum(extent(rho, th, E[:, 0]), extent(rho, th, E[:, 1]))
            inside = (t_all >= t0[None] - 0.2) & (t_all <= t1[None] + 0.2)
            d = np.where(inside, np.abs(e_all), np.inf)
            j = np.argmin(d, axis=1)
            dj = d[np.arange(len(pts)), j]
            ok = dj <= gate
            if ok.sum() < 10:
                raise GeometryError(f"{int(ok.sum())} scan points near the map (need 10)")
            q, jj, pwk = pts[ok], j[ok], pw[ok]
            nk = n[jj]
            e = e_all[ok, jj]
            dk = np.column_stack([-nk[:, 1], nk[:, 0]])
            dp = np.einsum("ij,ij->i", dk, pwk)
            Cm = M.cov[vis][jj]
            var = p.point_sigma**2 + Cm[:, 0, 0] - 2 * dp * Cm[:, 0, 1] + dp**2 * Cm[:, 1, 1]
            J = np.column_stack([nk[:, 0], nk[:, 1],
                                 nk[:, 0] * (-s * q[:, 0] - c * q[:, 1]) + nk[:, 1] * (c * q[:, 0] - s * q[:, 1])])
            z = np.abs(e) / np.sqrt(var)
            w = np.where(z <= 2.0, 1.0, 2.0 / np.maximum(z, 1e-12)) / var    # Huber at 2 sd
            H = (J * w[:, None]).T @ J
            g = (J * w[:, None]).T @ e
            if prior is not None:
                xp, Pp = prior
                Ip = np.linalg.inv(Pp)
                dxp = x - xp
                dxp[2] = wrap_angle(float(dxp[2]))
                H = H + Ip
                g = g + Ip @ dxp
            ev = np.linalg.eigvalsh(H)
            if ev.min() <= 1e-9 * ev.max():
                raise GeometryError("the scan points leave the pose unconstrained (one wall direction)")
            step = -np.linalg.solve(H, g)
            x = x + step
            x[2] = wrap_angle(float(x[2]))
            H_used = H
            Pc = np.linalg.inv(H)
            gate = np.maximum(2 * p.point_sigma, np.minimum(gate, 3 * (math.sqrt(max(Pc[0, 0], Pc[1, 1]))
                                                                      + rr * math.sqrt(Pc[2, 2])) + 2 * p.point_sigma))
            if np.abs(step).max() < 1e-6:
                break
        P = np.linalg.inv(H_used)
        if prior is None:
            # no prior: the information of the point residuals only; a too-flat constraint is a failure
            if np.sqrt(np.linalg.eigvalsh(P).max()) > 1.0:
                raise GeometryError("the scan points constrain the pose too weakly")
        return x, (P + P.T) / 2, int(ok.sum())

    # -- one scan -----------------------------------------------------------------------------------------
    def step(self, ranges, angles, odom, time: float = 0.0, laser_offset=None) -> StepResult:
        """Process one scan: ``ranges`` (N,) m (nan for no return), ``angles`` (N,) rad in the laser frame,
        ``odom`` (3,) the odometry pose; returns the :class:`StepResult`."""
        p = self.p
        self.k += 1
        k = self.k
        self.counts["scans"] += 1
        odom = np.asarray(odom, float)
        if self.x is None:
            self.x, self.P = odom.copy(), np.diag([1e-6, 1e-6, 1e-8])
            x_pred, P_pred = self.x, self.P
        else:
            u = se2.between(self.odom_prev, odom)
            Ja, Ju = se2.compose_jacobians(self.x, u)
            x_pred = se2.compose(self.x, u)
            P_pred = Ja @ self.P @ Ja.T + Ju @ odometry_increment_cov(u, p) @ Ju.T
        self.odom_prev = odom
        L = extract_lines(ranges, angles, p.lines)
        if laser_offset is not None and np.any(laser_offset):
            L = _offset_lines(L, laser_offset)
        vis = self._visible(x_pred)
        x, P = x_pred, P_pred
        source, reason, note = "dr", "", ""
        pairs, gated, amb, dup = [], len(L), 0, []
        first = len(self.map) == 0
        if first:
            source = "init"
        elif len(L) == 0:
            reason = "no lines extracted"
            self.counts["no_lines"] += 1
        else:
            xa, Pa = x_pred, P_pred
            for it in range(max(p.iterations, 1)):
                pairs, gated, amb, dup = self._associate(L, xa, Pa, vis)
                if p.joint_compatibility:
                    pairs, nj = self._joint_compatible(L, pairs, xa, Pa)
                    if it == 0:
                        self.counts["jc_dropped"] += nj
                if len(pairs) < (1 if p.fusion == "ekf" else 2):
                    reason = f"{len(pairs)} matched line(s)"
                    break
                if p.fusion == "ekf":
                    xf, Pf = self._ekf(L, pairs, x_pred, P_pred)
                    reason = ""
                else:
                    try:
                        xm, Pm = self._map_pose(L, pairs, xa)
                    except (GeometryError, np.linalg.LinAlgError) as e:
                        reason = f"pose solve failed: {e}"
                        break
                    dxv = xm - x_pred
                    dxv[2] = wrap_angle(float(dxv[2]))
                    if dxv @ np.linalg.solve(P_pred + Pm, dxv) > self.cons3:
                        reason = "map pose inconsistent with dead reckoning"
                        break
                    try:
                        xf, Pf = covariance_intersection([x_pred, xm], [P_pred, Pm], angles=(2,))
                    except GeometryError as e:
                        reason = f"covariance intersection failed: {e}"
                        break
                    reason = ""
                xa, Pa = xf, Pf
            if reason == "" or p.refine:
                x0, P0 = (xa, Pa) if reason == "" else (x_pred, P_pred)
                if p.refine and len(pairs) >= p.refine_min_matches:
                    ok_pts = np.isfinite(ranges)
                    ok_pts[np.flatnonzero(ok_pts)[1::p.point_stride]] = False if p.point_stride > 1 else True
                    rp_, ap_ = np.asarray(ranges)[ok_pts], np.asarray(angles)[ok_pts]
                    pts = np.column_stack([rp_ * np.cos(ap_), rp_ * np.sin(ap_)])
                    if laser_offset is not None and np.any(laser_offset):
                        pts = points_to_global(pts, laser_offset)
                    try:
                        if p.fusion == "ekf":
                            xr, Pr, _ = self._points_pose(pts, x0, P0, prior=(x_pred, P_pred))
                            dxv = xr - x_pred
                            dxv[2] = wrap_angle(float(dxv[2]))
                            if dxv @ np.linalg.solve(P_pred, dxv) > self.cons3:
                                raise GeometryError("point pose inconsistent with dead reckoning")
                        else:
                            xm, Pm, _ = self._points_pose(pts, x0, P0)
                            dxv = xm - x_pred
                            dxv[2] = wrap_angle(float(dxv[2]))
                            if dxv @ np.linalg.solve(P_pred + Pm, dxv) > self.cons3:
                                raise GeometryError("point pose inconsistent with dead reckoning")
                            xr, Pr = covariance_intersection([x_pred, xm], [P_pred, Pm], angles=(2,))
                        xa, Pa, reason = xr, Pr, ""
                    except GeometryError as e:
                        if reason == "":
                            self.counts["refine_failed"] += 1
                            note = f"refine failed (line pose kept): {e}"
                        else:
                            reason = reason + f"; refine failed: {e}"
            if reason == "":
                x, P, source = xa, Pa, "map"
                # final association at the fused pose for the map update
                pairs, gated, amb, dup = self._associate(L, x, P, vis)
        if source == "dr":
            self.counts["dead_reckoning"] += 1
            key = ("no_lines" if reason == "no lines extracted" else "too_few_matches" if "matched" in reason
                   else "parallel" if "parallel" in reason else "inconsistent" if "inconsistent" in reason
                   else "pose_failed")
            if key != "no_lines":
                self.counts[key] += 1
        elif source == "map":
            self.counts["fused"] += 1
        self.counts["gated"] += gated
        self.counts["ambiguous"] += amb
        self.counts["matched"] += len(pairs)
        self.x, self.P = x, (P + P.T) / 2
        n_new = self._update_map(L, pairs, dup, gated, amb, first)
        return StepResult(k, float(time), x.copy(), self.P.copy(), len(L), len(vis), len(pairs), gated, amb,
                          n_new, source, reason, note, len(self.map))

    def _update_map(self, L: LineSet, pairs, dup, gated, amb, first) -> int:
        """Seed section 7: merge matched lines (eq. 15), add the new ones, merge collinear, prune."""
        p, M, k = self.p, self.map, self.k
        if len(L):
            rg, tg, Jx, Jl = to_global(L.rho, L.theta, self.x)
            Cg = Jx @ self.P @ Jx.transpose(0, 2, 1) + Jl @ L.cov @ Jl.transpose(0, 2, 1)
            eg = points_to_global(L.ends, self.x)
            matched = {i: j for i, j, _ in pairs}
            matched.update({i: j for i, j in dup})
            # a local line within the gate of a map line but ambiguous is neither merged nor added
            blocked = set()
            if amb and not first:
                vis = self._visible(self.x)
                if len(vis):
                    rl, tl, Jx2, Jm2 = to_local(M.rho[vis], M.theta[vis], self.x)
                    for i in range(len(L)):
                        if i in matched:
                            continue
                        S = Jm2 @ M.cov[vis] @ Jm2.transpose(0, 2, 1) + L.cov[i] + Jx2 @ self.P @ Jx2.transpose(0, 2, 1)
                        nu = np.column_stack([L.rho[i] - rl, wrap_angle(L.theta[i] - tl)])
                        d2 = np.einsum("ni,nij,nj->n", nu, np.linalg.inv(S), nu)
                        if (d2 <= self.gate2).any():
                            blocked.add(i)
            new = 0
            for i in range(len(L)):
                if i in matched:
                    M.merge(matched[i], rg[i], tg[i], Cg[i], eg[i], k)
                elif i not in blocked:
                    t = extent(rg[i], tg[i], eg[i])
                    M.add(rg[i], tg[i], Cg[i], t[0], t[1], k)
                    new += 1
            self.counts["added"] += new
        else:
            new = 0
        if p.merge_every and k % p.merge_every == 0 and len(M):
            self.counts["merged_collinear"] += M.merge_collinear(k, p.merge_gate, p.merge_gap, p.merge_every)
        if p.prune_after and len(M):
            stale = (M.count == 1) & (M.last < k - p.prune_after)
            if stale.any():
                self.counts["pruned"] += int(stale.sum())
                M.remove(~stale)
        return new


def _offset_lines(L: LineSet, off) -> LineSet:
    """Lines from the laser frame to the robot frame (laser at ``off`` = (x, y, yaw) in the robot frame)."""
    rg, tg, _, Jl = to_global(L.rho, L.theta, off)
    cov = Jl @ L.cov @ Jl.transpose(0, 2, 1)
    flip = rg < 0
    rg = np.where(flip, -rg, rg)
    tg = np.where(flip, wrap_angle(tg + math.pi), tg)
    cov[flip, 0, 1] *= -1
    cov[flip, 1, 0] *= -1
    return LineSet(rg, tg, cov, points_to_global(L.ends, off), L.n_points, L.rms)


def run_slam(scans, params: SlamParams | None = None, progress=None):
    """Run the loop over an iterable of :class:`fidtrack.vision.io.scans.Scan`; returns ``(slam, [StepResult])``.
    ``progress`` is called once per scan (the app passes a progress bar's update)."""
    s = LineSlam(params)
    out = []
    for sc in scans:
        out.append(s.step(sc.ranges, sc.angles, sc.odom, sc.time, sc.laser_offset))
        if progress is not None:
            progress(1)
    return s, out
