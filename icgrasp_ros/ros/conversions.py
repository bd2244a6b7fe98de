"""Message <-> numpy conversions at the ROS boundary (quaternions to (x, y, z, w) here only)."""

from __future__ import annotations

import numpy as np
from geometry_msgs.msg import Point, Pose, PoseArray
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import ColorRGBA, Float32MultiArray, Header
from visualization_msgs.msg import Marker, MarkerArray

from icgrasp_ros.geometry import gripper, make_pose, matrix_to_quat_xyzw, quat_xyzw_to_matrix

NO_LABEL = np.iinfo(np.int64).min  # a point whose float label is NaN or infinite
_NUMPY_TYPES = {
    PointField.INT8: "i1",
    PointField.UINT8: "u1",
    PointField.INT16: "i2",
    PointField.UINT16: "u2",
    PointField.INT32: "i4",
    PointField.UINT32: "u4",
    PointField.FLOAT32: "f4",
    PointField.FLOAT64: "f8",
}


def cloud_to_xyz(msg: PointCloud2) -> np.ndarray:
    """(N, 3) float64 points of a PointCloud2: a structured dtype from the fields' offsets and
    ``point_step``, honouring ``row_step`` padding and endianness. NaN points are kept (the
    policy drops them). ValueError for clouds it cannot read, saying why; the header is checked
    against the data before anything is allocated, so a header that declares more than the
    message holds costs nothing."""
    fields = {f.name: f for f in msg.fields}
    missing = [n for n in "xyz" if n not in fields]
    if missing:
        raise ValueError(f"cloud has no {','.join(missing)} field(s) (fields: {sorted(fields)})")
    bad = [n for n in "xyz" if fields[n].datatype not in (PointField.FLOAT32, PointField.FLOAT64)]
    if bad:
        raise ValueError(f"cloud fields {','.join(bad)} are not float32/float64")
    order = ">" if msg.is_bigendian else "<"
    formats = [order + _NUMPY_TYPES[fields[n].datatype] for n in "xyz"]
    offsets = [fields[n].offset for n in "xyz"]
    step = msg.point_step
    if any(o + np.dtype(f).itemsize > step for o, f in zip(offsets, formats)):
        raise ValueError(f"point_step {step} is smaller than the x/y/z fields need")
    if msg.height * msg.width == 0:
        return np.zeros((0, 3))
    dtype = np.dtype(
        {"names": list("xyz"), "formats": formats, "offsets": offsets, "itemsize": step}
    )
    pts = _points(msg, dtype)
    with np.errstate(invalid="ignore"):  # signalling NaNs become NaN (dropped later), quietly
        return np.stack([pts[n].astype(np.float64) for n in "xyz"], axis=1)


def _points(msg: PointCloud2, dtype: np.dtype) -> np.ndarray:
    """The message's points (H*W,) as the structured ``dtype`` (itemsize ``point_step``), read
    in place row by row (no padding is materialised); ValueError if the header declares more
    than the data holds."""
    height, width, row_step, step = msg.height, msg.width, msg.row_step, msg.point_step
    if row_step < width * step:
        raise ValueError(f"row_step {row_step} < width {width} x point_step {step}")
    data = np.frombuffer(msg.data, dtype=np.uint8)  # a view: no copy of the message
    need = (height - 1) * row_step + width * step  # the last row may lack its padding
    if len(data) < need:
        raise ValueError(f"cloud data has {len(data)} bytes, its header says {need}")
    rows = np.lib.stride_tricks.as_strided(
        data, shape=(height, width * step), strides=(row_step, 1), writeable=False
    )
    return np.ascontiguousarray(rows).view(dtype).reshape(-1)


def cloud_labels(msg: PointCloud2, name: str = "label") -> np.ndarray | None:
    """The integer per-point field ``name`` (H*W,) int64 of a PointCloud2 (a segmentation
    node's object labels; any integer or float type, floats rounded, a NaN or infinite one
    NO_LABEL), or None when the cloud has no such field. ValueError for a field the points
    cannot hold."""
    fields = {f.name: f for f in msg.fields}
    if name not in fields:
        return None
    field = fields[name]
    if field.datatype not in _NUMPY_TYPES:
        raise ValueError(f"cloud field {name} has an unknown datatype {field.datatype}")
    kind = (">" if msg.is_bigendian else "<") + _NUMPY_TYPES[field.datatype]
    if field.offset + np.dtype(kind).itemsize > msg.point_step:
        raise ValueError(f"point_step {msg.point_step} is smaller than the {name} field needs")
    if msg.height * msg.width == 0:
        return np.zeros(0, dtype=np.int64)
    dtype = np.dtype(
        {"names": [name], "formats": [kind], "offsets": [field.offset], "itemsize": msg.point_step}
    )
    values = _points(msg, dtype)[name]
    return (
        np.rint(values).astype(np.int64) if values.dtype.kind == "f" else values.astype(np.int64)
    )


