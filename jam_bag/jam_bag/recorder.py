"""`recorder`: records topics into a bag, as `ros2 bag record` does, without rosbag2.

Parameters (read-only: the bag is opened with them at start)
    output          bag directory (default bags/jam_<YYYY_MM_DD-HH_MM_SS>); must not exist yet, or be empty
    topics          topics to record; empty = every topic discovered except /rosout and /parameter_events.
                    'name:pkg/msg/Type' is subscribed at once, before any publisher exists, so that a system
                    started after the recorder loses nothing
    max_bag_size    bytes per .mcap file before the bag is split (0 = never)
    chunk_size      MCAP chunk size in bytes (a chunk is what survives a SIGKILL)
    flush_interval  seconds; > 0 ends the chunk in progress at least that often (0 = never)

Topics are discovered every 0.5 s; subscriptions are raw (the CDR bytes as received), with QoS
adapted to the publishers' offers; messages are stamped with the node's clock (use_sim_time works).
Service ~/ready (std_srvs/Trigger) succeeds once every publisher on a recorded topic is matched.
SIGINT and SIGTERM finalize the bag (summary, footer, metadata.yaml), with what is still queued.
A publisher that leaves the graph and comes back (a restarted node, a link cut past the DDS lease) is
a gap: marked on /recorder/gap (std_msgs/String, JSON) and in metadata.yaml (custom_data
recorder.gaps), and warned about; the trainer leaves out the episodes a gap overlaps.
"""
from __future__ import annotations

import importlib
import json
import os
import sys
import time

import rclpy
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.exceptions import InvalidHandle, ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rclpy.serialization import serialize_message
from std_msgs.msg import String
from std_srvs.srv import Trigger

from jam_bag import DEFAULT_CHUNK_SIZE, GAP_TOPIC, GAPS_KEY, BagError, BagWriter, normalize_type, type_hash
from jam_contract.executors import freeze_startup_heap, init_node_process, make_executor, spin
from jam_contract.params import declare, refuse_unknown_parameters
from jam_contract.records import sec_nanosec

EXCLUDED_TOPICS = ("/rosout", "/parameter_events")
DISCOVERY_PERIOD_S = 0.5
RECEIVE_DEPTH = 10000  # a recorder briefly starved of CPU must not lose samples
NO_PUBLISHER_YET = "no publisher matched yet: "  # in ~/ready's answer, before the topics (comma-separated)
LINGER_QUIET_S, LINGER_MAX_S = 0.3, 3.0  # at the stop: drain until nothing came for 0.3 s (at most 3 s)


def message_class(type_name: str):
    """The Python message class of 'pkg/msg/Type' (ImportError, AttributeError if not installed)."""
    pkg, sub, name = normalize_type(type_name).split("/")
    return getattr(importlib.import_module(f"{pkg}.{sub}"), name)


def offered_qos(profile) -> Qos:
    """An rclpy QoSProfile as rosbags' Qos (the enums share rmw's values)."""
    def time(duration) -> QosTime:
        return QosTime(*sec_nanosec(duration.nanoseconds))
    return Qos(QosHistory(int(profile.history)), profile.depth, QosReliability(int(profile.reliability)),
               QosDurability(int(profile.durability)), time(profile.deadline), time(profile.lifespan),
               QosLiveliness(int(profile.liveliness)), time(profile.liveliness_lease_duration),
               profile.avoid_ros_namespace_conventions)


def absolute(topic: str) -> str:
    return topic if topic.startswith("/") else "/" + topic


def parse_topics(entries) -> dict | None:
    """The topics parameter as {absolute name: 'pkg/msg/Type' or ''}; None (every topic) when empty."""
    return {absolute(t.partition(":")[0]): t.partition(":")[2] for t in entries} or None


