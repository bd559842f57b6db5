"""Message factories: one builder code path for rclpy messages and rosbags messages.

A factory is a callable ``factory(msgtype, **fields) -> message`` where ``msgtype`` is the ROS 2
name (``"sensor_msgs/msg/JointState"``) and ``fields`` are plain Python values (numbers, strings,
lists, nested messages already built by the same factory). Fields left out take the message's
default. Two factories ship here:

- :class:`GeneratedFactory`: the rosidl-generated Python classes (``sensor_msgs.msg.JointState``),
  which is what rclpy publishes. The classes are imported by name on first use; ``rclpy`` itself is
  never imported.
- :class:`RosbagsFactory`: the dataclasses of a rosbags typestore (``get_typestore(Stores.ROS2_JAZZY)``),
  what rosbags serializes into a bag. Every field must be given to those constructors, so missing
  fields are filled with defaults from the typestore's field definitions, and numeric sequences
  become numpy arrays of the right dtype.

:func:`as_factory` accepts a factory, a typestore, a mapping ``msgtype -> class``, a message class
(its flavour: a generated class, or a rosbags class with the Jazzy typestore), or None (the
generated classes).
"""

from __future__ import annotations

import importlib
from typing import Any, Callable, Mapping, Protocol

import numpy as np

__all__ = ["MessageFactory", "GeneratedFactory", "RosbagsFactory", "ClassMapFactory", "as_factory",
           "msgtype_of", "byte_value"]


class MessageFactory(Protocol):
    def __call__(self, msgtype: str, **fields: Any) -> Any: ...


def _split(msgtype: str) -> tuple[str, str, str]:
    parts = msgtype.split("/")
    if len(parts) == 2:  # "pkg/Name"
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(parts):
        raise ValueError(f"message type must look like 'pkg/msg/Name', got {msgtype!r}")
    return parts[0], parts[1], parts[2]


def msgtype_of(msg: Any) -> str:
    """ROS 2 type name of a message object of either flavour (``"sensor_msgs/msg/JointState"``)."""
    name = getattr(msg, "__msgtype__", None)
    if isinstance(name, str):
        return name
    cls = type(msg)
    mod = cls.__module__.split(".")  # sensor_msgs.msg._joint_state
    if len(mod) >= 2:
        return f"{mod[0]}/{mod[1]}/{cls.__name__}"
    raise ValueError(f"not a ROS message: {msg!r}")


def byte_value(v: Any) -> int:
    """A ``byte`` field as an int: rclpy gives ``bytes`` of length 1, rosbags an int."""
    if isinstance(v, (bytes, bytearray)):
        return int(v[0]) if len(v) else 0
    return int(v)


class GeneratedFactory:
    """Builds rosidl-generated message classes (the ones rclpy publishes)."""

    def __init__(self) -> None:
        self._classes: dict[str, type] = {}
        self._byte_fields: dict[str, frozenset[str]] = {}

    def cls(self, msgtype: str) -> type:
        c = self._classes.get(msgtype)
        if c is None:
            pkg, kind, name = _split(msgtype)
            c = getattr(importlib.import_module(f"{pkg}.{kind}"), name)
            self._classes[msgtype] = c
            types = getattr(c, "_fields_and_field_types", {})
            self._byte_fields[msgtype] = frozenset(k for k, t in types.items() if t in ("octet", "byte"))
        return c

    def __call__(self, msgtype: str, **fields: Any) -> Any:
        c = self.cls(msgtype)
        bytes_ = self._byte_fields[msgtype]
        kw = {}
        for k, v in fields.items():
            if k in bytes_ and isinstance(v, (int, np.integer)):
                v = bytes([int(v)])
            elif isinstance(v, np.ndarray) and v.dtype.kind == "f" and v.ndim == 1:
                v = v.astype(np.float64).tolist()  # accepted by every float sequence field
            kw[k] = v
        return c(**kw)


_NUMPY = {"bool": np.bool_, "byte": np.uint8, "char": np.uint8, "int8": np.int8, "uint8": np.uint8,
          "int16": np.int16, "uint16": np.uint16, "int32": np.int32, "uint32": np.uint32,
          "int64": np.int64, "uint64": np.uint64, "float32": np.float32, "float64": np.float64}


