"""The per-robot filter bookkeeping (:class:`fidtrack.vision.track.robots.RobotFilters`): each robot's filter
started, stepped, reset with its reason and counted, one robot's fault never touching another's."""

import numpy as np

from fidtrack.vision.track.filters import Update, make_filter
from fidtrack.vision.track.robots import RobotFilters


def test_a_filter_that_fails_numerically_is_reset_and_the_other_robot_goes_on():
    """A failure constructed, not searched for: after a few clean frames robot 0's leader-velocity covariance
    is made indefinite (eigenvalues of -100, far beyond rounding on any processor); its next prediction
    carries it into the state covariance (J_w P_w J_w^T joins Q), which the filter's own check refuses with a
    FilterError. Robot 1, stepped by the same bookkeeping, must
    not notice (bit-identical to a standalone filter), and robot 0 restarts from its next measurement."""
    filters = RobotFilters("dukf", max_gap_s=10.0)
    clean = make_filter("dukf", [1.0, 0.0, 0.0])
    R0, R1 = np.diag([1e-4, 1e-4, 1e-3]), np.diag([1e-4, 1e-4, 1e-4])
    t, dt, u, events = 0.0, 1 / 32, (0.1, 0.05), []
    filters.step(0, t, [1.0, 0.0, 0.0], R0, (0.0, 0.0))
    filters.step(1, t, [1.0, 0.0, 0.0], R1, (0.0, 0.0))
    robot0 = []
    for k in range(8):
        if k == 4:
            filters[0].ukf_w.P = np.diag([-100.0, -100.0])  # the constructed fault
        t += dt
        r0 = filters.step(0, t, [1.0 + 0.01 * k, 0.0, 0.0], R0, u)
        events += r0.events
        robot0.append(r0)
        if k == 5:  # the measurement after the fault started a new filter from itself
            assert r0.started and np.array_equal(filters[0].x, [1.05, 0.0, 0.0])
        filters.step(1, t, [1.0, 0.0, 0.0], R1, u)
        clean.predict(u, dt)
        clean.update([1.0, 0.0, 0.0], R1)
    assert filters.counts["reset_filter_failed"] == 1
    fails = [e for e in events if "filter failed" in e]
    assert len(fails) == 1 and "positive definite" in fails[0] and "restarts from the next measurement" \
        in fails[0], events
    assert events.index(fails[0]) == 0, events  # the fault is the first event: nothing went wrong before it
    np.testing.assert_array_equal(filters[1].x, clean.x)  # robot 1 never noticed: bit-identical
    np.testing.assert_array_equal(filters[1].P, clean.P)
    np.testing.assert_array_equal(filters[1].w, clean.w)
    outcome = [r.update for r in robot0]
    assert outcome[:4] == [Update.ACCEPTED] * 4 and outcome[4] is None and outcome[5] is None, outcome
    assert outcome[6:] == [Update.ACCEPTED] * 2 and [r.started for r in robot0] == [False] * 5 + [True] + [False] * 2


def test_a_failed_filter_restarts_from_the_very_next_measurement():
    """The frame that fails starts nothing; the next frame with a measurement starts the filter from it."""
    filters = RobotFilters("dukf", max_gap_s=10.0)
    R = np.diag([1e-4, 1e-4, 1e-3])
    filters.step(0, 0.0, [1.0, 0.0, 0.0], R, (0.0, 0.0))
    filters[0].ukf_w.P = np.diag([-100.0, -100.0])
    failing = filters.step(0, 0.03, [1.0, 0.0, 0.0], R, (0.0, 0.0))
    assert failing.update is None and not failing.started and 0 not in filters
    assert filters.counts["reset_filter_failed"] == 1
    unmeasured = filters.step(0, 0.06, None, None, (0.0, 0.0))  # no measurement: nothing to start from
    assert 0 not in filters and not unmeasured.started
    restart = filters.step(0, 0.09, [1.2, 0.1, 0.2], R, (0.0, 0.0))
    assert restart.started and np.array_equal(filters[0].x, [1.2, 0.1, 0.2])


def test_a_time_gap_and_a_run_of_rejections_restart_the_filter():
    filters = RobotFilters("dukf", max_gap_s=1.0, reset_after_rejections=9)
    R = np.diag([1e-5, 1e-6, 1e-5])
    filters.step(0, 0.0, [1.0, 0.0, 0.0], R, (0.0, 0.0))
    late = filters.step(0, 2.5, [1.0, 0.0, 0.0], R, (0.0, 0.0))
    assert late.started and late.events == ["filter reset: 2.5 s since the robot's last frame (limit 1 s)"]
    outcomes, t = [], 2.5
    rng = np.random.default_rng(4)
    for k in range(12):  # the leader "teleports" every frame (independent frames): nothing a manoeuvre explains
        t += 1 / 30
        r = filters.step(0, t, [rng.uniform(0.5, 2.0), rng.uniform(-0.5, 0.5), rng.uniform(-1.5, 1.5)], R, (0.0, 0.0))
        outcomes.append("reset" if r.events else r.update.value)
    # measured: gated, gated, relocked, ... and the reset at the 9th rejection in a row
    assert outcomes[:8].count("accepted") == 0 and outcomes[8] == "reset", outcomes
    assert filters.counts["reset_rejections"] >= 1 and filters.counts["reset_time_gap"] == 1


