"""`player`: plays a rosbag2 bag (metadata.yaml + .mcap) back - what `ros2 bag play` does, without rosbag2.

Parameters
    bag                  bag directory (or a single .mcap file)
    rate                 playback speed factor (1.0 = recorded speed, 2.0 = twice as fast)
    topics               string array; empty = every topic in the bag
    clock                publish /clock (rosgraph_msgs/Clock) with the recorded log times
    loop                 start over at the end (otherwise the node exits when done)
    start_paused         start paused; services ~/pause (std_srvs/SetBool: true pauses, false
                         resumes), ~/resume (std_srvs/Trigger), ~/toggle_pause (std_srvs/Trigger)
    delay                seconds to wait after creating the publishers, before playing
    wait_for_subscribers wait (up to 10 s) until every played topic has at least this many matched
                         subscriptions before playing (0 = do not wait)

Messages are republished as the recorded CDR bytes, in log-time order, with the recorded spacing
divided by rate.  Publisher QoS follows the recorded offered profiles (reliability, durability).
"""
from __future__ import annotations

import signal
import sys
import threading
import time
from typing import Dict, List

from jam_training.bag import BagError, bag_info, iter_messages

CLOCK_TOPIC = "/clock"
CLOCK_PERIOD_S = 0.025  # /clock at >= 40 Hz during gaps between messages (rosbag2's default rate)
PUBLISHER_DEPTH = 100
WAIT_FOR_SUBSCRIBERS_TIMEOUT_S = 10.0
SETTLE_S = 0.1


def _message_class(type_name: str):
    from jam_training.recorder_node import _message_class as resolve
    return resolve(type_name)


class _State:
    """Play/pause state shared by the playback thread and the service callbacks."""

    def __init__(self, paused: bool):
        self.cv = threading.Condition()
        self.stop = threading.Event()
        self.paused = paused
        self.pause_started = time.monotonic()
        self.paused_total = 0.0

    def set_paused(self, paused: bool) -> bool:
        with self.cv:
            changed = paused != self.paused
            if changed:
                now = time.monotonic()
                if paused:
                    self.pause_started = now
                else:
                    self.paused_total += now - self.pause_started
                self.paused = paused
            self.cv.notify_all()
            return changed

    def restart(self) -> None:
        with self.cv:
            self.paused_total = 0.0
            if self.paused:
                self.pause_started = time.monotonic()


