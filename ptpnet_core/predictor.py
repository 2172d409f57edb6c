"""Runtime wrappers around the networks: input validation, the shared preprocessing, device
placement and, for trajectories, projection of every rotation onto SO(3).

These are the single seam the ROS nodes and the evaluation call; the networks themselves stay
pure ``nn.Module``s (``ptpnet_core.models``).
"""

from __future__ import annotations

import os
import warnings

import numpy as np
import torch
from torch import nn

from ptpnet_core import se3
from ptpnet_core.checkpoint import build_model, load_checkpoint
from ptpnet_core.errors import CameraError, PtpnetError
from ptpnet_core.models.ptpnet import PtPNet, PtPNetConfig, prepare_inputs
from ptpnet_core.models.unet import UNet, UNetConfig, fold_batch_norm
from ptpnet_core.preprocess import check_images, frame_tensor, preprocess_unet


class InferenceError(PtpnetError, ValueError):
    """An input frame cannot be run through a network (bad shape, dtype, empty mask), the device
    asked for is not there, or the network produced non-finite numbers."""


def resolve_device(device: str | torch.device = "cpu") -> torch.device:
    """``torch.device`` for ``device``; CPU unless CUDA is asked for and present.

    :raises InferenceError: on an unknown device string, or CUDA asked for but not available.
    """
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError):
        raise InferenceError(f"unknown device {device!r}; expected 'cpu' or 'cuda[:N]'") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise InferenceError(f"device {device!r} asked for but CUDA is not available here")
    if dev.type not in ("cpu", "cuda"):
        raise InferenceError(f"unsupported device {device!r}; expected 'cpu' or 'cuda[:N]'")
    return dev


def _prepare(model: nn.Module, device: torch.device) -> nn.Module:
    # channels_last made the convolutions 25–35 % faster on the CPU at batch 1 (see
    # ptpnet_core.models.ptpnet) and is what cuDNN prefers too.
    return model.to(device).eval().to(memory_format=torch.channels_last)


def _freeze_batch_one(model: nn.Module, examples: tuple[torch.Tensor, ...]
                      ) -> torch.jit.ScriptModule | None:
    """A TorchScript copy of ``model`` traced on ``examples`` (batch 1) and frozen, for the CPU;
    None on another device or when tracing fails (the eager model then runs).

    Why: at batch 1 on a CPU these small networks spend much of their time in Python, one
    module call at a time. Traced and frozen, PtPNet's two compact streams ran in 3.7 ms
    instead of 6.7 and the UNet in 9.2 ms instead of 10.2, with the same outputs to float
    rounding (``ptpnet bench inference``). The trace is only valid for the examples' shapes
    (the UNet's upsampling sizes become constants), so it is only used for those.

    torch 2.13 (pinned) marks ``torch.jit.trace`` and ``freeze`` deprecated in favour of
    ``torch.compile``, which on a CPU needs a C++ toolchain and tens of seconds per network at
    every node start; should a later torch drop them, this returns None and the eager model
    runs.
    """
    if examples[0].device.type != "cpu":
        return None
    try:
        with warnings.catch_warnings():
            # The traced branches (anchor present, its shape) are those of these examples.
            warnings.simplefilter("ignore", torch.jit.TracerWarning)
            warnings.simplefilter("ignore", DeprecationWarning)
            with torch.no_grad():
                return torch.jit.freeze(torch.jit.trace(model, examples))
    except (AttributeError, RuntimeError, torch.jit.Error):
        return None


class _Runner:
    """Runs a network: the frozen batch-1 copy for inputs of its traced shapes, the eager
    model otherwise (batches, other sizes, other devices)."""

    def __init__(self, model: nn.Module, examples: tuple[torch.Tensor, ...] | None) -> None:
        self.model = model
        self.frozen = None if examples is None else _freeze_batch_one(model, examples)
        self.shapes = None if examples is None else [tuple(x.shape) for x in examples]

    def __call__(self, *inputs: torch.Tensor) -> torch.Tensor:
        if self.frozen is not None and [tuple(x.shape) for x in inputs] == self.shapes:
            return self.frozen(*inputs)
        return self.model(*inputs)


def _to_input(x: np.ndarray, device: torch.device) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(x))[None].to(device).contiguous(
        memory_format=torch.channels_last)


