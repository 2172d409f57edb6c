"""numpy ⇄ sensor_msgs/Image: round trips, padded and big-endian wire layouts, every rejection
with its message, the depth and colour conversions against slow references, and a real Fast
DDS round trip of camera-sized frames between two nodes."""

from __future__ import annotations

import array
import sys
import time
import uuid

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from sensor_msgs.msg import Image

from ptpnet_core.errors import ConfigError, PtpnetError
from ptpnet_ros.image_conversion import (
    ENCODINGS,
    ImageConversionError,
    depth_to_metres,
    image_to_msg,
    metres_to_depth,
    msg_to_image,
    to_gray,
    to_rgb,
)

N_CASES = 25


def random_image(rng: np.random.Generator, encoding: str, height: int, width: int) -> np.ndarray:
    """Random pixels covering the encoding's whole value range (NaN and ±inf included for
    32FC1, which the wire must carry bit for bit)."""
    fmt = ENCODINGS[encoding]
    shape = (height, width) if fmt.channels == 1 else (height, width, fmt.channels)
    if fmt.dtype == np.float32:
        image = rng.normal(0.0, 3.0, shape).astype(np.float32)
        specials = np.array([np.nan, np.inf, -np.inf, 0.0, -0.0], dtype=np.float32)
        image.flat[rng.integers(0, image.size, 5)] = specials
        return image
    return rng.integers(0, np.iinfo(fmt.dtype).max + 1, shape, dtype=fmt.dtype)


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    """Shape, dtype and every byte equal (NaN payloads included)."""
    return (a.shape == b.shape and a.dtype == b.dtype
            and np.ascontiguousarray(a).tobytes() == np.ascontiguousarray(b).tobytes())


def hand_built_msg(image: np.ndarray, encoding: str, pad: int = 0, bigendian: bool = False,
                   fill: int = 0xAB) -> Image:
    """A message laid out by hand, the slow obvious way: rows of ``image`` in the requested
    byte order, each followed by ``pad`` bytes of ``fill``."""
    fmt = ENCODINGS[encoding]
    wire = image.astype(fmt.dtype.newbyteorder(">" if bigendian else "<"))
    rows = [wire[r].tobytes() + bytes([fill]) * pad for r in range(image.shape[0])]
    msg = Image()
    msg.height, msg.width = image.shape[0], image.shape[1]
    msg.encoding = encoding
    msg.is_bigendian = bigendian
    msg.step = image.shape[1] * fmt.bytes_per_pixel + pad
    msg.data = array.array("B", b"".join(rows))
    return msg


@pytest.mark.parametrize("encoding", sorted(ENCODINGS))
def test_round_trip_every_encoding(encoding):
    rng = np.random.default_rng(sum(map(ord, encoding)))
    fmt = ENCODINGS[encoding]
    for case in range(N_CASES):
        height, width = (1, 1) if case == 0 else tuple(rng.integers(1, 40, 2))
        image = random_image(rng, encoding, height, width)
        stamp = Time(sec=int(rng.integers(0, 2**31)), nanosec=int(rng.integers(0, 10**9)))
        msg = image_to_msg(image, encoding, stamp=stamp, frame_id=f"frame_{case}")
        assert (msg.height, msg.width, msg.encoding) == (height, width, encoding)
        assert msg.step == width * fmt.bytes_per_pixel
        assert len(msg.data) == msg.step * height
        assert msg.is_bigendian == (sys.byteorder == "big")
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (stamp.sec, stamp.nanosec)
        assert msg.header.frame_id == f"frame_{case}"
        back = msg_to_image(msg)
        assert same_bits(back, image)
        # Unpadded native-order data is viewed, not copied, and the view cannot be written.
        assert np.shares_memory(back, np.frombuffer(msg.data, np.uint8))
        assert not back.flags.writeable


