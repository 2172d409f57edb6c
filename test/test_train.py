"""Training: configs, overfitting one batch, checkpoint + resume, the metrics CSV, DDP in a world
of one, validation figures against the predictor, and the ``train`` verb."""

from __future__ import annotations

import csv
import json
import shutil
import socket
from dataclasses import replace

import numpy as np
import pytest
import torch
import yaml

from ptpnet_core import se3
from ptpnet_core.augment import AugmentConfig
from ptpnet_core.checkpoint import build_model, load_checkpoint
from ptpnet_core.cli import main
from ptpnet_core.dataset import DatasetConfig, RigDataset, make_dataset
from ptpnet_core.errors import ConfigError, ShoeFormatError
from ptpnet_core.models import PtPNetConfig, UNetConfig
from ptpnet_core.paths import config_dir
from ptpnet_core.predictor import TrajectoryPredictor
from ptpnet_core.train import (
    CSV_COLUMNS,
    METRICS_CSV,
    TrainConfig,
    load_train_config,
    train,
    trajectory_vector,
)

TINY_PTPNET = PtPNetConfig.compact(input_size=(48, 64), features=16, hidden=(32,))
TINY_CROP = PtPNetConfig.compact_crop(input_size=(48, 48), features=16, hidden=(32,))
TINY_UNET = UNetConfig(input_size=(48, 64), base_channels=8, levels=3)


@pytest.fixture(scope="module")
def dataset_root(tmp_path_factory):
    """One training shoe and one held-out-family shoe, 8 views each at 160×120."""
    root = tmp_path_factory.mktemp("dataset")
    data = {
        "seed": 5, "width": 160, "height": 120,
        "rig": {"file": "rig.yaml", "elevations_deg": [35.0, 50.0], "azimuths_deg": [0.0, 90.0],
                "stops": 4, "step_deg": 90.0},
        "scenes_per_shoe": 1, "max_distractors": 1,
        "splits": {"train_families": ["pump"], "held_out_family": "sneaker", "n_train": 1,
                   "n_held_out_instances": 0, "n_held_out_family": 1, "include_scans": False},
    }
    make_dataset(DatasetConfig.from_dict(data, base_dir=config_dir()), root, progress=False)
    return root


def _config(root, kind="ptpnet", **changes) -> TrainConfig:
    values = {"kind": kind, "model": TINY_PTPNET if kind == "ptpnet" else TINY_UNET,
              "dataset": str(root), "batch_size": 8, "epochs": None, "max_steps": 6,
              "lr": 1e-3, "workers": 0, "device": "cpu", "val_every_steps": 5,
              "log_every_steps": 1, "val_max_samples": 4, "progress": False}
    values.update(changes)
    return TrainConfig(**values)


def _rows(out) -> list[dict]:
    with (out / METRICS_CSV).open(newline="") as f:
        return list(csv.DictReader(f))


# ---------------------------------------------------------------------------------------------
# Configuration


def test_shipped_configs_are_the_papers_optimiser():
    for kind in ("ptpnet", "unet"):
        config = load_train_config(kind=kind)
        assert config.kind == kind
        assert (config.lr, config.weight_decay, config.batch_size) == (1e-4, 1e-4, 64)
        assert config.val_splits == ("held_out_instances", "held_out_family")
        assert config.augment is not None and config.augment.view.enabled
        assert TrainConfig.from_dict(config.to_dict(), kind=kind) == config
    ptpnet = load_train_config(kind="ptpnet")
    assert ptpnet.epochs == 1000 and ptpnet.model == PtPNetConfig.compact()
    assert load_train_config(kind="unet").subset_fraction == 0.15


