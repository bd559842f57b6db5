"""rosbag2 recording and replay with rosbags (MCAP, bag version 9, readable by Jazzy's
``ros2 bag``), no rosbag2_py needed.

- :class:`BagRecorder`: raw (serialized) rclpy subscriptions written into a bag as they arrive;
  given topics or every topic discovered on the graph.
- :class:`BagPlayer`: publishes a bag's messages with their original timing (optionally
  restamping header stamps onto the present, keeping their offsets).
- :func:`replay_into_node`: replay a bag's input topics into a running node while recording what
  it publishes.
- :func:`read_bag` (from :mod:`pls_planner.bagfile`, without ROS): every message of a bag, deserialized;
  :func:`read_bag_checked` also reads truncated or partly corrupt bags: the readable records,
  and a :class:`BagRecordError` naming the file and record for each one that is not.

CLI: ``pls bag record --out DIR [TOPIC ...]`` and ``pls bag replay BAG [--topics T ...] [--clock [HZ]]
[--loop N] [--record-out DIR]`` (or ``python -m pls_planner.ros.bags ...``).
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import threading
import time
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from pls_msgs_py.factory import GeneratedFactory

from ..bagfile import (BagFileError, BagRecordError, deserialize, open_writer, raw_messages, read_bag,
                       read_bag_checked, typestore)

__all__ = ["BagRecorder", "BagPlayer", "replay_into_node", "read_bag", "read_bag_checked", "raw_messages",
           "deserialize", "typestore", "open_writer", "BagFileError", "BagRecordError", "EXCLUDED_TOPICS"]

log = logging.getLogger(__name__)
EXCLUDED_TOPICS = ("/rosout", "/parameter_events")
_GEN = GeneratedFactory()


def _qos(reliable: bool, depth: int = 100) -> QoSProfile:
    return QoSProfile(reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST, depth=depth)


class BagRecorder:
    """Record ``topics`` (name -> type, e.g. ``{"/joint_states": "sensor_msgs/msg/JointState"}``)
    of ``node``'s graph into a new bag at ``path``; a type None: the topic's type on the graph,
    recorded from when it appears there (as ``ros2 bag record TOPIC`` waits for it); ``topics``
    None: every topic. The graph is looked at every ``discover_period_s`` while a topic is
    awaited (``exclude`` left out). Subscriptions are raw: the CDR bytes are stored unchanged,
    stamped with the node's clock at receipt. Call :meth:`close` when done."""

    def __init__(self, node: Node, path: str | Path, topics: Mapping[str, str | None] | None = None,
                 exclude: Sequence[str] = EXCLUDED_TOPICS, discover_period_s: float = 0.25, callback_group: Any = None):
        self.node = node
        self.path = Path(path)
        self.exclude = set(exclude)
        self.awaited: set[str] = set()  # named topics not on the graph yet
        self._writer = open_writer(self.path)
        self._lock = threading.Lock()
        self._conns: dict[str, Any] = {}
        self._subs: dict[str, Any] = {}
        self.counts: dict[str, int] = {}
        self._closed = False
        # reentrant: a burst on one topic does not wait for another topic's write
        self._group = callback_group if callback_group is not None else ReentrantCallbackGroup()
        self._timer = None
        self._all = topics is None
        if topics is not None:
            for name, msgtype in topics.items():
                if msgtype:
                    self.add(name, msgtype)
                else:
                    self.awaited.add(name)
        if self._all or self.awaited:
            self.discover()
            self._timer = node.create_timer(discover_period_s, self.discover, callback_group=callback_group)

    def add(self, topic: str, msgtype: str) -> None:
        """Subscribe to ``topic`` and record it (no-op when it is recorded already)."""
        with self._lock:
            if topic in self._subs or self._closed:
                return
            ts = typestore()
            if msgtype not in ts.types:
                log.warning("not recording %s: type %s unknown to the rosbags typestore", topic, msgtype)
                self._subs[topic] = None
                return
            self._conns[topic] = self._writer.add_connection(topic, msgtype, typestore=ts)
            self.counts[topic] = 0
        cls = _GEN.cls(msgtype)
        pubs = self.node.get_publishers_info_by_topic(topic)
        reliable = all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in pubs) if pubs else True
        sub = self.node.create_subscription(cls, topic, lambda data, t=topic: self._write(t, data), _qos(reliable, 1000),
                                            raw=True, callback_group=self._group)
        with self._lock:
            self._subs[topic] = sub

    def wait_for_publishers(self, timeout_s: float = 10.0, topics: Iterable[str] | None = None) -> bool:
        """Wait until each recorded (or given) topic's subscription has matched a publisher."""
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            with self._lock:
                subs = {t: s for t, s in self._subs.items() if s is not None and (topics is None or t in topics)}
            if subs and all(s.get_publisher_count() > 0 for s in subs.values()):
                return True
            time.sleep(0.02)
        return False

    def discover(self) -> None:
        """Subscribe to the topics on the graph that are to be recorded and are not yet."""
        if not self._all and not self.awaited:
            return
        for name, types in self.node.get_topic_names_and_types():
            if name in self._subs or not types:
                continue
            if self._all and name not in self.exclude or name in self.awaited:
                self.add(name, types[0])
                if name in self.awaited:
                    self.awaited.discard(name)
                    log.info("recording %s (%s) from now on", name, types[0])

    def _write(self, topic: str, data: bytes) -> None:
        t_ns = self.node.get_clock().now().nanoseconds
        with self._lock:
            if self._closed:
                return
            self._writer.write(self._conns[topic], t_ns, bytes(data))
            self.counts[topic] += 1

    def drain(self, quiet_s: float = 0.3, timeout_s: float = 10.0) -> None:
        """Wait until no message has arrived for ``quiet_s`` (what is queued gets written)."""
        t_end = time.monotonic() + timeout_s
        last = -1
        t_quiet = time.monotonic()
        while time.monotonic() < t_end:
            n = sum(self.counts.values())
            if n != last:
                last, t_quiet = n, time.monotonic()
            elif time.monotonic() - t_quiet >= quiet_s:
                return
            time.sleep(0.02)

    def close(self) -> Path:
        if self._timer is not None:
            self._timer.cancel()
            self.node.destroy_timer(self._timer)
        with self._lock:
            if self._closed:
                return self.path
            self._closed = True
            subs = [s for s in self._subs.values() if s is not None]
            self._writer.close()
        for s in subs:
            self.node.destroy_subscription(s)
        return self.path