def xyz_to_cloud(
    points: np.ndarray, header: Header, labels: np.ndarray | None = None
) -> PointCloud2:
    """An unorganised float32 x/y/z PointCloud2; with ``labels`` (N,) also an int32 ``label``
    field (a segmentation's object per point, as ``cloud_labels`` reads it)."""
    pts = np.ascontiguousarray(points, dtype="<f4").reshape(-1, 3)
    names = [(n, "<f4") for n in "xyz"] + ([("label", "<i4")] if labels is not None else [])
    rows = np.zeros(len(pts), names)
    for i, n in enumerate("xyz"):
        rows[n] = pts[:, i]
    if labels is not None:
        rows["label"] = labels
    step = rows.dtype.itemsize
    msg = PointCloud2(
        header=header,
        height=1,
        width=len(pts),
        is_bigendian=False,
        point_step=step,
        row_step=step * len(pts),
        is_dense=bool(np.all(np.isfinite(pts))),
    )
    kinds = {"label": PointField.INT32}
    msg.fields = [
        PointField(name=n, offset=4 * i, datatype=kinds.get(n, PointField.FLOAT32), count=1)
        for i, (n, _) in enumerate(names)
    ]
    msg.data = rows.tobytes()
    return msg


def stamp_ns(header: Header) -> int:
    """A header's stamp in nanoseconds: the key that ties grasps and outcomes to their cloud."""
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def pose_to_matrix(pose: Pose) -> np.ndarray:
    """4x4 from a Pose. ValueError for non-finite values or a zero quaternion; a non-unit
    quaternion is normalised (the caller may warn: see ``quaternion_norm``)."""
    p = np.array([pose.position.x, pose.position.y, pose.position.z])
    q = np.array([pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w])
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
        raise ValueError("pose has non-finite values")
    if np.linalg.norm(q) < 1e-6:
        raise ValueError("pose has a zero quaternion")
    return make_pose(quat_xyzw_to_matrix(q), p)


def quaternion_norm(pose: Pose) -> float:
    o = pose.orientation
    return float(np.sqrt(o.x**2 + o.y**2 + o.z**2 + o.w**2))


def matrix_to_pose(T: np.ndarray) -> Pose:
    q = matrix_to_quat_xyzw(T[:3, :3])
    pose = Pose()
    pose.position.x, pose.position.y, pose.position.z = (float(v) for v in T[:3, 3])
    pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w = (
        float(v) for v in q
    )
    return pose


def poses_to_array(poses: np.ndarray, header: Header) -> PoseArray:
    return PoseArray(header=header, poses=[matrix_to_pose(T) for T in poses])


def floats(values: np.ndarray) -> Float32MultiArray:
    return Float32MultiArray(data=[float(v) for v in values])


def gripper_markers(
    poses: np.ndarray, widths: np.ndarray, scores: np.ndarray, header: Header, ns: str = "grasps"
) -> MarkerArray:
    """One LINE_LIST per grasp drawing palm, fingers and approach stem; best green, worst red.
    A DELETEALL first clears the previous plan's markers."""
    out = MarkerArray(markers=[Marker(header=header, ns=ns, action=Marker.DELETEALL)])
    span = (scores.max() - scores.min()) if len(scores) else 0.0
    for i, (T, w, s) in enumerate(zip(poses, widths, scores)):
        m = Marker(header=header, ns=ns, id=i, type=Marker.LINE_LIST, action=Marker.ADD)
        m.pose = matrix_to_pose(T)
        m.scale.x = 0.002
        good = float((s - scores.min()) / span) if span > 0 else 1.0
        m.color = ColorRGBA(r=1.0 - good, g=good, b=0.1, a=0.9)
        m.points = [
            Point(x=float(a), y=float(b), z=float(c))
            for seg in gripper.skeleton_segments(w)
            for (a, b, c) in seg
        ]
        out.markers.append(m)
    return out
