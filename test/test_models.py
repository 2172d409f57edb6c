"""PtPNet, its DenseNet backbones, the UNet and the runtime predictors."""

import numpy as np
import pytest
import torch

from ptpnet_core import se3
from ptpnet_core.checkpoint import save_checkpoint
from ptpnet_core.errors import ConfigError
from ptpnet_core.models import (
    COMPACT,
    DenseNet,
    DenseNetSpec,
    PtPNet,
    PtPNetConfig,
    UNet,
    UNetConfig,
    densenet169,
)
from ptpnet_core.predictor import InferenceError, MaskPredictor, TrajectoryPredictor
from ptpnet_core.preprocess import preprocess, preprocess_unet


def n_params(module):
    return sum(p.numel() for p in module.parameters())


def test_densenet169_matches_torchvision_parameter_count_and_layout():
    net = densenet169(3, 1000)
    assert n_params(net) == 14_149_480
    # The paper: "168 convolutional layers and a single fully connected layer".
    assert sum(isinstance(m, torch.nn.Conv2d) for m in net.modules()) == 168
    assert sum(isinstance(m, torch.nn.Linear) for m in net.modules()) == 1
    # torchvision's state-dict names, so its weights would load.
    keys = set(net.state_dict())
    for key in ("features.conv0.weight", "features.norm0.running_mean",
                "features.denseblock1.denselayer1.norm1.weight",
                "features.denseblock4.denselayer32.conv2.weight",
                "features.transition3.conv.weight", "features.norm5.bias",
                "classifier.weight"):
        assert key in keys
    assert net.num_features == 1664
    # One input channel only shrinks the 7×7 stem convolution.
    assert n_params(densenet169(1, 1000)) == 14_149_480 - 2 * 64 * 7 * 7


def test_densenet_channel_bookkeeping_for_other_specs():
    spec = DenseNetSpec(growth_rate=8, block_config=(2, 3), num_init_features=10, bn_size=2,
                        stem_kernel=3, stem_pool=False)
    net = DenseNet(spec, in_channels=2, out_features=7)
    # 10 + 2·8 = 26 → transition to 13 → 13 + 3·8 = 37 features.
    assert net.num_features == 37
    out = net(torch.rand(2, 2, 20, 24))
    assert out.shape == (2, 7)
    assert spec.reduction == 4


@pytest.mark.parametrize("bad, message", [
    ({"growth_rate": 0}, "growth_rate"),
    ({"block_config": ()}, "block_config"),
    ({"block_config": (2, -1)}, "block_config"),
    ({"stem_kernel": 4}, "stem_kernel must be odd"),
    ({"compression": 0.0}, "compression"),
])
def test_densenet_spec_validation_names_the_field(bad, message):
    values = {"growth_rate": 8, "block_config": (2, 2), "num_init_features": 16, **bad}
    with pytest.raises(ConfigError, match=message):
        DenseNetSpec(**values)


@pytest.mark.parametrize("batch", [1, 3])
def test_compact_ptpnet_output_shape(batch):
    config = PtPNetConfig.compact()
    net = PtPNet(config).eval()
    h, w = config.input_size
    out = net(torch.rand(batch, 1, h, w), torch.rand(batch, 1, h, w))
    assert out.shape == (batch, 108)
    assert torch.isfinite(out).all()


def test_densenet169_ptpnet_output_shape_at_a_small_input():
    config = PtPNetConfig(input_size=(64, 96))
    net = PtPNet(config).eval()
    assert n_params(net.gray_stream) == 14_149_480 - 2 * 64 * 7 * 7
    with torch.inference_mode():
        out = net(torch.rand(1, 1, 64, 96), torch.rand(1, 1, 64, 96))
    assert out.shape == (1, 108)
    # 2000 concatenated features, as in the paper.
    assert net.head[0].in_features == 2000


def test_other_waypoint_counts_and_hidden_layers():
    config = PtPNetConfig.compact(n_waypoints=5, hidden=(64, 32, 16), input_size=(48, 64))
    net = PtPNet(config).eval()
    assert net(torch.rand(2, 1, 48, 64), torch.rand(2, 1, 48, 64)).shape == (2, 60)
    assert [m.out_features for m in net.head if isinstance(m, torch.nn.Linear)] == [64, 32, 16, 60]


