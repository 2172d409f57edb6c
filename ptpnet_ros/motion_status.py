"""The status messages of the motion half of the cell: how ``trajectory_streamer`` reports on
``/ptpnet/execution_status`` and ``sim_arm`` on ``/sim_arm/pick_result``, and how
``pick_coordinator`` and the cell runner read them back.

Both are ``diagnostic_msgs/DiagnosticStatus``: ``level`` (OK, WARN, ERROR), ``name`` (the
reporting node), ``message`` (one line for people) and ``values`` (string key-values for
programs). Every status names the trajectory it is about by ``stamp``: the image stamp of the
camera frame the trajectory came from, written ``<sec>.<nanosec, 9 digits>`` (exact, so it
compares equal to the stamp it was made from).

Streamer states (key ``state``): ``accepted`` (planned; streaming starts), ``planned`` (a
plan-only request, ``/plan_shoe``: planned and published for inspection, nothing streamed),
``refused`` (nothing moves; ``reason`` says why), ``done`` (every setpoint sent) and ``aborted``
(streaming stopped early; ``reason``: stale joint states at ERROR level, or "stopped on request
…" at WARN after ``~/stop``, whose setpoints brought the arm to rest and count in ``sent``).
"""

from __future__ import annotations

import math

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

from ptpnet_ros.conversions import NS_PER_S

ACCEPTED = "accepted"
PLANNED = "planned"
REFUSED = "refused"
DONE = "done"
ABORTED = "aborted"
STATES = (ACCEPTED, PLANNED, REFUSED, DONE, ABORTED)
#: States after which the streamer is idle again.
FINAL_STATES = (PLANNED, REFUSED, DONE, ABORTED)

OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR


def stamp_key(stamp: Time) -> str:
    """The ``stamp`` value of a status: ``<sec>.<nanosec>`` with 9 nanosecond digits."""
    return f"{int(stamp.sec)}.{int(stamp.nanosec):09d}"


def stamp_key_to_ns(key: str) -> int:
    """Integer nanoseconds of a :func:`stamp_key` string (-1 when it is not one)."""
    sec, dot, nanosec = key.partition(".")
    if not (dot and sec.isdigit() and nanosec.isdigit() and len(nanosec) == 9):
        return -1
    return int(sec) * NS_PER_S + int(nanosec)


def _text(value: object) -> str:
    """A key-value string: floats with enough digits for metres and milliseconds, bools as
    ``true``/``false`` (as ROS parameters write them), NaN as ``nan``."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return "nan" if math.isnan(value) else f"{value:.6g}"
    return str(value)


def make_status(name: str, level: bytes, message: str, values: dict[str, object]
                ) -> DiagnosticStatus:
    """A ``DiagnosticStatus`` with ``values`` (any printable values) as string key-values."""
    msg = DiagnosticStatus()
    msg.level = level
    msg.name = name
    msg.message = message
    msg.values = [KeyValue(key=key, value=_text(value)) for key, value in values.items()]
    return msg


def status_values(msg: DiagnosticStatus) -> dict[str, str]:
    """The key-values of ``msg`` as a dict (a repeated key: the last one wins)."""
    return {kv.key: kv.value for kv in msg.values}


def float_value(values: dict[str, str], key: str) -> float:
    """``values[key]`` as a float; NaN when it is missing or not a number."""
    try:
        return float(values[key])
    except (KeyError, ValueError):
        return math.nan


def stamp_ns_of(values: dict[str, str]) -> int:
    """The ``stamp`` of a status's values in nanoseconds (-1 when missing or malformed)."""
    return stamp_key_to_ns(values.get("stamp", ""))


def stamp_age_ms(stamp_ns: int, now_ns: int) -> float:
    """How long after the image stamp ``now_ns`` is, in milliseconds."""
    return (now_ns - stamp_ns) / 1e6