def test_config_errors_name_the_field(tmp_path):
    good = _config(tmp_path).to_dict()
    cases = [
        ({"lr": -1.0}, r"train\.lr must be a number in \(0\.0, 10\.0\], got -1\.0"),
        ({"batch_size": 0}, r"train\.batch_size must be an integer"),
        ({"epochs": None, "max_steps": None}, r"train\.epochs and train\.max_steps are both null"),
        ({"device": "tpu"}, r"train\.device must be one of \['auto', 'cpu', 'cuda'\], got 'tpu'"),
        ({"val_splits": ["train"]}, r"train\.val_splits \['train'\] includes the training split"),
        ({"val_splits": ["test"]}, r"train\.val_splits\[\] must be one of"),
        ({"model": {"features": 0}}, r"train\.model: PtPNetConfig\.features must be a positive"),
        ({"model": {"preset": "huge"}},
         r"train\.model\.preset must be 'paper', 'compact' or 'compact_crop'"),
        ({"loss": {"dice_weight": 1.0}}, r"train\.loss has unknown keys \['dice_weight'\]"),
        ({"subset_fraction": 0.0}, r"train\.subset_fraction must be a number in \(0\.0, 1\.0\]"),
        ({"ddp": "maybe"}, r"train\.ddp must be one of"),
        ({"lr_milestones": [5, 3]}, r"train\.lr_milestones must increase strictly"),
        ({"lr_milestones": 5}, r"train\.lr_milestones must be a list of step counts"),
        ({"lr_gamma": 0.0}, r"train\.lr_gamma must be a number in \(0\.0, 1\.0\]"),
        ({"optimiser": "sgd"}, r"unknown keys \['optimiser'\]"),
        ({"val_every_steps": 500, "snapshot_every_steps": 1200},
         r"train\.snapshot_every_steps \(1200\) must be a multiple of val_every_steps \(500\)"),
    ]
    for change, message in cases:
        with pytest.raises(ConfigError, match=message):
            TrainConfig.from_dict({**good, **change})
    with pytest.raises(ConfigError, match=r"train\.kind is 'ptpnet' in the config but 'unet'"):
        TrainConfig.from_dict(good, kind="unet")
    unet = {**_config(tmp_path, "unet").to_dict(),
            "augment": {"segmentation": {"enabled": True}}}
    with pytest.raises(ConfigError, match=r"segmentation\.enabled must be false for the UNet"):
        TrainConfig.from_dict(unet)
    with pytest.raises(ConfigError, match="cannot read train config"):
        load_train_config(tmp_path / "missing.yaml")
    with pytest.raises(ConfigError, match=r"train\.max_minutes must be a number"):
        load_train_config(kind="ptpnet", max_minutes=-3)


def test_trajectory_vector_is_the_waypoint_layout():
    rng = np.random.default_rng(0)
    T = se3.sample_uniform_poses(rng, 5 * 9, np.full(3, -1.0), np.ones(3)).reshape(5, 9, 4, 4)
    expected = se3.matrices_to_waypoints(T).reshape(5, 108)
    np.testing.assert_allclose(trajectory_vector(torch.from_numpy(T)).numpy(), expected)


# ---------------------------------------------------------------------------------------------
# The loop


@pytest.mark.parametrize("model", [TINY_PTPNET, TINY_CROP], ids=["full", "shoe_crop"])
def test_ptpnet_overfits_one_batch(dataset_root, tmp_path, model):
    # The 8 training views are one batch: every step sees the same samples.
    summary = train(_config(dataset_root, max_steps=30, lr=3e-3, val_every_steps=100,
                            model=model), tmp_path)
    rows = _rows(tmp_path)
    first, last = float(rows[0]["loss"]), float(rows[-1]["loss"])
    assert last < 0.5 * first, (first, last)
    assert summary["steps"] == 30 and summary["stopped"] == "max_steps"
    assert summary["train_samples"] == 8 and summary["val_samples"] == 4


def test_step_schedule_lowers_the_rate_at_its_milestones(dataset_root, tmp_path):
    train(_config(dataset_root, max_steps=6, lr=1e-3, lr_milestones=(2, 4), lr_gamma=0.5,
                  val_every_steps=100), tmp_path)
    rates = {int(r["step"]): float(r["lr"]) for r in _rows(tmp_path)}
    assert rates[1] == pytest.approx(1e-3) and rates[2] == pytest.approx(1e-3)
    assert rates[3] == pytest.approx(5e-4) and rates[4] == pytest.approx(5e-4)
    assert rates[5] == pytest.approx(2.5e-4) and rates[6] == pytest.approx(2.5e-4)


