"""Bag tooling as real processes: the recorder (signals, SIGKILL and recovery, typed read-only
parameters, sim-time stamps) and the player (rate, topics, /clock, pause). Offline: tests/test_bag.py."""
from __future__ import annotations

import os
import re
import signal
import subprocess
import statistics
import textwrap
import threading
import time

import pytest

from jam_bag import BagWriter, bag_info, iter_messages, messages_recorded, recover, type_hash
from rosutil import PYTHON, executable, processes, ros_env, start, stop, wait_for

rclpy = pytest.importorskip("rclpy")
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402

from bagutil import BEARINGS, BEARINGS_TOPIC, T0, bearings, metadata, read_rosbags  # noqa: E402
from jam_interfaces.msg import Bearings  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from std_msgs.msg import String  # noqa: E402


# =================================================================================================
# real processes: recorder and player
# =================================================================================================
PUBLISHER = textwrap.dedent("""
    import sys, time, rclpy
    from rclpy.node import Node
    from jam_interfaces.msg import Bearings
    from std_msgs.msg import String
    rclpy.init()
    node = Node("bearings_pub")
    pub = node.create_publisher(Bearings, "/jammer_0/bearings", 10)
    noise = node.create_publisher(String, "/noise", 10)
    while pub.get_subscription_count() < 1:   # start at step 0 only once the recorder listens
        time.sleep(0.01)
    time.sleep(0.5)
    period, step, nxt = 1 / 200.0, 0, time.monotonic()
    try:
        while rclpy.ok():
            m = Bearings()
            m.step = step
            m.header.frame_id = "jammer_0/body"
            m.bearings = [0.1 * step, 0.2]
            pub.publish(m)
            if step % 20 == 0:
                noise.publish(String(data=str(step)))
            step += 1
            nxt += period
            time.sleep(max(0.0, nxt - time.monotonic()))
    except KeyboardInterrupt:
        pass
""")


def _start_recording(procs, tmp_path, env, out, chunk_size, *extra):
    rec = start([executable("jam_bag", "recorder"), "--ros-args", "-p", f"output:={out}",
                 "-p", f"chunk_size:={chunk_size}", *extra], env, tmp_path / "recorder.log")
    procs.append(rec)
    pub = start([PYTHON, "-c", PUBLISHER], env, tmp_path / "publisher.log")
    procs.append(pub)
    return rec, pub


def _log(tmp_path, name):
    p = tmp_path / name
    return p.read_text(errors="replace") if p.exists() else ""


@pytest.mark.ros
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT-all-topics", "SIGTERM-topic-list"])
def test_recorder_process_signal_finalizes(tmp_path, sig):
    env = ros_env()
    out = tmp_path / "recorded"
    # SIGINT case: record everything (-a); SIGTERM case: an explicit topic list (without /noise)
    extra = [] if sig == signal.SIGINT else ["-p", f"topics:=[{BEARINGS_TOPIC}]"]
    with processes() as procs:
        rec, pub = _start_recording(procs, tmp_path, env, out, 4096, *extra)
        wait_for(lambda: messages_recorded(out) >= 300, 30,
                 what="the recorder to write 300 messages")
        assert stop(rec, sig) == 0, _log(tmp_path, "recorder.log")
        stop(pub)
    log = _log(tmp_path, "recorder.log")
    assert "bag finalized" in log, log
    info = bag_info(out)
    md = metadata(out)
    assert info["finalized"], info
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in md["topics_with_message_count"]}
    assert info["message_count"] == md["message_count"] == sum(counts.values())
    assert {k: v["count"] for k, v in info["topics"].items()} == counts
    assert ("/noise" in counts) == (sig == signal.SIGINT) and "/rosout" not in counts
    assert info["topics"][BEARINGS_TOPIC]["type"] == BEARINGS
    tm = next(t["topic_metadata"] for t in md["topics_with_message_count"] if t["topic_metadata"]["name"] == BEARINGS_TOPIC)
    assert tm["type_description_hash"] == type_hash(BEARINGS)
    assert tm["offered_qos_profiles"][0]["reliability"] == "reliable"
    rb = read_rosbags(out)
    assert len(rb) == md["message_count"]
    steps = [d.step for t, _, _, d, _ in rb if t == BEARINGS_TOPIC]
    assert steps == list(range(steps[0], steps[0] + len(steps)))  # contiguous: nothing lost
    assert steps[0] == 0 and len(steps) >= 250
    times = [t for _, _, t, _, _ in rb]
    assert times == sorted(times)


