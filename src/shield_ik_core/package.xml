<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>shield_ik_core</name>
  <version>0.1.0</version>
  <description>Exact inverse kinematics of a shield machine's thrust mechanism (redundant n-SPS
    parallel mechanism): strokes, Jacobian, stroke velocities and accelerations, Euler-rate maps,
    feasibility limits and workspace. Pure Python + numpy, no ROS.</description>
  <maintainer email="dev@shield-ik.invalid">shield_ik developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-scipy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
