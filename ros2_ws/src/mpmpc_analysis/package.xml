<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>mpmpc_analysis</name>
  <version>0.1.0</version>
  <description>Offline simulator (mpmpc-sim), metrics, sweeps, HDU identification: ROS-free.</description>
  <maintainer email="maintainers@mpmpc.dev">mpmpc maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>mpmpc_common</exec_depend>
  <exec_depend>mpmpc_controller</exec_depend>
  <exec_depend>mpmpc_plant</exec_depend>
  <exec_depend>mpmpc_predictor</exec_depend>
  <exec_depend>mpmpc_ship_sim</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- from pip (requirements.txt): distributed, pyarrow -->
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
