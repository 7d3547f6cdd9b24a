"""rosbag2 metadata, version 9 (Jazzy): BagError, offered QoS profiles, metadata.yaml."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Optional, Sequence

import yaml
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import ReaderError
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos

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


def file_information(name: str, start: Optional[int], end: Optional[int], count: int) -> dict:
    start = start or 0
    return {"path": name, "starting_time": {"nanoseconds_since_epoch": start},
            "duration": {"nanoseconds": (end or start) - start}, "message_count": count}


def build_metadata(files: Sequence[dict], topics: Sequence[dict], custom_data: Optional[dict] = None) -> dict:
    """metadata.yaml's content from file_information() dicts and topic dicts (name, type,
    serialization_format, offered_qos_profiles, type_description_hash, count)."""
    used = [(f["starting_time"]["nanoseconds_since_epoch"], f["duration"]["nanoseconds"]) for f in files
            if f["message_count"]]
    start = min((t for t, _ in used), default=0)
    end = max((t + d for t, d in used), default=start)
    return {"rosbag2_bagfile_information": {
        "version": 9, "storage_identifier": "mcap", "duration": {"nanoseconds": end - start},
        "starting_time": {"nanoseconds_since_epoch": start}, "message_count": sum(f["message_count"] for f in files),
        "topics_with_message_count": [{"topic_metadata": {
            "name": t["name"], "type": t["type"], "serialization_format": t.get("serialization_format") or "cdr",
            "offered_qos_profiles": qos_dicts(t["offered_qos_profiles"]) or qos_dicts([DEFAULT_QOS]),
            "type_description_hash": t["type_description_hash"]}, "message_count": t["count"]} for t in topics],
        "compression_format": "", "compression_mode": "", "relative_file_paths": [f["path"] for f in files],
        "files": list(files), "custom_data": custom_data or None, "ros_distro": "jazzy",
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


def load_metadata(directory: Path) -> Optional[dict]:
    """rosbag2_bagfile_information of a bag directory (None without metadata.yaml)."""
    path = Path(directory) / METADATA_FILE
    if not path.exists():
        return None
    try:
        info = yaml.safe_load(path.read_text(encoding="utf-8"))["rosbag2_bagfile_information"]
    except (yaml.YAMLError, OSError, UnicodeDecodeError, TypeError, KeyError) as err:
        raise BagError(path, f"unreadable metadata.yaml: {type(err).__name__}: {err}") from None
    if not isinstance(info, dict) or info.get("storage_identifier", "mcap") != "mcap":
        raise BagError(directory, "not a bag with mcap storage (the only one supported)")
    if info.get("compression_format") or info.get("compression_mode"):
        raise BagError(directory, f"compressed bags ({info.get('compression_format')}/{info.get('compression_mode')}) "
                                  "are not supported")
    return info
