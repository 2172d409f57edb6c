"""``ptpnet train ptpnet|unet``: train PtPNet or the UNet segmenter from a dataset
(``ptpnet_core.train``). Several GPUs: ``torchrun --nproc_per_node N $(which ptpnet) train
ptpnet ...``."""

from __future__ import annotations

import argparse
from pathlib import Path

from ptpnet_core.cli.output import print_json, print_table

KINDS = ("ptpnet", "unet")


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "train", help="train PtPNet or the UNet segmenter",
        description="Train PtPNet (the paper's trajectory loss, Adam lr 1e-4, weight decay 1e-4, "
                    "batch 64) or the UNet (BCE + Dice on ~15 % of the views) on a dataset made "
                    "by `ptpnet dataset make`. Writes latest.pt, best.pt, model.pt, "
                    "metrics.csv, card.md and train_config.yaml into --out. Under torchrun it "
                    "trains on every process with DistributedDataParallel.")
    p.add_argument("kind", choices=KINDS, help="which network")
    p.add_argument("--config", type=Path, default=None, metavar="YAML",
                   help="training settings (default config/train_<kind>.yaml)")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="run folder (default runs/<kind>)")
    p.add_argument("--resume", action="store_true",
                   help="continue the run in --out from its latest.pt")
    p.add_argument("--max-minutes", type=float, default=None, metavar="M",
                   help="stop cleanly, with a checkpoint, after M minutes of wall-clock time")
    p.add_argument("--max-steps", type=int, default=None, metavar="N",
                   help="stop at N optimiser steps in all")
    p.add_argument("--device", choices=("auto", "cpu", "cuda"), default=None,
                   help="training device (default from the config)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ptpnet_core.train import load_train_config, train

    overrides = {name: value for name, value in (("max_minutes", args.max_minutes),
                                                 ("max_steps", args.max_steps),
                                                 ("device", args.device)) if value is not None}
    config = load_train_config(args.config, kind=args.kind, **overrides)
    out = args.out or Path("runs") / args.kind
    summary = train(config, out, resume=args.resume)
    if summary["rank"] != 0:
        return 0
    if args.json:
        print_json(summary)
        return 0
    print(f"{summary['kind']}: {summary['steps']} steps, {summary['epochs']:.2f} epochs in "
          f"{summary['seconds'] / 60:.1f} min on {summary['world_size']} x {summary['device']} "
          f"(stopped by {summary['stopped']}); model in {out / 'model.pt'}")
    rows = [{"figure": k, "value": v} for k, v in {**summary["train"], **summary["val"]}.items()]
    print_table(rows)
    return 0
