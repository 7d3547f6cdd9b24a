"""Bag tooling: BagWriter / readers / recover (offline) and the recorder / player nodes (real processes).

Independent readers check the output: `rosbags` (AnyReader, Jazzy typestore) and mcap's own
ROS 2 reader (mcap_ros2)."""
from __future__ import annotations

import json
import os
import shutil
import signal
import statistics
import textwrap
import threading
import time
from pathlib import Path

import pytest
import yaml

from jam_bag import (BagError, BagWriter, bag_info, bag_schemas, iter_messages, message_definition,
                     recover, type_hash)
from rosutil import PYTHON, executable, processes, ros_env, start, stop, wait_for

rclpy = pytest.importorskip("rclpy")
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402

from jam_interfaces.msg import Bearings  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from std_msgs.msg import String  # noqa: E402

T0 = 1_700_000_000_000_000_000
BEARINGS = "jam_interfaces/msg/Bearings"
BEARINGS_TOPIC = "/jammer_0/bearings"


def bearings(step: int, episode: int = 0) -> Bearings:
    m = Bearings()
    m.header.stamp.sec = 10 + step // 10
    m.header.stamp.nanosec = (step % 10) * 100_000_000
    m.header.frame_id = "jammer_0/body"
    m.episode = episode
    m.step = step
    m.beam_angle = 0.01 * step
    m.bearings = [0.5 + step, -0.25 * step, float("nan")]
    m.noise_std = 0.1
    return m


