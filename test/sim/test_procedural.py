"""Tests for seeded procedural objects (icgrasp_ros.sim.procedural)."""

from functools import lru_cache

import numpy as np
import pytest

from icgrasp_ros.sim.objects import resolve_objects
from icgrasp_ros.sim.procedural import (
    ALL_FAMILIES,
    FAMILIES,
    HOUSEHOLD_FAMILIES,
    make_procedural,
    named_region_parts,
    parse_procedural_name,
    procedural_name,
)

INDICES = range(5)
CASES = [(family, index) for family in ALL_FAMILIES for index in INDICES]


@lru_cache(maxsize=None)
def _parts(family: str, index: int):
    return make_procedural(family, index)


def _extents(parts) -> np.ndarray:
    vertices = np.vstack([part.vertices for part in parts])
    return vertices.max(axis=0) - vertices.min(axis=0)


def test_family_list():
    assert len(FAMILIES) >= 12
    assert len(set(FAMILIES)) == len(FAMILIES)
    for family in (
        "box",
        "cylinder",
        "capsule",
        "cone",
        "torus",
        "mug",
        "bottle",
        "l_shape",
        "t_shape",
        "hammer",
        "cross",
    ):
        assert family in FAMILIES


@pytest.mark.parametrize("family,index", CASES)
def test_parts_are_valid_convex_meshes(family, index):
    parts = _parts(family, index)
    assert parts
    for part in parts:
        assert np.isfinite(part.vertices).all()
        assert part.is_watertight
        assert part.is_convex
        assert part.volume > 0


@pytest.mark.parametrize("family,index", CASES)
def test_size_centring_and_graspability(family, index):
    parts = _parts(family, index)
    extents = _extents(parts)
    assert np.all(extents >= 0.03) and np.all(extents <= 0.22), extents
    vertices = np.vstack([part.vertices for part in parts])
    np.testing.assert_allclose((vertices.max(axis=0) + vertices.min(axis=0)) / 2, 0.0, atol=1e-9)
    # Some part must fit between the 8 cm jaws along some object axis.
    assert min(part.extents.min() for part in parts) < 0.07


@pytest.mark.parametrize("family", ALL_FAMILIES)
def test_deterministic_and_index_dependent(family):
    again = make_procedural(family, 0)
    first = _parts(family, 0)
    assert len(again) == len(first)
    for a, b in zip(again, first):
        np.testing.assert_array_equal(a.vertices, b.vertices)
    assert len(_parts(family, 1)) == len(first)  # stable part order within a family
    assert not np.allclose(_extents(_parts(family, 1)), _extents(first))


@pytest.mark.parametrize("family", ALL_FAMILIES)
def test_name_round_trip(family):
    for index in (0, 17, 1234):
        name = procedural_name(family, index)
        assert name.startswith("proc/")
        assert parse_procedural_name(name) == (family, index)
    assert procedural_name(family, 17) == f"proc/{family}_017"


@pytest.mark.parametrize(
    "name",
    [
        "",
        "mug_001",
        "proc/mug",
        "proc/mug_",
        "proc/teapot_001",
        "proc/mug_01a",
        "other/mug_001",
        "proc/mug_0017",
    ],
)
def test_bad_names_rejected(name):
    with pytest.raises(ValueError):
        parse_procedural_name(name)


def test_unknown_family_and_bad_index_raise():
    with pytest.raises(ValueError, match="teapot"):
        make_procedural("teapot", 0)
    with pytest.raises(ValueError, match="teapot"):
        named_region_parts("teapot")
    with pytest.raises(ValueError):
        make_procedural("mug", -1)


def test_household_families_stay_out_of_the_training_sets():
    assert len(HOUSEHOLD_FAMILIES) >= 6 and not set(HOUSEHOLD_FAMILIES) & set(FAMILIES)
    household = resolve_objects("household")
    assert len(household) == 10 * len(HOUSEHOLD_FAMILIES)
    assert all(parse_procedural_name(n)[0] in HOUSEHOLD_FAMILIES for n in household)
    assert not set(household) & (set(resolve_objects("id")) | set(resolve_objects("proc")))


@pytest.mark.parametrize(
    "family,required",
    [
        ("mug", {"handle", "body"}),
        ("hammer", {"head", "handle"}),
        ("pan", {"body", "handle"}),
        ("spatula", {"handle", "blade"}),
        ("ladle", {"handle", "bowl"}),
        ("spray_bottle", {"body", "head"}),
        ("jar", {"body", "lid"}),
    ],
)
def test_region_maps(family, required):
    regions = named_region_parts(family)
    assert required <= set(regions)
    for index in INDICES:
        count = len(_parts(family, index))
        used = [i for indices in regions.values() for i in indices]
        assert used and all(0 <= i < count for i in used)
        assert len(used) == len(set(used))  # regions do not overlap


def test_mug_handle_sticks_out_of_body():
    parts = _parts("mug", 0)
    regions = named_region_parts("mug")
    body_max_x = max(parts[i].bounds[1, 0] for i in regions["body"])
    handle_max_x = max(parts[i].bounds[1, 0] for i in regions["handle"])
    assert handle_max_x > body_max_x + 0.01


def test_pan_handle_sticks_out_of_the_pan():
    parts = _parts("pan", 0)
    regions = named_region_parts("pan")
    rim = max(parts[i].bounds[1, 0] for i in regions["body"])
    assert parts[regions["handle"][0]].bounds[1, 0] > rim + 0.05


def test_families_without_regions_give_empty_map():
    assert named_region_parts("box") == {}
