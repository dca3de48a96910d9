<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>redres_bag</name>
  <version>0.1.0</version>
  <description>redres bags: rosbag2 metadata, MCAP writer, the fast reader and its CDR decoder, repair, the headless bag (no rclpy).</description>
  <maintainer email="redres@example.com">redres maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>redres_core</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-mcap-pip</exec_depend>
  <exec_depend>python3-mcap-ros2-support-pip</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
