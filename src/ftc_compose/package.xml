<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ftc_compose</name>
  <version>0.1.0</version>
  <description>ftc's nodes composed into one process, spun by one executor (rclpy has no component container); they still talk over DDS.</description>
  <maintainer email="ftc@example.com">ftc developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>ftc_ros</exec_depend>
  <exec_depend>ftc_sim</exec_depend>
  <exec_depend>ftc_supervisor</exec_depend>
  <exec_depend>ftc_controller</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
