<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pls_planner</name>
  <version>0.1.0</version>
  <description>Planning with Learned Subgoals (PLS) for a UR10e beside a moving arm: CVAE subgoals
    selected by learned planning-time estimates, range-shaped RRTConnect, time-parameterized
    JointTrajectory segments.</description>
  <!-- A project address, not a person's: replace it with a maintainer's own address. -->
  <maintainer email="pls-planner-maintainers@project.invalid">pls_planner project maintainers</maintainer>
  <license file="LICENSE">BSD-3-Clause</license>

  <!-- Every key below resolves with rosdep on Ubuntu (Jazzy's rosdistro: test/test_rosdep.py checks
       them against a pinned copy). An ament_python package needs no buildtool key.
       Run time (requirements/runtime.txt pins the pip versions the tests use); on the robot PC,
       rosdep's "-t exec" installs these alone, no test dependencies (docs/install.md). -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>action_msgs</exec_depend>
  <exec_depend>unique_identifier_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>pinocchio</exec_depend>
  <exec_depend>coal</exec_depend>
  <!-- ompl and ruckig: the ROS packages carry the libraries; their Python bindings come from the
       pip wheels ompl and ruckig (no rosdep key names those wheels). -->
  <exec_depend>ompl</exec_depend>
  <exec_depend>ruckig</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-onnxruntime-pip</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- pip only, no rosdep key: threadpoolctl, numba (pip install -r requirements/runtime.txt). -->

  <!-- Tests, training and evaluation (requirements/training.txt, requirements/test.txt). pip only,
       no rosdep key: pyarrow, ray, onnx, onnxscript, pytest-rerunfailures. -->
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-torch</test_depend>
  <test_depend>python3-scipy</test_depend>
  <test_depend>python3-matplotlib</test_depend>
  <test_depend>python3-tqdm</test_depend>
  <test_depend>python3-yourdfpy-pip</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
