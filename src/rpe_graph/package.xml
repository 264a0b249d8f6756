<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rpe_graph</name>
  <version>0.1.0</version>
  <description>The rpe-ros graph contract: topic and service names, QoS profiles, the nodes' parameters and the node lifecycle every rpe-ros node shares.</description>
  <maintainer email="maintainers@rpe-ros.dev">rpe-ros maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rpe_core</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
