"""BagWriter: a bag directory (metadata.yaml version 9 + <name>_<i>.mcap) as rosbag2's MCAP storage
writes it, with mcap's Writer.  By hand, as mcap lacks them: the split into a new file at a size,
metadata.yaml rewritten whenever a file is complete, and each completed chunk handed to the OS at
once, so that a process killed with SIGKILL leaves all of them readable.  Also BagError and the
metadata.yaml helpers the readers share."""
from __future__ import annotations

import os
from contextlib import AbstractContextManager
from importlib.metadata import version
from pathlib import Path
from typing import Optional, Sequence

import yaml
from mcap.writer import CompressionType, Writer
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import ReaderError
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos

from .msgtypes import message_definition, normalize_type, type_hash

DEFAULT_CHUNK_SIZE = 768 * 1024  # rosbag2's MCAP plugin default
LIBRARY = f"jam_bag (mcap {version('mcap')})"
METADATA_FILE = "metadata.yaml"
# A publisher the recorder lost and found again: a std_msgs/String of JSON {topic, node, from_ns, to_ns}
# on GAP_TOPIC at the time it came back, and the list of all of them in custom_data[GAPS_KEY].
GAP_TOPIC = "/recorder/gap"
GAPS_KEY = "recorder.gaps"
_INFINITE = QosTime(9223372036, 854775807)
# The offer a Fast DDS publisher with default QoS reports (what `ros2 bag record` stores for it).
DEFAULT_QOS = Qos(QosHistory.UNKNOWN, 0, QosReliability.RELIABLE, QosDurability.VOLATILE, _INFINITE, _INFINITE,
                  QosLiveliness.AUTOMATIC, _INFINITE, False)


class BagError(ValueError):
    """A bag (directory or file) is missing, not a bag, corrupt or cannot be written."""

    def __init__(self, path, message: str):
        self.path, self.reason = str(path), message
        super().__init__(f"{self.path}: {message}")


def qos_dicts(profiles) -> list[dict]:
    """Offered QoS profiles (Qos objects, v9 dicts, or a v4..v9 YAML string) as v9 dicts; [] if unreadable."""
    try:
        return dump_qos_v9(list(profiles) if profiles and isinstance(profiles[0], Qos) else parse_qos(profiles or []))
    except (ReaderError, KeyError, TypeError, AttributeError):
        return []


def build_metadata(files: Sequence[dict], topics: dict, custom_data: Optional[dict] = None) -> dict:
    """metadata.yaml's content from files and topics as bag_info() lists them (files: path, message_count,
    start_ns, end_ns; topics: {name: type, count, serialization_format, offered_qos_profiles as v9
    dicts, type_description_hash})."""
    used = [f for f in files if f["message_count"]]
    start = min((f["start_ns"] for f in used), default=0)
    end = max((f["end_ns"] for f in used), default=start)
    return {"rosbag2_bagfile_information": {
        "version": 9, "storage_identifier": "mcap", "duration": {"nanoseconds": end - start},
        "starting_time": {"nanoseconds_since_epoch": start}, "message_count": sum(f["message_count"] for f in files),
        "topics_with_message_count": [{"topic_metadata": {
            "name": name, "type": t["type"], "serialization_format": t["serialization_format"] or "cdr",
            "offered_qos_profiles": t["offered_qos_profiles"] or qos_dicts([DEFAULT_QOS]),
            "type_description_hash": t["type_description_hash"]}, "message_count": t["count"]}
            for name, t in topics.items()],
        "compression_format": "", "compression_mode": "", "relative_file_paths": [f["path"] for f in files],
        "files": [{"path": f["path"], "starting_time": {"nanoseconds_since_epoch": f["start_ns"] or 0},
                   "duration": {"nanoseconds": (f["end_ns"] or 0) - (f["start_ns"] or 0)},
                   "message_count": f["message_count"]} for f in files],
        "custom_data": custom_data or None, "ros_distro": "jazzy",
    }}


