"""Message types for bags: a type's ros2msg schema text and RIHS01 hash, by rosbags' type system
from the .msg files installed here (AMENT_PREFIX_PATH)."""
from __future__ import annotations

import os
from pathlib import Path

from rosbags.interfaces import Nodetype
from rosbags.typesys import Stores, TypesysError, get_types_from_msg, get_typestore

# Only builtin_interfaces to start with: every other type comes from its installed .msg file, so that
# schema and hash describe what the publishers on this machine send.
_store = get_typestore(Stores.EMPTY)


def normalize_type(type_name: str) -> str:
    """'pkg/Type' or 'pkg/msg/Type' -> 'pkg/msg/Type'."""
    parts = [p for p in str(type_name).strip().split("/") if p]
    if len(parts) == 2:
        parts.insert(1, "msg")
    if len(parts) != 3:
        raise ValueError(f"not a ROS message type name: {type_name!r} (expected pkg/msg/Type)")
    return "/".join(parts)


def _msg_text(full: str) -> str:
    pkg, sub, name = full.split("/")
    for prefix in filter(None, os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)):
        path = Path(prefix) / "share" / pkg / sub / f"{name}.msg"
        if path.is_file():
            return path.read_text(encoding="utf-8")
    raise LookupError(f"no .msg file for {full} on AMENT_PREFIX_PATH (source env.sh; is the package installed?)")


def _load(full: str) -> None:
    """Register a type and, first, every type its fields use."""
    if full in _store.fielddefs:
        return
    try:
        types = get_types_from_msg(_msg_text(full), full)
    except TypesysError as err:
        raise LookupError(f"{full}: unreadable .msg file: {err}") from None
    for _, (kind, arg) in types[full][1]:
        if kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            kind, arg = arg[0]
        if kind == Nodetype.NAME:
            _load(arg)
    _store.register(types)


def message_definition(type_name: str) -> str:
    """The ros2msg schema text rosbag2 stores: the type's fields, then every nested type's after a
    line of 80 '=' and 'MSG: pkg/Type'.  LookupError when a .msg file is not installed."""
    full = normalize_type(type_name)
    _load(full)
    return _store.generate_msgdef(full, ros_version=2)[0]


def type_hash(type_name: str) -> str:
    """The RIHS01 type description hash, as rosidl generates it; '' when a .msg file is missing."""
    full = normalize_type(type_name)
    try:
        _load(full)
    except LookupError:
        return ""
    return _store.hash_rihs01(full)
