"""The object catalogue: procedural shapes, pybullet's random_urdfs, user meshes.

Every object is a union of convex parts in its own frame (metres), because MuJoCo collides
against each geom's convex hull. Names are stable: ``proc/mug_017``, ``rand/0421`` or a path.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError

from icgrasp_ros.sim import procedural

RANDOM_URDF_SCALE = 0.015  # the scale their URDFs apply to the .obj files
RANDOM_URDF_MASS = 0.1  # kg, as in their URDFs
ID_RANGE = range(0, 800)  # random_urdfs used for training and in-distribution tests
OOD_RANGE = range(800, 900)  # unseen objects, evaluation only
PROC_PER_FAMILY = 10  # default procedural objects per family in the catalogue
DENSITY = 400.0  # kg/m³ for meshes without a mass of their own
MASS_RANGE = (0.03, 0.5)  # kg
MAX_EXTENT = 0.5  # m; anything larger is not a tabletop object for this gripper
MIN_PART_VOLUME = 1e-9  # m³


class BrokenMeshError(ValueError):
    """An object whose mesh cannot be simulated; the message names the object."""


@dataclass
class GraspObject:
    """A named object: convex parts (object frame, metres) and a mass (kg)."""

    name: str
    parts: list[np.ndarray]  # vertices of each convex part, (V_i, 3)
    mass: float
    regions: dict[str, list[int]] = field(default_factory=dict)  # named part groups

    @cached_property
    def hulls(self) -> list[ConvexHull]:
        return [ConvexHull(p) for p in self.parts]

    @cached_property
    def planes(self) -> list[np.ndarray]:
        """Per part, its hull's half-spaces (F, 4): n·x + d <= 0 inside, n outward unit."""
        return [h.equations for h in self.hulls]

    @cached_property
    def volume(self) -> float:
        return float(sum(h.volume for h in self.hulls))

    @cached_property
    def extents(self) -> np.ndarray:
        v = np.vstack(self.parts)
        return v.max(0) - v.min(0)

    def inside(self, points: np.ndarray, exclude_part: int = -1, tol: float = 1e-6) -> np.ndarray:
        """Mask of points strictly inside any part other than ``exclude_part``."""
        hit = np.zeros(len(points), dtype=bool)
        for i, eq in enumerate(self.planes):
            if i != exclude_part:
                hit |= np.all(points @ eq[:, :3].T + eq[:, 3] < -tol, axis=1)
        return hit

    def sample_surface(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Area-uniform points and outward normals on the union's outer surface.

        Faces of one part that lie inside another part are not surface: oversample, then drop
        points inside other parts."""
        areas = np.array([h.area for h in self.hulls])
        pts, nrm = [], []
        for i, (hull, count) in enumerate(
            zip(self.hulls, rng.multinomial(2 * n, areas / areas.sum()))
        ):
            p, f = _sample_hull(hull, count, rng)
            keep = ~self.inside(p, exclude_part=i)
            pts.append(p[keep])
            nrm.append(hull.equations[f[keep], :3])
        pts, nrm = np.vstack(pts), np.vstack(nrm)
        idx = rng.permutation(len(pts))[:n]
        return pts[idx], nrm[idx]


def _sample_hull(
    hull: ConvexHull, n: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Uniform points on a hull's triangles; returns points and their simplex indices."""
    tri = hull.points[hull.simplices]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    face = rng.choice(len(tri), size=n, p=area / area.sum())
    u, v = rng.random((2, n))
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    t = tri[face]
    return t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0]), face


