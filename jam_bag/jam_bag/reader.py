"""Reading bags, finalized or not: bag_info, bag_schemas, iter_messages, recover.

A finalized bag (metadata.yaml lists every file, each with summary and footer) is read with rosbags'
AnyReader, any other with mcap's reader, file by file: by a file's summary where it has one, else by
an index of its chunks made from what mcap's StreamReader reads up to where the file was cut off (the
incomplete last record is dropped and counted).  Problems are BagErrors naming the path."""
from __future__ import annotations

import heapq
import os
import re
import struct
from collections import Counter
from contextlib import suppress
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Iterable, Optional

import yaml
import zstandard
from backports import zstd
from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, ChunkIndex, Message, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.summary import Summary
from mcap.writer import MCAP0_MAGIC, CompressionType, Writer
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag2 import ReaderError

from .writer import DEFAULT_CHUNK_SIZE, LIBRARY, METADATA_FILE, BagError, build_metadata, qos_dicts, write_metadata

_CORRUPT_MCAP = (McapError, ValueError, struct.error, zstandard.ZstdError, RuntimeError, KeyError)


class _Reader(SeekingReader):
    """mcap's reader of a file by our index of it: its summary, or the chunks _File._scan found."""

    def __init__(self, stream, summary: Summary):
        super().__init__(stream, validate_crcs=True)
        self._index = summary

    def get_summary(self) -> Summary:
        return self._index


@dataclass
class _File:
    """One .mcap file, indexed: by its own summary, or by reading it up to where it is cut off."""
    path: Path
    name: str  # as metadata.yaml lists it
    size: int = 0
    summary: Summary = field(default_factory=Summary)  # schemas, channels, chunk indexes
    counts: Counter = field(default_factory=Counter)  # channel id -> messages
    start: Optional[int] = None
    end: Optional[int] = None
    finalized: bool = False  # ends with a footer
    dropped_bytes: int = 0  # after the last whole record

    def index(self) -> "_File":
        """Index from the file's summary if it has one with all that is needed, else by _scan."""
        try:
            f = open(self.path, "rb")
        except OSError as err:
            raise BagError(self.path, f"cannot open: {err}") from None
        with f:
            self.size = os.fstat(f.fileno()).st_size
            head = f.read(len(MCAP0_MAGIC))
            if not MCAP0_MAGIC.startswith(head):
                raise BagError(self.path, "not an MCAP file (bad magic)")
            if head != MCAP0_MAGIC:
                self.dropped_bytes = len(head)  # killed right after creating the file
                return self
            summary = None
            with suppress(*_CORRUPT_MCAP, OSError):  # OSError: too short for a footer
                f.seek(-len(MCAP0_MAGIC), os.SEEK_END)
                if f.read() == MCAP0_MAGIC:
                    f.seek(0)
                    summary = SeekingReader(f).get_summary()
            stats = summary.statistics if summary else None
            if stats is None or len(summary.chunk_indexes) != stats.chunk_count or not (
                    summary.channels.keys() >= stats.channel_message_counts.keys()):
                self._scan(f)
            else:
                self.summary, self.counts, self.finalized = summary, Counter(stats.channel_message_counts), True
                if stats.message_count:
                    self.start, self.end = stats.message_start_time, stats.message_end_time
        return self

    def _scan(self, f) -> None:
        """Index record by record up to where the file is cut off, its chunks as mcap's Writer indexes
        them (only messages in chunks are read: mcap's Writer and rosbag2 write every message in one)."""
        def whole_reads(n: int = -1) -> bytes:  # mcap would parse a short read (the file ends inside a record)
            data = f.read(n)
            if 0 < n != len(data):
                raise EOFError  # which neither mcap nor zstandard raise
            return data

        f.seek(0)
        end, chunks = len(MCAP0_MAGIC), self.summary.chunk_indexes
        try:
            for record in StreamReader(SimpleNamespace(read=whole_reads), emit_chunks=True).records:
                start, end = end, f.tell()
                times = []
                for r in breakup_chunk(record, validate_crc=True) if isinstance(record, Chunk) else [record]:
                    if isinstance(r, Schema):
                        self.summary.schemas[r.id] = r
                    elif isinstance(r, Channel):
                        self.summary.channels[r.id] = r
                    elif isinstance(r, Message) and isinstance(record, Chunk):
                        if r.channel_id not in self.summary.channels:
                            raise McapError(f"a message on channel {r.channel_id}, which has no channel record")
                        self.counts[r.channel_id] += 1
                        times.append(r.log_time)
                if times:
                    chunks.append(ChunkIndex(
                        chunk_length=end - start, chunk_start_offset=start, compression=record.compression,
                        compressed_size=len(record.data), message_end_time=max(times), message_index_length=0,
                        message_index_offsets={}, message_start_time=min(times), uncompressed_size=record.uncompressed_size))
            self.finalized = True  # StreamReader ends only at the footer and the magic after it
        except EOFError:
            self.dropped_bytes = self.size - end
        except _CORRUPT_MCAP as err:
            raise BagError(self.path, f"corrupt MCAP file after byte {end}: {type(err).__name__}: {err}") from None
        if chunks:
            self.start, self.end = min(c.message_start_time for c in chunks), max(c.message_end_time for c in chunks)

    def messages(self, topics: Optional[set]):
        """(topic, type, log_time_ns, cdr_bytes) of every indexed message, in log-time order: chunk by
        chunk, mcap's reader holds a chunk's messages back until no chunk still to read can have earlier ones."""
        if not self.counts:  # no whole chunk (and no magic, perhaps): nothing to read
            return
        try:
            with open(self.path, "rb") as f:
                for schema, channel, m in _Reader(f, self.summary).iter_messages(topics, log_time_order=True):
                    yield channel.topic, schema.name if schema else "", m.log_time, bytes(m.data)
        except _CORRUPT_MCAP as err:
            raise BagError(self.path, f"corrupt MCAP file: {type(err).__name__}: {err}") from None


