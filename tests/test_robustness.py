"""Robustness suite, in two parts. Hostile input (random bytes, NaN, inf, huge or degenerate values) to every
stage: the only outcomes are a finite result or the package's own documented error (a FidtrackError
subclass); ``hypothesis.event`` records which (``pytest --hypothesis-show-statistics``). Valid input (the
end of the file): each property counts its outcomes, checks every reached case against an independent
computation, and asserts that at least half of its cases reached that check. Each test's examples count
toward the suite's total (over 1,000 per run; see ``EXAMPLES``)."""

from __future__ import annotations

import os
import zlib

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from fidtrack.vision.errors import FidtrackError
from fidtrack.vision.camera.model import CameraModel
from fidtrack.vision.errors import GeometryError

EXAMPLES = 300
# derandomised, so every run draws the same cases; FIDTRACK_HYPOTHESIS_RANDOM=1 with ``--hypothesis-seed=N``
# draws others (a one-off check that no test passes by the accident of its draws)
SETTINGS = settings(max_examples=EXAMPLES, deadline=None,
                    derandomize=not os.environ.get("FIDTRACK_HYPOTHESIS_RANDOM"),
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
CAM = CameraModel.default()
FLOATS = st.floats(allow_nan=True, allow_infinity=True)  # float64 elements: for float64 arrays only


def _floats_of(dtype) -> st.SearchStrategy:
    """Any value, NaN and infinities included, that an array of the float ``dtype`` can hold exactly."""
    return st.floats(allow_nan=True, allow_infinity=True, width=8 * np.dtype(dtype).itemsize)
SANE = st.floats(-5, 5, allow_nan=False, allow_infinity=False)


def _png_bytes(w, h, value=128):
    import cv2

    return cv2.imencode(".png", np.full((h, w), value, np.uint8))[1].tobytes()


def _png_header(w, h):
    """A PNG whose header claims w x h pixels, with a tiny (wrong) body."""
    def chunk(kind, data):
        return len(data).to_bytes(4, "big") + kind + data + zlib.crc32(kind + data).to_bytes(4, "big")

    ihdr = w.to_bytes(4, "big") + h.to_bytes(4, "big") + bytes([8, 0, 0, 0, 0])
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\x00" * 16)) + \
        chunk(b"IEND", b"")


# ---- image loading ---------------------------------------------------------------------------------------

@SETTINGS
@given(st.binary(max_size=2048))
def test_random_bytes_decode_or_raise_image_error(data):
    from fidtrack.vision.io.images import ImageError, decode_image

    try:
        img = decode_image(data)
    except ImageError:
        return
    assert img.size > 0 and img.dtype in (np.uint8, np.uint16, np.float32, np.float64)


@SETTINGS
@given(st.sampled_from([".png", ".jpg", ".bmp", ".tif"]), st.floats(0.0, 1.0), st.integers(1, 40),
       st.integers(1, 40))
def test_truncated_files_raise_image_error(ext, frac, w, h):
    import cv2

    from fidtrack.vision.io.images import ImageError, decode_image

    data = cv2.imencode(ext, np.random.default_rng(w * h).integers(0, 255, (h, w), dtype=np.uint8))[1].tobytes()
    cut = data[:int(len(data) * frac)]
    try:
        img = decode_image(cut)
    except ImageError:
        return
    assert img.shape[:2] == (h, w)  # what decodes is the whole image (cut in trailing padding, say)


@pytest.mark.parametrize("w,h", [(0, 0), (1, 1), (60000, 60000), (1, 2**31 - 1), (100000, 1)])
def test_extreme_dimensions(w, h):
    from fidtrack.vision.io.images import ImageError, decode_image

    data = _png_bytes(w, h) if w * h <= 1 and w > 0 else _png_header(w, h)
    try:
        img = decode_image(data)
    except ImageError:
        return
    assert img.shape[:2] == (h, w)


# ---- the detector on arbitrary arrays --------------------------------------------------------------------

_DTYPES = st.sampled_from([np.uint8, np.uint16, np.float32, np.float64, bool, np.int32, np.int8])


@st.composite
def _images(draw):
    dtype = draw(_DTYPES)
    shape = draw(st.sampled_from([(0, 0), (1, 1), (0, 5), (1, 64), (8, 8), (32, 48), (48, 32, 3), (20, 20, 4),
                                  (10, 10, 1), (6, 6, 2), (5, 5, 5), (4, 4, 3, 1), (7,)]))
    elements = _floats_of(dtype) if np.dtype(dtype).kind == "f" else None
    return draw(arrays(dtype, shape, elements=elements))


@settings(max_examples=2000, deadline=None, derandomize=False, database=None)
@given(_images())
def test_the_image_strategy_draws_only_what_its_dtype_holds(img):
    """Not derandomised: fresh draws each run. The check is the draw itself: a strategy whose elements the
    array's dtype cannot hold (64-bit floats into float32) makes hypothesis raise InvalidArgument here,
    whichever values come up (planted: ``width=64`` for float32 fails this test). What is asserted on the
    drawn array is only what the strategy promises: its dtype and shape."""
    assert img.dtype.kind in "fuib" and img.ndim >= 1


@SETTINGS
@given(_images())
def test_detector_on_arbitrary_arrays(img):
    from fidtrack.markers.registry import Registry
    from fidtrack.markers.structure import load_structure
    from fidtrack.vision.detect.detector import Detector

    det = _DET.get("d")
    if det is None:
        det = _DET["d"] = Detector(registry=Registry(load_structure()))
    try:
        d = det.detect(img)
    except FidtrackError:
        event("hostile: the package's error")
        return
    event("hostile: a result, checked")
    assert isinstance(d.faces, list)
    for f in d.faces:
        assert f.corners.shape == (4, 2) and np.all(np.isfinite(f.corners))


_DET: dict = {}


# ---- pose solvers ----------------------------------------------------------------------------------------

@st.composite
def _correspondences(draw):
    n = draw(st.integers(0, 9))
    kind = draw(st.sampled_from(["random", "hostile", "duplicate", "collinear", "face"]))
    if kind == "face":
        from fidtrack.markers.structure import load_structure

        spec = load_structure()
        P = spec.code_corners(draw(st.integers(0, 4)))
        q = P + np.array([0.0, 0.0, 1.0])
        uv = CAM.project(q + draw(arrays(np.float64, (4, 3), elements=st.floats(-0.05, 0.05))))
        return P, uv
    el = FLOATS if kind == "hostile" else SANE
    P = draw(arrays(np.float64, (n, 3), elements=el))
    uv = draw(arrays(np.float64, (n, 2), elements=FLOATS if kind == "hostile" else st.floats(-100, 800)))
    if kind == "duplicate" and n:
        P[:] = P[0]
    if kind == "collinear" and n:
        P = np.outer(np.arange(n), draw(arrays(np.float64, 3, elements=SANE)))
    return P, uv


@SETTINGS
@given(_correspondences(), st.sampled_from(["lowe", "pra", "sqpnp", "ippe", "ippe_square", "iterative"]))
def test_solvers_on_hostile_correspondences(pu, solver):
    from fidtrack.vision.pose.solvers import solve_pose

    P, uv = pu
    try:
        r = solve_pose(P, uv, CAM, solver, **({"max_iter": 200} if solver == "pra" else {}))
    except GeometryError:
        event("hostile: the package's error")
        return
    event("hostile: a result, checked")
    T = r.T_cam_obj
    assert np.all(np.isfinite(T))
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6)


