"""Approximate-time pairing of several message streams by stamp (colour, depth and camera info of
one RealSense frameset), with bounded queues and an account of everything that did not pair.

realsense2_camera can give the colour and depth of one frameset different stamps, or drop one of
them; an exact-time synchroniser then stalls. This one groups one message from every stream
whose stamps lie within ``slop_s`` of each other, emits groups in stamp order, and reports each
message it gives up on with the reason, so a node can log what did not pair.

No rclpy in here: stamps are integer nanoseconds (``conversions.stamp_to_ns``), messages are
opaque objects, so the logic is testable alone.

Rules:

* A message is queued in its stream, sorted by stamp (arrival order does not matter).
* After each arrival, the group that contains the new message and has the smallest stamp
  spread (ties: earliest) is emitted if that spread is <= ``slop_s``.
* Emitting a group retires everything up to it: messages older than the group's oldest stamp
  can no longer be emitted in order and are dropped as ``unpaired`` (naming the streams that
  had no partner for them), and later arrivals not newer than the last group are ``late``.
* A stream's queue holds at most ``queue_size`` messages; the oldest goes first (``overflow``).
* A second message with a stamp already queued in its stream replaces the first
  (``duplicate``).
* A message more than ``jump_back_s`` older than the last group emitted means the stamps
  jumped back in time (a bag played in a loop, a camera or a simulation clock restarted): the
  synchroniser forgets its queues and its last group and starts over with that message, and
  the result says so (``jumped_back_ns``). Without this every later message was ``late`` until
  the stamps caught up, which for a looped bag is never.
"""

from __future__ import annotations

import bisect
import itertools
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from ptpnet_core.errors import ConfigError

NS_PER_S = 1_000_000_000


@dataclass(frozen=True)
class SyncConfig:
    """Settings of the approximate-time synchroniser.

    :param slop_s: largest stamp spread within a group, seconds. RealSense framesets are
        20–35 ms apart at 30 Hz and colour/depth of one set are within a few ms, so 15 ms
        pairs a set without reaching into the neighbouring one.
    :param queue_size: messages kept per stream while waiting for partners.
    :raises ConfigError: naming the field.
    """

    slop_s: float = field(default=0.015, metadata={
        "description": "largest stamp difference between the messages of one group, seconds",
        "range": (0.0, 1.0)})
    queue_size: int = field(default=10, metadata={
        "description": "messages kept per stream while waiting for their partners",
        "range": (1, 1000)})
    jump_back_s: float = field(default=1.0, metadata={
        "description": "a message this much older than the last group emitted means the "
                       "stamps jumped back in time: the synchroniser starts over, seconds",
        "range": (0.001, 3600.0)})

    def __post_init__(self) -> None:
        if isinstance(self.slop_s, bool) or not isinstance(self.slop_s, (int, float)) \
                or not 0.0 <= self.slop_s <= 1.0:
            raise ConfigError(f"sync.slop_s must be a number of seconds in [0, 1], got "
                              f"{self.slop_s!r}")
        if isinstance(self.queue_size, bool) or not isinstance(self.queue_size, int) \
                or not 1 <= self.queue_size <= 1000:
            raise ConfigError(f"sync.queue_size must be an integer in [1, 1000], got "
                              f"{self.queue_size!r}")
        if isinstance(self.jump_back_s, bool) or not isinstance(self.jump_back_s, (int, float)) \
                or not 0.001 <= self.jump_back_s <= 3600.0:
            raise ConfigError(f"sync.jump_back_s must be a number of seconds in [0.001, 3600], "
                              f"got {self.jump_back_s!r}")


