"""JSON-lines result files that survive being killed: append, flush per line, resume.

One JSON object per line (``detect``, ``render``'s ``truth.jsonl``, ``sweep``'s ``frames.jsonl``); a rerun into
the same file skips the records already there (:func:`load_done`) and appends (:class:`JsonlWriter`).
"""

from __future__ import annotations

import json
import os
from pathlib import Path


def load_done(path: str | Path, key: str = "image") -> tuple[list[dict], set]:
    """Records already in ``path`` and the set of their ``key`` values.

    A torn last line (the run was killed while writing it) is dropped, with a warning on stderr, and the file
    rewritten without it, so appending continues on a clean line. Any other line that is not a JSON record
    with ``key`` means the file is not (only) this run's output: :class:`~fidtrack.vision.errors.UsageError` names its
    line number, and nothing is appended to it.
    """
    import sys

    from fidtrack.vision.errors import UsageError

    path = Path(path)
    if not path.exists():
        return [], set()
    good, recs = [], []
    lines = path.read_bytes().splitlines(keepends=True)
    for k, raw in enumerate(lines, 1):
        try:
            rec = json.loads(raw)
        except ValueError:
            rec = None
        if isinstance(rec, dict) and key in rec:
            good.append(raw if raw.endswith(b"\n") else raw + b"\n")
            recs.append(rec)
        elif k == len(lines) and not raw.endswith(b"\n"):
            print(f"{path}: dropped a torn last line (line {k}, the run was killed while writing it)",
                  file=sys.stderr)
        elif raw.strip():
            raise UsageError(f"{path} line {k} is not a result record (a JSON object with {key!r}); refusing to "
                             "append to it: fix or remove that line, or write to another --out")
    data = b"".join(good)
    if data != path.read_bytes():
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_bytes(data)
        os.replace(tmp, path)
    return recs, {r[key] for r in recs}


class JsonlWriter:
    """Append records to a JSON-lines file, one flushed line each."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = self.path.open("a")

    def write(self, rec: dict) -> None:
        self._fh.write(json.dumps(rec, allow_nan=False) + "\n")
        self._fh.flush()

    def close(self) -> None:
        self._fh.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