@dataclass
class _Bag:
    path: Path  # a bag directory, or a lone .mcap file
    metadata: Optional[dict]
    files: list
    unlisted: list  # .mcap files metadata.yaml does not list (the recorder was killed)
    finalized: bool = False  # metadata.yaml lists every file (a lone file: none), each with summary and footer


def _file_number(name: str) -> tuple:
    match = re.search(r"_(\d+)\.mcap$", name)
    return int(match.group(1)) if match else -1, name


class _UnreadableMetadata(BagError):
    """metadata.yaml is there but cannot be read: `recover` rebuilds it from the files."""


def _open_bag(path) -> _Bag:
    p = Path(path)
    if not p.exists():
        raise BagError(p, "no such bag (path does not exist)")
    if p.name == METADATA_FILE:
        p = p.parent
    elif p.is_file():
        if p.suffix != ".mcap":
            raise BagError(p, "not a bag: expected a bag directory or an .mcap file")
        lone = _File(p, p.name).index()  # complete when it ends with summary and footer (no metadata.yaml to list it)
        return _Bag(p, None, [lone], [], lone.finalized)
    metadata = None
    if (p / METADATA_FILE).exists():
        try:
            metadata = yaml.safe_load((p / METADATA_FILE).read_text(encoding="utf-8"))["rosbag2_bagfile_information"]
        except (yaml.YAMLError, OSError, UnicodeDecodeError, TypeError, KeyError) as err:
            raise _UnreadableMetadata(p / METADATA_FILE, f"unreadable metadata.yaml: {type(err).__name__}: {err} "
                                                        "(jam bag recover rebuilds it from the .mcap files)") from None
        if not isinstance(metadata, dict):
            raise _UnreadableMetadata(p / METADATA_FILE, "metadata.yaml holds no bag information "
                                                        "(jam bag recover rebuilds it from the .mcap files)")
        if metadata.get("storage_identifier", "mcap") != "mcap":
            raise BagError(p, "not a bag with mcap storage (the only one supported)")
        if metadata.get("compression_format") or metadata.get("compression_mode"):
            raise BagError(p, f"compressed bags ({metadata.get('compression_format')}/{metadata.get('compression_mode')})"
                              " are not supported")
    on_disk = sorted((q.name for q in p.glob("*.mcap") if q.is_file()), key=_file_number)
    if metadata is None and not on_disk:
        raise BagError(p, "not a rosbag2 bag (no metadata.yaml and no .mcap files)")
    listed = [str(name) for name in (metadata or {}).get("relative_file_paths") or []]
    for name in listed:
        if not (p / name).is_file():
            raise BagError(p / name, "file listed in metadata.yaml is missing")
    unlisted = [name for name in on_disk if name not in listed]
    files = [_File(p / name, name).index() for name in listed + unlisted]
    return _Bag(p, metadata, files, unlisted, metadata is not None and not unlisted and all(f.finalized for f in files))