def test_single_channel_accepts_trailing_axis_and_any_layout():
    rng = np.random.default_rng(1)
    depth = rng.integers(0, 65536, (12, 17), dtype=np.uint16)
    assert same_bits(msg_to_image(image_to_msg(depth[..., None], "16UC1")), depth)
    # A strided view and a big-endian array are packed as the pixels they hold.
    big = np.ascontiguousarray(depth).astype(">u2")
    assert same_bits(msg_to_image(image_to_msg(big, "16UC1")), depth)
    colour = rng.integers(0, 256, (20, 30, 3), dtype=np.uint8)
    strided = colour[::2, ::3]
    assert same_bits(msg_to_image(image_to_msg(strided, "rgb8")), np.ascontiguousarray(strided))


def test_stamp_from_rclpy_time_and_default_zero():
    from rclpy.time import Time as RclpyTime

    image = np.zeros((2, 3), np.uint8)
    msg = image_to_msg(image, "mono8", stamp=RclpyTime(seconds=12, nanoseconds=345))
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (12, 345)
    msg = image_to_msg(image, "mono8")
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id) == (0, 0, "")


@pytest.mark.parametrize("encoding", sorted(ENCODINGS))
def test_padded_rows_read_correctly(encoding):
    rng = np.random.default_rng(7 + len(encoding))
    for _ in range(N_CASES):
        height, width = rng.integers(1, 30, 2)
        pad = int(rng.integers(1, 13))
        image = random_image(rng, encoding, height, width)
        back = msg_to_image(hand_built_msg(image, encoding, pad=pad))
        assert same_bits(back, image)
        assert back.flags.c_contiguous and not back.flags.writeable


@pytest.mark.parametrize("encoding", ["16UC1", "mono16", "32FC1"])
def test_big_endian_messages_read_correctly(encoding):
    rng = np.random.default_rng(11)
    for case in range(N_CASES):
        height, width = rng.integers(1, 30, 2)
        image = random_image(rng, encoding, height, width)
        msg = hand_built_msg(image, encoding, pad=3 * (case % 2), bigendian=True)
        back = msg_to_image(msg)
        assert back.dtype.isnative
        assert same_bits(back, image)
        # The same message flagged little-endian must decode to the byteswapped pixels.
        msg.is_bigendian = False
        assert same_bits(msg_to_image(msg), image.byteswap())


def test_encodings_filter():
    depth = image_to_msg(np.zeros((4, 5), np.uint16), "16UC1")
    assert msg_to_image(depth, encodings=("16UC1", "32FC1")).shape == (4, 5)
    with pytest.raises(ImageConversionError,
                       match=r"'16UC1' is not allowed here; expected one of \['32FC1', 'rgb8'\]"):
        msg_to_image(depth, encodings=("rgb8", "32FC1"))
    with pytest.raises(ImageConversionError, match=r"allowed encodings \['yuv422'\] are not"):
        msg_to_image(depth, encodings=("16UC1", "yuv422"))


@pytest.mark.parametrize(("make", "error", "pattern"), [
    (lambda: image_to_msg(np.zeros((4, 4), np.uint8), "yuv422"),
     ImageConversionError, r"unsupported image encoding 'yuv422'; supported: \["),
    (lambda: image_to_msg(np.zeros((4, 4, 3), np.uint8), "mono8"),
     ImageConversionError, r"mono8 image needs shape \(H, W\), got \(4, 4, 3\)"),
    (lambda: image_to_msg(np.zeros((4, 4), np.float32), "16UC1"),
     ImageConversionError, r"16UC1 image needs uint16 pixels, got float32"),
    (lambda: image_to_msg(np.zeros((4, 4), np.float64), "32FC1"),
     ImageConversionError, r"32FC1 image needs float32 pixels, got float64"),
    (lambda: image_to_msg(np.zeros((4, 4), np.int16), "mono16"),
     ImageConversionError, r"mono16 image needs uint16 pixels, got int16"),
    (lambda: image_to_msg(np.zeros((4, 4), np.uint8), "rgb8"),
     ImageConversionError, r"rgb8 image needs shape \(H, W, 3\), got \(4, 4\)"),
    (lambda: image_to_msg(np.zeros((4, 4, 4), np.uint8), "bgr8"),
     ImageConversionError, r"bgr8 image needs shape \(H, W, 3\), got \(4, 4, 4\)"),
    (lambda: image_to_msg(np.zeros((4, 4), np.uint8), "mono8", stamp=1.5),
     ImageConversionError, r"stamp must be a builtin_interfaces/msg/Time .*got float"),
    (lambda: image_to_msg(np.zeros((4, 4), np.uint8), "mono8", frame_id=3),
     ImageConversionError, r"frame_id must be a str, got int"),
])
def test_bad_arrays_are_rejected_with_a_message(make, error, pattern):
    with pytest.raises(error, match=pattern):
        make()


