<?xml version="1.0" encoding="UTF-8" ?>
<!--
  The snake stack's Fast DDS profile (installed to share/snake_msgs_bridge/config/).
  Nodes load it by default (snake_msgs_bridge.dds_profile: FASTRTPS_DEFAULT_PROFILES_FILE and
  FASTDDS_DEFAULT_PROFILES_FILE, when the user has set neither). See docs/multi_host.md.

  Only the reliability protocol's timing changes; QoS (reliability, durability, depth) stays
  what each topic declares in snake_msgs_bridge/topics.py, transports stay Fast DDS's.
  A reliable sample lost on the wire is repaired when its writer's next HEARTBEAT makes the
  reader send a NACK: Fast DDS's default period of 3 s turns one lost UDP datagram into a
  seconds-long stall of every later sample of that topic (in-order delivery). Here:
  - writers announce unacknowledged data every 20 ms and answer a NACK at once;
  - readers answer a heartbeat at once.
  The periodic heartbeat only runs while some sample is not yet acknowledged, so an idle or
  loss-free link carries no extra traffic.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="snake_writer" is_default_profile="true">
    <times>
      <initialHeartbeatDelay><sec>0</sec><nanosec>5000000</nanosec></initialHeartbeatDelay>
      <heartbeatPeriod><sec>0</sec><nanosec>20000000</nanosec></heartbeatPeriod>
      <nackResponseDelay><sec>0</sec><nanosec>0</nanosec></nackResponseDelay>
      <nackSupressionDuration><sec>0</sec><nanosec>0</nanosec></nackSupressionDuration>
    </times>
  </data_writer>
  <data_reader profile_name="snake_reader" is_default_profile="true">
    <times>
      <initialAcknackDelay><sec>0</sec><nanosec>5000000</nanosec></initialAcknackDelay>
      <heartbeatResponseDelay><sec>0</sec><nanosec>0</nanosec></heartbeatResponseDelay>
    </times>
  </data_reader>
</profiles>