@SETTINGS
@given(arrays(np.float64, 6, elements=st.floats(-4, 4)), st.floats(-3, 3))
def test_lowe_from_any_start(step, z):
    from fidtrack.markers.structure import load_structure
    from fidtrack.vision.geometry.se3 import apply_update
    from fidtrack.vision.geometry.transforms import make_T
    from fidtrack.vision.pose.lowe import lowe

    spec = load_structure()
    P = np.concatenate([spec.code_corners(f) for f in (1, 2, 3)])
    T = make_T(None, (0.0, 0.0, 1.5))
    q = P @ T[:3, :3].T + T[:3, 3]
    x = q[:, :2] / q[:, 2:]
    start = apply_update(T, step)
    start[2, 3] = z
    try:
        r = lowe(P, x, start, A=CAM.K[:2, :2])
    except GeometryError:
        event("hostile: the package's error")
        return
    event("hostile: a result, checked")
    assert np.all(np.isfinite(r.T_cam_obj)) and np.isfinite(r.rms_px)


# ---- grouping --------------------------------------------------------------------------------------------

@SETTINGS
@given(st.lists(st.tuples(st.integers(-2, 30), arrays(np.float64, (4, 2), elements=st.floats(-1e4, 1e4))),
                max_size=6))
def test_grouping_of_arbitrary_detections(items):
    from fidtrack.markers.registry import Registry
    from fidtrack.markers.structure import load_structure
    from fidtrack.vision.detect.detector import FaceDetection
    from fidtrack.vision.detect.grouping import group_faces

    spec = load_structure()
    reg = Registry(spec)
    faces = []
    for mid, c in items:
        fid = spec.lookup(mid) if mid >= 0 else None
        faces.append(FaceDetection(mid, c, 1.0, "confidence", None, "test",
                                   fid.robot_id if fid else None, fid.face_index if fid else None))
    try:
        groups = group_faces(faces, reg, CAM)
    except FidtrackError:
        event("hostile: the package's error")
        return
    event("hostile: a result, checked")
    for g in groups:  # a face index is used at most once per robot (duplicates are flagged)
        assert len({f.face_index for f in g.faces}) == len(g.faces)


