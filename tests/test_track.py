"""fidtrack track: scenarios, files written, every filter on the same measurements, closed loop."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from fidtrack.vision.app.cli import main
from fidtrack.vision.app.track_run import run_track
from fidtrack.vision.track.scenarios import NAMED, load_scenario

#: the rendered run's bounds (test_rendered_measurements_path), about 2.5x what it measures (`-s` prints it):
#: raw e12 RMSE 0.16 mm, raw theta12 0.95 mrad, filtered e12 at most 0.15 mm
RAW_E, RAW_THETA, FILTERED_E = 4e-4, 2.5e-3, 4e-4


def test_named_scenarios_and_scenario_file(tmp_path):
    assert NAMED["standard"].leader_vw(2.5) == pytest.approx((0.3, 0.5))
    assert NAMED["steps"].leader_vw(12.0) == (0.3, -0.5) and NAMED["steps"].change_times() == [5, 10, 15]
    f = tmp_path / "mine.yaml"
    f.write_text("name: mine\nduration: 3\nleader: [[0, 0.2, 0.0], [1.5, 0.2, 0.3]]\nnoise: {e: 0.002, alpha: 0.001,"
                 " theta: 0.002}\ndropout: 0.1\nseed: 4\nfollower: {separation: 0.8}\n")
    sc = load_scenario(str(f))
    assert sc.leader_vw(2.0) == (0.2, 0.3) and sc.separation == 0.8 and sc.dropout == 0.1
    f.write_text("duration: -1\n")
    from fidtrack.vision.errors import UsageError

    with pytest.raises(UsageError):
        load_scenario(str(f))
    with pytest.raises(UsageError, match="unknown scenario"):
        load_scenario("nope")


def test_track_writes_csv_summary_and_plots(tmp_path, capsys):
    out = tmp_path / "t"
    assert main(["track", "--scenario", "standard", "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert set(s["filters"]) == {"dukf", "ukf", "ekf"}
    for name, v in s["filters"].items():
        assert v["rmse"]["e"] < s["raw_rmse"]["e"] and v["rmse"]["alpha"] < s["raw_rmse"]["alpha"]
        assert v["rmse"]["v1"] < 0.03
        assert v["converge_s"]["v1"] is not None
        assert v["ms_per_step"] > 0
    rows = list(csv.DictReader((out / "steps.csv").open()))
    assert len(rows) == 601 and {"dukf_w1", "ukf_w1", "ekf_w1", "true_w1", "meas_e"} <= set(rows[0])
    assert (out / "estimates.png").stat().st_size > 10_000 and (out / "errors.png").exists()


def test_dropouts_and_outliers_are_counted_and_cost_little(tmp_path):
    """20 % of frames dropped and 2 % gross outliers: the outliers are gated (and counted) and every RMSE
    stays within 1.5x the clean run's."""
    clean = run_track(NAMED["standard"].with_(seed=3), tmp_path / "clean", plots=False)
    s = run_track(NAMED["standard"].with_(dropout=0.2, outliers=0.02, seed=3), tmp_path / "bad", plots=False)
    assert s["outliers_sent"] > 5
    for name, v in s["filters"].items():
        assert v["gated"] >= 0.8 * s["outliers_sent"]
        for var, r in v["rmse"].items():
            assert r <= 1.5 * clean["filters"][name]["rmse"][var], (name, var)


def test_closed_loop_formation_from_estimates(tmp_path):
    s = run_track(NAMED["standard"], tmp_path, closed_loop=True, plots=False)
    assert s["formation"]["separation_rmse_m"] < 0.1 and s["formation"]["bearing_rmse_deg"] < 5


