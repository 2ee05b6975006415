<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>contact_planner</name>
  <version>0.1.0</version>
  <description>
    Contact planner: searches a tree of contact postures, asking the posture generator's
    SolvePosture service for each child posture; publishes progress as JSON topics and
    records runs to MCAP.
  </description>
  <maintainer email="dev@example.com">Contact planning team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>posture_generator</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>contact_planning_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-jsonschema</exec_depend>
  <!-- Installed from PyPI (requirements.txt at the repository root), no rosdep keys:
       mcap, mcap-ros2-support. -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
