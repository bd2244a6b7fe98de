"""One message per plan, in standard types: a PointCloud2 with one point per grasp.

Fields (all float32 but ``id`` and ``cluster``, little-endian, 48 bytes a point, best grasp
first): ``x, y, z`` the pose's position, ``qx, qy, qz, qw`` its orientation (the user's gripper
link in the header's frame), ``width`` the opening in metres, ``score`` the planner's score,
``id`` (uint32) the grasp's id, which ``grasp_outcome`` names, ``cluster`` (int32) the target of
the scene it is on (0 but with ``target: any``). The header is the plan's:
the planning frame and the stamp of the cloud it was planned on. RViz shows it as points at
the grasps; ``message_filters`` and late subscribers get poses, widths, scores and ids together.
The plan's trace goes out beside it as JSON text (``trace_json``) and in the diagnostics
(``stage_values``).
"""

from __future__ import annotations

import json

import numpy as np
from diagnostic_msgs.msg import KeyValue
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Header

from icgrasp_ros.geometry import make_pose, matrix_to_quat_xyzw, quat_xyzw_to_matrix
from icgrasp_ros.planning.trace import PlanTrace

FLOAT_FIELDS = ("x", "y", "z", "qx", "qy", "qz", "qw", "width", "score")
DTYPE = np.dtype([(name, "<f4") for name in FLOAT_FIELDS] + [("id", "<u4"), ("cluster", "<i4")])


def plan_to_cloud(
    poses: np.ndarray,
    widths: np.ndarray,
    scores: np.ndarray,
    ids: np.ndarray,
    header: Header,
    clusters: np.ndarray | None = None,
) -> PointCloud2:
    """The plan (poses (K, 4, 4), widths, scores, ids and clusters (K,); no clusters: all 0) as
    one PointCloud2."""
    rows = np.zeros(len(poses), DTYPE)
    if len(poses):
        quats = matrix_to_quat_xyzw(poses[:, :3, :3])
        for i, name in enumerate("xyz"):
            rows[name] = poses[:, i, 3]
        for i, name in enumerate(("qx", "qy", "qz", "qw")):
            rows[name] = quats[:, i]
        rows["width"], rows["score"], rows["id"] = widths, scores, ids
        rows["cluster"] = 0 if clusters is None else clusters
    msg = PointCloud2(
        header=header,
        height=1,
        width=len(rows),
        is_bigendian=False,
        point_step=DTYPE.itemsize,
        row_step=DTYPE.itemsize * len(rows),
        is_dense=True,
    )
    kinds = {"id": PointField.UINT32, "cluster": PointField.INT32}
    msg.fields = [
        PointField(
            name=name,
            offset=DTYPE.fields[name][1],
            datatype=kinds.get(name, PointField.FLOAT32),
            count=1,
        )
        for name in DTYPE.names
    ]
    msg.data = rows.tobytes()
    return msg


def cloud_to_plan(
    msg: PointCloud2,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Poses (K, 4, 4), widths, scores, ids and clusters (K,) of a message ``plan_to_cloud``
    made."""
    names = [f.name for f in msg.fields]
    if names != list(DTYPE.names) or msg.point_step != DTYPE.itemsize:
        raise ValueError(f"not a grasp plan message (fields {names})")
    rows = np.frombuffer(bytes(msg.data), DTYPE, count=msg.width * msg.height)
    quats = np.stack([rows[n] for n in ("qx", "qy", "qz", "qw")], axis=1).astype(float)
    xyz = np.stack([rows[n] for n in "xyz"], axis=1).astype(float)
    poses = make_pose(quat_xyzw_to_matrix(quats), xyz) if len(rows) else np.zeros((0, 4, 4))
    widths, scores = rows["width"].astype(float), rows["score"].astype(float)
    return poses, widths, scores, rows["id"].copy(), rows["cluster"].copy()


def trace_json(trace: PlanTrace, header: Header) -> str:
    """The plan's trace as the JSON text of ``~/plan_trace``: the plan's frame and cloud stamp,
    and per stage its name, grasps in and out, dropped and flagged by reason, and ms."""
    stamp = header.stamp.sec * 1_000_000_000 + header.stamp.nanosec
    return json.dumps({"frame_id": header.frame_id, "stamp_ns": stamp, "stages": trace.as_dicts()})


def stage_values(trace: PlanTrace | None) -> list[KeyValue]:
    """Diagnostic values of the last plan's stages, one per stage (none before a plan):
    ``stage.NAME`` = ``in/out dropped ms``, ``stage.NAME.dropped`` = ``reason: count, ...``
    for a stage that dropped grasps, and ``stage.NAME.KEY`` for each of its notes (the
    steering decision)."""
    if trace is None:
        return []
    out = []
    for r in trace.stages:
        dropped = sum(r.dropped.values())
        value = f"{r.grasps_in}/{r.grasps_out} dropped {dropped} {r.ms:.1f} ms"
        out.append(KeyValue(key=f"stage.{r.name}", value=value))
        if dropped:
            reasons = ", ".join(f"{k}: {v}" for k, v in r.dropped.items())
            out.append(KeyValue(key=f"stage.{r.name}.dropped", value=reasons))
        out += [KeyValue(key=f"stage.{r.name}.{k}", value=str(v)) for k, v in r.notes.items()]
    return out