def test_streams_do_not_share_weights():
    torch.manual_seed(0)
    net = PtPNet(PtPNetConfig.compact()).eval()
    gray_ptrs = {p.data_ptr() for p in net.gray_stream.parameters()}
    depth_ptrs = {p.data_ptr() for p in net.depth_stream.parameters()}
    assert not gray_ptrs & depth_ptrs
    x = torch.rand(1, 1, 96, 128)
    depth_before = net.depth_stream(x).detach().clone()
    gray_before = net.gray_stream(x).detach().clone()
    with torch.no_grad():
        net.gray_stream.classifier.weight.add_(1.0)
    assert torch.equal(net.depth_stream(x), depth_before)
    assert not torch.allclose(net.gray_stream(x), gray_before)
    # The same image through the two fresh streams gives different features.
    assert not torch.allclose(gray_before, depth_before)


def test_every_parameter_receives_a_gradient():
    torch.manual_seed(1)
    net = PtPNet(PtPNetConfig.compact(input_size=(48, 64))).train()
    out = net(torch.rand(2, 1, 48, 64), torch.rand(2, 1, 48, 64))
    out.square().sum().backward()
    for name, p in net.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
        assert p.grad.abs().sum() > 0, name


@pytest.mark.parametrize("bad, message", [
    ({"backbone": "resnet18"}, "backbone must be one of"),
    ({"input_size": (16, 224)}, "input_size .* too small"),
    ({"input_size": (224,)}, "input_size must be"),
    ({"input_size": (224, 0)}, r"input_size\[1\]"),
    ({"features": 0}, "features"),
    ({"hidden": ()}, "hidden must name at least one"),
    ({"hidden": (64, -3)}, r"hidden\[1\]"),
    ({"n_waypoints": 2.5}, "n_waypoints"),
    ({"depth_divisor_m": 0.0}, "depth_divisor_m"),
    ({"gray_divisor": float("inf")}, "gray_divisor"),
])
def test_ptpnet_config_validation_names_the_field(bad, message):
    with pytest.raises(ConfigError, match=message):
        PtPNetConfig(**bad)


def test_config_dict_round_trip():
    for config in (PtPNetConfig(), PtPNetConfig.compact(hidden=(8, 4)), UNetConfig(),
                   UNetConfig(input_size=(64, 96), base_channels=4, levels=3)):
        data = config.to_dict()
        assert all(isinstance(v, (str, int, float, list)) for v in data.values())
        assert type(config).from_dict(data) == config
    with pytest.raises(ConfigError, match=r"no field\(s\) \['colour'\]"):
        PtPNetConfig.from_dict({**PtPNetConfig().to_dict(), "colour": 3})


def test_spatial_moments_say_where_a_feature_fires():
    from ptpnet_core.models.densenet import spatial_moments

    x = torch.zeros(1, 2, 6, 8)
    x[0, 0, 1, 7] = 4.0      # channel 0 fires at the top right
    x[0, 1, 5, 0] = 4.0      # channel 1 at the bottom left
    m = spatial_moments(x)[0]
    # mean, x-weighted and y-weighted means per channel, x and y in [-1, 1] across the map.
    torch.testing.assert_close(m[:2], torch.tensor([4 / 48, 4 / 48]))
    torch.testing.assert_close(m[2:4], torch.tensor([4 / 48, -4 / 48]))
    torch.testing.assert_close(m[4:6], torch.tensor([-0.6 * 4 / 48, 4 / 48]))
    # Average pooling cannot tell the two apart once the channels are swapped; moments can.
    assert not torch.allclose(spatial_moments(x.flip(1)), spatial_moments(x))
    with pytest.raises(ConfigError, match="readout"):
        PtPNetConfig.compact(readout="max")


