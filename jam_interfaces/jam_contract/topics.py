"""Topic names and QoS of the system (documented in jam_interfaces/README.md).

Per-jammer topics are relative to the jammer's namespace /jammer_<w>; an agent node started in
that namespace uses the relative names and so can only reach its own jammer's topics.
"""
from __future__ import annotations

import re

CLOCK = "/clock"
# relative to /jammer_<w>
BEARINGS = "bearings"  # jam_interfaces/Bearings          simulator -> agent
BEAM_COMMAND = "beam_command"  # jam_interfaces/BeamCommand   agent -> simulator
DECISION = "decision"  # jam_interfaces/DecisionRecord        agent -> recorder
BEAM_STATE = "beam_state"  # jam_interfaces/BeamState         simulator -> recorder/visualisation
RELOAD = "reload"  # jam_interfaces/srv/Reload                service of the agent
# ground truth and evaluation only: never subscribed by an agent
GROUND_TRUTH = "/world/ground_truth"  # jam_interfaces/GroundTruth
JAM_STATUS = "/world/jam_status"  # jam_interfaces/JamStatus
EPISODE = "/world/episode"  # jam_interfaces/EpisodeEvent
MARKERS = "/world/markers"  # visualization_msgs/MarkerArray, frame "world"

_NS_RE = re.compile(r"^/?jammer_(\d+)$")


def jammer_namespace(w: int) -> str:
    return f"/jammer_{int(w)}"


def jammer_topic(w: int, name: str) -> str:
    return f"{jammer_namespace(w)}/{name}"


def jammer_index_from_namespace(namespace: str) -> int | None:
    m = _NS_RE.match(namespace.rstrip("/") or "/")
    return int(m.group(1)) if m else None


def body_frame(w: int) -> str:
    return f"jammer_{int(w)}/body"


def system_topics(num_jammers: int) -> list[str]:
    """Every topic the system publishes (what the recorder takes by default)."""
    out = [CLOCK, GROUND_TRUTH, JAM_STATUS, EPISODE, MARKERS]
    for w in range(num_jammers):
        out += [jammer_topic(w, n) for n in (BEARINGS, BEAM_COMMAND, DECISION, BEAM_STATE)]
    return out


# The message type of every topic, by its last name component: the one table the launcher, the
# recorder's topic list and the launch file (checked by tests/test_launch.py) take types from.
TOPIC_TYPES = {
    "clock": "rosgraph_msgs/msg/Clock",
    BEARINGS: "jam_interfaces/msg/Bearings",
    BEAM_COMMAND: "jam_interfaces/msg/BeamCommand",
    DECISION: "jam_interfaces/msg/DecisionRecord",
    BEAM_STATE: "jam_interfaces/msg/BeamState",
    "ground_truth": "jam_interfaces/msg/GroundTruth",
    "jam_status": "jam_interfaces/msg/JamStatus",
    "episode": "jam_interfaces/msg/EpisodeEvent",
    "markers": "visualization_msgs/msg/MarkerArray",
}


def topic_type(topic: str) -> str:
    """'pkg/msg/Type' of a system topic (KeyError for a topic that is not one)."""
    return TOPIC_TYPES[topic.rsplit("/", 1)[-1]]


def system_topic_types(num_jammers: int) -> dict[str, str]:
    """{topic: type} for every topic the system publishes, in the order of system_topics()."""
    return {t: topic_type(t) for t in system_topics(num_jammers)}


def qos(name: str):
    """The QoS profile of a topic (by its last name component)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    base = name.rsplit("/", 1)[-1]
    if base == "episode":
        # late joiners (a recorder started a little late) still get the episode boundaries
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
    if base == "markers":
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE)
    if base == "clock":
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE)
    # lockstep data: nothing may be lost, and a burst of steps must fit the history
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
