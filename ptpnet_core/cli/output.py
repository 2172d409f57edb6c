"""Shared output helpers for verbs: JSON for scripts, aligned tables for people."""

from __future__ import annotations

import json
import sys

import numpy as np


def _default(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"cannot write {type(value).__name__} as JSON")


def print_json(data) -> None:
    """Print ``data`` as JSON on stdout (numpy arrays and scalars become lists and numbers)."""
    json.dump(data, sys.stdout, indent=2, default=_default)
    sys.stdout.write("\n")


def print_table(rows: list[dict], columns: list[str] | None = None) -> None:
    """Print a list of flat dicts as an aligned text table."""
    if not rows:
        print("(none)")
        return
    columns = columns or list(rows[0])
    cells = [[_fmt(row.get(c, "")) for c in columns] for row in rows]
    widths = [max(len(c), *(len(r[i]) for r in cells)) for i, c in enumerate(columns)]
    print("  ".join(c.ljust(w) for c, w in zip(columns, widths, strict=True)))
    for r in cells:
        print("  ".join(v.ljust(w) for v, w in zip(r, widths, strict=True)))


def _fmt(value) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)
