"""The MuJoCo grasp executor: says honestly whether a grasp holds (the one test of success).

Protocol, per grasp (numbers in ``Protocol``):
1. open the fingers to the commanded width plus ``open_margin`` (capped at the maximum);
2. collision check of palm and fingers against object and table at the grasp pose: any
   penetration deeper than ``collision_tol`` is a ``collision``;
3. close with a bounded force per finger (object weightless while closing if it floats, so
   only the fingers move it); no finger touching the object afterwards is ``no_contact``;
4. lift by ``lift_height`` (object under gravity); not lifted or not held is ``dropped_lift``;
5. shake along x and z, come to rest (``hold_time`` longer if set); not held afterwards, or
   slipped more than ``max_drift`` in the hand, is ``dropped_shake``; otherwise ``ok``.
In a cluttered scene (``Scene.neighbours``) the other objects stand on the table as free bodies
the hand can push: palm or fingers penetrating one at the grasp pose, or touching one while
closing, is ``neighbour`` (a failure of its own, ``NEIGHBOUR``).
"Touching" at the end of a phase means touching at some control step of its last
``touch_window`` seconds: a pinched object chatters against the pads, and a single step often
shows one pad a fraction of a millimetre off an object that rises with the hand and stays in
it (a check at one control step would call many held grasps dropped).
Every grasp starts from ``mj_resetData``, so the same input gives the same output.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from icgrasp_ros.geometry import (
    gripper,
    make_pose,
    matrix_to_quat_xyzw,
    pose_inverse,
    quat_xyzw_to_matrix,
)
from icgrasp_ros.sim.objects import GraspObject

REASONS = ("ok", "collision", "no_contact", "dropped_lift", "dropped_shake")
NEIGHBOUR = "neighbour"  # the hand struck another object of a cluttered scene
TABLE_HALF = (0.6, 0.6, 0.02)
# a, b, c, d of the table's top, world frame: a·x+b·y+c·z+d ≥ 0 above it
TABLE_PLANE = (0.0, 0.0, 1.0, 0.0)


@dataclass(frozen=True)
class Protocol:
    """The executor's numbers; the defaults are the documented protocol."""

    timestep: float = 0.002
    open_margin: float = 0.01  # m added to the commanded width before closing
    collision_tol: float = 0.001  # m of penetration tolerated at the grasp pose
    finger_force: float = 20.0  # N per finger, bounded closing force
    close_time: float = 0.12  # s
    lift_height: float = 0.10  # m
    lift_time: float = 0.20  # s
    shake_amplitude: float = 0.02  # m along x and z
    shake_freq: float = 4.0  # Hz, one full period
    max_drift: float = 0.02  # m the object may slip in the hand
    friction: float = 1.0
    control_every: int = 5  # physics steps per control update
    touch_window: float = 0.05  # s at a phase's end in which each pad must have touched
    hold_time: float = 0.0  # s of holding still after the shake before the last check

    def window_steps(self) -> int:
        """Control steps in ``touch_window``."""
        return max(1, int(round(self.touch_window / self.timestep / self.control_every)))


@dataclass
class GraspResult:
    success: bool
    reason: str
    lift_height: float  # m the object rose
    drift: float  # m the object moved in the hand from closing to the end


@dataclass
class Scene:
    """An object at a pose in the world, on a table (z = 0 plane) or floating, and the other
    objects around it (``neighbours``: (object, 4x4 object-to-world pose) pairs, on the table)."""

    obj: GraspObject
    pose: np.ndarray  # 4x4 object-to-world
    table: bool = True
    neighbours: tuple[tuple[GraspObject, np.ndarray], ...] = ()


def _mesh_assets(obj: GraspObject, prefix: str) -> str:
    return "\n".join(
        f'<mesh name="{prefix}{i}" vertex="{" ".join(f"{x:.6f}" for x in p.ravel())}"/>'
        for i, p in enumerate(obj.parts)
    )


def _mesh_geoms(obj: GraspObject, name: str, mesh: str, attributes: str) -> str:
    return "\n".join(
        f'<geom name="{name}{i}" type="mesh" mesh="{mesh}{i}" {attributes}/>'
        for i in range(len(obj.parts))
    )