def _valid_msg(encoding: str = "rgb8", height: int = 6, width: int = 5) -> Image:
    rng = np.random.default_rng(3)
    return image_to_msg(random_image(rng, encoding, height, width), encoding)


def test_bad_messages_are_rejected_with_a_message():
    msg = _valid_msg("rgb8")
    msg.encoding = "bayer_rggb8"
    with pytest.raises(ImageConversionError, match=r"unsupported image encoding 'bayer_rggb8'"):
        msg_to_image(msg)

    msg = _valid_msg("rgb8")
    msg.step = 14
    with pytest.raises(ImageConversionError,
                       match=r"rgb8 image step 14 is shorter than width 5 x 3 bytes per pixel"):
        msg_to_image(msg)

    msg = _valid_msg("32FC1")
    msg.data = msg.data[:-1]
    with pytest.raises(ImageConversionError,
                       match=r"32FC1 image data has 119 bytes, expected step 20 x height 6 = 120"):
        msg_to_image(msg)

    msg = _valid_msg("16UC1")
    msg.data.extend([0, 0])
    with pytest.raises(ImageConversionError,
                       match=r"16UC1 image data has 62 bytes, expected step 10 x height 6 = 60"):
        msg_to_image(msg)

    # A step claiming padding that the data does not hold is a length error, not a misread.
    msg = _valid_msg("mono8")
    msg.step = 7
    with pytest.raises(ImageConversionError, match=r"expected step 7 x height 6 = 42"):
        msg_to_image(msg)


def test_errors_belong_to_the_project_hierarchy():
    assert issubclass(ImageConversionError, PtpnetError)
    assert issubclass(ImageConversionError, ValueError)


def slow_depth_to_metres(raw: np.ndarray, encoding: str, scale: float) -> np.ndarray:
    out = np.zeros(raw.shape, np.float32)
    for r in range(raw.shape[0]):
        for c in range(raw.shape[1]):
            v = raw[r, c]
            if encoding == "32FC1":
                out[r, c] = v if (np.isfinite(v) and v > 0) else 0.0
            else:
                out[r, c] = np.float32(v) * np.float32(scale)
    return out


@pytest.mark.parametrize("encoding", ["16UC1", "mono16", "32FC1"])
def test_depth_to_metres_matches_reference(encoding):
    rng = np.random.default_rng(5)
    for _ in range(N_CASES):
        height, width = rng.integers(1, 12, 2)
        raw = random_image(rng, encoding, height, width)
        if encoding != "32FC1":
            raw.flat[rng.integers(0, raw.size, 3)] = 0
        scale = float(rng.choice([0.001, 0.0001, 0.00025, 1.0]))
        metres = depth_to_metres(raw, encoding, scale)
        assert metres.dtype == np.float32 and metres.shape == raw.shape
        assert same_bits(metres, slow_depth_to_metres(raw, encoding, scale))
        assert np.all(np.isfinite(metres)) and np.all(metres >= 0)
        assert np.array_equal(metres == 0, ~((raw > 0) & np.isfinite(raw)))


def test_depth_scale_of_realsense_and_read_only_input():
    raw = np.array([[0, 1, 1000], [65535, 523, 0]], np.uint16)
    msg = image_to_msg(raw, "16UC1")
    metres = depth_to_metres(msg_to_image(msg), "16UC1", 0.001)
    np.testing.assert_allclose(metres, raw * 0.001, rtol=1e-6)
    assert metres[0, 0] == 0 and metres[1, 2] == 0
    assert metres.flags.writeable  # a new array the caller owns


