"""Skid-steer dead reckoning: the model, fitting A, and the gyro fusion's heading drift."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fidtrack.vision.errors import GeometryError
from fidtrack.vision.estimation2d.dead_reckoning import A_CEMENT, DeadReckoning, WheelGyroSim, body_velocity, fit_terrain_matrix


def test_cement_model_reads_as_printed():
    """Eq. 3: equal side speeds drive nearly straight at their speed; opposite ones turn in place."""
    lat, fwd, w = body_velocity(A_CEMENT, 0.5, 0.5)
    assert fwd == pytest.approx(0.5 * (0.4673 + 0.5263)) and w == pytest.approx(0.0)
    assert lat == pytest.approx(0.5 * (-0.0407 + 0.0428))
    _, fwd, w = body_velocity(A_CEMENT, 0.2, -0.2)
    assert w == pytest.approx(0.4 * 1.78) and abs(fwd) < 0.02


def test_fitting_recovers_a_simulated_terrain_within_its_standard_error(rng):
    """The fit against the sampling theory of least squares, not against the matrix alone: over 300 data
    sets (400 samples, noise (0.005, 0.005, 0.01)) each entry's error divided by its standard error
    ``sigma_row sqrt(diag((W^T W)^-1))`` has mean ~0 and standard deviation ~1 (measured over two seeds:
    |mean| <= 0.18, sd 0.98-1.11; the sampling sd of a 300-set sd is 0.04, of its mean 0.06); a fit that were biased, or that used the wrong columns, fails this."""
    A = A_CEMENT * np.array([[1.1], [0.95], [0.8]])
    sig = np.array([0.005, 0.005, 0.01])
    zs = []
    for _ in range(300):
        W = rng.uniform(-0.6, 0.6, (400, 2))
        B = W @ A.T + rng.normal(0, sig, (400, 3))
        se = sig[:, None] * np.sqrt(np.diag(np.linalg.inv(W.T @ W)))[None, :]
        zs.append((fit_terrain_matrix(W, B) - A) / se)
    zs = np.array(zs)
    assert np.all(np.abs(zs.mean(axis=0)) < 0.25), zs.mean(axis=0)
    assert np.all((zs.std(axis=0) > 0.85) & (zs.std(axis=0) < 1.15)), zs.std(axis=0)


def _heading_drifts(rng, seconds=60.0, rate=50.0):
    """(model-only, fused) final heading errors (rad) of one run on a mismatched terrain with slip."""
    A_true = A_CEMENT * np.array([[1.0], [0.97], [0.85]])  # more slip than the cement fit: yaw 15 % less
    sim = WheelGyroSim(A_true)
    dr = DeadReckoning()  # nominal cement model
    dt = 1.0 / rate
    h_true = h_model = h_fused = 0.0
    for k in range(int(seconds * rate)):
        t = k * dt
        v, w = 0.3, 0.15 + 0.25 * math.sin(2 * math.pi * t / 10)  # turning left on the whole
        ur, ul, g = sim.sample(v, w, rng)
        h_model += body_velocity(dr.A, ur, ul)[2] * dt
        h_fused += dr.step(ur, ul, g).w * dt
        h_true += w * dt
    return h_model - h_true, h_fused - h_true, dr


def test_fused_heading_drift_is_at_most_half_the_model_only_drift(rng):
    runs = [_heading_drifts(rng) for _ in range(10)]
    model = np.sqrt(np.mean([r[0] ** 2 for r in runs]))
    fused = np.sqrt(np.mean([r[1] ** 2 for r in runs]))
    assert fused <= 0.5 * model, (fused, model)
    assert sum(r[2].counts["fused"] + r[2].counts["gyro"] for r in runs) > 0


def test_without_a_gyro_the_model_is_used(rng):
    dr = DeadReckoning()
    for _ in range(5):
        o = dr.step(0.3, 0.3, None)
    assert o.source == "model" and o.v == pytest.approx(0.3 * (0.4673 + 0.5263))
    assert o.cov.shape == (2, 2) and np.all(np.diag(o.cov) > 0)


@pytest.mark.parametrize("call", [
    lambda: fit_terrain_matrix(np.ones((10, 2)), np.ones((10, 3))),
    lambda: fit_terrain_matrix(np.ones((2, 2)), np.ones((2, 3))),
    lambda: fit_terrain_matrix(np.ones((10, 3)), np.ones((10, 3))),
    lambda: DeadReckoning(A=np.ones((2, 2))),
    lambda: DeadReckoning(window=1),
    lambda: DeadReckoning().step(np.nan, 0.1, 0.0),
])
def test_bad_input_raises_geometry_error(call):
    with pytest.raises(GeometryError):
        call()
