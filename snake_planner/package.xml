<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>snake_planner</name>
  <version>0.1.0</version>
  <description>Obstacle scenes, exact clearance with FCL, collision-free cycloidal planning and teleoperation for the snake robot.</description>
  <maintainer email="eng@snake-robotics.dev">Snake Robotics Engineering</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>snake_description</exec_depend>
  <exec_depend>snake_kinematics</exec_depend>
  <exec_depend>snake_dynamics</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>snake_msgs_bridge</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>coal</exec_depend>
  <exec_depend>python3-numba</exec_depend>

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_lint</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
