"""The CPUs a process runs on (Linux affinity), without ROS."""

from __future__ import annotations

import os

from .errors import ConfigError

__all__ = ["parse_cpu_list", "pin_process"]


def parse_cpu_list(text: str) -> set[int]:
    """CPUs in taskset's ``-c`` syntax (``"1"``, ``"0,2-3"``); empty: the empty set."""
    cpus: set[int] = set()
    for part in (p.strip() for p in text.split(",")):
        if not part:
            continue
        lo, sep, hi = part.partition("-")
        try:
            a, b = int(lo), int(hi) if sep else int(lo)
        except ValueError:
            raise ConfigError(f"not a CPU list (taskset -c syntax, e.g. '1' or '0,2-3'): {text!r}") from None
        if a < 0 or b < a:
            raise ConfigError(f"not a CPU list (taskset -c syntax, e.g. '1' or '0,2-3'): {text!r}")
        cpus.update(range(a, b + 1))
    return cpus


def pin_process(cpus: set[int]) -> set[int]:
    """Set the affinity of every thread of this process (the DDS threads started before, too) to
    ``cpus``; returns the CPUs actually used (those of ``cpus`` this process may run on).
    Raises ConfigError when none of them is available."""
    allowed = os.sched_getaffinity(0)
    use = cpus & allowed
    if not use:
        raise ConfigError(f"none of the CPUs {sorted(cpus)} is available to this process (it may use {sorted(allowed)})")
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        tids = [0]
    for tid in tids:
        try:
            os.sched_setaffinity(tid, use)
        except OSError:
            pass  # a thread that ended meanwhile
    return use