def wanted_topic(topic: str, wanted: dict | None) -> bool:
    """Whether a discovered topic is recorded: the listed ones, or all but EXCLUDED_TOPICS."""
    if wanted is None:
        return topic not in EXCLUDED_TOPICS
    return topic in wanted


def subscription_qos(profiles) -> QoSProfile:
    """The QoS to record with, given the publishers' offered profiles: reliable unless one is best
    effort, transient local only if every one (at least one) is; deep enough for a starved recorder."""
    reliable = all(p.reliability == ReliabilityPolicy.RELIABLE for p in profiles)
    transient = bool(profiles) and all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in profiles)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=RECEIVE_DEPTH,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE)


def ready_answer(matched: dict) -> tuple[bool, str]:
    """~/ready's (success, message) from {topic: (publishers our subscription matched, publishers on
    the graph)}: success once none is pending; then the topics with none matched (NO_PUBLISHER_YET)."""
    pending = sorted(t for t, (ours, graph) in matched.items() if ours < graph)
    if pending:
        return False, "waiting for " + ", ".join(pending)
    unheard = sorted(t for t, (ours, _) in matched.items() if ours == 0)
    return True, "all matched" + (f"; {NO_PUBLISHER_YET}" + ", ".join(unheard) if unheard else "")


def bag_summary(path: str, counts: dict, files: int) -> str:
    """The line the recorder ends with: what the finalized bag holds."""
    detail = ", ".join(f"{t}: {n}" for t, n in counts.items()) or "no topics"
    return f"bag finalized: {path} - {sum(counts.values())} messages in {files} file(s) ({detail})"


class GapTracker:
    """Publishers lost and found again, per topic (see Recorder._watch_publishers): ``look`` at the
    graph's publishers now, ``received`` for every message written; ``gaps`` lists the closed ones."""

    def __init__(self):
        self._graph: dict = {}  # topic -> {endpoint gid: node} on the graph at the last look
        self._last_ns: dict = {}  # topic -> log time of the newest message written
        self._open: dict = {}  # topic -> (node lost, log time of the topic's newest message then)
        self.gaps: list = []  # [{topic, node, from_ns, to_ns}]

    def look(self, topic: str, publishers: dict) -> list:
        """publishers: {endpoint gid: node} on the graph now; returns the nodes that left it since the last look."""
        before = self._graph.get(topic, {})
        lost = [before[gid] for gid in set(before) - set(publishers)]
        for node in lost:
            self._open.setdefault(topic, (node, self._last_ns.get(topic, 0)))
        self._graph[topic] = publishers
        return lost

    def received(self, topic: str, now_ns: int) -> dict | None:
        """A message written at now_ns; the gap it closes (a lost publisher matched again), if any."""
        self._last_ns[topic] = now_ns
        if not self._open or topic not in self._open:
            return None
        node, from_ns = self._open.pop(topic)
        gap = {"topic": topic, "node": node, "from_ns": int(from_ns), "to_ns": int(now_ns)}
        self.gaps.append(gap)
        return gap


