<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS (rmw_fastrtps_cpp) profiles of the contact-planning nodes, loaded through
     FASTRTPS_DEFAULT_PROFILES_FILE unless the user has set it (posture_generator_node.py,
     use_service_profiles).

     A service's response writer waits for the calling client's response reader to be
     discovered before it answers, for at most its reliability max_blocking_time (rmw_fastrtps,
     rmw_response.cpp), and drops the answer after that ("failed to send response (timeout):
     client will not receive response"). Fast DDS's default, 100 ms, lost the immediate BUSY or
     error answers to freshly created clients of a burst in the test suite (the caller then
     waited for ever). The profile "service" is the one rmw_fastrtps applies to every service's
     response writer; only max_blocking_time is changed, everything ROS sets is set again over
     it. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="service">
    <qos>
      <reliability>
        <max_blocking_time>
          <sec>2</sec>
          <nanosec>0</nanosec>
        </max_blocking_time>
      </reliability>
    </qos>
  </data_writer>
</profiles>
