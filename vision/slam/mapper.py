"""Scan-to-map SLAM that does not trust the odometry's heading: a correlative front end, loop closures found
and verified by the same scan matcher, a robust pose graph, and the line map built over the optimised poses.

Per scan k (poses ``x = (x, y, phi)`` in W, the first scan's odometry frame; metres, radians):

1. **Prediction.** ``x- = x_{k-1} (+) u`` with the odometry increment ``u = odom_{k-1}^-1 (+) odom_k`` and its
   covariance ``Q(u) = diag(sxy^2, sxy^2, syaw^2)``, ``sxy = a0 + a1 d``, ``syaw = b0 + b1 d + b2 |dyaw|``
   (``d`` the step length; the defaults allow 5 deg per step and 10 % slip at 3 sd).
2. **Front end** (:mod:`fidtrack.vision.slam.scanmatch`): the scan's points against the likelihood field of the
   last ``submap_scans`` scans placed at their current poses; the correlative window is ``+- 3 sd`` of
   ``Q(u)``, clipped to ``[win_xy_min, win_xy_max]`` and ``[win_th_min, win_th_max]``, then ICP. Accepted
   when at least ``seq_min_inliers`` of the points lie within 5 cm of the submap's lines and every direction's
   sd is below ``max_sd``; the step ``z = x_{k-1}^-1 (+) x_k`` then enters the graph with the ICP covariance
   (rotated into x_{k-1}'s frame) inflated by ``cov_scale`` plus ``seq_floor``. A refused or failed match is
   counted with its reason and the scan keeps the prediction. The odometry step enters the graph beside it
   with ``Q(u)`` (what carries the graph where a match is wrong and the robust kernel drops it).
3. **Loop closures**, every ``loop_every`` scans: earlier scans i (at least ``loop_min_gap`` m of path before)
   whose current pose lies within the search radius ``r = min(r_max, r0 + c_xy s)`` of x_k, ``s`` the length
   of the shortest chain of measurements from i to k through the graph (consecutive steps by their length,
   an accepted closure ``loop_edge_weight`` m: the drift that can have grown between the two), the nearest per block of ``loop_block`` scans, at most
   ``loop_per_scan``. The submap is scans ``i +- loop_half`` at their current poses; the correlative window is
   ``r`` and ``min(th_max, th0 + c_th s)``. Verified (a rejection counted with its reason): the ICP converged
   (``icp failed``), the correlative score ``>= loop_min_score`` (``low score``), the inlier fraction
   ``>= loop_min_inliers`` (``few inliers``), every direction's sd ``<= max_sd`` (``unconstrained``), and the
   best pose farther than (0.5 m, 10 deg) scores below ``loop_ambiguity`` times the best (``ambiguous``),
   unless that second pose lies along the flat axis of the score surface (a corridor): the closure is then
   *partial*, its covariance widened along that axis (:func:`fidtrack.vision.slam.scanmatch.match`), and it
   constrains only the across-corridor position and the heading (``loop_partial``; off by default: on the
   synthetic corridors it let two wrong closures in, docs/slam.md).
   An accepted closure is a Cauchy-robust factor (covariance as in step 2 plus ``loop_floor``).
4. **Back end** (:mod:`fidtrack.vision.slam.backend`): iSAM2 after every scan, a final Levenberg-Marquardt and
   GTSAM's marginal covariances; or the package's Gauss-Newton.
5. **Line map** (:func:`fidtrack.vision.slam.graph.rebuild_map`): the seed's line extraction and
   information-form fusion (eq. 14-15) over the optimised poses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from fidtrack.vision.errors import GeometryError

from . import se2
from .backend import PoseGraph
from .linemap import points_to_global
from .scanmatch import build_grid, match


@dataclass
class MapperParams:
    """Parameters of :class:`ScanMapper` (metres, radians); see the module for each step. The defaults are
    the command's (``fidtrack slam``) and are the same for every log."""

    res: float = 0.05
    sigma: float = 0.05
    submap_scans: int = 10
    submap_range: float = 12.0
    point_stride: int = 1            # every n-th valid beam for the search and ICP
    max_points: int = 200            # at most this many points (evenly thinned) per scan
    search_points: int = 0           # of which the correlative search uses this many (0: all)
    odo_a0: float = 0.05
    odo_a1: float = 0.10
    odo_b0: float = math.radians(5.0)
    odo_b1: float = 0.05
    odo_b2: float = 0.10
    win_sd: float = 3.0
    win_xy_min: float = 0.25
    win_xy_max: float = 1.5
    win_th_min: float = math.radians(6.0)
    win_th_max: float = math.radians(25.0)
    seq_min_inliers: float = 0.15
    surface_beta: float = 40.0
    seq_max_sd: float = 1.0
    max_sd: float = 0.05
    cov_scale: float = 4.0
    seq_floor: tuple = (0.005, math.radians(0.2))
    loop_res: float = 0.10
    loop_every: int = 3
    loop_min_gap: float = 10.0
    loop_block: int = 20
    loop_per_scan: int = 1
    loop_half: int = 5
    loop_step_weight: float = 0.02
    loop_edge_weight: float = 1.0
    loop_r0: float = 0.5
    loop_c_xy: float = 0.03
    loop_r_max: float = 3.0
    loop_th0: float = math.radians(5.0)
    loop_c_th: float = math.radians(0.3)
    loop_th_max: float = math.radians(20.0)
    loop_min_score: float = 0.45
    loop_min_inliers: float = 0.6
    loop_ambiguity: float = 0.9
    loop_floor: tuple = (0.02, math.radians(0.5))
    loop_partial: bool = False       # accept corridor-ambiguous closures widened along the corridor (measured worse)
    optimizer: str = "gtsam"


