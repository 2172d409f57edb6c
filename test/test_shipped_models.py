"""The weights in ``models/``: what the README's cell and ``ptpnet eval`` load by default.

Each folder has a card, loads with ``weights_only=True`` and stays small; the PtPNet, run on a
rendered held-out shoe through the evaluation's own trials, lands its goal waypoint near the
expert's (a broken export or a changed preprocessing shows here as a miss of many centimetres).
"""

from __future__ import annotations

import numpy as np
import pytest

from ptpnet_core.checkpoint import load_checkpoint
from ptpnet_core.evaluate import EvalConfig, load_setup, run_trials
from ptpnet_core.paths import models_dir
from ptpnet_core.predictor import MaskPredictor, TrajectoryPredictor

MODELS = models_dir()
GOAL = 7  # the waypoint where the hook sits in the opening, before the lift


def test_every_shipped_model_has_a_card_and_the_total_stays_small():
    folders = sorted(p for p in MODELS.iterdir() if p.is_dir())
    assert {p.name for p in folders} >= {"ptpnet_compact", "unet"}
    total = 0
    for folder in folders:
        assert (folder / "card.md").is_file(), folder
        ckpt = load_checkpoint(folder / "model.pt")
        assert ckpt["kind"] in ("ptpnet", "unet")
        total += sum(f.stat().st_size for f in folder.iterdir())
    assert total < 25 * 2**20


CONFIG = EvalConfig(dataset=None)  # no dataset here: the expert is planned from its seeds


@pytest.fixture(scope="module")
def setup():
    return load_setup(CONFIG)


def test_shipped_ptpnet_puts_the_hook_near_the_experts_goal(setup):
    predictor = TrajectoryPredictor.from_checkpoint(MODELS / "ptpnet_compact" / "model.pt")
    records = run_trials(lambda frame, mask: predictor.predict(frame.gray, frame.depth_m, mask,
                                                               frame.camera.K),
                         None, ["pump_100", "sneaker_100"], 4, 3, CONFIG, setup,
                         progress=False)
    goal_mm = [1000 * r["translation_error_m"][GOAL] for r in records]
    assert np.median(goal_mm) < 30.0, goal_mm


def test_shipped_unet_finds_the_shoe(setup):
    segmenter = MaskPredictor.from_checkpoint(MODELS / "unet" / "model.pt")
    records = run_trials(lambda frame, mask: frame.T_camera_shoe @ np.eye(4)[None].repeat(9, 0),
                         lambda frame: segmenter.predict(frame.gray, frame.depth_m),
                         ["oxford_000", "boot_100"], 4, 3, CONFIG, setup, progress=False)
    assert np.median([r["iou"] for r in records]) > 0.85
