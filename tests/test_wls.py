"""WLS planar pose (Borges & Aldon 2002): worked example, exactness, global optimality, robustness, errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import least_squares

from fidtrack.vision.errors import GeometryError
from fidtrack.vision.estimation2d.wls import cost, features, wls_pose

S3 = math.sqrt(3)


def _R(phi):
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[c, s], [-s, c]])


def _to_local(points, lines, t, phi):
    """Exact local features: p' = R (p - t); a line (rho, theta) moves to (rho - n.t, theta - phi)."""
    pl = (np.asarray(points, float).reshape(-1, 2) - t) @ _R(phi).T
    ll = []
    for rho, th in np.asarray(lines, float).reshape(-1, 2):
        r2 = rho - (math.cos(th) * t[0] + math.sin(th) * t[1])
        th2 = th - phi
        if r2 < 0:
            r2, th2 = -r2, th2 + math.pi
        ll.append((r2, math.remainder(th2, 2 * math.pi)))
    return pl, np.array(ll).reshape(-1, 2)


def test_section_viii_two_lines_and_one_point():
    """The seed's worked example, its unified vectors exactly as printed: t = (2 m, 3 m), phi = 2 pi / 3."""
    F = features(points_global=[(1, 4)], points_local=[((S3 + 1) / 2, (S3 - 1) / 2)],
                 lines_global=[(4, math.pi / 2), (4, 0.0)],
                 lines_local=[(1.0, math.atan2(-0.5, S3 / 2)), (2.0, math.atan2(-S3, -1))])
    np.testing.assert_allclose(F.f_local[1:], [[S3 / 2, -0.5], [-1, -S3]], atol=1e-15)  # f'_1, f'_2 as printed
    r = wls_pose(F)
    np.testing.assert_allclose(r.t, [2.0, 3.0], atol=1e-12)
    assert r.phi == pytest.approx(2 * math.pi / 3, abs=1e-12)
    assert r.cost < 1e-20 and len(r.minima) == 1 and not r.ambiguous


def test_section_viii_with_the_intersection_point_has_two_minima():
    """Lines plus their intersection (4, 4): minima at -pi/3 and 2 pi/3 (the seed); a prediction picks."""
    t, phi = np.array([2.0, 3.0]), 2 * math.pi / 3
    lines = [(4, math.pi / 2), (4, 0.0)]
    pl, ll = _to_local([(4, 4)], lines, t, phi)
    F = features([(4, 4)], pl, lines, ll)
    r = wls_pose(F)
    phis = sorted(m[0] for m in r.minima)
    np.testing.assert_allclose(phis, [-math.pi / 3, 2 * math.pi / 3], atol=1e-9)
    assert r.ambiguous
    for pred, want in ((2.0, 2 * math.pi / 3), (-1.0, -math.pi / 3)):
        rp = wls_pose(F, phi_pred=pred)
        assert rp.phi == pytest.approx(want, abs=1e-9) and not rp.ambiguous


def _random_problem(rng, n_pts, n_lines, noise=0.0):
    t = rng.uniform(-5, 5, 2)
    phi = rng.uniform(-math.pi, math.pi)
    pts = rng.uniform(-10, 10, (n_pts, 2))
    while True:  # lines well away from both origins (a unified vector needs rho > 0, noise included)
        lines = np.column_stack([rng.uniform(1, 10, n_lines), rng.uniform(-math.pi, math.pi, n_lines)])
        pl, ll = _to_local(pts, lines, t, phi)
        if not n_lines or ll[:, 0].min() > 0.5:
            break
    pl = pl + rng.normal(0, noise, pl.shape)
    if n_lines:
        ll = ll + rng.normal(0, [noise, noise / 5], ll.shape)
    return features(pts, pl, lines, ll, point_weights=rng.uniform(0.5, 2, n_pts),
                    line_weights=rng.uniform(0.5, 2, n_lines)), t, phi


@pytest.mark.parametrize("n_pts,n_lines", [(2, 0), (1, 1), (0, 3), (3, 2), (10, 10)])
def test_noise_free_random_transforms_are_exact(rng, n_pts, n_lines):
    for _ in range(50):
        F, t, phi = _random_problem(rng, n_pts, n_lines)
        r = wls_pose(F)
        if n_pts == 0 and r.ambiguous:  # three lines in general position are exact; the tie is the reflex
            continue
        assert abs(math.remainder(r.phi - phi, 2 * math.pi)) < 1e-9
        np.testing.assert_allclose(r.t, t, atol=1e-9)


