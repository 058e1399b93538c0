"""Global consistency: loop closures by scan-to-scan matching and a pose-graph optimisation, then the
line map rebuilt at the optimised poses (a back-end after the seed's incremental loop; ``--backend graph``).

* Edges between consecutive scans: the front-end's relative pose ``z_k = x_{k-1}^-1 (+) x_k`` with
  covariance ``diag(s_t^2, s_t^2, s_r^2)``, ``s_t = 0.01 + 0.02 d`` (m), ``s_r = 0.005 + 0.01 |dyaw|`` (rad).
* Sequential edges re-measured by scan-to-scan ICP where it succeeds (``sequential``, see
  :func:`close_loops`), beside odometry edges with the prediction's covariance.
* Loop closures: for scans j and i < j - ``min_gap`` whose optimised poses lie within ``radius`` and
  ``max_dyaw``, the points of j are matched against the lines of i (and its two neighbours, composed with the
  current relative poses) by the point-to-line Gauss-Newton of :meth:`fidtrack.vision.slam.slam.LineSlam._points_pose`
  from the current relative pose. Accepted when at least ``min_inlier`` of j's points lie within 5 cm of
  i's lines and the result constrains all three directions; covariance ``diag(0.03^2, 0.03^2, 0.01^2)``.
* Optimisation: Gauss-Newton on ``sum r^T Sigma^-1 r`` over all poses (the first fixed), with
  ``r = z^-1 (+) (x_a^-1 (+) x_b)`` (angle wrapped), sparse normal equations, Cauchy weights on the
  sequential and loop edges (scale 3 sd) so that a wrong closure cannot bend the whole graph; then rounds repeat with
  the new poses (closures that were out of reach come in).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.linalg import spsolve

from fidtrack.vision.errors import GeometryError
from fidtrack.vision.geometry.transforms import wrap_angle

from . import se2
from .icp import icp, normals
from .linemap import LineMap, points_to_global, to_global
from .lines import LineParams, extract_lines


def _residuals_and_jacobians(x, A, B, Z):
    """Residuals ``r = z^-1 (+) (x_a^-1 (+) x_b)`` (E, 3) and their analytic Jacobians (E, 3, 3) w.r.t.
    x_a and x_b: with ``d = R(phi_a)^T (p_b - p_a)``, ``r_xy = R(phi_z)^T (d - z_xy)``,
    ``r_phi = phi_b - phi_a - phi_z``."""
    xa, xb = x[A], x[B]
    ca, sa = np.cos(xa[:, 2]), np.sin(xa[:, 2])
    cz, sz = np.cos(Z[:, 2]), np.sin(Z[:, 2])
    dp = xb[:, :2] - xa[:, :2]
    d = np.column_stack([ca * dp[:, 0] + sa * dp[:, 1], -sa * dp[:, 0] + ca * dp[:, 1]])
    v = d - Z[:, :2]
    r = np.column_stack([cz * v[:, 0] + sz * v[:, 1], -sz * v[:, 0] + cz * v[:, 1],
                         wrap_angle(xb[:, 2] - xa[:, 2] - Z[:, 2])])
    Rz = np.stack([np.stack([cz, sz], -1), np.stack([-sz, cz], -1)], 1)            # R(phi_z)^T, (E, 2, 2)
    Ra = np.stack([np.stack([ca, sa], -1), np.stack([-sa, ca], -1)], 1)            # R(phi_a)^T
    dRa = np.stack([np.stack([-sa, ca], -1), np.stack([-ca, -sa], -1)], 1)         # d R(phi_a)^T / d phi_a
    RzRa = Rz @ Ra
    E = len(A)
    Ja, Jb = np.zeros((E, 3, 3)), np.zeros((E, 3, 3))
    Ja[:, :2, :2] = -RzRa
    Ja[:, :2, 2] = np.einsum("eij,ejk,ek->ei", Rz, dRa, dp)
    Ja[:, 2, 2] = -1.0
    Jb[:, :2, :2] = RzRa
    Jb[:, 2, 2] = 1.0
    return r, Ja, Jb


def optimise(poses, edges, iterations: int = 15, robust=None, return_hessian: bool = False):
    """Gauss-Newton over (N, 3) poses with edges ``(a, b, z (3,), info (3, 3))``; pose 0 fixed. Edges whose
    index is in the boolean array ``robust`` get Cauchy weights (scale 3 sd). Returns the (N, 3) poses, and
    with ``return_hessian`` also the sparse (3N - 3, 3N - 3) information matrix of poses 1.. at the last
    linearisation (its inverse: their covariance)."""
    x = np.array(poses, float)
    N = len(x)
    A = np.array([e[0] for e in edges])
    B = np.array([e[1] for e in edges])
    Z = np.array([e[2] for e in edges], float)
    I = np.array([e[3] for e in edges], float)
    rob = np.zeros(len(edges), bool) if robust is None else np.asarray(robust, bool)
    base = np.arange(3)
    for _ in range(iterations):
        r, Ja, Jb = _residuals_and_jacobians(x, A, B, Z)
        m2 = np.einsum("ei,eij,ej->e", r, I, r)
        w = np.where(rob, 1.0 / (1.0 + m2 / 9.0), 1.0)
        W = I * w[:, None, None]
        g = np.zeros(3 * N)
        rows, cols, vals = [], [], []
        for P, JP in ((A, Ja), (B, Jb)):
            np.add.at(g, (3 * P[:, None] + base).ravel(), np.einsum("eji,ejk,ek->ei", JP, W, r).ravel())
            for Q, JQ in ((A, Ja), (B, Jb)):
                blk = np.einsum("eji,ejk,ekl->eil", JP, W, JQ)
                rows.append(np.repeat(3 * P[:, None] + base, 3, axis=1).ravel())
                cols.append(np.tile(3 * Q[:, None] + base, (1, 3)).ravel())
                vals.append(blk.reshape(len(A), 9).ravel())
        H = coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                       shape=(3 * N, 3 * N)).tocsc()[3:, 3:]
        dx = spsolve(H, -g[3:])
        x[1:] += dx.reshape(-1, 3)
        x[:, 2] = wrap_angle(x[:, 2])
        if np.abs(dx).max() < 1e-7:
            break
    return (x, H) if return_hessian else x


def _points(scan, stride: int = 2) -> np.ndarray:
    """(K, 2) points of a scan's valid beams (every ``stride``-th) in the robot frame (m)."""
    ok = np.isfinite(scan.ranges)
    r, a = scan.ranges[ok][::stride], scan.angles[ok][::stride]
    pts = np.column_stack([r * np.cos(a), r * np.sin(a)])
    return points_to_global(pts, scan.laser_offset) if np.any(scan.laser_offset) else pts


