"""The vehicle stack: driver_node (serial) → nnmpc_node (controller) → driver_node, and logger_node recording it all.

    ros2 launch reach_nnmpc reach_nnmpc.launch.py port:=/dev/ttyUSB0 model:=/path/to/model.npz

Parameters come from the installed config/*.yaml (`/**/<node>:` keys); the launch arguments override a few.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

PACKAGE = "reach_nnmpc"


def generate_launch_description() -> LaunchDescription:
    config = os.path.join(get_package_share_directory(PACKAGE), "config")
    # typed, so that "" stays a string and "true" a bool (launch_ros would YAML-parse an untyped substitution)
    port = ParameterValue(LaunchConfiguration("port"), value_type=str)
    model = ParameterValue(LaunchConfiguration("model"), value_type=str)
    bag = ParameterValue(LaunchConfiguration("bag"), value_type=str)
    capture_serial = ParameterValue(LaunchConfiguration("capture_serial"), value_type=bool)
    return LaunchDescription([
        DeclareLaunchArgument("port", default_value="/dev/ttyUSB0", description="serial port (or pyserial URL)"),
        DeclareLaunchArgument("model", default_value="", description="model file ('' = packaged default)"),
        DeclareLaunchArgument("bag", default_value="", description="bag directory ('' = ./bags/reach_nnmpc_<time>)"),
        DeclareLaunchArgument("capture_serial", default_value="true", description="record raw serial bytes"),
        Node(
            package=PACKAGE,
            executable="driver_node",
            name="driver_node",
            output="screen",
            parameters=[os.path.join(config, "driver.yaml"), {"port": port, "capture_serial": capture_serial}],
        ),
        Node(
            package=PACKAGE,
            executable="nnmpc_node",
            name="nnmpc_node",
            output="screen",
            parameters=[os.path.join(config, "nnmpc.yaml"), {"model_path": model}],
        ),
        Node(
            package=PACKAGE,
            executable="logger_node",
            name="logger_node",
            output="screen",
            parameters=[os.path.join(config, "logger.yaml"), {"output_dir": bag}],
        ),
    ])