@dataclass(frozen=True)
class Dropped:
    """A message the synchroniser gave up on.

    :param stream: its stream's name.
    :param stamp_ns: its stamp, nanoseconds.
    :param reason: ``unpaired``, ``late``, ``overflow`` or ``duplicate``.
    :param missing: for ``unpaired``/``overflow``: the streams that had no message within slop.
    :param at_start: ``unpaired`` for want of partners by the first group ever emitted: a
        message from before every stream was flowing (a node started mid-frameset), not a
        fault.
    """

    stream: str
    stamp_ns: int
    reason: str
    missing: tuple[str, ...] = ()
    at_start: bool = False

    @property
    def level(self) -> str:
        """The log level a node reports it at: ``info`` for a drop at start, else ``warning``."""
        return "info" if self.at_start else "warning"

    def describe(self) -> str:
        """One log line: what was dropped, when, and why."""
        stamp = f"{self.stamp_ns // NS_PER_S}.{self.stamp_ns % NS_PER_S:09d}"
        if self.reason == "late":
            why = "it arrived after a newer group had been emitted"
        elif self.reason == "duplicate":
            why = "a second message with the same stamp replaced it"
        elif self.missing:
            why = f"no {', '.join(self.missing)} message within slop"
            if self.reason == "overflow":
                why += " before its queue filled"
        elif self.reason == "overflow":
            why = "its queue filled before a group with it could be emitted"
        else:
            why = "a newer group with a smaller stamp spread was emitted first"
        if self.at_start:
            why += " (before the first complete group: the streams started apart)"
        return f"dropped {self.stream} stamped {stamp} ({self.reason}): {why}"


@dataclass(frozen=True)
class SyncResult:
    """What one ``add`` produced.

    :param group: stream name → message for an emitted group, or None.
    :param stamp_ns: the stamps of the group's messages by stream (empty without a group).
    :param dropped: messages given up on during this call.
    :param jumped_back_ns: how far the stamps jumped back in time, when this message made the
        synchroniser start over (0 otherwise); ``discarded`` messages were queued then.
    """

    group: dict[str, Any] | None
    stamp_ns: dict[str, int]
    dropped: tuple[Dropped, ...]
    jumped_back_ns: int = 0
    discarded: int = 0

    def describe_jump(self) -> str:
        """One log line about the jump back in time (empty without one)."""
        if not self.jumped_back_ns:
            return ""
        return (f"stamps jumped back in time by {self.jumped_back_ns / NS_PER_S:.3f} s (a "
                f"bag looped, a camera or clock restarted): pairing starts over, "
                f"{self.discarded} queued message(s) discarded")


@dataclass
class SyncStats:
    """Counters since construction: groups emitted and messages dropped by reason."""

    received: int = 0
    groups: int = 0
    resets: int = 0
    dropped: dict[str, int] = field(default_factory=lambda: {
        "unpaired": 0, "late": 0, "overflow": 0, "duplicate": 0})


