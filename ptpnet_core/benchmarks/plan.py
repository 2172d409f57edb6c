"""``ptpnet bench plan``: the RRT expert's plan time and success rate on every generated family
and the real scans, and collision checks per second.

Each family gets ``--n`` plans (default 20): plan k is on the generated shoe
``<family>_<k mod SHOES_PER_FAMILY>`` with planner seed ``--seed + k``; each scan gets ``--n``
planner seeds. Times are ``plan_time_s`` (planning only; signed-distance grids are built or
loaded from the cache first and reported apart as ``sdf_s``).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

SHOES_PER_FAMILY = 10
DEFAULT_SEEDS = 20


def _figures(plans: list) -> dict:
    times = np.array([p.plan_time_s for p in plans])
    return {
        "n": len(plans),
        "median_s": float(np.median(times)),
        "p95_s": float(np.percentile(times, 95)),
        "success": float(np.mean([p.success for p in plans])),
        "failures": sorted({p.status for p in plans if not p.success}),
    }


def run(args: argparse.Namespace) -> dict:
    from tqdm import tqdm

    from ptpnet_core.catalog import GENERATED_FAMILIES, generated_name, resolve_shoe, scan_names
    from ptpnet_core.collision import measure_checks_per_s
    from ptpnet_core.expert import load_expert_config, make_checker, plan_expert

    n = DEFAULT_SEEDS if args.n is None else args.n
    config = load_expert_config()
    groups = {family: [(generated_name(family, k % SHOES_PER_FAMILY), args.seed + k)
                       for k in range(n)] for family in GENERATED_FAMILIES}
    groups.update({name: [(name, args.seed + k) for k in range(n)] for name in scan_names()})
    t0 = time.perf_counter()
    checkers: dict = {}
    shoes: dict = {}
    sdf_s = 0.0
    per_group: dict = {}
    all_plans = []
    with tqdm(total=sum(len(v) for v in groups.values()), desc="bench plan", unit="plan",
              leave=False) as bar:
        for group, jobs in groups.items():
            plans = []
            for name, seed in jobs:
                if name not in checkers:
                    t_sdf = time.perf_counter()
                    shoes[name] = resolve_shoe(name)
                    checkers[name] = make_checker(shoes[name], config)
                    sdf_s += time.perf_counter() - t_sdf
                plans.append(plan_expert(shoes[name], config, seed, checkers[name]))
                bar.update()
            per_group[group] = _figures(plans)
            all_plans += plans
    overall = _figures(all_plans)
    rng = np.random.default_rng(args.seed)
    checks_per_s = measure_checks_per_s(next(iter(checkers.values())).collision, 100_000, rng)
    return {
        "median_s": overall["median_s"],
        "p95_s": overall["p95_s"],
        "success_rate": overall["success"],
        "plans": overall["n"],
        "checks_per_s": float(checks_per_s),
        "planner_checks_per_s": float(sum(p.collision_checks for p in all_plans)
                                      / sum(p.plan_time_s for p in all_plans)),
        "rotation_sampling": config.rotation_sampling,
        "time_limit_s": config.time_limit_s,
        "sdf_s": sdf_s,
        "wall_s": time.perf_counter() - t0,
        "per_family": per_group,
    }
