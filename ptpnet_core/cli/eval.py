"""``ptpnet eval``: the learned pipeline in simulation on held-out, training or scanned shoes,
judged trial by trial (``ptpnet_core.evaluate``)."""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from ptpnet_core.cli.options import non_negative_int
from ptpnet_core.cli.output import print_json, print_table


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "eval", help="evaluate a trained model in simulation",
        description="Place a shoe anywhere in the camera's view 40-100 cm away, render it with "
                    "the D435 model, segment it (UNet or --gt-mask), predict the trajectory, "
                    "execute it in the robot frame and judge the pick; repeated --n times. "
                    "Prints the success rate with its Wilson 95 % interval, per shoe and "
                    "family, the judge's outcomes, the UNet's IoU and the errors against the "
                    "expert's trajectory.")
    p.add_argument("--model", type=Path, required=True, metavar="DIR",
                   help="PtPNet model folder holding model.pt (or a checkpoint file)")
    p.add_argument("--shoes", choices=("held-out", "train", "validation", "scans"),
                   default="held-out",
                   help="which shoes (default held-out: the held-out instances and family; "
                        "validation: new instances of the training families, for choosing "
                        "between trained models without the held-out shoes)")
    p.add_argument("--unet", type=Path, default=None, metavar="DIR",
                   help="UNet model folder (default models/unet)")
    p.add_argument("--n", type=int, default=50, metavar="N", help="trials (default 50)")
    p.add_argument("--seed", type=non_negative_int, default=0,
                   help="seed of the trials (default 0)")
    p.add_argument("--gt-mask", action="store_true",
                   help="use the rendered ground-truth mask instead of the UNet")
    p.add_argument("--no-refine", action="store_true",
                   help="execute the network's waypoints as they come (the paper), without the "
                        "depth-guided clearance refinement of config/eval.yaml's refine:")
    p.add_argument("--no-completion", action="store_true",
                   help="pass the UNet's mask on as it comes (the paper), without the "
                        "depth-guided completion of config/eval.yaml's completion:")
    p.add_argument("--no-zoom", action="store_true",
                   help="one UNet pass over the whole frame (the paper), without the zoomed "
                        "second pass on far shoes of config/eval.yaml's zoom:")
    p.add_argument("--oracle", choices=("goal", "approach"), default=None,
                   help="diagnostic, not a policy: replace the prediction's goal and lift "
                        "(goal) or its approach waypoints (approach) by the expert's at the "
                        "same pose before refining and judging it, to see how many picks that "
                        "part made perfect would give (the expert sees the whole shoe; shoes "
                        "without an expert plan keep the prediction)")
    p.add_argument("--execute", action="store_true",
                   help="also run each trajectory through the cell's arm (the streamer's IK "
                        "and ruckig timing at config/eval.yaml's path_bound_m, from the robot's "
                        "home) and judge the path it executes, as sim_arm does: the offline "
                        "figure of the cell's picks (trials out of the arm's reach are counted "
                        "as refused)")
    p.add_argument("--config", type=Path, default=None, metavar="YAML",
                   help="evaluation settings (default config/eval.yaml)")
    p.add_argument("--device", default=None, help="cpu or cuda (default from the config)")
    p.add_argument("--workers", type=int, default=1, metavar="N",
                   help="processes that share the trials, one thread each (default 1); the "
                        "figures are those of one process")
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    p.set_defaults(func=run)


def _fmt_rate(r: dict) -> str:
    lo, hi = r["ci95"]
    return f"{100 * r['success_rate']:.0f}% ({r['successes']}/{r['n']}, 95% CI " \
           f"{100 * lo:.0f}-{100 * hi:.0f}%)"


def run(args: argparse.Namespace) -> int:
    from ptpnet_core.errors import ConfigError
    from ptpnet_core.evaluate import evaluate, load_eval_config
    from ptpnet_core.paths import models_dir

    if args.n < 1:
        raise ConfigError(f"--n must be >= 1, got {args.n}")
    overrides = {"device": args.device} if args.device else {}
    config = load_eval_config(args.config, **overrides)
    if args.no_refine:
        config = replace(config, refine=replace(config.refine, enabled=False))
    if args.no_completion:
        config = replace(config, completion=replace(config.completion, enabled=False))
    if args.no_zoom:
        config = replace(config, zoom=replace(config.zoom, enabled=False))
    if args.execute:
        config = replace(config, execute=True)
    unet = None if args.gt_mask else (args.unet or models_dir() / "unet")
    figures = evaluate(args.model, unet, shoes=args.shoes, n=args.n, seed=args.seed,
                       config=config, gt_mask=args.gt_mask, oracle=args.oracle,
                       workers=args.workers)
    if args.json:
        print_json(figures)
        return 0
    print(f"{args.shoes}: success {_fmt_rate(figures)}")
    oracle = figures["oracle"]
    if oracle is not None:
        print(f"oracle: the expert's {oracle['part']} in {oracle['applied']} of "
              f"{oracle['trials']} trials (the rest had no expert plan); not a policy")
    print_table([{"shoe": name, "family": r["family"], "success": _fmt_rate(r)}
                 for name, r in figures["per_shoe"].items()])
    print_table([{"outcome": k, "trials": v} for k, v in figures["outcomes"].items() if v])
    t, r = figures["translation_error_mm"], figures["rotation_error_deg"]
    if t["n"]:
        print(f"error against the expert: translation {t['mean']:.1f} mm mean, "
              f"{t['median']:.1f} mm median; rotation {r['mean']:.1f} deg mean, "
              f"{r['median']:.1f} deg median")
    if figures["unet_iou"] is not None:
        zoom = "" if figures["zoom_iou"] is None else \
            f"; after the second pass {figures['zoom_iou']:.3f}"
        print(f"UNet IoU {figures['unet_iou']:.3f}{zoom}; the mask PtPNet got "
              f"{figures['mask_iou']:.3f}")
    passes = figures["zoom_passes"]
    if passes is not None and figures["zoom"]:
        print(f"zoomed second pass: ran in {passes['second_pass']} of {passes['trials']} frames "
              f"({passes['on_objects']} on the table's objects: no shoe in the first pass)")
    completed = figures["mask_completion"]
    if completed is not None and completed["applied"]:
        print(f"mask completion: applied in {completed['applied']} of {completed['trials']} "
              f"frames, the UNet's outline replaced in {completed['replaced']}")
    refined = figures["refinement"]
    if refined is not None:
        print(f"refinement: {refined['short_of_clearance']} of {refined['trials']} predictions "
              f"came closer than the clearance to the visible shoe, {refined['moved']} moved "
              f"(median largest shift {refined['max_shift_mm_median'] or 0:.1f} mm), "
              f"{refined['still_short']} still short")
    if figures["expert"] is not None:
        print(f"expert trajectory at the same poses: {_fmt_rate(figures['expert'])}")
    executed = figures["executed"]
    if executed is not None:
        line = (f"executed on the arm (path bound {1e3 * figures['path_bound_m']:g} mm): "
                f"{executed['refused']} of {executed['trials']} refused (out of reach)")
        if executed["reached"]:
            line += (f"; of the other {executed['reached']}, {_fmt_rate(executed)} picked "
                     f"as executed against {executed['plan_successes']} as planned; path "
                     f"within {executed['max_deviation_mm']:.2f} mm of the plan, hook path "
                     f"{executed['path_s_median']:.1f} s median")
        print(line)
    return 0
