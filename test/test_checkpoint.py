"""Checkpoints: plain-data round trips and clear errors for files that are not ours."""

import pytest
import torch

from ptpnet_core.checkpoint import (
    FORMAT,
    VERSION,
    CheckpointError,
    build_model,
    load_checkpoint,
    save_checkpoint,
)
from ptpnet_core.models import PtPNet, PtPNetConfig, UNet, UNetConfig

SMALL_PTPNET = PtPNetConfig.compact(input_size=(48, 64), features=32, hidden=(16, 16))
SMALL_UNET = UNetConfig(input_size=(32, 48), base_channels=4, levels=3)


def trained_like(model, *inputs):
    """Move weights and BatchNorm running statistics away from their initial values, so a round
    trip that dropped buffers or parameters would show."""
    torch.manual_seed(0)
    with torch.no_grad():
        for p in model.parameters():
            p.add_(torch.randn_like(p) * 0.05)
    model.train()
    with torch.no_grad():
        for _ in range(3):
            model(*(x * 3 + 1 for x in inputs))
    return model.eval()


def test_ptpnet_round_trip_gives_identical_outputs(tmp_path):
    g, d = torch.rand(2, 1, 48, 64), torch.rand(2, 1, 48, 64)
    model = trained_like(PtPNet(SMALL_PTPNET), g, d)
    path = save_checkpoint(tmp_path / "sub" / "ptpnet.pt", model, SMALL_PTPNET, step=1234,
                           metrics={"val_loss": 0.25, "success": 1},
                           extra={"dataset": "gen-v1", "lr": 1e-4, "shoes": ["a", "b"]})
    ckpt = load_checkpoint(path, kind="ptpnet")
    assert ckpt["kind"] == "ptpnet" and ckpt["version"] == VERSION and ckpt["format"] == FORMAT
    assert ckpt["config"] == SMALL_PTPNET
    assert ckpt["step"] == 1234
    assert ckpt["metrics"] == {"val_loss": 0.25, "success": 1.0}
    assert ckpt["extra"] == {"dataset": "gen-v1", "lr": 1e-4, "shoes": ["a", "b"]}
    rebuilt = build_model(ckpt)
    assert isinstance(rebuilt, PtPNet) and not rebuilt.training
    with torch.inference_mode():
        assert torch.equal(rebuilt(g, d), model(g, d))
    for (k, a), (k2, b) in zip(model.state_dict().items(), rebuilt.state_dict().items(),
                               strict=True):
        assert k == k2 and torch.equal(a, b)
    # Nothing was left half-written next to it.
    assert sorted(p.name for p in path.parent.iterdir()) == ["ptpnet.pt"]


def test_unet_round_trip_gives_identical_outputs(tmp_path):
    x = torch.rand(1, 2, 32, 48)
    model = trained_like(UNet(SMALL_UNET), x)
    path = save_checkpoint(tmp_path / "unet.pt", model, SMALL_UNET, 7, {"iou": 0.9})
    rebuilt = build_model(load_checkpoint(path))
    assert isinstance(rebuilt, UNet) and rebuilt.config == SMALL_UNET
    with torch.inference_mode():
        assert torch.equal(rebuilt(x), model(x))


def test_a_file_that_is_not_a_checkpoint(tmp_path):
    text = tmp_path / "notes.pt"
    text.write_text("these are not weights\n")
    with pytest.raises(CheckpointError, match="is not a readable ptpnet checkpoint"):
        load_checkpoint(text)
    other = tmp_path / "other.pt"
    torch.save({"model": {"w": torch.zeros(2)}}, other)
    with pytest.raises(CheckpointError, match="is not a ptpnet checkpoint"):
        load_checkpoint(other)
    with pytest.raises(CheckpointError, match="does not exist"):
        load_checkpoint(tmp_path / "missing.pt")
    empty = tmp_path / "empty.pt"
    empty.write_bytes(b"")
    with pytest.raises(CheckpointError, match=r"checkpoint .*empty\.pt is empty \(0 bytes\): "
                                              "not a ptpnet checkpoint"):
        load_checkpoint(empty)
    # A file the unpickler rejects with an exception that has no message (EOFError()) is
    # still named, with the exception's type.
    cut = tmp_path / "cut.pt"
    cut.write_bytes(b"\x80\x02")  # a pickle protocol header and nothing more
    with pytest.raises(CheckpointError, match=r"cut\.pt is not a readable ptpnet checkpoint: "
                                              r"EOFError$"):
        load_checkpoint(cut)


