# Parameters of the sim node (ros2 run icgrasp_ros sim --ros-args --params-file config/sim.yaml)
/**:
  ros__parameters:
    object: proc/mug_000    # catalogue name (proc/<family>_<i>, rand/<i>) or a mesh path
    objects: [""]           # objects ~/next_object cycles through (empty: just `object`)
    seed: 0                 # seed of the resting poses and the camera
    execute_top_k: 4        # grasps executed per received PoseArray, best first
    camera_views: 1         # camera viewpoints merged into the cloud (1 = one depth camera)
    clutter: 0              # neighbours stood 1-5 cm around the object (then the cloud is the whole scene, with a label field)
    noise_std: 0.001        # depth noise of the camera (m)
    republish_after: 0.0    # s without grasps before the cloud is published again (0: never)
    planner_cloud_topic: /icgrasp_planner/planned_cloud  # the planner's echo of each cloud: no republish once it has one of this episode
    match_cloud_stamp: true # execute only grasps stamped with a cloud of this episode (false: any)
    task_region: ""         # task mode: handle, head, ..., sphere:x,y,z,r or halfspace:nx,ny,nz,d (object frame); "" = plain