def odometry_cov(u, p: MapperParams) -> np.ndarray:
    """(3, 3) ``Q(u)`` of step 1 for an increment ``u`` (3,)."""
    d = math.hypot(u[0], u[1])
    sxy = p.odo_a0 + p.odo_a1 * d
    syaw = p.odo_b0 + p.odo_b1 * d + p.odo_b2 * abs(u[2])
    return np.diag([sxy**2, sxy**2, syaw**2])


def scan_points(scan, stride: int = 1, max_points: int = 0) -> np.ndarray:
    """(K, 2) points of a scan's valid returns in the robot frame (m), every ``stride``-th, thinned evenly to
    at most ``max_points``."""
    ok = np.isfinite(scan.ranges)
    r, a = np.asarray(scan.ranges)[ok][::stride], np.asarray(scan.angles)[ok][::stride]
    if max_points and len(r) > max_points:
        keep = np.linspace(0, len(r) - 1, max_points).round().astype(int)
        r, a = r[keep], a[keep]
    pts = np.column_stack([r * np.cos(a), r * np.sin(a)])
    off = getattr(scan, "laser_offset", None)
    return points_to_global(pts, off) if off is not None and np.any(off) else pts


@dataclass
class Closure:
    """One loop-closure attempt: scans ``i`` (earlier) and ``j``; ``accepted``; ``reason`` of a rejection;
    ``z`` (3,) the measured pose of j in i's frame (or None), the correlative score, the second score, the
    inlier fraction, the search window (m, rad)."""

    i: int
    j: int
    accepted: bool
    reason: str
    z: list | None
    score: float
    second_score: float
    inliers: float
    window: tuple
    partial: bool = False
    cov: list | None = None

    def as_dict(self) -> dict:
        return {"i": self.i, "j": self.j, "accepted": self.accepted, "partial": self.partial,
                "reason": self.reason, "z": self.z, "cov": self.cov,
                "score": round(self.score, 4), "second_score": round(self.second_score, 4),
                "inliers": round(self.inliers, 4), "window_m": round(self.window[0], 3),
                "window_deg": round(math.degrees(self.window[1]), 2)}


@dataclass
class StepInfo:
    """What scan k did: ``source`` ``"match"`` / ``"odometry"`` / ``"init"``, the reason when the match was
    not used, the match's inlier fraction and correlative score, the window, the pose before optimisation."""

    k: int
    time: float
    source: str
    reason: str
    inliers: float
    score: float
    window: tuple
    pose: np.ndarray


