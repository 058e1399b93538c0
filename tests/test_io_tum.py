"""TUM trajectories and relation files (vision/io/tum.py, vision/io/relations.py): the one writer behind
``slam``'s trajectories and the per-track files of ``live --tum`` / ``track --tum``, read back by the one
reader; malformed tables refused with the line named."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fidtrack.vision.io.relations import read_relations
from fidtrack.vision.io.scans import LogError
from fidtrack.vision.io.tum import HEADER, TumWriter, read_tum, tum_line, write_tum


def test_write_tum_round_trips_through_read_tum(tmp_path):
    rng = np.random.default_rng(0)
    times = 1_700_000_000.0 + np.cumsum(rng.uniform(0.01, 0.1, 50))
    poses = np.column_stack([rng.uniform(-20, 20, (50, 2)), rng.uniform(-math.pi + 1e-3, math.pi - 1e-3, 50)])
    write_tum(tmp_path / "a.tum", times, poses)
    lines = (tmp_path / "a.tum").read_text().splitlines(True)
    assert lines[0] == HEADER and len(lines) == 51 and all(len(x.split()) == 8 for x in lines[1:])
    back = read_tum(tmp_path / "a.tum")
    np.testing.assert_allclose(back[:, 0], times, rtol=0, atol=1e-6)
    np.testing.assert_allclose(back[:, 1:3], poses[:, :2], rtol=0, atol=1e-9)
    np.testing.assert_allclose(back[:, 3], poses[:, 2], rtol=0, atol=1e-9)


def test_the_track_writer_writes_the_same_lines_as_the_trajectory_writer(tmp_path):
    """A relative state (e12, alpha12, theta12) is the pose (e cos alpha, e sin alpha, theta): one line format."""
    z = [(1.2, 0.3, -0.2), (1.1, -0.1, 0.4), (0.9, 2.5, 3.0)]
    w = TumWriter(tmp_path / "dir")
    for k, zk in enumerate(z):
        w.write("dukf", 10.0 + k, zk)
        w.write_pose("pose", 10.0 + k, zk[0] * math.cos(zk[1]), zk[0] * math.sin(zk[1]), zk[2])
    w.close()
    poses = [(e * math.cos(a), e * math.sin(a), th) for e, a, th in z]
    write_tum(tmp_path / "whole.tum", [10.0, 11.0, 12.0], poses)
    whole = (tmp_path / "whole.tum").read_text()
    assert (tmp_path / "dir" / "dukf.tum").read_text() == whole == (tmp_path / "dir" / "pose.tum").read_text()
    assert whole.splitlines(True)[1] == tum_line(10.0, *poses[0])


def test_relations_and_malformed_tables(tmp_path):
    p = tmp_path / "r.relations"
    p.write_text("# t1 t2 x y z roll pitch yaw\n\n1.0 2.0 0.5 -0.1 0 0 0 0.25\n2.0 3.5 0.4 0.0 0 0 0 -0.1\n")
    np.testing.assert_allclose(read_relations(p), [[1.0, 2.0, 0.5, -0.1, 0.25], [2.0, 3.5, 0.4, 0.0, -0.1]])
    p.write_text("1.0 2.0 0.5 -0.1 0 0 0 0.25\n1.0 2.0 0.5\n")
    with pytest.raises(LogError, match=r"r\.relations:2: a relations line needs 8 fields"):
        read_relations(p)
    (tmp_path / "e.tum").write_text("# nothing\n")
    with pytest.raises(LogError, match="no trajectory lines") as e:
        read_tum(tmp_path / "e.tum")
    assert e.value.exit_code == 2
    with pytest.raises(LogError, match="no such trajectory file"):
        read_tum(tmp_path / "missing.tum")
