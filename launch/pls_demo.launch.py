"""The two-arm demo: the pls_planner node beside the simulated UR10e driver and the second arm
crossing the table (the scenario of ``make demo``), and the goal sent once the other arm moves.

    ros2 launch pls_planner pls_demo.launch.py

Arguments: ``params_file``, ``speed_scaling`` (the simulated controller's, 0-1), ``goal_delay_s``
(when the goal is sent after start-up; the other arm starts after ``other_arm_delay_s``).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess, IncludeLaunchDescription, TimerAction
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare

from pls_planner.robot import UR_JOINTS
from pls_planner.sim.scenario import G_GOAL


def generate_launch_description():
    share = FindPackageShare("pls_planner")
    goal = ("{name: [" + ", ".join(f"'{n}'" for n in UR_JOINTS) + "], position: ["
            + ", ".join(f"{v:.6f}" for v in G_GOAL) + "]}")
    return LaunchDescription([
        DeclareLaunchArgument("params_file", default_value=PathJoinSubstitution([share, "config", "pls_planner.yaml"])),
        DeclareLaunchArgument("speed_scaling", default_value="1.0", description="simulated speed scaling (0-1)"),
        DeclareLaunchArgument("other_arm_delay_s", default_value="3.0"),
        DeclareLaunchArgument("goal_delay_s", default_value="5.0"),
        Node(package="pls_planner", executable="pls_sim", name="ur_sim", output="screen",
             parameters=[{"speed_scaling": ParameterValue(LaunchConfiguration("speed_scaling"), value_type=float)}]),
        Node(package="pls_planner", executable="pls_other_arm", name="other_arm_sim", output="screen",
             parameters=[{"start_delay_s": ParameterValue(LaunchConfiguration("other_arm_delay_s"), value_type=float)}]),
        IncludeLaunchDescription(PythonLaunchDescriptionSource(PathJoinSubstitution([share, "launch",
                                                                                     "pls_planner.launch.py"])),
                                 launch_arguments={"params_file": LaunchConfiguration("params_file")}.items()),
        TimerAction(period=LaunchConfiguration("goal_delay_s"), actions=[
            ExecuteProcess(cmd=["ros2", "topic", "pub", "--once", "/pls_planner/goal_joints", "sensor_msgs/msg/JointState",
                                goal], output="screen")]),
    ])