def _restamp(msg: Any, offset_ns: int) -> bool:
    """Shift a non-zero header stamp by ``offset_ns``; True when changed."""
    hdr = getattr(msg, "header", None)
    if hdr is None:
        return False
    st = hdr.stamp
    ns = int(st.sec) * 1_000_000_000 + int(st.nanosec)
    if ns == 0:
        return False
    ns += offset_ns
    st.sec, st.nanosec = ns // 1_000_000_000, ns % 1_000_000_000
    return True


class BagPlayer:
    """Publish the messages of the bag at ``path`` on ``node`` with their original timing (bag
    receipt times; ``rate`` speeds it up). ``topics``: only these (default: all); ``remap``: topic
    renames; ``restamp``: header stamps are moved by the same offset as the timing (bag start ->
    playback start), so they lie on the present clock (default: unless ``clock_hz``).
    ``clock_hz`` > 0: publish ``/clock`` (rosgraph_msgs/Clock) at that rate with the bag's time
    at the playback position, and before each message its bag time, as ``ros2 bag play --clock``
    does: nodes with ``use_sim_time`` then run on the bag's time. ``loops``: play it this many
    times in a row (each time from its start: the bag's clock goes back)."""

    def __init__(self, node: Node, path: str | Path, topics: Iterable[str] | None = None,
                 remap: Mapping[str, str] | None = None, rate: float = 1.0, restamp: bool | None = None,
                 clock_hz: float = 0.0, loops: int = 1):
        if rate <= 0:
            raise ValueError(f"rate must be > 0, got {rate}")
        if clock_hz < 0 or loops < 1:
            raise ValueError(f"clock_hz must be >= 0 and loops >= 1, got {clock_hz}, {loops}")
        self.node = node
        self.path = Path(path)
        self.rate = rate
        self.clock_hz = float(clock_hz)
        self.loops = int(loops)
        self.restamp = (clock_hz <= 0) if restamp is None else restamp
        self.remap = dict(remap or {})
        ts = typestore()
        self.errors: list[BagRecordError] = []  # records left out: unreadable (logged)
        self.messages: list[tuple[int, str, str, bytes]] = []
        for t_ns, topic, msgtype, raw in raw_messages(self.path, topics, self.errors):
            try:
                deserialize(raw, msgtype)  # played messages are restamped: each must decode
            except Exception as exc:  # noqa: BLE001
                self.errors.append(BagRecordError(str(self.path), f"message at time {t_ns} ns", topic,
                                                  f"{type(exc).__name__}: {exc}"))
                continue
            self.messages.append((t_ns, topic, msgtype, raw))
        for e in self.errors:
            log.error("bag record left out: %s", e)
        self._pubs: dict[str, Any] = {}
        for _t, topic, msgtype, _raw in self.messages:
            if topic not in self._pubs:
                self._pubs[topic] = node.create_publisher(_GEN.cls(msgtype), self.remap.get(topic, topic), _qos(True, 1000))
        self._clock_pub = None
        if self.clock_hz > 0:
            from rosgraph_msgs.msg import Clock

            self._clock_cls = Clock
            self._clock_pub = node.create_publisher(Clock, "/clock", _qos(True, 10))
        self.clock_published = 0
        self._clock_ns = 0
        self.loops_played = 0
        self._ts = ts
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.published = 0
        self.counts: dict[str, int] = {}  # published per topic
        self.start_ns = 0  # node clock at the first message
        self.offset_ns = 0  # playback clock - bag clock

    @property
    def topics(self) -> list[str]:
        return list(self._pubs)

    @property
    def duration_s(self) -> float:
        return (self.messages[-1][0] - self.messages[0][0]) * 1e-9 / self.rate if self.messages else 0.0

    def wait_for_subscribers(self, timeout_s: float = 10.0, topics: Iterable[str] | None = None) -> bool:
        """Wait until each (given) topic has a subscriber, so the first messages are not lost."""
        names = list(topics) if topics is not None else list(self._pubs)
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            if all(self._pubs[t].get_subscription_count() > 0 for t in names if t in self._pubs):
                return True
            time.sleep(0.02)
        return False

    def _publish_clock(self, bag_ns: int) -> None:
        bag_ns = max(bag_ns, self._clock_ns)  # never back within one pass (a message sent late)
        self._clock_ns = bag_ns
        msg = self._clock_cls()
        msg.clock.sec, msg.clock.nanosec = bag_ns // 1_000_000_000, bag_ns % 1_000_000_000
        self._clock_pub.publish(msg)
        self.clock_published += 1

    def play(self, delay_s: float = 0.0) -> None:
        """Play in the calling thread (``loops`` times) until done or :meth:`stop`."""
        for k in range(self.loops):
            if self._stop.is_set() or not self._play_once(delay_s if k == 0 else 0.0):
                return
            self.loops_played += 1

    def _play_once(self, delay_s: float) -> bool:
        if not self.messages:
            return True
        clock = self.node.get_clock()
        bag0 = self.messages[0][0]
        # the clock first: a message's restamped time is then never later than its publication
        self.start_ns = clock.now().nanoseconds + int(delay_s * 1e9)
        wall0 = time.monotonic() + delay_s
        self.offset_ns = self.start_ns - bag0
        tick_s = 1.0 / self.clock_hz if self.clock_hz > 0 else math.inf
        next_tick = wall0
        self._clock_ns = 0
        for t_ns, topic, msgtype, raw in self.messages:
            due = wall0 + (t_ns - bag0) * 1e-9 / self.rate
            while not self._stop.is_set():
                now = time.monotonic()
                if self._clock_pub is not None and now >= next_tick:
                    # the bag's time now, at most the next message's (reached when it is sent)
                    self._publish_clock(min(t_ns, bag0 + int(max(0.0, now - wall0) * self.rate * 1e9)))
                    next_tick += tick_s * max(1, math.ceil((now - next_tick) / tick_s))
                left = due - now
                if left <= 0:
                    break
                time.sleep(max(0.0, min(left, 0.05, next_tick - now)))
            if self._stop.is_set():
                return False
            if self._clock_pub is not None:
                self._publish_clock(t_ns)  # the clock reaches the message's time before it is published
            data = raw
            if self.restamp:
                msg = deserialize(raw, msgtype)
                # stamps follow the playback clock (rate 1: the same offset as the timing)
                now_ns = clock.now().nanoseconds
                if _restamp(msg, now_ns - t_ns if self.rate != 1.0 else self.offset_ns):
                    data = bytes(self._ts.serialize_cdr(msg, msgtype))
            self._pubs[topic].publish(data)
            self.published += 1
            self.counts[topic] = self.counts.get(topic, 0) + 1
        return True

    def start(self, delay_s: float = 0.0) -> None:
        self._thread = threading.Thread(target=self.play, args=(delay_s,), daemon=True, name="bag-player")
        self._thread.start()

    def join(self, timeout_s: float | None = None) -> bool:
        if self._thread is not None:
            self._thread.join(timeout_s)
            return not self._thread.is_alive()
        return True

    def stop(self) -> None:
        self._stop.set()
        self.join(2.0)


