"""What the ``pls`` subcommands share: the parser that reports a bad argument in one line, and
the argument types and options."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from .config import default_config_path

__all__ = ["Parser", "int_at_least", "positive_float", "names", "variant_list", "variant_name", "family", "COUNT", "COUNT0", "add_config",
           "write_json"]


class Parser(argparse.ArgumentParser):
    """A bad argument is one line, ``pls SUBCOMMAND: error: ...`` (naming the valid values),
    and exit status 2; ``--help`` shows the usage."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def int_at_least(low: int):
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer >= {low}, got {text!r}") from None
        if v < low:
            raise argparse.ArgumentTypeError(f"expected an integer >= {low}, got {v}")
        return v

    parse.__name__ = f"integer >= {low}"
    return parse


def positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}") from None
    if not v > 0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text!r}")
    return v


def names(text: str) -> tuple[str, ...]:
    """A comma-separated list of names, blanks dropped (``--kinds``, ``--exclude-families``)."""
    return tuple(v.strip() for v in text.split(",") if v.strip())


def variant_list(text: str) -> list[str]:
    """``--variants``: comma-separated variant names, each checked by :meth:`Variant.parse`."""
    from .pls import Variant

    names_ = list(names(text))
    for n in names_:
        try:
            Variant.parse(n)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    return names_


def variant_name(text: str) -> str:
    """``--variant``: one variant name, checked by :meth:`Variant.parse`."""
    names = variant_list(text)
    if len(names) != 1:
        raise argparse.ArgumentTypeError(f"expected one variant name, got {text!r}")
    return names[0]


def family(text: str) -> str:
    from .lab.data.scene_families import FAMILIES

    known = (*FAMILIES, "hard", "detour")
    if text not in known:
        raise argparse.ArgumentTypeError(f"unknown family {text!r}; choose from {', '.join(known)}")
    return text


COUNT = int_at_least(1)
COUNT0 = int_at_least(0)


def add_config(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", default=None, help=f"parameter file (default {default_config_path()})")
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")


def write_json(path: str | None, r: dict) -> None:
    """The figures of a command as a JSON file at ``path`` (None: nothing written)."""
    if path:
        Path(path).write_text(json.dumps(r, indent=2, default=float) + "\n")