def validate(name: str, parts: list[np.ndarray]) -> list[np.ndarray]:
    """Reject meshes that cannot be simulated, with a message naming the object."""
    if not parts:
        raise BrokenMeshError(f"{name}: no mesh parts")
    clean = []
    for i, verts in enumerate(parts):
        verts = np.asarray(verts, dtype=np.float64)
        if verts.ndim != 2 or verts.shape[1] != 3 or not np.all(np.isfinite(verts)):
            raise BrokenMeshError(f"{name}: part {i} has non-finite or malformed vertices")
        try:
            volume = ConvexHull(verts).volume
        except (QhullError, ValueError) as err:
            raise BrokenMeshError(
                f"{name}: part {i} is degenerate ({err.__class__.__name__})"
            ) from err
        if volume > MIN_PART_VOLUME:  # flat slivers add nothing but solver trouble
            clean.append(verts)
    if not clean:
        raise BrokenMeshError(f"{name}: zero volume")
    extent = np.ptp(np.vstack(clean), axis=0).max()
    if extent > MAX_EXTENT:
        raise BrokenMeshError(f"{name}: {extent:.2f} m across, larger than {MAX_EXTENT} m")
    return clean


def centered(parts: list[np.ndarray]) -> list[np.ndarray]:
    """Shift parts so the bounding-box centre is the object-frame origin."""
    v = np.vstack(parts)
    c = 0.5 * (v.min(0) + v.max(0))
    return [p - c for p in parts]


def mass_from_volume(volume: float) -> float:
    return float(np.clip(DENSITY * volume, *MASS_RANGE))


def read_obj_parts(path: Path) -> list[np.ndarray]:
    """Vertices of each ``o``/``g`` group of a Wavefront file (random_urdfs ship convex parts
    as groups). Faces are not needed: each part is used through its convex hull."""
    verts: list[list[float]] = []
    groups: list[set[int]] = [set()]
    for line in path.read_text(errors="replace").splitlines():
        tag, _, rest = line.partition(" ")
        if tag == "v":
            verts.append([float(x) for x in rest.split()[:3]])
        elif tag in ("o", "g") and groups[-1]:
            groups.append(set())
        elif tag == "f":
            for tok in rest.split():
                k = int(tok.split("/")[0])
                groups[-1].add(k - 1 if k > 0 else len(verts) + k)
    v = np.array(verts, dtype=np.float64).reshape(-1, 3)
    return [v[sorted(g)] for g in groups if len(g) >= 4 and max(g) < len(v)]


def random_urdfs_dir() -> Path:
    try:
        import pybullet_data
    except ImportError as err:
        raise BrokenMeshError(
            "rand/*: needs the 'data' extra (pip install .[data]) for pybullet_data"
        ) from err
    return Path(pybullet_data.getDataPath()) / "random_urdfs"


def _load_random_urdf(name: str, index: int) -> GraspObject:
    path = random_urdfs_dir() / f"{index:03d}" / f"{index:03d}.obj"
    if not path.exists():
        raise BrokenMeshError(f"{name}: {path} not found")
    try:
        raw = read_obj_parts(path)
    except ValueError as err:
        raise BrokenMeshError(f"{name}: unreadable .obj ({err})") from err
    parts = validate(name, [p * RANDOM_URDF_SCALE for p in raw])
    return GraspObject(name, centered(parts), RANDOM_URDF_MASS)


def _load_mesh_file(path: str) -> GraspObject:
    """A user mesh: .obj groups as convex parts, otherwise connected components, each taken
    as its convex hull (a concave single-piece mesh is approximated by its hull)."""
    p = Path(path)
    if not p.exists():
        raise BrokenMeshError(f"{path}: file not found")
    parts = read_obj_parts(p) if p.suffix.lower() == ".obj" else []
    if len(parts) < 2:
        try:
            mesh = trimesh.load(p, force="mesh", process=True)
        except Exception as err:  # trimesh raises many types for bad files
            raise BrokenMeshError(f"{path}: unreadable mesh ({err})") from err
        parts = [c.vertices for c in mesh.split(only_watertight=False)] or [mesh.vertices]
    parts = validate(path, parts)
    obj = GraspObject(path, centered(parts), 0.0)
    obj.mass = mass_from_volume(obj.volume)
    return obj