class RosbagsFactory:
    """Builds the dataclasses of a rosbags typestore, filling defaults for missing fields."""

    def __init__(self, typestore: Any):
        self.typestore = typestore

    def _default_base(self, base: str) -> Any:
        if base == "string" or base == "wstring":
            return ""
        if base == "bool":
            return False
        if base in ("float32", "float64"):
            return 0.0
        return 0

    def _default(self, node: tuple) -> Any:
        kind = int(node[0])
        if kind == 1:  # BASE
            return self._default_base(node[1][0])
        if kind == 2:  # NAME: nested message
            return self(node[1])
        if kind == 3:  # ARRAY: fixed size
            (sub, size) = node[1]
            if int(sub[0]) == 1 and sub[1][0] in _NUMPY:
                return np.zeros(size, dtype=_NUMPY[sub[1][0]])
            return [self._default(sub) for _ in range(size)]
        if kind == 4:  # SEQUENCE
            sub = node[1][0]
            if int(sub[0]) == 1 and sub[1][0] in _NUMPY:
                return np.zeros(0, dtype=_NUMPY[sub[1][0]])
            return []
        raise ValueError(f"unsupported field definition {node!r}")

    def _coerce(self, node: tuple, value: Any) -> Any:
        kind = int(node[0])
        if kind in (3, 4):
            sub = node[1][0]
            if int(sub[0]) == 1 and sub[1][0] in _NUMPY:
                return np.asarray(value, dtype=_NUMPY[sub[1][0]])
            return list(value)
        if kind == 1:
            base = node[1][0]
            if base in ("byte", "char", "octet") and isinstance(value, (bytes, bytearray)):
                return byte_value(value)
            if base in ("float32", "float64"):
                return float(value)
            if base == "bool":
                return bool(value)
            if base not in ("string", "wstring"):
                return int(value)
        return value

    def __call__(self, msgtype: str, **fields: Any) -> Any:
        pkg, kind, name = _split(msgtype)
        full = f"{pkg}/{kind}/{name}"
        try:
            _consts, defs = self.typestore.fielddefs[full]
        except KeyError as exc:
            raise ValueError(f"type {full!r} is not in the typestore") from exc
        known = {n for n, _ in defs}
        unknown = sorted(set(fields) - known)
        if unknown:
            raise ValueError(f"{full}: unknown field(s) {unknown}")
        kw = {}
        for fname, node in defs:
            kw[fname] = self._coerce(node, fields[fname]) if fname in fields else self._default(node)
        return self.typestore.types[full](**kw)


class ClassMapFactory:
    """Builds from an explicit mapping ``msgtype -> message class`` (constructors taking keyword
    fields, as the generated classes do)."""

    def __init__(self, classes: Mapping[str, Callable[..., Any]]):
        self.classes = dict(classes)
        self._generated = GeneratedFactory()

    def __call__(self, msgtype: str, **fields: Any) -> Any:
        c = self.classes.get(msgtype)
        if c is None:
            return self._generated(msgtype, **fields)
        return c(**fields)


_DEFAULT: GeneratedFactory | None = None


def as_factory(x: Any = None) -> MessageFactory:
    """A factory from ``x``: None (generated classes), a typestore, a mapping of classes, a message
    class (any message of its flavour), or a factory callable (returned as is)."""
    global _DEFAULT
    if x is None:
        if _DEFAULT is None:
            _DEFAULT = GeneratedFactory()
        return _DEFAULT
    if hasattr(x, "fielddefs") and hasattr(x, "types"):
        return RosbagsFactory(x)
    if isinstance(x, Mapping):
        return ClassMapFactory(x)
    if isinstance(x, type):  # a message class: build that flavour
        if hasattr(x, "_fields_and_field_types"):
            return as_factory(None)
        if hasattr(x, "__msgtype__") and x.__module__.startswith("rosbags"):
            from rosbags.typesys import Stores, get_typestore

            return RosbagsFactory(get_typestore(Stores.ROS2_JAZZY))
        raise TypeError(f"{x!r} is not a ROS message class")
    if callable(x):
        return x
    raise TypeError(f"cannot make a message factory from {x!r}")