@pytest.mark.parametrize("encoding", ["16UC1", "mono16"])
def test_metres_to_depth_inverts_depth_to_metres(encoding):
    rng = np.random.default_rng(9)
    for _ in range(N_CASES):
        raw = random_image(rng, encoding, *rng.integers(1, 20, 2))
        scale = float(rng.choice([0.001, 0.0001, 0.00025]))
        assert same_bits(metres_to_depth(depth_to_metres(raw, encoding, scale), encoding, scale),
                         raw)


def test_metres_to_depth_invalid_and_out_of_range_become_zero():
    depth_m = np.array([[0.5, np.nan, np.inf], [-1.0, 65.535, 65.536], [0.0, 0.0004, 0.0006]])
    raw = metres_to_depth(depth_m, "16UC1", 0.001)
    np.testing.assert_array_equal(raw, [[500, 0, 0], [0, 65535, 0], [0, 0, 1]])
    assert raw.dtype == np.uint16
    f = metres_to_depth(depth_m.astype(np.float32), "32FC1", 0.001)
    assert f.dtype == np.float32 and np.all(np.isfinite(f)) and f[0, 0] == np.float32(0.5)
    assert f[0, 1] == 0 and f[1, 0] == 0


@pytest.mark.parametrize(("make", "error", "pattern"), [
    (lambda: depth_to_metres(np.zeros((2, 2), np.uint8), "mono8", 0.001),
     ImageConversionError, r"'mono8' is not a depth encoding; expected one of \['16UC1'"),
    (lambda: depth_to_metres(np.zeros((2, 2), np.float32), "16UC1", 0.001),
     ImageConversionError, r"16UC1 image needs uint16 pixels, got float32"),
    (lambda: depth_to_metres(np.zeros((2, 2, 3), np.uint16), "16UC1", 0.001),
     ImageConversionError, r"16UC1 image needs shape \(H, W\), got \(2, 2, 3\)"),
    (lambda: depth_to_metres(np.zeros((2, 2), np.uint16), "16UC1", 0.0),
     ConfigError, r"depth_scale must be a finite number > 0 metres per unit, got 0.0"),
    (lambda: depth_to_metres(np.zeros((2, 2), np.uint16), "16UC1", float("nan")),
     ConfigError, r"depth_scale must be a finite number > 0 .*got nan"),
    (lambda: metres_to_depth(np.zeros((2, 2), np.uint16), "16UC1", 0.001),
     ImageConversionError, r"depth in metres must be a float \(H, W\) array, got uint16"),
    (lambda: metres_to_depth(np.zeros((2, 2)), "rgb8", 0.001),
     ImageConversionError, r"'rgb8' is not a depth encoding"),
    (lambda: to_rgb(np.zeros((2, 2), np.uint16), "16UC1"),
     ImageConversionError, r"'16UC1' is not a colour encoding; expected one of \['rgb8'"),
    (lambda: to_gray(np.zeros((2, 2), np.uint8), "bgr8"),
     ImageConversionError, r"bgr8 image needs shape \(H, W, 3\), got \(2, 2\)"),
])
def test_bad_depth_and_colour_inputs_are_rejected(make, error, pattern):
    with pytest.raises(error, match=pattern):
        make()


def test_colour_helpers_match_references():
    rng = np.random.default_rng(13)
    for _ in range(N_CASES):
        height, width = rng.integers(1, 25, 2)
        rgb = random_image(rng, "rgb8", height, width)
        bgr = np.ascontiguousarray(rgb[..., ::-1])
        assert to_rgb(rgb, "rgb8") is rgb
        assert same_bits(to_rgb(bgr, "bgr8"), rgb)
        gray_ref = rgb.astype(np.float64) @ np.array([0.299, 0.587, 0.114])
        gray = to_gray(rgb, "rgb8")
        assert gray.dtype == np.uint8 and gray.shape == (height, width)
        # Rounded to an integer from 14-bit fixed-point weights: within 0.5 plus 0.02.
        assert np.max(np.abs(gray - gray_ref)) <= 0.52
        assert same_bits(to_gray(bgr, "bgr8"), gray)
        mono = random_image(rng, "mono8", height, width)
        assert same_bits(to_rgb(mono, "mono8"), np.stack([mono] * 3, axis=-1))
        assert to_gray(mono, "mono8") is mono
    # Read-only views straight from msg_to_image are valid input.
    msg = image_to_msg(bgr, "bgr8")
    assert same_bits(to_gray(msg_to_image(msg), "bgr8"), to_gray(bgr, "bgr8"))