@pytest.mark.parametrize("phi", [math.pi, -math.pi + 1e-3, 3.0, -3.0])
def test_rotation_is_wrapped_to_the_package_convention(phi):
    """Results lie in (-pi, pi], turns near +-pi included."""
    pts = [(1.0, 2.0), (-3.0, 0.5), (2.0, -1.0)]
    t = np.array([0.3, -0.2])
    pl, _ = _to_local(pts, [], t, phi)
    r = wls_pose(features(pts, pl))
    assert -math.pi < r.phi <= math.pi
    assert abs(math.remainder(r.phi - phi, 2 * math.pi)) < 1e-9


def _brute_force(F):
    """Independent global minimum: J on a dense phi grid (t by linear least squares per phi, with rotation
    matrices), then Levenberg-Marquardt on the residuals from the best grid point."""
    E = np.broadcast_to(np.eye(2), (len(F), 2, 2)).copy()
    n = F.f_global[F.is_line] / np.linalg.norm(F.f_global[F.is_line], axis=1, keepdims=True)
    E[F.is_line] = n[:, :, None] * n[:, None, :]
    w = F.weights

    def J_of(phis):
        phis = np.atleast_1d(phis)
        c, s = np.cos(phis), np.sin(phis)
        RT = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # R(phi)^T, (K, 2, 2)
        back = np.einsum("kij,nj->kni", RT, F.f_local)                     # R^T f'
        A = np.einsum("n,nij->ij", w, E)
        rhs = np.einsum("n,nij,knj->ki", w, E, F.f_global - back)
        t = np.linalg.solve(A, rhs.T).T
        res = back - F.f_global + np.einsum("nij,kj->kni", E, t)
        return np.einsum("n,kni->k", w, res**2), t

    grid = np.linspace(-math.pi, math.pi, 7201)
    Jg, tg = J_of(grid)
    k = int(np.argmin(Jg))
    sw = np.sqrt(w)[:, None]

    def res(z):  # r_n = f'_n - R(phi) (f_n - E_n t), weighted; least squares keeps eps-level precision
        c, s = math.cos(z[2]), math.sin(z[2])
        R = np.array([[c, s], [-s, c]])
        return (sw * (F.f_local - (F.f_global - E @ z[:2]) @ R.T)).ravel()

    def jac(z):
        c, s = math.cos(z[2]), math.sin(z[2])
        R, dR = np.array([[c, s], [-s, c]]), np.array([[-s, c], [-c, -s]])
        d = F.f_global - E @ z[:2]
        Jt = np.einsum("ij,njk->nik", R, E)
        Jp = -(d @ dR.T)
        return (sw[:, :, None] * np.concatenate([Jt, Jp[:, :, None]], axis=2)).reshape(-1, 3)

    z = least_squares(res, np.r_[tg[k], grid[k]], jac=jac, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15).x
    for _ in range(3):  # MINPACK stops on its cost test near eps; Gauss-Newton on the residuals goes on
        z = z - np.linalg.lstsq(jac(z), res(z), rcond=None)[0]
    return math.remainder(float(z[2]), 2 * math.pi), float(res(z) @ res(z)), z[:2]


def test_noisy_wls_equals_brute_force_global_minimum_in_1000_trials(rng):
    worst_phi, worst_t, trials = 0.0, 0.0, 0
    for k in range(1000):
        F, _, _ = _random_problem(rng, int(rng.integers(0, 6)) + 1, int(rng.integers(1, 6)), noise=0.05)
        r = wls_pose(F)
        phi_b, J_b, t_b = _brute_force(F)
        assert r.cost <= J_b * (1 + 1e-9) + 1e-12  # never above the brute-force minimum
        if r.ambiguous:  # two minima within 1e-6 of each other: either is the global one (one point and one
            continue    # line fit exactly both ways: a line's unified vector has no sign)
        worst_phi = max(worst_phi, abs(math.remainder(r.phi - phi_b, 2 * math.pi)))
        worst_t = max(worst_t, float(np.abs(r.t - t_b).max()))
        trials += 1
    assert trials >= 990  # noisy problems tie (almost) never
    assert worst_phi < 1e-9 and worst_t < 1e-9


