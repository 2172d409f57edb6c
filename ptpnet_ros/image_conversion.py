"""numpy ⇄ ``sensor_msgs/msg/Image`` for the encodings ptpnet uses, and the pixel conversions
that the nodes apply next to them (depth to metres, colour to RGB or grayscale).

Supported encodings (REP 118 / cv_bridge names):

========  =======  ========  =============================================
encoding  dtype    channels  meaning
========  =======  ========  =============================================
mono8     uint8    1         grayscale, or a 0/255 mask
mono16    uint16   1         16-bit grayscale; as depth, raw units
16UC1     uint16   1         depth in raw units (RealSense: millimetres)
32FC1     float32  1         depth in metres
rgb8      uint8    3         colour, channels R, G, B
bgr8      uint8    3         colour, channels B, G, R
========  =======  ========  =============================================

Arrays are (H, W) for one channel and (H, W, 3) for three, row 0 at the top of the image.
This runs at camera rate (30 Hz at 640×480) in every image node, so it never loops in Python
and copies only where it must.
"""

from __future__ import annotations

import array
import sys
from collections.abc import Collection
from types import MappingProxyType
from typing import NamedTuple

import cv2
import numpy as np
from builtin_interfaces.msg import Time
from sensor_msgs.msg import Image

from ptpnet_core.errors import ConfigError, PtpnetError


class ImageConversionError(PtpnetError, ValueError):
    """An image message or array does not fit its encoding (unknown or disallowed encoding,
    wrong dtype or shape, a row step shorter than a row, data of the wrong length)."""


class PixelFormat(NamedTuple):
    """How one encoding lays out a pixel: the numpy dtype of one channel and the channel count."""

    dtype: np.dtype
    channels: int

    @property
    def bytes_per_pixel(self) -> int:
        return self.dtype.itemsize * self.channels


ENCODINGS: MappingProxyType[str, PixelFormat] = MappingProxyType({
    "mono8": PixelFormat(np.dtype(np.uint8), 1),
    "mono16": PixelFormat(np.dtype(np.uint16), 1),
    "16UC1": PixelFormat(np.dtype(np.uint16), 1),
    "32FC1": PixelFormat(np.dtype(np.float32), 1),
    "rgb8": PixelFormat(np.dtype(np.uint8), 3),
    "bgr8": PixelFormat(np.dtype(np.uint8), 3),
})

DEPTH_ENCODINGS = ("16UC1", "mono16", "32FC1")
COLOUR_ENCODINGS = ("rgb8", "bgr8", "mono8")

_UINT16_MAX = np.iinfo(np.uint16).max


def pixel_format(encoding: str, allowed: Collection[str] | None = None) -> PixelFormat:
    """The pixel layout of ``encoding``.

    :param allowed: if given, the encodings the caller accepts (each must be supported).
    :raises ImageConversionError: naming the encoding and what would have been accepted.
    """
    if allowed is not None:
        unknown = sorted(set(allowed) - set(ENCODINGS))
        if unknown:
            raise ImageConversionError(
                f"allowed encodings {unknown} are not supported; supported: {sorted(ENCODINGS)}")
        if encoding not in allowed:
            raise ImageConversionError(
                f"image encoding {encoding!r} is not allowed here; expected one of "
                f"{sorted(allowed)}")
    if encoding not in ENCODINGS:
        raise ImageConversionError(
            f"unsupported image encoding {encoding!r}; supported: {sorted(ENCODINGS)}")
    return ENCODINGS[encoding]


def _check_array(image: np.ndarray, encoding: str, fmt: PixelFormat) -> None:
    """Raise unless ``image`` has the dtype kind/size and the shape that ``encoding`` needs."""
    if image.dtype.kind != fmt.dtype.kind or image.dtype.itemsize != fmt.dtype.itemsize:
        raise ImageConversionError(
            f"{encoding} image needs {fmt.dtype.name} pixels, got {image.dtype.name}")
    if fmt.channels == 1:
        ok = image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 1)
        expected = "(H, W)"
    else:
        ok = image.ndim == 3 and image.shape[2] == fmt.channels
        expected = f"(H, W, {fmt.channels})"
    if not ok:
        raise ImageConversionError(
            f"{encoding} image needs shape {expected}, got {tuple(image.shape)}")


def _stamp_msg(stamp: object) -> Time:
    if stamp is None:
        return Time()
    if isinstance(stamp, Time):
        return stamp
    to_msg = getattr(stamp, "to_msg", None)  # rclpy.time.Time, without importing rclpy here
    if callable(to_msg):
        return to_msg()
    raise ImageConversionError(
        f"stamp must be a builtin_interfaces/msg/Time or rclpy.time.Time, got "
        f"{type(stamp).__name__}")