def replay_into_node(node: Node, bag_in: str | Path, bag_out: str | Path, input_topics: Iterable[str] | None,
                     record_topics: Mapping[str, str] | None = None, *, rate: float = 1.0, tail_s: float = 1.0,
                     wait_s: float = 10.0, until=None) -> tuple[BagPlayer, BagRecorder]:
    """Replay ``input_topics`` of ``bag_in`` from ``node`` (spun by the caller's executor) into
    whatever subscribes (the planner node), recording ``record_topics`` (None: every topic) into
    ``bag_out``. Waits up to ``wait_s`` for the player's subscribers and the recorder's
    publishers, plays with the original timing, waits until what was played is recorded, then up
    to ``tail_s`` more (ending early once ``until()`` is true), and closes the bag. Returns the
    player and the closed recorder."""
    player = BagPlayer(node, bag_in, input_topics, rate=rate)
    recorder = BagRecorder(node, bag_out, record_topics)
    try:
        if not player.wait_for_subscribers(wait_s):
            log.warning("replay: not every input topic has a subscriber")
        if record_topics is not None and not recorder.wait_for_publishers(wait_s):
            log.warning("replay: not every recorded topic has a publisher")
        player.play()
        t_drain = time.monotonic() + 5.0  # until what was played has been recorded
        while time.monotonic() < t_drain and any(recorder.counts.get(t, n) < n for t, n in player.counts.items()):
            time.sleep(0.02)
        t_end = time.monotonic() + tail_s
        while time.monotonic() < t_end and not (until is not None and until()):
            time.sleep(0.05)
        recorder.drain(quiet_s=0.1, timeout_s=2.0)
    finally:
        recorder.close()
    return player, recorder


