"""Argument types shared by the verbs, so that a bad value is an argparse usage error (exit 2,
naming the option) before any work starts, never a traceback from deep inside a verb."""

from __future__ import annotations

import argparse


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

