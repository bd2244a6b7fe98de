"""A simulated depth camera: ray casting inside MuJoCo (mj_multiRay), no OpenGL needed.

It returns the object's segmented point cloud in the world frame, from one viewpoint (a
single-view partial cloud, what a real depth camera gives) or several (a fuller surface), or
the whole scene it sees (table, object and neighbours) with what each point is."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from icgrasp_ros.sim.executor import TABLE_PLANE, GraspExecutor

EDGE_JUMP = 0.02  # m of depth between neighbouring pixels that makes an edge
# what a ray hit (``capture_labelled``): the object, neighbour k at k + 1, the table, nothing
OBJECT, TABLE, MISS = 0, -1, -2


def _hit_labels(executor: GraspExecutor, geom: np.ndarray) -> np.ndarray:
    """Per ray, what its geom id (-1: none) belongs to (OBJECT, k + 1, TABLE or MISS)."""
    m = executor.model
    lookup = np.full(m.ngeom + 1, MISS, dtype=np.int64)  # index -1 (no hit) is the last
    lookup[sorted(executor.object_geoms)] = OBJECT
    lookup[sorted(executor.table_geoms)] = TABLE
    for g in executor.neighbour_geoms:
        name = m.body(int(m.geom_bodyid[g])).name
        lookup[g] = int(name.removeprefix("neighbour")) + 1
    return lookup[geom]


@dataclass(frozen=True)
class DepthCamera:
    """A pinhole camera of ``width`` x ``height`` rays over ``fov_deg`` (vertical)."""

    width: int = 160
    height: int = 120
    fov_deg: float = 45.0
    noise_std: float = 0.0  # m, Gaussian depth noise along each ray
    max_range: float = 3.0  # m
    # share of the object's edge pixels (next to the table over EDGE_JUMP m further) whose
    # return mixes both surfaces: a depth anywhere between them ("flying pixels")
    edge_mix: float = 0.0

    def ray_directions(self, eye: np.ndarray, target: np.ndarray) -> np.ndarray:
        """Unit ray directions (H*W, 3) in the world frame, looking from ``eye`` at ``target``."""
        fwd = target - eye
        fwd = fwd / np.linalg.norm(fwd)
        up = np.array([0.0, 0.0, 1.0]) if abs(fwd[2]) < 0.99 else np.array([1.0, 0.0, 0.0])
        right = np.cross(fwd, up)
        right /= np.linalg.norm(right)
        down = np.cross(fwd, right)
        f = 0.5 * self.height / np.tan(np.radians(self.fov_deg) / 2)
        u = np.arange(self.width) - (self.width - 1) / 2
        v = np.arange(self.height) - (self.height - 1) / 2
        uu, vv = np.meshgrid(u, v)
        dirs = f * fwd + uu.reshape(-1, 1) * right + vv.reshape(-1, 1) * down
        return dirs / np.linalg.norm(dirs, axis=1, keepdims=True)

    def capture(
        self,
        executor: GraspExecutor,
        eye: np.ndarray,
        target: np.ndarray,
        rng: np.random.Generator | None = None,
    ) -> np.ndarray:
        """Object points (N, 3, world frame) hit by rays from ``eye``; the gripper is parked."""
        points, labels = self.capture_labelled(executor, eye, target, rng)
        return points[labels == OBJECT]

    def capture_labelled(
        self,
        executor: GraspExecutor,
        eye: np.ndarray,
        target: np.ndarray,
        rng: np.random.Generator | None = None,
        scene: bool = False,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Points (N, 3, world frame) hit by rays from ``eye`` and what each hit (N,): OBJECT
        (0), neighbour k + 1, or TABLE (-1); with ``scene`` False only the object's points
        come back. The gripper is parked."""
        executor.park()
        eye = np.asarray(eye, float)
        dirs = self.ray_directions(eye, np.asarray(target, float))
        n = len(dirs)
        geom = np.zeros(n, dtype=np.int32)
        dist = np.zeros(n)
        group = np.array([1, 0, 0, 0, 0, 0], dtype=np.uint8)  # objects and table, not the gripper
        mujoco.mj_multiRay(
            executor.model,
            executor.data,
            eye,
            dirs.ravel(),
            group,
            True,
            -1,
            geom,
            dist,
            None,
            n,
            self.max_range,
        )
        labels = _hit_labels(executor, geom)
        hit = labels == OBJECT
        if self.edge_mix > 0:
            # the table behind a pixel caps how far its return can fly
            normal, offset = np.asarray(TABLE_PLANE[:3]), TABLE_PLANE[3]
            along = dirs @ normal
            behind = np.where(along < 0, -(eye @ normal + offset) / np.minimum(along, -1e-9), 0)
            dist = self._mixed_edges(dist, hit, behind, rng or np.random.default_rng(0))
        keep = labels > MISS if scene else hit
        depth = dist[keep]
        if self.noise_std > 0:
            depth = depth + (rng or np.random.default_rng(0)).normal(
                0.0, self.noise_std, depth.shape
            )
        return eye + depth[:, None] * dirs[keep], labels[keep]

    def _mixed_edges(
        self, dist: np.ndarray, hit: np.ndarray, behind: np.ndarray, rng: np.random.Generator
    ) -> np.ndarray:
        """Ray distances (H*W,) with ``edge_mix`` of the object pixels that border a farther
        background return (4-neighbours, a jump over EDGE_JUMP) moved a uniform share of the way
        to it, as a sensor averaging both surfaces in one pixel reports, but not past the table
        along their own ray (``behind``: its distance there, 0 where the ray never meets it)."""
        image = dist.reshape(self.height, self.width)
        on = hit.reshape(image.shape)
        far = np.zeros(image.shape)
        for axis, step in ((0, 1), (0, -1), (1, 1), (1, -1)):
            nb, nb_on = np.roll(image, step, axis), np.roll(on, step, axis)
            valid = ~nb_on & (nb > 0) & (nb - image > EDGE_JUMP)
            # rolled-in borders are not neighbours
            edge = [slice(None), slice(None)]
            edge[axis] = 0 if step == 1 else -1
            valid[tuple(edge)] = False
            far = np.where(valid & on & (nb > far), nb, far)
        far = np.minimum(far, behind.reshape(image.shape))
        mix = (far > image) & (rng.random(image.shape) < self.edge_mix)
        out = image.copy()
        out[mix] += rng.random(int(mix.sum())) * (far[mix] - image[mix])
        return out.reshape(-1)


