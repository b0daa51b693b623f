<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>diffdrive_pid</name>
  <version>0.1.0</version>
  <description>
    Differential-drive robot dynamics, velocity and azimuth PID controllers, and GA / ABC
    tuning of their gains, as a ROS 2 node graph with MCAP recording and replay.
  </description>
  <maintainer email="maintainers@diffdrive-pid.invalid">diffdrive_pid maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-llvmlite</exec_depend>
  <exec_depend>python3-mcap-pip</exec_depend>
  <exec_depend>python3-markdown-it</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-control</exec_depend>
  <exec_depend>python3-cma-pip</exec_depend>
  <exec_depend>python3-pymoo-pip</exec_depend>
  <exec_depend>python3-mujoco-pip</exec_depend>
  <exec_depend>python3-ray-pip</exec_depend>
  <exec_depend>python3-foxglove-sdk-pip</exec_depend>

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-websockets</test_depend>
  <test_depend>python3-protobuf</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