def _scan_lines_and_points(scans, params: LineParams, stride: int = 2):
    return [extract_lines(s.ranges, s.angles, params) for s in scans], [_points(s, stride) for s in scans]


def _local_map(Ls, poses, i, cov_floor, scans_=None):
    """A LineMap in scan i's frame from the lines of the scans ``scans_`` (default i-1, i, i+1) placed with
    the relative poses of ``poses``."""
    M = LineMap(cov_floor)
    for k in (i - 1, i, i + 1) if scans_ is None else scans_:
        if k < 0 or k >= len(Ls) or len(Ls[k]) == 0:
            continue
        rel = se2.between(poses[i], poses[k])
        rg, tg, _, Jl = to_global(Ls[k].rho, Ls[k].theta, rel)
        eg = points_to_global(Ls[k].ends, rel)
        for q in range(len(rg)):
            C = Jl[q] @ Ls[k].cov[q] @ Jl[q].T
            t = -math.sin(tg[q]) * eg[q, :, 0] + math.cos(tg[q]) * eg[q, :, 1]
            M.add(rg[q], tg[q], C, t[0], t[1], 0)
    return M


def _inlier_fraction(M, pts, z, tol: float = 0.05) -> float:
    """Fraction of the points (K, 2) at pose ``z`` (in M's frame) within ``tol`` (m) of M's segments."""
    c, s = math.cos(z[2]), math.sin(z[2])
    q = pts @ np.array([[c, s], [-s, c]]) + z[:2]
    dist = np.full(len(q), np.inf)
    for e in M.ends():
        u = e[1] - e[0]
        t = np.clip(((q - e[0]) @ u) / float(u @ u), 0, 1)
        dist = np.minimum(dist, np.linalg.norm(e[0] + t[:, None] * u - q, axis=1))
    return float((dist < tol).mean())


