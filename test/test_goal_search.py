"""The expert's goal search: its static judge against ``judge.judge_pick`` (the slow, obvious
reference), its sphere-traced rays against the judge's mesh rays, and the ranking's promises
(deterministic, robust first, the annotation kept when it already holds)."""

import dataclasses

import numpy as np
import pytest

from ptpnet_core import expert, goal_search, se3
from ptpnet_core.catalog import resolve_shoe
from ptpnet_core.judge import Outcome, cast_rays, judge_pick
from ptpnet_core.shoe import ShoeGoal

# The judge's outcomes as the static judge's codes; SLIPS_OFF splits by its message.
_CODES = {Outcome.PICKED: goal_search.PICKED, Outcome.PENETRATES_SHOE: goal_search.PENETRATES,
          Outcome.HITS_TABLE: goal_search.PENETRATES, Outcome.NEAR_MISS: goal_search.NEAR_MISS,
          Outcome.NO_ENGAGEMENT: goal_search.NO_ENGAGEMENT}


def judge_code(verdict) -> int:
    if verdict.outcome == Outcome.NO_ENGAGEMENT and "too late" in verdict.message:
        return goal_search.TOO_LATE
    if verdict.outcome == Outcome.SLIPS_OFF:
        if "of the finger has shoe material" in verdict.message:
            return goal_search.SHORT_HOLD
        return goal_search.NO_SIDE_WALL if "side wall" in verdict.message else goal_search.SLIDES
    return _CODES[verdict.outcome]


@pytest.fixture(scope="module")
def config():
    return expert.load_expert_config()


@pytest.fixture(scope="module")
def checkers(config, tmp_path_factory):
    cache = tmp_path_factory.mktemp("sdf")
    built = {}

    def get(name):
        if name not in built:
            shoe = resolve_shoe(name)
            built[name] = (shoe, expert.make_checker(shoe, config, cache_dir=cache))
        return built[name]

    return get


@pytest.mark.parametrize("name", ["sneaker_000", "high_heel_000"])
def test_static_judge_agrees_with_the_judge_on_goal_and_lift(name, config, checkers):
    shoe, checker = checkers(name)
    static = goal_search.StaticJudge.build(shoe, checker.hook, checker.judge_sdf,
                                           checker.judge_config, config.lift_height_m)
    T, _ = goal_search.candidate_poses(expert.goal_pose(shoe), config)
    codes = static(T)[0]
    # Seeded picks from every outcome the static judge gives, so that each criterion is tested.
    rng = np.random.default_rng(0)
    chosen = np.concatenate([rng.choice(np.flatnonzero(codes == c), min(3, (codes == c).sum()),
                                        replace=False) for c in np.unique(codes)])
    assert len(np.unique(codes[chosen])) >= 3, np.bincount(codes)
    lift = T[chosen].copy()
    lift[:, 2, 3] += config.lift_height_m
    agree = 0
    for i, T_lift in zip(chosen, lift, strict=True):
        verdict = judge_pick(shoe, np.eye(4), np.stack([T[i], T_lift]), checker.hook,
                             checker.judge_config, sdf=checker.judge_sdf)
        agree += judge_code(verdict) == codes[i]
    # Rays through the grid instead of the triangles may flip a case at a threshold, no more.
    assert agree >= len(chosen) - 1, (agree, len(chosen))


def test_sphere_traced_rays_match_mesh_rays(checkers):
    shoe, checker = checkers("pump_000")
    rng = np.random.default_rng(1)
    lo, hi = shoe.mesh.bounds()
    origins = rng.uniform(lo, hi, (300, 3))
    origins = origins[checker.judge_sdf.query(origins) > 0.002][:120]
    directions = rng.normal(size=(len(origins), 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    length = float(np.linalg.norm(hi - lo))
    traced = goal_search.trace_rays(checker.judge_sdf, origins, directions, length)
    exact = cast_rays(shoe.mesh, origins, directions)
    exact[exact > length] = np.inf
    both = np.isfinite(traced) & np.isfinite(exact)
    assert (np.isfinite(traced) == np.isfinite(exact)).mean() >= 0.97
    assert both.sum() >= len(origins) / 3
    # A hit is found no further than the surface and within a millimetre before it.
    err = traced[both] - exact[both]
    assert np.quantile(np.abs(err), 0.95) <= 0.001, np.sort(np.abs(err))[-5:]


def test_ranking_is_deterministic_and_robust_first(config, checkers):
    shoe, checker = checkers("oxford_000")
    static = goal_search.StaticJudge.build(shoe, checker.hook, checker.judge_sdf,
                                           checker.judge_config, config.lift_height_m)
    T_G = expert.goal_pose(shoe)
    a = goal_search.search_goals(shoe, T_G, config, checker.collision, static)
    b = goal_search.search_goals(shoe, T_G, config, checker.collision, static)
    assert [c.T_S_E.tobytes() for c in a.candidates] == [c.T_S_E.tobytes() for c in b.candidates]
    assert a.candidates and a.candidates[0].robust
    robust = [c.robust for c in a.candidates]
    assert robust == sorted(robust, reverse=True)
    assert a.evaluated == sum(a.failures.values()) + len(a.candidates)
    best = a.candidates[0]
    # Every candidate is free at the margin and, at the shoe's own placement, picks.
    T = np.stack([c.T_S_E for c in a.candidates])
    assert (checker.clearance(T) >= config.clearance_margin_m).all()
    assert (static(T)[0] == goal_search.PICKED).all()
    # The best goal holds at all the placement errors: judged there by the real judge.
    for dT in goal_search.placement_offsets(config)[[1, 4, 8, 14]]:
        T_moved = se3.invert(dT) @ best.T_S_E
        lift = T_moved.copy()
        lift[2, 3] += config.lift_height_m
        verdict = judge_pick(shoe, np.eye(4), np.stack([T_moved, lift]), checker.hook,
                             checker.judge_config, sdf=checker.judge_sdf)
        assert verdict.success, verdict.message


def test_an_annotation_that_already_holds_is_kept(config, checkers):
    shoe, checker = checkers("oxford_000")
    best = checker.goal_search(shoe, config).candidates[0]
    assert not best.annotated  # this shoe's annotation holds too little finger
    assert best.score_m >= config.goal_capture_slack_m
    # Annotate the shoe where the search went: the search then stays at the annotation.
    moved = dataclasses.replace(shoe, goal=ShoeGoal(best.T_S_E[:3, 3], best.T_S_E[:3, 0]))
    again = checker.goal_search(moved, config).candidates[0]
    assert again.annotated, again.describe()
    np.testing.assert_allclose(again.T_S_E, best.T_S_E, atol=1e-12)
    assert "the annotated goal (holds" in again.describe()
