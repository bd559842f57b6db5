"""The launch files (``launch`` itself is not installed here): each parses, defines
generate_launch_description, starts only executables that are console scripts of this package,
and is installed by setup.py under share/pls_planner/launch; the node's launch file has the
documented arguments and sets only parameters the node declares."""

from __future__ import annotations

import ast
import runpy
from pathlib import Path

import pytest
import setuptools

ROOT = Path(__file__).resolve().parent.parent
LAUNCH_FILES = sorted((ROOT / "launch").glob("*.launch.py"))


@pytest.fixture(scope="module")
def setup_kwargs():
    got = {}
    mp = pytest.MonkeyPatch()
    mp.setattr(setuptools, "setup", lambda **kw: got.update(kw))
    mp.chdir(ROOT)
    try:
        runpy.run_path(str(ROOT / "setup.py"), run_name="__main__")
    finally:
        mp.undo()
    return got


def _calls(tree: ast.AST, name: str) -> list[ast.Call]:
    return [n for n in ast.walk(tree) if isinstance(n, ast.Call)
            and (getattr(n.func, "id", None) == name or getattr(n.func, "attr", None) == name)]


def _kw(call: ast.Call, key: str):
    for k in call.keywords:
        if k.arg == key:
            return k.value
    return None


def test_launch_files_parse_and_start_console_scripts(setup_kwargs):
    assert {p.name for p in LAUNCH_FILES} >= {"pls_planner.launch.py", "pls_demo.launch.py"}
    scripts = {s.split("=")[0].strip() for s in setup_kwargs["entry_points"]["console_scripts"]}
    for path in LAUNCH_FILES:
        tree = ast.parse(path.read_text(), filename=str(path))
        assert any(isinstance(n, ast.FunctionDef) and n.name == "generate_launch_description" for n in tree.body), path
        nodes = _calls(tree, "Node")
        assert nodes, path
        for call in nodes:
            pkg, exe = _kw(call, "package"), _kw(call, "executable")
            assert isinstance(pkg, ast.Constant) and pkg.value == "pls_planner", (path.name, ast.dump(call)[:200])
            assert isinstance(exe, ast.Constant) and exe.value in scripts, (path.name, exe and ast.dump(exe))


def test_launch_files_are_installed(setup_kwargs):
    installed = dict(setup_kwargs["data_files"]).get("share/pls_planner/launch", [])
    assert sorted(Path(f).name for f in installed) == [p.name for p in LAUNCH_FILES]


def test_node_launch_arguments_and_parameters():
    from pls_planner.replan.settings import all_specs

    tree = ast.parse((ROOT / "launch" / "pls_planner.launch.py").read_text())
    args = {_kw(c, "name").value if _kw(c, "name") is not None else c.args[0].value
            for c in _calls(tree, "DeclareLaunchArgument")}
    assert args == {"params_file", "tf_prefix", "other_arm_topic", "use_sim_time", "cpu"}
    declared = {s.name for s in all_specs()} | {"use_sim_time"}
    overrides = [d for d in ast.walk(tree) if isinstance(d, ast.Dict)]
    names = {k.value for d in overrides for k in d.keys if isinstance(k, ast.Constant) and "." in str(k.value)}
    names |= {n.slice.value for n in ast.walk(tree) if isinstance(n, ast.Subscript) and isinstance(n.slice, ast.Constant)
              and "." in str(n.slice.value)}
    assert names, "no parameter overrides found"
    assert "node.cpu_affinity" in names and not names - declared, names - declared
