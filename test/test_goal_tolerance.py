"""The goal-tolerance probe (``ptpnet_core.goal_tolerance``): its errors have the asked size, an
error-free goal keeps the search's verdict, and larger errors are tolerated less."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from ptpnet_core import goal_tolerance
from ptpnet_core.errors import ConfigError
from ptpnet_core.expert import load_expert_config
from ptpnet_core.shoe import ShoeGoal
from ptpnet_core.shoegen import make_shoe


def test_the_errors_have_the_size_asked_for():
    t, R = goal_tolerance.error_draws(4000, 0.006, 4.0, seed=1)
    assert t.shape == (4000, 3) and R.shape == (4000, 3, 3)
    np.testing.assert_allclose(t.std(axis=0), 0.006, rtol=0.05)
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape),
                               atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    angle = np.degrees(np.arccos(np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1, 1)))
    assert np.sqrt(np.mean(angle ** 2)) == pytest.approx(4.0, rel=0.05)
    again = goal_tolerance.error_draws(4000, 0.006, 4.0, seed=1)
    assert np.array_equal(again[0], t) and np.array_equal(again[1], R)
    with pytest.raises(ConfigError, match="positive integer"):
        goal_tolerance.error_draws(0, 0.006, 4.0)
    with pytest.raises(ConfigError, match="translation_m must be a finite number >= 0"):
        goal_tolerance.error_draws(10, -0.001, 4.0)


def test_a_goal_moves_about_its_own_origin():
    T = np.eye(4)[None].copy()
    T[0, :3, 3] = [0.1, 0.0, 0.05]
    t, R = goal_tolerance.error_draws(5, 0.0, 10.0, seed=2)
    moved = goal_tolerance.moved_goals(T, t, R)
    assert moved.shape == (1, 5, 4, 4)
    np.testing.assert_allclose(moved[0, :, :3, 3], np.broadcast_to([0.1, 0.0, 0.05], (5, 3)))
    np.testing.assert_allclose(moved[0, :, :3, :3], R)


@pytest.fixture(scope="module")
def sneaker_rows():
    shoe, config = make_shoe("sneaker", 0), load_expert_config()
    rows = {}
    for name, size in (("none", (0.0, 0.0)), ("small", (0.006, 4.0)), ("large", (0.03, 15.0))):
        t, R = goal_tolerance.error_draws(100, *size, seed=0)
        rows[name] = goal_tolerance.shoe_tolerance(shoe, config, t, R)
    return rows


def test_without_error_every_goal_of_the_search_picks(sneaker_rows):
    row = sneaker_rows["none"]
    assert row["candidates"] > 10 and row["family"] == "sneaker"
    assert row["expert"]["tolerance"] == 1.0 and row["best"]["tolerance"] == 1.0


def test_larger_errors_are_tolerated_less(sneaker_rows):
    small, large = sneaker_rows["small"], sneaker_rows["large"]
    assert large["expert"]["tolerance"] < small["expert"]["tolerance"]
    assert large["expert"]["tolerance"] < 0.8
    # The best candidate is at least as tolerant as the expert's, and the expert's offsets
    # do not depend on the errors.
    for row in (small, large):
        assert row["best"]["tolerance"] >= row["expert"]["tolerance"]
    assert small["expert"]["along_mm"] == large["expert"]["along_mm"]


def test_the_cli_reports_per_family_and_names_an_unknown_shoe(capsys):
    assert goal_tolerance.main(["--shoes", "pump_000", "--n-errors", "20", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    fam = report["per_family"]["pump"]
    assert fam["shoes"] == 1 and fam["without_goal"] == 0
    assert 0.0 <= fam["expert"]["mean"] <= fam["best"]["mean"] <= 1.0
    assert report["per_shoe"]["pump_000"]["clearance_margin_m"] == pytest.approx(0.004)
    assert goal_tolerance.main(["--shoes", "clog_003"]) == 2
    assert "no shoe named 'clog_003'" in capsys.readouterr().err


def test_narrow_openings_are_searched_as_the_expert_plans_them():
    # Since the cavity test lost its ray toward the toe (docs/judge.md) every generated shoe has
    # a goal at the 4 mm margin; a 15 mm one leaves high_heel_002 none, and the expert then
    # plans at the narrow margin, here the usual 4 mm. A goal beside the shoe has none at all.
    config = dataclasses.replace(load_expert_config(), clearance_margin_m=0.015,
                                 narrow_clearance_margin_m=0.004)
    t, R = goal_tolerance.error_draws(20, 0.006, 4.0)
    shoe = make_shoe("high_heel", 2)
    narrow = goal_tolerance.shoe_tolerance(shoe, config, t, R)
    assert narrow["clearance_margin_m"] == pytest.approx(config.narrow_clearance_margin_m)
    assert narrow["candidates"] > 0 and narrow["expert"] is not None
    _, hi = shoe.mesh.bounds()
    beside = dataclasses.replace(shoe, goal=ShoeGoal([0.0, hi[1] + 0.06, 0.05], [1.0, 0, 0]))
    none = goal_tolerance.shoe_tolerance(beside, config, t, R)
    assert none["candidates"] == 0 and none["expert"] is None and none["best"] is None
    assert "no goal pose among the" in none["reason"]