def _topic_table(bag: _Bag) -> dict:
    """{topic: {type, count, serialization_format, type_description_hash, offered_qos_profiles}}: the
    topics metadata.yaml lists, then those only the files' channels name; counts from the files."""
    rows = [row["topic_metadata"] for row in (bag.metadata or {}).get("topics_with_message_count") or []]
    rows += [{"name": c.topic, "type": getattr(f.summary.schemas.get(c.schema_id), "name", ""),
              "serialization_format": c.message_encoding, "type_description_hash": c.metadata.get("topic_type_hash", ""),
              "offered_qos_profiles": c.metadata.get("offered_qos_profiles")}
             for f in bag.files for _, c in sorted(f.summary.channels.items())]
    table: dict = {}
    for t in rows:
        if t["name"] not in table:
            table[t["name"]] = {"type": t["type"], "count": 0, "serialization_format": t.get("serialization_format", "cdr"),
                                "type_description_hash": t.get("type_description_hash", ""),
                                "offered_qos_profiles": qos_dicts(t.get("offered_qos_profiles"))}
    for f in bag.files:
        for channel_id, n in f.counts.items():
            table[f.summary.channels[channel_id].topic]["count"] += n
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
                   "dropped_bytes": f.dropped_bytes, "message_count": f.counts.total(), "start_ns": f.start,
                   "end_ns": f.end} for f in bag.files],
        "size": sum(f.size for f in bag.files), "message_count": sum(f.counts.total() for f in bag.files),
        "start_ns": start, "end_ns": end, "duration_ns": end - start if start is not None else 0,
        "topics": _topic_table(bag), "truncated": any(f.dropped_bytes for f in bag.files),
        "dropped_bytes": sum(f.dropped_bytes for f in bag.files),
    }


def messages_recorded(path) -> int:
    """Messages readable so far in a bag being recorded: 0 while it is still being created (no
    directory, no first file, no whole chunk yet)."""
    try:
        return bag_info(path)["message_count"]
    except (BagError, OSError):
        return 0


def bag_schemas(path) -> dict[str, str]:
    """{'pkg/msg/Type': ros2msg schema text} for every type in the bag."""
    schemas: dict[str, str] = {}
    for file in _open_bag(path).files:
        for schema in file.summary.schemas.values():
            schemas.setdefault(schema.name, schema.data.decode("utf-8", errors="replace"))
    return schemas


def _read_finalized(bag: _Bag, wanted: Optional[set]):
    try:
        with AnyReader([f.path for f in bag.files]) as reader:  # one reader a file: merged by log time
            connections = [c for c in reader.connections if wanted is None or c.topic in wanted]
            for connection, log_time, data in reader.messages(connections=connections) if connections else ():
                yield connection.topic, connection.msgtype, log_time, bytes(data)
    except (AnyReaderError, ReaderError, zstd.ZstdError, KeyError) as err:
        raise BagError(bag.path, f"corrupt bag: {type(err).__name__}: {err}") from None


