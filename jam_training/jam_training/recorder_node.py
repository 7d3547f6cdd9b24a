"""`recorder`: a generic rosbag2-compatible recorder node (what `ros2 bag record` does, without rosbag2).

Parameters
    output         bag directory (default ./bags/jam_<YYYY_MM_DD-HH_MM_SS>); must not exist yet
    topics         string array; empty = every topic discovered (like `ros2 bag record -a`),
                   except /rosout and /parameter_events
    max_bag_size   bytes per .mcap file before splitting (0 = never split)
    chunk_size     MCAP chunk size in bytes (a chunk is the unit that survives SIGKILL)
    flush_interval seconds; > 0 ends the chunk in progress at least that often (0 = off)

Topics are (re)discovered every 0.5 s, so topics that appear later are picked up.  Subscriptions
are raw (the CDR bytes are stored as received) with QoS adapted to the publishers' offers.
SIGINT / SIGTERM finalize the bag (summary, footer, metadata.yaml) and log the counts.
"""
from __future__ import annotations

import os
import signal
import sys
import threading
import time
from typing import Dict, List, Optional

from jam_training.bag import (DEFAULT_CHUNK_SIZE, BagError, BagWriter, default_qos_profile, normalize_type,
                              qos_profile_to_dict)

EXCLUDED_TOPICS = ("/rosout", "/parameter_events")
DISCOVERY_PERIOD_S = 0.5
RELIABLE_DEPTH = 10000  # a recorder briefly starved of CPU must not lose samples
DRAIN_QUIET_S = 0.3
DRAIN_MAX_S = 3.0  # publishers that never stop (not ours: jam up stops the simulator first)


def default_output() -> str:
    return os.path.join("bags", time.strftime("jam_%Y_%m_%d-%H_%M_%S"))


def _message_class(type_name: str):
    """Python message class for 'pkg/msg/Type' (rosidl_runtime_py if present, else importlib)."""
    full = normalize_type(type_name)
    try:
        from rosidl_runtime_py.utilities import get_message
        return get_message(full)
    except ImportError:
        pass
    import importlib
    pkg, sub, name = full.split("/")
    return getattr(importlib.import_module(f"{pkg}.{sub}"), name)


