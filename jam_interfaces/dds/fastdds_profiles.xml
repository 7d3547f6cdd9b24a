<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS defaults for the jammer system's nodes (env.sh points FASTRTPS_DEFAULT_PROFILES_FILE here
  unless it is set already; the ROS QoS of each topic is applied on top by rmw_fastrtps).

  nackSupressionDuration: Fast DDS's default of 0 s arms the writer's NACK-suppression timer afresh
  after every sample it sends to a reliable reader, so each publish wakes the DDS event thread, which
  then preempts the publishing thread (measured with perf sched_switch: 68 % of the simulator's
  context switches, about 13 per lockstep step). With 50 ms the timer stays armed across a run of
  samples and the event thread wakes about 20 times a second. What it changes: a NACK for a sample
  sent less than 50 ms ago is ignored (that sample is still in flight); it is repaired at the next
  heartbeat, as any other loss. Positive acknowledgements, and so wait_for_all_acked, are unchanged.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <data_writer profile_name="jam_default_data_writer" is_default_profile="true">
      <times>
        <nackSupressionDuration>
          <sec>0</sec>
          <nanosec>50000000</nanosec>
        </nackSupressionDuration>
      </times>
    </data_writer>
  </profiles>
</dds>