@pytest.mark.parametrize("window_refit,want", [(True, 0.95), (False, 0.80)])
def test_robust_wls_with_30_percent_gross_outliers(rng, window_refit, want):
    """14 good correspondences, then 6 gross outliers (2-6 m off) added to them: 30 % of 20. The robust
    estimate's translation error against the outlier-free estimate's on the same good features."""
    from fidtrack.vision.estimation2d.wls import Features

    good, ratios = 0, []
    for k in range(200):
        F, t, phi = _random_problem(rng, 20, 0, noise=0.02)
        inl = Features(F.f_global[:14], F.f_local[:14], F.is_line[:14], F.weights[:14])
        e_clean = np.linalg.norm(wls_pose(inl).t - t)
        F.f_local[14:] += rng.uniform(2, 6, (6, 2)) * rng.choice([-1, 1], (6, 2))
        rob = wls_pose(F, robust=True, window_refit=window_refit)
        assert rob.iterations <= 5
        assert np.all(rob.weights[14:] < 1e-6 * rob.weights[:14].max())  # the outliers are out
        e = np.linalg.norm(rob.t - t)
        ratios.append(e / e_clean)
        good += e <= 2 * e_clean
    assert good >= want * 200, np.percentile(ratios, [50, 90, 95])


def _mc_spread(rng, sig, with_cov, lines=False, trials=2000):
    pts = rng.uniform(-5, 5, (15, 2))
    lns = np.column_stack([rng.uniform(2, 6, 6), rng.uniform(-math.pi, math.pi, 6)]) if lines else np.zeros((0, 2))
    t, phi = np.array([1.0, -2.0]), 0.7
    clean_p, clean_l = _to_local(pts, lns, t, phi)
    Z, covs = [], []
    for _ in range(trials):
        F = features(pts, clean_p, lns, clean_l, point_cov=np.eye(2) * sig**2 if with_cov else None,
                     line_cov=np.eye(2) * sig**2 if with_cov else None)
        F.f_local = F.f_local + rng.normal(0, sig, F.f_local.shape)  # noise on the unified vectors
        if with_cov:
            F.cov_global = None  # only the local features are noisy
        r = wls_pose(F)
        Z.append(r.z)
        covs.append(r.covariance)
    Z = np.array(Z)
    err = Z - np.r_[t, phi]
    nees = [e @ np.linalg.solve(C, e) for e, C in zip(err, covs)]
    return np.diag(np.mean(covs, axis=0)) / np.diag(np.cov(Z.T)), float(np.mean(nees))


@pytest.mark.parametrize("with_cov,lines", [(True, False), (True, True), (False, False), (False, True)])
def test_covariance_matches_monte_carlo(rng, with_cov, lines):
    """Eq. 34-38 against the spread of 2000 estimates (an independent reference). The paper's sum of the
    residual term (eq. 35) and the feature terms (eq. 37) counts the same noise twice: that covariance was
    1.89x the spread (ratios 1.88-1.89 measured, NEES 1.6 for 3 dof). Now the residual term enters only
    without feature covariances. Measured after the fix (seed 1): variance ratios 0.98-1.07 and mean NEES 2.90-2.93
    (3 dof; the 95 % band of a 2000-trial mean is 2.85-3.15); without feature covariances NEES 3.58 against
    Hotelling's 3.52. The bands below are ~2x the measured deviation and exclude the old 1.9x."""
    ratio, nees = _mc_spread(rng, 0.05, with_cov, lines)
    assert np.all((ratio > 0.88) & (ratio < 1.12)), ratio
    # with the covariance estimated from nu = 2N - 3 residual components the NEES is Hotelling's:
    # mean 3 nu / (nu - 4) (3.52 for 15 points, 3.34 with 6 lines more), not 3
    nu = 2 * (15 + 6 * lines) - 3
    want = 3.0 if with_cov else 3 * nu / (nu - 4)
    assert abs(nees / want - 1) < 0.08, (nees, want)


