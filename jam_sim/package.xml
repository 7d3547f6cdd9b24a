<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>jam_sim</name>
  <version>0.1.0</version>
  <description>Jammer world simulator: the 2D world, sensing model, rewards, presets and the ROS 2 simulator node.</description>
  <maintainer email="dev@jammer-project.org">Jammer Project</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>jam_interfaces</exec_depend>
  <exec_depend>std_srvs</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
