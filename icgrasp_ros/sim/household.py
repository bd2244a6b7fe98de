"""Procedural families modelled on everyday kitchen and household items.

Each builder takes a seeded generator and returns convex parts (``sim.shapes``) in metres, as the
families of ``sim.procedural`` do; these families are kept out of the training sets (``id``,
``proc``) so that they test shapes the policy has not seen (selection token ``household``).
Part counts are fixed per family, so the named regions' part indices hold for every object.
"""

from __future__ import annotations

import numpy as np
import trimesh

from icgrasp_ros.sim.shapes import Parts, box_at, cover, frustum, ring, rod, z_rod

_PAN_WALL_SEGMENTS = 16


def _pan(rng: np.random.Generator) -> Parts:
    """Frying pan: bottom disc, low wall (ring of thin boxes), a round handle rising along +x."""
    radius, height = rng.uniform(0.05, 0.065), rng.uniform(0.025, 0.04)
    wall = rng.uniform(0.003, 0.005)
    length, thickness = rng.uniform(0.06, 0.085), rng.uniform(0.008, 0.011)
    angle = np.radians(rng.uniform(15.0, 25.0))
    walls = ring(
        radius - wall / 2,
        _PAN_WALL_SEGMENTS,
        lambda half: trimesh.creation.box(extents=(cover(radius, half), wall, height)),
        center=np.array([0.0, 0.0, height / 2]),
    )
    start = np.array([radius - wall, 0.0, height - thickness])
    handle = rod(thickness, start, start + length * np.array([np.cos(angle), 0.0, np.sin(angle)]))
    return [z_rod(radius - wall / 2, 0.0, wall), *walls, handle]


def _can(rng: np.random.Generator) -> Parts:
    """Food can: body cylinder with a slightly wider rim at each end."""
    radius, height = rng.uniform(0.026, 0.034), rng.uniform(0.06, 0.12)
    rim = radius + rng.uniform(0.001, 0.002)
    return [z_rod(radius, 0.0, height), z_rod(rim, 0.0, 0.004), z_rod(rim, height - 0.004, height)]


def _jar(rng: np.random.Generator) -> Parts:
    """Jar: body cylinder and a lid of about its width on top."""
    radius, height = rng.uniform(0.025, 0.035), rng.uniform(0.06, 0.11)
    lid_r, lid_h = radius * rng.uniform(0.8, 1.03), rng.uniform(0.012, 0.02)
    return [z_rod(radius, 0.0, height), z_rod(lid_r, height - 0.001, height + lid_h)]


def _tumbler(rng: np.random.Generator) -> Parts:
    """Drinking glass: a frustum wider at the top."""
    bottom, height = rng.uniform(0.02, 0.027), rng.uniform(0.08, 0.12)
    return [frustum(bottom, bottom + rng.uniform(0.004, 0.007), 0.0, height)]


def _spatula(rng: np.random.Generator) -> Parts:
    """Turner: a thin flat blade and a round handle rising from its -x edge at 25-35°."""
    blade = np.array(
        [rng.uniform(0.06, 0.085), rng.uniform(0.05, 0.07), rng.uniform(0.003, 0.005)]
    )
    length, radius = rng.uniform(0.1, 0.13), rng.uniform(0.009, 0.013)
    angle = np.radians(rng.uniform(25.0, 35.0))
    start = np.array([-blade[0] / 2 + radius, 0.0, 0.0])
    end = start + length * np.array([-np.cos(angle), 0.0, np.sin(angle)])
    return [rod(radius, start, end), box_at(blade, np.zeros(3))]


def _ladle(rng: np.random.Generator) -> Parts:
    """Ladle: a solid ellipsoidal bowl and a round handle rising from its +x rim."""
    radii = np.array([*rng.uniform(0.03, 0.04, size=2), rng.uniform(0.015, 0.02)])
    length, radius = rng.uniform(0.11, 0.14), rng.uniform(0.005, 0.008)
    angle = np.radians(rng.uniform(35.0, 50.0))
    bowl = trimesh.creation.icosphere(subdivisions=2).apply_transform(np.diag([*radii, 1.0]))
    start = np.array([0.8 * radii[0], 0.0, 0.0])
    end = start + length * np.array([np.cos(angle), 0.0, np.sin(angle)])
    return [rod(radius, start, end), bowl]


def _spray_bottle(rng: np.random.Generator) -> Parts:
    """Spray bottle: box body, neck, a trigger head reaching out along +x and its trigger."""
    body = np.array([rng.uniform(0.05, 0.07), rng.uniform(0.03, 0.045), rng.uniform(0.1, 0.13)])
    neck_r, neck_h = rng.uniform(0.01, 0.014), rng.uniform(0.015, 0.025)
    head = np.array(
        [rng.uniform(0.05, 0.065), rng.uniform(0.022, 0.03), rng.uniform(0.025, 0.035)]
    )
    top = body[2] + neck_h
    trigger = np.array([0.01, 0.012, rng.uniform(0.025, 0.035)])
    return [
        box_at(body, np.array([0.0, 0.0, body[2] / 2])),
        z_rod(neck_r, body[2] - 0.002, top + 0.002),
        box_at(head, np.array([head[0] / 2 - neck_r, 0.0, top + head[2] / 2])),
        box_at(trigger, np.array([head[0] - neck_r - 0.015, 0.0, top - trigger[2] / 2 + 0.002])),
    ]


BUILDERS = {
    "pan": _pan,
    "can": _can,
    "jar": _jar,
    "tumbler": _tumbler,
    "spatula": _spatula,
    "ladle": _ladle,
    "spray_bottle": _spray_bottle,
}

REGIONS: dict[str, dict[str, list[int]]] = {
    "pan": {
        "body": list(range(_PAN_WALL_SEGMENTS + 1)),
        "handle": [_PAN_WALL_SEGMENTS + 1],
    },
    "jar": {"body": [0], "lid": [1]},
    "spatula": {"handle": [0], "blade": [1]},
    "ladle": {"handle": [0], "bowl": [1]},
    "spray_bottle": {"body": [0, 1], "head": [2, 3]},
}