class TrajectoryPredictor:
    """One masked RGB-D frame → N camera-frame poses of the hook tool frame E.

    :param model: a ``PtPNet`` (its ``config`` fixes input size and normalisation). The
        predictor takes it over: it is put in eval mode and moved to ``device``, not copied.
    :param device: ``"cpu"`` (default) or ``"cuda"``.
    :param freeze: on the CPU, run single frames through a TorchScript-frozen copy of the
        network (``_freeze_batch_one``); its weights are those of the moment of construction.
    """

    def __init__(self, model: PtPNet, device: str | torch.device = "cpu",
                 freeze: bool = True) -> None:
        if not isinstance(model, PtPNet):
            raise InferenceError(f"TrajectoryPredictor needs a PtPNet, got "
                                 f"{type(model).__name__}")
        self.device = resolve_device(device)
        self.model = _prepare(model, self.device)
        self.config: PtPNetConfig = model.config
        examples = None
        if freeze:
            h, w = self.config.input_size
            image = torch.zeros(1, 1, h, w, device=self.device).contiguous(
                memory_format=torch.channels_last)
            examples = (image, image.clone())
            if self.config.anchored:
                examples += (torch.tensor([[0.0, 0.0, 0.7]], device=self.device),)
        self._run = _Runner(self.model, examples)

    @classmethod
    def from_checkpoint(cls, path: str | os.PathLike,
                        device: str | torch.device = "cpu") -> TrajectoryPredictor:
        """:raises CheckpointError: when ``path`` is not a PtPNet checkpoint."""
        return cls(build_model(load_checkpoint(path, kind="ptpnet")), device)

    def predict(self, gray_u8: np.ndarray, depth_m: np.ndarray, mask: np.ndarray,
                K: np.ndarray | None = None) -> np.ndarray:
        """Trajectory for one frame.

        :param gray_u8: ``(H, W)`` uint8 grayscale.
        :param depth_m: ``(H, W)`` float depth in metres aligned to it; 0/NaN/inf = no reading.
        :param mask: ``(H, W)`` bool shoe mask (True = shoe); must not be empty.
        :param K: ``(3, 3)`` intrinsics of these images; required when the model is anchored
            (``config.input_mode == "shoe_crop"``), ignored otherwise.
        :returns: ``(N, 4, 4)`` float64 ``T_camera_E`` per waypoint (camera optical frame,
            metres), each rotation projected onto SO(3).
        :raises InferenceError: on a bad input or a non-finite network output.
        """
        # NaN / inf depth pass the check: preprocessing treats them as "no reading", like 0.
        check_images(gray_u8, depth_m, mask, error=InferenceError)
        if not mask.any():
            raise InferenceError("mask is empty: no shoe pixels to predict a trajectory from")
        c = self.config
        if c.anchored:
            if K is None:
                raise InferenceError(f"this model (input_mode {c.input_mode!r}) needs the "
                                     "camera intrinsics K of the frame")
            K = np.asarray(K, dtype=np.float64)
            if K.shape != (3, 3) or not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0:
                raise InferenceError(f"K must be a finite (3, 3) intrinsic matrix with positive "
                                     f"focal lengths, got {K.tolist()}")
        try:
            x = prepare_inputs(c, frame_tensor(gray_u8)[None],
                               frame_tensor(depth_m, np.float32)[None],
                               frame_tensor(mask)[None],
                               None if K is None else frame_tensor(K))
        except CameraError as exc:
            raise InferenceError(str(exc)) from None
        return self.predict_preprocessed(x["gray"], x["depth"], x.get("anchor"))[0]

    def predict_preprocessed(self, gray: np.ndarray | torch.Tensor,
                             depth: np.ndarray | torch.Tensor,
                             anchor: np.ndarray | torch.Tensor | None = None) -> np.ndarray:
        """Trajectories for a batch already through ``models.ptpnet.prepare_inputs``.

        :param gray: ``(B, 1, h, w)`` float32 at ``config.input_size``.
        :param depth: ``(B, 1, h, w)`` float32.
        :param anchor: ``(B, 3)`` metres, for anchored models only.
        :returns: ``(B, N, 4, 4)`` float64 ``T_camera_E`` with rotations projected onto SO(3).
        :raises InferenceError: on a wrong shape or a non-finite network output.
        """
        h, w = self.config.input_size
        for name, x in (("gray", gray), ("depth", depth)):
            if len(x.shape) != 4 or tuple(x.shape[1:]) != (1, h, w):
                raise InferenceError(f"preprocessed {name} must be (B, 1, {h}, {w}), got "
                                     f"{tuple(x.shape)}")
        if gray.shape[0] != depth.shape[0]:
            raise InferenceError(f"gray and depth batches differ in size: {gray.shape[0]} vs "
                                 f"{depth.shape[0]}")
        anchor_t = None
        if self.config.anchored:
            if anchor is None or tuple(anchor.shape) != (gray.shape[0], 3):
                raise InferenceError(f"this model needs an anchor of shape ({gray.shape[0]}, 3), "
                                     f"got {None if anchor is None else tuple(anchor.shape)}")
            anchor_t = torch.as_tensor(anchor, dtype=torch.float32).to(self.device)
        gray_t, depth_t = (torch.as_tensor(x, dtype=torch.float32).to(self.device).contiguous(
            memory_format=torch.channels_last) for x in (gray, depth))
        with torch.inference_mode():
            inputs = (gray_t, depth_t) if anchor_t is None else (gray_t, depth_t, anchor_t)
            raw = self._run(*inputs).double().cpu().numpy()
        if not np.isfinite(raw).all():
            raise InferenceError("the network produced NaN or inf; the weights are broken or the "
                                 "input is far outside the training range")
        return se3.waypoints_to_matrices(
            raw.reshape(raw.shape[0], self.config.n_waypoints, se3.WAYPOINT_SIZE), project=True)


