"""Validation of a frozen settings dataclass whose fields carry ``metadata["range"]``.

The refinement's and the mask completion's settings are declared the same way (a default, a
description and a range per field, which ``ptpnet_ros.params`` also turns into ROS parameter
descriptors); :func:`check_ranged_fields` checks and normalises them in ``__post_init__``.
"""

from __future__ import annotations

import math
from dataclasses import fields

from ptpnet_core.errors import ConfigError


def check_ranged_fields(config, section: str) -> None:
    """Check every field of the frozen dataclass ``config`` against its metadata range.

    ``bool`` fields must be booleans; ``int`` fields integers in range; ``float`` fields finite
    numbers in range (stored as float); ``tuple`` fields lists of at most 8 numbers in range
    (stored as a tuple of floats).

    :param section: the name errors give the settings (``"refine"`` → ``refine.gain ...``).
    :raises ConfigError: naming the first bad field.
    """
    for f in fields(config):
        value = getattr(config, f.name)
        kind = str(f.type)
        if kind.startswith("tuple"):
            low, high = f.metadata["range"]
            try:
                values = tuple(float(v) for v in value)
            except (TypeError, ValueError):
                raise ConfigError(f"{section}.{f.name} must be a list of numbers, got "
                                  f"{value!r}") from None
            if len(values) > 8 or not all(math.isfinite(v) and low <= v <= high
                                          for v in values):
                raise ConfigError(f"{section}.{f.name} must hold at most 8 numbers in "
                                  f"[{low}, {high}], got {value!r}")
            object.__setattr__(config, f.name, values)
            continue
        if f.type in ("bool", bool):
            if not isinstance(value, bool):
                raise ConfigError(f"{section}.{f.name} must be true or false, got {value!r}")
            continue
        low, high = f.metadata["range"]
        is_int = f.type in ("int", int)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or (
                is_int and not isinstance(value, int)):
            what = "an integer" if is_int else "a number"
            raise ConfigError(f"{section}.{f.name} must be {what} in [{low}, {high}], "
                              f"got {value!r}")
        if not (math.isfinite(value) and low <= value <= high):
            raise ConfigError(f"{section}.{f.name} must be in [{low}, {high}], got {value!r}")
        if f.type in ("float", float):
            object.__setattr__(config, f.name, float(value))


def from_mapping(cls, data, section: str):
    """``cls(**data)`` for a mapping from YAML (None = all defaults).

    :raises ConfigError: when ``data`` is not a mapping or has an unknown key.
    """
    data = {} if data is None else data
    if not isinstance(data, dict):
        raise ConfigError(f"{section} config must be a mapping, got {type(data).__name__}")
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(f"{section} config has unknown keys {unknown}; expected some of "
                          f"{sorted(known)}")
    return cls(**data)