def test_init_from_starts_from_another_runs_weights(dataset_root, tmp_path):
    # A UNet trained at 48x64 starts a run at 96x128 (fully convolutional: the weights fit);
    # with a vanishing learning rate the new run's weights are the old ones (batch-norm running
    # statistics move with every forward pass, so parameters only are compared).
    first = tmp_path / "first"
    train(_config(dataset_root, "unet", max_steps=2, val_every_steps=100), first)
    bigger = replace(TINY_UNET, input_size=(96, 128))
    second = tmp_path / "second"
    train(_config(dataset_root, "unet", model=bigger, max_steps=1, lr=1e-12,
                  val_every_steps=100, init_from=str(first)), second)
    old = dict(build_model(load_checkpoint(first / "latest.pt", kind="unet")).named_parameters())
    new = load_checkpoint(second / "latest.pt", kind="unet")
    assert new["config"].input_size == (96, 128)
    for k, v in old.items():
        torch.testing.assert_close(new["state_dict"][k], v, atol=1e-6, rtol=0)
    fresh = tmp_path / "fresh"
    train(_config(dataset_root, "unet", model=bigger, max_steps=1, lr=1e-12,
                  val_every_steps=100), fresh)
    fresh_w = load_checkpoint(fresh / "latest.pt", kind="unet")["state_dict"]
    assert any(not torch.allclose(fresh_w[k], v) for k, v in old.items())
    # Weights of another shape are refused with the reason.
    with pytest.raises(ConfigError, match=r"init_from .*: its weights do not fit the model"):
        train(_config(dataset_root, "unet", model=replace(TINY_UNET, base_channels=4),
                      max_steps=1, init_from=str(first)), tmp_path / "wrong")


def test_an_average_pooled_ptpnet_continues_with_the_moments_readout(dataset_root, tmp_path):
    # init_from widens the average-pooled weights to the moments readout: with a vanishing
    # learning rate the continued network predicts what the first one did.
    first = tmp_path / "first"
    train(_config(dataset_root, max_steps=2, val_every_steps=100, model=TINY_CROP), first)
    second = tmp_path / "second"
    train(_config(dataset_root, max_steps=1, lr=1e-12, val_every_steps=100,
                  model=replace(TINY_CROP, readout="moments"), init_from=str(first)), second)
    old = build_model(load_checkpoint(first / "latest.pt", kind="ptpnet")).eval()
    new_ckpt = load_checkpoint(second / "latest.pt", kind="ptpnet")
    assert new_ckpt["config"].readout == "moments"
    new = build_model(new_ckpt).eval()
    # Batch-norm statistics moved in the second run's one step: use the first run's.
    buffers = {k: v for k, v in old.state_dict().items() if "running" in k or "batches" in k}
    new.load_state_dict({**new.state_dict(), **buffers})
    size = TINY_CROP.input_size
    gray, depth, anchor = torch.rand(2, 1, *size), torch.rand(2, 1, *size), torch.rand(2, 3)
    with torch.no_grad():
        torch.testing.assert_close(new(gray, depth, anchor), old(gray, depth, anchor),
                                   atol=1e-5, rtol=0)


def test_unet_overfits_one_batch(dataset_root, tmp_path):
    summary = train(_config(dataset_root, "unet", max_steps=40, lr=1e-2, val_every_steps=100),
                    tmp_path)
    rows = _rows(tmp_path)
    assert float(rows[-1]["loss"]) < 0.5 * float(rows[0]["loss"])
    assert 0.0 <= summary["val"]["val_iou"] <= 1.0


def test_unet_trains_on_a_seeded_subset(dataset_root, tmp_path):
    config = _config(dataset_root, "unet", subset_fraction=0.25, max_steps=1)
    summary = train(config, tmp_path)
    assert summary["train_samples"] == 2
    assert list(_rows(tmp_path)[0]) == list(CSV_COLUMNS["unet"])


