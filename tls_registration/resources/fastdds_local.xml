<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile for large point clouds between processes on one machine:
     a 256 MiB shared-memory segment (the default ~0.5 MB makes big clouds fragment and best-effort
     readers receive nothing) and UDPv4 restricted to loopback. Used by `tls-registration run` unless
     FASTDDS_DEFAULT_PROFILES_FILE is already set. A scanner on another host needs its own profile. -->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>tls_shm</transport_id>
        <type>SHM</type>
        <segment_size>268435456</segment_size>
        <maxMessageSize>134217728</maxMessageSize>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>tls_udp_loopback</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="tls_registration_local" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>tls_shm</transport_id>
          <transport_id>tls_udp_loopback</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