@pytest.mark.ros
def test_recorder_writes_what_is_still_queued_when_it_stops(tmp_path, monkeypatch):
    """A signal ends the recorder's spin between callbacks. Messages the middleware has received
    and acknowledged but no callback has taken yet (a recorder behind its subscriptions) are still
    written: here none was ever spun, and all 2000 acknowledged messages must be in the bag, in order."""
    import rclpy
    from rclpy.context import Context
    from rclpy.duration import Duration
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from jam_bag.recorder import Recorder

    env, out, n = ros_env(), tmp_path / "recorded", 2000
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    context = Context()
    rclpy.init(context=context, domain_id=int(env["ROS_DOMAIN_ID"]))
    try:
        recorder = Recorder(context=context, parameter_overrides=[
            Parameter("output", value=str(out)), Parameter("topics", value=["/burst:std_msgs/msg/String"])])
        node = rclpy.create_node("burst_pub", context=context)
        pub = node.create_publisher(String, "/burst", QoSProfile(depth=n, reliability=ReliabilityPolicy.RELIABLE))
        wait_for(lambda: pub.get_subscription_count() and recorder.count_publishers("/burst")
                 and recorder._recording["/burst"].get_publisher_count(), 20, what="the match, both ways")
        for i in range(n):
            pub.publish(String(data=str(i)))
        assert pub.wait_for_all_acked(Duration(seconds=20))
    finally:
        context.try_shutdown()  # what rclpy's signal handler does: no callback runs after this
    summary = recorder.close_bag()
    assert f"{n} messages" in summary, summary
    assert [d.data for _, _, _, d, _ in read_rosbags(out)] == [str(i) for i in range(n)]


@pytest.mark.ros
def test_recorder_sigkill_keeps_completed_chunks_and_recovers(tmp_path):
    env = ros_env()
    out = tmp_path / "killed"
    with processes() as procs:
        rec, pub = _start_recording(procs, tmp_path, env, out, 2048)
        wait_for(lambda: messages_recorded(out) >= 150, 30,
                 what="the recorder to complete a few chunks")
        os.killpg(rec.pid, signal.SIGKILL)
        rec.wait(5)
        stop(pub)
    info = bag_info(out)
    assert not info["finalized"] and not info["files"][0]["finalized"]
    total = iter_messages(out).message_count  # all topics (/noise too)
    it = iter_messages(out, [BEARINGS_TOPIC])
    steps = [deserialize_message(data, Bearings).step for _, _, _, data in it]
    k = len(steps) - 1
    assert k > 0 and steps == list(range(k + 1)), steps[:5]
    assert it.message_count == len(steps) >= 120 and total > len(steps)
    result = recover(out)
    assert result["message_count"] == total
    assert bag_info(out)["finalized"] and metadata(out)["message_count"] == total
    from rosbags.highlevel import AnyReader
    with AnyReader([out]) as reader:  # the bag's own schemas are enough for rosbags
        conns = [c for c in reader.connections if c.topic == BEARINGS_TOPIC]
        got = [reader.deserialize(raw, c.msgtype).step for c, _, raw in reader.messages(connections=conns)]
        assert sum(1 for _ in reader.messages()) == total
    assert got == steps


