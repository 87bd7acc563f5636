<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>mpmpc_recording</name>
  <version>0.1.0</version>
  <description>MCAP recordings: the recorder (mpmpc-record), reader, replay and report.</description>
  <maintainer email="maintainers@mpmpc.dev">mpmpc maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>mpmpc_analysis</exec_depend>
  <exec_depend>mpmpc_common</exec_depend>
  <exec_depend>mpmpc_controller</exec_depend>
  <exec_depend>mpmpc_predictor</exec_depend>
  <exec_depend>mpmpc_ship_sim</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- from pip (requirements.txt): mcap -->
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