def _covariance_reference(F, t, phi, w, E):
    """Eq. 34-38 in numpy, term by term (the compiled core sums the same terms in one loop)."""
    c, s = math.cos(phi), math.sin(phi)
    R, dR = np.array([[c, s], [-s, c]]), np.array([[-s, c], [-c, -s]])
    d = F.f_global - np.einsum("nij,j->ni", E, t)        # f - E t
    r = F.f_local - d @ R.T                               # eq. 20
    Jt = np.einsum("ij,njk->nik", R, E)                   # dr/dt = R E
    Jp = -(d @ dR.T)                                      # dr/dphi = -R'(f - E t)
    Jn = np.concatenate([Jt, Jp[:, :, None]], axis=2)     # (N, 2, 3)
    H = 2 * np.einsum("n,nai,naj->ij", w, Jn, Jn)
    # second-order terms: d(R E)/dphi = R' E, d(-R' d)/dphi = R d, d(-R' d)/dt = R' E
    cross = np.einsum("n,nai,na->i", w, np.einsum("ij,njk->nik", dR, E), r)
    H[:2, 2] += 2 * cross
    H[2, :2] += 2 * cross
    H[2, 2] += 2 * float(np.einsum("n,na,na->", w, d @ R.T, r))
    wsum = float(w.sum())
    Pr = np.einsum("n,na,nb->ab", w, r, r) / wsum         # eq. 38
    # the residual term only without feature covariances (it counts the same noise), dof-corrected
    Pr = Pr * (0.0 if (F.cov_local is not None or F.cov_global is not None) else 2 * len(F) / (2 * len(F) - 3))
    dg_dr = 2 * w[:, None, None] * np.transpose(Jn, (0, 2, 1))   # (N, 3, 2)
    L = np.einsum("nia,nja->ij", dg_dr @ Pr, dg_dr)       # eq. 35
    if F.cov_local is not None:                            # eq. 37: dg/df' = 2 w J^T
        L = L + np.einsum("nia,nja->ij", dg_dr @ F.cov_local, dg_dr)
    if F.cov_global is not None:                           # eq. 36: dg/df = 2 w (-J^T R + [0; 0; -(R'^T r)^T])
        dg_df = -np.einsum("nai,ab->nib", Jn, R)
        dg_df[:, 2, :] -= r @ dR
        dg_df *= 2 * w[:, None, None]
        L = L + np.einsum("nia,nja->ij", dg_df @ F.cov_global, dg_df)
    Hi = np.linalg.inv(H)
    C = Hi @ L @ Hi
    return (C + C.T) / 2


def _E_of(F):
    E = np.broadcast_to(np.eye(2), (len(F), 2, 2)).copy()
    n = F.f_global[F.is_line] / np.linalg.norm(F.f_global[F.is_line], axis=1, keepdims=True)
    E[F.is_line] = n[:, :, None] * n[:, None, :]
    return E


@pytest.mark.parametrize("which", ["none", "local", "global", "both"])
def test_compiled_covariance_matches_the_numpy_reference(rng, which):
    for _ in range(20):
        F, _, _ = _random_problem(rng, int(rng.integers(1, 8)), int(rng.integers(1, 8)), noise=0.05)
        n = len(F)
        covs = [None, None]
        for k, on in enumerate((which in ("global", "both"), which in ("local", "both"))):
            if on:
                L = rng.normal(0, 0.03, (n, 2, 2))
                covs[k] = L @ np.transpose(L, (0, 2, 1)) + np.eye(2) * 1e-4
        F.cov_global, F.cov_local = covs
        r = wls_pose(F)
        want = _covariance_reference(F, r.t, r.phi, F.weights, _E_of(F))
        np.testing.assert_allclose(r.covariance, want, rtol=1e-9, atol=1e-14 * np.abs(want).max())


