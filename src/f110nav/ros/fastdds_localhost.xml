<?xml version="1.0" encoding="UTF-8" ?>
<!--
  f110nav's local mode (the default): every UDP socket Fast DDS receives on is bound to 127.0.0.1.

  `f110nav.ros.configure_environment()` points FASTDDS_DEFAULT_PROFILES_FILE (and
  FASTRTPS_DEFAULT_PROFILES_FILE, for Fast DDS 2.x) here unless you set your own profile file;
  `f110nav ros nav --network` / `ros sim --network` do not use it.

  The participant gets one UDPv4 transport restricted to the loopback interface and no built-in
  transports. With ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, rmw_fastrtps (Jazzy and later) adds
  its own shared-memory transport (same-host data goes through it) and an unrestricted UDPv4
  transport after this one: the ports this transport has bound on 127.0.0.1 are then taken, so
  that transport receives nothing; it keeps two send-only sockets (README, "Network exposure").
  Fast DDS reads only the first profile file it is given: set your own, and this one is not used.
-->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>f110nav_udp_loopback</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="f110nav_loopback" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>f110nav_udp_loopback</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
    <!-- `f110nav ros goal` waits until its goal is acknowledged; a reliable reader acknowledges on
         the writer's next heartbeat, every 3 s by default: 50 ms for the goal topic. -->
    <data_writer profile_name="/nav/goal">
      <times>
        <heartbeat_period><sec>0</sec><nanosec>50000000</nanosec></heartbeat_period>
      </times>
    </data_writer>
  </profiles>
</dds>