def test_family_repeat_weights_a_family_in_every_epoch(dataset_root, tmp_path):
    from collections import Counter

    from ptpnet_core.train import _datasets

    plain, _, _ = _datasets(_config(dataset_root))
    assert len(plain) == 8
    repeated, (rig,), _ = _datasets(_config(dataset_root, family_repeat={"pump": 3}))
    assert rig.families() == ["pump"] * 8
    # Every view three times, none more; a subset is repeated after it is drawn.
    assert Counter(Counter(repeated.indices).values()) == {3: 8}
    subset, _, _ = _datasets(_config(dataset_root, subset_fraction=0.25,
                                     family_repeat={"pump": 3}))
    assert len(subset) == 6 and len(set(subset.indices)) == 2
    summary = train(_config(dataset_root, family_repeat={"pump": 2}, max_steps=1), tmp_path)
    assert summary["train_samples"] == 16
    with pytest.raises(ConfigError, match=r"names \['boot'\], which the 'train' split"):
        _datasets(_config(dataset_root, family_repeat={"boot": 3}))
    with pytest.raises(ConfigError, match=r"train\.family_repeat\[pump\] must be an integer"):
        _config(dataset_root, family_repeat={"pump": 0})
    with pytest.raises(ConfigError, match="must map families to repeat counts"):
        _config(dataset_root, family_repeat=["pump"])


def _state(out):
    ckpt = load_checkpoint(out / "latest.pt")
    return ckpt, ckpt["extra"]["optimizer"]


def _assert_same_state(a, b):
    (ckpt_a, opt_a), (ckpt_b, opt_b) = a, b
    assert ckpt_a["step"] == ckpt_b["step"]
    assert ckpt_a["state_dict"].keys() == ckpt_b["state_dict"].keys()
    for name, tensor in ckpt_a["state_dict"].items():
        torch.testing.assert_close(tensor, ckpt_b["state_dict"][name], rtol=0, atol=0, msg=name)
    assert opt_a["state"].keys() == opt_b["state"].keys()
    for k, state in opt_a["state"].items():
        for field, value in state.items():
            torch.testing.assert_close(value, opt_b["state"][k][field], rtol=0, atol=0)
    assert opt_a["param_groups"] == opt_b["param_groups"]


def test_resume_continues_exactly_where_it_stopped(dataset_root, tmp_path):
    # Batches of 3 over 8 views (3, 3, 2 a epoch) with the paper's view augmentation: stopping at
    # step 4 is mid-epoch, and the resumed run must draw the same samples and augmentations. The
    # interrupted run loads in a worker process, the straight one in-process: the epoch must
    # reach the augmentation inside persistent workers too.
    augment = AugmentConfig.from_yaml()
    config = _config(dataset_root, batch_size=3, max_steps=7, augment=augment,
                     val_every_steps=3)
    straight, interrupted = tmp_path / "straight", tmp_path / "interrupted"
    train(config, straight)
    config = replace(config, workers=1)
    first = train(replace(config, max_steps=4), interrupted)
    assert first["steps"] == 4 and first["epochs"] == pytest.approx(1 + 3 / 8)
    ckpt = load_checkpoint(interrupted / "latest.pt")
    assert ckpt["step"] == 4 and (ckpt["extra"]["epoch"], ckpt["extra"]["offset"]) == (1, 3)
    resumed = train(config, interrupted, resume=True)
    assert resumed["steps"] == 7
    _assert_same_state(_state(straight), _state(interrupted))
    steps = [int(r["step"]) for r in _rows(interrupted)]
    assert steps == sorted(set(steps)) and steps[-1] == 7
    assert [int(r["step"]) for r in _rows(straight)] == steps
    with pytest.raises(ConfigError, match="already holds a training run"):
        train(config, interrupted)
    with pytest.raises(ConfigError, match=r"cannot resume: .*latest\.pt does not exist"):
        train(config, tmp_path / "nothing", resume=True)
    with pytest.raises(ConfigError, match="trained with batch_size 3, this run has 4"):
        train(replace(config, batch_size=4), interrupted, resume=True)


