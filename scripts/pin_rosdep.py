#!/usr/bin/env python3
"""Write ``test/data/rosdep/``: the rosdep entries package.xml's keys resolve to, copied from a
checkout of github.com/ros/rosdistro, for the offline check in ``test/test_rosdep.py``.

Kept: the entries of ``rosdep/base.yaml`` and ``rosdep/python.yaml`` for the system keys
package.xml names, and the names of the ROS packages it names that ``jazzy/distribution.yaml``
releases (the files are 270, 216 and 392 kB; only these entries are kept). Also recorded: keys
looked up and found in none of them (``absent``), so the test can show what an invalid key is.

Run:  python scripts/pin_rosdep.py /path/to/rosdistro   (rewrites test/data/rosdep/)
"""

from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "test" / "data" / "rosdep"
DEP_TAGS = ("depend", "buildtool_depend", "build_depend", "build_export_depend", "exec_depend", "test_depend")
# keys an earlier package.xml used, kept as examples of keys rosdep cannot resolve
LOOKED_UP = ("ament_python", "python3-threadpoolctl", "python3-threadpoolctl-pip", "python3-yourdfpy")


def package_keys(path: Path = ROOT / "package.xml") -> dict[str, list[str]]:
    """Dependency tag -> keys, in file order."""
    root = ET.parse(path).getroot()
    return {tag: [el.text.strip() for el in root.findall(tag)] for tag in DEP_TAGS}


def main(rosdistro: Path) -> None:
    base = yaml.safe_load((rosdistro / "rosdep" / "base.yaml").read_text())
    python = yaml.safe_load((rosdistro / "rosdep" / "python.yaml").read_text())
    dist = yaml.safe_load((rosdistro / "jazzy" / "distribution.yaml").read_text())
    released = {}
    for repo, r in dist["repositories"].items():
        if "release" in r:
            for pkg in r["release"].get("packages", [repo]):
                released[pkg] = repo
    keys = sorted({k for ks in package_keys().values() for k in ks} | set(LOOKED_UP))
    commit = subprocess.run(["git", "-C", str(rosdistro), "log", "-1", "--format=%H %cs"], capture_output=True,
                            text=True, check=False).stdout.strip() or "unknown"
    OUT.mkdir(parents=True, exist_ok=True)
    header = (f"# Excerpt of github.com/ros/rosdistro at {commit}: {{name}}, only the entries for the keys of\n"
              "# package.xml (scripts/pin_rosdep.py writes it; test/test_rosdep.py reads it).\n")
    for name, data in (("base.yaml", base), ("python.yaml", python)):
        part = {k: data[k] for k in keys if k in data}
        (OUT / name).write_text(header.format(name=f"rosdep/{name}") + yaml.safe_dump(part, sort_keys=True))
    ros = {k: released[k] for k in keys if k in released}
    absent = [k for k in keys if k not in base and k not in python and k not in released]
    (OUT / "jazzy_packages.yaml").write_text(
        header.format(name="jazzy/distribution.yaml (package -> repository)")
        + yaml.safe_dump({"packages": ros, "absent": absent}, sort_keys=True))


if __name__ == "__main__":
    main(Path(sys.argv[1]))