def test_stationary_angles_match_the_companion_matrix_roots(rng):
    """The compiled root finder against numpy's eigenvalue roots of the same quartic, polished alike."""
    from fidtrack.vision.estimation2d.wls import stationary_angles

    def dJ(phi, Q, p):
        c, s = math.cos(phi), math.sin(phi)
        return Q[0, 1] * (c * c - s * s) + (Q[1, 1] - Q[0, 0]) * s * c + p[0] * s - p[1] * c

    for _ in range(2000):
        B = rng.normal(size=(2, 2))
        Q, p = B @ B.T * rng.uniform(0.1, 10), rng.normal(size=2) * 10 ** rng.uniform(-3, 1)
        A, Bq, C, D = Q[0, 1], (Q[1, 1] - Q[0, 0]) / 2, -p[1], p[0]
        roots = np.roots([A - 1j * Bq, C - 1j * D, 0, C + 1j * D, A + 1j * Bq])
        on_circle = sorted(math.atan2(z.imag, z.real) for z in roots if abs(abs(z) - 1) < 1e-6)
        got = stationary_angles(Q, p)
        assert all(abs(dJ(phi, Q, p)) <= 1e-9 * (np.abs(Q).max() + np.abs(p).max()) for phi in got)
        for phi in on_circle:  # every real root numpy finds is among ours
            assert min(abs(math.remainder(phi - g, 2 * math.pi)) for g in got) < 1e-6


@pytest.mark.parametrize("kw,match", [
    (dict(points_global=[(1, 1)], points_local=[(0, 0)]), "constraints"),
    (dict(lines_global=[(1, 0.0), (2, 0.0), (3, math.pi)], lines_local=[(1, 0.3), (2, 0.3), (3, 0.3 + math.pi)]),
     "translation is undetermined"),
    (dict(points_global=[(0, 0), (0, 0)], points_local=[(1, 1), (1, 1)]), "rotation is undetermined"),
    (dict(points_global=[(np.nan, 0), (1, 1)], points_local=[(0, 0), (1, 1)]), "NaN"),
    (dict(points_global=[(1, 0), (1, 1)], points_local=[(0, 0)]), "pair up"),
    (dict(lines_global=[(0.0, 0.1), (1, 1), (2, 2)], lines_local=[(1, 0), (1, 1), (2, 2)]), "through the origin"),
])
def test_degenerate_input_raises_geometry_error(kw, match):
    with pytest.raises(GeometryError, match=match):
        wls_pose(features(**kw))


@pytest.mark.parametrize("cov", [np.full((3, 2, 2), np.nan), np.zeros((2, 2, 2)), np.zeros((3, 2))])
def test_bad_feature_covariances_raise_geometry_error(cov):
    F = features([(1, 2), (3, -1), (0, 4)], [(0.5, 0.1), (2.0, -2.0), (1, 1)])
    F.cov_local = cov
    with pytest.raises(GeometryError, match="cov_local must be finite"):
        wls_pose(F)


def test_cost_matches_the_definition():
    F = features([(1, 2), (3, -1)], [(0.5, 0.1), (2.0, -2.0)], [(2, 0.3)], [(1.5, -0.2)])
    t, phi = np.array([0.2, -0.4]), 0.3
    R = _R(phi)
    want = 0.0
    for fg, fl, line in zip(F.f_global, F.f_local, F.is_line):
        E = np.outer(fg, fg) / (fg @ fg) if line else np.eye(2)
        want += np.sum((fl - R @ (fg - E @ t)) ** 2)
    assert cost(F, t, phi) == pytest.approx(want, rel=1e-12)


# ---- the structure's third planar solver ------------------------------------------------------------------

def _observation(spec, cam, faces, x=1.2, y=0.1, yaw=0.3, noise=0.0, rng=None):
    from fidtrack.vision.detect.detector import FaceDetection
    from fidtrack.vision.detect.grouping import RobotObservation
    from fidtrack.vision.geometry.transforms import apply_T, inv_T, planar_T

    T_C_B1 = inv_T(cam.T_B_C) @ planar_T(x, y, yaw)
    dets = []
    for f in faces:
        uv = cam.project(apply_T(T_C_B1, spec.code_corners(f)))
        if noise:
            uv = uv + rng.normal(0, noise, uv.shape)
        dets.append(FaceDetection(spec.marker_id(0, f), uv, 1.0, "confidence", None, "test", 0, f))
    return RobotObservation(0, spec, dets)


