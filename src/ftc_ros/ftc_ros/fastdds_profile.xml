<?xml version="1.0" encoding="UTF-8" ?>
<!-- ftc's Fast DDS defaults (FASTRTPS_DEFAULT_PROFILES_FILE, set by ftc_ros.dds_env unless
     the environment names another file).  A reliable writer learns that a reader has a
     sample only from the reader's ACKNACK, which the reader sends in reply to a heartbeat;
     Fast DDS heartbeats unacknowledged data every 3 s by default, so the lockstep sim, which
     waits until every reader has acknowledged step 0, lost up to 3 s at every start.  Only
     writers with unacknowledged data send them; in realtime at 100 Hz that is every
     writer all the time, hence 100 ms and not less: a heartbeat and its ACKNACK wake both
     processes (10 a second per writer and reader). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="ftc_default_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