class Payload:
    """Any class: weights_only loading must refuse to unpickle it."""


def test_pickled_objects_are_refused(tmp_path):
    path = tmp_path / "evil.pt"
    model = PtPNet(SMALL_PTPNET)
    save_checkpoint(path, model, SMALL_PTPNET, 0, {})
    data = torch.load(path, weights_only=True)
    data["extra"] = Payload()
    torch.save(data, path)
    with pytest.raises(CheckpointError, match="not a readable ptpnet checkpoint"):
        load_checkpoint(path)


def rewrite(path, **changes):
    data = torch.load(path, weights_only=True)
    for key, value in changes.items():
        if value is None:
            del data[key]
        else:
            data[key] = value
    torch.save(data, path)


@pytest.fixture
def saved(tmp_path):
    path = tmp_path / "p.pt"
    save_checkpoint(path, PtPNet(SMALL_PTPNET), SMALL_PTPNET, 3, {"loss": 1.0})
    return path


def test_wrong_kind_missing_key_and_version_are_named(saved):
    with pytest.raises(CheckpointError, match="holds a 'ptpnet' model, expected a 'unet' model"):
        load_checkpoint(saved, kind="unet")
    with pytest.raises(CheckpointError, match="unknown checkpoint kind 'resnet'"):
        load_checkpoint(saved, kind="resnet")
    rewrite(saved, step=None)
    with pytest.raises(CheckpointError, match=r"lacks key\(s\) \['step'\]"):
        load_checkpoint(saved)
    rewrite(saved, step=3, version=99)
    with pytest.raises(CheckpointError, match="format version 99; this ptpnet reads version 1"):
        load_checkpoint(saved)
    rewrite(saved, version=VERSION, kind="transformer")
    with pytest.raises(CheckpointError, match="unknown kind 'transformer'"):
        load_checkpoint(saved)


def test_bad_config_and_mismatched_weights_are_named(saved):
    good = SMALL_PTPNET.to_dict()
    rewrite(saved, config={**good, "backbone": "vgg"})
    with pytest.raises(CheckpointError, match=r"bad config: .*backbone must be one of"):
        load_checkpoint(saved)
    rewrite(saved, config={**good, "hidden": [16, 8]})
    with pytest.raises(CheckpointError, match="weights do not fit its config"):
        build_model(load_checkpoint(saved))
    rewrite(saved, config=good, metrics={"loss": "low"})
    with pytest.raises(CheckpointError, match="metrics that are not name → float"):
        load_checkpoint(saved)


def test_save_refuses_what_would_not_load_back(tmp_path):
    model = PtPNet(SMALL_PTPNET)
    with pytest.raises(CheckpointError, match="metric 'loss' must be a number"):
        save_checkpoint(tmp_path / "a.pt", model, SMALL_PTPNET, 0, {"loss": "low"})
    with pytest.raises(CheckpointError, match=r"extra\['when'\] holds a object"):
        save_checkpoint(tmp_path / "a.pt", model, SMALL_PTPNET, 0, {}, {"when": object()})
    with pytest.raises(CheckpointError, match="step must be an integer >= 0"):
        save_checkpoint(tmp_path / "a.pt", model, SMALL_PTPNET, -1, {})
    with pytest.raises(CheckpointError, match="a unet checkpoint needs a UNet, got PtPNet"):
        save_checkpoint(tmp_path / "a.pt", model, SMALL_UNET, 0, {})
    with pytest.raises(CheckpointError, match="cannot checkpoint a model with config dict"):
        save_checkpoint(tmp_path / "a.pt", model, SMALL_PTPNET.to_dict(), 0, {})
    assert not list(tmp_path.iterdir())
