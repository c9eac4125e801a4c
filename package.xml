<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>reach_nnmpc</name>
  <version>0.1.0</version>
  <description>
    Data-driven model predictive control (NNMPC) of a Reach Alpha 5 underwater manipulator on a BlueROV2 Heavy:
    BPL serial driver, COBYLA NNMPC over a torch MLP, rosbag2-compatible MCAP logger, MuJoCo arm simulator.
  </description>
  <maintainer email="reach-nnmpc@example.org">reach_nnmpc developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>xacro</exec_depend>
  <exec_depend>robot_state_publisher</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-serial</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-zstandard</exec_depend>
  <!-- Not in rosdep on Noble; installed with pip on the vehicle (README, "Installing on the vehicle"). -->
  <!-- python3-torch-pip, python3-nlopt-pip, python3-numba-pip, python3-mcap-pip, python3-mujoco-pip -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