def write_metadata(directory: Path, metadata: dict) -> None:
    """Replace <directory>/metadata.yaml atomically: a reader never sees half a file."""
    path = Path(directory) / METADATA_FILE
    tmp = path.with_name(METADATA_FILE + ".tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(yaml.safe_dump(metadata, sort_keys=False))
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


class BagWriter(AbstractContextManager):
    """Write a bag directory; it must not exist yet, or be empty.

    >>> with BagWriter("bags/run1") as w:
    ...     w.write("/chatter", cdr_bytes, log_time_ns, msg_type="std_msgs/msg/String")
    """

    def __init__(self, directory, max_bag_size_bytes: Optional[int] = None, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 compression: Optional[str] = "zstd", custom_data: Optional[dict] = None):
        self.directory = Path(directory)
        if self.directory.exists() and (not self.directory.is_dir() or any(self.directory.iterdir())):
            raise BagError(self.directory, "output directory already exists and is not empty")
        if compression not in (None, "none", "zstd", "lz4") or not int(chunk_size) > 0:
            raise ValueError(f"need compression none, zstd or lz4 and chunk_size > 0, not {compression}, {chunk_size}")
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise BagError(self.directory, f"cannot create the bag directory: {err}") from None
        self.max_bag_size, self.chunk_size = int(max_bag_size_bytes or 0), int(chunk_size)
        self._compression = CompressionType[(compression or "none").upper()]
        self.custom_data = dict(custom_data or {})
        self._topics: dict[str, dict] = {}  # as build_metadata takes them (count: in completed files)
        self._files: list[dict] = []  # completed files, likewise
        self._stream = None  # the .mcap file being written, and its mcap Writer, ids and counts
        self._open_file()

    @property
    def closed(self) -> bool:
        return self._stream is None

    def counts(self) -> dict[str, int]:
        """Messages written so far, per topic."""
        return {name: t["count"] + self._counts.get(name, 0) for name, t in self._topics.items()}

    @property
    def file_paths(self) -> list[Path]:
        return [self.directory / f["path"] for f in self._files] + ([self._path] if self._stream else [])

    def add_topic(self, topic: str, msg_type: str, offered_qos_profiles: Optional[Sequence[Qos]] = None,
                  definition: Optional[str] = None) -> None:
        """Declare a topic (CDR messages).  definition=None builds the ros2msg schema and the type hash
        from the installed .msg files (BagError if they are missing); definition='' stores no schema."""
        self._check_open()
        full = normalize_type(msg_type)
        if topic in self._topics:
            if self._topics[topic]["type"] != full:
                raise BagError(self.directory, f"topic {topic} has type {self._topics[topic]['type']}, not {full}")
            return
        if definition is None:
            try:
                definition = message_definition(full)
            except LookupError as err:
                raise BagError(self.directory, f"topic {topic}: {err}") from None
        self._topics[topic] = {"type": full, "count": 0, "serialization_format": "cdr", "definition": definition,
                               "offered_qos_profiles": qos_dicts(list(offered_qos_profiles or [DEFAULT_QOS])),
                               "type_description_hash": type_hash(full) if definition else ""}
        self._register(topic)

    def write(self, topic: str, data, log_time_ns: int, publish_time_ns: Optional[int] = None,
              msg_type: Optional[str] = None) -> None:
        """Append one serialized (CDR) message; msg_type declares the topic on first use."""
        self._check_open()
        if topic not in self._topics:
            if msg_type is None:
                raise BagError(self.directory, f"unknown topic {topic}: call add_topic() or pass msg_type")
            self.add_topic(topic, msg_type)
        t = int(log_time_ns)
        self._writer.add_message(self._channel_ids[topic], t, bytes(data),
                                 t if publish_time_ns is None else int(publish_time_ns), self._counts[topic] & 0xFFFFFFFF)
        self._stream.flush()  # a chunk the writer has just completed reaches the OS now: SIGKILL keeps it
        self._counts[topic] += 1
        self._start, self._end = min(self._start, t), max(self._end, t)
        if self.max_bag_size and self._stream.tell() >= self.max_bag_size:
            self.split()

    def flush(self) -> None:
        """End the chunk in progress now (it becomes crash-safe), even if it is not full."""
        self._check_open()
        self._writer.flush()

    def split(self) -> None:
        """Complete the current file and continue in a new one."""
        self._check_open()
        self._finish_file()
        self._open_file()

    def close(self) -> dict:
        """Finalize: MCAP summary and footer, then metadata.yaml.  Returns the metadata."""
        if self._stream is not None:
            self._finish_file()
            write_metadata(self.directory, self._metadata())
        return self._metadata()

    def __exit__(self, *exc) -> None:
        self.close()

    def _check_open(self) -> None:
        if self._stream is None:
            raise BagError(self.directory, "bag writer is closed")

    def _open_file(self) -> None:
        self._path = self.directory / f"{self.directory.name}_{len(self._files)}.mcap"
        try:
            self._stream = open(self._path, "xb")
        except OSError as err:
            raise BagError(self._path, f"cannot create: {err}") from None
        self._writer = Writer(self._stream, chunk_size=self.chunk_size, compression=self._compression)
        self._writer.start(profile="ros2", library=LIBRARY)
        self._schema_ids, self._channel_ids, self._counts = {}, {}, {}
        self._start, self._end = 2**63, -1
        for topic in self._topics:
            self._register(topic)
        write_metadata(self.directory, self._metadata())

    def _register(self, name: str) -> None:
        t = self._topics[name]
        if t["type"] not in self._schema_ids:
            self._schema_ids[t["type"]] = self._writer.register_schema(
                t["type"], "ros2msg" if t["definition"] else "", t["definition"].encode())
        qos = yaml.safe_dump(t["offered_qos_profiles"], sort_keys=False)  # as rosbag2 stores it
        self._channel_ids[name] = self._writer.register_channel(name, t["serialization_format"], self._schema_ids[
            t["type"]], {"offered_qos_profiles": qos, "topic_type_hash": t["type_description_hash"]})
        self._counts[name] = 0

    def _finish_file(self) -> None:
        count = sum(self._counts.values())
        self._files.append({"path": self._path.name, "message_count": count, "start_ns": self._start if count else None,
                            "end_ns": self._end if count else None})
        for name, n in self._counts.items():
            self._topics[name]["count"] += n
        self._counts = {}
        # rosbag2's MCAP storage keeps the bag's metadata in each file too (for `ros2 bag reindex`)
        self._writer.add_metadata("rosbag2", {"serialized_metadata": yaml.safe_dump(
            self._metadata()["rosbag2_bagfile_information"], sort_keys=False)})
        self._writer.finish()
        self._stream.close()
        self._stream = None

    def _metadata(self) -> dict:
        return build_metadata(self._files, self._topics, self.custom_data)
