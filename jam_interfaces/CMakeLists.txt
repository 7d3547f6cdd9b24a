cmake_minimum_required(VERSION 3.8)
project(jam_interfaces)

find_package(ament_cmake REQUIRED)
find_package(ament_cmake_python REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Bearings.msg"
  "msg/BeamState.msg"
  "msg/BeamCommand.msg"
  "msg/DecisionRecord.msg"
  "msg/JamStatus.msg"
  "msg/EpisodeEvent.msg"
  "msg/GroundTruth.msg"
  "srv/Reload.srv"
  DEPENDENCIES builtin_interfaces std_msgs geometry_msgs
)

# The topic contract and the codecs (messages <-> the core's records) as a Python package of
# its own name: the rosidl-generated package already owns the name jam_interfaces.
ament_python_install_package(jam_contract)

# Fast DDS defaults for the nodes (env.sh sets FASTRTPS_DEFAULT_PROFILES_FILE to it)
install(FILES dds/fastdds_profiles.xml DESTINATION share/${PROJECT_NAME}/dds)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
