<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>gdpsr_msgs</name>
  <version>0.1.0</version>
  <description>Messages and services of gdpsr: actions, observations, TPSR filter states, policy
    snapshots and learning status exchanged by the gdpsr environment and agent nodes.</description>
  <maintainer email="dev@gdpsr.invalid">gdpsr developers</maintainer>
  <license file="LICENSE">Apache-2.0</license>
  <!-- Not hosted yet: replace with the repository's address (as the maintainer e-mail). -->
  <url type="website">https://gdpsr.invalid/</url>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>std_msgs</depend>
  <depend>action_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
