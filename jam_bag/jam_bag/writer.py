"""BagWriter: a bag directory (metadata.yaml + <name>_<i>.mcap) as rosbag2's MCAP storage writes it,
with mcap's Writer.  By hand, as mcap lacks them: the split into a new file at a size, metadata.yaml
rewritten whenever a file is complete, and each completed chunk handed to the OS at once, so that a
process killed with SIGKILL leaves all of them readable."""
from __future__ import annotations

from importlib.metadata import version
from pathlib import Path
from typing import Optional, Sequence

import yaml
from mcap.writer import CompressionType, Writer
from rosbags.interfaces import Qos

from .metadata import DEFAULT_QOS, BagError, build_metadata, file_information, qos_dicts, write_metadata
from .msgtypes import message_definition, normalize_type, type_hash

DEFAULT_CHUNK_SIZE = 768 * 1024  # rosbag2's MCAP plugin default
LIBRARY = f"jam_bag (mcap {version('mcap')})"


class BagWriter:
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
        self._topics: dict[str, dict] = {}  # as metadata.yaml lists them (count: in completed files)
        self._files: list[dict] = []  # completed files, as metadata.yaml lists them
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
        self._topics[topic] = {"name": topic, "type": full, "serialization_format": "cdr", "count": 0,
                               "offered_qos_profiles": list(offered_qos_profiles or [DEFAULT_QOS]),
                               "type_description_hash": type_hash(full) if definition else "", "definition": definition}
        self._register(self._topics[topic])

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

    def __enter__(self) -> "BagWriter":
        return self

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
        for topic in self._topics.values():
            self._register(topic)
        write_metadata(self.directory, self._metadata())

    def _register(self, topic: dict) -> None:
        name, type_name, definition = topic["name"], topic["type"], topic["definition"]
        if type_name not in self._schema_ids:
            self._schema_ids[type_name] = self._writer.register_schema(type_name, "ros2msg" if definition else "",
                                                                       definition.encode())
        qos = yaml.safe_dump(qos_dicts(topic["offered_qos_profiles"]), sort_keys=False)  # as rosbag2 stores it
        self._channel_ids[name] = self._writer.register_channel(name, topic["serialization_format"], self._schema_ids[
            type_name], {"offered_qos_profiles": qos, "topic_type_hash": topic["type_description_hash"]})
        self._counts[name] = 0

    def _finish_file(self) -> None:
        count = sum(self._counts.values())
        times = (self._start, self._end) if count else (None, None)
        self._files.append(file_information(self._path.name, *times, count))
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
        return build_metadata(self._files, list(self._topics.values()), self.custom_data)
