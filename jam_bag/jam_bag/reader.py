"""Reading bags, finalized or not: bag_info, bag_schemas, iter_messages, recover.

A finalized bag (metadata.yaml lists every file, each with summary and footer) is read with rosbags'
AnyReader.  A bag whose recorder was killed is read from its files: indexed with mcap's summary
where a file has one, otherwise record by record with mcap's StreamReader up to where the file was
cut off (the incomplete last record is dropped and counted).  Problems are BagErrors naming the path."""
from __future__ import annotations

import heapq
import itertools
import os
import re
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator, Optional

import zstandard
from backports import zstd
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Footer, Message, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag2 import ReaderError

from .metadata import METADATA_FILE, BagError, build_metadata, file_information, load_metadata, qos_dicts
from .metadata import write_metadata
from .writer import DEFAULT_CHUNK_SIZE, LIBRARY

MCAP_MAGIC = b"\x89MCAP0\r\n"
_CORRUPT_MCAP = (McapError, ValueError, struct.error, zstandard.ZstdError, RuntimeError)
_CORRUPT_BAG = (AnyReaderError, ReaderError, zstd.ZstdError, KeyError)
_serial = itertools.count()  # orders messages with equal log times: their data is never compared


class _CutOff(Exception):
    """The file ends inside a record."""


class _WholeReads:
    """A file as mcap's StreamReader reads it: a short read raises _CutOff (mcap would parse it)."""

    def __init__(self, f):
        self._f = f

    def read(self, n: int = -1) -> bytes:
        data = self._f.read(n)
        if 0 < n != len(data):
            raise _CutOff
        return data


@dataclass
class _File:
    path: Path
    name: str
    size: int
    finalized: bool = False  # ends with a footer
    schemas: dict = field(default_factory=dict)
    channels: dict = field(default_factory=dict)
    counts: dict = field(default_factory=dict)  # channel id -> messages
    starts: list = field(default_factory=list)  # the first log time of each chunk, in file order
    start: Optional[int] = None
    end: Optional[int] = None
    dropped_bytes: int = 0

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())

    def topic(self, channel_id: int) -> Optional[str]:
        return self.channels[channel_id].topic if channel_id in self.channels else None

    def type(self, channel_id: int) -> str:
        schema = self.schemas.get(self.channels[channel_id].schema_id) if channel_id in self.channels else None
        return schema.name if schema else ""

    def note(self, record) -> None:
        if isinstance(record, Message):
            self.counts[record.channel_id] = self.counts.get(record.channel_id, 0) + 1
            t = record.log_time
            self.start, self.end = (t, t) if self.start is None else (min(self.start, t), max(self.end, t))
        elif isinstance(record, Channel):
            self.channels[record.id] = record
        elif isinstance(record, Schema):
            self.schemas[record.id] = record
        self.finalized = self.finalized or isinstance(record, Footer)


def _groups(f, file: _File) -> Iterator[list]:
    """A file's records in order (a chunk's records as one group, any other record alone), up to
    where the file is cut off; file.dropped_bytes is what lies after the last whole record."""
    f.seek(0)
    end = len(MCAP_MAGIC)
    try:
        for record in StreamReader(_WholeReads(f), emit_chunks=True).records:
            end = f.tell()
            yield breakup_chunk(record, validate_crc=True) if isinstance(record, Chunk) else [record]
    except _CutOff:
        file.dropped_bytes = file.size - end
    except _CORRUPT_MCAP as err:
        raise BagError(file.path, f"corrupt MCAP file after byte {end}: {type(err).__name__}: {err}") from None


