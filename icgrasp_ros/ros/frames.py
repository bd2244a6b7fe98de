"""Where a frame is in the planning frame: through tf2 where it imports, else ``camera_pose``.

The PyPI wheels of ROS 2 have no tf2; on a full ROS install the node listens to /tf. Without
tf2 the node knows the planning frame itself and the frames its clouds came in (their pose is
the ``camera_pose`` parameter); any other frame cannot be resolved.
"""

from __future__ import annotations

import numpy as np
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.time import Time

from icgrasp_ros.geometry import make_pose, quat_xyzw_to_matrix

try:  # a full ROS install
    import tf2_ros
except ImportError:  # the PyPI wheels
    tf2_ros = None


class FrameResolver:
    """Poses of frames in the planning frame, for one node."""

    def __init__(self, node: Node):
        self.sensor_frames: set[str] = set()
        self.buffer = None
        if tf2_ros is not None:
            self.buffer = tf2_ros.Buffer()
            self.listener = tf2_ros.TransformListener(self.buffer, node)

    def pose(self, target: str, source: str, camera_pose: np.ndarray, stamp=None) -> np.ndarray:
        """(4, 4): the pose of frame ``source`` in frame ``target`` (empty target: ``source``
        itself) at ``stamp`` (a builtin_interfaces Time; None or zero: the latest). Raises
        ValueError, saying why, when it cannot be resolved."""
        if not target or target == source:
            return np.eye(4)
        if self.buffer is not None:
            return self._lookup(target, source, stamp)
        if source in self.sensor_frames:
            return camera_pose
        raise ValueError(
            f"no transform from {source!r} to the planning frame {target!r}: without tf2 only "
            f"the clouds' frames ({', '.join(sorted(self.sensor_frames)) or 'none yet'}) are "
            "known, through camera_pose"
        )

    def _lookup(self, target: str, source: str, stamp) -> np.ndarray:
        when = (
            Time.from_msg(stamp) if stamp is not None and (stamp.sec or stamp.nanosec) else Time()
        )
        try:
            t = self.buffer.lookup_transform(target, source, when, Duration(seconds=0.1)).transform
        except Exception as err:  # tf2's lookup, connectivity and extrapolation errors
            raise ValueError(f"no transform from {source!r} to {target!r}: {err}") from err
        q = np.array([t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w])
        p = np.array([t.translation.x, t.translation.y, t.translation.z])
        return make_pose(quat_xyzw_to_matrix(q), p)
