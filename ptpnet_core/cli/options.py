"""Argument types shared by the verbs, so that a bad value is an argparse usage error (exit 2,
naming the option) before any work starts, never a traceback from deep inside a verb."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

#: Extensions ``cv2.imwrite`` writes with the OpenCV wheels the project uses.
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None


def non_negative_int(text: str) -> int:
    """``type=`` for counts and seeds that may be 0 (``--seed``): numpy's generators refuse a
    negative seed."""
    value = _int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {value}")
    return value


def positive_int(text: str) -> int:
    """``type=`` for repetition counts (``--n``) that must be at least 1."""
    value = _int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {value}")
    return value


def _finite(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text}")
    return value


def positive_number(text: str) -> float:
    """``type=`` for timeouts and rates: a finite number above 0. NaN compares false with
    everything, so a wait bounded by NaN seconds would never end."""
    value = _finite(text)
    if value <= 0.0:
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text}")
    return value


def non_negative_number(text: str) -> float:
    """``type=`` for a duration that may be 0 (``--stop-after-s``): finite and >= 0."""
    value = _finite(text)
    if value < 0.0:
        raise argparse.ArgumentTypeError(f"must be a number >= 0, got {text}")
    return value


#: ROS domain ids the rmw accepts (Fast DDS maps 0–232 to UDP ports; higher ones overflow).
MAX_DOMAIN_ID = 232


def domain_id(text: str) -> int:
    """``type=`` for ``--domain-id``: an integer in [0, :data:`MAX_DOMAIN_ID`]."""
    value = _int(text)
    if not 0 <= value <= MAX_DOMAIN_ID:
        raise argparse.ArgumentTypeError(
            f"must be a ROS domain id in [0, {MAX_DOMAIN_ID}], got {value}")
    return value


def image_file(text: str) -> Path:
    """``type=`` for an image to write (``--png``): a file name ending in one of
    :data:`IMAGE_SUFFIXES` that is not an existing directory, checked before a long run whose
    result would otherwise be lost when ``cv2.imwrite`` refuses the name at the end."""
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is a directory, expected an image file name")
    if path.suffix.lower() not in IMAGE_SUFFIXES:
        raise argparse.ArgumentTypeError(
            f"{text!r} does not end in an image extension ({', '.join(IMAGE_SUFFIXES)})")
    return path
