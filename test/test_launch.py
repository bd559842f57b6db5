"""The launch files (``launch`` itself is not installed here): each parses, defines
generate_launch_description, starts only executables that are console scripts of this package,
and is installed by setup.py under share/pls_planner/launch; the node's launch file has the
documented arguments, sets only parameters the node declares, and passes a value only for an
argument given, so a parameter file's values hold otherwise (launch and launch_ros are stood in
for by recording classes)."""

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


class _Launch:
    """Stand-ins for the launch and launch_ros classes the node's launch file uses (neither is
    installed here), recording what it builds: its arguments with their defaults, and the Node
    it starts for a given set of arguments, as ``ros2 launch`` would."""

    def __init__(self):
        import types

        self.nodes: list[dict] = []
        launch, actions, subst = (types.ModuleType(n) for n in ("launch", "launch.actions", "launch.substitutions"))
        ros, ros_actions, ros_desc, ros_subst = (types.ModuleType(n) for n in (
            "launch_ros", "launch_ros.actions", "launch_ros.parameter_descriptions", "launch_ros.substitutions"))
        launch.LaunchDescription = lambda entities: list(entities)

        class DeclareLaunchArgument:
            def __init__(self, name, default_value="", description=""):
                self.name, self.default_value, self.description = name, default_value, description

        class OpaqueFunction:
            def __init__(self, function):
                self.function = function

        class LaunchConfiguration:
            def __init__(self, name):
                self.name = name

            def perform(self, context):
                return context.launch_configurations[self.name]

        class ParameterValue:
            def __init__(self, value, value_type=None):
                self.value, self.value_type = value, value_type

        actions.DeclareLaunchArgument, actions.OpaqueFunction = DeclareLaunchArgument, OpaqueFunction
        subst.LaunchConfiguration = LaunchConfiguration
        subst.PathJoinSubstitution = lambda parts: "/".join(str(p) for p in parts)
        ros_actions.Node = lambda **kw: self.nodes.append(kw) or kw
        ros_desc.ParameterValue = ParameterValue
        ros_subst.FindPackageShare = lambda pkg: f"<share of {pkg}>"
        self.modules = {"launch": launch, "launch.actions": actions, "launch.substitutions": subst,
                        "launch_ros": ros, "launch_ros.actions": ros_actions,
                        "launch_ros.parameter_descriptions": ros_desc, "launch_ros.substitutions": ros_subst}
        self.ParameterValue = ParameterValue

    def run(self, monkeypatch, **args) -> tuple[dict, dict]:
        """The launch file's arguments (name -> default) and the Node it starts with ``args``."""
        import sys
        import types

        for name, mod in self.modules.items():
            monkeypatch.setitem(sys.modules, name, mod)
        ns = runpy.run_path(str(ROOT / "launch" / "pls_planner.launch.py"))
        entities = ns["generate_launch_description"]()
        declared = {e.name: e.default_value for e in entities if hasattr(e, "default_value")}
        unknown = set(args) - set(declared)
        assert not unknown, unknown
        context = types.SimpleNamespace(launch_configurations={**declared, **args})
        (fn,) = [e.function for e in entities if hasattr(e, "function")]
        (node,) = fn(context)
        return declared, node

    def effective(self, node: dict) -> dict:
        """The node's parameter values as launch_ros passes them: each file, then each dict, in
        order, a later one winning (the files keyed /** or by the node's name)."""
        import yaml

        out: dict = {}

        def flat(d, prefix=""):
            for k, v in d.items():
                if isinstance(v, dict):
                    flat(v, f"{prefix}{k}.")
                else:
                    out[f"{prefix}{k}"] = v

        for entry in node["parameters"]:
            if isinstance(entry, dict):
                out.update({k: v.value if isinstance(v, self.ParameterValue) else v for k, v in entry.items()})
                continue
            data = yaml.safe_load(Path(entry).read_text())
            for key in ("/**", "pls_planner", "/pls_planner"):
                if key in data:
                    flat(data[key]["ros__parameters"])
        return out


def test_node_launch_arguments_and_parameters(monkeypatch):
    from pls_planner.replan.settings import all_specs

    declared, node = _Launch().run(monkeypatch, params_file=str(ROOT / "config" / "pls_planner.yaml"), cpu="1",
                                   tf_prefix="ur_", other_arm_topic="/left/joint_states", other_arm_enabled="false",
                                   use_sim_time="true", namespace="cell_a")
    assert set(declared) == {"params_file", "namespace", "tf_prefix", "other_arm_topic", "other_arm_enabled",
                             "use_sim_time", "cpu"}
    assert all(v == "" for k, v in declared.items() if k != "params_file")
    assert node["namespace"] == "cell_a" and node["executable"] == "pls_planner"
    overrides = node["parameters"][1]
    assert set(overrides) <= {s.name for s in all_specs()} | {"use_sim_time"}
    assert overrides["node.other_arm.enabled"] is False and overrides["use_sim_time"] is True
    assert overrides["node.cpu_affinity"].value == "1" and overrides["node.cpu_affinity"].value_type is str


def test_a_params_file_keeps_its_values_unless_an_argument_is_given(monkeypatch, tmp_path):
    """The my_cell.yaml recipe of docs/ur-driver.md: the file's tf_prefix, other-arm topic and
    sim time reach the node when the launch is given the file alone."""
    import yaml

    cell = tmp_path / "my_cell.yaml"
    cell.write_text(yaml.safe_dump({"/**": {"ros__parameters": {
        "use_sim_time": True, "robot": {"tf_prefix": "ur_"},
        "node": {"other_arm": {"joint_states_topic": "/left/joint_states", "enabled": False},
                 "cpu_affinity": "2"}}}}))
    launch = _Launch()
    _declared, node = launch.run(monkeypatch, params_file=str(cell))
    assert node["parameters"] == [str(cell)] and "namespace" not in node
    got = launch.effective(node)
    assert got["robot.tf_prefix"] == "ur_" and got["node.other_arm.joint_states_topic"] == "/left/joint_states"
    assert got["use_sim_time"] is True and got["node.other_arm.enabled"] is False and got["node.cpu_affinity"] == "2"
    # a given argument wins over the file; the others keep the file's values
    _declared, node = launch.run(monkeypatch, params_file=str(cell), tf_prefix="left_", use_sim_time="false")
    got = launch.effective(node)
    assert got["robot.tf_prefix"] == "left_" and got["use_sim_time"] is False
    assert got["node.other_arm.joint_states_topic"] == "/left/joint_states"
    with pytest.raises(ValueError, match="other_arm_enabled"):
        launch.run(monkeypatch, params_file=str(cell), other_arm_enabled="maybe")


def test_the_my_cell_recipe_of_the_docs_reaches_the_node(monkeypatch, tmp_path):
    import re

    from pls_planner.replan.settings import all_specs

    text = (ROOT / "docs" / "ur-driver.md").read_text()
    blocks = [b for b in re.findall(r"```yaml\n(.*?)```", text, re.S) if "base_pose" in b]
    assert len(blocks) == 1
    cell = tmp_path / "my_cell.yaml"
    cell.write_text(blocks[0])
    launch = _Launch()
    _declared, node = launch.run(monkeypatch, params_file=str(cell))
    got = launch.effective(node)
    assert set(got) <= {s.name for s in all_specs()}, set(got) - {s.name for s in all_specs()}
    assert got["robot.tf_prefix"] == "ur_" and got["node.other_arm.joint_states_topic"] == "/other/joint_states"
    assert got["node.other_arm.base_pose"] == [1.4, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]