class _Listener:
    """A subscriber node in this test process, on its own rclpy context, spun in a thread."""

    def __init__(self, env, topics):
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=int(env["ROS_DOMAIN_ID"]))
        self.node = Node("bag_test_listener", context=self.ctx)
        self.got = []
        self.lock = threading.Lock()
        for topic, cls in topics.items():
            self.node.create_subscription(cls, topic, lambda m, t=topic: self._on(t, m), 100)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def _on(self, topic, msg):
        with self.lock:
            self.got.append((topic, msg, time.monotonic()))

    def messages(self, topic=None):
        with self.lock:
            return [(t, m, at) for t, m, at in self.got if topic is None or t == topic]

    def call(self, srv_type, name, request, timeout=10.0, resend_s=None):
        """The response. With ``resend_s``, an idempotent request is sent again every ``resend_s``
        (until ``timeout``): a server that answers before it has matched this client's response
        reader drops the answer (rmw_fastrtps waits 100 ms for it, then rclpy logs "failed to send
        response (timeout)"), which discovery on a loaded machine can outlast - right after a node
        starts, a landing CI lost one that way."""
        client = self.node.create_client(srv_type, name)
        assert client.wait_for_service(timeout_sec=timeout), f"service {name} not available"
        futures, deadline = [], time.monotonic() + timeout
        while time.monotonic() < deadline:
            futures.append(client.call_async(request))
            resend_at = deadline if resend_s is None else min(deadline, time.monotonic() + resend_s)
            while time.monotonic() < resend_at:
                if (answered := next((f for f in futures if f.done()), None)) is not None:
                    return answered.result()
                time.sleep(0.01)
        raise AssertionError(f"no response from {name} to {len(futures)} request(s) in {timeout:.0f} s")

    def close(self):
        self.executor.shutdown(timeout_sec=2)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)
        self.thread.join(2)


@pytest.mark.ros
@pytest.mark.alone
def test_player_rate_order_topics_clock_and_pause(tmp_path):
    src = tmp_path / "to_play"
    spacing = 50_000_000
    with BagWriter(src) as w:
        for i in range(20):
            w.write(BEARINGS_TOPIC, serialize_message(bearings(i)), T0 + i * spacing, msg_type=BEARINGS)
            w.write("/other", serialize_message(String(data=f"o{i}")), T0 + i * spacing + 1, msg_type="std_msgs/String")
        # as a recording of every topic holds it: wait_for_subscribers does not wait for it (nobody listens)
        from lifecycle_msgs.msg import TransitionEvent
        w.write("/jammer_0/agent/transition_event", serialize_message(TransitionEvent()), T0,
                msg_type="lifecycle_msgs/msg/TransitionEvent")
    env = ros_env()
    player = executable("jam_bag", "player")
    listener = _Listener(env, {BEARINGS_TOPIC: Bearings, "/other": String, "/clock": Clock})
    try:
        with processes() as procs:
            # rate 2.0, only the bearings topic
            p = start([player, "--ros-args", "-p", f"bag:={src}", "-p", "rate:=2.0",
                       "-p", f"topics:=[{BEARINGS_TOPIC}]", "-p", "wait_for_subscribers:=1"],
                      env, tmp_path / "player1.log")
            procs.append(p)
            assert p.wait(30) == 0, _log(tmp_path, "player1.log")
            wait_for(lambda: len(listener.messages(BEARINGS_TOPIC)) >= 20, 5, what="20 bearings")
            got = listener.messages(BEARINGS_TOPIC)
            assert [m.step for _, m, _ in got] == list(range(20)), _log(tmp_path, "player1.log")
            gaps = [b[2] - a[2] for a, b in zip(got, got[1:])]
            assert abs(statistics.median(gaps) - 0.025) < 0.25 * 0.025, gaps
            assert 0.8 * 19 * 0.025 < got[-1][2] - got[0][2] < 1.3 * 19 * 0.025, gaps
            assert listener.messages("/other") == [] and listener.messages("/clock") == []

            # all topics, /clock, start paused -> nothing until ~/resume
            with listener.lock:
                listener.got.clear()
            p = start([player, "--ros-args", "-p", f"bag:={src}", "-p", "clock:=true",
                       "-p", "start_paused:=true", "-p", "wait_for_subscribers:=1"], env, tmp_path / "player2.log")
            procs.append(p)
            from std_srvs.srv import SetBool, Trigger
            listener.call(SetBool, "/player/pause", SetBool.Request(data=True))  # still paused
            time.sleep(0.6)
            assert listener.messages(BEARINGS_TOPIC) == [] and p.poll() is None
            assert listener.call(Trigger, "/player/resume", Trigger.Request()).success
            assert p.wait(30) == 0, _log(tmp_path, "player2.log")
            assert "timed out waiting" not in _log(tmp_path, "player2.log")
            wait_for(lambda: len(listener.messages(BEARINGS_TOPIC)) >= 20 and len(listener.messages("/other")) >= 20,
                     5, what="both topics")
            order = [(t, m.step if t == BEARINGS_TOPIC else int(m.data[1:]))
                     for t, m, _ in listener.messages() if t != "/clock"]
            # DDS orders messages per topic; two topics published 1 ns apart may arrive either way round
            for topic in (BEARINGS_TOPIC, "/other"):
                assert [i for t, i in order if t == topic] == list(range(20)), order
            pos = {x: k for k, x in enumerate(order)}
            assert all(abs(pos[(BEARINGS_TOPIC, i)] - pos[("/other", i)]) <= 2 for i in range(20)), order
            clock = [m.clock.sec * 1_000_000_000 + m.clock.nanosec for _, m, _ in listener.messages("/clock")]
            assert clock == sorted(clock) and clock[0] >= T0 and clock[-1] == T0 + 19 * spacing + 1
            for i in range(20):
                assert T0 + i * spacing in clock
    finally:
        listener.close()


