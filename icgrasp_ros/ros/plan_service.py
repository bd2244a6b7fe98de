"""``~/plan_grasps`` (``icgrasp_msgs/srv/PlanGrasps``): a cloud in, the planned grasps back.

For a caller that asks and waits (a behaviour tree, MoveIt Task Constructor): the request's cloud
goes through the same segmentation and plan as a cloud on ``points`` (``PlannerNode``), with the
request's target point or label in place of the parameters when given, and the answer carries
the grasps (the user's link in the planning frame, width, score, id, cluster) instead of the
topics. Offered only where the interfaces load (``interfaces.load``); the node says once why
not otherwise.
"""

from __future__ import annotations

from std_msgs.msg import Header

from icgrasp_ros.ros import interfaces, parameters
from icgrasp_ros.ros.conversions import matrix_to_pose

SERVICE = "~/plan_grasps"


def offer(node) -> bool:
    """Create the service on the planner ``node`` if the interfaces load; logs why not, once."""
    loaded = interfaces.load()
    if isinstance(loaded, str):
        node.get_logger().info(f"{SERVICE} is not offered: {loaded}")
        return False
    msg, srv = loaded
    node.create_service(srv.PlanGrasps, SERVICE, lambda req, res: answer(node, msg, req, res))
    return True


def _config(node, request):
    """The node's settings with the request's target and grasp count in place: a label (it
    takes precedence over a target point), or the cluster nearest a target point (clustering
    what segmentation "plane" leaves). ValueError for a target point without a support plane
    to cluster above, or values out of range."""
    config = parameters.current(node)
    if request.label >= 0:
        config = config.replace(target="label", target_label=int(request.label))
    elif request.use_target_point:
        if config.segmentation == "none":
            raise ValueError("use_target_point needs segmentation plane or plane_cluster")
        p = request.target_point
        config = config.replace(
            target="point", target_point=(p.x, p.y, p.z), segmentation="plane_cluster"
        )
    if request.num_grasps > 0:
        config = config.replace(num_grasps=int(request.num_grasps))
    return config


def answer(node, msg, request, response):
    """Plan on ``request.cloud`` and fill ``response`` (``reason`` says why no grasp came)."""
    response.header = Header(
        frame_id=request.cloud.header.frame_id, stamp=request.cloud.header.stamp
    )
    try:
        config = _config(node, request)
        header, clouds = node.targets(request.cloud, config)
    except ValueError as err:
        node.reject("plan_grasps request", str(err))
        response.reason = str(err)
        return response
    response.header = header
    if not len(clouds[0].points):
        response.reason = clouds[0].reason or "no finite points"
        node.reject("plan_grasps request", response.reason)
        return response
    what, plan, ids = node.plan_clouds(header, clouds, publish=False, config=config)
    if plan is None:
        response.reason = what
        return response
    response.grasps = [
        msg.Grasp(
            pose=matrix_to_pose(T),
            width=float(w),
            score=float(s),
            id=int(i),
            cluster=int(c),
        )
        for T, w, s, i, c in zip(plan.link_poses, plan.widths, plan.scores, ids, plan.clusters)
    ]
    if not response.grasps:
        response.reason = "no grasp is left after the planner's stages (see ~/plan_trace)"
    return response
