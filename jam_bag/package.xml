<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>jam_bag</name>
  <version>0.1.0</version>
  <description>rosbag2-compatible bags (metadata.yaml + MCAP) without rosbag2: the bag library, the recorder and player nodes and the `jam bag` commands.</description>
  <maintainer email="dev@jammer-project.org">Jammer Project</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>jam_interfaces</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
