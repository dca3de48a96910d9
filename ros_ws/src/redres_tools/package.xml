<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>redres_tools</name>
  <version>0.1.0</version>
  <description>redres tools: the redres CLI (sim, launch, param, analyze, compare, animate, play, study, bag repair), bag I/O and recorder.</description>
  <maintainer email="redres@example.com">redres maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>redres_core</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- pip-only (no rosdep key in Jazzy); installed from requirements.txt -->
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-mcap-pip</exec_depend>
  <exec_depend>python3-mcap-ros2-support-pip</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