def _make_node(state: _State):
    from rcl_interfaces.msg import ParameterDescriptor
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from std_srvs.srv import SetBool, Trigger

    dyn = ParameterDescriptor(dynamic_typing=True)

    def qos_for(profiles) -> "QoSProfile":
        rel, dur = "reliable", "volatile"
        if profiles:
            rel = str(profiles[0].get("reliability", "reliable"))
            dur = str(profiles[0].get("durability", "volatile"))
        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=PUBLISHER_DEPTH,
            reliability=ReliabilityPolicy.BEST_EFFORT if rel == "best_effort" else ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if dur == "transient_local" else DurabilityPolicy.VOLATILE)

    def as_bool(v) -> bool:
        if isinstance(v, str):
            return v.strip().lower() in ("1", "true", "yes", "on")
        return bool(v)

    class PlayerNode(Node):
        def __init__(self):
            super().__init__("player")
            for name, default in (("bag", ""), ("rate", 1.0), ("topics", None), ("clock", False),
                                  ("loop", False), ("start_paused", False), ("delay", 0.0),
                                  ("wait_for_subscribers", 0)):
                self.declare_parameter(name, default, dyn)
            p = lambda n: self.get_parameter(n).value  # noqa: E731
            self.bag = str(p("bag") or "")
            if not self.bag:
                raise ValueError("parameter 'bag' is required (-p bag:=path/to/bag)")
            self.rate = float(p("rate"))
            if not self.rate > 0:
                raise ValueError(f"rate must be > 0, got {self.rate}")
            topics = p("topics")
            if isinstance(topics, str):
                topics = [t for t in topics.replace(",", " ").split() if t]
            selected = [t if t.startswith("/") else "/" + t for t in topics] if topics else None
            self.clock = as_bool(p("clock"))
            self.loop = as_bool(p("loop"))
            self.delay = float(p("delay") or 0.0)
            self.wait_for_subscribers = int(p("wait_for_subscribers") or 0)
            state.set_paused(as_bool(p("start_paused")))

            info = bag_info(self.bag)
            bag_topics = info["topics"]
            if selected is not None:
                for t in selected:
                    if t not in bag_topics:
                        self.get_logger().warning(f"topic {t} is not in the bag")
                names = [t for t in selected if t in bag_topics]
            else:
                names = list(bag_topics)
            if self.clock and CLOCK_TOPIC in names:
                self.get_logger().warning("clock:=true - the recorded /clock is not republished")
                names.remove(CLOCK_TOPIC)
            self.topics: List[str] = names
            self.publishers_: Dict[str, object] = {}
            self.matched: Dict[str, int] = {}
            self._graph_only: set = set()
            for t in names:
                type_name = bag_topics[t]["type"]
                try:
                    cls = _message_class(type_name)
                except (ImportError, AttributeError, ValueError) as err:
                    self.get_logger().warning(f"{t}: message type {type_name!r} not installed ({err}); skipped")
                    continue
                self.publishers_[t] = self._publisher(cls, t, qos_for(bag_topics[t]["offered_qos_profiles"]))
            self.topics = [t for t in names if t in self.publishers_]
            self.clock_pub = None
            if self.clock:
                from rosgraph_msgs.msg import Clock
                self._clock_cls = Clock
                self.clock_pub = self.create_publisher(Clock, CLOCK_TOPIC, QoSProfile(depth=10))
            self.create_service(SetBool, "~/pause", self._on_pause)
            self.create_service(Trigger, "~/resume", self._on_resume)
            self.create_service(Trigger, "~/toggle_pause", self._on_toggle)
            self.info = info

        def _publisher(self, cls, topic, qos):
            from rclpy.event_handler import PublisherEventCallbacks

            def on_matched(status, _t=topic):
                self.matched[_t] = int(status.current_count)
            try:
                return self.create_publisher(cls, topic, qos,
                                             event_callbacks=PublisherEventCallbacks(matched=on_matched))
            except Exception:  # rmw without matched events: fall back to the graph
                self._graph_only.add(topic)
                return self.create_publisher(cls, topic, qos)

        def subscriber_count(self, topic: str) -> int:
            if topic in self._graph_only:
                return self.publishers_[topic].get_subscription_count()
            return self.matched.get(topic, 0)

        def publish_clock(self, t_ns: int) -> None:
            msg = self._clock_cls()
            msg.clock.sec = int(t_ns // 1_000_000_000)
            msg.clock.nanosec = int(t_ns % 1_000_000_000)
            self.clock_pub.publish(msg)

        # -- services (executor thread) ----------------------------------------------------------
        def _on_pause(self, req, resp):
            state.set_paused(bool(req.data))
            resp.success = True
            resp.message = "paused" if req.data else "playing"
            self.get_logger().info(resp.message)
            return resp

        def _on_resume(self, req, resp):
            state.set_paused(False)
            resp.success = True
            resp.message = "playing"
            self.get_logger().info(resp.message)
            return resp

        def _on_toggle(self, req, resp):
            with state.cv:
                paused = not state.paused
            state.set_paused(paused)
            resp.success = True
            resp.message = "paused" if paused else "playing"
            self.get_logger().info(resp.message)
            return resp

    return PlayerNode


def _wait_until(state: _State, node, target_wall: float, next_log_time: int, t0: int, wall0: float) -> bool:
    """Sleep until target_wall (+ the time spent paused).  Publishes /clock during long gaps.
    False when playback is being stopped."""
    last_clock = time.monotonic()
    while True:
        if state.stop.is_set():
            return False
        with state.cv:
            paused = state.paused
            due = target_wall + state.paused_total
            now = time.monotonic()
            if paused:
                state.cv.wait(0.05)
                continue
            remaining = due - now
            if remaining <= 0:
                return True
            step = min(remaining, 0.05)
            if node.clock_pub is not None:
                step = min(step, max(0.0, last_clock + CLOCK_PERIOD_S - now))
            if step > 0:
                state.cv.wait(step)
        if node.clock_pub is not None and time.monotonic() - last_clock >= CLOCK_PERIOD_S:
            with state.cv:
                played_s = (time.monotonic() - wall0 - state.paused_total) * node.rate
            t = min(next_log_time, t0 + int(played_s * 1e9))
            if t >= t0:
                node.publish_clock(t)
            last_clock = time.monotonic()


def play(node, state: _State) -> int:
    """Playback loop (main thread).  Returns the number of messages published."""
    log = node.get_logger()
    if node.delay > 0 and state.stop.wait(node.delay):
        return 0
    if node.wait_for_subscribers > 0 and node.topics:
        deadline = time.monotonic() + WAIT_FOR_SUBSCRIBERS_TIMEOUT_S
        while not all(node.subscriber_count(t) >= node.wait_for_subscribers for t in node.topics):
            if time.monotonic() > deadline:
                log.warning(f"timed out waiting for {node.wait_for_subscribers} subscriber(s) on every topic; playing")
                break
            if state.stop.wait(0.02):
                return 0
        else:
            state.stop.wait(SETTLE_S)
    published = 0
    passes = 0
    while not state.stop.is_set():
        passes += 1
        it = iter_messages(node.bag, topics=node.topics)
        if passes == 1 and it.truncated:
            log.warning(f"bag is not finalized: {it.dropped_bytes} bytes of an incomplete last record skipped")
        state.restart()
        wall0 = time.monotonic()
        t0 = None
        n = 0
        last_clock_t = None
        for topic, _type, t, data in it:
            if t0 is None:
                t0 = t
            target = wall0 + (t - t0) / 1e9 / node.rate
            if not _wait_until(state, node, target, t, t0, wall0):
                break
            if node.clock_pub is not None and t != last_clock_t:
                node.publish_clock(t)
                last_clock_t = t
            node.publishers_[topic].publish(data)
            n += 1
        it.close()
        published += n
        if not node.loop or n == 0:
            break
    return published


def main(args=None) -> int:
    import rclpy
    from rclpy.duration import Duration
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(args=args if args is not None else sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    state = _State(paused=False)

    def on_signal(signum, frame):
        state.stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    node = None
    executor = None
    spinner = None
    code = 0
    try:
        try:
            node = _make_node(state)()
        except (BagError, ValueError) as err:
            print(f"player: error: {err}", file=sys.stderr)
            return 1
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        spinner = threading.Thread(target=executor.spin, name="player-spin", daemon=True)
        spinner.start()
        log = node.get_logger()
        log.info(f"playing {node.bag} ({len(node.topics)} topic(s), rate {node.rate:g}"
                 f"{', paused' if state.paused else ''}{', loop' if node.loop else ''}"
                 f"{', /clock' if node.clock else ''})")
        n = play(node, state)
        for pub in node.publishers_.values():  # let reliable subscribers receive the tail
            try:
                pub.wait_for_all_acked(Duration(seconds=1))
            except Exception:
                pass
        log.info(f"done: {n} message(s) published")
    except BagError as err:
        print(f"player: error: {err}", file=sys.stderr)
        code = 1
    finally:
        state.stop.set()
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        if spinner is not None:
            spinner.join(timeout=2.0)
    return code


if __name__ == "__main__":
    sys.exit(main())