@pytest.mark.ros
@pytest.mark.parametrize("how", ["player", "jam bag play", "jam bag play --subprocess"])
def test_playback_stopped_part_way_says_how_far_it_got_and_exits_130(tmp_path, how):
    """Ctrl-C part-way through a bag: exit 130, as jam up and jam train after an interrupt, and how
    many of the bag's messages were played (the walkthrough's jam bag play exited 0, saying nothing)."""
    src = tmp_path / "long"
    with BagWriter(src) as w:
        for i in range(200):  # 10 s at rate 1
            w.write(BEARINGS_TOPIC, serialize_message(bearings(i)), T0 + i * 50_000_000, msg_type=BEARINGS)
    jam = [PYTHON, "-m", "jam_training.cli", "bag", "play", str(src)]
    cmd = {"player": [executable("jam_bag", "player"), "--ros-args", "-p", f"bag:={src}"],
           "jam bag play": jam, "jam bag play --subprocess": [*jam, "--subprocess"]}[how]
    with processes() as procs:
        p = start(cmd, ros_env(), tmp_path / "play.log")
        procs.append(p)
        wait_for(lambda: "playing" in _log(tmp_path, "play.log"), 30, what="playback to start")
        time.sleep(1.0)
        assert stop(p, signal.SIGINT) == 130, _log(tmp_path, "play.log")
    said = re.search(r"player: interrupted: (\d+) of 200 message\(s\) played", _log(tmp_path, "play.log"))
    assert said and int(said.group(1)) < 200, _log(tmp_path, "play.log")


