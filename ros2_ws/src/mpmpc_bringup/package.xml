<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>mpmpc_bringup</name>
  <version>0.1.0</version>
  <description>The launcher (mpmpc-launch) and its monitor, the visualizer, every console script.</description>
  <maintainer email="maintainers@mpmpc.dev">mpmpc maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>mpmpc_common</exec_depend>
  <exec_depend>mpmpc_ship_sim</exec_depend>
  <exec_depend>mpmpc_predictor</exec_depend>
  <exec_depend>mpmpc_plant</exec_depend>
  <exec_depend>mpmpc_controller</exec_depend>
  <exec_depend>mpmpc_analysis</exec_depend>
  <exec_depend>mpmpc_recording</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <!-- optional: mpmpc-visualizer publishes /tf where it is installed (the docker image) -->
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- mpmpc-report's figures; the MCAP writer/reader (mcap, zstandard) comes from pip. -->
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
