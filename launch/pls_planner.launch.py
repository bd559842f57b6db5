"""Start the pls_planner node.

    ros2 launch pls_planner pls_planner.launch.py params_file:=my_cell.yaml
    ros2 launch pls_planner pls_planner.launch.py tf_prefix:=ur_ other_arm_topic:=/left/joint_states cpu:=1

Arguments: ``params_file`` (default: the installed config/pls_planner.yaml), ``namespace`` (the
node's namespace), ``tf_prefix`` (the robot's, as given to ur_robot_driver), ``other_arm_topic``
(the other arm's joint states), ``other_arm_enabled`` (true/false), ``use_sim_time``
(true/false), ``cpu`` (the CPUs to pin the node to, taskset -c syntax: ``1``, ``0,2-3``).

Every argument but ``params_file`` is empty by default, and an empty argument passes nothing:
the parameter file's value (or the node's default) holds. A given argument overrides the file.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare

# argument -> (parameter, kind): text stays a string ('1', 'ur_'), flag is true/false
OVERRIDES = {
    "tf_prefix": ("robot.tf_prefix", "text"),
    "other_arm_topic": ("node.other_arm.joint_states_topic", "text"),
    "other_arm_enabled": ("node.other_arm.enabled", "flag"),
    "use_sim_time": ("use_sim_time", "flag"),
    "cpu": ("node.cpu_affinity", "text"),
}
FLAGS = {"true": True, "1": True, "false": False, "0": False}


def _node(context, *args, **kwargs):
    value = lambda name: LaunchConfiguration(name).perform(context).strip()  # noqa: E731
    overrides = {}
    for arg, (param, kind) in OVERRIDES.items():
        v = value(arg)
        if not v:
            continue  # not given: the parameter file's value holds
        if kind == "flag":
            if v.lower() not in FLAGS:
                raise ValueError(f"launch argument {arg}: expected true or false, got {v!r}")
            overrides[param] = FLAGS[v.lower()]
        else:
            overrides[param] = ParameterValue(v, value_type=str)
    parameters = [value("params_file")] + ([overrides] if overrides else [])
    extra = {"namespace": value("namespace")} if value("namespace") else {}
    # one BLAS thread: the geometry model's dense layers run in numpy where torch is not installed
    return [Node(package="pls_planner", executable="pls_planner", name="pls_planner", output="screen",
                 parameters=parameters, additional_env={"OPENBLAS_NUM_THREADS": "1"}, **extra)]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("params_file", description="parameter file (keyed /** or pls_planner)",
                              default_value=PathJoinSubstitution([FindPackageShare("pls_planner"), "config",
                                                                  "pls_planner.yaml"])),
        DeclareLaunchArgument("namespace", default_value="", description="the node's namespace (empty: none)"),
        DeclareLaunchArgument("tf_prefix", default_value="",
                              description="the robot's tf_prefix (joint and frame names; empty: the file's)"),
        DeclareLaunchArgument("other_arm_topic", default_value="",
                              description="joint states of the other arm (empty: the file's)"),
        DeclareLaunchArgument("other_arm_enabled", default_value="",
                              description="true/false: plan around the other arm (empty: the file's)"),
        DeclareLaunchArgument("use_sim_time", default_value="", description="true/false: use /clock (empty: the "
                              "file's)"),
        DeclareLaunchArgument("cpu", default_value="", description="CPUs to pin the node to, taskset -c syntax "
                              "('1', '0,2-3'; empty: the file's)"),
        OpaqueFunction(function=_node),
    ])
