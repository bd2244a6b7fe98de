"""Launch the closed loop: the MuJoCo twin and the planner in one namespace.

    ros2 launch icgrasp_ros demo.launch.py object:=proc/mug_001

The sim publishes its cloud on ``points`` in frame ``world`` with the table top at z = 0; the
planner plans on that topic in that frame and keeps its grasps above the table (its
``support_plane``). The sim executes the planned grasps and publishes the outcomes on
``grasp_success`` / ``grasp_failure``, which the planner takes as context.

Arguments: ``namespace`` (default: none), ``use_sim_time`` (default false), ``object``, and
``planner_params_file`` / ``sim_params_file`` (default: the installed ``config/planner.yaml``
and ``config/sim.yaml``).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

PACKAGE = "icgrasp_ros"
# the sim's world: its cloud's frame (sim_node.FRAME) and the table top a·x+b·y+c·z+d ≥ 0 in it
# (sim.executor.TABLE_PLANE)
SIM_FRAME = "world"
TABLE_PLANE = [0.0, 0.0, 1.0, 0.0]
REPUBLISH_AFTER = 5.0  # s


def generate_launch_description() -> LaunchDescription:
    config = os.path.join(get_package_share_directory(PACKAGE), "config")
    namespace = LaunchConfiguration("namespace")
    use_sim_time = ParameterValue(LaunchConfiguration("use_sim_time"), value_type=bool)
    return LaunchDescription(
        [
            DeclareLaunchArgument(
                "namespace", default_value="", description="namespace of both nodes"
            ),
            DeclareLaunchArgument(
                "use_sim_time",
                default_value="false",
                description="use the /clock topic as the nodes' time",
            ),
            DeclareLaunchArgument(
                "object",
                default_value="proc/mug_000",
                description="catalogue name (proc/<family>_<i>, rand/<i>) or a mesh path",
            ),
            DeclareLaunchArgument(
                "planner_params_file",
                default_value=os.path.join(config, "planner.yaml"),
                description="parameter file of the planner node",
            ),
            DeclareLaunchArgument(
                "sim_params_file",
                default_value=os.path.join(config, "sim.yaml"),
                description="parameter file of the sim node",
            ),
            Node(
                package=PACKAGE,
                executable="sim",
                name="icgrasp_sim",
                namespace=namespace,
                parameters=[
                    LaunchConfiguration("sim_params_file"),
                    {
                        "use_sim_time": use_sim_time,
                        "object": ParameterValue(LaunchConfiguration("object"), value_type=str),
                        # the planner may start after the sim's first cloud: send it again
                        "republish_after": REPUBLISH_AFTER,
                    },
                ],
                output="screen",
            ),
            Node(
                package=PACKAGE,
                executable="planner",
                name="icgrasp_planner",
                namespace=namespace,
                parameters=[
                    LaunchConfiguration("planner_params_file"),
                    {
                        "use_sim_time": use_sim_time,
                        "planning_frame": SIM_FRAME,
                        "support_plane": TABLE_PLANE,
                    },
                ],
                output="screen",
            ),
        ]
    )
