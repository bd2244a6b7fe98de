"""Launch the MuJoCo twin ``icgrasp_sim`` (console script ``sim``).

    ros2 launch icgrasp_ros sim.launch.py object:=proc/mug_001

Arguments: ``namespace`` (default: none), ``use_sim_time`` (default false), ``object`` (the
catalogue name or mesh path shown first) and ``params_file`` (default: the installed
``config/sim.yaml``; the values given here override it).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

PACKAGE = "icgrasp_ros"


def generate_launch_description() -> LaunchDescription:
    params = os.path.join(get_package_share_directory(PACKAGE), "config", "sim.yaml")
    return LaunchDescription(
        [
            DeclareLaunchArgument(
                "namespace", default_value="", description="namespace of the sim node"
            ),
            DeclareLaunchArgument(
                "use_sim_time",
                default_value="false",
                description="use the /clock topic as the node's time",
            ),
            DeclareLaunchArgument(
                "object",
                default_value="proc/mug_000",
                description="catalogue name (proc/<family>_<i>, rand/<i>) or a mesh path",
            ),
            DeclareLaunchArgument(
                "params_file", default_value=params, description="parameter file of the sim node"
            ),
            Node(
                package=PACKAGE,
                executable="sim",
                name="icgrasp_sim",
                namespace=LaunchConfiguration("namespace"),
                parameters=[
                    LaunchConfiguration("params_file"),
                    {
                        "use_sim_time": ParameterValue(
                            LaunchConfiguration("use_sim_time"), value_type=bool
                        ),
                        "object": ParameterValue(LaunchConfiguration("object"), value_type=str),
                    },
                ],
                output="screen",
            ),
        ]
    )
