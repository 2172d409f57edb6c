"""Shared output helpers for verbs: JSON for scripts, aligned tables for people."""

from __future__ import annotations

import json
import math
import sys

import numpy as np


def _default(value):
    raise TypeError(f"cannot write {type(value).__name__} as JSON")


def finite_json(data):
    """``data`` with numpy arrays and scalars made lists and numbers, tuples made lists, and
    every NaN or infinite float made ``None``, through dicts and lists at any depth: JSON has
    no NaN, and strict parsers refuse the ``NaN`` that ``json.dump`` writes by default."""
    if isinstance(data, dict):
        return {key: finite_json(value) for key, value in data.items()}
    if isinstance(data, (list, tuple)):
        return [finite_json(value) for value in data]
    if isinstance(data, np.ndarray):
        return finite_json(data.tolist())
    if isinstance(data, np.generic):
        return finite_json(data.item())
    if isinstance(data, float) and not math.isfinite(data):
        return None
    return data


def print_json(data) -> None:
    """Print ``data`` as strict JSON on stdout: numpy arrays and scalars become lists and
    numbers, and a NaN or infinite float (a failed plan's clearance, a figure of no trials)
    becomes ``null`` (:func:`finite_json`)."""
    json.dump(finite_json(data), sys.stdout, indent=2, default=_default, allow_nan=False)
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
