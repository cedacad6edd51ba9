<?xml version="1.0" encoding="UTF-8" ?>
<!-- tribodyn's loopback-only DDS profile (DEVELOPERS.md, ../shared/ROS.md).
     Applied to every tribodyn rclpy process by tribodyn.ros_env.apply_loopback_env():
     the default participant uses only UDPv4 bound to 127.0.0.1 and shared memory, with the
     initial peer 127.0.0.1, so no DDS packet leaves the machine (check: dds-leak-check). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>tribodyn_udpv4_loopback</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>tribodyn_shm</transport_id>
      <type>SHM</type>
      <!-- room for bursts of sensor blocks (default 512 KiB) -->
      <segment_size>4194304</segment_size>
    </transport_descriptor>
  </transport_descriptors>

  <participant profile_name="tribodyn_loopback_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>tribodyn_udpv4_loopback</transport_id>
        <transport_id>tribodyn_shm</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <builtin>
        <initialPeersList>
          <locator>
            <udpv4>
              <address>127.0.0.1</address>
            </udpv4>
          </locator>
        </initialPeersList>
      </builtin>
    </rtps>
  </participant>
</profiles>