def rosbags_typestore(bag_dir: Path):
    """Jazzy typestore plus the bag's custom types, registered from the bag's ros2msg schemas."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    add = {}
    for name, text in bag_schemas(bag_dir).items():
        for tname, tdef in get_types_from_msg(text, name).items():
            if tname not in ts.fielddefs:
                add[tname] = tdef
    ts.register(add)
    return ts


def read_rosbags(bag_dir: Path):
    """[(topic, msgtype, timestamp, decoded)] via rosbags.highlevel.AnyReader."""
    from rosbags.highlevel import AnyReader
    ts = rosbags_typestore(bag_dir)
    out = []
    with AnyReader([Path(bag_dir)], default_typestore=ts) as reader:
        for conn, t, raw in reader.messages():
            out.append((conn.topic, conn.msgtype, t, reader.deserialize(raw, conn.msgtype),
                        ts.deserialize_cdr(raw, conn.msgtype)))
    return out


def metadata(bag_dir: Path) -> dict:
    return yaml.safe_load((Path(bag_dir) / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


def steps_of(bag_dir: Path, topic=BEARINGS_TOPIC):
    return [deserialize_message(data, Bearings).step for _, _, _, data in iter_messages(bag_dir, [topic])]


# =================================================================================================
# (1) writer round trip, read back by rosbags and by mcap's reader
# =================================================================================================
def test_writer_round_trip_rosbags_and_mcap(tmp_path):
    out = tmp_path / "rt"
    written = []
    with BagWriter(out, chunk_size=1500) as w:
        for i in range(60):
            t = T0 + i * 10_000_000
            msgs = [(BEARINGS_TOPIC, BEARINGS, bearings(i)), ("/chatter", "std_msgs/msg/String", String(data=f"hello {i} ü")),
                    ("/clock", "rosgraph_msgs/msg/Clock", None)]
            for k, (topic, typ, msg) in enumerate(msgs):
                if msg is None:
                    msg = Clock()
                    msg.clock.sec, msg.clock.nanosec = 100 + i, 5 * i
                data = serialize_message(msg)
                w.write(topic, data, t + k, msg_type=typ)
                written.append((topic, typ, t + k, data))

    # metadata.yaml: rosbag2 v9, counts match
    md = metadata(out)
    assert md["version"] == 9 and md["storage_identifier"] == "mcap" and md["ros_distro"] == "jazzy"
    assert md["message_count"] == len(written) == 180
    assert md["relative_file_paths"] == ["rt_0.mcap"] and md["files"][0]["message_count"] == 180
    assert md["starting_time"]["nanoseconds_since_epoch"] == T0
    assert md["duration"]["nanoseconds"] == written[-1][2] - T0
    assert md["compression_format"] == "" and md["compression_mode"] == ""
    by_topic = {t["topic_metadata"]["name"]: t for t in md["topics_with_message_count"]}
    assert {k: v["message_count"] for k, v in by_topic.items()} == {BEARINGS_TOPIC: 60, "/chatter": 60, "/clock": 60}
    tm = by_topic[BEARINGS_TOPIC]["topic_metadata"]
    assert tm["type"] == BEARINGS and tm["serialization_format"] == "cdr"
    assert tm["type_description_hash"] == type_hash(BEARINGS) and tm["type_description_hash"].startswith("RIHS01_")
    assert tm["offered_qos_profiles"][0]["reliability"] == "reliable"

    # our reader: same payloads, log-time order
    got = list(iter_messages(out))
    assert got == written
    info = bag_info(out)
    assert info["finalized"] and info["message_count"] == 180 and not info["truncated"]
    assert info["topics"]["/clock"] == {**info["topics"]["/clock"], "type": "rosgraph_msgs/msg/Clock", "count": 60}

    # rosbags (AnyReader checks the type hashes against the schemas too)
    rb = read_rosbags(out)
    assert [(t, ty, ts) for t, ty, ts, _, _ in rb] == [(t, ty, ts) for t, ty, ts, _ in written]
    for (topic, _, _, dec, dec2), (_, _, _, data) in zip(rb, written):
        if topic == BEARINGS_TOPIC:
            ref = deserialize_message(data, Bearings)
            for d in (dec, dec2):
                assert (d.step, d.episode, d.header.frame_id) == (ref.step, ref.episode, ref.header.frame_id)
                assert d.header.stamp.sec == ref.header.stamp.sec and d.beam_angle == ref.beam_angle
                assert list(d.bearings[:2]) == list(ref.bearings[:2]) and d.bearings[2] != d.bearings[2]
        elif topic == "/chatter":
            assert dec.data == dec2.data == deserialize_message(data, String).data
        else:
            ref = deserialize_message(data, Clock)
            assert (dec.clock.sec, dec.clock.nanosec) == (ref.clock.sec, ref.clock.nanosec)

    # mcap's own reader: profile/encodings/channel metadata as rosbag2 writes them, decoded fields equal
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    mcap_file = out / "rt_0.mcap"
    with open(mcap_file, "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        assert {s.name for s in summary.schemas.values()} == {BEARINGS, "std_msgs/msg/String", "rosgraph_msgs/msg/Clock"}
        for ch in summary.channels.values():
            assert ch.message_encoding == "cdr"
            assert set(ch.metadata) >= {"offered_qos_profiles", "topic_type_hash"}
            assert yaml.safe_load(ch.metadata["offered_qos_profiles"])[0]["durability"] == "volatile"
        assert summary.statistics.message_count == 180
    schema_text = next(s.data.decode() for s in summary.schemas.values() if s.name == BEARINGS)
    assert schema_text == message_definition(BEARINGS)
    assert "\n" + "=" * 80 + "\nMSG: std_msgs/Header\n" in schema_text
    assert "\nMSG: builtin_interfaces/Time\n" in schema_text
    with open(mcap_file, "rb") as f:
        decoded = list(make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(log_time_order=True))
    assert len(decoded) == 180
    for (_, channel, message, ros_msg), (topic, _, t, data) in zip(decoded, written):
        assert channel.topic == topic and message.log_time == t and bytes(message.data) == data
        if topic == BEARINGS_TOPIC:
            ref = deserialize_message(data, Bearings)
            assert (ros_msg.step, ros_msg.header.frame_id) == (ref.step, "jammer_0/body")
            assert list(ros_msg.bearings[:2]) == list(ref.bearings[:2])
        elif topic == "/chatter":
            assert ros_msg.data == deserialize_message(data, String).data
        else:
            assert ros_msg.clock.sec == deserialize_message(data, Clock).clock.sec


def test_iter_messages_log_time_order_and_topic_filter(tmp_path):
    out = tmp_path / "order"
    with BagWriter(out, chunk_size=300) as w:
        times = [5, 1, 9, 3, 7, 2, 8, 0, 6, 4] * 3
        for k, t in enumerate(times):
            w.write("/a" if k % 2 else "/b", serialize_message(String(data=str(k))), T0 + t * 1000 + k,
                    msg_type="std_msgs/String")
    got = list(iter_messages(out))
    assert [t for _, _, t, _ in got] == sorted(T0 + t * 1000 + k for k, t in enumerate(times))
    only_a = list(iter_messages(out, topics=["/a"]))
    assert len(only_a) == 15 and {t for t, *_ in only_a} == {"/a"}


# =================================================================================================
# (2) split by size
# =================================================================================================
def test_split_by_size(tmp_path):
    out = tmp_path / "split"
    n = 600
    with BagWriter(out, max_bag_size_bytes=6000, chunk_size=1000) as w:
        for i in range(n):
            w.write(BEARINGS_TOPIC, serialize_message(bearings(i)), T0 + i * 1_000_000, msg_type=BEARINGS)
            if i == 300:  # metadata.yaml already describes every completed file
                mid = metadata(out)
                assert len(mid["files"]) >= 1 and mid["message_count"] == sum(f["message_count"] for f in mid["files"])
                assert 0 < mid["message_count"] <= 300
    md = metadata(out)
    files = {p.name for p in out.glob("*.mcap")}
    assert len(files) >= 3
    assert set(md["relative_file_paths"]) == files and [f["path"] for f in md["files"]] == md["relative_file_paths"]
    assert md["relative_file_paths"] == [f"split_{i}.mcap" for i in range(len(files))]
    assert md["message_count"] == n == sum(f["message_count"] for f in md["files"])
    assert md["topics_with_message_count"][0]["message_count"] == n
    starts = [f["starting_time"]["nanoseconds_since_epoch"] for f in md["files"]]
    assert starts == sorted(starts) and starts[0] == T0
    info = bag_info(out)
    assert info["finalized"] and all(f["finalized"] for f in info["files"])
    assert [f["message_count"] for f in info["files"]] == [f["message_count"] for f in md["files"]]
    assert steps_of(out) == list(range(n))
    rb = read_rosbags(out)
    assert [d.step for _, _, _, d, _ in rb] == list(range(n))


# =================================================================================================
# unfinalized / truncated bags, recovery (offline: a writer that is never closed)
# =================================================================================================
def test_unfinalized_truncated_bag_reads_and_recovers(tmp_path):
    src = tmp_path / "live"
    w = BagWriter(src, chunk_size=1200)
    for i in range(400):
        w.write(BEARINGS_TOPIC, serialize_message(bearings(i)), T0 + i * 5_000_000, msg_type=BEARINGS)
    mcap = src / "live_0.mcap"
    size = mcap.stat().st_size
    assert size > 3000
    for cut in (size, size - 1, size // 2, size // 3 + 7):
        d = tmp_path / f"cut{cut}"
        d.mkdir()
        shutil.copy(src / "metadata.yaml", d)
        (d / "live_0.mcap").write_bytes(mcap.read_bytes()[:cut])
        info = bag_info(d)
        assert not info["finalized"] and not info["files"][0]["finalized"]
        it = iter_messages(d)
        steps = [deserialize_message(data, Bearings).step for _, _, _, data in it]
        assert len(steps) > 0 and steps == list(range(len(steps)))
        assert it.truncated == (cut != size) and (it.dropped_bytes > 0) == (cut != size)
        assert it.message_count == len(steps) == info["message_count"]
        result = recover(d)
        assert result["message_count"] == len(steps) and not result["already_finalized"]
        assert bag_info(d)["finalized"] and metadata(d)["message_count"] == len(steps)
        assert [x[3].step for x in read_rosbags(d)] == steps
        assert recover(d)["already_finalized"]
    w.close()


def test_unfinalized_split_bag_recovers_every_file(tmp_path):
    live = tmp_path / "live"
    w = BagWriter(live, max_bag_size_bytes=4000, chunk_size=800)
    for i in range(500):
        w.write(BEARINGS_TOPIC, serialize_message(bearings(i)), T0 + i * 1000, msg_type=BEARINGS)
    snap = tmp_path / "snap"
    shutil.copytree(live, snap)  # what a SIGKILL would leave: the last file unlisted and unfinished
    w.close()
    md = metadata(snap)
    on_disk = sorted((p.name for p in snap.glob("*.mcap")), key=lambda n: int(n[5:-5]))
    assert len(md["relative_file_paths"]) == len(on_disk) - 1 >= 2
    info = bag_info(snap)
    assert not info["finalized"] and info["unlisted_files"] == [on_disk[-1]]
    steps = steps_of(snap)
    assert steps == list(range(len(steps))) and len(steps) > md["message_count"]
    recover(snap)
    md = metadata(snap)
    assert md["relative_file_paths"] == on_disk and md["message_count"] == len(steps)
    assert [x[3].step for x in read_rosbags(snap)] == steps


# =================================================================================================
# (6) errors
# =================================================================================================
def test_errors_are_bag_errors(tmp_path):
    with pytest.raises(BagError) as e:
        bag_info(tmp_path / "nope")
    assert isinstance(e.value, ValueError) and e.value.path == str(tmp_path / "nope")
    with pytest.raises(BagError):
        iter_messages(tmp_path / "nope")

    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "notes.txt").write_text("hello")
    with pytest.raises(BagError, match="not a rosbag2 bag"):
        bag_info(empty)
    with pytest.raises(BagError):
        recover(empty)

    garbage = tmp_path / "garbage"
    garbage.mkdir()
    (garbage / "garbage_0.mcap").write_bytes(b"this is not an mcap file at all" * 20)
    with pytest.raises(BagError, match="not an MCAP file"):
        bag_info(garbage)

    # a finalized bag whose chunk data got damaged
    good = tmp_path / "good"
    with BagWriter(good, chunk_size=4000) as w:
        for i in range(200):
            w.write(BEARINGS_TOPIC, serialize_message(bearings(i)), T0 + i, msg_type=BEARINGS)
    bad = tmp_path / "bad"
    shutil.copytree(good, bad)
    f = bad / "good_0.mcap"
    data = bytearray(f.read_bytes())
    for k in range(200, 260):  # inside the first chunk (header and schema records are < 200 bytes... in-chunk)
        data[k] ^= 0x5A
    f.write_bytes(bytes(data))
    with pytest.raises(BagError) as e:
        list(iter_messages(bad))
    assert "corrupt" in str(e.value) and str(bad) in e.value.path

    # metadata.yaml naming a file that is not there
    missing = tmp_path / "missing"
    shutil.copytree(good, missing)
    (missing / "good_0.mcap").unlink()
    with pytest.raises(BagError, match="missing"):
        bag_info(missing)

    # the writer refuses a non-empty directory
    with pytest.raises(BagError, match="not empty"):
        BagWriter(good)
    with pytest.raises(BagError, match="no .msg"):
        BagWriter(tmp_path / "w").add_topic("/x", "no_such_pkg/msg/Nothing")


def test_cli_info_and_recover(tmp_path, capsys):
    import argparse

    from jam_bag.cli import add_bag_commands
    parser = argparse.ArgumentParser()
    add_bag_commands(parser.add_subparsers(dest="command", required=True))
    live = tmp_path / "live"
    w = BagWriter(live, chunk_size=500)
    for i in range(50):
        w.write(BEARINGS_TOPIC, serialize_message(bearings(i)), T0 + i, msg_type=BEARINGS)
    out = tmp_path / "cli"
    shutil.copytree(live, out)  # a snapshot of a bag still being written: unfinalized
    w.close()
    run = lambda *a: (lambda ns: ns.func(ns))(parser.parse_args(list(a)))  # noqa: E731
    assert run("bag", "info", str(out), "--json") == 0
    info = json.loads(capsys.readouterr().out)
    assert info["finalized"] is False and 0 < info["message_count"] <= 50
    assert run("bag", "recover", str(out)) == 0
    assert "recovered" in capsys.readouterr().out
    assert run("bag", "info", str(out)) == 0
    text = capsys.readouterr().out
    assert "Status:            finalized" in text and BEARINGS_TOPIC in text
    assert run("bag", "info", str(tmp_path / "nope")) == 1
    assert "nope" in capsys.readouterr().err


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


def _recorded(out: Path) -> int:
    """Messages readable so far in a bag being recorded (0 while it is still being created)."""
    try:
        return bag_info(out)["message_count"]
    except BagError:
        return 0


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
        wait_for(lambda: _recorded(out) >= 300, 30,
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
def test_recorder_sigkill_keeps_completed_chunks_and_recovers(tmp_path):
    env = ros_env()
    out = tmp_path / "killed"
    with processes() as procs:
        rec, pub = _start_recording(procs, tmp_path, env, out, 2048)
        wait_for(lambda: _recorded(out) >= 150, 30,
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

    def call(self, srv_type, name, request, timeout=10.0):
        client = self.node.create_client(srv_type, name)
        assert client.wait_for_service(timeout_sec=timeout), f"service {name} not available"
        fut = client.call_async(request)
        deadline = time.monotonic() + timeout
        while not fut.done() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert fut.done(), f"no response from {name}"
        return fut.result()

    def close(self):
        self.executor.shutdown(timeout_sec=2)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)
        self.thread.join(2)


@pytest.mark.ros
def test_player_rate_order_topics_clock_and_pause(tmp_path):
    src = tmp_path / "to_play"
    spacing = 50_000_000
    with BagWriter(src) as w:
        for i in range(20):
            w.write(BEARINGS_TOPIC, serialize_message(bearings(i)), T0 + i * spacing, msg_type=BEARINGS)
            w.write("/other", serialize_message(String(data=f"o{i}")), T0 + i * spacing + 1, msg_type="std_msgs/String")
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


# =================================================================================================
# schemas and hashes from rosbags' type system; unfinished bags read in log-time order
# =================================================================================================
SYSTEM_TYPES = ["jam_interfaces/msg/" + n for n in ("Bearings", "BeamCommand", "BeamState", "DecisionRecord",
                                                    "JamStatus", "EpisodeEvent", "GroundTruth")] + [
    "rosgraph_msgs/msg/Clock", "visualization_msgs/msg/MarkerArray", "std_msgs/msg/String"]


@pytest.mark.parametrize("type_name", SYSTEM_TYPES)
def test_type_hash_and_schema_agree_with_rosidl(type_name):
    """The hash is what rosidl generated for the installed type (and what publishers announce), and
    the schema text alone gives it back to an independent reader."""
    from ament_index_python.packages import get_package_share_directory
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    pkg, sub, name = type_name.split("/")
    generated = json.loads((Path(get_package_share_directory(pkg)) / sub / f"{name}.json").read_text())
    assert type_hash(type_name) == next(h["hash_string"] for h in generated["type_hashes"]
                                        if h["type_name"] == type_name)
    store = get_typestore(Stores.EMPTY)
    text = message_definition(type_name)
    for block in text.split("=" * 80 + "\n"):
        head, _, body = block.partition("\n")
        own = head.startswith("MSG: ")
        sub_name = head[5:].replace("/", "/msg/") if own else type_name
        store.register(get_types_from_msg(body if own else block, sub_name))
    assert store.hash_rihs01(type_name) == type_hash(type_name)


def test_unfinished_bag_reads_in_log_time_order(tmp_path):
    """Chunk by chunk, across split files, with chunks that overlap in time: the order of a bag its
    writer never closed is the order of the same bag finalized."""
    live = tmp_path / "live"
    w = BagWriter(live, max_bag_size_bytes=3000, chunk_size=400)
    times = [(k * 7919) % 1000 for k in range(600)]  # a permutation: every chunk spans the whole range
    for k, t in enumerate(times):
        w.write("/a" if k % 3 else "/b", serialize_message(String(data=str(k))), T0 + t * 1000 + k % 5,
                msg_type="std_msgs/msg/String")
    snap = tmp_path / "snap"
    shutil.copytree(live, snap)
    w.close()
    it = iter_messages(snap)
    got = list(it)
    assert not it.finalized and len(got) == it.message_count > 300 and len(list(snap.glob("*.mcap"))) >= 3
    assert [t for _, _, t, _ in got] == sorted(t for _, _, t, _ in got)
    readable = set(got)  # the finalized bag holds these and the messages written after the snapshot
    assert got == [m for m in iter_messages(live) if m in readable]
    only_b = list(iter_messages(snap, ["/b"]))
    assert {t for t, *_ in only_b} == {"/b"} and only_b == [m for m in got if m[0] == "/b"]


# =================================================================================================
# the nodes' parameters are typed, checked and read-only; the recorder stamps with the node clock
# =================================================================================================
@pytest.mark.ros
@pytest.mark.parametrize("bad", ["max_bag_size:=-1", "chunk_size:=big", "flush_interval:=true"])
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
            result = listener.call(SetParameters, "/recorder/set_parameters", request).results[0]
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