@pytest.mark.ros
def test_a_bag_cut_before_its_first_chunk_ended_is_no_bag_to_play(tmp_path):
    """Nothing readable is left: exit 1 saying so (it printed 'done: 0 message(s) published', exit 0)."""
    src = tmp_path / "cut"
    w = BagWriter(src)  # never closed: as a killed recorder leaves it, before any chunk is complete
    w.write(BEARINGS_TOPIC, serialize_message(bearings(0)), T0, msg_type=BEARINGS)
    p = subprocess.run([executable("jam_bag", "player"), "--ros-args", "-p", f"bag:={src}"], env=ros_env(),
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 1 and "no complete message in this bag" in p.stderr, p.stderr


# =================================================================================================
# the nodes' parameters are typed, checked and read-only; the recorder stamps with the node clock
# =================================================================================================
@pytest.mark.ros
@pytest.mark.parametrize("bad", ["max_bag_size:=-1", "chunk_size:=big", "flush_interval:=true", "flush_intervall:=1.0"])
def test_recorder_refuses_bad_parameters(tmp_path, bad):
    out = tmp_path / "never"
    with processes() as procs:
        rec = start([executable("jam_bag", "recorder"), "--ros-args", "-p", f"output:={out}", "-p", bad],
                    ros_env(), tmp_path / "recorder.log")
        procs.append(rec)
        assert rec.wait(30) == 1
    log = _log(tmp_path, "recorder.log")
    assert bad.split(":=")[0] in log and "Traceback" not in log, log
    assert not out.exists()  # nothing is created before the parameters are known to be good


@pytest.mark.ros
def test_recorder_parameters_are_read_only_and_stamps_follow_sim_time(tmp_path):
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    env = ros_env()
    out = tmp_path / "sim"
    sim_start = 5_000_000_000_000  # 5000 s of simulated time: far from the wall clock
    listener = _Listener(env, {})
    clock_pub = listener.node.create_publisher(Clock, "/clock", 10)
    chatter = listener.node.create_publisher(String, "/chatter", 10)
    try:
        with processes() as procs:
            rec = start([executable("jam_bag", "recorder"), "--ros-args", "-p", f"output:={out}", "-p",
                         "use_sim_time:=true", "-p", 'topics:=["/chatter:std_msgs/msg/String"]'], env,
                        tmp_path / "recorder.log")
            procs.append(rec)
            request = SetParameters.Request(parameters=[Parameter("output", value="elsewhere").to_parameter_msg()])
            result = listener.call(SetParameters, "/recorder/set_parameters", request, timeout=20.0,
                                   resend_s=2.0).results[0]  # right after the recorder starts
            assert not result.successful and "read-only" in result.reason
            wait_for(lambda: chatter.get_subscription_count() > 0 and clock_pub.get_subscription_count() > 0, 20,
                     what="the recorder to subscribe")
            for k in range(40):
                stamp = Clock()
                stamp.clock.sec, stamp.clock.nanosec = divmod(sim_start + k * 10_000_000, 1_000_000_000)
                clock_pub.publish(stamp)
                time.sleep(0.02)
                if k >= 10:  # the recorder's clock has had time to follow /clock
                    chatter.publish(String(data=str(k)))
            time.sleep(0.5)
            assert stop(rec, signal.SIGTERM) == 0, _log(tmp_path, "recorder.log")
    finally:
        listener.close()
    stamps = [t for _, _, t, _ in iter_messages(out, ["/chatter"])]
    assert len(stamps) == 30 and all(sim_start <= t <= sim_start + 400_000_000 for t in stamps), stamps


@pytest.mark.ros
def test_the_recorder_s_ready_answer_names_the_topics_no_publisher_is_matched_on(tmp_path, monkeypatch):
    """A CI run under load lost two episodes after a kill -9 of the recorder: the restarted one had
    not discovered the simulator yet, so nothing was unmatched and ~/ready said 'all matched', and
    jam up resumed the held run. Now the answer names the topics without a matched publisher, and
    jam up waits until the ones it wants are heard."""
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter
    from std_srvs.srv import Trigger

    from jam_bag.recorder import Recorder
    from jam_training.live.launcher import recorder_hears

    env = ros_env()
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    context = Context()
    rclpy.init(context=context, domain_id=int(env["ROS_DOMAIN_ID"]))
    try:
        recorder = Recorder(context=context, parameter_overrides=[
            Parameter("output", value=str(tmp_path / "bag")), Parameter("topics", value=["/a:std_msgs/msg/String",
                                                                                         "/b:std_msgs/msg/String"])])
        before = recorder._on_ready(Trigger.Request(), Trigger.Response())
        assert before.success and before.message == "all matched; no publisher matched yet: /a, /b", before.message
        assert not recorder_hears(before.message, ["/a"])
        node = rclpy.create_node("a_pub", context=context)
        pub = node.create_publisher(String, "/a", 10)
        wait_for(lambda: pub.get_subscription_count() and recorder._recording["/a"].get_publisher_count(), 20,
                 what="the match")
        after = recorder._on_ready(Trigger.Request(), Trigger.Response())
        assert after.message == "all matched; no publisher matched yet: /b", after.message
        assert recorder_hears(after.message, ["/a"]) and not recorder_hears(after.message, ["/a", "/b"])
        assert recorder_hears("all matched", ["/a", "/b"])
    finally:
        context.try_shutdown()
    recorder.close_bag()
