cmake_minimum_required(VERSION 3.8)
project(jam_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Bearings.msg"
  "msg/BeamCommand.msg"
  "msg/DecisionRecord.msg"
  "msg/JamStatus.msg"
  "msg/EpisodeEvent.msg"
  "msg/GroundTruth.msg"
  "srv/Reload.srv"
  DEPENDENCIES builtin_interfaces std_msgs geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