def viewpoints(
    n: int,
    rng: np.random.Generator,
    center: np.ndarray,
    distance: float = 0.5,
    min_elevation_deg: float = 20.0,
    max_elevation_deg: float = 75.0,
) -> np.ndarray:
    """``n`` camera positions around ``center`` on the upper hemisphere (table scenes),
    ``distance`` (m) away, elevations in degrees above the horizontal."""
    az = rng.uniform(0, 2 * np.pi, n)
    el = np.radians(rng.uniform(min_elevation_deg, max_elevation_deg, n))
    offs = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=1)
    return center + distance * offs


@dataclass(frozen=True)
class RobotView:
    """Where a robot's depth camera looks at an object on the table from, and what it loses:
    ``distance`` (m) from the object, elevation (deg) above the table, any azimuth, depth noise
    ``noise_std`` (m) along each ray, a share ``missing`` of returns dropped and a share
    ``edge_mix`` of the edge pixels mixed with the table behind them (``DepthCamera``)."""

    distance: tuple[float, float] = (0.4, 0.9)
    elevation_deg: tuple[float, float] = (20.0, 75.0)
    noise_std: float = 0.002
    missing: float = 0.05
    edge_mix: float = 0.0

    def capture(self, executor: GraspExecutor, rng: np.random.Generator) -> np.ndarray:
        """The object's points (N, 3, world frame) seen from one random robot viewpoint."""
        return self._capture(executor, rng, scene=False)[0]

    def capture_scene(
        self, executor: GraspExecutor, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray]:
        """Everything the camera sees from one random robot viewpoint aimed at the object: the
        table, the object and its neighbours (N, 3, world frame), and what each point is (N,):
        OBJECT, neighbour k + 1 or TABLE (``DepthCamera.capture_labelled``)."""
        return self._capture(executor, rng, scene=True)

    def _capture(
        self, executor: GraspExecutor, rng: np.random.Generator, scene: bool
    ) -> tuple[np.ndarray, np.ndarray]:
        centre = executor.scene.pose[:3, 3]
        distance = rng.uniform(*self.distance)
        eye = viewpoints(1, rng, centre, distance, *self.elevation_deg)[0]
        camera = DepthCamera(noise_std=self.noise_std, edge_mix=self.edge_mix)
        seen, labels = camera.capture_labelled(executor, eye, centre, rng, scene)
        kept = rng.random(len(seen)) >= self.missing
        return seen[kept], labels[kept]


def capture_cloud(
    executor: GraspExecutor,
    num_views: int,
    rng: np.random.Generator,
    camera: DepthCamera | None = None,
) -> np.ndarray:
    """The object's cloud from ``num_views`` random viewpoints (1 = single-view partial)."""
    return capture_labelled_cloud(executor, num_views, rng, camera, scene=False)[0]


def capture_labelled_cloud(
    executor: GraspExecutor,
    num_views: int,
    rng: np.random.Generator,
    camera: DepthCamera | None = None,
    scene: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """What ``num_views`` random viewpoints see and what each point is
    (``DepthCamera.capture_labelled``): the whole scene, or with ``scene`` False the object."""
    cam = camera or DepthCamera()
    center = executor.scene.pose[:3, 3]
    views = [
        cam.capture_labelled(executor, eye, center, rng, scene)
        for eye in viewpoints(num_views, rng, center)
    ]
    return np.vstack([v[0] for v in views]), np.concatenate([v[1] for v in views])