class MaskPredictor:
    """One unmasked RGB-D frame → the shoe mask at the frame's full resolution.

    :param model: a ``UNet`` (its ``config`` fixes the reduced input size and normalisation);
        taken over like ``TrajectoryPredictor``'s, and its BatchNorms folded into the
        convolutions (``models.unet.fold_batch_norm``): it is for inference from then on.
    :param device: ``"cpu"`` (default) or ``"cuda"``.
    :param threshold: probability above which a pixel is shoe.
    :param freeze: on the CPU, run frames through a TorchScript-frozen copy of the network
        (``_freeze_batch_one``), as ``TrajectoryPredictor`` does.
    """

    def __init__(self, model: UNet, device: str | torch.device = "cpu",
                 threshold: float = 0.5, freeze: bool = True) -> None:
        if not isinstance(model, UNet):
            raise InferenceError(f"MaskPredictor needs a UNet, got {type(model).__name__}")
        if not 0.0 < threshold < 1.0:
            raise InferenceError(f"threshold must be a probability in (0, 1), got {threshold}")
        self.device = resolve_device(device)
        self.model = _prepare(fold_batch_norm(model), self.device)
        self.config: UNetConfig = model.config
        self.logit_threshold = float(np.log(threshold / (1.0 - threshold)))
        examples = None
        if freeze:
            h, w = self.config.input_size
            examples = (torch.zeros(1, UNet.in_channels, h, w, device=self.device)
                        .contiguous(memory_format=torch.channels_last),)
        self._run = _Runner(self.model, examples)

    @classmethod
    def from_checkpoint(cls, path: str | os.PathLike, device: str | torch.device = "cpu",
                        threshold: float = 0.5) -> MaskPredictor:
        """:raises CheckpointError: when ``path`` is not a UNet checkpoint."""
        return cls(build_model(load_checkpoint(path, kind="unet")), device, threshold)

    def logits(self, gray_u8: np.ndarray, depth_m: np.ndarray) -> torch.Tensor:
        """Mask logits ``(H, W)`` float32 at full resolution (CPU tensor).

        :raises InferenceError: on a bad input.
        """
        check_images(gray_u8, depth_m, None, error=InferenceError)
        c = self.config
        x = preprocess_unet(gray_u8, depth_m, c.input_size, None, c.gray_divisor,
                            c.depth_divisor_m)
        with torch.inference_mode():
            small = self._run(_to_input(x["image"], self.device))
            full = nn.functional.interpolate(small, size=gray_u8.shape, mode="bilinear",
                                             align_corners=False)
        return full[0, 0].float().cpu()

    def predict(self, gray_u8: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
        """Shoe mask for one frame.

        :param gray_u8: ``(H, W)`` uint8 grayscale.
        :param depth_m: ``(H, W)`` float depth in metres aligned to it; 0/NaN/inf = no reading.
        :returns: ``(H, W)`` bool, True = shoe.
        :raises InferenceError: on a bad input.
        """
        return (self.logits(gray_u8, depth_m) > self.logit_threshold).numpy()