@pytest.mark.parametrize("faces,yaw", [((2,), 0.0), ((1, 2), 0.4), ((1, 2, 3), 0.2), ((2, 3), -0.5)])
def test_structure_wls_solver_is_exact_on_noise_free_corners(spec, faces, yaw):
    from fidtrack.vision.camera.model import CameraModel
    from fidtrack.vision.pose.robot import solve_robot

    cam = CameraModel.default()
    rp = solve_robot(_observation(spec, cam, faces, yaw=yaw), cam, "wls")
    np.testing.assert_allclose(rp.planar, [math.hypot(1.2, 0.1), math.atan2(0.1, 1.2), yaw], atol=1e-6)
    assert rp.pose.solver == "wls" and np.all(np.isfinite(rp.planar_cov))
    assert rp.pose.rms_px < 1e-6


def test_structure_wls_switches_are_parameters(spec, rng):
    """The WLS solver's switches (WLSOptions) and the corner model's ``correlated`` are keywords of solve_robot:
    the defaults give the same answer as no options; every variant stays exact on noise-free corners; on noisy
    corners linearising at the face poses instead of the solution changes the covariance, not the estimate."""
    from fidtrack.vision.camera.model import CameraModel
    from fidtrack.vision.pose.robot import solve_robot
    from fidtrack.vision.pose.structure_wls import WLSOptions

    cam = CameraModel.default()
    exact = _observation(spec, cam, (1, 2, 3), yaw=0.2)
    for opts in (WLSOptions(refine_faces=False), WLSOptions(linearise_at_solution=False)):
        for corr in (True, False):
            rp = solve_robot(exact, cam, "wls", correlated=corr, wls_options=opts)
            np.testing.assert_allclose(rp.planar, [math.hypot(1.2, 0.1), math.atan2(0.1, 1.2), 0.2], atol=1e-6)
    obs = _observation(spec, cam, (1, 2, 3), noise=0.3, rng=rng)
    base = solve_robot(obs, cam, "wls")
    same = solve_robot(obs, cam, "wls", correlated=True, wls_options=WLSOptions())
    np.testing.assert_array_equal(same.planar, base.planar)
    np.testing.assert_array_equal(same.planar_cov, base.planar_cov)
    at_faces = solve_robot(obs, cam, "wls", wls_options=WLSOptions(linearise_at_solution=False))
    np.testing.assert_array_equal(at_faces.planar, base.planar)
    assert not np.allclose(at_faces.planar_cov, base.planar_cov, rtol=1e-6, atol=0)


def test_structure_wls_agrees_with_lowe_on_noisy_corners(spec, rng):
    """Three faces, 0.3 px noise: the WLS planar answer lies within a few sigma of Lowe's."""
    from fidtrack.vision.camera.model import CameraModel
    from fidtrack.vision.pose.robot import solve_robot

    cam = CameraModel.default()
    d = []
    for _ in range(40):
        obs = _observation(spec, cam, (1, 2, 3), noise=0.3, rng=rng)
        w, lw = solve_robot(obs, cam, "wls", sigma_px=0.3), solve_robot(obs, cam, "lowe", sigma_px=0.3)
        dz = w.planar - lw.planar
        dz[1:] = [math.remainder(v, 2 * math.pi) for v in dz[1:]]
        d.append(dz / np.sqrt(np.diag(w.planar_cov)))
    assert np.all(np.abs(np.median(d, axis=0)) < 1.0) and np.all(np.percentile(np.abs(d), 95, axis=0) < 4.0)


def test_ci_solver_fuses_lowe_and_wls(spec, rng):
    from fidtrack.vision.camera.model import CameraModel
    from fidtrack.vision.pose.robot import solve_robot

    cam = CameraModel.default()
    obs = _observation(spec, cam, (1, 2, 3), noise=0.3, rng=rng)
    ci = solve_robot(obs, cam, "ci", sigma_px=0.3)
    lw, wl = solve_robot(obs, cam, "lowe", sigma_px=0.3), solve_robot(obs, cam, "wls", sigma_px=0.3)
    assert ci.pose.solver == "ci"
    # CI never claims more than the sharper input in trace, and lies between the inputs
    assert np.trace(ci.planar_cov) <= min(np.trace(lw.planar_cov), np.trace(wl.planar_cov)) * (1 + 1e-9)
    lo, hi = np.minimum(lw.planar, wl.planar), np.maximum(lw.planar, wl.planar)
    assert np.all(ci.planar >= lo - 1e-9) and np.all(ci.planar <= hi + 1e-9)