def main(argv: list[str] | None = None, prog: str = "python -m pls_planner.ros.bags") -> int:
    """``record``: until SIGINT/SIGTERM, then what is still queued is written (until no message
    arrives for 0.3 s) before the bag is closed; named topics not on the graph yet are recorded
    from when they appear. ``replay``: play, optionally recording meanwhile."""
    from rclpy.utilities import remove_ros_args

    from ..bag_args import add_bag_arguments

    argv_full = sys.argv if argv is None else ["bags", *argv]
    ap = argparse.ArgumentParser(prog=prog)
    add_bag_arguments(ap)
    return run_bag_command(ap.parse_args(remove_ros_args(argv_full)[1:]), argv_full)


def run_bag_command(args: argparse.Namespace, rcl_args: list[str] | None = None) -> int:
    """Run a parsed ``record`` or ``replay`` command (see :func:`main`)."""
    import signal

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    argv_full = rcl_args if rcl_args is not None else ["bags"]
    logging.basicConfig(level=logging.INFO, format="[bags] %(message)s", stream=sys.stderr)
    stop = threading.Event()
    rclpy.init(args=argv_full, signal_handler_options=SignalHandlerOptions.NO)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_a: stop.set())
    node = rclpy.create_node("pls_bags")
    ex = SingleThreadedExecutor()  # the cheapest per message: recording is raw callbacks only
    ex.add_node(node)
    th = threading.Thread(target=ex.spin, daemon=True)
    th.start()
    rec = None
    try:
        if args.cmd == "record":
            topics = None
            if args.topics:
                graph = dict(node.get_topic_names_and_types())
                topics = {t: graph[t][0] if graph.get(t) else None for t in args.topics}
            rec = BagRecorder(node, args.out, topics)
            log.info("recording into %s", args.out + (f"; waiting for {sorted(rec.awaited)}" if rec.awaited else ""))
            while not stop.wait(0.2):
                pass
        else:
            if args.record_out:
                rec = BagRecorder(node, args.record_out, None)
            player = BagPlayer(node, args.bag, args.topics, rate=args.rate, clock_hz=args.clock, loops=args.loop)
            log.info("playing %d messages over %.1f s on %s%s", len(player.messages), player.duration_s, player.topics,
                     f" x{args.loop}" if args.loop > 1 else "")
            player.wait_for_subscribers(5.0)
            player.start()
            while not stop.wait(0.1) and not player.join(0.0):
                pass
            player.stop()
    finally:
        if rec is not None:
            rec.drain()
            log.info("wrote %s: %s", rec.close(), rec.counts)
        ex.shutdown(timeout_sec=2.0)
        th.join(2.0)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
