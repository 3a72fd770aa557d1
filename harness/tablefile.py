"""The one table writer: a table as data, written as Markdown (title, notes, pipe table) and CSV.

The paper's tables (``harness.tables``), the ablation (``harness.ablate``) and the report
(``harness.report``, through ``md_value``) share it.
"""
from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass, field

from .files import replacing

__all__ = ["Table", "csv_value", "md_value", "read_csv", "write_table"]


@dataclass
class Table:
    """A table: rows of values under columns; ``notes`` are printed under the title in Markdown."""
    stem: str
    title: str
    columns: list[str]
    rows: list[list]
    notes: list[str] = field(default_factory=list)


def md_value(col: str, v) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if math.isinf(v):
            return "inf"
        if "ssim" in col or "agree" in col:
            return f"{v:.4f}"
        if "fraction" in col or "acne" in col or "off_pixels" in col or "disagree" in col:
            return f"{v:.2e}" if 0 < abs(v) < 1e-3 else f"{v:.4f}"
        a = abs(v)
        return f"{v:.0f}" if a >= 1000 else f"{v:.1f}" if a >= 10 else f"{v:.2f}" if a >= 0.1 else f"{v:.3g}"
    return str(v)


def csv_value(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else f"{v:.6g}"
    return str(v)


def write_table(t: Table, folder: str) -> list[str]:
    """Write ``<stem>.md`` (title, notes, pipe table) and ``<stem>.csv`` (header, rows) into folder."""
    os.makedirs(folder, exist_ok=True)
    md = os.path.join(folder, t.stem + ".md")
    lines = [f"# {t.title}", ""]
    lines += [f"{n}" for n in t.notes] + ([""] if t.notes else [])
    lines.append("| " + " | ".join(t.columns) + " |")
    lines.append("|" + "|".join("---" for _ in t.columns) + "|")
    for r in t.rows:
        lines.append("| " + " | ".join(md_value(c, v) for c, v in zip(t.columns, r)) + " |")
    with replacing(md) as f:
        f.write("\n".join(lines) + "\n")
    path = os.path.join(folder, t.stem + ".csv")
    with replacing(path, newline="") as f:
        w = csv.writer(f)
        w.writerow(t.columns)
        for r in t.rows:
            w.writerow([csv_value(v) for v in r])
    return [md, path]


def read_csv(path: str) -> list[dict]:
    """A table's CSV as dicts of strings (for tests and later analysis)."""
    with open(path, newline="") as f:
        return list(csv.DictReader(f))