def image_to_msg(image: np.ndarray, encoding: str, stamp: object = None,
                 frame_id: str = "") -> Image:
    """Pack an array into a new ``sensor_msgs/msg/Image``.

    The message holds the pixels in this machine's byte order (``is_bigendian`` says which)
    with unpadded rows (``step = width * bytes_per_pixel``).

    :param image: (H, W) or (H, W, 1) for mono8/mono16/16UC1/32FC1, (H, W, 3) for rgb8/bgr8,
        with the encoding's dtype (uint8, uint16 or float32; any byte order).
    :param encoding: one of :data:`ENCODINGS`.
    :param stamp: ``builtin_interfaces/msg/Time`` or ``rclpy.time.Time``; None gives time 0.
    :param frame_id: the optical frame the image was taken in.
    :raises ImageConversionError: on an unsupported encoding, wrong dtype or wrong shape.
    """
    fmt = pixel_format(encoding)
    image = np.asarray(image)
    _check_array(image, encoding, fmt)
    if not isinstance(frame_id, str):
        raise ImageConversionError(f"frame_id must be a str, got {type(frame_id).__name__}")
    native = np.ascontiguousarray(image, dtype=fmt.dtype.newbyteorder("="))
    msg = Image()
    msg.header.stamp = _stamp_msg(stamp)
    msg.header.frame_id = frame_id
    msg.height, msg.width = int(image.shape[0]), int(image.shape[1])
    msg.encoding = encoding
    msg.is_bigendian = sys.byteorder == "big"
    msg.step = msg.width * fmt.bytes_per_pixel
    # The generated setter keeps an array.array('B') as it is (ROS_PYTHON_CHECK_FIELDS=1) or
    # copies it with one memcpy (~0.1 ms for 640x480 rgb8). bytes are as fast unchecked but
    # 50-80 ms checked, and a list or memoryview is walked element by element (15-50 ms).
    data = array.array("B")
    data.frombytes(native.reshape(-1).view(np.uint8))
    msg.data = data
    return msg


def msg_to_image(msg: Image, encodings: Collection[str] | None = None) -> np.ndarray:
    """Unpack a ``sensor_msgs/msg/Image`` into a read-only array.

    Zero-copy (a view of ``msg.data``) when rows are unpadded and the byte order is native;
    a copy when ``step`` has padding or the message is in the other byte order.

    :param encodings: if given, the encodings the caller accepts (e.g. ``("16UC1", "32FC1")``
        for depth).
    :returns: (H, W) for single-channel encodings, (H, W, 3) for rgb8/bgr8, native byte order,
        dtype uint8, uint16 or float32; not writeable (``.copy()`` it to modify).
    :raises ImageConversionError: on an unsupported or disallowed encoding, ``step`` shorter
        than ``width * bytes_per_pixel``, or ``len(data) != step * height``.
    """
    encoding = msg.encoding
    fmt = pixel_format(encoding, encodings)
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    row_bytes = width * fmt.bytes_per_pixel
    if step < row_bytes:
        raise ImageConversionError(
            f"{encoding} image step {step} is shorter than width {width} x "
            f"{fmt.bytes_per_pixel} bytes per pixel = {row_bytes}")
    try:
        raw = np.frombuffer(msg.data, dtype=np.uint8)
    except TypeError as exc:
        raise ImageConversionError(
            f"image data must be a bytes-like buffer, got {type(msg.data).__name__}") from exc
    if raw.size != step * height:
        raise ImageConversionError(
            f"{encoding} image data has {raw.size} bytes, expected step {step} x height "
            f"{height} = {step * height}")
    wire = fmt.dtype.newbyteorder(">" if msg.is_bigendian else "<")
    if step != row_bytes:
        raw = np.ascontiguousarray(raw.reshape(height, step)[:, :row_bytes])
    shape = (height, width) if fmt.channels == 1 else (height, width, fmt.channels)
    image = raw.view(wire).reshape(shape)
    if not wire.isnative:
        image = image.astype(wire.newbyteorder("="))
    image.flags.writeable = False
    return image


def _check_depth_scale(depth_scale: float) -> float:
    scale = float(depth_scale)
    if not np.isfinite(scale) or scale <= 0:
        raise ConfigError(f"depth_scale must be a finite number > 0 metres per unit, "
                          f"got {depth_scale!r}")
    return scale


def _check_depth(depth: np.ndarray, encoding: str) -> np.ndarray:
    if encoding not in DEPTH_ENCODINGS:
        raise ImageConversionError(
            f"{encoding!r} is not a depth encoding; expected one of {list(DEPTH_ENCODINGS)}")
    depth = np.asarray(depth)
    _check_array(depth, encoding, ENCODINGS[encoding])
    return depth.reshape(depth.shape[:2])


