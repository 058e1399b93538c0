"""JSON-lines result files (vision/io/jsonl.py): appended one flushed line per record; on resume a torn last
line is dropped and a line that is not a record refused with its number."""

from __future__ import annotations

import json

import pytest

from fidtrack.vision.errors import UsageError
from fidtrack.vision.io.jsonl import JsonlWriter, load_done


def test_append_resume_and_a_torn_last_line(tmp_path, capsys):
    p = tmp_path / "sub" / "r.jsonl"
    assert load_done(p) == ([], set())
    with JsonlWriter(p) as w:
        w.write({"image": "a.png", "ok": True})
        w.write({"image": "b.png", "ok": False})
    with p.open("a") as fh:
        fh.write('{"image": "c.png", "o')  # killed while writing
    recs, done = load_done(p)
    assert done == {"a.png", "b.png"} and [r["ok"] for r in recs] == [True, False]
    assert "torn last line (line 3" in capsys.readouterr().err
    assert p.read_text().count("\n") == 2 and p.read_text().endswith("\n")
    with JsonlWriter(p) as w:
        w.write({"image": "c.png", "ok": True})
    assert [json.loads(x)["image"] for x in p.read_text().splitlines()] == ["a.png", "b.png", "c.png"]


def test_a_foreign_line_is_refused_and_nothing_appended(tmp_path):
    p = tmp_path / "r.jsonl"
    p.write_text('{"image": "a.png"}\nnot json\n{"image": "b.png"}\n')
    before = p.read_text()
    with pytest.raises(UsageError, match="line 2 is not a result record"):
        load_done(p)
    assert p.read_text() == before
    with JsonlWriter(tmp_path / "n.jsonl") as w, pytest.raises(ValueError):  # NaN is not JSON: refused
        w.write({"image": "x", "v": float("nan")})
    assert (tmp_path / "n.jsonl").read_text() == ""
