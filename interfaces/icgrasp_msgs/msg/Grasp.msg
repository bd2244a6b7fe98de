# One planned grasp, in the frame of the header that carries it.
geometry_msgs/Pose pose   # the user's gripper link (ee_frame) at the grasp
float64 width             # finger opening, m
float64 score             # the planner's score, best first; -1: not clear of the cloud
uint32 id                 # names the grasp in an outcome (grasp_outcome)
int32 cluster             # which target of the scene it is on (0 but with target: any)
