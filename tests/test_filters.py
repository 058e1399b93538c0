import math

import numpy as np
import pytest

from fidtrack.vision.track.filters import FILTERS, FilterConfig, FilterError, Update, make_filter
from fidtrack.vision.track.kinematics import formation_control, relative_state, unicycle_step

R = np.diag([0.003, 0.001, 0.003]) ** 2


def run(name, T=20.0, drop=0.0, outliers=0.0, seed=0, w1_fn=None):
    rng = np.random.default_rng(seed)
    dt = 1 / 30
    L, F = np.array([1.0, 0.0, 0.0]), np.zeros(3)
    f = make_filter(name, relative_state(L, F) + rng.normal(0, [0.02, 0.02, 0.05]), FilterConfig())
    errs, nout = [], 0
    for k in range(int(T / dt)):
        t = k * dt
        v1 = 0.3
        w1 = w1_fn(t) if w1_fn else 0.5 * math.sin(2 * math.pi * t / 10)
        v2, w2 = formation_control(relative_state(L, F), (v1, w1))
        L, F = unicycle_step(L, v1, w1, dt), unicycle_step(F, v2, w2, dt)
        xt = relative_state(L, F)
        z = xt + rng.multivariate_normal(np.zeros(3), R)
        bad = rng.random() < outliers
        if bad:
            z = z + [0.3, 0.2, 0.8]
        dropped = rng.random() < drop
        nout += bad and not dropped  # outliers actually delivered to the filter
        f.predict((v2, w2), dt)
        f.update(None if dropped else z, R)
        if t > 2:
            d = np.r_[f.x - xt, f.w - [v1, w1]]
            d[1:3] = (d[1:3] + np.pi) % (2 * np.pi) - np.pi
            errs.append(d)
    return np.sqrt(np.mean(np.square(errs), axis=0)), f, nout


@pytest.mark.parametrize("name", list(FILTERS))
def test_filters_smooth_and_estimate_leader_velocities(name):
    rmse, f, _ = run(name)
    # measured (dukf / ukf / ekf): e12 0.0012-0.0013 m, alpha12 0.00054-0.00057, theta12 0.0020 rad,
    # v1 0.0135-0.0139 m/s, w1 0.021-0.023 rad/s; the bounds are ~2-2.5x those
    assert rmse[0] < 0.003 and rmse[1] < 0.0012 and rmse[2] < 0.005  # below the raw measurement noise
    assert rmse[3] < 0.03  # v1, m/s
    assert rmse[4] < 0.05  # w1, rad/s
    assert f.gated <= 2


@pytest.mark.parametrize("name", list(FILTERS))
def test_dropouts_and_gross_outliers_are_gated(name):
    clean, _, _ = run(name, seed=1)
    rmse, f, nout = run(name, drop=0.2, outliers=0.02, seed=1)
    assert nout > 5 and f.gated >= nout - 1
    assert np.all(rmse[:4] <= 1.5 * clean[:4] + 1e-3)


def test_predict_only_frames_grow_the_covariance():
    f = make_filter("dukf", [1.0, 0.0, 0.0])
    p0 = np.trace(f.P)
    for _ in range(10):
        f.predict((0.2, 0.0), 1 / 30)
        assert f.update(None, R) is Update.NO_MEASUREMENT and not f.update(None, R)
    assert np.trace(f.P) > p0 and f.gated == 0


@pytest.mark.parametrize("name", list(FILTERS))
def test_bad_measurements_raise_the_package_error(name):
    f = make_filter(name, [1.0, 0.0, 0.0])
    f.predict((0.2, 0.0), 1 / 30)
    with pytest.raises(FilterError):
        f.update([np.nan, 0, 0], R)
    with pytest.raises(FilterError):
        f.update([1.0, 0, 0], np.eye(2))


def test_unknown_filter():
    from fidtrack.vision.errors import FidtrackError

    with pytest.raises(FidtrackError, match="unknown filter"):
        make_filter("kalman9", [1, 0, 0])


def test_filters_agree_on_repeated_updates_without_predict():
    """Two updates in one frame (two cameras, say): the UKFs redraw their sigma points from the updated
    estimate, so all three filters give the linear Kalman answer (identity h) and stay positive definite."""
    xs = []
    for name in FILTERS:
        f = make_filter(name, [1.0, 0.0, 0.0])
        f.predict([0.3, 0.0], 1 / 30)
        P0 = f.P.copy()
        for _ in range(50):
            assert f.update([1.0, 0.01, 0.0], np.eye(3) * 1e-4)
        xs.append(f.x.copy())
        # information adds: P^-1 = P0^-1 + 50 R^-1 for the identity measurement
        np.testing.assert_allclose(np.linalg.inv(f.P), np.linalg.inv(P0) + 50 * np.eye(3) / 1e-4, rtol=1e-6,
                                   atol=1e-3)
    np.testing.assert_allclose(xs[0], xs[1], atol=1e-9)
    np.testing.assert_allclose(xs[0], xs[2], atol=1e-9)


def test_angle_means_wrap_across_pi():
    """Sigma points straddling +-pi average to pi, not to 0 (filterpy#197)."""
    from fidtrack.vision.track.filters import ANGLES
    from fidtrack.vision.track.filters.unscented import angle_mean

    sig = np.array([[1.0, np.pi - 0.01, -np.pi + 0.02], [1.0, -np.pi + 0.01, np.pi - 0.02]])
    m = angle_mean(sig, np.array([0.5, 0.5]), ANGLES)
    assert abs(abs(m[1]) - np.pi) < 1e-12 and abs(abs(m[2]) - np.pi) < 1e-12


@pytest.mark.parametrize("name", list(FILTERS))
def test_update_says_what_happened(name):
    """accepted / gated / relocked / no measurement, and the counters agree."""
    f = make_filter(name, [1.0, 0.0, 0.0])
    R = np.diag([1e-4, 1e-4, 1e-4])
    f.predict((0.0, 0.0), 1 / 30)
    assert f.update([1.0, 0.0, 0.0], R) is Update.ACCEPTED
    outcomes = []
    for _ in range(FilterConfig().max_rejected_in_row):
        f.predict((0.0, 0.0), 1 / 30)
        outcomes.append(f.update([1.5, 0.4, 1.0], R))  # far outside the gate
    assert outcomes == [Update.GATED] * (len(outcomes) - 1) + [Update.RELOCKED]
    assert [bool(o) for o in outcomes] == [False] * (len(outcomes) - 1) + [True]
    assert (f.updates, f.gated, f.relocks) == (2, len(outcomes) - 1, 1)


@pytest.mark.parametrize("name", list(FILTERS))
def test_the_process_model_is_a_callable_passed_in(name):
    """A linear model (the range grows at 1 m/s, the rest stands): every filter's prediction is exact for it
    (the unscented transform and the linearisation both); the default unicycle model, with the leader
    standing (v1 = w1 = 0 on average), leaves the range where it was."""
    def fx(x, u, w, dt):
        return np.asarray(x, float) + np.array([dt, 0.0, 0.0])

    f = make_filter(name, [1.0, 0.2, -0.1], fx=fx)
    g = make_filter(name, [1.0, 0.2, -0.1])
    for _ in range(5):
        f.predict((0.0, 0.0), 0.1)
        g.predict((0.0, 0.0), 0.1)
    np.testing.assert_allclose(f.x, [1.5, 0.2, -0.1], atol=1e-12)
    assert abs(g.x[0] - 1.0) < 0.01  # measured 0 (dukf, ekf), 0.003 (ukf: the spread of v1 through the model)
