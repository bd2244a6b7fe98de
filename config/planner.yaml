# Parameters of the planner node (ros2 run icgrasp_ros planner --ros-args --params-file config/planner.yaml)
icgrasp_planner:
  ros__parameters:
    num_grasps: 32          # grasps planned per cloud (1..512)
    flow_steps: 20          # Euler steps of the flow (1..200); more is slower and finer
    context_size: 16        # stored successes chosen as context for each plan (0..64; 0: no context)
    context_pool: 64        # successes and failures kept in the store, each a rolling buffer (1..4096)
    context_selection: diverse # diverse (spread over feature space), fifo (newest), clean (leave out successes among failures)
    context_ranking: true   # rank grasps by feature similarity to the context as well as by the success scorer
    context_transfer: 0.99  # flow time (0..1) at which planning starts near the context grasps carried onto the cloud; 0: pure noise
    context_db: ""          # SQLite file of the context buffer; "" keeps it in memory (default: ~/.local/state/icgrasp_ros/context.sqlite)
    checkpoint: ""          # policy checkpoint path or shipped name; "" = the shipped default
    device: auto            # auto, cpu or cuda (read-only)
    max_points: 200000      # larger clouds are randomly downsampled (with a warning)
    seed: 0                 # seed of the flow's initial noise (each plan adds the plan count)
    plan_on_cloud: true     # plan on every cloud; false: only on the ~/plan service
    reliability: best_effort  # points subscription QoS: best_effort (sensor data) or reliable (read-only)
    plane_topup: 3          # more flow batches while the support plane leaves under half of a batch (0..16; 0: none)
    explore_factor: 4       # batch while only failures are stored: this many times num_grasps (1..16; 1: as asked)
    support_plane: [0.0, 0.0, 0.0, 0.0]  # a,b,c,d: gripper stays where a*x+b*y+c*z+d >= 0 (all zero: off)
