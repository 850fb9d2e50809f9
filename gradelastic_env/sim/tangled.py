"""Tangled states and their relaxation with one shared rotation
(:func:`gradelastic_env.sim.elastic.shared_rotation`).

A state set from outside, or the state in which the manipulator lets go of the
body, is tangled when an element's linear fit keeps less than
``TANGLED_VOLUME_FLOOR`` of its rest area (volume) or is inside out (2D with
self-contact: or a fan triangle is below its floor). It then relaxes with one
rotation shared by all elements, which cannot come to rest anywhere but at the rest
shape, and is untangled once no element is below the floor and every element's own
rotation is within ``TANGLED_ANGLE`` of the shared one: from there on each element
fits its own again. A body that its surroundings hold deformed (gravity on a floor,
a table's static friction) may never get there, so it is also untangled once it has
come to rest: kinetic energy below ``TANGLED_SETTLED`` times its elastic energy (a
free body relaxes with both falling together, far above that ratio); and before any
step in which the manipulator may touch it (the shared rotation is no model of
contact). ``SHARED_ROTATION_ITERATIONS`` bounds the shared rotation's warm-started
iteration (3D: one 3x3 matrix, so converging it fully costs next to nothing).

The flag itself lives in the self-contact status array (``status[3]``), so the
fused kernels read it without another argument.
"""

from __future__ import annotations

import math

import numpy as np

from .elastic import min_volume_ratio, rotation_gap
from .self_contact import body_is_sound

__all__ = [
    "TANGLED_VOLUME_FLOOR",
    "TANGLED_ANGLE",
    "TANGLED_SETTLED",
    "SHARED_ROTATION_ITERATIONS",
    "is_tangled",
    "may_untangle",
    "manipulator_within_reach",
]

TANGLED_VOLUME_FLOOR = 0.1
TANGLED_ANGLE = math.radians(10.0)
TANGLED_SETTLED = 1e-8
SHARED_ROTATION_ITERATIONS = 200


def is_tangled(x, offsets, verts, q, self_contact: bool, pair_offsets, pair_entries) -> bool:
    """Whether ``x`` is a tangled state: an element inside out or collapsed below
    ``TANGLED_VOLUME_FLOOR``, or (2D with self-contact) a fan triangle below its floor."""
    if min_volume_ratio(x, offsets, verts, q) < TANGLED_VOLUME_FLOOR:
        return True
    return bool(self_contact) and not body_is_sound(x, offsets, verts, q, pair_offsets,
                                                    pair_entries)


def may_untangle(elastic: float, kinetic: float, x, offsets, verts, q, rot, tol: float,
                 self_contact: bool, pair_offsets, pair_entries) -> bool:
    """After a step of a tangled body: whether it has come to rest, or no element is
    below the floor and every element's own rotation agrees with the shared one."""
    return kinetic <= TANGLED_SETTLED * elastic or (
        rotation_gap(x, offsets, verts, q, rot, SHARED_ROTATION_ITERATIONS, tol) <= TANGLED_ANGLE
        and not is_tangled(x, offsets, verts, q, self_contact, pair_offsets, pair_entries))


def manipulator_within_reach(x: np.ndarray, center: np.ndarray, radius: float,
                             max_speed: float, T: float, voxel_size: float) -> bool:
    """Whether the manipulator can touch the body within the next ``T`` seconds (its
    reach, radius + max_speed T + a voxel, meets the body's bounding box)."""
    lo = x.min(axis=0)
    hi = x.max(axis=0)
    gap = np.clip(center, lo, hi) - center
    reach = float(radius) + max_speed * T + voxel_size
    return float(gap @ gap) <= reach * reach
