"""``ptpnet bench inference``: the figures the issue names are there, measured, and consistent."""

import argparse
import math

from ptpnet_core.benchmarks import inference
from ptpnet_core.paths import models_dir


def test_bench_inference_reports_every_network_and_whole_frame_figure(monkeypatch):
    monkeypatch.setattr(inference, "WARMUP", 1)
    out = inference.run(argparse.Namespace(n=2, seed=0))
    names = ["compact", "compact_crop", "densenet169", "unet", "compact_predict",
             "compact_crop_predict", "compact_crop_predict_320", "compact_crop_frozen"]
    if (models_dir() / "unet" / "model.pt").is_file():
        names += ["unet_shipped_predict", "unet_shipped_predict_320"]
    for name in names:
        median, p95 = out[f"{name}_ms"], out[f"{name}_p95_ms"]
        assert math.isfinite(median) and 0 < median <= p95, name
    assert out["speedup"] == out["densenet169_ms"] / out["compact_ms"]
    assert out["speedup_frozen"] == out["densenet169_ms"] / out["compact_crop_frozen_ms"]
    # The two stream DenseNet-169 is the paper's: far heavier than the compact net everywhere.
    assert out["speedup"] > 2
    assert str(out["threads"]) in out["by_threads"]
    assert out["compact_crop_input"] == [96, 96]


def test_bench_refine_times_the_refinement_on_evaluation_frames(monkeypatch):
    from ptpnet_core.benchmarks import refine

    monkeypatch.setattr(refine, "REPEATS", 1)
    out = refine.run(argparse.Namespace(n=3, seed=0))
    assert out["n"] == 3 and 0 <= out["moved"] <= 3
    assert math.isfinite(out["refine_ms"]) and 0 < out["refine_ms"] <= out["refine_p95_ms"]
    assert out["predict_ms"] > 0
    # The split figures cover the frames they name.
    assert (out["refine_moved_ms"] is None) == (out["moved"] == 0)
    assert (out["refine_unmoved_ms"] is None) == (out["moved"] + out["fallback"] == 3)
    assert (out["fallback_ms"] is None) == (out["fallback"] == 0)
    assert 0 <= out["rerouted"] <= out["fallback"] <= 3 - out["moved"]


def test_bench_completion_times_the_completion_on_evaluation_frames():
    from ptpnet_core.benchmarks import completion

    out = completion.run(argparse.Namespace(n=3, seed=0))
    assert out["n"] == 3 and 0 <= out["replaced"] <= 3 and out["size"] == [240, 320]
    assert math.isfinite(out["completion_ms"])
    assert 0 < out["completion_ms"] <= out["completion_p95_ms"] and out["unet_ms"] > 0
    assert 0.0 <= out["unet_iou"] <= 1.0 and 0.0 <= out["mask_iou"] <= 1.0
    assert 0 < out["segment_ms"] <= out["segment_p95_ms"] and out["segment_no_zoom_ms"] > 0
    assert 0 <= out["second_pass"] <= 3
    assert 0.0 <= out["zoom_iou"] <= 1.0 and 0.0 <= out["segment_iou"] <= 1.0
    # Without a second pass the zoomed mask is the first pass's.
    assert out["second_pass"] > 0 or out["zoom_iou"] == out["unet_iou"]


def test_bench_motion_times_the_networks_trajectories_beside_the_easy_one(monkeypatch):
    # The synthetic trajectory is timed within the streamer's default path bound; the
    # network's are timed too, on held-out frames, and every frame is either timed or counted
    # as out of the arm's reach.
    from ptpnet_core.benchmarks import motion
    from ptpnet_core.kinematics import DEFAULT_PATH_BOUND_M

    out = motion.run(argparse.Namespace(n=3, seed=0))
    assert out["repetitions"] == 3 and out["path_bound_m"] == DEFAULT_PATH_BOUND_M
    assert 0 < out["max_deviation_m"] <= out["path_bound_m"]
    assert out["network_frames"] == 3
    assert out["network_timed"] + out["network_unreachable"] == 3
    if out["network_timed"]:
        assert 0 < out["network_total_ms_median"] <= out["network_total_ms_p95"]
        assert out["network_ik_ms_median"] > 0 and out["network_timing_ms_median"] > 0
        assert out["network_dense_points_median"] >= 9
        assert 0 < out["network_path_duration_s_median"] < 60