@dataclass
class ScanMapper:
    """The loop over scans (see the module). ``counts`` holds every fallback and rejection."""

    params: MapperParams = field(default_factory=MapperParams)

    def __post_init__(self):
        self.graph = PoseGraph(self.params.optimizer)
        self.points: list[np.ndarray] = []
        self.path = [0.0]
        self.odom_prev = None
        self.steps: list[StepInfo] = []
        self.closures: list[Closure] = []
        self.counts = {"scans": 0, "matched": 0, "odometry_steps": 0, "match_failed": 0, "match_refused": 0,
                       "loop_candidates": 0, "loop_accepted": 0, "loop_partial": 0,
                       "loop_rejected": {"icp failed": 0, "low score": 0, "few inliers": 0, "unconstrained": 0,
                                         "ambiguous": 0, "no submap": 0}}

    # -- one scan -------------------------------------------------------------------------------------------
    def step(self, scan) -> StepInfo:
        p = self.params
        k = len(self.points)
        self.counts["scans"] += 1
        pts = scan_points(scan, p.point_stride, p.max_points)
        self.points.append(pts)
        odom = np.asarray(scan.odom, float)
        if k == 0:
            self.graph.add_pose(odom)
            self.graph.update()
            self.odom_prev = odom
            info = StepInfo(0, float(scan.time), "init", "", 1.0, 1.0, (0.0, 0.0), odom.copy())
            self.steps.append(info)
            return info
        u = se2.between(self.odom_prev, odom)
        self.odom_prev = odom
        self.path.append(self.path[-1] + math.hypot(u[0], u[1]))
        xprev = self.graph.x[k - 1]
        guess = se2.compose(xprev, u)
        Q = odometry_cov(u, p)
        wxy = float(np.clip(p.win_sd * math.sqrt(Q[0, 0]), p.win_xy_min, p.win_xy_max))
        wth = float(np.clip(p.win_sd * math.sqrt(Q[2, 2]), p.win_th_min, p.win_th_max))
        source, reason, inl, score, x0, factor = "odometry", "", 0.0, 0.0, guess, None
        try:
            grid = self._grid(range(max(0, k - p.submap_scans), k), guess, wxy)
            m = match(grid, pts, guess, wxy, wth, search_points=p.search_points, beta=p.surface_beta)
            inl, score = m.inliers, m.score
            sd = math.sqrt(max(np.linalg.eigvalsh(m.cov).max(), 0.0))
            if m.inliers < p.seq_min_inliers:
                reason = f"refused: {m.inliers:.2f} inliers (need {p.seq_min_inliers})"
            elif sd > p.seq_max_sd:
                reason = f"refused: sd {sd:.3f} m in its weakest direction (max {p.seq_max_sd})"
            else:
                source, x0 = "match", m.pose
                factor = self._relative(xprev, m.pose, m.cov, p.seq_floor)
        except GeometryError as e:
            reason = f"failed: {e}"
        if source == "match":
            self.counts["matched"] += 1
        else:
            self.counts["odometry_steps"] += 1
            self.counts["match_refused" if reason.startswith("refused") else "match_failed"] += 1
        self.graph.add_pose(x0)
        if factor is not None:
            self.graph.add_between(k - 1, k, factor[0], factor[1], robust=True)
        self.graph.add_between(k - 1, k, u, Q, robust=False)
        if p.loop_every and k % p.loop_every == 0:
            self._close_loops(k)
        self.graph.update()
        info = StepInfo(k, float(scan.time), source, reason, inl, score, (wxy, wth), self.graph.x[k].copy())
        self.steps.append(info)
        return info

    def _relative(self, xa, pose_b, cov_b, floor):
        """The pose ``pose_b`` (in W, covariance ``cov_b`` there, the reference held fixed) as a relative pose
        in ``xa``'s frame, its covariance inflated (``cov_scale``) and floored."""
        p = self.params
        z = se2.between(xa, pose_b)
        c, s = math.cos(xa[2]), math.sin(xa[2])
        R = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
        C = p.cov_scale * (R @ cov_b @ R.T) + np.diag([floor[0] ** 2, floor[0] ** 2, floor[1] ** 2])
        return z, (C + C.T) / 2

    def _grid(self, idx, centre, win_xy: float, res: float | None = None):
        """The likelihood field of scans ``idx`` at their current poses (points within ``submap_range`` of
        ``centre``, one per ``res`` cell: their mean); GeometryError when fewer than 20 points."""
        p, x = self.params, self.graph.x
        res = p.res if res is None else res
        P = [points_to_global(self.points[i], x[i]) for i in idx]
        q = np.concatenate(P) if P else np.zeros((0, 2))
        q = q[np.hypot(*(q - centre[:2]).T) < p.submap_range]
        if len(q) < 20:
            raise GeometryError(f"{len(q)} submap points (need 20)")
        cell = np.round(q / p.res).astype(np.int64)
        _, inv, cnt = np.unique(cell[:, 0] * 1_000_003 + cell[:, 1], return_inverse=True, return_counts=True)
        q = np.column_stack([np.bincount(inv, q[:, 0]), np.bincount(inv, q[:, 1])]) / cnt[:, None]
        return build_grid(q, res, p.sigma * res / p.res, margin=win_xy + 0.5)

    # -- loop closing ---------------------------------------------------------------------------------------
    def _close_loops(self, j: int) -> None:
        p = self.params
        x = self.graph.x
        path = np.asarray(self.path)
        early = np.flatnonzero(path <= path[j] - p.loop_min_gap)
        if len(early) == 0 or len(self.points[j]) < 20:
            return
        s = self._graph_distance(j)[early]
        r = np.minimum(p.loop_r_max, p.loop_r0 + p.loop_c_xy * s)
        th = np.minimum(p.loop_th_max, p.loop_th0 + p.loop_c_th * s)
        d = np.hypot(*(x[early, :2] - x[j, :2]).T)
        near = d < r
        if not near.any():
            return
        blocks = {}
        for a in np.flatnonzero(near):
            i = int(early[a])
            b = i // p.loop_block
            if b not in blocks or d[a] < blocks[b][1]:
                blocks[b] = (a, d[a])
        for a, _ in sorted(blocks.values(), key=lambda t: t[1])[:p.loop_per_scan]:
            self._try_closure(int(early[a]), j, float(r[a]), float(th[a]))

    def _graph_distance(self, j: int) -> np.ndarray:
        """(j + 1,) the shortest path (m) from scan j to every scan through the graph: consecutive steps weigh
        their odometry length plus ``loop_step_weight``, accepted closures ``loop_edge_weight`` (the drift
        that can have grown between two scans is that of the shortest chain of measurements between them)."""
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import dijkstra

        p = self.params
        n = j + 1
        steps = np.diff(np.asarray(self.path[:n])) + p.loop_step_weight
        a = list(range(n - 1))
        b = list(range(1, n))
        w = list(steps)
        for c in self.closures:
            if c.accepted and c.j < n:
                a.append(c.i), b.append(c.j), w.append(p.loop_edge_weight)
        G = coo_matrix((w, (a, b)), shape=(n, n)).tocsr()
        return dijkstra(G, directed=False, indices=j)

    def _try_closure(self, i: int, j: int, win_xy: float, win_th: float) -> None:
        p = self.params
        x = self.graph.x
        self.counts["loop_candidates"] += 1
        lo, hi = max(0, i - p.loop_half), min(len(self.points), i + p.loop_half + 1, j - 1)
        reason, z, score, second, inl, cov, partial = "", None, 0.0, 0.0, 0.0, None, False
        try:
            grid = self._grid(range(lo, hi), x[j], win_xy, p.loop_res)
        except GeometryError:
            reason = "no submap"
        if not reason:
            try:
                m = match(grid, self.points[j], x[j], win_xy, win_th, exclude=(0.5, math.radians(10)),
                          search_points=p.search_points, beta=p.surface_beta if p.loop_partial else 0.0)
                score, second, inl = m.score, m.second_score, m.inliers
                sd = math.sqrt(max(np.linalg.eigvalsh(m.icp.cov).max(), 0.0))
                if m.score < p.loop_min_score:
                    reason = "low score"
                elif m.inliers < p.loop_min_inliers:
                    reason = "few inliers"
                elif sd > p.max_sd:
                    reason = "unconstrained"
                elif m.second_score > p.loop_ambiguity * m.score and not (p.loop_partial and _along_flat_axis(m)):
                    reason = "ambiguous"
                else:
                    partial = m.second_score > p.loop_ambiguity * m.score
                    zz, C = self._relative(x[i], m.pose, m.cov, p.loop_floor)
                    z, cov = zz, C
                    self.graph.add_between(i, j, zz, C, robust=True, loop=True)
            except GeometryError:
                reason = "icp failed"
        if reason:
            self.counts["loop_rejected"][reason] += 1
        else:
            self.counts["loop_accepted"] += 1
            self.counts["loop_partial"] += int(partial)
        self.closures.append(Closure(i, j, not reason, reason, None if z is None else [float(v) for v in z],
                                     score, second, inl, (win_xy, win_th), partial,
                                     None if cov is None else cov.round(12).tolist()))

    # -- the end --------------------------------------------------------------------------------------------
    def finish(self):
        """``(poses (N, 3), marginal covariances (N, 3, 3), relative covariances (N - 1, 3, 3))``."""
        return self.graph.finish()


def _along_flat_axis(m, max_dth: float = math.radians(1.0), min_cos: float = 0.9) -> bool:
    """Whether a match's second peak lies along the flat axis of its score surface (same rotation within
    ``max_dth``, displacement within ``acos(min_cos)`` of the axis along which the covariance was widened):
    a corridor's ambiguity, which the widened covariance already carries (a partial closure)."""
    if m.second is None or m.surface is None or np.allclose(m.cov, m.icp.cov):
        return False
    d = m.second[:2] - m.search[:2]
    if abs(m.second[2] - m.search[2]) > max_dth or not np.hypot(*d) > 0:
        return False
    w, V = np.linalg.eigh(m.surface[:2, :2])
    return abs(float(V[:, 1] @ d)) / float(np.hypot(*d)) >= min_cos


def run_mapper(scans, params: MapperParams | None = None, progress=None):
    """Run :class:`ScanMapper` over an iterable of :class:`fidtrack.vision.io.scans.Scan`; returns the mapper
    (its ``steps``, ``closures``, ``counts``) and ``finish()``'s result. ``progress`` is called once per
    scan."""
    m = ScanMapper(params or MapperParams())
    for sc in scans:
        m.step(sc)
        if progress is not None:
            progress(1)
    return m, m.finish()