def _read_summary(f, file: _File) -> bool:
    """Index a file from its summary; False when there is none (or it lacks what is needed)."""
    f.seek(-len(MCAP_MAGIC), os.SEEK_END)
    if f.read() != MCAP_MAGIC:
        return False
    try:
        f.seek(0)
        summary = make_reader(f).get_summary()
    except _CORRUPT_MCAP:
        return False
    stats = summary.statistics if summary else None
    if stats is None or len(summary.chunk_indexes) != stats.chunk_count:
        return False
    file.finalized = True
    file.schemas, file.channels = dict(summary.schemas), dict(summary.channels)
    file.counts = {int(k): int(v) for k, v in stats.channel_message_counts.items()}
    file.starts = [c.message_start_time for c in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)]
    if stats.message_count:
        file.start, file.end = stats.message_start_time, stats.message_end_time
    return True


def _index_file(path: Path, name: str) -> _File:
    """Schemas, channels, per-channel counts and time range of one .mcap file."""
    try:
        f = open(path, "rb")
    except OSError as err:
        raise BagError(path, f"cannot open: {err}") from None
    with f:
        file = _File(path, name, os.fstat(f.fileno()).st_size)
        head = f.read(len(MCAP_MAGIC))
        if head != MCAP_MAGIC:
            if not MCAP_MAGIC.startswith(head):
                raise BagError(path, "not an MCAP file (bad magic)")
            file.dropped_bytes = len(head)  # killed right after creating the file
        elif not (file.size >= 2 * len(MCAP_MAGIC) and _read_summary(f, file)):
            for group in _groups(f, file):
                times = [r.log_time for r in group if isinstance(r, Message)]
                file.starts += [min(times)] if times else []
                for record in group:
                    file.note(record)
    return file


@dataclass
class _Bag:
    path: Path
    directory: Optional[Path]  # None for a lone .mcap file
    metadata: Optional[dict]
    files: list
    unlisted: list  # .mcap files metadata.yaml does not list (the recorder was killed)

    @property
    def finalized(self) -> bool:
        return self.metadata is not None and not self.unlisted and all(f.finalized for f in self.files)


def _file_number(name: str) -> tuple:
    match = re.search(r"_(\d+)\.mcap$", name)
    return int(match.group(1)) if match else -1, name


def _open_bag(path) -> _Bag:
    p = Path(path)
    if not p.exists():
        raise BagError(p, "no such bag (path does not exist)")
    if p.name == METADATA_FILE:
        p = p.parent
    elif p.is_file():
        if p.suffix != ".mcap":
            raise BagError(p, "not a bag: expected a bag directory or an .mcap file")
        return _Bag(p, None, None, [_index_file(p, p.name)], [])
    metadata = load_metadata(p)
    on_disk = sorted((q.name for q in p.glob("*.mcap") if q.is_file()), key=_file_number)
    if metadata is None and not on_disk:
        raise BagError(p, "not a rosbag2 bag (no metadata.yaml and no .mcap files)")
    listed = [str(name) for name in (metadata or {}).get("relative_file_paths") or []]
    for name in listed:
        if not (p / name).is_file():
            raise BagError(p / name, "file listed in metadata.yaml is missing")
    unlisted = [name for name in on_disk if name not in listed]
    return _Bag(p, p, metadata, [_index_file(p / name, name) for name in listed + unlisted], unlisted)


def _topic_table(bag: _Bag) -> dict:
    """{topic: {type, count, serialization_format, type_description_hash, offered_qos_profiles}}."""
    table = {t["name"]: {"type": t["type"], "count": 0, "serialization_format": t.get("serialization_format", "cdr"),
                         "type_description_hash": t.get("type_description_hash", ""),
                         "offered_qos_profiles": qos_dicts(t.get("offered_qos_profiles"))}
             for t in (row["topic_metadata"] for row in (bag.metadata or {}).get("topics_with_message_count") or [])}
    for file in bag.files:
        for channel_id, channel in sorted(file.channels.items()):
            row = table.setdefault(channel.topic, {
                "type": file.type(channel_id), "count": 0, "serialization_format": channel.message_encoding,
                "type_description_hash": channel.metadata.get("topic_type_hash", ""),
                "offered_qos_profiles": qos_dicts(channel.metadata.get("offered_qos_profiles"))})
            row["count"] += file.counts.get(channel_id, 0)
    return table


