<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>gdpsr_env</name>
  <version>0.1.0</version>
  <description>POMDP simulator of gdpsr: the paper's gridworlds, Cassandra .pomdp worlds, the optimum
    oracle, a Gymnasium wrapper and the ROS 2 environment node.</description>
  <maintainer email="dev@gdpsr.invalid">gdpsr developers</maintainer>
  <license file="LICENSE">Apache-2.0</license>
  <!-- Not hosted yet: replace with the repository's address (as the maintainer e-mail). -->
  <url type="website">https://gdpsr.invalid/</url>

  <!-- Every import of the package, as rosdep keys (tests/test_packaging.py checks both ways). -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>gdpsr_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-gymnasium-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
