"""The grasp policy: scene encoder + gripper-scene encoder ϕ + flow head, sampled by Euler steps.

``GraspPolicy.plan(points, num_grasps, seed)`` turns one cloud (metres, any frame) into
gripper-base poses (``geometry.gripper``) in that frame and widths. Checkpoints hold the
config, the weights and a format version, and load with ``weights_only=True``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from icgrasp_ros.geometry import make_pose
from icgrasp_ros.geometry.point_cloud import validate_cloud
from icgrasp_ros.model.context_encoder import ContextEncoder, ContextQueries, to_gripper_frame
from icgrasp_ros.model.flow_head import FlowHead
from icgrasp_ros.model.flow_matching import (
    SAMPLERS,
    FlowState,
    euler_step,
    heun_step,
    interpolate,
    nearest_symmetric,
    sample_prior,
)
from icgrasp_ros.model.gripper_encoder import GripperSceneEncoder, JointQueries
from icgrasp_ros.model.irreps import num_components
from icgrasp_ros.model.scene_encoder import (
    EncodedScene,
    SceneEncoder,
    SceneGraph,
    build_scene_graph,
)
from icgrasp_ros.model.success_scorer import SuccessScorer, feature_dim, grasp_features

FORMAT_VERSION = 1
CHECKPOINT_DIR = Path(__file__).parents[1] / "checkpoints"
DEFAULT_CHECKPOINT = "incontext"  # the shipped policy the planner, the demo and the CLI use


@dataclass(frozen=True)
class PolicyConfig:
    """Model sizes; the defaults balance speed and accuracy on 2 CPU cores."""

    l_max: int = 2
    channels: int = 16
    num_points: int = 512  # points fed to the encoder (a seeded random subset)
    level_sizes: tuple[int, int] = (128, 32)
    k_points: int = 16  # points gathered per level-1 node
    k_nodes: int = 8  # neighbours within a level and from the level below
    k_query: int = 12  # level-1 nodes gathered per joint query
    k_query_coarse: int = 4  # level-2 nodes gathered per joint query
    query_layers: int = 1
    heads: int = 4
    pos_scale: float = 0.1  # metres per network unit
    noise_std: float = 1.0  # prior position std, network units
    flow_steps: int = 20
    context: bool = False  # with the context encoder (paper §III-A)
    success_scorer: bool = False  # with a fitted success scorer for the ranking (success_scorer)
    # m: trained with the table under the object in its input (geometry.support); 0: not
    support_margin: float = 0.0

    @classmethod
    def from_dict(cls, d: dict) -> "PolicyConfig":
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown policy config keys: {sorted(unknown)}")
        d = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
        return cls(**d)


@dataclass
class PreparedScene:
    """A cloud ready for the network: its graph and the frame shift back to the input frame."""

    graph: SceneGraph
    centroid: np.ndarray  # (3,) metres, input frame


@dataclass
class EncodedCloud:
    """One cloud through the scene encoder (``GraspPolicy.encode_cloud``), and the shift back to
    its frame: what ``plan`` and ``grasp_queries`` share when both run on the same cloud."""

    scene: EncodedScene
    centroid: np.ndarray  # (3,) metres, input frame


class GraspPolicy(nn.Module):
    def __init__(self, config: PolicyConfig | None = None):
        super().__init__()
        self.config = cfg = config or PolicyConfig()
        self.scene_encoder = SceneEncoder(cfg.channels, cfg.l_max, cfg.k_points, cfg.k_nodes)
        self.gripper_encoder = GripperSceneEncoder(
            cfg.channels,
            cfg.l_max,
            cfg.query_layers,
            cfg.heads,
            cfg.k_query,
            cfg.k_query_coarse,
            cfg.pos_scale,
        )
        self.flow_head = FlowHead(cfg.channels, cfg.l_max)
        self.context_encoder = (
            ContextEncoder(cfg.channels, cfg.l_max, cfg.heads) if cfg.context else None
        )
        self.success_scorer = (
            SuccessScorer(feature_dim(cfg.channels, cfg.l_max)) if cfg.success_scorer else None
        )

    # -- scenes -----------------------------------------------------------------------
    def prepare(
        self, points: np.ndarray, rng: np.random.Generator, checked: bool = False
    ) -> PreparedScene:
        """Validate (unless ``checked``: ``validate_cloud`` already passed it), subsample,
        centre and scale one cloud, and build its graph."""
        centred, centroid = self._normalise(points, rng, checked)
        return PreparedScene(
            build_scene_graph([centred], self.config.num_points, self.config.level_sizes), centroid
        )

    def _normalise(
        self, points: np.ndarray, rng: np.random.Generator, checked: bool = False
    ) -> tuple[np.ndarray, np.ndarray]:
        """Seeded random subset (order-based, so rigid motions commute with it), centred on its
        centroid and scaled to network units. ValueError on unusable clouds (not checked again
        if ``checked``)."""
        pts = points if checked else validate_cloud(points)
        if len(pts) > self.config.num_points:
            pts = pts[np.sort(rng.choice(len(pts), self.config.num_points, replace=False))]
        centroid = pts.mean(0)
        return (pts - centroid) / self.config.pos_scale, centroid

    def encode_scene(self, graph: SceneGraph) -> EncodedScene:
        return self.scene_encoder(graph)

    @torch.inference_mode()
    def encode_context(
        self, clouds: list[np.ndarray], poses: np.ndarray, widths: np.ndarray
    ) -> ContextQueries:
        """Context joint queries of successful grasps (pose 4x4 and width in the frame of its
        cloud), each in its own grasp frame: computed once per entry, then cached by callers."""
        cfg = self.config
        # each entry seeded alike, not by its position in the list
        centred, centroids = zip(
            *(self._normalise(cloud, np.random.default_rng(0)) for cloud in clouds)
        )
        x = self._state(np.asarray(poses), widths, np.stack(centroids))
        return self.context_queries(
            build_scene_graph(list(centred), cfg.num_points, cfg.level_sizes), x
        )

    @torch.inference_mode()
    def encode_cloud(
        self, points: np.ndarray, seed: int = 0, checked: bool = False
    ) -> EncodedCloud:
        """Validate (unless ``checked``), subsample (seeded), centre and encode one cloud."""
        prepared = self.prepare(points, np.random.default_rng(seed), checked)
        return EncodedCloud(self.encode_scene(prepared.graph), prepared.centroid)

    @torch.inference_mode()
    def grasp_queries(
        self, cloud: EncodedCloud, poses: np.ndarray, widths: np.ndarray
    ) -> ContextQueries:
        """ϕ at given grasps (4x4 in the cloud's frame) on one encoded cloud, each in its own grasp
        frame, exactly as a context entry of that grasp would be encoded."""
        return self._queries_in_grasp_frames(
            cloud.scene, self._state(poses, widths, cloud.centroid)
        )

    def success_probability(
        self, cloud: EncodedCloud, poses: np.ndarray, widths: np.ndarray, cues: np.ndarray
    ) -> np.ndarray:
        """(N,) the fitted success scorer's chance that cleared grasps (4x4 in the cloud's frame)
        hold, given their clearance cues (``success_scorer``); ValueError without a scorer."""
        if self.success_scorer is None:
            raise ValueError(
                "this checkpoint has no success scorer (icgrasp train-scorer fits one)"
            )
        return self.success_scorer.probability(grasp_features(self, cloud, poses, widths, cues))

    def attach_scorer(self, scorer: SuccessScorer) -> None:
        """Use (and save with the weights) a scorer fitted on this policy's ϕ."""
        self.config = dataclasses.replace(self.config, success_scorer=True)
        self.success_scorer = scorer

    def _state(self, poses: np.ndarray, widths: np.ndarray, centroid: np.ndarray) -> FlowState:
        """Grasps (4x4 and widths in a cloud's frame) as a flow state about that cloud's centroid
        (3,), or each about its own cloud's (G, 3)."""
        as_t = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float32)
        return FlowState(
            as_t(poses[:, :3, :3]),
            as_t((poses[:, :3, 3] - centroid) / self.config.pos_scale),
            as_t(widths),
        )

    def context_queries(self, graph: SceneGraph, x: FlowState) -> ContextQueries:
        """ϕ at the context grasps x (grouped by scene, network units) at t = 1, in each grasp's
        frame."""
        return self._queries_in_grasp_frames(self.encode_scene(graph), x)

    def _queries_in_grasp_frames(self, scene: EncodedScene, x: FlowState) -> ContextQueries:
        q = self.joint_queries(scene, x, torch.ones(len(x.w), device=x.w.device))
        local = to_gripper_frame(q, x.R, x.p, self.config.l_max)
        return ContextQueries(local.pos, local.feat)

    # -- one flow step ----------------------------------------------------------------
    def joint_queries(self, scene: EncodedScene, x: FlowState, t: torch.Tensor) -> JointQueries:
        return self.gripper_encoder(scene, x.R, x.p, x.w, t)

    def displacement(
        self,
        scene: EncodedScene,
        x: FlowState,
        t: torch.Tensor,
        context: ContextQueries | None = None,
        mask: torch.Tensor | None = None,
    ) -> tuple:
        """Predicted remaining displacement to the grasp (ω, v, δw) at flow time t, grasps
        grouped by scene; with a context encoder the joint queries are first modulated
        (eq. 5) by ``context``: (B, ...) entries shared by all scenes, or (S, B, ...) per
        scene with ``mask`` (S, B) marking the used slots."""
        q = self.joint_queries(scene, x, t)
        if self.context_encoder is not None and (context is None or not context.pos.shape[-3]):
            # no entry: w is one constant, and the queries need not be turned into grasp frames
            w = self.context_encoder.constant_weights(q.feat)
            q = JointQueries(q.pos, ContextEncoder.modulate(q.feat, w, self.config.l_max))
        elif self.context_encoder is not None:
            s = scene.graph.num_scenes
            ctx = context if context.pos.dim() == 4 else context.expand(s)
            local = to_gripper_frame(q, x.R, x.p, self.config.l_max)
            by_scene = JointQueries(
                local.pos.unflatten(0, (s, -1)), local.feat.unflatten(0, (s, -1))
            )
            w = self.context_encoder.weights(by_scene, ctx, t.unflatten(0, (s, -1)), mask).flatten(
                0, 1
            )
            q = JointQueries(q.pos, ContextEncoder.modulate(q.feat, w, self.config.l_max))
        return self.flow_head(q)

    def empty_context(self) -> ContextQueries:
        n, c = num_components(self.config.l_max), self.config.channels
        return ContextQueries(torch.zeros(0, 4, 3), torch.zeros(0, 4, n, c))

    # -- sampling ---------------------------------------------------------------------
    @torch.inference_mode()
    def sample(
        self,
        scene: EncodedScene,
        x0: FlowState,
        steps: int,
        context: ContextQueries | None = None,
        t0: float = 0.0,
        sampler: str = "euler",
    ) -> FlowState:
        """Integration in ``steps`` equal steps from x0 at ``t0`` (grasps grouped by scene) to
        t = 1 by ``sampler``: ``euler`` (one network evaluation a step) or ``heun`` (two, the
        last step one; ``flow_matching.heun_step``)."""
        if sampler not in SAMPLERS:
            raise ValueError(f"sampler must be one of {SAMPLERS}, got {sampler!r}")
        predict = lambda x, t: self.displacement(scene, x, torch.full((len(x.w),), t), context)
        x, dt = x0, (1.0 - t0) / steps
        for k in range(steps):
            t = t0 + k * dt
            if sampler == "heun":
                x = heun_step(x, predict(x, t), t, dt, predict)
            else:
                x = euler_step(x, predict(x, t), t, dt)
        return x

    @torch.inference_mode()
    def plan(
        self,
        points: np.ndarray,
        num_grasps: int,
        seed: int = 0,
        steps: int | None = None,
        noise: FlowState | None = None,
        context: ContextQueries | None = None,
        encoded: EncodedCloud | None = None,
        start: tuple[np.ndarray, np.ndarray] | None = None,
        start_t: float | None = None,
        sampler: str = "euler",
    ) -> tuple[np.ndarray, np.ndarray]:
        """Grasps for one cloud: poses (num_grasps, 4, 4) of the gripper base in the cloud's
        frame and widths (num_grasps,) in metres. ``noise`` overrides the seeded prior sample
        (network units about the centroid), which the equivariance tests use; ``context``
        (from ``encode_context``) steers the grasps if the policy has a context encoder;
        ``encoded`` is ``encode_cloud(points, seed)`` when the caller already has it.
        ``start`` (poses (K, 4, 4) in the cloud's frame, widths (K,); context_transfer) starts
        the flow at ``start_t`` (required with ``start``) on the paths from the noise to those
        grasps, cyclically (the flow-matching path at that time, docs/how_it_works.md), so the
        grasps end up near them. ``sampler``: ``sample``'s. Raises ValueError for
        ``num_grasps < 1`` or a ``start`` without ``start_t``."""
        if num_grasps < 1:
            raise ValueError(f"num_grasps must be >= 1, got {num_grasps}")
        if start is not None and start_t is None:
            raise ValueError("start grasps need start_t, the flow time the flow starts at")
        cloud = encoded or self.encode_cloud(points, seed)
        x0 = noise or sample_prior(
            num_grasps, torch.Generator().manual_seed(seed), self.config.noise_std
        )
        steps = steps or self.config.flow_steps
        t0 = 0.0
        if start is not None and len(start[1]):
            t0 = float(np.clip(start_t, 0.0, 1.0))
            # the remaining ones, at least the last jump
            steps = max(1, round((1.0 - t0) * steps))
            x0 = interpolate(
                x0,
                self._start_state(start, cloud.centroid, num_grasps, x0),
                torch.full((num_grasps,), t0),
            )
        x1 = self.sample(cloud.scene, x0, steps, context, t0, sampler)
        return self.to_poses(x1, cloud.centroid)

    def _start_state(
        self,
        start: tuple[np.ndarray, np.ndarray],
        centroid: np.ndarray,
        num_grasps: int,
        x0: FlowState,
    ) -> FlowState:
        """Grasps (cloud frame) as flow targets in network units, repeated to ``num_grasps``, each
        rotation as the jaw-symmetric twin nearer its noise sample (as in training)."""
        poses, widths = start
        idx = np.arange(num_grasps) % len(widths)
        x = self._state(poses[idx], widths[idx], centroid)
        return FlowState(nearest_symmetric(x0.R, x.R), x.p, x.w)

    def to_poses(self, x: FlowState, centroid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        R = x.R.double().numpy()
        p = x.p.double().numpy() * self.config.pos_scale + centroid
        return make_pose(R, p), x.w.double().numpy()

    # -- checkpoints ------------------------------------------------------------------
    def save(self, path: str | Path, meta: dict | None = None) -> None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        blob = {
            "format": FORMAT_VERSION,
            "kind": "icgrasp_policy",
            "config": dataclasses.asdict(self.config),
            "state_dict": self.state_dict(),
            "meta": meta or {},
        }
        tmp = path.with_suffix(path.suffix + ".tmp")
        torch.save(blob, tmp)
        tmp.replace(path)

    @classmethod
    def load(cls, path: str | Path) -> "GraspPolicy":
        """Load a checkpoint by path or shipped name (``incontext``, ``base``, ``table``);
        ValueError if it is not one."""
        path = resolve_checkpoint(path)
        try:
            blob = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as err:  # torch raises many types for truncated or foreign files
            raise ValueError(
                f"{path}: not a readable checkpoint ({err.__class__.__name__}: {err})"
            ) from err
        if not isinstance(blob, dict) or blob.get("kind") != "icgrasp_policy":
            raise ValueError(f"{path}: not an icgrasp policy checkpoint")
        if blob.get("format") != FORMAT_VERSION:
            raise ValueError(
                f"{path}: checkpoint format {blob.get('format')}, "
                f"this version reads {FORMAT_VERSION}"
            )
        policy = cls(PolicyConfig.from_dict(blob["config"]))
        try:
            policy.load_state_dict(blob["state_dict"])
        except RuntimeError as err:
            raise ValueError(f"{path}: weights do not match the config ({err})") from err
        policy.meta = blob.get("meta", {})
        return policy.eval()


def resolve_checkpoint(name: str | Path) -> Path:
    """A shipped checkpoint name (``incontext``, ``base``, ``fast``, ``table``) or a path."""
    p = Path(name)
    if p.suffix == "" and (CHECKPOINT_DIR / f"{name}.pt").exists():
        return CHECKPOINT_DIR / f"{name}.pt"
    if not p.exists():
        raise ValueError(f"checkpoint {name}: no such file or shipped checkpoint")
    return p
