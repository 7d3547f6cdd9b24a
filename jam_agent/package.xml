<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>jam_agent</name>
  <version>0.1.0</version>
  <description>Decentralized jammer agent: particle-filter beliefs, frozen actor and the ROS 2 agent node.</description>
  <maintainer email="dev@jammer-project.org">Jammer Project</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>jam_interfaces</exec_depend>
  <exec_depend>jam_sim</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
