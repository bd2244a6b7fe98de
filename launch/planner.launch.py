"""Launch the grasp planner node ``icgrasp_planner`` (console script ``planner``).

    ros2 launch icgrasp_ros planner.launch.py namespace:=robot points:=/camera/depth/points

Arguments: ``namespace`` (default: none), ``use_sim_time`` (default false), ``planning_frame``
(passed as the node parameter of that name), ``points`` (the PointCloud2 topic the planner's
``points`` input is remapped to) and ``params_file`` (default: the installed
``config/planner.yaml``; the values given here override it).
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
    params = os.path.join(get_package_share_directory(PACKAGE), "config", "planner.yaml")
    namespace = LaunchConfiguration("namespace")
    use_sim_time = LaunchConfiguration("use_sim_time")
    planning_frame = LaunchConfiguration("planning_frame")
    return LaunchDescription(
        [
            DeclareLaunchArgument(
                "namespace", default_value="", description="namespace of the planner node"
            ),
            DeclareLaunchArgument(
                "use_sim_time",
                default_value="false",
                description="use the /clock topic as the node's time",
            ),
            DeclareLaunchArgument(
                "planning_frame",
                default_value="",
                description="the planner's planning_frame parameter; it overrides "
                "params_file, and empty means each cloud's own frame",
            ),
            DeclareLaunchArgument(
                "points",
                default_value="points",
                description="PointCloud2 topic the planner plans on (its points input)",
            ),
            DeclareLaunchArgument(
                "params_file",
                default_value=params,
                description="parameter file of the planner node",
            ),
            Node(
                package=PACKAGE,
                executable="planner",
                name="icgrasp_planner",
                namespace=namespace,
                parameters=[
                    LaunchConfiguration("params_file"),
                    {
                        "use_sim_time": ParameterValue(use_sim_time, value_type=bool),
                        "planning_frame": ParameterValue(planning_frame, value_type=str),
                    },
                ],
                remappings=[("points", LaunchConfiguration("points"))],
                output="screen",
            ),
        ]
    )
