<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>haptic_settle</name>
  <version>0.1.0</version>
  <description>
    Optimal settling time of a delayed haptic virtual wall (Hulin): exact theory
    (stability boundaries, settling-time cost maps, optimal gains, the linear rule
    C_opt ~ C0 (d + 1)), ROS 2 nodes for the step-excitation experiment on a
    torque-controlled joint, and offline analysis of the recorded bags.
  </description>
  <maintainer email="haptic-settle-maintainers@users.noreply.github.com">haptic_settle maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>rosbags</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
