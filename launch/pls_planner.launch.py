"""Start the pls_planner node.

    ros2 launch pls_planner pls_planner.launch.py tf_prefix:=ur_ other_arm_topic:=/left/joint_states cpu:=1

Arguments: ``params_file`` (default: the installed config/pls_planner.yaml), ``tf_prefix`` (the
robot's, as given to ur_robot_driver), ``other_arm_topic`` (the other arm's joint states),
``use_sim_time``, ``cpu`` (the CPUs to pin the node to, taskset -c syntax: ``1``, ``0,2-3``;
empty: not pinned).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare


def _node(context, *args, **kwargs):
    value = lambda name: LaunchConfiguration(name).perform(context)  # noqa: E731
    text = lambda name: ParameterValue(value(name), value_type=str)  # noqa: E731 - kept a string ('1', '')
    overrides = {
        "robot.tf_prefix": text("tf_prefix"),
        "node.other_arm.joint_states_topic": text("other_arm_topic"),
        "use_sim_time": value("use_sim_time").lower() in ("true", "1"),
    }
    if value("cpu"):
        overrides["node.cpu_affinity"] = text("cpu")
    # one BLAS thread: the geometry model's dense layers run in numpy where torch is not installed
    return [Node(package="pls_planner", executable="pls_planner", name="pls_planner", output="screen",
                 parameters=[value("params_file"), overrides], additional_env={"OPENBLAS_NUM_THREADS": "1"})]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("params_file", description="parameter file (keyed /** or pls_planner)",
                              default_value=PathJoinSubstitution([FindPackageShare("pls_planner"), "config",
                                                                  "pls_planner.yaml"])),
        DeclareLaunchArgument("tf_prefix", default_value="", description="the robot's tf_prefix (joint and frame names)"),
        DeclareLaunchArgument("other_arm_topic", default_value="/other_arm/joint_states",
                              description="joint states of the other arm"),
        DeclareLaunchArgument("use_sim_time", default_value="false", description="use /clock"),
        DeclareLaunchArgument("cpu", default_value="", description="CPUs to pin the node to, taskset -c syntax "
                              "('1', '0,2-3'; empty: not pinned)"),
        OpaqueFunction(function=_node),
    ])