class Recorder(Node):
    def __init__(self, **node_kwargs):
        super().__init__("recorder", **node_kwargs)
        output = declare(self, "output", "", "bag directory; empty = bags/jam_<time>")
        self.declare_parameter("topics", Parameter.Type.STRING_ARRAY, ParameterDescriptor(
            type=ParameterType.PARAMETER_STRING_ARRAY, read_only=True,
            description="topics to record ('name' or 'name:pkg/msg/Type'); unset = all"))
        max_bag_size = declare(self, "max_bag_size", 0, "split at the first chunk end past this many bytes; 0 = never",
                               low=0, high=2**62)
        chunk_size = declare(self, "chunk_size", DEFAULT_CHUNK_SIZE, "MCAP chunk size in bytes", low=1)
        flush_interval = declare(self, "flush_interval", 0.0, "seconds between forced chunk ends; 0 = never",
                                 low=0.0, high=3600.0)
        refuse_unknown_parameters(self)
        self.output = output or os.path.join("bags", time.strftime("jam_%Y_%m_%d-%H_%M_%S"))
        self.writer = BagWriter(self.output, max_bag_size_bytes=max_bag_size, chunk_size=chunk_size)
        entries = self.get_parameter_or("topics", Parameter("topics", value=[])).value
        self.wanted = parse_topics(entries)
        self.get_logger().info(f"recording {', '.join(self.wanted or ['all topics'])} to {os.path.abspath(self.output)}")
        self._recording: dict = {}
        self._warned: set = set()
        self._gaps = GapTracker()
        self.gaps: list = self._gaps.gaps  # [{topic, node, from_ns, to_ns}]: a publisher lost and found again
        for topic, type_name in (self.wanted or {}).items():
            if type_name:  # reliable and volatile, which matches either durability of a later publisher
                self._subscribe(topic, type_name, [])
        self.create_service(Trigger, "~/ready", self._on_ready)
        self.create_timer(DISCOVERY_PERIOD_S, self._discover)
        if flush_interval > 0:
            self.create_timer(flush_interval, self.writer.flush)
        self._discover()

    def _warn_once(self, topic: str, text: str) -> None:
        if topic not in self._warned:
            self._warned.add(topic)
            self.get_logger().warning(text)

    def _discover(self) -> None:
        self._watch_publishers()
        for topic, types in self.get_topic_names_and_types():
            if topic in self._recording or not wanted_topic(topic, self.wanted):
                continue
            if len(types) != 1:
                self._warn_once(topic, f"{topic} has several types {types}; not recorded")
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if publishers:  # with only subscribers so far there is no offer to adapt the QoS to
                self._subscribe(topic, types[0], publishers)

    def _subscribe(self, topic: str, type_name: str, publishers) -> None:
        try:
            cls = message_class(type_name)
        except (ImportError, AttributeError, ValueError) as err:
            self._warn_once(topic, f"{topic}: message type {type_name} is not installed ({err}); not recorded")
            return
        offered = [offered_qos(p.qos_profile) for p in publishers] or None
        try:
            self.writer.add_topic(topic, type_name, offered)
        except BagError as err:
            self.get_logger().warning(f"{err}; recording {topic} without a schema")
            self.writer.add_topic(topic, type_name, offered, definition="")
        installed = type_hash(type_name)
        announced = {str(p.topic_type_hash) for p in publishers if str(p.topic_type_hash).startswith("RIHS01_")}
        if installed and announced - {installed}:  # the bag keeps the installed definition and its hash
            self.get_logger().warning(f"{topic}: publishers announce type hash(es) {sorted(announced)}, the "
                                      f"installed {normalize_type(type_name)} has {installed}")
        qos = subscription_qos([p.qos_profile for p in publishers])
        self._recording[topic] = self.create_subscription(
            cls, topic, lambda data, t=topic: self._write(t, data), qos, raw=True)
        self.get_logger().info(f"subscribed to {topic} [{normalize_type(type_name)}] "
                               f"({qos.reliability.name.lower()}, {qos.durability.name.lower()})")

    def _write(self, topic: str, data: bytes) -> None:
        now = self.get_clock().now().nanoseconds
        if (gap := self._gaps.received(topic, now)) is not None:  # a lost publisher is back: matched again
            self._gap(gap)
        self.writer.write(topic, data, now)

    def _watch_publishers(self) -> None:
        """A publisher that leaves the graph (its node died, or its host's link was cut past the DDS
        lease) and comes back leaves a gap: what it sent until our subscription matched it again never
        reached us (its samples are volatile). The subscription re-matches by itself; the first message
        after the loss closes the gap, which is then written to GAP_TOPIC, kept in metadata.yaml and
        warned about. A publisher that never comes back (its node ended) leaves no gap."""
        for topic in self._recording:
            now = {bytes(i.endpoint_gid): f"{i.node_namespace.rstrip('/')}/{i.node_name}"
                   for i in self.get_publishers_info_by_topic(topic)}
            for node in self._gaps.look(topic, now):
                self.get_logger().info(f"publisher {node} of {topic} left the graph")

    def _gap(self, gap: dict) -> None:
        node, topic, from_ns, to_ns = gap["node"], gap["topic"], gap["from_ns"], gap["to_ns"]
        self.writer.custom_data[GAPS_KEY] = json.dumps(self.gaps)
        if GAP_TOPIC not in self.writer.counts():
            self.writer.add_topic(GAP_TOPIC, "std_msgs/msg/String", None)
        self.writer.write(GAP_TOPIC, serialize_message(String(data=json.dumps(gap))), to_ns)
        self.get_logger().warning(f"publisher {node} of {topic} lost and found again: what it sent between "
                                  f"{from_ns} and {to_ns} ns may be missing (marked on {GAP_TOPIC})")

    def _on_ready(self, request, response):
        """Success once every publisher the graph shows on a recorded topic is matched with our
        subscription: from then on nothing those publishers send is lost. The message then names the
        topics with no publisher matched yet (NO_PUBLISHER_YET): a recorder that has not discovered a
        publisher at all would otherwise call it matched (wait_for_recorder_ready checks the list)."""
        response.success, response.message = ready_answer(
            {t: (s.get_publisher_count(), self.count_publishers(t)) for t, s in self._recording.items()})
        return response

    def drain(self) -> int:
        """Write what the middleware has received and acknowledged but no callback has taken yet: a
        signal ends the spin between callbacks, and a recorder behind its subscriptions would
        otherwise lose the queue. Taken in the order received; returns how many were written."""
        taken = []
        for topic, sub in self._recording.items():
            try:
                while (message := sub.handle.take_message(sub.msg_type, sub.raw)) is not None:
                    taken.append((message[1]["received_timestamp"], len(taken), topic, message[0]))
            except InvalidHandle:  # destroyed already: nothing left to take
                continue
        for _, _, topic, data in sorted(taken):
            self.writer.write(topic, data, self.get_clock().now().nanoseconds)
        return len(taken)

    def close_bag(self) -> str:
        """Finalize the bag, with whatever is still queued or still arriving (the middleware keeps
        receiving after a signal: a retransmitted last message comes a moment later); returns what it holds."""
        drained, quiet_since, deadline = 0, time.monotonic(), time.monotonic() + LINGER_MAX_S
        while time.monotonic() < deadline and time.monotonic() - quiet_since < LINGER_QUIET_S:
            if (n := self.drain()):
                drained, quiet_since = drained + n, time.monotonic()
            time.sleep(0.02)
        if drained:
            self.get_logger().info(f"wrote {drained} message(s) still queued at the stop")
        counts = self.writer.counts()
        self.writer.close()
        return bag_summary(os.path.abspath(self.output), counts, len(self.writer.file_paths))


def main(args=None) -> int:
    init_node_process(args)  # SIGINT as SIGTERM: no KeyboardInterrupt half-way through a write
    try:
        recorder = Recorder()
    except (BagError, ValueError, ParameterException) as err:
        print(f"recorder: error: {err}", file=sys.stderr)
        rclpy.try_shutdown()
        return 1
    code = 0
    freeze_startup_heap()
    executor = make_executor()  # the EventsExecutor: a fraction of the CPU time per message
    executor.add_node(recorder)
    try:
        spin(executor)
    except ExternalShutdownException:
        pass
    except Exception as err:  # still finalize what was recorded
        print(f"recorder: error: {type(err).__name__}: {err}", file=sys.stderr)
        code = 1
    finally:
        summary = recorder.close_bag()
        executor.shutdown()  # releases the node: destroying it then detaches its logger from /rosout,
        recorder.destroy_node()  # whose context a signal has shut down
        recorder.get_logger().info(summary)
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
