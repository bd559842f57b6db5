"""The one configuration mechanism: :func:`param` fields of frozen dataclasses, and the one
builder that makes such a dataclass from a (nested) mapping.

Every configuration of the project is declared this way: the core (:mod:`pls_planner.config`),
the node (:class:`pls_planner.replan.settings.NodeSettings`), the learned layer
(:mod:`pls_planner.learning.config`), the dataset and the proposal labels
(:mod:`pls_planner.lab.data`). Each field holds its default once, with a sentence, its unit and
its range; the node's parameter descriptors, ``docs/parameters.md`` and the shipped yaml files
are generated from them (:mod:`pls_planner.param_docs`).

- :func:`param`: declare a field; :func:`walk_params`: every field of a dataclass, nested ones
  with dotted names;
- :func:`build`: the dataclass from a mapping, each value checked against its field's type
  (unknown keys, wrong types: :class:`~pls_planner.errors.ConfigError` naming the key);
- :class:`ParamSpec`, :func:`spec_of`, :func:`check_value`: one field as a ROS-style parameter
  (kind, range, choices) and the check of a proposed value;
- :func:`flatten` / :func:`unflatten` (dotted names), :func:`merge` (nested override).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, fields
from typing import Any, Callable, Iterator, Mapping

from .errors import ConfigError

__all__ = ["param", "walk_params", "build", "merge", "ParamSpec", "spec_of", "check_value", "kind_of", "flatten",
           "unflatten"]


def param(default: Any, doc: str, *, unit: str = "", low: float | None = None, high: float | None = None,
          choices: tuple[str, ...] = (), read_only: bool = False, check: Any = None) -> Any:
    """A configuration field: its one default, a sentence saying what it does, its unit and its
    range (``low``/``high`` inclusive, None: open; ``choices``: the allowed strings);
    ``read_only``: a node parameter fixed after start-up; ``check``: a function of the value that
    returns why it is refused (None: accepted). A mutable default (a dict) is copied per instance."""
    metadata = {"doc": doc, "unit": unit, "low": low, "high": high, "choices": tuple(choices),
                "read_only": read_only, "check": check}
    if isinstance(default, dict):
        return field(default_factory=lambda: dict(default), metadata=metadata)
    return field(default=default, metadata=metadata)


def _default(f: dataclasses.Field) -> Any:
    return f.default if f.default is not dataclasses.MISSING else f.default_factory()


def walk_params(cls: type, prefix: str = "") -> Iterator[tuple[str, dataclasses.Field, Any]]:
    """(dotted name, field, default) of every :func:`param` field of ``cls`` and of the
    dataclasses nested in it, in declaration order."""
    for f in fields(cls):
        default = _default(f)
        if dataclasses.is_dataclass(default):
            yield from walk_params(type(default), f"{prefix}{f.name}.")
        else:
            yield f"{prefix}{f.name}", f, default


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{where}: expected a number, got {value!r}")
    return float(value)


def _convert(value: Any, default: Any, where: str) -> Any:
    """``value`` as the type of ``default`` (a dataclass, tuple, dict, bool, int, float, str or
    None: taken as given, a list as a tuple)."""
    if dataclasses.is_dataclass(default):
        return build(type(default), value, where)
    if default is None:
        return tuple(value) if isinstance(value, list) else value
    if isinstance(default, tuple):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        if default and isinstance(default[0], tuple):  # a list of records, e.g. [frame, x, y, z]
            row = default[0]
            out = []
            for i, v in enumerate(value):
                if not isinstance(v, (list, tuple)) or len(v) != len(row):
                    raise ConfigError(f"{where}[{i}]: expected {len(row)} values, got {v!r}")
                out.append(tuple(_convert(x, d, f"{where}[{i}]") for x, d in zip(v, row)))
            return tuple(out)
        if not default:  # no element to type the values by: taken as given
            return tuple(value)
        return tuple(_convert(v, default[0], f"{where}[{i}]") for i, v in enumerate(value))
    if isinstance(default, dict):
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where}: expected a mapping, got {value!r}")
        return {str(k): _number(v, f"{where}.{k}") for k, v in value.items()}
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true/false, got {value!r}")
        return value
    if isinstance(default, int):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if isinstance(default, float):
        return _number(value, where)
    return str(value)


def build(cls: type, data: Mapping[str, Any] | None, where: str):
    """``cls`` (a dataclass of :func:`param` fields, nested ones included) from ``data``; missing
    keys take their defaults. Raises ConfigError naming ``where`` and the key on an unknown key,
    a value of the wrong type, or what the dataclass's own checks refuse."""
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where}: expected a mapping, got {type(data).__name__}")
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; known: {sorted(known)}")
    kwargs = {name: _convert(value, _default(known[name]), f"{where}.{name}") for name, value in data.items()}
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise ConfigError(f"{where}: {exc}") from exc


def merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """Nested dict merge: values of ``over`` win; mappings merge key by key."""
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = merge(out[k], v)
        else:
            out[k] = v
    return out


@dataclass(frozen=True)
class ParamSpec:
    """One parameter. ``kind``: bool | integer | double | string | double_array | string_array.
    ``low``/``high``: inclusive numeric range (descriptor range for scalars, checked per element
    for arrays); ``choices``: allowed strings; ``check``: extra validation returning a reason or
    None; ``read_only``: fixed after start-up."""

    name: str
    default: Any
    description: str
    kind: str
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] = ()
    read_only: bool = False
    check: Callable[[Any], str | None] | None = field(default=None, compare=False)
    unit: str = ""


def kind_of(value: Any) -> str:
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, int):
        return "integer"
    if isinstance(value, float):
        return "double"
    if isinstance(value, str):
        return "string"
    if isinstance(value, (list, tuple)):
        if all(isinstance(v, str) for v in value) and value:
            return "string_array"
        return "double_array"
    raise ConfigError(f"unsupported parameter value {value!r}")


def spec_of(name: str, f: Any, default: Any, read_only: bool = False) -> ParamSpec:
    """The :class:`ParamSpec` of a :func:`param` field named ``name``."""
    md = f.metadata
    if "doc" not in md:
        raise ConfigError(f"{name}: declared without param() (no description, unit or range)")
    value = list(default) if isinstance(default, tuple) else default
    kind = kind_of(value) if not (isinstance(value, list) and not value) else "string_array"
    if kind == "double_array":
        value = [float(x) for x in value]
    return ParamSpec(name, value, md["doc"], kind, md["low"], md["high"], md["choices"], md["read_only"] or read_only,
                     md["check"], md["unit"])


def check_value(spec: ParamSpec, value: Any) -> str | None:
    """None when ``value`` fits ``spec`` (kind, range, choices, its check); else the reason."""
    k = spec.kind
    if k == "bool" and not isinstance(value, bool):
        return f"{spec.name}: expected true/false, got {value!r}"
    if k == "integer" and (isinstance(value, bool) or not isinstance(value, int)):
        return f"{spec.name}: expected an integer, got {value!r}"
    if k == "double" and (isinstance(value, bool) or not isinstance(value, (int, float))):
        return f"{spec.name}: expected a number, got {value!r}"
    if k == "string" and not isinstance(value, str):
        return f"{spec.name}: expected a string, got {value!r}"
    if k in ("double_array", "string_array") and not isinstance(value, (list, tuple)):
        return f"{spec.name}: expected a list, got {value!r}"
    nums = []
    if k in ("integer", "double"):
        nums = [value]
    elif k == "double_array":
        nums = list(value)
    for x in nums:
        if isinstance(x, float) and not math.isfinite(x):
            return f"{spec.name}: must be finite, got {x!r}"
        if spec.low is not None and x < spec.low:
            return f"{spec.name}: {x!r} is below the minimum {spec.low}"
        if spec.high is not None and x > spec.high:
            return f"{spec.name}: {x!r} is above the maximum {spec.high}"
    if spec.choices and value not in spec.choices:
        return f"{spec.name}: {value!r} is not one of {list(spec.choices)}"
    if spec.check is not None:
        reason = spec.check(value)
        if reason:
            return f"{spec.name}: {reason}"
    return None


def flatten(data: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in data.items():
        name = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten(v, name + "."))
        else:
            out[name] = list(v) if isinstance(v, tuple) else v
    return out


def unflatten(flat: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name, v in flat.items():
        parts = name.split(".")
        d = out
        for p in parts[:-1]:
            d = d.setdefault(p, {})
        d[parts[-1]] = list(v) if isinstance(v, tuple) else v
    return out