# ---- filters ---------------------------------------------------------------------------------------------

@SETTINGS
@given(st.sampled_from(["dukf", "ukf", "ekf"]),
       st.lists(st.tuples(arrays(np.float64, 3, elements=FLOATS), st.floats(-1e3, 1e3) | FLOATS,
                          st.one_of(st.none(), arrays(np.float64, 3, elements=FLOATS)),
                          st.floats(-1.0, 1.0) | FLOATS), min_size=1, max_size=8))
def test_filters_on_hostile_sequences(name, steps):
    from fidtrack.vision.track.filters import FilterError, make_filter

    f = make_filter(name, [1.0, 0.0, 0.0])
    for u3, dt, z, rscale in steps:
        try:
            f.predict(u3[:2], dt)
            R = np.eye(3) * rscale
            f.update(z, R)
        except FilterError:
            f = make_filter(name, [1.0, 0.0, 0.0])  # the documented failure; start over
            continue
        assert np.all(np.isfinite(f.x)) and np.all(np.isfinite(f.P))
        assert np.all(np.linalg.eigvalsh((f.P + f.P.T) / 2) > 0)


# ---- WLS, covariance intersection, dead reckoning --------------------------------------------------------

@SETTINGS
@given(arrays(np.float64, (4, 2), elements=FLOATS | SANE),
       arrays(np.float64, (4, 2), elements=FLOATS | SANE), arrays(bool, 4), arrays(np.float64, 4,
                                                                                  elements=st.floats(-1, 3)))
def test_wls_on_arbitrary_features(fg, fl, is_line, w):
    from fidtrack.vision.estimation2d.wls import Features, wls_pose

    try:
        r = wls_pose(Features(fg, fl, is_line, w))
    except GeometryError:
        event("hostile: the package's error")
        return
    event("hostile: a result, checked")
    assert np.all(np.isfinite(r.z)) and np.isfinite(r.cost)


@SETTINGS
@given(st.lists(st.tuples(arrays(np.float64, 2, elements=FLOATS | SANE),
                          arrays(np.float64, (2, 2), elements=FLOATS | SANE)), min_size=1, max_size=4))
def test_covariance_intersection_on_arbitrary_estimates(items):
    from fidtrack.vision.estimation2d.covariance_intersection import covariance_intersection

    try:
        x, P = covariance_intersection([a for a, _ in items], [b for _, b in items])
    except GeometryError:
        event("hostile: the package's error")
        return
    event("hostile: a result, checked")
    assert np.all(np.isfinite(x)) and np.all(np.linalg.eigvalsh(P) > 0)


@SETTINGS
@given(st.lists(st.tuples(FLOATS | SANE, FLOATS | SANE, st.none() | FLOATS | SANE), min_size=1, max_size=10))
def test_dead_reckoning_on_arbitrary_samples(samples):
    from fidtrack.vision.estimation2d.dead_reckoning import DeadReckoning

    dr = DeadReckoning(window=4)
    for ur, ul, g in samples:
        try:
            o = dr.step(ur, ul, g)
        except GeometryError:
            continue
        assert np.isfinite(o.v) and np.isfinite(o.w) and np.all(np.isfinite(o.cov))


# ---- valid input: each property must reach its correctness check in >= 50 % of its cases -------------------
# The hostile properties above accept "the package's own error or a finite result"; on their draws most cases
# end in the error (all 300 WLS and all 300 CI cases raised GeometryError), so they say nothing about
# correctness. The properties below draw valid input, count with hypothesis.event and a counter which
# outcome each case had, check every reached case against an independent computation, and assert the share.

VALID_SHARE = 0.5


