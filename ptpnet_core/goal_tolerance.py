"""How much goal error a shoe's expert goal tolerates (a diagnostic, beyond the paper).

The network's goal lands 7–11 mm from the expert's, on the training shoes as on the held-out
ones (``docs/measurements.md``, session 20): about as far as the expert's own goals scatter
within a family, since the goal search (``goal_search``) moves each shoe's goal along the finger
in 10 mm steps. Whether a pick survives that error depends on the shoe. This probe measures it:
each candidate goal of the goal search is moved by ``n_errors`` random errors (a translation
with ``translation_m`` standard deviation per axis, and a turn about a uniformly random axis
through E's origin with ``rotation_deg`` standard deviation), and judged as the goal search
judges it (``goal_search.StaticJudge``: the goal, then the straight lift). A shoe's *tolerance*
is the fraction of those errors that still pick: for the goal the expert plans to (the search's
first candidate) and for the most tolerant candidate of its grid.

``python -m ptpnet_core.goal_tolerance --shoes train --json``
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from ptpnet_core import se3
from ptpnet_core.errors import ConfigError, PtpnetError


def error_draws(n: int, translation_m: float, rotation_deg: float, seed: int = 0
                ) -> tuple[np.ndarray, np.ndarray]:
    """``(translations (n, 3) metres, rotations (n, 3, 3))`` of the module docstring's errors,
    the same for a seed.

    :raises ConfigError: for ``n`` < 1 or a negative or non-finite magnitude.
    """
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ConfigError(f"the number of goal errors must be a positive integer, got {n!r}")
    for name, value in (("translation_m", translation_m), ("rotation_deg", rotation_deg)):
        if not (isinstance(value, (int, float)) and np.isfinite(value) and value >= 0):
            raise ConfigError(f"{name} must be a finite number >= 0, got {value!r}")
    rng = np.random.default_rng(seed)
    translations = rng.normal(size=(n, 3)) * translation_m
    axes = rng.normal(size=(n, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.radians(rng.normal(size=n) * rotation_deg)
    return translations, se3.axis_angle_to_matrix(axes, angles)


def moved_goals(T_S_E: np.ndarray, translations: np.ndarray, rotations: np.ndarray
                ) -> np.ndarray:
    """``(C, n, 4, 4)``: each of the ``(C, 4, 4)`` goal poses with each error, the turn about
    its own origin and the translation in S."""
    out = np.repeat(T_S_E[:, None].copy(), len(translations), axis=1)
    out[..., :3, :3] = np.einsum("nij,cjk->cnik", rotations, T_S_E[:, :3, :3])
    out[..., :3, 3] = T_S_E[:, None, :3, 3] + translations[None]
    return out


def tolerance(judge, T_S_E: np.ndarray, translations: np.ndarray, rotations: np.ndarray
              ) -> np.ndarray:
    """``(C,)`` the fraction of the errors after which each goal still picks.

    :param judge: the shoe's ``goal_search.StaticJudge``.
    """
    from ptpnet_core.goal_search import PICKED

    moved = moved_goals(T_S_E, translations, rotations)
    codes, _, _ = judge(moved.reshape(-1, 4, 4))
    return (codes.reshape(moved.shape[:2]) == PICKED).mean(axis=1)


def _offsets(candidate) -> dict:
    return {"along_mm": 1000 * candidate.along_m, "height_mm": 1000 * candidate.height_m,
            "pitch_down_deg": candidate.pitch_down_deg, "yaw_deg": candidate.yaw_deg}


def shoe_tolerance(shoe, config, translations: np.ndarray, rotations: np.ndarray) -> dict:
    """The figures of one shoe: ``candidates`` (how many goal poses pick it), the
    ``clearance_margin_m`` the expert searched them at (``expert.searched_goals``: the narrow
    margin for a narrow opening), and, where there is one, ``expert`` and ``best`` (the
    search's first candidate and the most tolerant one: their ``tolerance`` and offsets from
    the annotation).

    :param config: the ``expert.ExpertConfig`` (its goal search and lift).
    """
    from ptpnet_core.expert import make_checker, searched_goals

    checker = make_checker(shoe, config)
    config, search = searched_goals(shoe, config, checker)
    row = {"family": shoe.family, "candidates": len(search.candidates), "expert": None,
           "best": None, "clearance_margin_m": config.clearance_margin_m}
    if not search.candidates:
        row["reason"] = search.reason
        return row
    tol = tolerance(checker.static_judge(shoe, config),
                    np.array([c.T_S_E for c in search.candidates]), translations, rotations)
    best = int(np.argmax(tol))
    row["expert"] = {"tolerance": float(tol[0]), **_offsets(search.candidates[0])}
    row["best"] = {"tolerance": float(tol[best]), **_offsets(search.candidates[best])}
    return row


def tolerance_report(names, n_errors: int = 200, translation_m: float = 0.006,
                     rotation_deg: float = 4.0, seed: int = 0, config=None) -> dict:
    """``per_shoe`` (``shoe_tolerance``'s rows) and ``per_family`` (``shoes``, ``without_goal``,
    and the mean, min and max of the expert's and of the best goal's tolerance).

    :raises ConfigError: on bad error settings; ``ShoeFormatError`` for an unknown shoe.
    """
    from ptpnet_core.catalog import resolve_shoe
    from ptpnet_core.expert import load_expert_config

    config = load_expert_config() if config is None else config
    translations, rotations = error_draws(n_errors, translation_m, rotation_deg, seed)
    started = time.perf_counter()
    per_shoe = {name: shoe_tolerance(resolve_shoe(name), config, translations, rotations)
                for name in names}
    per_family: dict = {}
    for row in per_shoe.values():
        fam = per_family.setdefault(row["family"], {"shoes": 0, "without_goal": 0,
                                                    "expert": [], "best": []})
        fam["shoes"] += 1
        if row["expert"] is None:
            fam["without_goal"] += 1
            continue
        for key in ("expert", "best"):
            fam[key].append(row[key]["tolerance"])
    for fam in per_family.values():
        for key in ("expert", "best"):
            v = fam[key]
            fam[key] = None if not v else {"mean": float(np.mean(v)), "min": float(np.min(v)),
                                           "max": float(np.max(v))}
    return {"per_shoe": per_shoe, "per_family": per_family, "n_errors": n_errors,
            "translation_m": translation_m, "rotation_deg": rotation_deg, "seed": seed,
            "seconds": time.perf_counter() - started}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m ptpnet_core.goal_tolerance",
        description="How many random goal errors each shoe's expert goal still picks through.")
    parser.add_argument("--shoes", nargs="+", default=["train"],
                        help="shoe names, or one of `ptpnet eval`'s shoe sets (default train)")
    parser.add_argument("--n-errors", type=int, default=200)
    parser.add_argument("--translation-mm", type=float, default=6.0,
                        help="standard deviation per axis (default 6)")
    parser.add_argument("--rotation-deg", type=float, default=4.0,
                        help="standard deviation of the turn (default 4)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = parser.parse_args(argv)
    try:
        names = args.shoes
        from ptpnet_core.evaluate import SHOE_SETS

        if len(names) == 1 and names[0] in SHOE_SETS:
            from ptpnet_core.evaluate import load_eval_config, load_setup, shoe_set

            names = shoe_set(names[0], load_setup(load_eval_config()))
        report = tolerance_report(names, args.n_errors, args.translation_mm / 1000,
                                  args.rotation_deg, args.seed)
    except PtpnetError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    for name, row in report["per_shoe"].items():
        if row["expert"] is None:
            print(f"{name:24s} no goal: {row['reason']}")
        else:
            print(f"{name:24s} {row['candidates']:4d} goals; the expert's tolerates "
                  f"{row['expert']['tolerance']:.2f}, the best {row['best']['tolerance']:.2f}")
    for family, fam in sorted(report["per_family"].items()):
        e = fam["expert"]
        print(f"{family:10s} {fam['shoes']} shoes, {fam['without_goal']} without a goal"
              + ("" if e is None else f"; the expert's goal tolerates {e['mean']:.2f} "
                 f"({e['min']:.2f}-{e['max']:.2f}), the best {fam['best']['mean']:.2f}"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