class ApproximateTimeSync:
    """Groups one message per stream by stamp; see the module docstring for the rules.

    Not thread-safe: call ``add`` from one callback group (the nodes' subscriptions share one
    mutually exclusive group).

    :param streams: the stream names (at least two, distinct).
    :param config: slop and queue size.
    :raises ConfigError: for fewer than two or repeated stream names.
    """

    def __init__(self, streams: Sequence[str], config: SyncConfig = SyncConfig()) -> None:
        streams = tuple(streams)
        if len(streams) < 2 or len(set(streams)) != len(streams):
            raise ConfigError(f"a synchroniser needs two or more distinct streams, got "
                              f"{list(streams)}")
        self.streams = streams
        self.config = config
        self._slop_ns = round(config.slop_s * NS_PER_S)
        # Per stream: sorted stamps and the messages in the same order.
        self._stamps: dict[str, list[int]] = {s: [] for s in streams}
        self._msgs: dict[str, list[Any]] = {s: [] for s in streams}
        self._watermark_ns: int | None = None
        self.stats = SyncStats()

    def pending(self) -> dict[str, int]:
        """Messages waiting per stream (never more than ``queue_size`` each)."""
        return {s: len(self._stamps[s]) for s in self.streams}

    def add(self, stream: str, stamp_ns: int, msg: Any) -> SyncResult:
        """Offer one message of ``stream`` stamped ``stamp_ns`` (integer nanoseconds).

        :raises ConfigError: for an unknown stream name.
        """
        if stream not in self._stamps:
            raise ConfigError(f"unknown stream {stream!r}; this synchroniser pairs "
                              f"{list(self.streams)}")
        self.stats.received += 1
        dropped: list[Dropped] = []
        jumped_back_ns = discarded = 0
        if self._watermark_ns is not None \
                and self._watermark_ns - stamp_ns > round(self.config.jump_back_s * NS_PER_S):
            jumped_back_ns = self._watermark_ns - stamp_ns
            discarded = sum(len(q) for q in self._stamps.values())
            for s in self.streams:
                self._stamps[s].clear()
                self._msgs[s].clear()
            self._watermark_ns = None
            self.stats.resets += 1
        result = self._add(stream, stamp_ns, msg, dropped)
        if jumped_back_ns:
            result = SyncResult(result.group, result.stamp_ns, result.dropped, jumped_back_ns,
                                discarded)
        return result

    def _add(self, stream: str, stamp_ns: int, msg: Any, dropped: list[Dropped]
             ) -> SyncResult:
        if self._watermark_ns is not None and stamp_ns <= self._watermark_ns:
            dropped.append(Dropped(stream, stamp_ns, "late"))
            return self._result(None, {}, dropped)
        stamps, msgs = self._stamps[stream], self._msgs[stream]
        i = bisect.bisect_left(stamps, stamp_ns)
        if i < len(stamps) and stamps[i] == stamp_ns:
            dropped.append(Dropped(stream, stamp_ns, "duplicate"))
            msgs[i] = msg
        else:
            stamps.insert(i, stamp_ns)
            msgs.insert(i, msg)
            if len(stamps) > self.config.queue_size:
                old = stamps.pop(0)
                msgs.pop(0)
                dropped.append(Dropped(stream, old, "overflow", self._missing(stream, old)))
                if old == stamp_ns:
                    # The new message was the oldest of a full queue: nothing to pair.
                    return self._result(None, {}, dropped)
        group = self._best_group(stream, stamp_ns)
        if group is None:
            return self._result(None, {}, dropped)
        chosen = {s: self._stamps[s][k] for s, k in group.items()}
        out = {s: self._msgs[s][k] for s, k in group.items()}
        # Older than its stream's member of the group, a message cannot be emitted in stamp
        # order any more. ``missing`` is judged with every queue still intact, so an empty one
        # means a tighter group won.
        first = self._watermark_ns is None
        for s in self.streams:
            for old in self._stamps[s][:group[s]]:
                missing = self._missing(s, old)
                dropped.append(Dropped(s, old, "unpaired", missing,
                                       at_start=first and bool(missing)))
        for s in self.streams:
            k = group[s]
            del self._stamps[s][:k + 1]
            del self._msgs[s][:k + 1]
        self._watermark_ns = max(chosen.values())
        # Messages newer than the oldest stamp of the group but not newer than the watermark
        # (possible with three streams) cannot be emitted in order any more.
        for s in self.streams:
            while self._stamps[s] and self._stamps[s][0] <= self._watermark_ns:
                dropped.append(Dropped(s, self._stamps[s].pop(0), "late"))
                self._msgs[s].pop(0)
        self.stats.groups += 1
        return self._result(out, chosen, dropped)

    def _result(self, group: dict[str, Any] | None, stamps: dict[str, int],
                dropped: list[Dropped]) -> SyncResult:
        for d in dropped:
            self.stats.dropped[d.reason] += 1
        return SyncResult(group, stamps, tuple(dropped))

    def _missing(self, stream: str, stamp_ns: int) -> tuple[str, ...]:
        """The other streams with no queued message within slop of ``stamp_ns``."""
        return tuple(s for s in self.streams if s != stream and not any(
            abs(t - stamp_ns) <= self._slop_ns for t in self._stamps[s]))

    def _best_group(self, stream: str, stamp_ns: int) -> dict[str, int] | None:
        """Queue indices of the group containing the new message with the smallest spread
        (ties: the earliest), or None if no group fits within slop."""
        new_index = self._stamps[stream].index(stamp_ns)
        candidates = []
        for s in self.streams:
            if s == stream:
                candidates.append([(new_index, stamp_ns)])
                continue
            near = [(k, t) for k, t in enumerate(self._stamps[s])
                    if abs(t - stamp_ns) <= self._slop_ns]
            if not near:
                return None
            candidates.append(near)
        best, best_key = None, None
        # Queues are bounded by queue_size, and within slop of one stamp a camera stream has
        # one or two messages, so the product stays tiny.
        for combo in itertools.product(*candidates):
            ts = [t for _, t in combo]
            spread = max(ts) - min(ts)
            if spread > self._slop_ns:
                continue
            key = (spread, min(ts))
            if best_key is None or key < best_key:
                best, best_key = combo, key
        if best is None:
            return None
        return {s: k for s, (k, _) in zip(self.streams, best, strict=True)}
