"""Every dependency key of package.xml resolves with rosdep on Ubuntu Noble for Jazzy, offline,
against a pinned excerpt of ros/rosdistro (test/data/rosdep, written by scripts/pin_rosdep.py):
a ROS package released in jazzy/distribution.yaml, or a system key of rosdep/base.yaml or
rosdep/python.yaml with an Ubuntu rule (apt packages or a pip key). Run-time keys are exactly the
run-time install (requirements/runtime.txt); test and training packages are test_depend only."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parent.parent
PINNED = ROOT / "test" / "data" / "rosdep"
DEP_TAGS = ("depend", "buildtool_depend", "build_depend", "build_export_depend", "exec_depend", "test_depend")
OS, CODENAME = "ubuntu", "noble"
# pip distribution names of the run-time install that are ROS packages (their keys are ROS names)
ROS_WHEELS = {"ros-jazzy-rclpy": "rclpy", "ros-jazzy-common-interfaces": "std_msgs", "pin": "pinocchio",
              "coal": "coal", "ompl": "ompl", "ruckig": "ruckig"}
APT_TO_PIP = {"yaml": "pyyaml"}


def _keys() -> dict[str, list[str]]:
    root = ET.parse(ROOT / "package.xml").getroot()
    return {tag: [el.text.strip() for el in root.findall(tag)] for tag in DEP_TAGS}


@pytest.fixture(scope="module")
def rosdistro():
    def load(name):
        return yaml.safe_load((PINNED / name).read_text()) or {}

    jazzy = load("jazzy_packages.yaml")
    return {"ros": jazzy["packages"], "absent": jazzy["absent"], "system": {**load("base.yaml"), **load("python.yaml")}}


def resolve(key: str, db: dict) -> tuple[str, list[str]] | None:
    """How rosdep installs ``key`` on Ubuntu Noble: ("ros", [package]), ("apt", [...]) or ("pip",
    [...]); None when it cannot (no rule, or a rule that says the OS has none)."""
    if key in db["ros"]:
        return "ros", [key]
    rule = db["system"].get(key)
    if not isinstance(rule, dict):
        return None
    rule = rule.get(OS, rule.get("*"))
    if isinstance(rule, dict) and not ({"pip", "apt"} & set(rule)):  # per codename
        rule = rule.get(CODENAME, rule.get("*"))
    if rule is None:
        return None
    if isinstance(rule, list):
        return "apt", list(rule)
    for installer in ("apt", "pip"):
        if installer in rule:
            spec = rule[installer]
            pkgs = spec.get("packages", []) if isinstance(spec, dict) else list(spec)
            return installer, pkgs
    return None


def test_every_key_resolves_on_ubuntu_for_jazzy(rosdistro):
    keys = _keys()
    unresolved = {k for ks in keys.values() for k in ks if resolve(k, rosdistro) is None}
    assert not unresolved, (f"no rosdep rule for {sorted(unresolved)} on {OS} {CODENAME}; if the key is new, rerun "
                            "scripts/pin_rosdep.py against a ros/rosdistro checkout first")
    assert not keys["buildtool_depend"] or all(resolve(k, rosdistro) for k in keys["buildtool_depend"])


def test_keys_known_to_be_invalid_are_refused(rosdistro):
    """The check can fail: the keys rosdep could not locate (ament_python, a threadpoolctl key)."""
    assert {"ament_python", "python3-threadpoolctl"} <= set(rosdistro["absent"])
    for key in rosdistro["absent"]:
        assert resolve(key, rosdistro) is None
        assert key not in {k for ks in _keys().values() for k in ks}
    torch = resolve("python3-torch", rosdistro)
    assert torch == ("apt", ["python3-torch"])


def _runtime_requirements() -> set[str]:
    names = set()
    for line in (ROOT / "requirements" / "runtime.txt").read_text().splitlines():
        line = line.split("#")[0].strip()
        if line:
            names.add(re.split(r"[\[=<>~ ]", line)[0].lower())
    return names


def _pip_names(key: str, db: dict) -> set[str]:
    kind, pkgs = resolve(key, db)
    if kind == "ros":
        return {k for k, v in ROS_WHEELS.items() if v == key} or {key}
    if kind == "pip":
        return {p.lower() for p in pkgs}
    return {APT_TO_PIP.get(p.removeprefix("python3-"), p.removeprefix("python3-")).lower() for p in pkgs}


def test_run_time_keys_are_the_run_time_install_and_test_packages_are_test_depend_only(rosdistro):
    keys = _keys()
    runtime = _runtime_requirements()
    exec_pip = set().union(*(_pip_names(k, rosdistro) for k in keys["exec_depend"] + keys["depend"]))
    # every run-time requirement has its key, or is named in package.xml as pip only
    xml_text = (ROOT / "package.xml").read_text()
    pip_only = {n for n in runtime - exec_pip if re.search(rf"pip only[^>]*\b{re.escape(n)}\b", xml_text)}
    assert runtime - exec_pip - pip_only == set(), runtime - exec_pip - pip_only
    assert pip_only == {"threadpoolctl", "numba"}  # numba: Noble's apt numba is older than the pinned one
    # nothing of the test or training sets is a run-time key
    for req in ("test.txt", "training.txt"):
        others = set()
        for line in (ROOT / "requirements" / req).read_text().splitlines():
            line = line.split("#")[0].strip()
            if line and not line.startswith("-r"):
                others.add(re.split(r"[\[=<>~ ]", line)[0].lower())
        assert not (others - runtime) & exec_pip, (req, (others - runtime) & exec_pip)
    test_pip = set().union(*(_pip_names(k, rosdistro) for k in keys["test_depend"]))
    assert {"torch", "scipy", "matplotlib", "pytest"} <= test_pip
    assert not test_pip & exec_pip


def test_the_pinned_excerpt_is_what_the_script_writes():
    text = (PINNED / "python.yaml").read_text()
    assert text.startswith("# Excerpt of github.com/ros/rosdistro at ")
    pinned = yaml.safe_load(text)
    used = {k for ks in _keys().values() for k in ks}
    assert set(pinned) <= used | {"python3-yourdfpy"}, set(pinned) - used