def test_widened_readout_computes_what_the_average_pooled_net_did():
    from ptpnet_core.models.densenet import expand_readout

    torch.manual_seed(0)
    avg = PtPNet(PtPNetConfig.compact_crop(hidden=(16, 16))).eval()
    moments = PtPNet(PtPNetConfig.compact_crop(hidden=(16, 16), readout="moments")).eval()
    state = avg.state_dict()
    for prefix in ("gray_stream.", "depth_stream."):
        state = expand_readout(state, prefix)
    moments.load_state_dict(state)
    gray, depth, anchor = torch.rand(3, 1, 96, 96), torch.rand(3, 1, 96, 96), torch.rand(3, 3)
    with torch.no_grad():
        torch.testing.assert_close(moments(gray, depth, anchor), avg(gray, depth, anchor),
                                   atol=1e-6, rtol=0)
    # The moments' weights are there to learn: a gradient reaches them.
    moments.train()
    moments(gray, depth, anchor).square().sum().backward()
    width = moments.gray_stream.num_features
    assert moments.gray_stream.classifier.weight.grad[:, width:].abs().sum() > 0


def test_compact_default_is_the_documented_backbone():
    config = PtPNetConfig.compact()
    assert config.backbone == "compact" and config.input_size == (96, 128)
    assert PtPNet(config).gray_stream.spec == COMPACT


@pytest.mark.parametrize("size, base, levels", [((240, 320), 16, 4), ((48, 40), 4, 3)])
def test_unet_output_is_one_logit_per_input_pixel(size, base, levels):
    net = UNet(UNetConfig(input_size=size, base_channels=base, levels=levels)).eval()
    with torch.inference_mode():
        out = net(torch.rand(2, 2, *size))
    assert out.shape == (2, 1, *size)


def test_folding_the_unets_batch_norms_keeps_its_logits():
    import copy

    from ptpnet_core.models.unet import fold_batch_norm

    torch.manual_seed(3)
    net = UNet(UNetConfig(input_size=(48, 64), base_channels=8, levels=3))
    # Statistics and affines far from the identity, as training leaves them.
    for m in net.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.uniform_(-1.0, 1.0)
            m.running_var.uniform_(0.2, 3.0)
            m.weight.data.uniform_(0.5, 2.0)
            m.bias.data.uniform_(-0.5, 0.5)
    net.eval()
    x = torch.rand(2, 2, 48, 64)
    with torch.inference_mode():
        reference = net(x)
    folded = fold_batch_norm(copy.deepcopy(net))
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in folded.modules())
    with torch.inference_mode():
        out = folded(x)
    assert float((out - reference).abs().max()) < 1e-4 * float(reference.abs().max())
    again = fold_batch_norm(folded)
    with torch.inference_mode():
        assert torch.equal(again(x), out)


@pytest.mark.parametrize("bad, message", [
    ({"input_size": (250, 320)}, "divisible by 2\\^\\(levels-1\\) = 8"),
    ({"levels": 1}, "levels must be at least 2"),
    ({"base_channels": 0}, "base_channels"),
])
def test_unet_config_validation_names_the_field(bad, message):
    with pytest.raises(ConfigError, match=message):
        UNetConfig(**bad)


def frame(rng, shape=(480, 640)):
    """A synthetic frame: random texture, a table-like depth ramp and an elliptical 'shoe'."""
    h, w = shape
    gray = rng.integers(0, 256, shape, dtype=np.uint8)
    depth = np.linspace(0.5, 0.9, h, dtype=np.float32)[:, None].repeat(w, 1)
    yy, xx = np.mgrid[:h, :w]
    cy, cx = rng.uniform(0.3, 0.7) * h, rng.uniform(0.3, 0.7) * w
    mask = ((yy - cy) / (0.2 * h)) ** 2 + ((xx - cx) / (0.25 * w)) ** 2 < 1
    return gray, depth, mask


@pytest.fixture(scope="module")
def trajectory_predictor(tmp_path_factory):
    torch.manual_seed(3)
    config = PtPNetConfig.compact()
    net = PtPNet(config)
    with torch.no_grad():
        # Large random output weights: the raw 3×3 blocks are far from rotations (some with
        # negative determinant), which is what the projection must repair.
        net.head[-1].weight.normal_(0, 1.0)
        net.head[-1].bias.normal_(0, 1.0)
    path = save_checkpoint(tmp_path_factory.mktemp("ckpt") / "ptpnet.pt", net, config, 0, {})
    return TrajectoryPredictor.from_checkpoint(path)


