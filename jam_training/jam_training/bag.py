"""rosbag2-compatible bags (metadata.yaml + MCAP, CDR payloads, ros2msg schemas) without rosbag2.

Usable offline: this module never imports rclpy (the recorder/player nodes do).

Writing
    ``BagWriter(directory, max_bag_size_bytes=None, chunk_size=...)`` writes a rosbag2 bag directory
    the way rosbag2 (Jazzy, metadata version 9) with its MCAP storage plugin does: ``metadata.yaml``
    and ``<name>_<i>.mcap`` files (profile ``ros2``, schema encoding ``ros2msg``, message encoding
    ``cdr``, channel metadata ``offered_qos_profiles`` + ``topic_type_hash``).  Data goes out in
    chunks; every completed chunk is handed to the OS at once (unbuffered file), so a process killed
    with SIGKILL leaves all completed chunks readable.  With ``max_bag_size_bytes`` the bag is split
    into a new file when the current one reaches that size, and ``metadata.yaml`` is rewritten each
    time a file is completed.  ``close()`` writes the MCAP summary/footer and the final metadata.

Reading
    ``bag_info(path)``, ``iter_messages(path, topics=None)`` (log-time order; works on finalized and
    on unfinalized/truncated bags - an incomplete last record is dropped and counted),
    ``recover(path)`` (rewrites unfinalized files into finalized ones, keeping every complete chunk,
    and writes metadata.yaml so that rosbag2 / rosbags / Foxglove read the bag).
    Every problem with the input is a ``BagError`` (a ``ValueError``) naming the path.
"""
from __future__ import annotations

import heapq
import io
import os
import re
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, Iterable, Iterator, List, Optional, Sequence, Tuple

import yaml

__all__ = [
    "BagError", "BagWriter", "MessageIterator", "bag_info", "iter_messages", "recover",
    "message_definition", "type_hash", "normalize_type", "default_qos_profile", "qos_profile_to_dict",
    "qos_profiles_to_yaml", "parse_qos_profiles", "bag_schemas", "format_info",
]

METADATA_FILE = "metadata.yaml"
METADATA_VERSION = 9
ROS_DISTRO = "jazzy"
DEFAULT_CHUNK_SIZE = 768 * 1024  # rosbag2's MCAP plugin default
MCAP_MAGIC = b"\x89MCAP0\r\n"
_DEP_SEPARATOR = "=" * 80

# MCAP opcodes
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
_OP_MESSAGE_INDEX, _OP_CHUNK_INDEX, _OP_ATTACHMENT, _OP_ATTACHMENT_INDEX = 0x07, 0x08, 0x09, 0x0A
_OP_STATISTICS, _OP_METADATA, _OP_METADATA_INDEX, _OP_SUMMARY_OFFSET, _OP_DATA_END = 0x0B, 0x0C, 0x0D, 0x0E, 0x0F
_RECORD_PREFIX = struct.Struct("<BQ")
_FOOTER_LEN = 1 + 8 + 20 + 8  # footer record (opcode, length, 2 offsets, crc) + closing magic
_MAX_RECORD = 4 * 2**30


class BagError(ValueError):
    """A bag (directory or file) is missing, not a bag, corrupt or cannot be written."""

    def __init__(self, path, message: str):
        self.path = str(path)
        self.reason = message
        super().__init__(f"{self.path}: {message}")


# ================================================================================================
# Message types: .msg text via the ament index, ros2msg schema text, type hashes
# ================================================================================================
_PRIMITIVES = {
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
    "uint32", "int64", "uint64", "string", "wstring",
}
_definition_cache: Dict[str, str] = {}


def normalize_type(type_name: str) -> str:
    """'pkg/Type' or 'pkg/msg/Type' -> 'pkg/msg/Type'."""
    parts = [p for p in str(type_name).strip().split("/") if p]
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    if len(parts) == 3:
        return "/".join(parts)
    raise ValueError(f"not a ROS message type name: {type_name!r} (expected pkg/msg/Type)")


def _split_type(type_name: str) -> Tuple[str, str, str]:
    pkg, sub, name = normalize_type(type_name).split("/")
    return pkg, sub, name


def _share_dirs(pkg: str) -> List[Path]:
    dirs: List[Path] = []
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
        try:
            dirs.append(Path(get_package_share_directory(pkg)))
        except PackageNotFoundError:
            pass
    except ImportError:  # pragma: no cover - ament_index_python ships with the ROS wheels
        pass
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            d = Path(prefix) / "share" / pkg
            if d.is_dir() and d not in dirs:
                dirs.append(d)
    return dirs


def _interface_file(type_name: str, suffix: str) -> Optional[Path]:
    pkg, sub, name = _split_type(type_name)
    for d in _share_dirs(pkg):
        p = d / sub / f"{name}{suffix}"
        if p.is_file():
            return p
    return None


def _msg_dependencies(text: str, pkg: str) -> List[str]:
    """Message types ('pkg/Type') used by the fields of one .msg text, in order of appearance."""
    deps: List[str] = []
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        token = line.split()[0]
        base = token.split("[", 1)[0].split("<=", 1)[0]
        if base in _PRIMITIVES:
            continue
        parts = base.split("/")
        if len(parts) == 1:
            dep = f"{pkg}/{parts[0]}"
        elif len(parts) == 2:
            dep = base
        elif len(parts) == 3:
            dep = f"{parts[0]}/{parts[2]}"
        else:
            continue
        if dep not in deps:
            deps.append(dep)
    return deps


def message_definition(type_name: str) -> str:
    """The rosbag2 'ros2msg' schema text: the .msg file, then every (nested) dependency as
    a line of 80 '=', a line 'MSG: pkg/Type' and that type's .msg text.  Raises LookupError."""
    full = normalize_type(type_name)
    if full in _definition_cache:
        return _definition_cache[full]

    def load(t: str) -> str:
        p = _interface_file(t, ".msg")
        if p is None:
            raise LookupError(f"no .msg file for {normalize_type(t)} on AMENT_PREFIX_PATH "
                              "(source env.sh; is the package installed?)")
        return p.read_text(encoding="utf-8")

    seen = {"/".join(_split_type(full)[::2])}
    out = [load(full)]

    def walk(t: str, text: str) -> None:
        pkg = _split_type(t)[0]
        for dep in _msg_dependencies(text, pkg):
            if dep in seen:
                continue
            seen.add(dep)
            dep_text = load(dep)
            out.append(f"\n{_DEP_SEPARATOR}\nMSG: {dep}\n{dep_text}")
            walk(dep, dep_text)

    walk(full, out[0])
    result = "".join(out)
    _definition_cache[full] = result
    return result


