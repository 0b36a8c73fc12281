"""The paper's reported values (reference/paper_results.csv, copied from its tables)."""

from __future__ import annotations

import csv
from functools import cache
from pathlib import Path

PAPER_CSV = Path(__file__).resolve().parents[2] / "reference" / "paper_results.csv"
"""One value per (table, task, model, metric), as printed in the paper."""


@cache
def paper_values(path: Path = PAPER_CSV) -> dict[tuple[str, str, str, str], str]:
    """{(table, task, model, metric): value as printed}; empty if the file is absent (an
    installed package without the checkout's reference/)."""
    if not path.exists():
        return {}
    with open(path, newline="") as f:
        rows = csv.DictReader(line for line in f if not line.startswith("#"))
        return {(r["table"], r["task"], r["model"], r["metric"]): r["value"] for r in rows}


def paper_value(table: str, task: str, model: str, metric: str) -> str:
    """The paper's value, or '' where it reports none for this cell."""
    return paper_values().get((table, task, model, metric), "")
