# Parameters of the planner node, generated from icgrasp_ros/planning/config.py
# (python -m icgrasp_ros.planning.config_files --write). Use:
#   ros2 run icgrasp_ros planner --ros-args --params-file config/planner.yaml
# context_db is not set here: its default is ~/.local/state/icgrasp_ros/context.sqlite
/**:
  ros__parameters:
    num_grasps: 32  # 1..512
    flow_steps: 0  # 0..200
    flow_sampler: euler  # euler | heun
    context_size: 16  # 0..64
    avoid_failures: 0  # 0..64
    failure_radius: 0.01  # 0.001..0.1
    failure_angle: 15.0  # 1.0..90.0
    context_pool: 64  # 1..4096
    context_selection: diverse  # fifo | clean | diverse
    context_ranking: true
    context_transfer: 0.99  # 0.0..1.0
    checkpoint: ""
    device: auto  # auto | cpu | cuda
    max_points: 200000  # 100..10000000
    seed: 0  # 0..2147483647
    plan_on_cloud: true
    plane_topup: 3  # 0..16
    explore_factor: 4  # 1..16
    sample_factor: 1  # 1..16
    learned_steering: true
    steer_max_residual: 0.0  # 0.0..1.0
    steer_min_rival: 1.0  # 1.0..10.0
    steer_factor: 4  # 1..16
    steer_rounds: 5  # 1..16
    steer_restart_t: 0.7  # 0.0..0.99
    steer_seeds: 2  # 1..256
    support_plane: [0.0, 0.0, 0.0, 0.0]  # 4 numbers
    planning_frame: ""
    camera_pose: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]  # 7 numbers
    crop_box: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]  # 6 numbers
    segmentation: none  # none | plane | plane_cluster
    target_point: [.nan, .nan, .nan]  # 3 numbers
    target: point  # point | label | box | any
    target_label: -1  # -2147483648..2147483647
    target_box: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]  # 6 numbers
    max_object_size: 0.22  # 0.01..5.0
    ee_frame: design  # design | franka_hand | robotiq_2f85 | custom
    ee_offset: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]  # 7 numbers
    max_width: 0.08  # 0.005..0.3
    scene_collision: false
    approach_corridor: 0.05  # 0.0..0.5
    scene_clearance: 0.003  # 0.0..0.05
    cloud_timeout: 5.0  # 0.1..3600.0
