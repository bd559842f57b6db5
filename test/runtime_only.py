"""Run Python as a runtime-only install would: the training, dataset and evaluation modules
(requirements/training.txt) cannot be imported. ``python test/runtime_only.py -m MODULE ARGS``
or ``python test/runtime_only.py -c CODE ARGS``; at exit the process prints which of them were
imported anyway (none: ``RUNTIME_ONLY_LEAKS []``)."""

from __future__ import annotations

import atexit
import importlib.abc
import runpy
import sys
from pathlib import Path

BLOCKED = ("torch", "onnx", "onnxscript", "pyarrow", "ray", "matplotlib", "scipy", "tqdm", "triton")


class _Blocker(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ModuleNotFoundError(f"No module named {name!r} (blocked: runtime-only install)", name=name)
        return None


def install() -> None:
    sys.meta_path.insert(0, _Blocker())
    atexit.register(lambda: print("RUNTIME_ONLY_LEAKS",
                                  sorted({k.split(".")[0] for k in sys.modules} & set(BLOCKED)), flush=True))


if __name__ == "__main__":
    root = str(Path(__file__).resolve().parent.parent)
    if root not in sys.path:
        sys.path.insert(0, root)
    install()
    mode, target, *rest = sys.argv[1:]
    sys.argv = [target, *rest]
    if mode == "-m":
        runpy.run_module(target, run_name="__main__", alter_sys=True)
    else:
        exec(compile(target, "<runtime_only>", "exec"), {"__name__": "__main__"})
