"""The benchmarks' CSV tables."""
from __future__ import annotations

import csv
from pathlib import Path


def write_rows(path, rows):
    """rows (dicts with the same keys) as a CSV table at path; its folder is made."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    print(f"wrote {path}")