def bag_info(path) -> dict:
    """What is in a bag, from the files themselves (metadata.yaml only adds what they lack)."""
    bag = _open_bag(path)
    start = min((f.start for f in bag.files if f.start is not None), default=None)
    end = max((f.end for f in bag.files if f.end is not None), default=None)
    metadata = bag.metadata or {}
    return {
        "path": str(bag.path), "storage_identifier": "mcap", "finalized": bag.finalized,
        "metadata_present": bag.metadata is not None, "ros_distro": metadata.get("ros_distro"),
        "unlisted_files": list(bag.unlisted), "custom_data": metadata.get("custom_data"),
        "files": [{"path": f.name, "size": f.size, "finalized": f.finalized, "truncated": f.dropped_bytes > 0,
                   "dropped_bytes": f.dropped_bytes, "message_count": f.message_count, "start_ns": f.start,
                   "end_ns": f.end} for f in bag.files],
        "size": sum(f.size for f in bag.files), "message_count": sum(f.message_count for f in bag.files),
        "start_ns": start, "end_ns": end, "duration_ns": end - start if start is not None else 0,
        "topics": _topic_table(bag), "truncated": any(f.dropped_bytes for f in bag.files),
        "dropped_bytes": sum(f.dropped_bytes for f in bag.files),
    }


def bag_schemas(path) -> dict[str, str]:
    """{'pkg/msg/Type': ros2msg schema text} for every type in the bag."""
    schemas: dict[str, str] = {}
    for file in _open_bag(path).files:
        for schema in file.schemas.values():
            schemas.setdefault(schema.name, schema.data.decode("utf-8", errors="replace"))
    return schemas


def _read_finalized(bag: _Bag, wanted: Optional[set]) -> Iterator[tuple]:
    if not bag.files:
        return
    try:
        with AnyReader([f.path for f in bag.files]) as reader:  # one reader a file: merged by log time
            connections = [c for c in reader.connections if wanted is None or c.topic in wanted]
            for connection, log_time, data in reader.messages(connections=connections) if connections else ():
                yield connection.topic, connection.msgtype, log_time, bytes(data)
    except _CORRUPT_BAG as err:
        raise BagError(bag.path, f"corrupt bag: {type(err).__name__}: {err}") from None


def _read_file(file: _File, wanted: Optional[set]) -> Iterator[tuple]:
    """The messages of one file in log-time order, chunk by chunk: each waits in a heap until no
    later chunk can hold an earlier one."""
    later = list(itertools.accumulate(reversed(file.starts), min))[::-1]  # earliest time still to come
    heap: list = []
    with open(file.path, "rb") as f:
        groups = (g for g in _groups(f, file) if any(isinstance(r, Message) for r in g))
        for earliest, group in zip(later, groups):  # only the chunks indexed: the file may be growing
            while heap and heap[0][0] < earliest:
                yield heapq.heappop(heap)[2]
            for m in group:
                topic = file.topic(m.channel_id) if isinstance(m, Message) else None
                if topic is not None and (wanted is None or topic in wanted):
                    message = (topic, file.type(m.channel_id), m.log_time, bytes(m.data))
                    heapq.heappush(heap, (m.log_time, next(_serial), message))
    while heap:
        yield heapq.heappop(heap)[2]


