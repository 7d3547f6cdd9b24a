<?xml version="1.0"?>
<!-- The live system for a full ROS 2 Jazzy install: `ros2 launch jam_training jam_system.launch.xml`.
     The same nodes and parameters as `jam up` (tests/test_launch.py checks that they agree), for the
     default two-jammer scenarios. Without launch installed, use `jam up`. -->
<launch>
  <arg name="scenario" default="paper_2v2" description="preset name or YAML file"/>
  <arg name="seed" default="0" description="episode k uses seed + k"/>
  <arg name="episodes" default="0" description="0 = until stopped"/>
  <arg name="policy" default="" description="policy checkpoint; empty = the shipped default"/>
  <arg name="mode" default="lockstep" description="lockstep | realtime"/>
  <arg name="rate" default="10.0" description="steps per second of sim time"/>
  <arg name="action_mode" default="auto" description="auto (as the policy file recommends) | stochastic | deterministic"/>
  <arg name="deterministic" default="false" description="true: the same as action_mode:=deterministic (as jam up --deterministic)"/>
  <arg name="command_timeout" default="1.0" description="lockstep: seconds before a missing beam holds"/>
  <arg name="record" default="" description="bag directory; empty = no recording"/>
  <arg name="flush_interval" default="1.0" description="recorder: seconds between forced chunk ends (a SIGKILL loses at most that)"/>

  <node pkg="jam_bag" exec="recorder" name="recorder" output="screen"
        unless="$(eval '\'$(var record)\' == \'\'')">
    <param name="output" value="$(var record)"/>
    <param name="flush_interval" value="$(var flush_interval)"/>
    <param name="topics" value="['/clock:rosgraph_msgs/msg/Clock', '/world/ground_truth:jam_interfaces/msg/GroundTruth', '/world/jam_status:jam_interfaces/msg/JamStatus', '/world/episode:jam_interfaces/msg/EpisodeEvent', '/world/markers:visualization_msgs/msg/MarkerArray', '/jammer_0/bearings:jam_interfaces/msg/Bearings', '/jammer_0/beam_command:jam_interfaces/msg/BeamCommand', '/jammer_0/decision:jam_interfaces/msg/DecisionRecord', '/jammer_0/beam_state:jam_interfaces/msg/BeamState', '/jammer_1/bearings:jam_interfaces/msg/Bearings', '/jammer_1/beam_command:jam_interfaces/msg/BeamCommand', '/jammer_1/decision:jam_interfaces/msg/DecisionRecord', '/jammer_1/beam_state:jam_interfaces/msg/BeamState']"/>
  </node>
  <node pkg="jam_agent" exec="agent" name="agent" namespace="jammer_0" output="screen">
    <param name="scenario" value="$(var scenario)"/>
    <param name="seed" value="$(var seed)"/>
    <param name="policy_path" value="$(var policy)"/>
    <param name="action_mode" value="$(eval '\'deterministic\' if \'$(var deterministic)\'.lower() == \'true\' else \'$(var action_mode)\'')"/>
  </node>
  <node pkg="jam_agent" exec="agent" name="agent" namespace="jammer_1" output="screen">
    <param name="scenario" value="$(var scenario)"/>
    <param name="seed" value="$(var seed)"/>
    <param name="policy_path" value="$(var policy)"/>
    <param name="action_mode" value="$(eval '\'deterministic\' if \'$(var deterministic)\'.lower() == \'true\' else \'$(var action_mode)\'')"/>
  </node>
  <node pkg="jam_sim" exec="simulator" name="simulator" output="screen">
    <param name="scenario" value="$(var scenario)"/>
    <param name="seed" value="$(var seed)"/>
    <param name="episodes" value="$(var episodes)"/>
    <param name="mode" value="$(var mode)"/>
    <param name="rate" value="$(var rate)"/>
    <param name="command_timeout" value="$(var command_timeout)"/>
    <param name="wait_for_recorder" value="$(eval '\'$(var record)\' != \'\'')"/>
  </node>
</launch>
