# Planner parameters for one depth camera over a table (docs/robot_cell.md#which-checkpoint):
# the `table` checkpoint, the table found in the cloud and the target split from its neighbours
# (the cluster nearest target_point, or the largest), four times the flow's samples for the
# success scorer to choose from at five flow steps, about the plan time of the defaults
# (docs/results/bench_sampler.md#sampling-more-and-publishing-the-best), and every grasp kept
# clear of the neighbours (docs/results/clutter.md). Every other parameter keeps its default
# (config/planner.yaml). Use:
#   ros2 run icgrasp_ros planner --ros-args --params-file config/planner_table.yaml
/**:
  ros__parameters:
    checkpoint: table
    segmentation: plane_cluster
    flow_steps: 5
    sample_factor: 4
    scene_collision: true