@pytest.mark.parametrize("seed", range(5))
def test_predictor_returns_proper_rotations_even_from_random_weights(trajectory_predictor, seed):
    rng = np.random.default_rng(seed)
    gray, depth, mask = frame(rng)
    T = trajectory_predictor.predict(gray, depth, mask)
    assert T.shape == (9, 4, 4) and T.dtype == np.float64
    assert se3.is_rotation(T[:, :3, :3], tol=1e-9).all()
    np.testing.assert_array_equal(T[:, 3], np.tile([0.0, 0, 0, 1], (9, 1)))
    # It is the network's output on the shared preprocessing, then the nearest rotation.
    c = trajectory_predictor.config
    x = preprocess(gray, depth, mask, c.input_size, c.gray_divisor, c.depth_divisor_m)
    with torch.inference_mode():
        raw = trajectory_predictor.model(torch.from_numpy(x["gray"])[None],
                                         torch.from_numpy(x["depth"])[None])
    raw = raw.double().numpy().reshape(9, 12)
    np.testing.assert_allclose(T[:, :3, 3], raw[:, :3], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(T[:, :3, :3], se3.project_to_so3(raw[:, 3:].reshape(9, 3, 3)),
                               atol=1e-5)


def test_raw_outputs_were_not_rotations(trajectory_predictor):
    gray, depth, mask = frame(np.random.default_rng(0))
    c = trajectory_predictor.config
    x = preprocess(gray, depth, mask, c.input_size)
    with torch.inference_mode():
        raw = trajectory_predictor.model(torch.from_numpy(x["gray"])[None],
                                         torch.from_numpy(x["depth"])[None])
    R = raw.double().numpy().reshape(9, 12)[:, 3:].reshape(9, 3, 3)
    assert not se3.is_rotation(R, tol=1e-2).any()


def test_predictor_treats_nan_depth_as_no_reading(trajectory_predictor):
    gray, depth, mask = frame(np.random.default_rng(4))
    holes = np.zeros_like(mask)
    holes[200:260, 250:400] = True
    with_nan = np.where(holes, np.float32(np.nan), depth)
    with_inf = np.where(holes, np.float32(np.inf), depth)
    with_zero = np.where(holes, np.float32(0.0), depth)
    expected = trajectory_predictor.predict(gray, with_zero, mask)
    np.testing.assert_array_equal(trajectory_predictor.predict(gray, with_nan, mask), expected)
    np.testing.assert_array_equal(trajectory_predictor.predict(gray, with_inf, mask), expected)
    assert np.isnan(with_nan[holes]).all()


def test_predictor_rejects_bad_frames_with_a_message(trajectory_predictor):
    gray, depth, mask = frame(np.random.default_rng(5))
    p = trajectory_predictor
    with pytest.raises(InferenceError, match="gray image must be a 2-D uint8"):
        p.predict(gray.astype(np.float32), depth, mask)
    with pytest.raises(InferenceError, match="gray image must be a 2-D uint8"):
        p.predict(np.dstack([gray] * 3), depth, mask)
    with pytest.raises(InferenceError, match="millimetres"):
        p.predict(gray, (depth * 1000).astype(np.uint16), mask)
    with pytest.raises(InferenceError, match=r"depth image shape .* differs"):
        p.predict(gray, depth[:-1], mask)
    with pytest.raises(InferenceError, match="negative"):
        p.predict(gray, depth - 1.0, mask)
    with pytest.raises(InferenceError, match="mask must be a 2-D bool"):
        p.predict(gray, depth, mask.astype(np.uint8) * 255)
    with pytest.raises(InferenceError, match="mask is empty"):
        p.predict(gray, depth, np.zeros_like(mask))
    with pytest.raises(InferenceError, match=r"preprocessed gray must be \(B, 1, 96, 128\)"):
        p.predict_preprocessed(np.zeros((1, 1, 64, 64), np.float32),
                               np.zeros((1, 1, 96, 128), np.float32))


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the no-CUDA message")
def test_cuda_asked_for_without_cuda_is_a_clear_error():
    with pytest.raises(InferenceError, match="CUDA is not available"):
        TrajectoryPredictor(PtPNet(PtPNetConfig.compact()), device="cuda")
    with pytest.raises(InferenceError, match="unknown device 'gpu0'"):
        TrajectoryPredictor(PtPNet(PtPNetConfig.compact()), device="gpu0")


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU")
def test_cuda_predictor_matches_cpu(trajectory_predictor, tmp_path):
    gray, depth, mask = frame(np.random.default_rng(6))
    path = save_checkpoint(tmp_path / "p.pt", trajectory_predictor.model.cpu(),
                           trajectory_predictor.config, 0, {})
    cpu = TrajectoryPredictor.from_checkpoint(path).predict(gray, depth, mask)
    gpu = TrajectoryPredictor.from_checkpoint(path, "cuda").predict(gray, depth, mask)
    np.testing.assert_allclose(gpu, cpu, atol=1e-3)


@pytest.mark.parametrize("shape", [(480, 640), (301, 403)])
def test_mask_predictor_returns_a_full_resolution_mask(tmp_path, shape):
    torch.manual_seed(7)
    config = UNetConfig(input_size=(96, 128), base_channels=4, levels=3)
    net = UNet(config).eval()
    gray, depth, _ = frame(np.random.default_rng(8), shape)
    depth[:40] = np.nan
    # Centre the random logits on this frame so the mask splits the image non-trivially.
    x = preprocess_unet(gray, np.nan_to_num(depth, nan=0.0), config.input_size)
    with torch.no_grad():
        net.out.bias -= net(torch.from_numpy(x["image"])[None]).median()
    path = save_checkpoint(tmp_path / "unet.pt", net, config, 0, {})
    predictor = MaskPredictor.from_checkpoint(path)
    mask = predictor.predict(gray, depth)
    assert mask.shape == shape and mask.dtype == np.bool_
    # Reference: the shared UNet preprocessing, the network, bilinear up-sampling, logit > 0.
    with torch.inference_mode():
        small = predictor.model(torch.from_numpy(x["image"])[None])
        full = torch.nn.functional.interpolate(small, size=shape, mode="bilinear",
                                               align_corners=False)[0, 0].numpy()
    decided = np.abs(full) > 1e-4
    np.testing.assert_array_equal(mask[decided], full[decided] > 0)
    assert 0.3 < mask.mean() < 0.7


def test_the_frozen_unet_answers_as_the_eager_one():
    torch.manual_seed(5)
    config = UNetConfig(input_size=(96, 128), base_channels=4, levels=3)
    net = UNet(config).eval()
    frozen = MaskPredictor(net)
    assert frozen._run.frozen is not None
    eager = MaskPredictor(UNet(config), freeze=False)
    eager.model.load_state_dict(frozen.model.state_dict())
    assert eager._run.frozen is None
    gray, depth, _ = frame(np.random.default_rng(10), (240, 320))
    np.testing.assert_allclose(frozen.logits(gray, depth).numpy(),
                               eager.logits(gray, depth).numpy(), atol=1e-5)


def test_mask_predictor_threshold_and_input_checks():
    net = UNet(UNetConfig(input_size=(32, 32), base_channels=4, levels=2))
    with pytest.raises(InferenceError, match="threshold must be a probability"):
        MaskPredictor(net, threshold=1.0)
    with pytest.raises(InferenceError, match="MaskPredictor needs a UNet"):
        MaskPredictor(PtPNet(PtPNetConfig.compact()))
    with pytest.raises(InferenceError, match="depth image must be float metres"):
        MaskPredictor(net).predict(np.zeros((40, 40), np.uint8), np.zeros((40, 40), np.uint16))
    gray, depth, _ = frame(np.random.default_rng(9), (64, 64))
    strict = MaskPredictor(net, threshold=0.9).predict(gray, depth)
    loose = MaskPredictor(net, threshold=0.1).predict(gray, depth)
    assert (strict <= loose).all()