def load_object(name: str) -> GraspObject:
    """Load ``proc/<family>_<index>``, ``rand/<index>`` or a mesh path; BrokenMeshError if
    unusable."""
    if name.startswith("proc/"):
        family, index = procedural.parse_procedural_name(name)
        meshes = procedural.make_procedural(family, index)
        parts = validate(name, [m.vertices for m in meshes])
        obj = GraspObject(name, centered(parts), 0.0, procedural.named_region_parts(family))
        obj.mass = mass_from_volume(obj.volume)
        return obj
    match = re.fullmatch(r"rand/(\d{1,4})", name)
    if match:
        return _load_random_urdf(name, int(match.group(1)))
    if os.path.splitext(name)[1].lower() in (".obj", ".stl", ".ply", ".off"):
        return _load_mesh_file(name)
    raise BrokenMeshError(
        f"{name}: unknown object (use proc/<family>_<i>, rand/<i> or a mesh path)"
    )


def stretched(obj: GraspObject, scale: np.ndarray) -> GraspObject:
    """``obj`` with each object-frame axis scaled by ``scale`` (3,): convex parts stay convex, the
    named regions keep their parts, the mass scales with the volume (the same density). Named
    ``<name>*sx,sy,sz``."""
    scale = np.asarray(scale, dtype=np.float64)
    if scale.shape != (3,) or np.any(scale <= 0):
        raise ValueError(f"stretch needs three positive factors, got {scale}")
    name = f"{obj.name}*" + ",".join(f"{v:.3f}" for v in scale)
    return GraspObject(
        name, [p * scale for p in obj.parts], obj.mass * float(np.prod(scale)), dict(obj.regions)
    )


def random_urdf_name(index: int) -> str:
    return f"rand/{index:04d}"


def resolve_objects(spec: str) -> list[str]:
    """Object names from a comma-separated selection.

    Tokens: ``id`` (procedural + random_urdfs 0000–0799), ``ood`` (0800–0899), ``proc`` (the
    training families), ``household`` (the household families, in no training set), ``rand``,
    ``rand/A-B`` (inclusive range), ``proc:N`` (N per family), ``proc:A-B`` (indices A to B of
    each training family), or names and paths."""
    names: list[str] = []
    for tok in filter(None, (t.strip() for t in spec.split(","))):
        names.extend(_resolve_token(tok))
    return list(dict.fromkeys(names))


def _catalogue(families: tuple[str, ...]) -> list[str]:
    """The catalogue's PROC_PER_FAMILY objects of each of ``families``."""
    return [procedural.procedural_name(f, i) for f in families for i in range(PROC_PER_FAMILY)]


def _resolve_token(tok: str) -> list[str]:
    proc_all = _catalogue(procedural.FAMILIES)
    if tok == "id":
        return proc_all + [random_urdf_name(i) for i in ID_RANGE]
    if tok == "ood":
        return [random_urdf_name(i) for i in OOD_RANGE]
    if tok == "proc":
        return proc_all
    if tok == "household":
        return _catalogue(procedural.HOUSEHOLD_FAMILIES)
    if tok == "rand":
        return [random_urdf_name(i) for i in (*ID_RANGE, *OOD_RANGE)]
    if tok.startswith("proc:"):  # proc:N (indices 0..N-1) or proc:A-B (A..B) of every family
        lo, _, hi = tok.split(":", 1)[1].partition("-")
        indices = range(int(lo), int(hi) + 1) if hi else range(int(lo))
        return [procedural.procedural_name(f, i) for f in procedural.FAMILIES for i in indices]
    match = re.fullmatch(r"rand/(\d+)-(\d+)", tok)
    if match:
        return [random_urdf_name(i) for i in range(int(match.group(1)), int(match.group(2)) + 1)]
    return [tok]


def object_family(name: str) -> str:
    """Reporting group of an object: the procedural family, ``random_urdfs`` or ``mesh``."""
    if name.startswith("proc/"):
        return procedural.parse_procedural_name(name)[0]
    return "random_urdfs" if name.startswith("rand/") else "mesh"