def test_a_refused_measurement_is_skipped_not_a_filter_failure():
    filters = RobotFilters("dukf")
    R = np.diag([1e-5, 1e-6, 1e-5])
    filters.step(0, 0.0, [1.0, 0.0, 0.0], R, (0.0, 0.0))
    bad = filters.step(0, 1 / 30, [1.0, 0.0, 0.0], np.array([[1e-5, 1.0, 0], [1.0, 1e-5, 0], [0, 0, 1e-5]]), (0.0, 0.0))  # indefinite
    assert bad.update is Update.NO_MEASUREMENT and bad.events == ["measurement refused: its covariance R is not "
                                                                  "positive definite"]
    assert 0 in filters and filters.counts["refused_measurements"] == 1 and filters.counts["reset_filter_failed"] == 0


def test_a_robot_out_of_view_is_dropped_after_the_gap_limit():
    filters = RobotFilters("dukf", max_gap_s=1.0)
    filters.step(0, 0.0, [1.0, 0.0, 0.0], np.diag([1e-5, 1e-6, 1e-5]), (0.0, 0.0))
    t, outcomes = 0.0, []
    for _ in range(40):  # predicted only, 30 Hz, for 1.33 s
        t += 1 / 30
        r = filters.step(0, t, None, None, (0.0, 0.0))
        outcomes.append(r.events[0] if r.events else r.update.value)
        if 0 not in filters:
            break
    assert outcomes[:-1] == ["no measurement"] * (len(outcomes) - 1) and "the robot is lost" in outcomes[-1]
    assert 30 <= len(outcomes) <= 31 and filters.counts["reset_lost"] == 1


def test_the_motion_prediction_moves_the_last_pose_by_the_filters_motion():
    """A robot whose last pose is exactly its filter's planar state is predicted at the pose of the state
    propagated by the kinematics (the follower turning, the leader's velocities the filter's), whatever the
    camera mount."""
    from fidtrack.vision.camera.model import default_mount
    from fidtrack.vision.geometry.transforms import T_from_planar, inv_T
    from fidtrack.vision.track.kinematics import propagate

    filters = RobotFilters("dukf")
    R = np.diag([1e-4, 1e-4, 1e-3])
    filters.step(3, 0.0, [1.2, 0.2, -0.4], R)
    f = filters[3]
    f.ukf_w.x = np.array([0.3, 0.2])  # the leader's (v1, w1) as the filter knows them
    u, t = (0.1, -0.3), 0.25
    x_t = propagate(np.asarray(f.x, float), u, f.w, t)
    for T_B_C in (default_mount(), default_mount(height=0.35, forward=0.02)):
        T_C_B = inv_T(T_B_C) @ T_from_planar(*f.x)
        got = filters.motion_prediction(3, t, u, T_B_C, T_C_B)
        np.testing.assert_allclose(got, inv_T(T_B_C) @ T_from_planar(*x_t), atol=1e-12)
    assert filters.motion_prediction(4, t, u, default_mount(), np.eye(4)) is None  # no filter, no prediction


def test_rejections_reset_the_filter_only_in_a_row():
    """Measurements not accepted outright (gated, or taken by a re-lock) count towards the reset only in a
    row: one accepted measurement between them starts the count again (the old pipeline's counter, now the
    filter's ``unaccepted_in_row``)."""
    R = np.diag([1e-6, 1e-6, 1e-6])
    far, t = [3.0, 1.0, 1.0], 0.0
    alternating = RobotFilters("dukf", reset_after_rejections=2)
    alternating.step(0, t, [1.0, 0.0, 0.0], R)
    outcomes = []
    for k in range(10):  # far, near, far, near, ...: never two in a row
        t += 1 / 30
        s = alternating.step(0, t, far if k % 2 == 0 else [1.0, 0.0, 0.0], R)
        outcomes.append("reset" if s.events else s.update.value)
    assert outcomes == ["gated", "accepted"] * 5, outcomes
    assert alternating.counts["reset_rejections"] == 0
    in_a_row = RobotFilters("dukf", reset_after_rejections=2)
    in_a_row.step(0, 0.0, [1.0, 0.0, 0.0], R)
    first = in_a_row.step(0, 1 / 30, far, R)
    second = in_a_row.step(0, 2 / 30, far, R)  # the re-lock takes it, but not outright: the second in a row
    assert first.update is Update.GATED and second.started and second.events == [
        "filter reset: 2 measurements in a row rejected by the gate"]
    assert in_a_row.counts == {**in_a_row.counts, "gated": 1, "relocked": 1, "reset_rejections": 1}