# --- Fast DDS round trip ---------------------------------------------------------------------

def camera_frames() -> dict[str, np.ndarray]:
    """One 640x480 RGB-D frame as a D435 would deliver it: rgb8 colour, 16UC1 depth in mm with
    holes, and the same depth as 32FC1 metres with NaN holes. Synthetic for now (a lit
    gradient with a box in front of a table plane); this is the one place to swap in a frame
    from the renderer."""
    height, width = 480, 640
    rng = np.random.default_rng(2024)
    v, u = np.mgrid[0:height, 0:width]
    depth_m = (0.6 + 0.4 * v / height).astype(np.float32)
    box = (np.abs(u - 320) < 90) & (np.abs(v - 260) < 60)
    depth_m[box] = 0.55
    holes = rng.random((height, width)) < 0.02
    depth_mm = np.where(holes, 0, np.rint(depth_m * 1000)).astype(np.uint16)
    depth_f = np.where(holes, np.float32(np.nan), depth_m).astype(np.float32)
    shade = (255 * (1.0 - 0.5 * depth_m)).astype(np.uint8)
    rgb = np.stack([shade, np.where(box, 200, shade).astype(np.uint8),
                    rng.integers(0, 256, (height, width), dtype=np.uint8)], axis=-1)
    return {"rgb8": rgb, "16UC1": depth_mm, "32FC1": depth_f}


def _spin_until(executor, condition, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            return False
        executor.spin_once(timeout_sec=0.05)
    return True


def test_fast_dds_round_trip_is_bit_identical(ros_context):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    frames = camera_frames()
    # Reliable so that a frame the test sends is a frame the test gets; the nodes themselves
    # use sensor-data QoS for camera images.
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
    prefix = f"/ptpnet_test_{uuid.uuid4().hex[:8]}"
    topics = {encoding: f"{prefix}/image_{encoding.lower()}" for encoding in frames}
    talker = rclpy.create_node("image_talker", context=ros_context)
    listener = rclpy.create_node("image_listener", context=ros_context)
    # One thread spins both nodes; spin_once with a short timeout gives bounded waits.
    executor = SingleThreadedExecutor(context=ros_context)
    try:
        received: dict[str, Image] = {}
        publishers = {e: talker.create_publisher(Image, t, qos) for e, t in topics.items()}
        subs = {e: listener.create_subscription(
                    Image, t, lambda msg, e=e: received.__setitem__(e, msg), qos)
                for e, t in topics.items()}
        executor.add_node(talker)
        executor.add_node(listener)
        matched = _spin_until(executor, lambda: all(
            publishers[e].get_subscription_count() >= 1 and subs[e].get_publisher_count() >= 1
            for e in topics), timeout_s=15.0)
        assert matched, "publishers and subscriptions did not discover each other in 15 s"

        sent = {}
        for i, (encoding, image) in enumerate(frames.items()):
            stamp = Time(sec=1_700_000_000 + i, nanosec=123_456_789 + i)
            frame_id = f"camera_color_optical_frame_{i}"
            sent[encoding] = (stamp, frame_id)
            publishers[encoding].publish(image_to_msg(image, encoding, stamp, frame_id))
        assert _spin_until(executor, lambda: len(received) == len(frames), timeout_s=15.0), \
            f"received only {sorted(received)} of {sorted(frames)} within 15 s"

        for encoding, image in frames.items():
            msg = received[encoding]
            stamp, frame_id = sent[encoding]
            assert msg.encoding == encoding
            assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (stamp.sec, stamp.nanosec)
            assert msg.header.frame_id == frame_id
            assert same_bits(msg_to_image(msg, encodings=(encoding,)), image)
    finally:
        executor.shutdown(timeout_sec=1.0)
        talker.destroy_node()
        listener.destroy_node()