def _make_node():
    from rcl_interfaces.msg import ParameterDescriptor
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    dyn = ParameterDescriptor(dynamic_typing=True)

    class RecorderNode(Node):
        def __init__(self):
            super().__init__("recorder")
            for name, default in (("output", ""), ("topics", None), ("max_bag_size", 0),
                                  ("chunk_size", DEFAULT_CHUNK_SIZE), ("flush_interval", 0.0)):
                self.declare_parameter(name, default, dyn)
            p = lambda n: self.get_parameter(n).value  # noqa: E731
            self.output = str(p("output") or "") or default_output()
            topics = p("topics")
            if isinstance(topics, str):
                topics = [t for t in topics.replace(",", " ").split() if t]
            # "name:pkg/msg/Type" entries are subscribed at once (reliable, volatile), before any
            # publisher exists, so that a system started after the recorder loses nothing
            self.typed: Dict[str, str] = {}
            names = []
            for t in topics or []:
                name, sep, type_name = str(t).partition(":")
                names.append(self._fq(name))
                if sep and type_name:
                    self.typed[self._fq(name)] = type_name
            self.wanted: Optional[List[str]] = names or None
            self.max_bag_size = int(p("max_bag_size") or 0)
            self.chunk_size = int(p("chunk_size") or DEFAULT_CHUNK_SIZE)
            self.flush_interval = float(p("flush_interval") or 0.0)
            self.writer = BagWriter(self.output, max_bag_size_bytes=self.max_bag_size or None,
                                    chunk_size=self.chunk_size)
            self._subs: Dict[str, object] = {}
            self._warned: set = set()
            mode = "all topics" if self.wanted is None else ", ".join(self.wanted)
            self.get_logger().info(f"recording {mode} to {os.path.abspath(self.output)}")
            for topic, type_name in self.typed.items():
                self._subscribe(topic, type_name, [])
            from std_srvs.srv import Trigger
            self.create_service(Trigger, "~/ready", self._on_ready)
            self._discover()
            self.create_timer(DISCOVERY_PERIOD_S, self._discover)
            if self.flush_interval > 0:
                self.create_timer(self.flush_interval, self._flush)

        def _fq(self, topic: str) -> str:
            return topic if topic.startswith("/") else "/" + topic

        def _warn_once(self, key: str, text: str) -> None:
            if key not in self._warned:
                self._warned.add(key)
                self.get_logger().warning(text)

        def _discover(self) -> None:
            if self.writer.closed:
                return
            for topic, types in self.get_topic_names_and_types():
                if topic in self._subs:
                    continue
                if self.wanted is None:
                    if topic in EXCLUDED_TOPICS:
                        continue
                elif topic not in self.wanted:
                    continue
                if len(types) != 1:
                    self._warn_once(topic, f"{topic} has several types {types}; not recorded")
                    continue
                pubs = self.get_publishers_info_by_topic(topic)
                if not pubs:
                    continue  # only subscribers so far: wait for a publisher to adapt QoS to it
                self._subscribe(topic, types[0], pubs)

        def _subscribe(self, topic: str, type_name: str, pubs) -> None:
            try:
                cls = _message_class(type_name)
            except (ImportError, AttributeError, ValueError) as err:
                self._warn_once(topic, f"{topic}: message type {type_name} is not installed ({err}); not recorded")
                return
            reliable = all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in pubs)
            # with no publisher known yet (typed topics): volatile, which matches either durability
            transient = bool(pubs) and all(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in pubs)
            qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=RELIABLE_DEPTH,
                             reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE)
            offered = [qos_profile_to_dict(p.qos_profile) for p in pubs] or [default_qos_profile()]
            hashes = {str(p.topic_type_hash) for p in pubs if getattr(p, "topic_type_hash", None) is not None}
            hashes = {h for h in hashes if h.startswith("RIHS01_")}
            try:
                self.writer.add_topic(topic, type_name, offered_qos_profiles=offered,
                                      type_description_hash=sorted(hashes)[0] if len(hashes) == 1 else None)
            except BagError as err:
                self.get_logger().warning(f"{err}; recording {topic} with an empty schema")
                self.writer.add_topic(topic, type_name, offered_qos_profiles=offered, definition="")
            writer = self.writer

            def on_message(data, _topic=topic):
                if not writer.closed:
                    writer.write(_topic, data, time.time_ns())

            self._subs[topic] = self.create_subscription(cls, topic, on_message, qos, raw=True)
            self.get_logger().info(
                f"subscribed to {topic} [{normalize_type(type_name)}] "
                f"({'reliable' if reliable else 'best_effort'}, {'transient_local' if transient else 'volatile'})")

        def _on_ready(self, request, response):
            """Trigger: success once every publisher the graph shows on a recorded topic is matched
            with our subscription - from then on nothing those publishers send is lost."""
            pending = [t for t, sub in self._subs.items() if sub.get_publisher_count() < self.count_publishers(t)]
            response.success = not pending
            response.message = "all matched" if not pending else "waiting for " + ", ".join(sorted(pending))
            return response

        def _flush(self) -> None:
            if not self.writer.closed:
                self.writer.flush()  # ends the chunk in progress (no-op when it is empty)

        def finish(self) -> None:
            if self.writer.closed:
                return
            for sub in list(self._subs.values()):
                self.destroy_subscription(sub)
            self._subs.clear()
            counts = self.writer.counts()
            self.writer.close()
            total = sum(counts.values())
            detail = ", ".join(f"{t}: {n}" for t, n in counts.items()) or "no topics"
            self.get_logger().info(
                f"bag finalized: {os.path.abspath(self.output)} - {total} messages in "
                f"{len(self.writer.file_paths)} file(s) ({detail})")

    return RecorderNode


def main(args=None) -> int:
    import rclpy
    from jam_contract.executors import make_executor
    from rclpy.signals import SignalHandlerOptions

    stop = threading.Event()

    def on_signal(signum, frame):
        stop.set()

    # our own handlers: rclpy's default SIGINT handling would raise out of spin
    rclpy.init(args=args if args is not None else sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    node = None
    code = 0
    try:
        try:
            node = _make_node()()
        except (BagError, ValueError) as err:
            print(f"recorder: error: {err}", file=sys.stderr)
            return 1
        executor = make_executor()
        executor.add_node(node)
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
        # drain: what the publishers already sent is still queued for us; take it before finalizing
        # (until nothing new arrives for DRAIN_QUIET_S, at most DRAIN_MAX_S)
        deadline = time.monotonic() + DRAIN_MAX_S
        last_count, quiet_since = node.writer.message_count, time.monotonic()
        while rclpy.ok() and time.monotonic() < deadline and time.monotonic() - quiet_since < DRAIN_QUIET_S:
            executor.spin_once(timeout_sec=0.02)
            if node.writer.message_count != last_count:
                last_count, quiet_since = node.writer.message_count, time.monotonic()
    except Exception as err:  # still finalize what was recorded
        print(f"recorder: error: {type(err).__name__}: {err}", file=sys.stderr)
        code = 1
    finally:
        if node is not None:
            try:
                node.finish()
            finally:
                node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
