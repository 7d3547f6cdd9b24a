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


def _load(type_name: str) -> str:
    """Register a type from its .msg file and, first, every type its fields use; returns its full name."""
    full = normalize_type(type_name)
    if full in _store.fielddefs:
        return full
    pkg, sub, name = full.split("/")
    paths = [Path(prefix, "share", pkg, sub, f"{name}.msg")
             for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if prefix]
    path = next((p for p in paths if p.is_file()), None)
    if path is None:
        raise LookupError(f"no .msg file for {full} on AMENT_PREFIX_PATH (source env.sh; is the package installed?)")
    try:
        types = get_types_from_msg(path.read_text(encoding="utf-8"), full)
    except TypesysError as err:
        raise LookupError(f"{full}: unreadable .msg file: {err}") from None
    for _, (kind, arg) in types[full][1]:
        if kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            kind, arg = arg[0]
        if kind == Nodetype.NAME:
            _load(arg)
    _store.register(types)
    return full


def message_definition(type_name: str) -> str:
    """The ros2msg schema text rosbag2 stores: the type's fields, then every nested type's after a
    line of 80 '=' and 'MSG: pkg/Type'.  LookupError when a .msg file is not installed."""
    return _store.generate_msgdef(_load(type_name), ros_version=2)[0]


def type_hash(type_name: str) -> str:
    """The RIHS01 type description hash, as rosidl generates it; '' when a .msg file is missing."""
    try:
        full = _load(type_name)
    except LookupError:
        return ""
    return _store.hash_rihs01(full)
