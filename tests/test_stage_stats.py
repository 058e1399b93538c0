"""Per-stage timings in every report: :class:`fidtrack.vision.results.StageStats` (medians and p99 per stage in
constant memory) and ``fidtrack live``'s summary line, which prints them."""

from __future__ import annotations

import importlib.util
import json
import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from fidtrack.vision.results import LOOP_STAGES, StageStats, stages_text


def test_stage_percentiles_match_numpy_within_a_bin_in_constant_memory():
    """Against ``np.percentile`` of the same 20,000 frames (lognormal times, a stage never run): each median
    and p99 within the histogram's resolution (1.55 %); the memory after 20,000 frames is what it was after 10."""
    rng = np.random.default_rng(5)
    n = 20_000
    times = {k: rng.lognormal(np.log(m), 0.4, n) for k, m in
             (("image_decode", 4.0), ("detect", 0.6), ("refine", 0.2), ("group", 0.02), ("pose", 0.9),
              ("filter", 0.3))}
    st = StageStats()
    for i in range(n):
        st.add({k: float(v[i]) for k, v in times.items()} | {"unused": 0.0})
        if i == 9:
            size10 = sum(c.nbytes for c in st.counts.values())
    assert sum(c.nbytes for c in st.counts.values()) == size10
    loop = sum(times[k] for k in LOOP_STAGES)
    s = st.summary()
    assert s["frames"] == n and "unused" not in s["stages_ms"] and list(s["stages_ms"])[-1] == "loop"
    for k, ref in [*times.items(), ("loop", loop)]:
        for q, key in ((50, "p50"), (99, "p99")):
            exact = np.percentile(ref, q)
            assert s["stages_ms"][k][key] == pytest.approx(exact, rel=2 * StageStats.RESOLUTION), (k, q)
    text = stages_text(s)
    assert text.startswith("per frame (median ms): image decode ") and "frames/s" in text


@pytest.fixture(scope="module")
def composed_frames(tmp_path_factory):
    """40 frames of the soak's generator (three robots, no GL) written as PNG, named by their times."""
    path = Path(__file__).resolve().parents[1] / "bench" / "bench_soak.py"
    spec = importlib.util.spec_from_file_location("bench_soak", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    from fidtrack.markers.structure import load_structure
    from fidtrack.vision.camera.model import CameraModel

    cam = CameraModel.default()
    src = mod.SoakSource(CameraModel(K=cam.K, dist=np.zeros(5), width=cam.width, height=cam.height,
                                     T_B_C=cam.T_B_C), load_structure(), 40)
    d = tmp_path_factory.mktemp("composed")
    for k in range(40):
        cv2.imwrite(str(d / f"{k / 30:.6f}.png"), src.compose(k / 30))
    return d


def test_live_prints_the_loop_s_stages_and_they_are_the_lines_medians(composed_frames, tmp_path, capsys):
    """``fidtrack live``: exit 0, one line on stdout, naming every stage's median and the loop's; the loop's
    median is the median (inverted CDF) over the JSON lines of detect + refine + group + pose + filter (to the
    line's 3 digits and the histogram's 1.55 %)."""
    from fidtrack.vision.app.cli import main

    out = tmp_path / "live.jsonl"
    code = main(["live", "--source", str(composed_frames), "--out", str(out)])
    printed = capsys.readouterr().out.strip().splitlines()
    assert code == 0 and len(printed) == 1, printed
    line = printed[0]
    for stage in ("detect", "refine", "group", "pose", "filter"):
        assert re.search(rf"\b{stage} [\d.]+", line), (stage, line)
    recs = [json.loads(x) for x in out.read_text().splitlines()]
    # the percentile of StageStats is the inverted-CDF one (the k-th smallest frame, k = ceil(q N / 100)): over
    # 40 frames not the mean of the two middle ones, which under load can lie 5 % apart (126 against 132 ms)
    loop = np.percentile([sum(r["timings_ms"][k] for k in LOOP_STAGES) for r in recs], 50, method="inverted_cdf")
    m = re.search(r"the loop ([\d.]+) ms \((\d+) frames/s\)", line)
    assert m, line
    assert float(m.group(1)) == pytest.approx(loop, rel=2 * StageStats.RESOLUTION + 5e-3)