def _neighbour_bodies(neighbours: tuple[tuple[GraspObject, np.ndarray], ...]) -> tuple[str, str]:
    """Mesh assets and free bodies ``neighbour{k}`` of a scene's other objects, each with the
    density that gives its own mass."""
    assets, bodies = [], []
    for k, (obj, _) in enumerate(neighbours):
        density = obj.mass / max(obj.volume, 1e-9)
        assets.append(_mesh_assets(obj, f"n{k}_"))
        geoms = _mesh_geoms(obj, f"n{k}_", f"n{k}_", f'density="{density:.3f}"')
        bodies.append(f'<body name="neighbour{k}"><freejoint name="neighbour{k}"/>{geoms}</body>')
    return "\n".join(assets), "\n".join(bodies)


def scene_mjcf(
    obj: GraspObject,
    table: bool,
    protocol: Protocol,
    neighbours: tuple[tuple[GraspObject, np.ndarray], ...] = (),
) -> str:
    """MJCF of the grasp world: optional table, the object as a free body of convex mesh
    geoms (density chosen to give the object's mass), the neighbours likewise, and the
    gripper."""
    extra_assets, extra_bodies = _neighbour_bodies(neighbours)
    assets = _mesh_assets(obj, "part") + extra_assets
    density = obj.mass / max(obj.volume, 1e-9)
    geoms = _mesh_geoms(obj, "obj", "part", 'class="object"')
    table_xml = (
        f'<geom name="table" type="box" size="{TABLE_HALF[0]} {TABLE_HALF[1]} {TABLE_HALF[2]}" '
        f'pos="0 0 {-TABLE_HALF[2]}" class="object"/>'
        if table
        else ""
    )
    f = protocol.friction
    return f"""
<mujoco model="grasp_world">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{protocol.timestep}" cone="elliptic" impratio="5" integrator="implicitfast"/>
  <default>
    <geom condim="4" friction="{f} 0.02 0.0001" solref="0.004 1" solimp="0.95 0.99 0.001"/>
    <default class="object"><geom density="{density:.3f}"/></default>
    <default class="gripper"><geom group="1"/></default>
    <default class="finger"><geom group="1" density="2000"/></default>
  </default>
  <asset>{assets}</asset>
  <worldbody>
    {table_xml}
    <body name="object"><freejoint name="object"/>{geoms}</body>
    {extra_bodies}
    {gripper.gripper_mjcf()}
  </worldbody>
  <actuator>
    <position name="x" joint="gripper_x" kp="4000" kv="200"/>
    <position name="y" joint="gripper_y" kp="4000" kv="200"/>
    <position name="z" joint="gripper_z" kp="4000" kv="200"/>
    <motor name="left" joint="gripper_left" ctrlrange="-100 0"/>
    <motor name="right" joint="gripper_right" ctrlrange="-100 0"/>
  </actuator>
</mujoco>"""


