"""A template expert: one family's shoes relabelled with a few shared routes instead of one RRT
route each.

Beyond the paper. The RRT expert plans one trajectory per shoe, and which way it passes a tall
collar is its seed's choice: the 29 training boots of ``data/ptpnet_clear`` have 29 different
routes (their waypoints 2–6 spread 44–58 mm about the family mean), and the compact PtPNet
picks 8 of 20 trials on the training boots themselves, against 19 of 20 on loafers, pumps and
sneakers (``ptpnet eval --shoes train``). Planning more seeds and keeping the most typical one
(``ptpnet_core.consistent``) narrowed the spread by a fifth and picked no more. Here the routes
are not chosen among RRT answers but shared: a boot's route is another boot's, moved to its own
goal and pushed off its own surface.

For each family named:

1. **Anchoring.** A source shoe's expert route, expressed relative to its goal waypoint
   (T_goal⁻¹ · W), is placed at the target shoe's goal: W' = G_target · T_goal⁻¹ · W. The start
   (waypoint 1) and the goal and lift stay the target's own expert waypoints: only the approach
   in between is borrowed.
2. **Fitting.** The approach waypoints are pushed off the target's whole surface (its mesh
   vertices) by ``refine.refine_against_points``: the cell's depth-guided clearance, here
   against the surface the expert knows, with the goal fixed and the whole hook checked.
3. **Acceptance.** The fitted trajectory must pick the target shoe (``judge.judge_pick``) and
   be as robust as the expert's: over every placement error the expert plans for
   (``expert._placement_clearance``) its approach keeps the expert's floor
   (``expert._robust_floor``), or at least the clearance of the shoe's own plan where that plan
   is one of the expert's fallbacks below the floor.
4. **Choice of templates.** Every source route is fitted to every target of its family
   (``route_matrix``). The template picking the most targets is taken first, then the one
   picking most of those left, up to ``max_templates``; each target takes the first template
   that picks it (``choose_templates``). Targets that no template picks keep their own RRT
   plan. Sources are the family's training shoes; targets are every shoe of the family in the
   dataset (the held-out ones get the same templates, so that validation measures the same
   expert).

``ptpnet dataset template SRC --out DIR --families boot --workers 2`` writes the relabelled
copy (``template_dataset``), images hard-linked as ``ptpnet dataset relabel`` does; the
manifest records, per shoe, which template it took (``template``) and the figures of the choice.

Measured on ``data/ptpnet_clear``'s boots (``docs/measurements.md``, session 19): three routes
serve 29 of the 30 boots (boot_007's 19, boot_006's 8, boot_016's 2) in 2 min 53 s on two
workers. Run 3 of the PtPNet continued on them (run 4, the shipped weights since session 20;
``models/ptpnet_compact/card.md``) picks 78 of 100 training-shoe trials against 72 (boots
10 / 20 against 8), 325 of 400 on validation shoes against 309 (boots 46 / 80 against 31) and
328 of 400 held-out ones against 323 (boots 13 / 36 against 5).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ptpnet_core import se3
from ptpnet_core.errors import ConfigError
from ptpnet_core.fieldcheck import check_ranged_fields, from_mapping

#: Index of the goal waypoint in the expert's 9 (the lift follows it).
_GOAL = -2


@dataclass(frozen=True)
class TemplateConfig:
    """Settings of :func:`template_dataset` (metres).

    :raises ConfigError: naming the field.
    """

    max_templates: int = field(default=3, metadata={
        "description": "shared routes per family at most", "range": (1, 64)})
    clearance_m: float = field(default=0.004, metadata={
        "description": "gap the fitting keeps between the hook and the shoe's surface points",
        "range": (0.0, 0.05)})
    max_shift_m: float = field(default=0.05, metadata={
        "description": "largest shift of one approach waypoint while fitting",
        "range": (0.0, 0.2)})
    iterations: int = field(default=80, metadata={
        "description": "push rounds at most per start", "range": (1, 1000)})
    restart_offsets_m: tuple[float, ...] = field(default=(-0.02, -0.01, 0.01, 0.02), metadata={
        "description": "restarts along the lift direction where the pushes stall",
        "range": (-0.05, 0.05)})
    hook_height_m: float = field(default=0.3, metadata={
        "description": "hook spheres up to this height above the catch point are fitted",
        "range": (0.0, 1.0)})

    def __post_init__(self) -> None:
        check_ranged_fields(self, "template")

    @classmethod
    def from_dict(cls, data) -> TemplateConfig:
        return from_mapping(cls, data, "template")

    def refine_config(self):
        """The ``refine.RefineConfig`` of step 2: the goal fixed, nothing rejected."""
        from ptpnet_core.refine import RefineConfig

        return RefineConfig(clearance_m=self.clearance_m, max_shift_m=self.max_shift_m,
                            max_goal_shift_m=0.0, iterations=self.iterations,
                            restart_offsets_m=self.restart_offsets_m,
                            hook_height_m=self.hook_height_m, max_points=10**6,
                            reject=False)


def anchored_route(W_source: np.ndarray, W_target: np.ndarray) -> np.ndarray:
    """The source's route at the target's goal (module docstring, 1): (N, 4, 4) T_S_E with the
    target's start, goal and lift and the source's approach moved rigidly with the goal.

    :raises ConfigError: on trajectories of other shapes or lengths.
    """
    W_source = np.asarray(W_source, dtype=np.float64)
    W_target = np.asarray(W_target, dtype=np.float64)
    if W_source.ndim != 3 or W_source.shape[1:] != (4, 4) or W_source.shape != W_target.shape \
            or len(W_source) < 4:
        raise ConfigError(f"anchored_route needs two (N >= 4, 4, 4) trajectories of one length, "
                          f"got {W_source.shape} and {W_target.shape}")
    out = W_target[_GOAL] @ se3.invert(W_source[_GOAL]) @ W_source
    out[0] = W_target[0]
    out[_GOAL:] = W_target[_GOAL:]
    return out


@dataclass(frozen=True)
class Fit:
    """One source route fitted to one target shoe.

    :param trajectory: (N, 4, 4) T_S_E after the pushes.
    :param picks: whether the judge says it picks the shoe.
    :param robust: whether its approach clears the shoe at every placement error the expert
        plans for.
    :param outcome: the judge's outcome name.
    :param clearance_m: the approach's smallest clearance over those placements.
    """

    trajectory: np.ndarray
    picks: bool
    robust: bool
    outcome: str
    clearance_m: float

    @property
    def accepted(self) -> bool:
        return self.picks and self.robust


def fit_route(W_source: np.ndarray, W_target: np.ndarray, shoe, checker, planner,
              config: TemplateConfig, floor_m: float | None = None) -> Fit:
    """Steps 1–3 of the module docstring for one source route and one target shoe.

    :param checker: the target's ``expert.ShoeChecker`` (``expert.make_checker``).
    :param planner: the dataset's ``expert.ExpertConfig``.
    :param floor_m: the clearance over the placements that counts as robust (default the
        expert's ``_robust_floor``).
    """
    from ptpnet_core.expert import _placement_clearance, _robust_floor
    from ptpnet_core.judge import densify_waypoints, judge_pick
    from ptpnet_core.refine import refine_against_points

    route = anchored_route(W_source, W_target)
    points = np.asarray(shoe.mesh.vertices, dtype=np.float64)
    fitted = refine_against_points(route, points, checker.hook, config.refine_config())
    W = fitted.trajectory
    cfg = checker.judge_config
    verdict = judge_pick(shoe, np.eye(4), densify_waypoints(W, checker.hook, cfg.max_step_m),
                         checker.hook, cfg, sdf=checker.judge_sdf)
    clearance, _ = _placement_clearance(checker, planner, W[:-1])
    floor = _robust_floor(cfg) if floor_m is None else floor_m
    return Fit(W, bool(verdict.success), clearance >= floor,
               verdict.outcome.value, float(clearance))


def route_matrix(targets: dict[str, np.ndarray], sources: dict[str, np.ndarray], planner,
                 config: TemplateConfig, workers: int = 1, progress: bool = True
                 ) -> tuple[np.ndarray, dict[tuple[str, str], np.ndarray]]:
    """Every source route fitted to every target shoe.

    :param targets: per target shoe, its own expert trajectory (N, 4, 4) T_S_E.
    :param sources: per source shoe, its expert trajectory.
    :returns: ``accepted`` (T, S) bool in the dicts' orders, and the accepted fits'
        trajectories by (target, source).
    """
    from ptpnet_core.dataset import map_jobs

    names = list(sources)
    jobs = [(t, targets[t], [sources[s] for s in names], planner, config) for t in targets]
    rows = dict(map_jobs(_fit_row_job, jobs, workers, "templates", progress))
    accepted = np.zeros((len(targets), len(names)), dtype=bool)
    fits = {}
    for i, t in enumerate(targets):
        for j, s in enumerate(names):
            W = rows[t][j]
            if W is not None:
                accepted[i, j] = True
                fits[(t, s)] = W
    return accepted, fits


def _fit_row_job(job: tuple) -> tuple[str, list[np.ndarray | None]]:
    from ptpnet_core.catalog import resolve_shoe
    from ptpnet_core.expert import _placement_clearance, _robust_floor, make_checker

    target, W_target, sources, planner, config = job
    shoe = resolve_shoe(target)
    checker = make_checker(shoe, planner)
    own, _ = _placement_clearance(checker, planner, W_target[:-1])
    floor = min(_robust_floor(checker.judge_config), own)
    row = []
    for W_source in sources:
        fit = fit_route(W_source, W_target, shoe, checker, planner, config, floor)
        row.append(fit.trajectory if fit.accepted else None)
    return target, row


def choose_templates(accepted: np.ndarray, max_templates: int) -> tuple[list[int], np.ndarray]:
    """Greedy cover (module docstring, 4).

    :param accepted: (T, S) whether source j's route, fitted, is accepted for target i.
    :returns: the chosen sources' indices in the order chosen, and per target the index of the
        source it takes (−1: none, it keeps its own plan).
    """
    accepted = np.asarray(accepted, dtype=bool)
    if accepted.ndim != 2:
        raise ConfigError(f"accepted must be (targets, sources), got {accepted.shape}")
    left = np.ones(len(accepted), dtype=bool)
    chosen: list[int] = []
    assignment = np.full(len(accepted), -1)
    while len(chosen) < max_templates and left.any():
        cover = (accepted & left[:, None]).sum(axis=0)
        j = int(np.argmax(cover))
        if cover[j] == 0:
            break
        chosen.append(j)
        hit = left & accepted[:, j]
        assignment[hit] = j
        left &= ~hit
    return chosen, assignment


def template_dataset(src: str | Path, out: str | Path, families: list[str] | tuple[str, ...],
                     config: TemplateConfig, workers: int = 1, progress: bool = True,
                     overwrite: bool = False) -> dict:
    """Write ``out``: the dataset ``src`` with the shoes of ``families`` relabelled with
    shared routes (module docstring); every other shoe keeps its trajectory.

    :returns: a summary: per family the templates (source shoes), how many shoes each took and
        how many kept their own plan, and the spread of the waypoints before and after.
    :raises ConfigError: if ``out`` holds a dataset and ``overwrite`` is off, ``out`` is
        ``src``, ``workers`` < 1, ``families`` is not a non-empty list of names, or a family
        has no training shoe with a plan.
    :raises ShoeFormatError: if ``src`` is not a dataset.
    """
    from ptpnet_core.consistent import waypoint_spread_mm, write_manifest, write_relabelled
    from ptpnet_core.dataset import MANIFEST_NAME, DatasetConfig, load_manifest

    src, out = Path(src), Path(out)
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"workers must be an integer >= 1, got {workers!r}")
    if isinstance(families, str) or not families or \
            not all(isinstance(f, str) and f for f in families):
        raise ConfigError(f"families must be a non-empty list of family names, got "
                          f"{families!r}")
    manifest = load_manifest(src)
    if out.resolve() == src.resolve():
        raise ConfigError(f"--out {out} is the source dataset; relabelling writes a new one")
    if (out / MANIFEST_NAME).exists() and not overwrite:
        raise ConfigError(f"{out} already holds a dataset ({MANIFEST_NAME}); choose another "
                          "--out or remove it")
    known = {r["family"] for r in manifest.shoes.values()}
    unknown = [f for f in families if f not in known]
    if unknown:
        raise ConfigError(f"no shoe of family {unknown} in {src}; its families: "
                          f"{sorted(known)}")
    planner = DatasetConfig.from_dict(manifest.config).planner
    train = set(manifest.shoes_in("train"))
    own = {name: se3.waypoints_to_matrices(np.asarray(r["trajectory_S"], dtype=np.float64))
           for name, r in manifest.shoes.items()}
    chosen = {name: (W, {"template": None}) for name, W in own.items()}
    report = {}
    for family in families:
        members = [n for n, r in manifest.shoes.items() if r["family"] == family]
        sources = {n: own[n] for n in members if n in train}
        if not sources:
            raise ConfigError(f"family {family!r} has no training shoe with a plan in {src}: "
                              "no route to share")
        targets = {n: own[n] for n in members}
        accepted, fits = route_matrix(targets, sources, planner, config, workers, progress)
        picks, assignment = choose_templates(accepted, config.max_templates)
        names, source_names = list(targets), list(sources)
        for i, t in enumerate(names):
            j = int(assignment[i])
            if j >= 0:
                s = source_names[j]
                chosen[t] = (fits[(t, s)], {"template": s, "routes_accepted":
                                            int(accepted[i].sum())})
            else:
                chosen[t] = (own[t], {"template": None, "routes_accepted": 0})
        ref = [t for t in names if t in train]
        report[family] = {
            "templates": [source_names[j] for j in picks],
            "shoes_per_template": {source_names[j]: int((assignment == j).sum()) for j in picks},
            "kept_own_plan": int((assignment < 0).sum()),
            "shoes": len(names),
            "accepted_per_source": dict(zip(source_names, accepted.sum(axis=0).tolist(),
                                            strict=True)),
            "spread_per_waypoint": {
                "before_mm": waypoint_spread_mm([own[t] for t in ref]),
                "after_mm": waypoint_spread_mm([chosen[t][0] for t in ref])}}
    records = write_relabelled(src, out, manifest, chosen, "template", progress)
    summary = {"source": str(src), "shoes": len(records),
               "changed": sum(1 for n in records if chosen[n][1]["template"] is not None),
               "families": report, "config": asdict(config)}
    write_manifest(src, out, records, "template", summary)
    return summary

