"""CARMEN laser logs (vision/io/carmen.py): FLASER angles and no-returns, ROBOTLASER1, malformed lines named
and skipped, empty or laserless logs refused naming what was expected."""

from __future__ import annotations

import numpy as np
import pytest

from fidtrack.vision.io.carmen import read_carmen
from fidtrack.vision.io.scans import LogError


def _flaser(ranges, odom=(1.0, 2.0, 0.5), t=100.0):
    r = " ".join(f"{v:g}" for v in ranges)
    o = " ".join(f"{v:g}" for v in odom)
    return f"FLASER {len(ranges)} {r} {o} {o} {t:.6f} host {t:.6f}\n"


def test_carmen_flaser_angles_no_return_and_malformed_lines(tmp_path):
    p = tmp_path / "a.log"
    p.write_text("# comment\nPARAM robot_width 0.5\n" + _flaser([1.0, 2.0, 80.0, 81.5, 3.0])
                 + "FLASER 5 1 2 3\n" + "FLASER 5 1 2 x 4 5 0 0 0 0 0 0 1.0 h 1.0\n" + _flaser([4.0] * 5, t=101.0)
                 + "ODOM 1 2 0.5 0.1 0.0 0 102.0 host 102.0\n")
    L = read_carmen(p)
    assert len(L) == 2 and L.counts["FLASER"] == 2 and L.counts["ODOM"] == 1 and L.counts["ignored"] == 1
    assert [n for n, _ in L.skipped] == [4, 5] and L.counts["skipped"] == 2
    s = L.scans[0]
    np.testing.assert_allclose(s.angles, np.radians([-90, -45, 0, 45, 90]), atol=1e-12)
    assert np.isnan(s.ranges[2]) and np.isnan(s.ranges[3]) and s.ranges[4] == 3.0
    np.testing.assert_allclose(s.odom, [1.0, 2.0, 0.5])
    assert s.time == 100.0 and s.line_no == 3


def test_carmen_robotlaser1(tmp_path):
    # type start fov res maxrange acc remission n r.. n_rem laser(x y th) robot(x y th) tv rv fsd ssd turn t h lt
    line = ("ROBOTLASER1 0 -1.5708 3.14159 0.0174 20.0 0.01 0 3 1.0 25.0 2.0 0 "
            "1.1 2.0 0.0 1.0 2.0 0.0 0 0 0 0 0 55.5 host 55.5\n")
    p = tmp_path / "b.log"
    p.write_text(line)
    s = read_carmen(p).scans[0]
    np.testing.assert_allclose(s.angles, [-1.5708, -1.5708 + 3.14159 / 2, -1.5708 + 3.14159])
    assert np.isnan(s.ranges[1]) and s.time == 55.5
    np.testing.assert_allclose(s.laser_offset, [0.1, 0.0, 0.0], atol=1e-12)


@pytest.mark.parametrize("text, want", [("", "empty log"), ("ODOM 1 2 3 0 0 0 1.0 h 1.0\n", "no laser line"),
                                        ("FLASER 3 1 2\n", "no laser line")])
def test_empty_or_laserless_logs_are_errors_naming_what_was_expected(tmp_path, text, want):
    p = tmp_path / "c.log"
    p.write_text(text)
    with pytest.raises(LogError, match=want) as e:
        read_carmen(p)
    assert "FLASER" in str(e.value) and e.value.exit_code == 2