def type_hash(type_name: str) -> str:
    """RIHS01 type description hash from the installed <Type>.json ('' if not available)."""
    try:
        full = normalize_type(type_name)
        p = _interface_file(full, ".json")
        if p is None:
            return ""
        import json
        data = json.loads(p.read_text(encoding="utf-8"))
        for entry in data.get("type_hashes", []):
            if entry.get("type_name") == full:
                return str(entry.get("hash_string", ""))
    except (ValueError, OSError):
        pass
    return ""


# ================================================================================================
# QoS profiles as rosbag2 (metadata version 9) serializes them
# ================================================================================================
_HISTORY = {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"}
_RELIABILITY = {0: "system_default", 1: "reliable", 2: "best_effort", 3: "unknown", 4: "best_available"}
_DURABILITY = {0: "system_default", 1: "transient_local", 2: "volatile", 3: "unknown", 4: "best_available"}
_LIVELINESS = {0: "system_default", 1: "automatic", 3: "manual_by_topic", 4: "unknown", 5: "best_available"}
_INFINITE_NS = 0x7FFFFFFFFFFFFFFF


def _time_dict(ns: int) -> Dict[str, int]:
    ns = int(ns)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def default_qos_profile(reliability: str = "reliable", durability: str = "volatile",
                        history: str = "unknown", depth: int = 0) -> Dict[str, Any]:
    """An offered profile as a Fast DDS publisher reports it (what `ros2 bag record` stores)."""
    inf = _time_dict(_INFINITE_NS)
    return {
        "history": history, "depth": int(depth), "reliability": reliability, "durability": durability,
        "deadline": dict(inf), "lifespan": dict(inf), "liveliness": "automatic",
        "liveliness_lease_duration": dict(inf), "avoid_ros_namespace_conventions": False,
    }


def _policy_name(value, table: Dict[int, str]) -> str:
    if isinstance(value, str):
        return value.lower()
    v = getattr(value, "value", value)
    try:
        return table.get(int(v), "unknown")
    except (TypeError, ValueError):
        return "unknown"


def _duration_ns(d) -> int:
    if d is None:
        return _INFINITE_NS
    ns = getattr(d, "nanoseconds", None)
    if ns is None:
        try:
            ns = int(d.sec) * 1_000_000_000 + int(d.nsec)
        except AttributeError:
            ns = int(d)
    return int(ns)


def qos_profile_to_dict(profile) -> Dict[str, Any]:
    """An rclpy QoSProfile (duck-typed, rclpy is not imported here) -> rosbag2 v9 profile dict."""
    return {
        "history": _policy_name(profile.history, _HISTORY),
        "depth": int(profile.depth),
        "reliability": _policy_name(profile.reliability, _RELIABILITY),
        "durability": _policy_name(profile.durability, _DURABILITY),
        "deadline": _time_dict(_duration_ns(profile.deadline)),
        "lifespan": _time_dict(_duration_ns(profile.lifespan)),
        "liveliness": _policy_name(profile.liveliness, _LIVELINESS),
        "liveliness_lease_duration": _time_dict(_duration_ns(profile.liveliness_lease_duration)),
        "avoid_ros_namespace_conventions": bool(profile.avoid_ros_namespace_conventions),
    }


def qos_profiles_to_yaml(profiles: Sequence[Dict[str, Any]]) -> str:
    """The YAML string rosbag2 stores as the MCAP channel's offered_qos_profiles."""
    if not profiles:
        return ""
    return yaml.safe_dump([dict(p) for p in profiles], sort_keys=False, default_flow_style=False)


def parse_qos_profiles(value) -> List[Dict[str, Any]]:
    """offered_qos_profiles from metadata.yaml (v9 list, or a v4..v8 YAML string) or channel metadata."""
    if not value:
        return []
    if isinstance(value, str):
        try:
            value = yaml.safe_load(value)
        except yaml.YAMLError:
            return []
    if not isinstance(value, list):
        return []
    out = []
    tables = {"history": _HISTORY, "reliability": _RELIABILITY, "durability": _DURABILITY,
              "liveliness": _LIVELINESS}
    for item in value:
        if not isinstance(item, dict):
            continue
        d = dict(item)
        for key, table in tables.items():
            if key in d:
                d[key] = _policy_name(d[key], table)
        out.append(d)
    return out


# ================================================================================================
# Writer
# ================================================================================================
class _UnbufferedFile:
    """What the mcap writer writes to: every write() goes straight to the OS (no user-space buffer),
    so whatever the writer has emitted - every completed chunk - survives a SIGKILL.
    (Not an io.RawIOBase on purpose: mcap's Writer would wrap that in a BufferedWriter.)"""

    def __init__(self, path: Path):
        self._f = open(path, "xb", buffering=0)
        self._pos = 0

    def write(self, data) -> int:
        view = memoryview(data)
        done = 0
        while done < len(view):
            done += self._f.write(view[done:])
        self._pos += len(view)
        return len(view)

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        pass

    def fsync(self) -> None:
        os.fsync(self._f.fileno())

    def close(self) -> None:
        self._f.close()


@dataclass
class _TopicInfo:
    name: str
    type: str
    definition: str
    type_hash: str
    qos: List[Dict[str, Any]]
    serialization_format: str = "cdr"
    count: int = 0  # messages in completed files


@dataclass
class _OpenFile:
    relpath: str
    stream: _UnbufferedFile
    writer: Any
    schema_ids: Dict[str, int] = field(default_factory=dict)
    channel_ids: Dict[str, int] = field(default_factory=dict)
    sequence: Dict[str, int] = field(default_factory=dict)
    counts: Dict[str, int] = field(default_factory=dict)
    count: int = 0
    start: Optional[int] = None
    end: Optional[int] = None
    unflushed: int = 0


def _compression(name: Optional[str]):
    from mcap.writer import CompressionType
    name = (name or "none").lower()
    if name in ("", "none"):
        return CompressionType.NONE
    if name == "zstd":
        try:
            import zstandard  # noqa: F401
            return CompressionType.ZSTD
        except ImportError:
            return CompressionType.NONE
    if name == "lz4":
        return CompressionType.LZ4
    raise ValueError(f"unknown chunk compression {name!r} (none, zstd, lz4)")


def _library_id() -> str:
    try:
        from importlib.metadata import version
        return f"jam_training.bag (python mcap {version('mcap')})"
    except Exception:  # pragma: no cover
        return "jam_training.bag"


class BagWriter:
    """Write a rosbag2 bag directory (metadata.yaml + <name>_<i>.mcap).

    >>> w = BagWriter("bags/run1")
    >>> w.add_topic("/chatter", "std_msgs/msg/String")
    >>> w.write("/chatter", cdr_bytes, log_time_ns)
    >>> w.close()
    """

    def __init__(self, directory, max_bag_size_bytes: Optional[int] = None,
                 chunk_size: int = DEFAULT_CHUNK_SIZE, compression: Optional[str] = "zstd",
                 file_prefix: Optional[str] = None, custom_data: Optional[Dict[str, str]] = None):
        self.directory = Path(directory)
        if self.directory.exists():
            if not self.directory.is_dir():
                raise BagError(self.directory, "exists and is not a directory")
            if any(self.directory.iterdir()):
                raise BagError(self.directory, "output directory already exists and is not empty")
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise BagError(self.directory, f"cannot create the bag directory: {err}") from None
        self.max_bag_size = int(max_bag_size_bytes) if max_bag_size_bytes else 0
        if chunk_size is None or int(chunk_size) <= 0:
            raise ValueError(f"chunk_size must be > 0, got {chunk_size}")
        self.chunk_size = int(chunk_size)
        self._compression = _compression(compression)
        self._prefix = file_prefix or self.directory.name
        self.custom_data = dict(custom_data or {})
        self._topics: Dict[str, _TopicInfo] = {}
        self._files: List[Dict[str, Any]] = []  # completed files (rosbag2 FileInformation)
        self._cur: Optional[_OpenFile] = None
        self._closed = False
        self._open_next_file()
        self._write_metadata()

    # -- public API ------------------------------------------------------------------------------
    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def topics(self) -> Dict[str, str]:
        return {name: t.type for name, t in self._topics.items()}

    @property
    def message_count(self) -> int:
        return sum(f["message_count"] for f in self._files) + (self._cur.count if self._cur else 0)

    def counts(self) -> Dict[str, int]:
        """Messages written so far per topic."""
        cur = self._cur.counts if self._cur else {}
        return {name: t.count + cur.get(name, 0) for name, t in self._topics.items()}

    @property
    def file_paths(self) -> List[Path]:
        paths = [self.directory / f["path"] for f in self._files]
        if self._cur is not None:
            paths.append(self.directory / self._cur.relpath)
        return paths

    def add_topic(self, topic: str, msg_type: str, offered_qos_profiles: Optional[Sequence[Dict]] = None,
                  type_description_hash: Optional[str] = None, definition: Optional[str] = None,
                  serialization_format: str = "cdr") -> None:
        """Declare a topic.  definition=None looks the ros2msg text up via the ament index
        (BagError if the type is unknown; pass definition='' to store an empty schema)."""
        self._check_open()
        full = normalize_type(msg_type)
        if topic in self._topics:
            if self._topics[topic].type != full:
                raise BagError(self.directory, f"topic {topic} already has type {self._topics[topic].type}, not {full}")
            return
        if definition is None:
            try:
                definition = message_definition(full)
            except LookupError as err:
                raise BagError(self.directory, f"topic {topic}: {err}") from None
        if type_description_hash is None:
            type_description_hash = type_hash(full)
        qos = [dict(q) for q in offered_qos_profiles] if offered_qos_profiles else [default_qos_profile()]
        info = _TopicInfo(topic, full, definition, type_description_hash or "", qos, serialization_format)
        self._topics[topic] = info
        self._register(self._cur, info)

    def write(self, topic: str, data, log_time_ns: int, publish_time_ns: Optional[int] = None,
              msg_type: Optional[str] = None) -> None:
        """Append one serialized (CDR) message.  msg_type declares the topic on first use."""
        self._check_open()
        if topic not in self._topics:
            if msg_type is None:
                raise BagError(self.directory, f"unknown topic {topic}: call add_topic() or pass msg_type")
            self.add_topic(topic, msg_type)
        cur = self._cur
        log_time = int(log_time_ns)
        seq = cur.sequence.get(topic, 0)
        cur.sequence[topic] = seq + 1
        payload = bytes(data)
        cur.writer.add_message(cur.channel_ids[topic], log_time=log_time, data=payload,
                               publish_time=int(publish_time_ns) if publish_time_ns is not None else log_time,
                               sequence=seq & 0xFFFFFFFF)
        cur.counts[topic] = cur.counts.get(topic, 0) + 1
        cur.count += 1
        cur.unflushed += 1
        cur.start = log_time if cur.start is None else min(cur.start, log_time)
        cur.end = log_time if cur.end is None else max(cur.end, log_time)
        if self.max_bag_size and cur.stream.tell() >= self.max_bag_size:
            self.split()

    def flush(self) -> None:
        """End the chunk in progress now (it becomes crash-safe), even if it is not full."""
        self._check_open()
        if self._cur.unflushed:
            self._cur.writer.flush()
            self._cur.unflushed = 0

    def split(self) -> None:
        """Complete the current file and continue in a new one."""
        self._check_open()
        self._finish_current()
        self._open_next_file()
        self._write_metadata()

    def close(self) -> Dict[str, Any]:
        """Finalize: MCAP summary/footer and metadata.yaml.  Returns the metadata written."""
        if self._closed:
            return self._metadata()
        self._finish_current()
        self._closed = True
        return self._write_metadata()

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- internals -------------------------------------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise BagError(self.directory, "bag writer is closed")

    def _open_next_file(self) -> None:
        from mcap.writer import Writer
        relpath = f"{self._prefix}_{len(self._files)}.mcap"
        try:
            stream = _UnbufferedFile(self.directory / relpath)
        except OSError as err:
            raise BagError(self.directory / relpath, f"cannot create: {err}") from None
        writer = Writer(stream, chunk_size=self.chunk_size, compression=self._compression)
        writer.start(profile="ros2", library=_library_id())
        self._cur = _OpenFile(relpath, stream, writer)
        for info in self._topics.values():
            self._register(self._cur, info)

    def _register(self, cur: _OpenFile, info: _TopicInfo) -> None:
        if info.type not in cur.schema_ids:
            cur.schema_ids[info.type] = cur.writer.register_schema(
                name=info.type, encoding="ros2msg" if info.definition else "",
                data=info.definition.encode("utf-8"))
        meta = {"offered_qos_profiles": qos_profiles_to_yaml(info.qos), "topic_type_hash": info.type_hash}
        cur.channel_ids[info.name] = cur.writer.register_channel(
            topic=info.name, message_encoding=info.serialization_format,
            schema_id=cur.schema_ids[info.type], metadata=meta)

    def _file_info(self, cur: _OpenFile) -> Dict[str, Any]:
        start = cur.start if cur.start is not None else 0
        end = cur.end if cur.end is not None else start
        return {"path": cur.relpath, "starting_time": {"nanoseconds_since_epoch": start},
                "duration": {"nanoseconds": end - start}, "message_count": cur.count}

    def _finish_current(self) -> None:
        cur = self._cur
        if cur is None:
            return
        info = self._file_info(cur)
        for topic, n in cur.counts.items():
            self._topics[topic].count += n
        self._files.append(info)
        self._cur = None
        # rosbag2's MCAP plugin stores the bag metadata in the file too (used by `ros2 bag reindex`)
        cur.writer.add_metadata("rosbag2", {"serialized_metadata": yaml.safe_dump(
            self._metadata()["rosbag2_bagfile_information"], sort_keys=False, default_flow_style=False)})
        cur.writer.finish()
        cur.stream.close()

    def _metadata(self) -> Dict[str, Any]:
        topics = [{"name": t.name, "type": t.type, "serialization_format": t.serialization_format,
                   "offered_qos_profiles": [dict(q) for q in t.qos], "type_description_hash": t.type_hash,
                   "count": t.count} for t in self._topics.values()]
        return build_metadata(self._files, topics, self.custom_data)

    def _write_metadata(self) -> Dict[str, Any]:
        meta = self._metadata()
        write_metadata_file(self.directory, meta)
        return meta


def build_metadata(files: Sequence[Dict[str, Any]], topics: Sequence[Dict[str, Any]],
                   custom_data: Optional[Dict[str, str]] = None) -> Dict[str, Any]:
    """rosbag2_bagfile_information (version 9) from file infos and topic descriptions."""
    starts = [f["starting_time"]["nanoseconds_since_epoch"] for f in files if f["message_count"]]
    ends = [f["starting_time"]["nanoseconds_since_epoch"] + f["duration"]["nanoseconds"]
            for f in files if f["message_count"]]
    start = min(starts) if starts else 0
    end = max(ends) if ends else start
    return {"rosbag2_bagfile_information": {
        "version": METADATA_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": end - start},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": sum(int(f["message_count"]) for f in files),
        "topics_with_message_count": [
            {"topic_metadata": {
                "name": t["name"], "type": t["type"],
                "serialization_format": t.get("serialization_format") or "cdr",
                "offered_qos_profiles": list(t.get("offered_qos_profiles") or []),
                "type_description_hash": t.get("type_description_hash") or "",
            }, "message_count": int(t["count"])}
            for t in topics],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [f["path"] for f in files],
        "files": [dict(f) for f in files],
        "custom_data": dict(custom_data) if custom_data else None,
        "ros_distro": ROS_DISTRO,
    }}


def write_metadata_file(directory: Path, meta: Dict[str, Any]) -> None:
    """Atomically (re)write <directory>/metadata.yaml."""
    path = Path(directory) / METADATA_FILE
    tmp = path.with_name(METADATA_FILE + ".tmp")
    text = yaml.safe_dump(meta, sort_keys=False, default_flow_style=False)
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


# ================================================================================================
# Reading
# ================================================================================================
@dataclass
class _Chunk:
    file_idx: int
    offset: int
    length: int
    start: int
    end: int
    inline: Optional[list] = None  # messages not in a chunk record (unchunked files)


@dataclass
class _FileScan:
    path: Path
    relpath: str
    size: int
    footer: bool = False  # ends with a valid footer + magic
    summary_used: bool = False
    profile: str = ""
    library: str = ""
    schemas: Dict[int, Any] = field(default_factory=dict)
    channels: Dict[int, Any] = field(default_factory=dict)
    chunks: List[_Chunk] = field(default_factory=list)
    counts: Dict[int, int] = field(default_factory=dict)
    message_count: int = 0
    start: Optional[int] = None
    end: Optional[int] = None
    truncated: bool = False
    dropped_bytes: int = 0
    dropped_records: int = 0
    metadata: Dict[str, Dict[str, str]] = field(default_factory=dict)

    @property
    def finalized(self) -> bool:
        return self.footer and not self.truncated

    def note_time(self, t0: int, t1: int) -> None:
        self.start = t0 if self.start is None else min(self.start, t0)
        self.end = t1 if self.end is None else max(self.end, t1)

    def channel_topic(self, cid: int) -> Optional[str]:
        ch = self.channels.get(cid)
        return ch.topic if ch is not None else None

    def channel_type(self, cid: int) -> str:
        ch = self.channels.get(cid)
        if ch is None:
            return ""
        sc = self.schemas.get(ch.schema_id)
        return sc.name if sc is not None else ""


def _stream(data: bytes):
    from mcap.data_stream import ReadDataStream
    return ReadDataStream(io.BytesIO(data))


def _parse_record(path: Path, opcode: int, body: bytes, where: int):
    from mcap import records as R
    try:
        s = _stream(body)
        if opcode == _OP_HEADER:
            return R.Header.read(s)
        if opcode == _OP_SCHEMA:
            return R.Schema.read(s)
        if opcode == _OP_CHANNEL:
            return R.Channel.read(s)
        if opcode == _OP_MESSAGE:
            return R.Message.read(s, len(body))
        if opcode == _OP_CHUNK:
            return R.Chunk.read(s)
        if opcode == _OP_CHUNK_INDEX:
            return R.ChunkIndex.read(s)
        if opcode == _OP_STATISTICS:
            return R.Statistics.read(s)
        if opcode == _OP_METADATA:
            return R.Metadata.read(s)
        if opcode == _OP_FOOTER:
            return R.Footer.read(s)
    except Exception as err:
        raise BagError(path, f"corrupt MCAP record (opcode 0x{opcode:02x}) at byte {where}: {err}") from None
    return None


def _chunk_records(path: Path, chunk, where: int) -> list:
    from mcap.stream_reader import breakup_chunk
    try:
        return breakup_chunk(chunk, validate_crc=True)
    except Exception as err:
        raise BagError(path, f"corrupt chunk at byte {where}: {type(err).__name__}: {err}") from None


def _valid_opcode(op: int) -> bool:
    return 0x01 <= op <= 0x0F or op >= 0x80


def _read_footer(f, size: int):
    if size < 8 + _FOOTER_LEN:
        return None
    f.seek(size - _FOOTER_LEN)
    tail = f.read(_FOOTER_LEN)
    if tail[-8:] != MCAP_MAGIC or tail[0] != _OP_FOOTER:
        return None
    (length,) = struct.unpack_from("<Q", tail, 1)
    if length != 20:
        return None
    summary_start, summary_offset_start = struct.unpack_from("<QQ", tail, 9)
    return summary_start, summary_offset_start, size - _FOOTER_LEN


def _scan_summary(path: Path, f, scan: _FileScan, summary_start: int, footer_start: int) -> bool:
    """Fill scan from the summary section.  False when it lacks what is needed (then scan the data)."""
    if not (8 < summary_start <= footer_start):
        return False
    f.seek(summary_start)
    data = f.read(footer_start - summary_start)
    pos = 0
    stats = None
    chunk_indexes = []
    schemas, channels = {}, {}
    try:
        while pos + 9 <= len(data):
            op, length = _RECORD_PREFIX.unpack_from(data, pos)
            body = data[pos + 9: pos + 9 + length]
            if len(body) != length:
                return False
            rec = _parse_record(path, op, body, summary_start + pos)
            if op == _OP_SCHEMA:
                schemas[rec.id] = rec
            elif op == _OP_CHANNEL:
                channels[rec.id] = rec
            elif op == _OP_STATISTICS:
                stats = rec
            elif op == _OP_CHUNK_INDEX:
                chunk_indexes.append(rec)
            pos += 9 + length
    except BagError:
        return False
    if stats is None:
        return False
    if stats.chunk_count and len(chunk_indexes) != stats.chunk_count:
        return False
    if stats.message_count and not chunk_indexes:
        return False  # unchunked messages: scan the data section
    if stats.channel_count and len(channels) < stats.channel_count:
        return False
    scan.schemas.update(schemas)
    scan.channels.update(channels)
    for ci in chunk_indexes:
        scan.chunks.append(_Chunk(-1, ci.chunk_start_offset, ci.chunk_length,
                                  ci.message_start_time, ci.message_end_time))
    scan.counts = {int(k): int(v) for k, v in stats.channel_message_counts.items()}
    scan.message_count = int(stats.message_count)
    if stats.message_count:
        scan.note_time(stats.message_start_time, stats.message_end_time)
    scan.summary_used = True
    return True


def _scan_file(path: Path, relpath: str, file_idx: int) -> _FileScan:
    """Index one MCAP file: schemas, channels, chunk positions/time ranges, per-channel counts;
    detect a missing footer (unfinalized) and a truncated last record."""
    try:
        size = path.stat().st_size
        f = open(path, "rb")
    except OSError as err:
        raise BagError(path, f"cannot open: {err}") from None
    scan = _FileScan(path, relpath, size)
    with f:
        magic = f.read(8)
        if len(magic) < 8:
            if MCAP_MAGIC.startswith(magic):  # killed right after creating the file
                scan.truncated = size > 0
                scan.dropped_bytes = size
                return scan
            raise BagError(path, "not an MCAP file (bad magic)")
        if magic != MCAP_MAGIC:
            raise BagError(path, "not an MCAP file (bad magic)")
        footer = _read_footer(f, size)
        scan.footer = footer is not None
        # the header record
        f.seek(8)
        prefix = f.read(9)
        if len(prefix) == 9:
            op, length = _RECORD_PREFIX.unpack(prefix)
            if op != _OP_HEADER:
                raise BagError(path, "corrupt MCAP file: the first record is not a header")
            body = f.read(length)
            if len(body) == length:
                hdr = _parse_record(path, op, body, 8)
                scan.profile, scan.library = hdr.profile, hdr.library
        if footer is not None and footer[0] and _scan_summary(path, f, scan, footer[0], footer[2]):
            for c in scan.chunks:
                c.file_idx = file_idx
            return scan
        _scan_data(path, f, scan, size, footer, file_idx)
    return scan


def _scan_data(path: Path, f, scan: _FileScan, size: int, footer, file_idx: int) -> None:
    end_of_data = footer[2] if footer else size
    pos = 8
    inline: list = []
    f.seek(pos)
    while pos < end_of_data:
        prefix = f.read(9)
        if len(prefix) < 9:
            _truncated(path, scan, footer, pos, size)
            break
        op, length = _RECORD_PREFIX.unpack(prefix)
        if not _valid_opcode(op) or length > _MAX_RECORD:
            raise BagError(path, f"corrupt MCAP file: invalid record (opcode 0x{op:02x}, length {length}) at byte {pos}")
        if pos + 9 + length > end_of_data:
            _truncated(path, scan, footer, pos, size)
            break
        if op == _OP_DATA_END or op == _OP_FOOTER:
            break
        if op in (_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK, _OP_METADATA):
            body = f.read(length)
            rec = _parse_record(path, op, body, pos)
            if op == _OP_SCHEMA:
                scan.schemas[rec.id] = rec
            elif op == _OP_CHANNEL:
                scan.channels[rec.id] = rec
            elif op == _OP_METADATA:
                scan.metadata[rec.name] = dict(rec.metadata)
            elif op == _OP_MESSAGE:
                inline.append(rec)
                scan.counts[rec.channel_id] = scan.counts.get(rec.channel_id, 0) + 1
                scan.message_count += 1
                scan.note_time(rec.log_time, rec.log_time)
            else:  # chunk
                t0, t1, n = None, None, 0
                from mcap.records import Channel, Message, Schema
                for r in _chunk_records(path, rec, pos):
                    if isinstance(r, Message):
                        scan.counts[r.channel_id] = scan.counts.get(r.channel_id, 0) + 1
                        n += 1
                        t0 = r.log_time if t0 is None else min(t0, r.log_time)
                        t1 = r.log_time if t1 is None else max(t1, r.log_time)
                    elif isinstance(r, Channel):
                        scan.channels[r.id] = r
                    elif isinstance(r, Schema):
                        scan.schemas[r.id] = r
                if n:
                    scan.message_count += n
                    scan.note_time(t0, t1)
                    scan.chunks.append(_Chunk(file_idx, pos, 9 + length, t0, t1))
        else:
            f.seek(length, os.SEEK_CUR)
        pos += 9 + length
    if inline:
        scan.chunks.append(_Chunk(file_idx, -1, 0, min(m.log_time for m in inline),
                                  max(m.log_time for m in inline), inline))


def _truncated(path: Path, scan: _FileScan, footer, pos: int, size: int) -> None:
    if footer is not None:
        raise BagError(path, f"corrupt MCAP file: record at byte {pos} runs past the data section")
    scan.truncated = True
    scan.dropped_bytes = size - pos
    scan.dropped_records = 1


def _natural_key(name: str):
    m = re.search(r"_(\d+)\.mcap$", name)
    return (int(m.group(1)) if m else -1, name)


@dataclass
class _Bag:
    path: Path
    directory: Optional[Path]
    metadata: Optional[Dict[str, Any]]
    scans: List[_FileScan]
    unlisted: List[str]

    @property
    def finalized(self) -> bool:
        return (self.metadata is not None and not self.unlisted
                and all(s.finalized for s in self.scans))


def _load_metadata(directory: Path) -> Optional[Dict[str, Any]]:
    p = directory / METADATA_FILE
    if not p.exists():
        return None
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
    except (yaml.YAMLError, OSError, UnicodeDecodeError) as err:
        raise BagError(p, f"unreadable metadata.yaml: {err}") from None
    info = data.get("rosbag2_bagfile_information") if isinstance(data, dict) else None
    if not isinstance(info, dict):
        raise BagError(p, "metadata.yaml has no rosbag2_bagfile_information")
    storage = info.get("storage_identifier", "")
    if storage and storage != "mcap":
        raise BagError(directory, f"unsupported storage '{storage}' (only mcap bags are supported)")
    if info.get("compression_format") or info.get("compression_mode"):
        raise BagError(directory, f"compressed bags ({info.get('compression_format')}/"
                                  f"{info.get('compression_mode')}) are not supported")
    return info


def _open_bag(path) -> _Bag:
    p = Path(path)
    if not p.exists():
        raise BagError(p, "no such bag (path does not exist)")
    if p.is_file():
        if p.suffix != ".mcap" and p.name != METADATA_FILE:
            raise BagError(p, "not a bag: expected a bag directory or an .mcap file")
        if p.name == METADATA_FILE:
            p = p.parent
        else:
            return _Bag(p, None, None, [_scan_file(p, p.name, 0)], [])
    meta = _load_metadata(p)
    on_disk = sorted((q.name for q in p.iterdir() if q.is_file() and q.suffix == ".mcap"), key=_natural_key)
    if meta is not None:
        listed = [str(x) for x in (meta.get("relative_file_paths") or [])]
        for rel in listed:
            if not (p / rel).is_file():
                raise BagError(p / rel, "file listed in metadata.yaml is missing")
        unlisted = [n for n in on_disk if n not in listed]
        names = listed + unlisted
    else:
        if not on_disk:
            raise BagError(p, "not a rosbag2 bag (no metadata.yaml and no .mcap files)")
        unlisted = on_disk
        names = on_disk
    scans = [_scan_file(p / n, n, i) for i, n in enumerate(names)]
    return _Bag(p, p, meta, scans, unlisted)


def _topic_table(bag: _Bag) -> Dict[str, Dict[str, Any]]:
    topics: Dict[str, Dict[str, Any]] = {}
    meta_topics = {}
    if bag.metadata:
        for t in bag.metadata.get("topics_with_message_count") or []:
            tm = t.get("topic_metadata") or {}
            if tm.get("name"):
                meta_topics[tm["name"]] = tm
    for s in bag.scans:
        for cid, ch in sorted(s.channels.items()):
            t = topics.get(ch.topic)
            if t is None:
                mt = meta_topics.get(ch.topic, {})
                md = dict(ch.metadata or {})
                qos = parse_qos_profiles(mt.get("offered_qos_profiles")) or \
                    parse_qos_profiles(md.get("offered_qos_profiles"))
                t = topics[ch.topic] = {
                    "type": s.channel_type(cid) or mt.get("type", ""),
                    "count": 0,
                    "serialization_format": ch.message_encoding or mt.get("serialization_format", "cdr"),
                    "type_description_hash": md.get("topic_type_hash") or mt.get("type_description_hash", ""),
                    "offered_qos_profiles": qos,
                }
            t["count"] += s.counts.get(cid, 0)
    for name, mt in meta_topics.items():  # declared in metadata, no channel found in the files
        if name not in topics:
            topics[name] = {"type": mt.get("type", ""), "count": 0,
                            "serialization_format": mt.get("serialization_format", "cdr"),
                            "type_description_hash": mt.get("type_description_hash", ""),
                            "offered_qos_profiles": parse_qos_profiles(mt.get("offered_qos_profiles"))}
    return topics


def bag_info(path) -> Dict[str, Any]:
    """What is in a bag, from the files themselves (not only metadata.yaml).

    Keys: path, storage_identifier, ros_distro, finalized, metadata_present, files (path, size,
    finalized, truncated, dropped_bytes, message_count, start_ns, end_ns), message_count, start_ns,
    end_ns, duration_ns, topics {name: {type, count, serialization_format, type_description_hash,
    offered_qos_profiles}}, dropped_bytes, metadata_message_count (None without metadata.yaml)."""
    bag = _open_bag(path)
    files = []
    for s in bag.scans:
        files.append({
            "path": s.relpath, "size": s.size, "finalized": s.finalized, "truncated": s.truncated,
            "dropped_bytes": s.dropped_bytes, "message_count": s.message_count,
            "chunks": len([c for c in s.chunks if c.inline is None]),
            "start_ns": s.start, "end_ns": s.end, "profile": s.profile, "library": s.library,
        })
    starts = [s.start for s in bag.scans if s.start is not None]
    ends = [s.end for s in bag.scans if s.end is not None]
    start = min(starts) if starts else None
    end = max(ends) if ends else None
    meta = bag.metadata
    return {
        "path": str(bag.path),
        "storage_identifier": "mcap",
        "version": meta.get("version") if meta else None,
        "ros_distro": meta.get("ros_distro") if meta else None,
        "finalized": bag.finalized,
        "metadata_present": meta is not None,
        "metadata_message_count": meta.get("message_count") if meta else None,
        "unlisted_files": list(bag.unlisted),
        "files": files,
        "size": sum(s.size for s in bag.scans),
        "message_count": sum(s.message_count for s in bag.scans),
        "start_ns": start,
        "end_ns": end,
        "duration_ns": (end - start) if start is not None else 0,
        "topics": _topic_table(bag),
        "truncated": any(s.truncated for s in bag.scans),
        "dropped_bytes": sum(s.dropped_bytes for s in bag.scans),
        "custom_data": (meta.get("custom_data") or None) if meta else None,
    }


def bag_schemas(path) -> Dict[str, str]:
    """{'pkg/msg/Type': ros2msg schema text} for every type in the bag."""
    bag = _open_bag(path)
    out: Dict[str, str] = {}
    for s in bag.scans:
        for sc in s.schemas.values():
            if sc.name and sc.name not in out:
                out[sc.name] = sc.data.decode("utf-8", errors="replace")
    return out


def _read_chunk(f, scan: _FileScan, c: _Chunk) -> list:
    """The messages of one chunk (channels/schemas met inside it are added to scan)."""
    from mcap.records import Channel, Message, Schema
    if c.inline is not None:
        return list(c.inline)
    f.seek(c.offset)
    prefix = f.read(9)
    if len(prefix) < 9:
        raise BagError(scan.path, f"corrupt MCAP file: chunk at byte {c.offset} is cut off")
    op, length = _RECORD_PREFIX.unpack(prefix)
    if op != _OP_CHUNK:
        raise BagError(scan.path, f"corrupt MCAP file: no chunk at byte {c.offset} (opcode 0x{op:02x})")
    body = f.read(length)
    if len(body) != length:
        raise BagError(scan.path, f"corrupt MCAP file: chunk at byte {c.offset} is cut off")
    msgs = []
    for r in _chunk_records(scan.path, _parse_record(scan.path, op, body, c.offset), c.offset):
        if isinstance(r, Message):
            msgs.append(r)
        elif isinstance(r, Channel):
            scan.channels.setdefault(r.id, r)
        elif isinstance(r, Schema):
            scan.schemas.setdefault(r.id, r)
    return msgs


class MessageIterator:
    """Iterator of (topic, type, log_time_ns, cdr_bytes) in log-time order.

    The bag is indexed when the iterator is created (BagError then); ``truncated``,
    ``dropped_bytes`` and ``dropped_records`` tell what an unfinalized bag lost, ``count`` how many
    messages have been yielded so far, ``message_count`` how many are readable in total."""

    def __init__(self, path, topics: Optional[Iterable[str]] = None):
        self._bag = _open_bag(path)
        self.path = str(self._bag.path)
        self.topics = set(topics) if topics else None
        scans = self._bag.scans
        self.truncated = any(s.truncated for s in scans)
        self.dropped_bytes = sum(s.dropped_bytes for s in scans)
        self.dropped_records = sum(s.dropped_records for s in scans)
        self.finalized = self._bag.finalized
        self.message_count = 0
        for s in scans:
            for cid, n in s.counts.items():
                if self.topics is None or s.channel_topic(cid) in self.topics:
                    self.message_count += n
        self.count = 0
        self._gen = self._generate()

    def __iter__(self) -> "MessageIterator":
        return self

    def __next__(self) -> Tuple[str, str, int, bytes]:
        item = next(self._gen)
        self.count += 1
        return item

    def close(self) -> None:
        self._gen.close()

    def _generate(self) -> Iterator[Tuple[str, str, int, bytes]]:
        scans = self._bag.scans
        chunks = sorted((c for s in scans for c in s.chunks), key=lambda c: (c.start, c.file_idx, c.offset))
        files: Dict[int, Any] = {}
        heap: list = []
        serial = 0
        wanted = self.topics
        try:
            for c in chunks:
                while heap and heap[0][0] < c.start:
                    yield heapq.heappop(heap)[2]
                scan = scans[c.file_idx]
                if c.inline is None and c.file_idx not in files:
                    try:
                        files[c.file_idx] = open(scan.path, "rb")
                    except OSError as err:
                        raise BagError(scan.path, f"cannot open: {err}") from None
                for m in _read_chunk(files.get(c.file_idx), scan, c):
                    topic = scan.channel_topic(m.channel_id)
                    if topic is None or (wanted is not None and topic not in wanted):
                        continue
                    serial += 1
                    heapq.heappush(heap, (m.log_time, serial,
                                          (topic, scan.channel_type(m.channel_id), m.log_time, bytes(m.data))))
            while heap:
                yield heapq.heappop(heap)[2]
        finally:
            for f in files.values():
                f.close()


def iter_messages(path, topics: Optional[Iterable[str]] = None) -> MessageIterator:
    """(topic, type, log_time_ns, cdr_bytes) for every readable message, in log-time order.

    Works on finalized bags and on unfinalized ones (no summary/footer, truncated last chunk):
    reading stops cleanly at the truncation; see MessageIterator.dropped_bytes/truncated."""
    return MessageIterator(path, topics)


# ================================================================================================
# Recovery
# ================================================================================================
def _rewrite_file(scan: _FileScan, chunk_size: int) -> Dict[str, Any]:
    """Rewrite one unfinalized/truncated file into a finalized MCAP (every complete chunk kept)."""
    from mcap.writer import Writer
    tmp = scan.path.with_name(scan.path.name + ".recover.tmp")
    if tmp.exists():
        tmp.unlink()
    stream = _UnbufferedFile(tmp)
    writer = Writer(stream, chunk_size=chunk_size, compression=_compression("zstd"))
    writer.start(profile=scan.profile or "ros2", library=scan.library or _library_id())
    schema_map: Dict[int, int] = {}
    channel_map: Dict[int, int] = {}

    def ensure_channel(cid: int) -> Optional[int]:
        if cid in channel_map:
            return channel_map[cid]
        ch = scan.channels.get(cid)
        if ch is None:
            return None
        if ch.schema_id and ch.schema_id not in schema_map:
            sc = scan.schemas.get(ch.schema_id)
            if sc is not None:
                schema_map[ch.schema_id] = writer.register_schema(sc.name, sc.encoding, sc.data)
        channel_map[cid] = writer.register_channel(ch.topic, ch.message_encoding,
                                                   schema_map.get(ch.schema_id, 0), dict(ch.metadata))
        return channel_map[cid]

    for cid in sorted(scan.channels):
        ensure_channel(cid)
    count, start, end = 0, None, None
    counts: Dict[int, int] = {}
    lost = 0
    try:
        with open(scan.path, "rb") as f:
            # the scan's chunk list is in file order
            for c in scan.chunks:
                for m in _read_chunk(f, scan, c):
                    new = ensure_channel(m.channel_id)
                    if new is None:
                        lost += 1
                        continue
                    writer.add_message(new, log_time=m.log_time, data=bytes(m.data),
                                       publish_time=m.publish_time, sequence=m.sequence)
                    counts[m.channel_id] = counts.get(m.channel_id, 0) + 1
                    count += 1
                    start = m.log_time if start is None else min(start, m.log_time)
                    end = m.log_time if end is None else max(end, m.log_time)
        writer.finish()
        stream.fsync()
    finally:
        stream.close()
    os.replace(tmp, scan.path)
    return {"path": scan.relpath, "message_count": count, "start": start, "end": end, "counts": counts,
            "dropped_bytes": scan.dropped_bytes, "unknown_channel_messages": lost}


def recover(path, chunk_size: int = DEFAULT_CHUNK_SIZE) -> Dict[str, Any]:
    """Turn an unfinalized (killed) bag into a finalized one: every file without summary/footer
    is rewritten keeping every complete chunk, then metadata.yaml is written from the files.
    A bag that is already finalized is left as it is.  Returns what was done."""
    bag = _open_bag(path)
    if bag.directory is None:
        raise BagError(bag.path, "recover needs a bag directory (metadata.yaml is written next to the files)")
    if bag.finalized:
        return {"path": str(bag.path), "already_finalized": True, "rewritten": [],
                "message_count": sum(s.message_count for s in bag.scans), "dropped_bytes": 0}
    rewritten = []
    for s in bag.scans:
        if not s.finalized:
            rewritten.append(_rewrite_file(s, chunk_size))
    # re-index everything (rewritten files now have summaries)
    scans = [_scan_file(s.path, s.relpath, i) for i, s in enumerate(bag.scans)]
    fixed = _Bag(bag.path, bag.directory, bag.metadata, scans, [])
    files = []
    for s in scans:
        start = s.start if s.start is not None else 0
        end = s.end if s.end is not None else start
        files.append({"path": s.relpath, "starting_time": {"nanoseconds_since_epoch": start},
                      "duration": {"nanoseconds": end - start}, "message_count": s.message_count})
    topics = []
    for name, t in _topic_table(fixed).items():
        topics.append({"name": name, "type": t["type"], "serialization_format": t["serialization_format"],
                       "offered_qos_profiles": t["offered_qos_profiles"] or [default_qos_profile()],
                       "type_description_hash": t["type_description_hash"], "count": t["count"]})
    custom = (bag.metadata or {}).get("custom_data") or None
    meta = build_metadata(files, topics, custom)
    write_metadata_file(bag.directory, meta)
    return {"path": str(bag.path), "already_finalized": False,
            "rewritten": [r["path"] for r in rewritten],
            "message_count": meta["rosbag2_bagfile_information"]["message_count"],
            "dropped_bytes": sum(s.dropped_bytes for s in bag.scans),
            "files": [f["path"] for f in files]}


# ================================================================================================
# Human-readable info (like `ros2 bag info`)
# ================================================================================================
def _fmt_size(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{n} B"
        n /= 1024.0
    return f"{n} B"


def _fmt_time(ns: Optional[int]) -> str:
    if ns is None:
        return "-"
    return time.strftime("%b %d %Y %H:%M:%S", time.localtime(ns / 1e9)) + f".{ns % 1_000_000_000:09d} ({ns // 1_000_000_000}.{ns % 1_000_000_000:09d})"


def format_info(info: Dict[str, Any]) -> str:
    lines = [
        f"Files:             {', '.join(f['path'] for f in info['files'])}",
        f"Bag size:          {_fmt_size(info['size'])}",
        f"Storage id:        {info['storage_identifier']}",
        f"ROS Distro:        {info.get('ros_distro') or '-'}",
        f"Duration:          {info['duration_ns'] / 1e9:.9f}s",
        f"Start:             {_fmt_time(info['start_ns'])}",
        f"End:               {_fmt_time(info['end_ns'])}",
        f"Messages:          {info['message_count']}",
    ]
    status = "finalized" if info["finalized"] else "NOT finalized"
    if not info["finalized"]:
        why = []
        if not info["metadata_present"]:
            why.append("no metadata.yaml")
        if info.get("unlisted_files"):
            why.append("files missing from metadata.yaml: " + ", ".join(info["unlisted_files"]))
        unfinished = [f["path"] for f in info["files"] if not f["finalized"]]
        if unfinished:
            why.append("no summary/footer: " + ", ".join(unfinished))
        if info["truncated"]:
            why.append(f"{info['dropped_bytes']} bytes of an incomplete last record dropped")
        status += " (" + "; ".join(why) + ") - `jam bag recover` finalizes it"
    lines.append(f"Status:            {status}")
    topics = info["topics"]
    first = True
    for name, t in topics.items():
        label = "Topic information: " if first else "                   "
        first = False
        lines.append(f"{label}Topic: {name} | Type: {t['type']} | Count: {t['count']} | "
                     f"Serialization Format: {t['serialization_format']}")
    if not topics:
        lines.append("Topic information: ")
    return "\n".join(lines)
