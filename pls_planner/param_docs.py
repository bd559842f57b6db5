"""Reference tables and yaml files generated from :func:`~pls_planner.params.param` fields: the
pieces of ``docs/parameters.md``, ``docs/lab-parameters.md`` and the shipped yaml files.

:func:`table` writes one markdown table per section of a configuration dataclass, :func:`yaml_file`
a yaml file that sets every field to its default with its sentence as a comment.
"""

from __future__ import annotations

import dataclasses
import json
from typing import Any

from .params import walk_params

__all__ = ["value_text", "range_text", "table", "nested_yaml", "yaml_file"]


def value_text(v: Any) -> str:
    """``v`` as yaml writes it (floats keep a decimal point, strings are quoted)."""
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        s = repr(v)
        mant, _, exp = s.partition("e")
        return f"{mant}.0e{exp}" if exp and "." not in mant else s
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(value_text(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k}: {value_text(x)}" for k, x in v.items()) + "}"
    if isinstance(v, str):
        return json.dumps(v)
    return str(v)


def _num(x: float) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


def range_text(low: float | None, high: float | None, choices: tuple[str, ...] = (), each: bool = False) -> str:
    if choices:
        return "one of " + ", ".join(f"`{c}`" for c in choices)
    pre = "each " if each else ""
    if low is not None and high is not None:
        return f"{pre}{_num(low)} to {_num(high)}"
    if low is not None:
        return f"{pre}>= {_num(low)}"
    return ""


def _rows(cls: type, prefix: str) -> dict[str, list[tuple[str, dataclasses.Field, Any]]]:
    out: dict[str, list[tuple[str, dataclasses.Field, Any]]] = {}
    for name, f, default in walk_params(cls, prefix):
        out.setdefault(name.rsplit(".", 1)[0], []).append((name, f, default))
    return out


def table(cls: type, prefix: str, sections: dict[str, str]) -> list[str]:
    """Markdown lines: one ``## `section` `` heading and table per section of ``cls`` (fields
    named ``prefix`` + their dotted path); ``sections``: a sentence per section."""
    lines: list[str] = []
    for section, rows in _rows(cls, prefix).items():
        lines += [f"## `{section}`", "", sections.get(section, ""), "",
                  "| parameter | default | unit | range | description |", "|---|---|---|---|---|"]
        for name, f, default in rows:
            md = f.metadata
            text = value_text(default).replace("|", "\\|")
            if len(text) > 40:
                text = text[:37] + "..."
            rng = range_text(md["low"], md["high"], md["choices"], isinstance(default, tuple))
            lines.append(f"| `{name}` | `{text}` | {md['unit']} | {rng} | {md['doc']} |")
        lines.append("")
    return lines


def nested_yaml(entries: list[tuple[str, list[str]]], indent: str) -> list[str]:
    """Yaml lines of dotted names: each (name, lines) opens the sections of its name that the
    previous one did not, then writes ``lines`` (the first ``leaf: value  # comment``, more below
    it) at the leaf's depth; ``indent``: the prefix of the top level."""
    out: list[str] = []
    opened: list[str] = []
    for name, lines in entries:
        path = name.split(".")[:-1]
        common = 0
        while common < min(len(opened), len(path)) and opened[common] == path[common]:
            common += 1
        out += [indent + "  " * depth + f"{path[depth]}:" for depth in range(common, len(path))]
        opened = path
        out += [indent + "  " * len(path) + line for line in lines]
    return out


def yaml_file(cls: type, top: str, header: list[str]) -> str:
    """A yaml file ``top: {...}`` setting every field of ``cls`` to its default, each with its
    sentence (and unit) as a comment; ``header``: comment lines above it."""
    entries = []
    for name, f, default in walk_params(cls):
        leaf = name.rsplit(".", 1)[-1]
        note = f"  # {f.metadata['doc']}" + (f" [{f.metadata['unit']}]" if f.metadata["unit"] else "")
        if isinstance(default, tuple) and default and isinstance(default[0], tuple):
            entries.append((name, [f"{leaf}:{note}"] + [f"  - {value_text(row)}" for row in default]))
        else:
            entries.append((name, [f"{leaf}: {value_text(default)}{note}"]))
    return "\n".join([f"# {h}" if h else "#" for h in header] + [f"{top}:"] + nested_yaml(entries, "  ")) + "\n"
