"""The recorder's and the player's logic without processes: what ~/ready answers, which topics are
recorded and with which QoS, gaps, the summary line; which topics are played, when a message is due,
/clock from the recorded log times, the interruption line (the nodes only call these)."""
from builtin_interfaces.msg import Time
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from jam_bag.player import (CLOCK_TOPIC, Timeline, clock_message, interrupted_line, publisher_qos,
                             ros_infrastructure_topic, select_topics)
from jam_bag.recorder import (NO_PUBLISHER_YET, RECEIVE_DEPTH, GapTracker, bag_summary, parse_topics, ready_answer,
                              subscription_qos, wanted_topic)
from jam_contract.codecs import ns_to_stamp


# -- recorder ---------------------------------------------------------------------------------------
def test_ready_waits_for_unmatched_publishers_and_names_the_topics_with_none_matched_yet():
    # {topic: (publishers our subscription matched, publishers on the graph)}
    assert ready_answer({"/b": (0, 1), "/a": (1, 2), "/c": (1, 1)}) == (False, "waiting for /a, /b")
    assert ready_answer({"/a": (1, 1), "/b": (2, 2)}) == (True, "all matched")
    success, message = ready_answer({"/b": (0, 0), "/a": (0, 0), "/c": (1, 1)})
    assert success and message == f"all matched; {NO_PUBLISHER_YET}/a, /b"
    assert message.partition(NO_PUBLISHER_YET)[2].split(", ") == ["/a", "/b"]  # what jam up parses
    assert ready_answer({}) == (True, "all matched")


def test_the_topics_parameter_selects_what_is_recorded():
    wanted = parse_topics(["a", "/b:std_msgs/msg/String", "ns/c:jam_interfaces/msg/Bearings"])
    assert wanted == {"/a": "", "/b": "std_msgs/msg/String", "/ns/c": "jam_interfaces/msg/Bearings"}
    assert wanted_topic("/a", wanted) and wanted_topic("/ns/c", wanted)
    assert not wanted_topic("/d", wanted) and not wanted_topic("a", wanted)
    assert parse_topics([]) is None  # unset: every topic but ROS 2's own
    assert wanted_topic("/anything", None)
    assert not wanted_topic("/rosout", None) and not wanted_topic("/parameter_events", None)
    assert wanted_topic("/rosout", parse_topics(["/rosout"]))  # asked for by name: recorded


def test_the_subscription_adapts_to_the_offers_reliable_unless_one_is_best_effort():
    def offer(reliability, durability):
        return QoSProfile(depth=1, reliability=reliability, durability=durability)

    reliable_latched = offer(ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL)
    none = subscription_qos([])  # subscribed before any publisher: matches either durability later
    assert (none.reliability, none.durability, none.depth) == (ReliabilityPolicy.RELIABLE,
                                                               DurabilityPolicy.VOLATILE, RECEIVE_DEPTH)
    both = subscription_qos([reliable_latched, reliable_latched])
    assert (both.reliability, both.durability) == (ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL)
    mixed = subscription_qos([reliable_latched, offer(ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE)])
    assert (mixed.reliability, mixed.durability) == (ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE)


def test_a_publisher_lost_and_found_again_is_a_gap_from_the_last_message_to_the_next():
    gaps = GapTracker()
    assert gaps.look("/t", {b"1": "/sim", b"2": "/agent"}) == []
    assert gaps.received("/t", 100) is None and gaps.received("/t", 200) is None
    assert gaps.look("/t", {b"2": "/agent"}) == ["/sim"]  # /sim left the graph
    assert gaps.look("/t", {b"2": "/agent"}) == [] and gaps.look("/u", {}) == []
    assert gaps.received("/u", 250) is None  # another topic closes nothing
    assert gaps.received("/t", 900) == {"topic": "/t", "node": "/sim", "from_ns": 200, "to_ns": 900}
    assert gaps.received("/t", 1000) is None  # closed once
    assert gaps.look("/t", {}) == ["/agent"]  # left for good: no message comes again, no gap
    assert gaps.gaps == [{"topic": "/t", "node": "/sim", "from_ns": 200, "to_ns": 900}]
    fresh = GapTracker()  # lost before any message was written: the gap starts at 0
    fresh.look("/t", {b"1": "/sim"})
    fresh.look("/t", {})
    assert fresh.received("/t", 5) == {"topic": "/t", "node": "/sim", "from_ns": 0, "to_ns": 5}
    fresh.look("/t", {b"1": "/sim", b"2": "/agent"})
    fresh.look("/t", {b"2": "/agent"})
    fresh.look("/t", {})  # a second loss before any message: the gap still starts at the first
    assert fresh.received("/t", 9) == {"topic": "/t", "node": "/sim", "from_ns": 5, "to_ns": 9}


