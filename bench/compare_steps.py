"""Compare two tracking runs' ``steps.csv`` column by column (ms columns left out): identical columns, and
the largest absolute difference of each other column.

    python bench/compare_steps.py RUN_A/steps.csv RUN_B/steps.csv
"""

from __future__ import annotations

import csv
import math
import sys


def compare(a_path, b_path) -> dict:
    with open(a_path, newline="") as fa, open(b_path, newline="") as fb:
        a, b = list(csv.DictReader(fa)), list(csv.DictReader(fb))
    keys = [k for k in a[0] if "ms" not in k]
    worst, same = {}, []
    for k in keys:
        d, eq = 0.0, True
        for r, s in zip(a, b):
            if r[k] != s[k]:
                eq = False
                try:
                    d = max(d, abs(float(r[k]) - float(s[k])))
                except ValueError:
                    d = math.inf
        if eq:
            same.append(k)
        else:
            worst[k] = d
    return {"rows": (len(a), len(b)), "identical": same, "differing": worst}


if __name__ == "__main__":
    r = compare(sys.argv[1], sys.argv[2])
    print(f"rows {r['rows'][0]} and {r['rows'][1]}; {len(r['identical'])} columns identical; differing (max abs): "
          + (", ".join(f"{k} {v:.3g}" for k, v in sorted(r["differing"].items(), key=lambda x: -x[1])) or "none"))