def depth_to_metres(depth: np.ndarray, encoding: str, depth_scale: float) -> np.ndarray:
    """Depth as the core wants it: float32 metres, 0 meaning "no reading".

    :param depth: (H, W) raw depth as :func:`msg_to_image` returns it.
    :param encoding: ``16UC1``/``mono16`` (raw units, multiplied by ``depth_scale``; raw 0
        stays 0) or ``32FC1`` (already metres, so ``depth_scale`` is not applied; NaN, ±inf
        and values <= 0 become 0, since none of them is a distance the camera measured).
    :param depth_scale: metres per raw unit (D400 series: 0.001).
    :returns: (H, W) float32 metres, a new array.
    :raises ImageConversionError: on a non-depth encoding or the wrong dtype/shape.
    :raises ConfigError: when ``depth_scale`` is not a finite number > 0.
    """
    scale = _check_depth_scale(depth_scale)
    depth = _check_depth(depth, encoding)
    if encoding == "32FC1":
        # NaN and -inf fail "> 0" and +inf fails "< inf", so one comparison pair covers all.
        valid = (depth > 0) & (depth < np.inf)
        return np.where(valid, depth, np.float32(0)).astype(np.float32, copy=False)
    return np.multiply(depth, np.float32(scale), dtype=np.float32)


def metres_to_depth(depth_m: np.ndarray, encoding: str, depth_scale: float) -> np.ndarray:
    """The inverse of :func:`depth_to_metres`: float metres to a wire depth image.

    :param depth_m: (H, W) float depth in metres, 0 (or NaN/inf/negative) = no reading.
    :param encoding: ``16UC1``/``mono16`` (rounded to the nearest raw unit; a depth beyond
        65535 units is out of the sensor's range and becomes 0 rather than a false clipped
        reading) or ``32FC1`` (float32 metres, invalid readings 0).
    :param depth_scale: metres per raw unit for the integer encodings.
    :returns: (H, W) uint16 or float32, a new array.
    :raises ImageConversionError: on a non-depth encoding or a non-float/non-(H, W) array.
    :raises ConfigError: when ``depth_scale`` is not a finite number > 0.
    """
    scale = _check_depth_scale(depth_scale)
    if encoding not in DEPTH_ENCODINGS:
        raise ImageConversionError(
            f"{encoding!r} is not a depth encoding; expected one of {list(DEPTH_ENCODINGS)}")
    depth_m = np.asarray(depth_m)
    if depth_m.dtype.kind != "f" or depth_m.ndim != 2:
        raise ImageConversionError(
            f"depth in metres must be a float (H, W) array, got {depth_m.dtype.name} "
            f"{tuple(depth_m.shape)}")
    valid = (depth_m > 0) & (depth_m < np.inf)
    if encoding == "32FC1":
        return np.where(valid, depth_m, 0).astype(np.float32)
    # A huge finite depth may overflow to inf here; it lands above the range and becomes 0.
    with np.errstate(over="ignore"):
        raw = np.rint(np.divide(np.where(valid, depth_m, 0), scale, dtype=np.float64))
    raw[raw > _UINT16_MAX] = 0
    return raw.astype(np.uint16)


def to_rgb(image: np.ndarray, encoding: str) -> np.ndarray:
    """Colour image as (H, W, 3) uint8 RGB.

    :param encoding: ``rgb8`` (returned as it is, no copy), ``bgr8`` (channels reversed) or
        ``mono8`` (gray repeated in all three channels).
    :raises ImageConversionError: on another encoding or the wrong dtype/shape.
    """
    image = _check_colour(image, encoding)
    if encoding == "rgb8":
        return image
    # OpenCV's channel shuffles run ~10x faster than numpy's strided copy of image[..., ::-1].
    if encoding == "bgr8":
        return cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_BGR2RGB)
    return cv2.cvtColor(np.ascontiguousarray(image.reshape(image.shape[:2])), cv2.COLOR_GRAY2RGB)


def to_gray(image: np.ndarray, encoding: str) -> np.ndarray:
    """Colour image as (H, W) uint8 grayscale, Y = 0.299 R + 0.587 G + 0.114 B (ITU-R BT.601,
    OpenCV's ``COLOR_RGB2GRAY`` fixed-point rounding).

    :param encoding: ``rgb8``, ``bgr8`` or ``mono8`` (returned as it is, no copy).
    :raises ImageConversionError: on another encoding or the wrong dtype/shape.
    """
    image = _check_colour(image, encoding)
    if encoding == "mono8":
        return image if image.ndim == 2 else image[..., 0]
    code = cv2.COLOR_RGB2GRAY if encoding == "rgb8" else cv2.COLOR_BGR2GRAY
    return cv2.cvtColor(np.ascontiguousarray(image), code)


def _check_colour(image: np.ndarray, encoding: str) -> np.ndarray:
    if encoding not in COLOUR_ENCODINGS:
        raise ImageConversionError(
            f"{encoding!r} is not a colour encoding; expected one of {list(COLOUR_ENCODINGS)}")
    image = np.asarray(image)
    _check_array(image, encoding, ENCODINGS[encoding])
    return image
