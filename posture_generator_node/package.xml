<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>posture_generator</name>
  <version>0.1.0</version>
  <description>
    Multi-contact posture generator: a nonlinear program over joint angles, free-body poses,
    contact locations and contact forces (Pinocchio, coal, Ipopt through cyipopt), with a thin
    rclpy node offering the SolvePosture service.
  </description>
  <maintainer email="dev@example.com">Contact planning team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>contact_planning_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-jsonschema</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <!-- OMPL's Python bindings (motions): the PyPI wheel ompl==2.0.1, see requirements.txt -->
  <!-- Installed from PyPI (requirements.txt at the repository root), no rosdep keys:
       pin (Pinocchio 4.1), coal 3.0, cyipopt 1.7 (against the system Ipopt). -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
