"""The template expert's parts that need no shoe: anchoring, the choice of templates, settings.
(A relabelled dataset: test_consistent.py, which has a tiny dataset to relabel.)"""

from __future__ import annotations

import numpy as np
import pytest

from ptpnet_core import se3
from ptpnet_core.errors import ConfigError
from ptpnet_core.route_template import (
    TemplateConfig,
    anchored_route,
    choose_templates,
    template_dataset,
)


def _route(seed: int) -> np.ndarray:
    """Nine random proper poses."""
    rng = np.random.default_rng(seed)
    W = np.tile(np.eye(4), (9, 1, 1))
    for i in range(9):
        W[i, :3, :3] = se3.project_to_so3(rng.normal(size=(3, 3)))
        W[i, :3, 3] = rng.uniform(-0.2, 0.2, 3)
    return W


def test_the_source_approach_moves_rigidly_to_the_target_goal():
    source, target = _route(0), _route(1)
    out = anchored_route(source, target)
    # The target's own start, goal and lift.
    np.testing.assert_array_equal(out[0], target[0])
    np.testing.assert_array_equal(out[-2:], target[-2:])
    # Waypoints 2..7 seen from the goal are the source's seen from its goal.
    np.testing.assert_allclose(se3.invert(out[-2]) @ out[1:-2],
                               se3.invert(source[-2]) @ source[1:-2], atol=1e-12)
    assert se3.is_rotation(out[:, :3, :3]).all()
    # A shoe's own route anchored at itself is its route.
    np.testing.assert_allclose(anchored_route(target, target), target, atol=1e-12)
    with pytest.raises(ConfigError, match="anchored_route needs two"):
        anchored_route(source[:8], target)
    with pytest.raises(ConfigError, match="anchored_route needs two"):
        anchored_route(source[:3], target[:3])


def test_templates_are_chosen_by_greedy_cover():
    accepted = np.array([
        # sources: a  b  c  d
        [1, 0, 0, 1],
        [1, 1, 0, 0],
        [1, 0, 0, 0],
        [0, 1, 1, 0],
        [0, 0, 1, 0],
        [0, 0, 0, 0],   # no source: keeps its own plan
    ], dtype=bool)
    chosen, assignment = choose_templates(accepted, 3)
    # a covers three; then c covers the two left (b covers one of them); nothing covers the last.
    assert chosen == [0, 2]
    np.testing.assert_array_equal(assignment, [0, 0, 0, 2, 2, -1])
    chosen, assignment = choose_templates(accepted, 1)
    assert chosen == [0]
    np.testing.assert_array_equal(assignment, [0, 0, 0, -1, -1, -1])
    # Every target takes a template that it accepts.
    for i, j in enumerate(assignment):
        assert j < 0 or accepted[i, j]
    chosen, assignment = choose_templates(np.zeros((3, 2), dtype=bool), 2)
    assert chosen == [] and (assignment == -1).all()
    with pytest.raises(ConfigError, match=r"\(targets, sources\)"):
        choose_templates(np.ones(4, dtype=bool), 2)


def test_settings_and_arguments_are_checked(tmp_path):
    with pytest.raises(ConfigError, match=r"template\.max_templates"):
        TemplateConfig(max_templates=0)
    with pytest.raises(ConfigError, match=r"template\.clearance_m"):
        TemplateConfig.from_dict({"clearance_m": float("nan")})
    with pytest.raises(ConfigError, match="template"):
        TemplateConfig.from_dict({"families": ["boot"]})
    refine = TemplateConfig(clearance_m=0.006).refine_config()
    assert refine.clearance_m == 0.006 and refine.max_goal_shift_m == 0.0 and not refine.reject
    with pytest.raises(ConfigError, match="families must be a non-empty list"):
        template_dataset(tmp_path, tmp_path / "out", "boot", TemplateConfig())
    with pytest.raises(ConfigError, match="families must be a non-empty list"):
        template_dataset(tmp_path, tmp_path / "out", [], TemplateConfig())
    with pytest.raises(ConfigError, match="workers"):
        template_dataset(tmp_path, tmp_path / "out", ["boot"], TemplateConfig(), workers=0)
