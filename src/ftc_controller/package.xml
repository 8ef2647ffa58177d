<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ftc_controller</name>
  <version>0.1.0</version>
  <description>ftc controller node: nominal and two-phase fault-tolerant control.</description>
  <maintainer email="ftc@example.com">ftc developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>ftc_core</exec_depend>
  <exec_depend>ftc_ros</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
