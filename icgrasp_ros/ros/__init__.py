"""ROS 2 shells around the core: the planner and sim nodes, message conversions, the demo."""
