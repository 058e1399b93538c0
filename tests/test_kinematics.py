import math

import numpy as np

from fidtrack.vision.track.kinematics import formation_control, propagate, relative_rates, relative_state, unicycle_step


def test_relative_model_matches_two_simulated_unicycles():
    L, F = np.array([1.0, 0.2, 0.3]), np.array([0.0, 0.0, 0.1])
    x = relative_state(L, F)
    dt = 0.01
    for k in range(500):
        t = k * dt
        v1, w1, v2, w2 = 0.3, 0.5 * math.sin(t), 0.25 - 0.1 * math.cos(t), -0.2
        x = propagate(x, (v2, w2), (v1, w1), dt)
        L, F = unicycle_step(L, v1, w1, dt), unicycle_step(F, v2, w2, dt)
    np.testing.assert_allclose(x, relative_state(L, F), atol=1e-9)


def test_rates_by_finite_differences():
    L, F = np.array([1.2, -0.3, 0.4]), np.array([0.1, 0.05, -0.2])
    u, w, h = (0.2, 0.1), (0.35, -0.3), 1e-6
    x0 = relative_state(L, F)
    x1 = relative_state(unicycle_step(L, *w, h), unicycle_step(F, *u, h))
    np.testing.assert_allclose((x1 - x0) / h, relative_rates(x0, u, w), atol=1e-5)


def test_unicycle_straight_and_circle():
    np.testing.assert_allclose(unicycle_step((0, 0, 0), 1.0, 0.0, 2.0), (2, 0, 0))
    p = (0.0, 0.0, 0.0)
    for _ in range(100):
        p = unicycle_step(p, 1.0, 1.0, 2 * math.pi / 100)
    np.testing.assert_allclose(p, (0, 0, 0), atol=1e-9)


def test_formation_controller_converges_with_true_leader_velocities():
    L, F = np.array([1.5, 0.3, 0.2]), np.array([0.0, 0.0, 0.0])
    dt = 1 / 30
    for k in range(int(15 / dt)):
        v1, w1 = 0.3, 0.5 * math.sin(2 * math.pi * k * dt / 10)
        v2, w2 = formation_control(relative_state(L, F), (v1, w1))
        L, F = unicycle_step(L, v1, w1, dt), unicycle_step(F, v2, w2, dt)
    e, a, _ = relative_state(L, F)
    assert abs(e - 1.0) < 0.01 and abs(a) < math.radians(1)