def test_metrics_csv_and_files(dataset_root, tmp_path):
    train(_config(dataset_root, max_steps=7, val_every_steps=3, log_every_steps=2), tmp_path)
    rows = _rows(tmp_path)
    with (tmp_path / METRICS_CSV).open() as f:
        assert f.readline().strip().split(",") == list(CSV_COLUMNS["ptpnet"])
    # Rows at every 2nd step, every validation (3, 6) and the end (7).
    assert [int(r["step"]) for r in rows] == [2, 3, 4, 6, 7]
    val_rows = [r for r in rows if r["val_loss"]]
    assert [int(r["step"]) for r in val_rows] == [3, 6, 7]
    for r in val_rows:
        assert float(r["val_translation_error_mm"]) > 0 and \
            0 <= float(r["val_rotation_error_deg"]) <= 180
    assert all(r["loss"] for r in rows)
    seconds = [float(r["seconds"]) for r in rows]
    assert seconds == sorted(seconds)
    assert float(rows[-1]["epoch"]) == pytest.approx(7.0)
    assert float(rows[0]["lr"]) == pytest.approx(1e-3)
    for name in ("latest.pt", "best.pt", "model.pt", "card.md", "train_config.yaml"):
        assert (tmp_path / name).is_file(), name
    best = load_checkpoint(tmp_path / "best.pt")
    assert best["metrics"]["val_loss"] == pytest.approx(
        min(float(r["val_loss"]) for r in val_rows), rel=1e-5)
    assert load_checkpoint(tmp_path / "model.pt")["step"] == best["step"]
    assert "optimizer" not in best["extra"]
    reread = TrainConfig.from_dict(yaml.safe_load((tmp_path / "train_config.yaml").read_text()))
    assert reread == _config(dataset_root, max_steps=7, val_every_steps=3, log_every_steps=2)
    card = (tmp_path / "card.md").read_text()
    assert "ptpnet train ptpnet --config train_config.yaml" in card and "val_loss" in card


def test_snapshots_keep_the_weights_of_their_steps(dataset_root, tmp_path):
    # Every 4th step's weights stay on disk (the run validates every 2nd), so a step can be
    # chosen afterwards by picks; each snapshot is the weights the run had at that step.
    summary = train(_config(dataset_root, max_steps=9, val_every_steps=2,
                            snapshot_every_steps=4), tmp_path / "snap")
    names = sorted(p.name for p in (tmp_path / "snap").glob("step_*.pt"))
    assert names == ["step_000004.pt", "step_000008.pt"]
    assert summary["snapshots"] == [str(tmp_path / "snap" / n) for n in names]
    # The same run stopped at step 8 has the eighth step's weights in latest.pt.
    train(_config(dataset_root, max_steps=8, val_every_steps=2), tmp_path / "eight")
    snap = load_checkpoint(tmp_path / "snap" / "step_000008.pt")
    latest = load_checkpoint(tmp_path / "eight" / "latest.pt")
    assert snap["step"] == 8 and "optimizer" not in snap["extra"]
    for k, v in latest["state_dict"].items():
        torch.testing.assert_close(snap["state_dict"][k], v)
    assert not list((tmp_path / "eight").glob("step_*.pt"))


@pytest.mark.parametrize("model", [TINY_PTPNET, TINY_CROP], ids=["full", "shoe_crop"])
def test_validation_figures_match_the_predictor(dataset_root, tmp_path, model):
    # The batched validation (prepare_inputs, batched SO(3) projection) against the runtime
    # predictor one frame at a time (predict, with the dataset camera's K), on the same views.
    train(_config(dataset_root, max_steps=3, val_every_steps=3, val_max_samples=None,
                  model=model), tmp_path)
    row = _rows(tmp_path)[-1]
    predictor = TrajectoryPredictor.from_checkpoint(tmp_path / "latest.pt")
    val = RigDataset(dataset_root, "held_out_family")
    dt, dr = [], []
    for k in range(len(val)):
        s = val[k]
        T = predictor.predict(s["gray"], s["depth_m"], s["mask"], s["K"])
        dt.append(np.linalg.norm(T[:, :3, 3] - s["trajectory"][:, :3, 3], axis=1).mean())
        dr.append(se3.rotation_angle(np.swapaxes(T[:, :3, :3], 1, 2)
                                     @ s["trajectory"][:, :3, :3]).mean())
    assert float(row["val_translation_error_mm"]) == pytest.approx(1000 * np.mean(dt), rel=1e-3)
    assert float(row["val_rotation_error_deg"]) == pytest.approx(np.degrees(np.mean(dr)),
                                                                 rel=1e-3)