def test_rendered_measurements_path(renderer, spec, tmp_path):
    """A short run on rendered frames: the same code path as real frames, every frame measured."""
    from fidtrack.vision.app.rendered_measurements import RenderedMeasurements
    from fidtrack.vision.camera.model import CameraModel

    renderer.set_camera(CameraModel.default())
    src = RenderedMeasurements(renderer, CameraModel.default(), spec)
    s = run_track(NAMED["standard"].with_(duration=1.5), tmp_path, source=src, plots=False, skip=0.5)
    assert src.frames == 46 and src.found == src.frames
    print(f"raw RMSE e {s['raw_rmse']['e']:.2e} m, theta {s['raw_rmse']['theta']:.2e} rad; filtered e "
          + ", ".join(f"{k} {v['rmse']['e']:.2e}" for k, v in s["filters"].items()))
    assert s["raw_rmse"]["e"] < RAW_E and s["raw_rmse"]["theta"] < RAW_THETA
    for v in s["filters"].values():
        assert np.isfinite(v["rmse"]["e"]) and v["rmse"]["e"] < FILTERED_E


@pytest.mark.parametrize("argv", [["--filter", "kf9"], ["--measurements", "video"], ["--dropout", "1.5"],
                                  ["--scenario", "missing.yaml"]])
def test_bad_track_arguments(tmp_path, argv, capsys):
    assert main(["track", "--out", str(tmp_path / "x")] + argv) == 2


def test_dead_reckoning_odometry_feeds_the_filters(tmp_path):
    """With odometry: dead-reckoning the filters predict with the follower's estimated (v2, w2) from
    simulated wheels (slip, a mismatched terrain) and a biased gyro; tracking still holds."""
    import csv

    f = tmp_path / "dr.yaml"
    f.write_text("name: dr\nduration: 8\nleader_v: 0.3\nleader_w_sin: {amplitude: 0.3, period: 8}\n"
                 "odometry: dead-reckoning\nseed: 2\n")
    sc = load_scenario(str(f))
    assert sc.odometry == "dead-reckoning"
    s = run_track(sc, tmp_path / "out", ("dukf",), plots=False)
    rows = list(csv.DictReader((tmp_path / "out" / "steps.csv").open()))
    used = np.array([float(r["w2_used"]) for r in rows[1:]])
    cmd = np.array([float(r["w2"]) for r in rows[1:]])
    assert np.abs(used - cmd).max() > 1e-3  # the inputs are estimates, not the commands
    assert s["filters"]["dukf"]["rmse"]["e"] < 0.03 and s["filters"]["dukf"]["rmse"]["alpha"] < 0.01
    f.write_text("odometry: wheels\n")
    from fidtrack.vision.errors import UsageError

    with pytest.raises(UsageError, match="odometry"):
        load_scenario(str(f))


def test_frames_a_filter_gated_are_counted_and_left_out_of_the_taken_ratio(tmp_path):
    """On ``steps`` (synthetic measurements) each w1 step is gated once and re-locked on the next frame:
    the per-frame outcome in steps.csv, the count in the summary, and the filtered / raw ratio over the
    frames taken recomputed here from the rows. Measured (seed of the scenario): 3 gated frames, theta
    ratio 0.92 over every frame and lower over the frames taken."""
    s = run_track(load_scenario("steps"), tmp_path / "s", ("dukf",), plots=False)
    rows = list(csv.DictReader((tmp_path / "s" / "steps.csv").open()))
    late = [r for r in rows if float(r["t"]) > s["skip_s"]]
    gated = [r for r in late if r["dukf_update"] == "gated"]
    f = s["filters"]["dukf"]
    assert len(gated) == f["frames_not_taken"] == f["gated"] == 3
    taken = [r for r in late if r["dukf_update"] in ("accepted", "relocked") and r["meas_theta"] != ""]

    def wrap(a):
        return (a + np.pi) % (2 * np.pi) - np.pi

    est = wrap(np.array([float(r["dukf_theta"]) - float(r["true_theta"]) for r in taken]))
    raw = wrap(np.array([float(r["meas_theta"]) - float(r["true_theta"]) for r in taken]))
    assert f["rmse_over_raw_taken"]["theta"] == pytest.approx(np.sqrt(np.mean(est**2) / np.mean(raw**2)), rel=1e-9)
    assert f["rmse_over_raw_taken"]["theta"] < f["rmse_over_raw"]["theta"]