def test_the_summary_counts_what_was_written():
    assert bag_summary("/b", {"/a": 3, "/c": 4}, 2) == "bag finalized: /b - 7 messages in 2 file(s) (/a: 3, /c: 4)"
    assert bag_summary("/b", {}, 1) == "bag finalized: /b - 0 messages in 1 file(s) (no topics)"


# -- player -----------------------------------------------------------------------------------------
def test_the_played_topics_follow_the_parameter_and_the_recorded_clock_gives_way_to_clock_true():
    recorded = {"/a": {}, CLOCK_TOPIC: {}, "/rosout": {}}
    assert select_topics([], recorded, clock=False) == (["/a", CLOCK_TOPIC, "/rosout"], [], False)
    assert select_topics([], recorded, clock=True) == (["/a", "/rosout"], [], True)
    assert select_topics(["rosout", "/x", "a"], recorded, clock=True) == (["/rosout", "/a"], ["/x"], False)
    assert select_topics(["/clock"], recorded, clock=False) == ([CLOCK_TOPIC], [], False)
    assert [t for t in recorded if not ros_infrastructure_topic(t)] == ["/a", CLOCK_TOPIC]
    assert ros_infrastructure_topic("/ns/node/transition_event")


def test_messages_are_due_at_their_recorded_spacing_divided_by_rate_and_a_pause_is_not_played():
    line = Timeline(rate=2.0, t0=5_000_000_000, w0=1_000)  # the pass's first message plays at once
    assert line.due(5_000_000_000) == 1_000
    assert line.due(6_000_000_000) == 1_000 + 500_000_000
    log_times = [5_000_000_000, 5_400_000_000, 6_000_000_000, 7_000_000_000]
    assert [t for t in log_times if line.due(t) <= 1_000 + 300_000_000] == log_times[:2]
    # /clock between messages: the log time played so far, never past the next message
    assert line.clock_time(1_000 + 100_000_000, 6_000_000_000) == 5_200_000_000
    assert line.clock_time(1_000 + 900_000_000, 6_000_000_000) == 6_000_000_000
    line.resume(2_000_000_000)  # paused 2 s: everything later by 2 s, the played time unchanged
    assert line.due(6_000_000_000) == 2_000_001_000 + 500_000_000
    assert line.clock_time(2_000_001_000 + 100_000_000, 9_000_000_000) == 5_200_000_000
    slow = Timeline(rate=0.5, t0=0, w0=0)
    assert slow.due(1_000_000_000) == 2_000_000_000


def test_clock_messages_carry_the_recorded_log_time_split_as_the_project_stamps():
    for ns in (0, 999_999_999, 1_000_000_000, 1_700_000_000_123_456_789):
        message = clock_message(ns)
        assert message.clock == ns_to_stamp(ns)
        assert message.clock.sec * 1_000_000_000 + message.clock.nanosec == ns
    assert clock_message(12_000_000_007).clock == Time(sec=12, nanosec=7)


def test_publishers_offer_the_recorded_qos_and_an_interruption_says_how_far_playback_got():
    latched = publisher_qos([{"reliability": "best_effort", "durability": "transient_local"}])
    assert (latched.reliability, latched.durability) == (ReliabilityPolicy.BEST_EFFORT,
                                                         DurabilityPolicy.TRANSIENT_LOCAL)
    default = publisher_qos(None)
    assert (default.reliability, default.durability) == (ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE)
    assert interrupted_line(0, 7, 1, 20) == "interrupted: 7 of 20 message(s) played"
    assert interrupted_line(40, 7, 3, 20) == "interrupted in pass 3: 47 message(s) played (7 of 20 in this pass)"
