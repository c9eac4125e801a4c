"""``ros2msg`` schema text and RIHS01 type hashes from the installed message definitions (no ROS imports).

The ament index of an install (a ROS prefix, or a venv with the PyPI message wheels) holds
``share/<pkg>/msg/<Type>.msg`` and, since Iron, ``share/<pkg>/msg/<Type>.json`` (the type description with
its RIHS01 hash). This module turns those into what a rosbag2 MCAP file carries:

- the schema text: the top-level definition followed by every type it depends on, each after a line of 80
  ``=`` and a line ``MSG: pkg/Type`` (``docs/message_definition_encoding.md`` in rosbag2). The definitions are
  written in normalised form (comments, blank lines and default values dropped, constants first, nested
  types fully qualified as ``pkg/Type``), the same text rosbags' ``Typestore.generate_msgdef`` produces, so
  every reader (rosbags, mcap-ros2-support, Foxglove, PlotJuggler) parses it;
- the RIHS01 type hash (channel metadata ``topic_type_hash``, ``type_description_hash`` in metadata.yaml),
  read from the installed ``.json`` when present, else computed the way ``rosidl_generator_type_description``
  does.

``get_schema("sensor_msgs/msg/JointState")`` is the entry point; ``sensor_msgs/JointState`` is accepted too.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = [
    "SCHEMA_ENCODING",
    "MessageSchema",
    "SchemaNotFoundError",
    "find_definition",
    "get_schema",
    "msgdef_text",
    "normalize_msgtype",
    "share_dirs",
    "type_hash",
]

SCHEMA_ENCODING = "ros2msg"
_SEPARATOR = "=" * 80

# rosidl type ids (type_description_interfaces/msg/FieldType.msg). A .msg ``char`` is IDL ``uint8`` (3), as the
# installed .json descriptions show; ``byte`` is IDL ``octet`` (16).
_TYPE_IDS: dict[str, int] = {
    "int8": 2, "uint8": 3, "int16": 4, "uint16": 5, "int32": 6, "uint32": 7, "int64": 8, "uint64": 9,
    "float32": 10, "float64": 11, "float128": 12, "char": 3, "wchar": 14, "bool": 15, "byte": 16,
    "string": 17, "wstring": 18,
}
_BOUNDED_STRING_ID = 21
_BOUNDED_WSTRING_ID = 22
_NESTED_ID = 1
_ARRAY_OFFSET, _BOUNDED_SEQUENCE_OFFSET, _SEQUENCE_OFFSET = 48, 96, 144
_PRIMITIVES = frozenset(_TYPE_IDS)
# ROS 1 style names still accepted by the ROS 2 .msg parser
_ALIASES = {"time": "builtin_interfaces/msg/Time", "duration": "builtin_interfaces/msg/Duration"}


class SchemaNotFoundError(LookupError):
    """No installed definition for a message type (or for one of its dependencies)."""


@dataclass(frozen=True)
class MessageSchema:
    """What an MCAP schema record and a rosbag2 topic need for one message type."""

    name: str  # "pkg/msg/Type"
    text: str  # concatenated ros2msg definition
    type_hash: str  # "RIHS01_<64 hex>"
    encoding: str = SCHEMA_ENCODING

    @property
    def data(self) -> bytes:
        return self.text.encode()


@dataclass(frozen=True)
class _Field:
    name: str
    base: str  # primitive name or "pkg/msg/Type"
    string_bound: int  # string<=N / wstring<=N, 0 = unbounded
    array: str  # "" scalar, "array", "bounded", "sequence"
    size: int  # array length or sequence bound


@dataclass(frozen=True)
class _Constant:
    name: str
    typ: str
    value: str


@dataclass(frozen=True)
class _Definition:
    msgtype: str
    constants: tuple[_Constant, ...]
    fields: tuple[_Field, ...]


def normalize_msgtype(msgtype: str) -> str:
    """``pkg/Type`` or ``pkg/msg/Type`` → ``pkg/msg/Type``."""
    parts = [p for p in msgtype.strip().split("/") if p]
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    if len(parts) == 3 and parts[1] == "msg":
        return "/".join(parts)
    raise SchemaNotFoundError(f"not a message type name: {msgtype!r} (expected pkg/msg/Type)")


def _short(msgtype: str) -> str:
    pkg, _, name = msgtype.split("/")
    return f"{pkg}/{name}"


def share_dirs() -> list[Path]:
    """Where to look for ``<pkg>/msg/<Type>.msg``: ``$AMENT_PREFIX_PATH`` entries, then ``sys.prefix``."""
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    seen: list[Path] = []
    for prefix in prefixes:
        share = Path(prefix) / "share"
        if share.is_dir() and share not in seen:
            seen.append(share)
    return seen


def find_definition(msgtype: str, suffix: str = ".msg") -> Path | None:
    """The installed ``share/<pkg>/msg/<Type><suffix>`` for ``msgtype``, or None."""
    pkg, _, name = normalize_msgtype(msgtype).split("/")
    for share in share_dirs():
        candidate = share / pkg / "msg" / f"{name}{suffix}"
        if candidate.is_file():
            return candidate
    return None


def _resolve(typ: str, package: str) -> str:
    if typ in _ALIASES:
        return _ALIASES[typ]
    if "/" in typ:
        return normalize_msgtype(typ)
    if typ == "Header":
        return "std_msgs/msg/Header"
    return f"{package}/msg/{typ}"


def _constant_value(typ: str, raw: str) -> str:
    """Render a constant the way rosbags does (parsed value, Python formatting)."""
    raw = raw.strip()
    if typ in ("string", "wstring") or typ.startswith(("string<=", "wstring<=")):
        if len(raw) >= 2 and raw[0] == raw[-1] and raw[0] in "'\"":
            return raw[1:-1]
        return raw
    if typ == "bool":
        return str(raw.lower() in ("true", "1"))
    if typ in ("float32", "float64", "float128"):
        return str(float(raw))
    return str(int(raw, 0))


def _strip_comment(line: str) -> str:
    quote = ""
    for i, ch in enumerate(line):
        if quote:
            if ch == quote:
                quote = ""
        elif ch in "'\"":
            quote = ch
        elif ch == "#":
            return line[:i]
    return line


def _parse_type(typ: str, package: str, msgtype: str) -> tuple[str, int, str, int]:
    array, size = "", 0
    if typ.endswith("]"):
        base, _, bracket = typ[:-1].partition("[")
        if not bracket:
            array = "sequence"
        elif bracket.startswith("<="):
            array, size = "bounded", int(bracket[2:])
        else:
            array, size = "array", int(bracket)
        typ = base
    string_bound = 0
    for string_type in ("string<=", "wstring<="):
        if typ.startswith(string_type):
            string_bound = int(typ[len(string_type):])
            typ = string_type[:-2]
    if typ not in _PRIMITIVES:
        typ = _resolve(typ, package)
    if not typ:
        raise SchemaNotFoundError(f"{msgtype}: cannot parse field type {typ!r}")
    return typ, string_bound, array, size


def _parse(msgtype: str, text: str) -> _Definition:
    package = msgtype.split("/")[0]
    constants: list[_Constant] = []
    fields: list[_Field] = []
    for raw_line in text.splitlines():
        line = raw_line.strip()
        if not line or line.startswith("#"):
            continue
        typ, _, rest = line.partition(" ")
        rest = rest.strip()
        if "=" in _strip_comment(rest) and _strip_comment(rest).split("=")[0].strip().isupper():
            name, _, value = rest.partition("=")
            if typ not in ("string", "wstring") and not typ.startswith(("string<=", "wstring<=")):
                value = _strip_comment(value)
            constants.append(_Constant(name.strip(), typ, _constant_value(typ, value)))
            continue
        rest = _strip_comment(rest).strip()
        if not rest:
            raise SchemaNotFoundError(f"{msgtype}: cannot parse line {raw_line!r}")
        name = rest.split()[0]  # anything after the name is a default value: not part of the schema
        base, string_bound, array, size = _parse_type(typ, package, msgtype)
        fields.append(_Field(name, base, string_bound, array, size))
    return _Definition(msgtype, tuple(constants), tuple(fields))


@functools.cache
def _definition(msgtype: str) -> _Definition:
    path = find_definition(msgtype)
    if path is None:
        dirs = ", ".join(str(d) for d in share_dirs()) or "(none)"
        raise SchemaNotFoundError(
            f"no installed definition for {msgtype}: looked for <share>/{msgtype}.msg under {dirs} "
            "(set AMENT_PREFIX_PATH or install the message package)"
        )
    return _parse(msgtype, path.read_text(encoding="utf-8"))


def _field_text(field: _Field) -> str:
    if field.base in _PRIMITIVES:
        typ = f"{field.base}<={field.string_bound}" if field.string_bound else field.base
    else:
        typ = _short(field.base)
    if field.array == "sequence":
        typ += "[]"
    elif field.array == "bounded":
        typ += f"[<={field.size}]"
    elif field.array == "array":
        typ += f"[{field.size}]"
    return f"{typ} {field.name}"


def _body(definition: _Definition) -> str:
    lines = [f"{c.typ} {c.name}={c.value}" for c in definition.constants]
    lines += [_field_text(f) for f in definition.fields]
    lines.append("")
    return "\n".join(lines)


def _dependencies(msgtype: str, found: dict[str, None]) -> None:
    """Depth-first, pre-order, first occurrence: the order rosbag2 and rosbags write them in."""
    for field in _definition(msgtype).fields:
        if field.base not in _PRIMITIVES and field.base not in found:
            found[field.base] = None
            _dependencies(field.base, found)


def msgdef_text(msgtype: str) -> str:
    """The concatenated ``ros2msg`` definition of ``msgtype`` and its dependencies."""
    msgtype = normalize_msgtype(msgtype)
    deps: dict[str, None] = {}
    _dependencies(msgtype, deps)
    parts = [_body(_definition(msgtype))]
    parts += [f"{_SEPARATOR}\nMSG: {_short(dep)}\n{_body(_definition(dep))}" for dep in deps]
    return "".join(parts)


def _hash_field(field: _Field) -> dict[str, Any]:
    offset = {"": 0, "array": _ARRAY_OFFSET, "bounded": _BOUNDED_SEQUENCE_OFFSET, "sequence": _SEQUENCE_OFFSET}
    nested = ""
    if field.base not in _PRIMITIVES:
        type_id, nested = _NESTED_ID, field.base
    elif field.string_bound:
        type_id = _BOUNDED_STRING_ID if field.base == "string" else _BOUNDED_WSTRING_ID
    else:
        type_id = _TYPE_IDS[field.base]
    return {
        "name": field.name,
        "type": {
            "type_id": type_id + offset[field.array],
            "capacity": field.size,
            "string_capacity": field.string_bound,
            "nested_type_name": nested,
        },
    }


def _hash_struct(msgtype: str) -> dict[str, Any]:
    fields = _definition(msgtype).fields or (_Field("structure_needs_at_least_one_member", "uint8", 0, "", 0),)
    return {"type_name": msgtype, "fields": [_hash_field(f) for f in fields]}


def _computed_hash(msgtype: str) -> str:
    deps: dict[str, None] = {}
    _dependencies(msgtype, deps)
    description = {
        "type_description": _hash_struct(msgtype),
        "referenced_type_descriptions": [_hash_struct(dep) for dep in sorted(deps)],
    }
    return "RIHS01_" + hashlib.sha256(json.dumps(description).encode()).hexdigest()


@functools.cache
def type_hash(msgtype: str) -> str:
    """RIHS01 hash of ``msgtype``: from the installed ``.json`` type description, else computed."""
    msgtype = normalize_msgtype(msgtype)
    path = find_definition(msgtype, ".json")
    if path is not None:
        try:
            for entry in json.loads(path.read_text(encoding="utf-8")).get("type_hashes", []):
                if entry.get("type_name") == msgtype and str(entry.get("hash_string", "")).startswith("RIHS01_"):
                    return str(entry["hash_string"])
        except (OSError, ValueError, AttributeError):
            pass  # unreadable description: compute instead
    return _computed_hash(msgtype)


@functools.cache
def get_schema(msgtype: str) -> MessageSchema:
    """Schema name, ``ros2msg`` text and RIHS01 hash for ``msgtype`` (``pkg/msg/Type`` or ``pkg/Type``)."""
    name = normalize_msgtype(msgtype)
    return MessageSchema(name=name, text=msgdef_text(name), type_hash=type_hash(name))
