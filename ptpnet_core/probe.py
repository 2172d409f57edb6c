"""Does a trained PtPNet find the opening, or place its goal from the shoe's outline?

A pick is decided at the goal: the hook's catch point inside the collar opening, 3 cm above the
insole. Within one generated family the opening sits at nearly the same place behind the heel
and the insole at nearly the same height, so a network can imitate the expert's goals on
held-out shoes of those families while ignoring both, and then miss on a shoe whose opening or
insole is elsewhere (the real scans). This probe moves them and measures how far the predicted
goal follows:

1. for each shoe, the same shape twice more: the opening moved ``opening_shift_m`` toward the
   toe, and the insole raised ``insole_raise_m`` (``shoegen.move_opening_and_insole``, as the
   varied training shoes are made; the annotated goal moves with them, by construction, and
   the move actually made is measured from the goals, not assumed);
2. each of the three shoes at the same ``n`` random placements (``evaluate.trial_frame``),
   rendered, the rendered mask given to the network;
3. the predicted goal (waypoint ``GOAL_INDEX``) brought into the shoe frame; its mean shift
   from the unchanged shoe's, divided by the annotated goal's shift along the same axis: the
   *follow ratio*, 1 for a network that finds the opening, 0 for one that ignores it.

``python -m ptpnet_core.probe --model models/ptpnet_compact --json``
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from ptpnet_core import se3
from ptpnet_core.errors import ConfigError, PtpnetError

GOAL_INDEX = 7
"""The goal waypoint of the 9 (the last one is the lift)."""
DEFAULT_SHOES = ("sneaker_100", "pump_100", "boot_100", "loafer_100", "oxford_000")


def _predicted_goals(predictor, shoe, n: int, seed: int, config, setup) -> np.ndarray:
    from ptpnet_core.evaluate import trial_frame

    goals = []
    for i in range(n):
        _, frame = trial_frame(shoe, np.random.default_rng([seed, i]), config, setup)
        trajectory = predictor.predict(frame.gray, frame.depth_m, frame.mask, frame.camera.K)
        goals.append((se3.invert(frame.T_camera_shoe) @ trajectory)[GOAL_INDEX, :3, 3])
    return np.array(goals)


def goal_follow(predictor, shoe_names=DEFAULT_SHOES, n: int = 8, seed: int = 0,
                opening_shift_m: float = 0.03, insole_raise_m: float = 0.015,
                config=None) -> dict:
    """The probe of the module docstring.

    :param predictor: a ``TrajectoryPredictor``.
    :param shoe_names: plain generated shoes (``<family>_<seed>``).
    :returns: ``per_shoe`` (for each: ``opening`` and ``insole``, each ``true_shift_mm`` and
        ``predicted_shift_mm`` along the moved axis, x or z of S, and ``follow``), and the
        means ``opening_follow`` and ``insole_follow``.
    :raises ConfigError: for a shoe that is not a plain generated one, or n < 1.
    """
    from ptpnet_core.catalog import parse_generated_name
    from ptpnet_core.evaluate import load_eval_config, load_setup
    from ptpnet_core.shoegen import make_shoe, move_opening_and_insole, params_of, shoe_from_params

    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ConfigError(f"n must be an integer >= 1 placements, got {n!r}")
    config = load_eval_config() if config is None else config
    setup = load_setup(config)
    per_shoe = {}
    for name in shoe_names:
        parsed = parse_generated_name(name)
        if parsed is None or parsed.varied:
            raise ConfigError(f"the probe moves a plain generated shoe's opening; {name!r} is not "
                              "one (<family>_<seed>)")
        base = make_shoe(parsed.family, parsed.seed)
        params = params_of(base)
        base_goals = _predicted_goals(predictor, base, n, seed, config, setup)
        row = {}
        for what, axis, moved in (
                ("opening", 0, move_opening_and_insole(
                    params, shift_frac=opening_shift_m / params.length_m)),
                ("insole", 2, move_opening_and_insole(params, insole_raise_m=insole_raise_m))):
            shoe = shoe_from_params(parsed.family, moved, f"{name}_{what}_moved")
            true = float(shoe.goal.position[axis] - base.goal.position[axis])
            predicted = float((_predicted_goals(predictor, shoe, n, seed, config, setup)
                               - base_goals)[:, axis].mean())
            row[what] = {"true_shift_mm": 1e3 * true, "predicted_shift_mm": 1e3 * predicted,
                         "follow": predicted / true if abs(true) > 1e-4 else None}
        per_shoe[name] = row

    def mean(what):
        values = [r[what]["follow"] for r in per_shoe.values() if r[what]["follow"] is not None]
        return float(np.mean(values)) if values else None

    return {"per_shoe": per_shoe, "opening_follow": mean("opening"),
            "insole_follow": mean("insole"), "n": n, "seed": seed,
            "opening_shift_m": opening_shift_m, "insole_raise_m": insole_raise_m}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m ptpnet_core.probe",
        description="How far a PtPNet's goal follows a shoe's opening and insole when they move.")
    parser.add_argument("--model", required=True, help="PtPNet checkpoint or model folder")
    parser.add_argument("--shoes", nargs="+", default=list(DEFAULT_SHOES))
    parser.add_argument("--n", type=int, default=8, help="placements per shoe (default 8)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = parser.parse_args(argv)
    try:
        from ptpnet_core.evaluate import model_path
        from ptpnet_core.predictor import TrajectoryPredictor

        predictor = TrajectoryPredictor.from_checkpoint(model_path(args.model, "ptpnet"), "cpu")
        figures = goal_follow(predictor, args.shoes, args.n, args.seed)
    except PtpnetError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    figures["model"] = args.model
    if args.json:
        print(json.dumps(figures, indent=2))
    else:
        for name, row in figures["per_shoe"].items():
            print(f"{name:14s} opening {row['opening']['predicted_shift_mm']:+5.1f} of "
                  f"{row['opening']['true_shift_mm']:+5.1f} mm, insole "
                  f"{row['insole']['predicted_shift_mm']:+5.1f} of "
                  f"{row['insole']['true_shift_mm']:+5.1f} mm")
        print(f"follow: opening {figures['opening_follow']:.2f}, "
              f"insole {figures['insole_follow']:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