def _match(helper, M, pts, guesses, min_inlier):
    """Point-to-line match of ``pts`` against M from each guess; the result with the most inliers, or None
    when none reaches ``min_inlier`` with all three directions constrained to 5 cm."""
    best = None
    helper.map = M
    for g in guesses:
        try:
            z, Pz, _ = helper._points_pose(pts, g, np.diag([0.3**2, 0.3**2, math.radians(10) ** 2]))
        except GeometryError:
            continue
        frac = _inlier_fraction(M, pts, z)
        if frac >= min_inlier and np.linalg.eigvalsh(np.linalg.inv(Pz)).min() > 1 / 0.05**2 and \
                (best is None or frac > best[1]):
            best = (z, frac)
    return best


def close_loops(scans, poses, slam, rounds: int = 3, radius: float = 2.0, max_dyaw: float = math.radians(60),
                min_gap: int = 20, min_inlier: float = 0.6, per_scan: int = 2, sequential: bool = True,
                seq_inlier: float = 0.6, seq_floor=(0.01, 0.005), log=None):
    """Loop closures and pose-graph optimisation over the front-end ``poses`` (N, 3); returns
    ``(optimised poses, info dict)`` with the number of closures tried and accepted per round.

    With ``sequential`` each consecutive step is re-measured by scan-to-scan point-to-line ICP
    (:func:`fidtrack.vision.slam.icp.icp`: the points of scan k onto the points of scan k-1), from the odometry
    increment and from the front-end's step, the result with more inliers kept when at least ``seq_inlier``
    of its points lie within 5 cm of the previous scan's local lines (default 0.6: the loop closures' own
    acceptance fraction, one rule for both) and it constrains all three directions. An accepted match replaces the
    front-end's edge for that step (``sequential_matched``), with the ICP covariance plus the floor
    ``seq_floor`` = (m, rad) (the constant terms of the front-end edge's sd; the Hessian covariance of ICP
    alone is overconfident, Censi 2007); ``sequential_replaced`` counts the steps where the two differ by
    more than chi2_3(0.999) under both covariances, i.e. where the front-end's step was a wrong line
    association. Why: the front-end's step is a fused pose that carries the map's errors (a wrong match
    turns a scan by 10-30 deg on the Intel log while the odometry is right within 4 deg), and with its
    residual zero at the start of the optimisation a robust kernel cannot flag it; a scan-to-scan match is
    an independent measurement of the same step.
    """
    from scipy.stats import chi2

    from .slam import LineSlam, odometry_increment_cov

    x = np.array(poses, float)
    N = len(x)
    Ls, Ps = _scan_lines_and_points(scans, slam.p.lines)
    helper = LineSlam(slam.p)
    odo = np.array([sc.odom for sc in scans])
    loop_info = np.diag([1 / 0.03**2, 1 / 0.03**2, 1 / 0.01**2])
    if sequential:
        Ps_full = [_points(sc, 1) for sc in scans]
        Ns = [normals(q) for q in Ps_full]
    bound = float(chi2.ppf(0.999, 3))
    seq, n_seq, n_repl, n_not = [], 0, 0, {"failed": 0, "refused": 0}
    for k in range(1, N):
        z = se2.between(x[k - 1], x[k])
        d = math.hypot(z[0], z[1])
        st, sr = 0.01 + 0.02 * d, 0.005 + 0.01 * abs(z[2])
        Iz = np.diag([1 / st**2, 1 / st**2, 1 / sr**2])
        if sequential:
            got, why = None, "failed"
            for g in (se2.between(odo[k - 1], odo[k]), z):
                try:
                    r = icp(Ps_full[k - 1], Ps[k], g, ref_normals=Ns[k - 1])
                except GeometryError:
                    continue
                why = "refused"
                if r.inliers >= seq_inlier and np.linalg.eigvalsh(r.cov).max() < 0.05**2 and \
                        (got is None or r.inliers > got.inliers):
                    got = r
            if got is None:
                n_not[why] += 1
            else:
                Cz = got.cov + np.diag([seq_floor[0] ** 2, seq_floor[0] ** 2, seq_floor[1] ** 2])
                e = se2.between(z, got.pose)
                n_seq += 1
                n_repl += int(e @ np.linalg.solve(np.linalg.inv(Iz) + Cz, e) > bound)
                z, Iz = got.pose, np.linalg.inv(Cz)
        seq.append((k - 1, k, z, Iz))
    # odometry edges beside the front-end's: when a front-end step was wrong (its Cauchy weight drops
    # under the loops' pull), the odometry increment carries that step
    for k in range(1, N):
        z = se2.between(odo[k - 1], odo[k])
        seq.append((k - 1, k, z, np.linalg.inv(odometry_increment_cov(z, slam.p))))
    # steps without an ICP edge, counted with the reason: ICP failed from both guesses (too few pairs, an
    # unconstrained direction) or its result did not pass the acceptance test
    info = {"rounds": [], "sequential_matched": n_seq, "sequential_replaced": n_repl,
            "sequential_icp_failed": n_not["failed"], "sequential_icp_refused": n_not["refused"]}
    loops, failed = {}, {}
    for rnd in range(rounds):
        tried = accepted = 0
        for j in range(min_gap, N):
            if len(Ps[j]) < 20:
                continue
            d = np.hypot(*(x[: j - min_gap, :2] - x[j, :2]).T)
            dy = np.abs(wrap_angle(x[: j - min_gap, 2] - x[j, 2]))
            cand = np.flatnonzero((d < radius) & (dy < max_dyaw))
            if len(cand) == 0:
                continue
            # one candidate per block of 20 scans (the nearest), at most per_scan
            blocks = {}
            for i in cand:
                b = i // 20
                if b not in blocks or d[i] < d[blocks[b]]:
                    blocks[b] = i
            for i in sorted(blocks.values(), key=lambda i: d[i])[:per_scan]:
                if (i, j) in loops:
                    continue
                z0 = se2.between(x[i], x[j])
                prev = failed.get((i, j))
                if prev is not None and math.hypot(*(prev[:2] - z0[:2])) < 0.3 and \
                        abs(wrap_angle(float(prev[2] - z0[2]))) < math.radians(5):
                    continue                       # tried from (nearly) the same guess already
                failed[(i, j)] = z0
                tried += 1
                M = _local_map(Ls, x, i, slam.p.map_cov_floor)
                if len(M) < 2:
                    continue
                got = _match(helper, M, Ps[j], (z0,), min_inlier)
                if got is not None:
                    loops[(i, j)] = got
                    failed.pop((i, j), None)
                    accepted += 1
        edges = seq + [(i, j, z, loop_info) for (i, j), (z, _) in loops.items()]
        robust = np.r_[np.ones(N - 1, bool), np.zeros(N - 1, bool), np.ones(len(loops), bool)]
        x = optimise(x, edges, robust=robust) if loops or n_seq else x
        info["rounds"].append({"tried": tried, "accepted": accepted, "loops": len(loops)})
        if log:
            log(f"round {rnd}: tried {tried}, accepted {accepted}, loops {len(loops)}")
        if accepted == 0:
            break
    info["loops"] = len(loops)
    return x, info


def rebuild_map(scans, poses, params):
    """The line map rebuilt with the poses fixed: each scan's lines matched (small pose uncertainty) and
    merged or added as in the loop's map update. Returns the :class:`fidtrack.vision.slam.slam.LineSlam` holding it."""
    from .slam import LineSlam

    s = LineSlam(params)
    P = np.diag([1e-4, 1e-4, 1e-5])
    for k, (sc, x) in enumerate(zip(scans, poses)):
        s.k = k
        L = extract_lines(sc.ranges, sc.angles, params.lines)
        vis = s._visible(x)
        pairs, gated, amb, dup = s._associate(L, x, P, vis) if len(s.map) else ([], len(L), 0, [])
        s.x, s.P = np.array(x, float), P
        s._update_map(L, pairs, dup, gated, amb, len(s.map) == 0)
    return s
