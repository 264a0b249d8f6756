<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rpe_core</name>
  <version>0.1.0</version>
  <description>ROS-free learning core of rpe-ros: replay storage, sum tree, the six replay strategies (uniform, PER, LAP, LA3P, MaPER, RPE-PER), the EMCN critic, TD3 and SAC, the in-process trainer rpe-train, and rosbag2 MCAP bag I/O (rpe_core.bags).</description>
  <maintainer email="maintainers@rpe-ros.dev">rpe-ros maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-torch</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- bag I/O (rpe_core.bags): pip packages, pinned in constraints.txt -->
  <exec_depend>python3-mcap</exec_depend>
  <exec_depend>python3-rosbags</exec_depend>
  <exec_depend>python3-zstandard</exec_depend>
  <exec_depend>python3-ruamel.yaml</exec_depend>
  <exec_depend>python3-h5py</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
