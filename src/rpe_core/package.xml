<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rpe_core</name>
  <version>0.1.0</version>
  <description>ROS-free learning core of rpe-ros: replay storage, sum tree, the six replay strategies (uniform, PER, LAP, LA3P, MaPER, RPE-PER), the EMCN critic, TD3 and SAC, and the in-process trainer rpe-train.</description>
  <maintainer email="maintainers@rpe-ros.dev">rpe-ros maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-torch</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
