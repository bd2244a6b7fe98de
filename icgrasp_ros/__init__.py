"""icgrasp_ros: equivariant in-context grasp planning for ROS 2 (core has no ROS imports)."""

__version__ = "0.1.0"
