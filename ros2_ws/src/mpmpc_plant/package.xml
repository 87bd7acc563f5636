<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>mpmpc_plant</name>
  <version>0.1.0</version>
  <description>The simulated plant: six hydraulic drive units under the upper platform, as the nonlinear hydraulic and rigid-body model or the identified linear transfer function plus transport delay.</description>
  <maintainer email="maintainers@mpmpc.dev">mpmpc maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>mpmpc_common</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