def test_wall_clock_budget_ends_cleanly_with_a_checkpoint(dataset_root, tmp_path):
    # A budget far below one step's time: the run stops after its first step, validated and
    # saved, and the model it leaves loads and runs.
    summary = train(_config(dataset_root, max_steps=1000, max_minutes=1e-9), tmp_path)
    assert summary["stopped"] == "max_minutes" and summary["steps"] == 1
    model = build_model(load_checkpoint(tmp_path / "model.pt", kind="ptpnet"))
    assert model.config == TINY_PTPNET
    assert _rows(tmp_path)[-1]["val_loss"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_ddp_in_a_world_of_one_trains_as_one_process(dataset_root, tmp_path, monkeypatch):
    if not torch.distributed.is_available() or not torch.distributed.is_gloo_available():
        pytest.skip("torch.distributed with gloo is not available")
    config = _config(dataset_root, batch_size=4, max_steps=3, val_every_steps=10)
    train(replace(config, ddp="off"), tmp_path / "single")
    for key, value in {"RANK": "0", "LOCAL_RANK": "0", "WORLD_SIZE": "1",
                       "MASTER_ADDR": "127.0.0.1", "MASTER_PORT": str(_free_port())}.items():
        monkeypatch.setenv(key, value)
    summary = train(replace(config, ddp="on"), tmp_path / "ddp")
    assert summary["world_size"] == 1 and summary["rank"] == 0
    assert not torch.distributed.is_initialized()
    ddp = load_checkpoint(tmp_path / "ddp" / "latest.pt")
    assert not any(k.startswith("module.") for k in ddp["state_dict"])
    single = load_checkpoint(tmp_path / "single" / "latest.pt")
    for name, tensor in single["state_dict"].items():
        torch.testing.assert_close(ddp["state_dict"][name], tensor, msg=name)
    monkeypatch.delenv("MASTER_PORT")
    with pytest.raises(ConfigError, match=r"train\.ddp needs torchrun's environment; "
                                          r"\['MASTER_PORT'\] not set"):
        train(replace(config, ddp="on"), tmp_path / "broken")


def test_train_verb(dataset_root, tmp_path, capsys):
    data = {**_config(dataset_root, max_steps=50).to_dict(), "model": TINY_PTPNET.to_dict()}
    path = tmp_path / "train.yaml"
    path.write_text(yaml.safe_dump(data))
    out = tmp_path / "run"
    assert main(["train", "ptpnet", "--config", str(path), "--out", str(out), "--max-steps", "2",
                 "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["steps"] == 2 and summary["kind"] == "ptpnet"
    assert set(summary["checkpoints"]) == {"latest.pt", "best.pt", "model.pt"}
    assert main(["train", "unet", "--config", str(path), "--out", str(tmp_path / "x")]) == 2
    assert "train.kind is 'ptpnet' in the config but 'unet' was asked for" in \
        capsys.readouterr().err


def test_a_corrupt_image_read_in_a_loader_worker_is_the_workers_one_line_error(
        dataset_root, tmp_path, capsys):
    root = tmp_path / "dataset"
    shutil.copytree(dataset_root, root)
    bad = sorted((root / "shoes" / "pump_000" / "gray").glob("*.png"))[0]
    bad.write_bytes(np.random.default_rng(0).bytes(3000))
    data = {**_config(root, workers=1, max_steps=2).to_dict(), "model": TINY_PTPNET.to_dict()}
    path = tmp_path / "train.yaml"
    path.write_text(yaml.safe_dump(data))
    assert main(["train", "ptpnet", "--config", str(path), "--out", str(tmp_path / "run")]) == 2
    # Not torch's "Caught ShoeFormatError in DataLoader worker process 0." and the worker's
    # traceback: the worker's own message, on one line.
    assert capsys.readouterr().err == \
        f"ptpnet train: error: dataset image {bad} is missing or unreadable\n"
    with pytest.raises(ShoeFormatError) as raised:
        train(_config(root, workers=1, max_steps=2), tmp_path / "run2")
    assert str(raised.value) == f"dataset image {bad} is missing or unreadable"