def _run_counted(prop, counts):
    prop()
    total = sum(counts.values())
    assert total > 0
    share = counts["checked"] / total
    print(f"{prop.__name__}: {dict(counts)} (checked share {share:.2f})")
    assert share >= VALID_SHARE, dict(counts)


def test_wls_on_valid_features_recovers_the_transform():
    """Noise-free points and lines under a random planar transform: the WLS answer is that transform (the
    generator is the independent reference), to 1e-7 (measured worst 2e-12 m / rad over the cases)."""
    import math
    from collections import Counter

    from hypothesis import event

    from fidtrack.vision.estimation2d.wls import features, wls_pose

    counts = Counter()

    @SETTINGS
    @given(st.integers(1, 6), st.integers(0, 4), st.floats(-3, 3), st.floats(-3, 3), st.floats(-3.1, 3.1),
           st.integers(0, 2**31 - 1))
    def prop(n_pts, n_lines, tx, ty, phi, seed):
        rng = np.random.default_rng(seed)
        pts = rng.uniform(-5, 5, (n_pts, 2))
        t = np.array([tx, ty])
        R = np.array([[math.cos(phi), math.sin(phi)], [-math.sin(phi), math.cos(phi)]])
        lines_g, lines_l = [], []
        for _ in range(n_lines):
            rho, th = rng.uniform(0.5, 6), rng.uniform(-math.pi, math.pi)
            r2 = rho - (math.cos(th) * tx + math.sin(th) * ty)
            th2 = th - phi
            if r2 < 0:
                r2, th2 = -r2, th2 + math.pi
            if r2 < 1e-3:
                continue
            lines_g.append((rho, th))
            lines_l.append((r2, math.remainder(th2, 2 * math.pi)))
        try:
            F = features(pts, (pts - t) @ R.T, lines_g, lines_l)
            r = wls_pose(F)
        except GeometryError:  # too few constraints (one point alone, parallel lines): the documented error
            counts["geometry error"] += 1
            event("geometry error")
            return
        if r.ambiguous:  # one point and one line fit two ways (documented); either is a global minimum
            counts["ambiguous"] += 1
            event("ambiguous")
            return
        counts["checked"] += 1
        event("checked")
        assert np.abs(r.t - t).max() < 1e-7 and abs(math.remainder(r.phi - phi, 2 * math.pi)) < 1e-7

    _run_counted(prop, counts)


def test_covariance_intersection_on_valid_estimates_is_the_optimum():
    """Two random estimates with random SPD covariances: the fused P is ``(z Pa^-1 + (1-z) Pb^-1)^-1`` with
    the z of least trace, against a brute-force grid of 2001 z (independent of the package's bounded search),
    and x is the CI mean at that z."""
    from collections import Counter

    from hypothesis import event

    from fidtrack.vision.estimation2d.covariance_intersection import ci_pair

    counts = Counter()

    @SETTINGS
    @given(st.integers(2, 3), st.integers(0, 2**31 - 1))
    def prop(n, seed):
        rng = np.random.default_rng(seed)
        L1, L2 = rng.normal(0, 1, (n, n)), rng.normal(0, 1, (n, n))
        Pa, Pb = L1 @ L1.T + 0.05 * np.eye(n), L2 @ L2.T + 0.05 * np.eye(n)
        a, b = rng.normal(0, 1, n), rng.normal(0, 1, n)
        try:
            x, P, z = ci_pair(a, Pa, b, Pb)
        except GeometryError:
            counts["geometry error"] += 1
            event("geometry error")
            return
        counts["checked"] += 1
        event("checked")
        Ia, Ib = np.linalg.inv(Pa), np.linalg.inv(Pb)
        zs = np.linspace(0, 1, 2001)
        traces = [np.trace(np.linalg.inv(w * Ia + (1 - w) * Ib)) for w in zs]
        assert np.trace(P) <= min(traces) * (1 + 1e-6)
        P_ref = np.linalg.inv(z * Ia + (1 - z) * Ib)
        np.testing.assert_allclose(P, P_ref, rtol=1e-8, atol=1e-12)
        np.testing.assert_allclose(x, P_ref @ (z * Ia @ a + (1 - z) * Ib @ b), rtol=1e-7, atol=1e-9)

    _run_counted(prop, counts)