class MessageIterator:
    """(topic, type, log_time_ns, cdr_bytes) in log-time order.  The bag is indexed when the
    iterator is created (BagError then); ``truncated`` and ``dropped_bytes`` tell what an unfinished
    bag lost, ``message_count`` how many messages there are to read."""

    def __init__(self, path, topics: Optional[Iterable[str]] = None):
        bag = _open_bag(path)
        self.path, self.topics, self.finalized = str(bag.path), set(topics) if topics else None, bag.finalized
        self.truncated = any(f.dropped_bytes for f in bag.files)
        self.dropped_bytes = sum(f.dropped_bytes for f in bag.files)
        self.message_count = sum(n for f in bag.files for channel_id, n in f.counts.items()
                                 if self.topics is None or f.topic(channel_id) in self.topics)
        self._messages = _read_finalized(bag, self.topics) if bag.finalized else heapq.merge(
            *(_read_file(f, self.topics) for f in bag.files), key=lambda message: message[2])

    def __iter__(self) -> "MessageIterator":
        return self

    def __next__(self) -> tuple:
        return next(self._messages)

    def close(self) -> None:
        self._messages.close()


def iter_messages(path, topics: Optional[Iterable[str]] = None) -> MessageIterator:
    """(topic, type, log_time_ns, cdr_bytes) of every readable message, in log-time order: of a
    finalized bag, or of an unfinished one up to where its files were cut off."""
    return MessageIterator(path, topics)


def _rewrite(file: _File, chunk_size: int) -> Path:
    """Rewrite an unfinished file as a finalized one holding every whole record of it; the original
    stays beside it as <name>.unrecovered (returned), so that recover never destroys bytes."""
    tmp = file.path.with_name(file.path.name + ".recover.tmp")
    with open(file.path, "rb") as f, open(tmp, "wb") as out:
        writer = Writer(out, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        writer.start(profile="ros2", library=LIBRARY)
        schema_ids, channel_ids = {0: 0}, {}
        for r in itertools.chain.from_iterable(_groups(f, file)):
            if isinstance(r, Schema) and r.id not in schema_ids:
                schema_ids[r.id] = writer.register_schema(r.name, r.encoding, r.data)
            elif isinstance(r, Channel) and r.id not in channel_ids:
                channel_ids[r.id] = writer.register_channel(r.topic, r.message_encoding, schema_ids[r.schema_id],
                                                            dict(r.metadata))
            elif isinstance(r, Message) and r.channel_id in channel_ids:
                writer.add_message(channel_ids[r.channel_id], r.log_time, r.data, r.publish_time, r.sequence)
        writer.finish()
        out.flush()
        os.fsync(out.fileno())
    if _index_file(tmp, file.name).message_count < file.message_count:  # never fewer than were readable
        tmp.unlink()
        raise BagError(file.path, "recovery would lose messages; the file is left as it was")
    kept = file.path.with_name(file.path.name + ".unrecovered")
    os.replace(file.path, kept)
    os.replace(tmp, file.path)
    return kept


def recover(path, chunk_size: int = DEFAULT_CHUNK_SIZE) -> dict:
    """Finalize a bag whose recorder was killed: every file without summary and footer is rewritten
    keeping every complete chunk (the original kept as <name>.unrecovered), then metadata.yaml is
    written from the files.  A finalized bag is
    left as it is.  Returns what was done."""
    bag = _open_bag(path)
    if bag.directory is None:
        raise BagError(bag.path, "recover needs a bag directory (metadata.yaml is written next to the files)")
    if bag.finalized:
        return {"path": str(bag.path), "already_finalized": True, "rewritten": [], "dropped_bytes": 0,
                "message_count": sum(f.message_count for f in bag.files)}
    rewritten = [f for f in bag.files if not f.finalized]
    kept = [_rewrite(file, chunk_size).name for file in rewritten]
    fixed = _Bag(bag.path, bag.directory, bag.metadata, [_index_file(f.path, f.name) for f in bag.files], [])
    write_metadata(bag.directory, build_metadata(
        [file_information(f.name, f.start, f.end, f.message_count) for f in fixed.files],
        [{"name": name, **row} for name, row in _topic_table(fixed).items()], (bag.metadata or {}).get("custom_data")))
    return {"path": str(bag.path), "already_finalized": False, "rewritten": [f.name for f in rewritten], "kept": kept,
            "message_count": sum(f.message_count for f in fixed.files),
            "dropped_bytes": sum(f.dropped_bytes for f in rewritten)}