class GraspExecutor:
    """Executes grasps on one scene; models are compiled once per (object, table)."""

    def __init__(self, scene: Scene, protocol: Protocol | None = None):
        self.scene = scene
        self.protocol = protocol or Protocol()
        self.model = mujoco.MjModel.from_xml_string(
            scene_mjcf(scene.obj, scene.table, self.protocol, scene.neighbours)
        )
        self.data = mujoco.MjData(self.model)
        # pad contacts at the last phase's final steps
        self._touches: list[tuple[bool, bool]] = []
        self._struck = False  # the hand touched a neighbour during the last phase
        self._ids()

    def _ids(self) -> None:
        m = self.model
        self.hand_body = m.body("gripper_hand").id
        self.obj_body = m.body("object").id
        gbody = m.geom_bodyid
        self.gripper_geoms = {
            m.geom(n).id for n in ("gripper_palm", "gripper_finger_left", "gripper_finger_right")
        }
        self.finger_geoms = (m.geom("gripper_finger_left").id, m.geom("gripper_finger_right").id)
        self.object_geoms = {g for g in range(m.ngeom) if gbody[g] == self.obj_body}
        # lookup by geom id
        self.is_object_geom = np.isin(np.arange(m.ngeom), sorted(self.object_geoms))
        self.table_geoms = {m.geom("table").id} if self.scene.table else set()
        bodies = [m.body(f"neighbour{k}").id for k in range(len(self.scene.neighbours))]
        self.neighbour_geoms = {g for g in range(m.ngeom) if gbody[g] in bodies}
        self.is_neighbour_geom = np.isin(np.arange(m.ngeom), sorted(self.neighbour_geoms))
        self.is_gripper_geom = np.isin(np.arange(m.ngeom), sorted(self.gripper_geoms))
        self.is_finger_geom = [np.arange(m.ngeom) == f for f in self.finger_geoms]
        self.q_neighbours = [
            m.jnt_qposadr[m.joint(f"neighbour{k}").id] for k in range(len(bodies))
        ]
        self.q_obj = m.jnt_qposadr[m.joint("object").id]
        self.q_fingers = [m.jnt_qposadr[m.joint(n).id] for n in ("gripper_left", "gripper_right")]
        self.gravity = m.opt.gravity.copy()

    def _reset(self, grasp_pose: np.ndarray, opening: float) -> None:
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        m.body_pos[self.hand_body] = grasp_pose[:3, 3]
        m.body_quat[self.hand_body] = _quat_wxyz(grasp_pose[:3, :3])
        pose = self.scene.pose
        d.qpos[self.q_obj : self.q_obj + 3] = pose[:3, 3]
        d.qpos[self.q_obj + 3 : self.q_obj + 7] = _quat_wxyz(pose[:3, :3])
        for q, (_, placed) in zip(self.q_neighbours, self.scene.neighbours):
            d.qpos[q : q + 3] = placed[:3, 3]
            d.qpos[q + 3 : q + 7] = _quat_wxyz(placed[:3, :3])
        for q in self.q_fingers:
            d.qpos[q] = opening / 2
        mujoco.mj_forward(m, d)

    def park(self) -> None:
        """Object at its scene pose, gripper open and far away (for the camera and settling)."""
        self._reset(make_pose(np.eye(3), np.array([0.0, 0.0, 2.0])), gripper.MAX_WIDTH)

    def _in_collision(self, others: set[int] | None = None) -> bool:
        """Whether palm or fingers penetrate ``others`` (default: the object and the table)
        deeper than the protocol tolerates."""
        d, tol = self.data, self.protocol.collision_tol
        others = self.object_geoms | self.table_geoms if others is None else others
        for c in d.contact[: d.ncon]:
            pair = {c.geom1, c.geom2}
            if pair & self.gripper_geoms and pair & others and c.dist < -tol:
                return True
        return False

    def _in_contact(self, a: np.ndarray, b: np.ndarray) -> bool:
        """Whether a geom of ``a`` touches one of ``b`` now (masks by geom id; array ops: this
        runs at every control step)."""
        pairs = self.data.contact.geom  # (ncon, 2) geom ids
        in_a, in_b = a[pairs], b[pairs]
        return bool(np.any((in_a[:, 0] & in_b[:, 1]) | (in_a[:, 1] & in_b[:, 0])))

    def _touching_neighbour(self) -> bool:
        """Whether palm or a finger touches a neighbour now."""
        return self._in_contact(self.is_gripper_geom, self.is_neighbour_geom)

    def _fingers_touched(self) -> tuple[bool, bool]:
        """Whether each pad touched the object at some control step of the last phase's final
        ``touch_window`` (a single step misses pads that chatter on a held object)."""
        return any(left for left, _ in self._touches), any(right for _, right in self._touches)

    def _fingers_touching(self) -> tuple[bool, bool]:
        """Whether each pad touches the object now."""
        left, right = (self._in_contact(f, self.is_object_geom) for f in self.is_finger_geom)
        return left, right

    def _run(self, duration: float, target: Callable[[float], tuple[float, float, float]]) -> None:
        """Step for ``duration`` s, setting the x/y/z position targets from ``target(t)``."""
        p = self.protocol
        n = max(1, int(round(duration / p.timestep / p.control_every)))
        window_start = n - p.window_steps()
        self._touches = []
        self._struck = False
        for k in range(n):
            self.data.ctrl[:3] = target((k + 1) / n)
            mujoco.mj_step(self.model, self.data, nstep=p.control_every)
            if k >= window_start:
                self._touches.append(self._fingers_touching())
            if self.neighbour_geoms:
                self._struck |= self._touching_neighbour()

    def _object_in_hand(self, grasp_pose: np.ndarray) -> np.ndarray:
        d = self.data
        hand = make_pose(d.xmat[self.hand_body].reshape(3, 3), d.xpos[self.hand_body])
        return (pose_inverse(hand) @ np.append(d.xpos[self.obj_body], 1.0))[:3]

    def collides(self, grasp_pose: np.ndarray, width: float) -> bool:
        """Step 2 of the protocol alone: whether palm or fingers, opened as ``execute`` opens
        them for ``width`` (m), penetrate the object or the table at ``grasp_pose`` (4x4, world).
        Leaves the scene reset at that pose, as ``execute`` continues from it."""
        opening = float(np.clip(width + self.protocol.open_margin, 0.0, gripper.MAX_WIDTH))
        self._reset(grasp_pose, opening)
        return self._in_collision()

    def execute(self, grasp_pose: np.ndarray, width: float) -> GraspResult:
        """Run the protocol for one grasp (4x4 gripper-base pose in the world, width in m)."""
        p, d = self.protocol, self.data
        if not (np.all(np.isfinite(grasp_pose)) and np.isfinite(width)):
            return GraspResult(False, "collision", 0.0, 0.0)
        if self.collides(grasp_pose, width):
            return GraspResult(False, "collision", 0.0, 0.0)
        if self.neighbour_geoms and self._in_collision(self.neighbour_geoms):
            return GraspResult(False, NEIGHBOUR, 0.0, 0.0)
        floating = not self.scene.table
        if floating:
            self.model.opt.gravity[:] = 0.0
        d.ctrl[3:5] = -p.finger_force
        self._run(p.close_time, lambda s: (0.0, 0.0, 0.0))
        self.model.opt.gravity[:] = self.gravity
        if self._struck:
            return GraspResult(False, NEIGHBOUR, 0.0, 0.0)
        if not any(self._fingers_touched()):
            return GraspResult(False, "no_contact", 0.0, 0.0)
        z0 = d.xpos[self.obj_body][2]
        held0 = self._object_in_hand(grasp_pose)
        self._run(p.lift_time, lambda s: (0.0, 0.0, p.lift_height * s))
        lifted = d.xpos[self.obj_body][2] - z0
        if lifted < 0.5 * p.lift_height or not all(self._fingers_touched()):
            return GraspResult(
                False,
                "dropped_lift",
                float(lifted),
                _dist(self._object_in_hand(grasp_pose), held0),
            )
        a, w = p.shake_amplitude, 2 * np.pi
        self._run(
            1.0 / p.shake_freq,
            lambda s: (a * np.sin(w * s), 0.0, p.lift_height + a * np.sin(2 * w * s)),
        )
        self._run(0.05 + p.hold_time, lambda s: (0.0, 0.0, p.lift_height))
        lifted = d.xpos[self.obj_body][2] - z0
        drift = _dist(self._object_in_hand(grasp_pose), held0)
        held = (
            all(self._fingers_touched()) and lifted > 0.5 * p.lift_height and drift < p.max_drift
        )
        return GraspResult(held, "ok" if held else "dropped_shake", float(lifted), drift)

    def execute_many(self, poses: np.ndarray, widths: np.ndarray) -> list[GraspResult]:
        return [self.execute(T, float(w)) for T, w in zip(poses, widths)]


def _quat_wxyz(R: np.ndarray) -> np.ndarray:
    """MuJoCo's (w, x, y, z) order, converted here only."""
    q = matrix_to_quat_xyzw(R)
    return np.array([q[3], q[0], q[1], q[2]])


def _dist(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b))


def settle_on_table(
    obj: GraspObject, rotation: np.ndarray, protocol: Protocol | None = None, seconds: float = 1.0
) -> np.ndarray:
    """A stable resting pose: drop the object in ``rotation`` just above the table and let it
    come to rest (the gripper parked far away). Returns the 4x4 object-to-world pose."""
    lowest = (np.vstack(obj.parts) @ rotation.T)[:, 2].min()
    start = make_pose(rotation, np.array([0.0, 0.0, 0.002 - lowest]))
    ex = GraspExecutor(Scene(obj, start, table=True), protocol)
    ex.park()
    mujoco.mj_step(ex.model, ex.data, nstep=int(seconds / ex.protocol.timestep))
    q = ex.data.qpos[ex.q_obj : ex.q_obj + 7]
    pose = make_pose(quat_xyzw_to_matrix(np.array([q[4], q[5], q[6], q[3]])), q[:3].copy())
    pose[:2, 3] = 0.0  # keep the object at the table centre
    return pose