class MessageIterator:
    """(topic, type, log_time_ns, cdr_bytes) of every readable message, in log-time order: of a
    finalized bag, or of an unfinished one up to where its files were cut off.  The bag is indexed
    when the iterator is created (BagError then); ``truncated`` and ``dropped_bytes`` tell what an
    unfinished bag lost, ``message_count`` how many messages there are to read."""

    def __init__(self, path, topics: Optional[Iterable[str]] = None):
        bag = _open_bag(path)
        self.path, self.topics, self.finalized = str(bag.path), set(topics) if topics else None, bag.finalized
        self.truncated = any(f.dropped_bytes for f in bag.files)
        self.dropped_bytes = sum(f.dropped_bytes for f in bag.files)
        self.message_count = sum(n for f in bag.files for channel_id, n in f.counts.items()
                                 if self.topics is None or f.summary.channels[channel_id].topic in self.topics)
        self._messages = _read_finalized(bag, self.topics) if bag.finalized and bag.files else heapq.merge(
            *(f.messages(self.topics) for f in bag.files), key=lambda message: message[2])

    def __iter__(self) -> "MessageIterator":
        return self

    def __next__(self) -> tuple:
        return next(self._messages)

    def close(self) -> None:
        self._messages.close()


iter_messages = MessageIterator  # iter_messages(path, topics=None), as the callers name it


def _rewrite(file: _File, chunk_size: int) -> Path:
    """Rewrite an unfinished file as a finalized one holding every whole chunk of it; the original
    stays beside it as <name>.unrecovered (returned), so that recover never destroys bytes."""
    tmp = file.path.with_name(file.path.name + ".recover.tmp")
    with open(file.path, "rb") as f, open(tmp, "wb") as out:
        writer = Writer(out, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        writer.start(profile="ros2", library=LIBRARY)
        schema_ids = {0: 0, **{i: writer.register_schema(s.name, s.encoding, s.data)
                               for i, s in file.summary.schemas.items()}}
        channel_ids = {i: writer.register_channel(c.topic, c.message_encoding, schema_ids[c.schema_id], dict(c.metadata))
                       for i, c in file.summary.channels.items()}
        for _, _, m in _Reader(f, file.summary).iter_messages(log_time_order=False) if file.counts else ():
            writer.add_message(channel_ids[m.channel_id], m.log_time, m.data, m.publish_time, m.sequence)
        writer.finish()
        out.flush()
        os.fsync(out.fileno())
    if _File(tmp, file.name).index().counts.total() < file.counts.total():  # never fewer than were readable
        tmp.unlink()
        raise BagError(file.path, "recovery would lose messages; the file is left as it was")
    kept = file.path.with_name(file.path.name + ".unrecovered")
    os.replace(file.path, kept)
    os.replace(tmp, file.path)
    return kept


def recover(path, chunk_size: int = DEFAULT_CHUNK_SIZE) -> dict:
    """Finalize a bag whose recorder was killed: every file without summary and footer is rewritten
    keeping every complete chunk (the original kept as <name>.unrecovered), then metadata.yaml is
    written from the files; an unreadable metadata.yaml is rebuilt from them (the old one kept as
    metadata.yaml.unrecovered).  A finalized bag is left as it is.  Returns what was done."""
    replaced_metadata = False
    try:
        bag = _open_bag(path)
    except _UnreadableMetadata:
        metadata = Path(path) / METADATA_FILE if Path(path).name != METADATA_FILE else Path(path)
        metadata.replace(metadata.with_name(METADATA_FILE + ".unrecovered"))
        bag, replaced_metadata = _open_bag(metadata.parent), True
    if not bag.path.is_dir():
        raise BagError(bag.path, "recover needs a bag directory (metadata.yaml is written next to the files)")
    if bag.finalized:
        return {"path": str(bag.path), "already_finalized": True, "rewritten": [], "dropped_bytes": 0,
                "message_count": sum(f.counts.total() for f in bag.files)}
    rewritten = [f for f in bag.files if not f.finalized]
    kept = [_rewrite(file, chunk_size).name for file in rewritten]
    info = bag_info(bag.path)  # with the rewritten files
    write_metadata(bag.path, build_metadata(info["files"], info["topics"], info["custom_data"]))
    return {"path": str(bag.path), "already_finalized": False, "rewritten": [f.name for f in rewritten], "kept": kept,
            "message_count": info["message_count"], "dropped_bytes": sum(f.dropped_bytes for f in rewritten),
            "metadata_rebuilt": replaced_metadata}
