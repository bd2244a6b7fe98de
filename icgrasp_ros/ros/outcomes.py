"""How outcomes reach the planner node: a pose on ``grasp_success`` / ``grasp_failure``, or a
planned grasp's id on ``grasp_outcome``.

``grasp_success`` / ``grasp_failure`` (geometry_msgs/PoseStamped): the pose of the user's gripper
link, in any frame the node resolves; the stamp names the cloud it was planned on (zero: the
latest). ``grasp_outcome`` (diagnostic_msgs/KeyValue): ``key`` a grasp id from the plan message
(``grasps/plan``), ``value`` "success" or "failure"; the grasp's pose, width and cloud are the
planner's own, so nothing is lost in a round trip.
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Callable

import numpy as np
from diagnostic_msgs.msg import KeyValue
from geometry_msgs.msg import PoseStamped

Found = Callable[[], tuple[int, str, np.ndarray, float]]
VALUES = {"success": True, "failure": False}


class PlanHistory:
    """The grasps of the last ``plans`` plans by id: cloud key, frame, gripper-frame pose and
    width."""

    def __init__(self, plans: int = 16):
        self.plans = plans
        self.next_id = 1
        self._plans: OrderedDict[int, dict[int, tuple[int, str, np.ndarray, float]]] = (
            OrderedDict()
        )

    def add(self, key: int, frame: str, poses: np.ndarray, widths: np.ndarray) -> np.ndarray:
        """Record one plan's grasps; returns their ids (K,) as uint32."""
        ids = np.arange(self.next_id, self.next_id + len(poses), dtype=np.uint64)
        self.next_id += len(poses)
        if not len(ids):  # nothing to name: an empty plan keeps no slot
            return ids.astype(np.uint32)
        plan = {int(i): (key, frame, P.copy(), float(w)) for i, P, w in zip(ids, poses, widths)}
        self._plans[int(ids[0])] = plan
        while len(self._plans) > self.plans:
            self._plans.popitem(last=False)
        return (ids % 2**32).astype(np.uint32)

    def find(self, grasp_id: int) -> tuple[int, str, np.ndarray, float]:
        """The grasp with ``grasp_id``; ValueError when it is unknown or forgotten."""
        for plan in self._plans.values():
            if grasp_id in plan:
                return plan[grasp_id]
        raise ValueError(f"grasp id {grasp_id} is not among the last {self.plans} plans")


class OutcomeInputs:
    """The node's outcome subscriptions; each message becomes ``handle(kind, success, found)``."""

    def __init__(self, node, handle: Callable[[str, bool, Found], None]):
        self.node, self.handle = node, handle
        node.create_subscription(PoseStamped, "grasp_success", lambda m: self._pose(m, True), 10)
        node.create_subscription(PoseStamped, "grasp_failure", lambda m: self._pose(m, False), 10)
        node.create_subscription(KeyValue, "grasp_outcome", self._by_id, 10)

    def _pose(self, msg: PoseStamped, success: bool) -> None:
        self.handle(
            "success" if success else "failure", success, lambda: self.node.pose_outcome(msg)
        )

    def _by_id(self, msg: KeyValue) -> None:
        if msg.value not in VALUES:
            self.handle(
                "outcome",
                False,
                lambda: _refuse(
                    f"grasp_outcome value must be 'success' or 'failure', got {msg.value!r}"
                ),
            )
            return
        self.handle(msg.value, VALUES[msg.value], lambda: self.node.history.find(_id(msg.key)))


def _id(key: str) -> int:
    try:
        return int(key)
    except ValueError:
        raise ValueError(f"grasp_outcome key must be a grasp id, got {key!r}") from None


def _refuse(why: str):
    raise ValueError(why)
