"""The approximate-time synchroniser alone (no ROS): pairs within slop, emits in order whatever
the arrival order, retires stale messages, stays bounded, and accounts for every message it
was given, checked over many seeded random RealSense-like streams."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from ptpnet_core.errors import ConfigError
from ptpnet_ros.sync import ApproximateTimeSync, Dropped, SyncConfig

MS = 1_000_000
PERIOD = 33 * MS


def feed(sync: ApproximateTimeSync, arrivals):
    """Offer ``(stream, stamp)`` arrivals; return emitted groups (stream -> stamp) and drops."""
    groups, dropped = [], []
    for stream, stamp in arrivals:
        result = sync.add(stream, stamp, (stream, stamp))
        dropped += result.dropped
        if result.group is not None:
            assert result.group == {s: (s, t) for s, t in result.stamp_ns.items()}
            groups.append(result.stamp_ns)
    return groups, dropped


def test_in_order_pairs_within_slop():
    sync = ApproximateTimeSync(("color", "depth"), SyncConfig(slop_s=0.010))
    arrivals = []
    for k in range(20):
        t = 1_000 * PERIOD + k * PERIOD
        arrivals += [("color", t), ("depth", t + (k % 5) * 2 * MS)]  # 0..8 ms apart
    groups, dropped = feed(sync, arrivals)
    assert dropped == []
    assert [g["color"] for g in groups] == [s for n, s in arrivals if n == "color"]
    assert all(abs(g["depth"] - g["color"]) <= 10 * MS for g in groups)
    assert sync.pending() == {"color": 0, "depth": 0}
    assert sync.stats.groups == 20 and sync.stats.received == 40


def test_beyond_slop_never_pairs_and_is_reported():
    sync = ApproximateTimeSync(("color", "depth"), SyncConfig(slop_s=0.005, queue_size=3))
    groups, dropped = feed(sync, [("color", 100 * MS), ("depth", 106 * MS),
                                  ("color", 140 * MS), ("depth", 141 * MS)])
    assert groups == [{"color": 140 * MS, "depth": 141 * MS}]
    # Both stale ones go when the newer pair is emitted, each saying what it lacked.
    assert sorted((d.stream, d.stamp_ns, d.reason, d.missing) for d in dropped) == [
        ("color", 100 * MS, "unpaired", ("depth",)), ("depth", 106 * MS, "unpaired", ("color",))]
    # Dropped by the first group ever emitted: the streams started apart (a node that comes
    # up mid-frameset), said so and reported at info, not as a fault.
    text = next(d.describe() for d in dropped if d.stream == "color")
    assert text == ("dropped color stamped 0.100000000 (unpaired): no depth message within "
                    "slop (before the first complete group: the streams started apart)")
    assert all(d.at_start and d.level == "info" for d in dropped)
    # Later, the same is a warning.
    groups, dropped = feed(sync, [("color", 200 * MS), ("depth", 206 * MS),
                                  ("color", 240 * MS), ("depth", 241 * MS)])
    assert groups == [{"color": 240 * MS, "depth": 241 * MS}]
    text = next(d.describe() for d in dropped if d.stream == "color")
    assert text == ("dropped color stamped 0.200000000 (unpaired): no depth message within "
                    "slop")
    assert not any(d.at_start for d in dropped) and all(d.level == "warning" for d in dropped)


def test_reordered_arrivals_pair_the_same():
    rng = np.random.default_rng(3)
    slop = SyncConfig(slop_s=0.012, queue_size=10)
    for _ in range(30):
        base = int(rng.integers(0, 10**12))
        sets = [(base + k * PERIOD, base + k * PERIOD + int(rng.integers(-6, 7)) * MS)
                for k in range(6)]
        arrivals = [a for c, d in sets for a in (("color", c), ("depth", d))]
        # Swap neighbours within one frameset (depth before colour), never across sets.
        shuffled = []
        for pair in zip(arrivals[0::2], arrivals[1::2], strict=True):
            shuffled += list(pair)[:: 1 if rng.random() < 0.5 else -1]
        groups, dropped = feed(ApproximateTimeSync(("color", "depth"), slop), shuffled)
        assert dropped == []
        assert [(g["color"], g["depth"]) for g in groups] == sets


def test_late_message_is_dropped_not_emitted_out_of_order():
    sync = ApproximateTimeSync(("color", "depth"), SyncConfig(slop_s=0.010))
    groups, _ = feed(sync, [("color", 200 * MS), ("depth", 201 * MS)])
    assert len(groups) == 1
    result = sync.add("depth", 150 * MS, "old")
    assert result.group is None
    assert result.dropped == (Dropped("depth", 150 * MS, "late"),)
    assert "arrived after a newer group had been emitted" in result.dropped[0].describe()
    # Nothing of it stays behind to pair with a later colour image.
    assert sync.pending() == {"color": 0, "depth": 0}


def test_stamps_that_jump_back_in_time_start_the_pairing_over():
    # A bag played in a loop, a camera restarted: 100 s back. Before, every later message was
    # late for ever; now the synchroniser starts over and says how far the stamps jumped.
    sync = ApproximateTimeSync(("color", "depth"), SyncConfig(slop_s=0.010, jump_back_s=1.0))
    start = 1_000 * PERIOD
    groups, _ = feed(sync, [("color", start), ("depth", start), ("color", start + PERIOD)])
    assert len(groups) == 1 and sync.pending() == {"color": 1, "depth": 0}
    back = start - 100_000 * MS
    result = sync.add("color", back, ("color", back))
    assert result.jumped_back_ns == 100_000 * MS and result.discarded == 1
    assert "jumped back in time by 100.000 s" in result.describe_jump()
    assert result.dropped == () and sync.stats.resets == 1
    later, dropped = feed(sync, [("depth", back), ("color", back + PERIOD),
                                 ("depth", back + PERIOD)])
    assert later == [{"color": back, "depth": back},
                     {"color": back + PERIOD, "depth": back + PERIOD}]
    assert dropped == []
    # Within jump_back_s it is a late message as before, not a restart.
    result = sync.add("depth", back, "again")
    assert result.jumped_back_ns == 0 and result.dropped == (Dropped("depth", back, "late"),)
    assert result.describe_jump() == ""


def test_dead_stream_keeps_memory_bounded_and_names_the_missing_stream():
    sync = ApproximateTimeSync(("color", "depth", "camera_info"),
                               SyncConfig(slop_s=0.010, queue_size=4))
    all_dropped = []
    for k in range(50):
        t = k * PERIOD
        for stream in ("color", "camera_info"):
            result = sync.add(stream, t, k)
            assert result.group is None
            all_dropped += result.dropped
        assert max(sync.pending().values()) <= 4
    assert len(all_dropped) == 2 * (50 - 4)
    assert {d.reason for d in all_dropped} == {"overflow"}
    # Colour goes first, while its camera info is still queued: only depth is missing.
    assert {d.missing for d in all_dropped if d.stream == "color"} == {("depth",)}
    assert all("depth" in d.missing for d in all_dropped)
    assert all_dropped[0].describe() == ("dropped color stamped 0.000000000 (overflow): no "
                                         "depth message within slop before its queue filled")
    # Once depth returns, the next frameset pairs at once.
    t = 50 * PERIOD
    for stream in ("color", "camera_info"):
        sync.add(stream, t, 50)
    result = sync.add("depth", t + MS, 50)
    assert result.stamp_ns == {"color": t, "depth": t + MS, "camera_info": t}


def test_duplicate_stamp_replaces_the_queued_message():
    sync = ApproximateTimeSync(("color", "depth"), SyncConfig(slop_s=0.0))
    assert sync.add("color", 5, "first").dropped == ()
    result = sync.add("color", 5, "second")
    assert result.dropped == (Dropped("color", 5, "duplicate"),)
    result = sync.add("depth", 5, "d")
    assert result.group == {"color": "second", "depth": "d"}


def test_three_streams_choose_the_tightest_group():
    sync = ApproximateTimeSync(("color", "depth", "camera_info"), SyncConfig(slop_s=0.010))
    # Two depth candidates within slop of the colour image: the one that keeps the whole
    # group tightest wins, and the other, older, one is retired.
    feed(sync, [("color", 100 * MS), ("depth", 91 * MS), ("depth", 104 * MS)])
    result = sync.add("camera_info", 106 * MS, "info")
    assert result.stamp_ns == {"color": 100 * MS, "depth": 104 * MS, "camera_info": 106 * MS}
    assert [(d.stream, d.stamp_ns, d.reason, d.missing) for d in result.dropped] == [
        ("depth", 91 * MS, "unpaired", ("camera_info",))]
    assert "no camera_info message within slop" in result.dropped[0].describe()

    # With every partner within slop of both depth candidates, the looser one is told that a
    # tighter group won.
    sync = ApproximateTimeSync(("color", "depth", "camera_info"), SyncConfig(slop_s=0.010))
    feed(sync, [("color", 100 * MS), ("depth", 91 * MS), ("depth", 104 * MS)])
    result = sync.add("camera_info", 100 * MS, "info")
    assert result.stamp_ns == {"color": 100 * MS, "depth": 104 * MS, "camera_info": 100 * MS}
    assert result.dropped[0].describe() == (
        "dropped depth stamped 0.091000000 (unpaired): a newer group with a smaller stamp "
        "spread was emitted first")


def reference_ok(group: dict[str, int], slop_ns: int) -> bool:
    return max(group.values()) - min(group.values()) <= slop_ns


@pytest.mark.parametrize("streams", [("color", "depth"), ("color", "depth", "camera_info")])
def test_random_streams_invariants(streams):
    """Jitter, lost messages, bursts of reordering: every group is within slop, stamps of each
    stream come out strictly increasing, queues stay bounded, and every message offered is
    emitted, dropped or still pending, exactly once; a frameset whose messages all arrive
    in order before the next frameset starts is always emitted."""
    rng = np.random.default_rng(len(streams))
    for case in range(60):
        slop_ms = int(rng.integers(0, 13))  # < half the 30-36 ms period
        queue = int(rng.integers(1, 8))
        sync = ApproximateTimeSync(streams, SyncConfig(slop_s=slop_ms / 1e3, queue_size=queue))
        offered, arrivals, complete = set(), [], []
        t = int(rng.integers(0, 10**12))
        for _ in range(int(rng.integers(5, 40))):
            t += PERIOD + int(rng.integers(-3, 4)) * MS
            frameset = []
            for s in streams:
                if rng.random() < 0.1:
                    continue  # this message was lost
                jitter = int(rng.integers(-slop_ms, slop_ms + 1)) * MS // 2
                if (s, t + jitter) not in offered:
                    frameset.append((s, t + jitter))
                    offered.add((s, t + jitter))
            if rng.random() < 0.3:
                rng.shuffle(frameset)
            if len(frameset) == len(streams):
                complete.append(frameset)
            arrivals += frameset
        if rng.random() < 0.2:
            # A burst of reordering across framesets.
            i = int(rng.integers(0, max(1, len(arrivals) - 4)))
            window = arrivals[i:i + 4]
            rng.shuffle(window)
            arrivals[i:i + 4] = window
            complete = []  # the in-order guarantee no longer applies
        groups, dropped = feed(sync, arrivals)
        assert all(reference_ok(g, slop_ms * MS) for g in groups), case
        for s in streams:
            stamps = [g[s] for g in groups]
            assert stamps == sorted(set(stamps)), case
        assert max(sync.pending().values()) <= queue
        emitted = {(s, g[s]) for g in groups for s in streams}
        gone = [(d.stream, d.stamp_ns) for d in dropped]
        pending = sum(sync.pending().values())
        assert len(emitted) + len(gone) + pending == len(offered), case
        assert not emitted & set(gone)
        emitted_colour = {g[streams[0]] for g in groups}
        if queue >= len(streams):
            for frameset in complete:
                colour = dict(frameset)[streams[0]]
                tight = max(t for _, t in frameset) - min(t for _, t in frameset)
                if tight <= slop_ms * MS:
                    assert colour in emitted_colour, (case, frameset)


def test_brute_force_reference_on_small_cases():
    """Two streams, every arrival order of a small set: each emitted group is a pair that a
    brute-force search over all pairs would accept (within slop), and no two groups share a
    message."""
    slop = 5 * MS
    stamps = {"color": [0, 33 * MS, 66 * MS], "depth": [2 * MS, 30 * MS, 80 * MS]}
    everything = [(s, t) for s, ts in stamps.items() for t in ts]
    valid_pairs = {(c, d) for c in stamps["color"] for d in stamps["depth"] if abs(c - d) <= slop}
    for order in itertools.permutations(everything):
        groups, _ = feed(ApproximateTimeSync(("color", "depth"), SyncConfig(slop_s=0.005)),
                         order)
        pairs = [(g["color"], g["depth"]) for g in groups]
        assert set(pairs) <= valid_pairs
        assert len({c for c, _ in pairs}) == len(pairs) == len({d for _, d in pairs})
        # In stamp order, the pairable sets are all emitted.
        if list(order) == sorted(order, key=lambda a: a[1]):
            assert pairs == sorted(valid_pairs)


@pytest.mark.parametrize(("make", "pattern"), [
    (lambda: SyncConfig(slop_s=-0.1), r"sync.slop_s must be a number of seconds in \[0, 1\], "
                                      r"got -0.1"),
    (lambda: SyncConfig(slop_s=True), r"sync.slop_s must be .*got True"),
    (lambda: SyncConfig(queue_size=0), r"sync.queue_size must be an integer in \[1, 1000\], "
                                       r"got 0"),
    (lambda: SyncConfig(jump_back_s=0.0), r"sync.jump_back_s must be .*got 0.0"),
    (lambda: ApproximateTimeSync(("color",)), r"two or more distinct streams, got \['color'\]"),
    (lambda: ApproximateTimeSync(("a", "a")), r"distinct streams, got \['a', 'a'\]"),
    (lambda: ApproximateTimeSync(("a", "b")).add("c", 0, None),
     r"unknown stream 'c'; this synchroniser pairs \['a', 'b'\]"),
])
def test_bad_settings_are_rejected_with_a_message(make, pattern):
    with pytest.raises(ConfigError, match=pattern):
        make()


def test_sync_module_does_not_import_rclpy():
    import subprocess
    import sys

    code = ("import sys, ptpnet_ros.sync; "
            "print(any(m.split('.')[0] == 'rclpy' for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip().splitlines()[-1] == "False"