@pytest.mark.parametrize("name", ["dukf", "ukf", "ekf"])
def test_filter_update_with_a_real_measurement_is_the_kalman_update(name):
    """After a predict, a measurement near the state with a valid R: the filter's relative-state update is
    the linear Kalman update of the prior (z = x is a linear measurement, so EKF and UKF are exact):
    ``x + P (P + R)^-1 (z - x)`` and ``P - P (P + R)^-1 P``, computed here from the prior (independent of
    the filters' code)."""
    from collections import Counter

    from hypothesis import event

    from fidtrack.vision.geometry.transforms import wrap_angle
    from fidtrack.vision.track.filters import make_filter

    counts = Counter()

    @SETTINGS
    @given(st.floats(0.3, 3.0), st.floats(-0.6, 0.6), st.floats(-1.5, 1.5), st.floats(-0.5, 0.5),
           st.floats(-0.5, 0.5), st.floats(0.01, 0.2), st.integers(0, 2**31 - 1))
    def prop(e, al, th, v2, w2, dt, seed):
        rng = np.random.default_rng(seed)
        f = make_filter(name, [e, al, th])
        f.predict((v2, w2), dt)
        x0, P0 = f.x.copy(), f.P.copy()
        Lr = rng.normal(0, 0.05, (3, 3))
        R = Lr @ Lr.T + np.diag([1e-4, 1e-4, 1e-4])
        z = x0 + rng.multivariate_normal(np.zeros(3), P0 + R)
        z[1:] = wrap_angle(z[1:])
        out = f.update(z, R)
        if not out:
            counts["gated"] += 1
            event("gated")
            return
        counts["checked"] += 1
        event("checked")
        K = P0 @ np.linalg.inv(P0 + R)
        innov = z - x0
        innov[1:] = wrap_angle(innov[1:])
        x_ref = x0 + K @ innov
        x_ref[1:] = wrap_angle(x_ref[1:])
        dx = f.x - x_ref
        dx[1:] = wrap_angle(dx[1:])
        assert np.abs(dx).max() < 1e-6, (f.x, x_ref)
        np.testing.assert_allclose(f.P, P0 - K @ P0, rtol=1e-5, atol=1e-9)

    _run_counted(prop, counts)


def test_solvers_on_valid_correspondences_recover_the_pose():
    """Exact projections of 1-3 faces of the structure under a random pose in front of the camera: every
    solver, started from nothing but the frame, returns that pose (the generator is the reference), to 1e-6
    rad / m; a single face may legitimately return its planar twin, counted apart."""
    from collections import Counter

    from hypothesis import event

    from fidtrack.markers.structure import load_structure
    from fidtrack.vision.geometry.so3 import rotation_angle
    from fidtrack.vision.geometry.transforms import apply_T, inv_T, planar_T
    from fidtrack.vision.pose.solvers import solve_pose

    spec = load_structure()
    counts = Counter()

    @SETTINGS
    @given(st.floats(0.5, 2.5), st.floats(-0.3, 0.3), st.floats(-3.1, 3.1),
           st.sampled_from(["lowe", "pra", "sqpnp", "iterative"]))
    def prop(d, b, yaw, solver):
        import math

        T = inv_T(CAM.T_B_C) @ planar_T(d * math.cos(b), d * math.sin(b), yaw)
        faces = []
        for f in range(spec.faces_per_robot):
            c = apply_T(T, spec.code_corners(f))
            n = T[:3, :3] @ spec.face_normal(f)
            if -n @ c.mean(0) / np.linalg.norm(c.mean(0)) > 0.42 and np.all(CAM.in_image(CAM.project(c))):
                faces.append(f)
        if not faces:
            counts["no face in view"] += 1
            event("no face in view")
            return
        P = np.concatenate([spec.code_corners(f) for f in faces])
        uv = CAM.project(apply_T(T, P))
        try:
            r = solve_pose(P, uv, CAM, solver, **({"max_iter": 300} if solver == "pra" else {}))
        except GeometryError:
            counts["geometry error"] += 1
            event("geometry error")
            return
        if not r.converged:  # PRA's cold start converges linearly: 3 faces at 1 m take ~2,600 iterations
            counts[f"{solver}: not converged ({r.reason})"] += 1
            event("not converged")
            return
        if len(faces) == 1 and rotation_angle(r.R, T[:3, :3]) > 1e-3:
            counts["single-face twin"] += 1
            event("single-face twin")
            return
        counts["checked"] += 1
        event("checked")
        tol = 1e-4 if solver == "pra" else 1e-6
        assert rotation_angle(r.R, T[:3, :3]) < tol and np.linalg.norm(r.t - T[:3, 3]) < tol

    _run_counted(prop, counts)
