"""Bag tooling offline: BagWriter / readers / recover, schemas and hashes, `jam bag`. The recorder and
player nodes as real processes: tests/test_bag_nodes.py.

Independent readers check the output: `rosbags` (AnyReader, Jazzy typestore) and mcap's own
ROS 2 reader (mcap_ros2)."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import yaml

from jam_bag import (BagError, BagWriter, bag_info, iter_messages, message_definition,
                     recover, type_hash)

rclpy = pytest.importorskip("rclpy")
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402

from bagutil import BEARINGS, BEARINGS_TOPIC, T0, bearings, metadata, read_rosbags, steps_of  # noqa: E402
from jam_interfaces.msg import Bearings  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from std_msgs.msg import String  # noqa: E402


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
        cut_bytes = (d / "live_0.mcap").read_bytes()
        result = recover(d)
        assert result["message_count"] == len(steps) and not result["already_finalized"]
        # nothing is destroyed: the file as it was stays beside the recovered one
        assert result["kept"] == ["live_0.mcap.unrecovered"] and (d / "live_0.mcap.unrecovered").read_bytes() == cut_bytes
        assert bag_info(d)["finalized"] and metadata(d)["message_count"] == len(steps)
        assert [x[3].step for x in read_rosbags(d)] == steps
        assert recover(d)["already_finalized"]
    w.close()


def test_unfinalized_split_bag_recovers_every_file(tmp_path):
    live = tmp_path / "live"
    w = BagWriter(live, max_bag_size_bytes=4000, chunk_size=800)
    i, files = 0, 0
    # 500 messages or more, until the newest (unfinished) file holds one: the sizes vary from run to
    # run (CDR padding bytes are not set, so compression differs) and a split may just have happened
    while i < 500 or len(w.file_paths) != files:
        files = len(w.file_paths)
        w.write(BEARINGS_TOPIC, serialize_message(bearings(i)), T0 + i * 1000, msg_type=BEARINGS)
        i += 1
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
    # a lone file: finalized when it has summary and footer (the walkthrough saw NOT finalized), read whole
    lone = out / "live_0.mcap"
    assert run("bag", "info", str(lone)) == 0
    assert "Status:            finalized (a lone .mcap file" in capsys.readouterr().out
    assert len(list(iter_messages(lone))) == bag_info(out)["message_count"]
    (tmp_path / "cut.mcap").write_bytes(lone.read_bytes()[:-40])
    assert not bag_info(tmp_path / "cut.mcap")["finalized"]
    assert run("bag", "info", str(tmp_path / "cut.mcap")) == 0  # recover takes the bag's directory, not a file
    assert "`jam bag recover` on its bag directory finalizes it" in capsys.readouterr().out
    assert run("bag", "info", str(tmp_path / "nope")) == 1
    assert "nope" in capsys.readouterr().err


@pytest.mark.parametrize("damage", ["rosbag2_bagfile_information: {{{", "- not a mapping", "\x00\xff"],
                         ids=["bad-yaml", "no-mapping", "not-text"])
def test_recover_rebuilds_an_unreadable_metadata_yaml_from_the_files(tmp_path, damage):
    """A metadata.yaml an editor or a full disk spoiled: reading says what rebuilds it, and recover
    writes it anew from the .mcap files (the spoiled one kept beside), losing no message."""
    bag = tmp_path / "bag"
    with BagWriter(bag, chunk_size=500) as w:
        for i in range(50):
            w.write(BEARINGS_TOPIC, serialize_message(bearings(i)), T0 + i, msg_type=BEARINGS)
    (bag / "metadata.yaml").write_bytes(damage.encode("latin-1"))
    with pytest.raises(BagError, match="jam bag recover rebuilds it"):
        bag_info(bag)
    done = recover(bag)
    assert done["metadata_rebuilt"] and done["message_count"] == 50
    assert (bag / "metadata.yaml.unrecovered").read_bytes() == damage.encode("latin-1")
    info = bag_info(bag)
    assert info["finalized"] and info["topics"][BEARINGS_TOPIC]["count"] == 50
    assert [t for _, _, t, _ in iter_messages(bag)] == [T0 + i for i in range(50)]


def test_cli_play_refuses_absent_topics_and_a_missing_player_up_front(tmp_path, capsys, monkeypatch):
    """--subprocess asks for the player process: without the installed executable that is an error
    naming the fix, not a silent fall-back to playing in this process."""
    import argparse

    import jam_bag.cli as bag_cli
    parser = argparse.ArgumentParser()
    bag_cli.add_bag_commands(parser.add_subparsers(dest="command", required=True))
    with BagWriter(tmp_path / "bag") as w:
        w.write(BEARINGS_TOPIC, serialize_message(bearings(0)), T0, msg_type=BEARINGS)
    # --topics that the bag does not hold: all of them is an error before anything is played
    assert bag_cli.cmd_bag_play(parser.parse_args(["bag", "play", str(tmp_path / "bag"), "--topics", "/nosuch"])) == 1
    assert "none of them is in the bag (/nosuch)" in capsys.readouterr().err
    monkeypatch.setattr(bag_cli, "_installed_player", lambda: None)
    ns = parser.parse_args(["bag", "play", str(tmp_path / "bag"), "--topics", BEARINGS_TOPIC.lstrip("/"), "--subprocess"])
    assert ns.func(ns) == 1 and "--subprocess needs" in capsys.readouterr().err  # a name without its slash is found
    monkeypatch.setattr(bag_cli, "_installed_player", lambda: None)  # as on a machine without the colcon install
    ns = parser.parse_args(["bag", "play", str(tmp_path / "bag"), "--subprocess"])
    assert ns.func(ns) == 1
    assert "--subprocess needs the installed player" in capsys.readouterr().err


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
