<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>redres_sim</name>
  <version>0.1.0</version>
  <description>redres plant node: integrates the manipulator in lockstep and publishes /clock and /joint_states.</description>
  <maintainer email="redres@example.com">redres maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>redres_core</exec_depend>
  <exec_depend>redres_ros</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
