"""The object catalogue: names, sources, surfaces and broken-mesh rejection."""

import numpy as np
import pytest
import trimesh

from icgrasp_ros.sim import objects
from icgrasp_ros.sim.objects import BrokenMeshError, load_object, resolve_objects


def test_catalogue_selection_and_split():
    ids, ood = resolve_objects("id"), resolve_objects("ood")
    assert len([n for n in ids if n.startswith("proc/")]) >= 100
    assert "rand/0000" in ids and "rand/0799" in ids and "rand/0800" not in ids
    assert ood[0] == "rand/0800" and ood[-1] == "rand/0899" and len(ood) == 100
    assert resolve_objects("rand/0003-0005,proc/mug_001") == [
        "rand/0003",
        "rand/0004",
        "rand/0005",
        "proc/mug_001",
    ]


def test_random_urdf_loads_as_convex_parts():
    obj = load_object("rand/0000")
    assert len(obj.parts) > 1 and obj.mass == objects.RANDOM_URDF_MASS
    assert 0.02 < obj.extents.max() < 0.2
    np.testing.assert_allclose(
        0.5 * (np.vstack(obj.parts).min(0) + np.vstack(obj.parts).max(0)), 0, atol=1e-9
    )


def test_broken_random_urdf_is_rejected_by_name():
    with pytest.raises(BrokenMeshError, match="rand/0168"):
        load_object("rand/0168")


def test_procedural_object_with_regions():
    obj = load_object("proc/mug_003")
    assert {"handle", "body"} <= set(obj.regions)
    assert objects.MASS_RANGE[0] <= obj.mass <= objects.MASS_RANGE[1]


@pytest.mark.parametrize(
    "parts, match",
    [
        ([np.full((8, 3), np.nan)], "non-finite"),
        ([np.zeros((8, 3))], "degenerate|zero volume"),
        ([np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.0]])], "degenerate|zero volume"),
        ([], "no mesh parts"),
        ([np.random.default_rng(0).random((20, 3)) * 2.0], "larger than"),
    ],
)
def test_validate_rejects_broken_meshes(parts, match):
    with pytest.raises(BrokenMeshError, match=f"bad/thing.*({match})"):
        objects.validate("bad/thing", parts)


def test_user_mesh_path(tmp_path):
    path = tmp_path / "two_boxes.stl"
    a = trimesh.creation.box((0.03, 0.03, 0.1))
    b = trimesh.creation.box((0.1, 0.03, 0.03))
    b.apply_translation((0.2, 0, 0))  # apart: two connected components
    trimesh.util.concatenate([a, b]).export(path)
    obj = load_object(str(path))
    assert obj.name == str(path) and len(obj.parts) == 2
    assert 0.03 < obj.mass < 0.5


def test_user_mesh_broken_file(tmp_path):
    path = tmp_path / "broken.obj"
    path.write_text("v nan 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 3 4\n")
    with pytest.raises(BrokenMeshError, match="broken.obj"):
        load_object(str(path))
    with pytest.raises(BrokenMeshError, match="not found"):
        load_object(str(tmp_path / "missing.stl"))


def test_surface_samples_are_on_the_outer_surface():
    obj = load_object("proc/l_shape_000")
    pts, nrm = obj.sample_surface(2000, np.random.default_rng(0))
    assert len(pts) == 2000
    np.testing.assert_allclose(np.linalg.norm(nrm, axis=1), 1, atol=1e-9)
    # nothing strictly inside the union, and a step outwards along the normal leaves it
    assert not obj.inside(pts, tol=1e-5).any()
    assert not obj.inside(pts + 1e-3 * nrm, tol=0).any()
    assert obj.inside(pts - 1e-3 * nrm, tol=0).mean() > 0.95
