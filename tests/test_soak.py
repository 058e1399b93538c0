"""The soak (``bench/bench_soak.py``): a long ``live`` run over frames composed on the fly, with robots entering
and leaving; checkpoints of per-frame percentiles and resident memory. A short run here (450 frames, a
checkpoint every 150); the 100,000-frame run is the bench's (docs/benchmarks.md)."""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest


@pytest.fixture(scope="module")
def bench_soak():
    """The bench script as a module (one generator and one loop for the bench and the test)."""
    path = Path(__file__).resolve().parents[1] / "bench" / "bench_soak.py"
    spec = importlib.util.spec_from_file_location("bench_soak", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def short_soak(bench_soak, tmp_path_factory):
    import contextlib
    import io

    out = tmp_path_factory.mktemp("soak")
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = bench_soak.main(["--frames", "450", "--every", "150", "--out", str(out)])
    return code, buf.getvalue(), out


def test_the_soak_writes_one_line_per_frame_and_a_checkpoint_every_n_frames(short_soak):
    code, printed, out = short_soak
    assert code == 0, printed
    recs = [json.loads(x) for x in (out / "soak.jsonl").read_text().splitlines()]
    assert len(recs) == 450 and all(r["ok"] for r in recs) and [r["frame"] for r in recs] == list(range(450))
    rep = json.loads((out / "soak_report.json").read_text())
    assert [c["frames"] for c in rep["checkpoints"]] == [150, 300, 450]
    for c in rep["checkpoints"]:
        assert 0 < c["p50_ms"] <= c["p90_ms"] <= c["p99_ms"] <= c["max_ms"] and c["rss_mb"] > 10
    assert len([x for x in printed.splitlines() if x.startswith("soak: ") and " frames: per frame p50 " in x]) == 3
    assert "JSON lines: 450 for 450 frames (met)" in printed
    assert rep["rss_growth"] < 1.05  # resident memory over the run: the target of the 100,000-frame soak, here on 450


def test_the_soak_s_robots_enter_leave_and_are_measured_where_they_are(short_soak, bench_soak):
    """Against the generator's truth (``robot_pose``, ``present``): every robot in view is measured and no
    other (0 of 900 robot-frames missed at load 29), the planar measurement's median error e 6.6 mm, alpha 0.75
    mrad, theta 9.0 mrad (composed frames: faces of ~40 px, noise); robots leave (the filters' ``lost`` resets)
    and come back."""
    _, _, out = short_soak
    recs = [json.loads(x) for x in (out / "soak.jsonl").read_text().splitlines()]
    err, missed, extra, sets = [], 0, 0, set()
    for r in recs:
        seen = set()
        for rb in r["robots"]:
            m = rb.get("measurement")
            if not m:
                continue
            seen.add(rb["robot_id"])
            x, y, yaw = bench_soak.robot_pose(rb["robot_id"], r["t"])
            err.append([m["z"][0] - math.hypot(x, y), m["z"][1] - math.atan2(y, x),
                        (m["z"][2] - yaw + math.pi) % (2 * math.pi) - math.pi])
        truth = {i for i in bench_soak.ROBOTS if bench_soak.present(i, r["t"])}
        missed, extra = missed + len(truth - seen), extra + len(seen - truth)
        sets.add(frozenset(truth))
    assert len(sets) == 2  # 15 s: two segments of 8 s, each with another robot away
    assert missed <= 9 and extra == 0, (missed, extra)  # 1 % of 900 robot-frames
    med = np.median(np.abs(err), axis=0)
    assert med[0] < 0.02 and med[1] < 2.5e-3 and med[2] < 0.027, med
    rep = json.loads((out / "soak_report.json").read_text())
    assert rep["summary"]["resets"]["lost"] >= 1, rep["summary"]
