<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ftc_core</name>
  <version>0.1.0</version>
  <description>ROS-free core of ftc: arm models from URDF (the PUMA 600 built in; UR5, UR10, Panda from example-robot-data), re-planning, two-phase fault-tolerant control, momentum-residual detector, offline runner.</description>
  <maintainer email="ftc@example.com">ftc developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>pinocchio</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
