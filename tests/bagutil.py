"""Bags for the bag tests (tests/test_bag.py, tests/test_bag_nodes.py, the dataset tests): a Bearings
message, a writer of messages in order, and readers independent of jam_bag (rosbags' AnyReader with
the bag's own schemas, metadata.yaml)."""
from __future__ import annotations

from pathlib import Path

import yaml
from rclpy.serialization import deserialize_message, serialize_message

from jam_bag import bag_schemas, iter_messages
from jam_interfaces.msg import Bearings

T0 = 1_700_000_000_000_000_000
BEARINGS = "jam_interfaces/msg/Bearings"
BEARINGS_TOPIC = "/jammer_0/bearings"


def in_order(writer, spacing_ns: int = 1000):
    """put(topic, type name, message): serialized into ``writer`` (a BagWriter), each message
    ``spacing_ns`` after the one before."""
    t = 0

    def put(topic: str, type_name: str, msg) -> None:
        nonlocal t
        t += spacing_ns
        writer.write(topic, serialize_message(msg), t, msg_type=type_name)
    return put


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
