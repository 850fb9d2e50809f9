"""Tangled states and their relaxation with one shared rotation per body
(:func:`shared_rotations`).

Everything here is per connected body (``Mesh.element_body``): a state set from
outside, or the state in which the manipulator lets go of a body, tangles the
bodies that are, and the others are untouched (so does a body the manipulator let
go of that swings on into a tangled state and stays held in it: ``World.tangled``).
A body is tangled when an element's
linear fit keeps less than ``TANGLED_VOLUME_FLOOR`` of its rest area (volume) or is
inside out (with self-contact: or a fan or opposite-side triangle, in 3D a fan or
opposite-face tetrahedron, is below its floor). It then relaxes with one
rotation shared by all elements, which cannot come to rest anywhere but at the rest
shape, and is untangled once no element is below the floor, every element's own
rotation is within ``TANGLED_ANGLE`` of the shared one and (with damping) the body
is calm (:func:`calm_bodies`): from there on each element
fits its own again. A body that its surroundings hold deformed (gravity on a floor,
a table's static friction) may never get there, so it is also untangled once it has
come to rest: kinetic energy below ``TANGLED_SETTLED`` times its elastic energy (a
free body relaxes with both falling together, far above that ratio); and before any
step in which the manipulator may touch it (the shared rotation is no model of
contact). ``SHARED_ROTATION_ITERATIONS`` bounds the shared rotation's warm-started
iteration (3D: one 3x3 matrix, so converging it fully costs next to nothing).

The per-body flags live in the world's ``body_tangled (B,)`` array, and whether any
body is tangled in the self-contact status array (``status[3]``), so the fused
kernels read both without another argument.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import elastic as _elastic_module
from . import self_contact as _self_contact_module
from . import self_contact_3d as _self_contact_3d_module
from .elastic import _covariance_det, _fit, extract_rotation_3d, rotation_2d
from .numba_cache import tie_cache_to_callees
from .self_contact import _element_floors_met
from .self_contact_3d import element_floors_met_3d

__all__ = [
    "TANGLED_VOLUME_FLOOR",
    "TANGLED_ANGLE",
    "TANGLED_SETTLED",
    "TANGLED_CALM",
    "SHARED_ROTATION_ITERATIONS",
    "body_volume_ratios",
    "body_rotation_gaps",
    "tangled_bodies",
    "untangled_bodies",
    "rigid_kinetic_energies",
    "calm_bodies",
    "quiet_bodies",
    "shared_rotations",
    "manipulator_within_reach",
]

TANGLED_VOLUME_FLOOR = 0.1
TANGLED_ANGLE = math.radians(10.0)
TANGLED_SETTLED = 1e-8
TANGLED_CALM = 1e-3
SHARED_ROTATION_ITERATIONS = 200


@njit(cache=True)
def body_volume_ratios(x, offsets, verts, q, element_body, ratios):
    """``ratios[b]``: the smallest ``det A_e / det Σ_j q_j q_jᵀ`` over body ``b``'s
    elements, the area (volume) ratio of each element's linear fit (negative for an
    element inside out; NaN propagates)."""
    ratios[:] = np.inf
    for e in range(offsets.shape[0] - 1):
        b = element_body[e]
        o0 = offsets[e]
        o1 = offsets[e + 1]
        a00, a01, a02, a10, a11, a12, a20, a21, a22 = _fit(x, verts, o0, o1, q)
        if x.shape[1] == 2:
            det = a00 * a11 - a01 * a10
        else:
            det = (a00 * (a11 * a22 - a12 * a21) - a01 * (a10 * a22 - a12 * a20)
                   + a02 * (a10 * a21 - a11 * a20))
        rd = _covariance_det(o0, o1, q)
        if rd > 0.0 and not det / rd >= ratios[b]:
            ratios[b] = det / rd


@njit(cache=True)
def tangled_bodies(x, offsets, verts, q, element_body, check_fans, pair_offsets, pair_entries,
                   out):
    """``out[b] = 1`` for every body ``b`` in a tangled state: an element inside out or
    collapsed below ``TANGLED_VOLUME_FLOOR`` of its rest area (volume), or, with
    ``check_fans`` (self-contact on), a fan or opposite-side triangle (3D: fan or
    opposite-face tetrahedron) below its floor; ``pair_offsets, pair_entries`` are the
    self-contact's (2D: :func:`~gradelastic_env.sim.self_contact.opposite_entries`, 3D:
    :func:`~gradelastic_env.sim.self_contact_3d.tetrahedra`). 0 for the others. Returns
    the number of tangled bodies."""
    ratios = np.empty(out.shape[0])
    body_volume_ratios(x, offsets, verts, q, element_body, ratios)
    for b in range(out.shape[0]):
        out[b] = 0 if ratios[b] >= TANGLED_VOLUME_FLOOR else 1
    if check_fans:
        two = x.shape[1] == 2
        for e in range(offsets.shape[0] - 1):
            b = element_body[e]
            if out[b]:
                continue
            if two:
                met = _element_floors_met(x, verts, q, offsets[e], offsets[e + 1], pair_offsets,
                                          pair_entries, e)
            else:
                met = element_floors_met_3d(x, verts, q, offsets[e], offsets[e + 1],
                                            pair_offsets, pair_entries, e)
            if not met:
                out[b] = 1
    count = 0
    for b in range(out.shape[0]):
        count += out[b]
    return count


@njit(cache=True)
def body_rotation_gaps(x, offsets, verts, q, rot, element_body, max_iter, tol, gaps):
    """``gaps[b]``: the largest angle [rad] between an element's own fitted rotation
    (3D: iterated from ``rot[e]``) and its stored ``rot[e]`` over body ``b``'s elements;
    ``π`` for a 2D element whose rotation is undefined. ``rot`` is only read."""
    gaps[:] = 0.0
    for e in range(offsets.shape[0] - 1):
        b = element_body[e]
        a00, a01, a02, a10, a11, a12, a20, a21, a22 = _fit(x, verts, offsets[e],
                                                           offsets[e + 1], q)
        if x.shape[1] == 2:
            s = a10 - a01
            c = a00 + a11
            if s == 0.0 and c == 0.0:
                gap = math.pi
            else:
                gap = abs((math.atan2(s, c) - rot[e, 0] + math.pi) % (2.0 * math.pi) - math.pi)
        else:
            qw, qx, qy, qz = extract_rotation_3d(a00, a01, a02, a10, a11, a12, a20, a21,
                                                 a22, rot[e, 0], rot[e, 1], rot[e, 2],
                                                 rot[e, 3], max_iter, tol)
            dot = abs(qw * rot[e, 0] + qx * rot[e, 1] + qy * rot[e, 2] + qz * rot[e, 3])
            gap = 2.0 * math.acos(min(1.0, dot))
        if gap > gaps[b]:
            gaps[b] = gap


@njit(cache=True)
def shared_rotations(x, offsets, verts, q, k, rot, element_body, body_tangled, body_first,
                     max_iter, tol, own_iter, acc):
    """For every tangled body ``b``: the one rotation minimising ``Σ_e k_e/2 Σ_j |p_j -
    R q_j|²`` over its elements (the rotation of ``Σ_e k_e A_e``), written into its
    elements' rows of ``rot``; warm-started from ``rot[body_first[b]]`` in 3D (at most
    ``max_iter`` iterations down to ``tol``). The elements of a body then have zero
    net torque, so each body's angular momentum is kept. Every element of an
    untangled body gets its own best rotation (as the element pass would fit it:
    3D from its warm start, at most ``own_iter`` iterations), so that an element pass
    with the stored rotations leaves those bodies as they would be.
    ``acc (B, 9)`` is a workspace."""
    acc[:, :] = 0.0
    two = x.shape[1] == 2
    for e in range(offsets.shape[0] - 1):
        b = element_body[e]
        a = _fit(x, verts, offsets[e], offsets[e + 1], q)
        if not body_tangled[b]:  # its own rotation
            if two:
                scale = abs(a[0]) + abs(a[1]) + abs(a[3]) + abs(a[4])
                rot[e, 0] = rotation_2d(a[0], a[1], a[3], a[4], rot[e, 0], scale)
            else:
                rot[e, 0], rot[e, 1], rot[e, 2], rot[e, 3] = extract_rotation_3d(
                    a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8], rot[e, 0], rot[e, 1],
                    rot[e, 2], rot[e, 3], own_iter, tol)
            continue
        ke = k[e]
        for i in range(9):
            acc[b, i] += ke * a[i]
    for b in range(body_tangled.shape[0]):
        if not body_tangled[b]:
            continue
        f = body_first[b]
        if x.shape[1] == 2:
            scale = abs(acc[b, 0]) + abs(acc[b, 1]) + abs(acc[b, 3]) + abs(acc[b, 4])
            acc[b, 0] = rotation_2d(acc[b, 0], acc[b, 1], acc[b, 3], acc[b, 4], rot[f, 0], scale)
        else:
            qw, qx, qy, qz = extract_rotation_3d(acc[b, 0], acc[b, 1], acc[b, 2], acc[b, 3],
                                                 acc[b, 4], acc[b, 5], acc[b, 6], acc[b, 7],
                                                 acc[b, 8], rot[f, 0], rot[f, 1], rot[f, 2],
                                                 rot[f, 3], max_iter, tol)
            acc[b, 0] = qw
            acc[b, 1] = qx
            acc[b, 2] = qy
            acc[b, 3] = qz
    for e in range(offsets.shape[0] - 1):
        b = element_body[e]
        if body_tangled[b]:
            for i in range(rot.shape[1]):
                rot[e, i] = acc[b, i]


def rigid_kinetic_energies(x: np.ndarray, v: np.ndarray, mass: np.ndarray,
                           vertex_body: np.ndarray, n_bodies: int) -> np.ndarray:
    """Per body, the kinetic energy of its rigid motion: ``|P|²/2M + ½ Lᵀ I⁻¹ L`` of
    its momentum ``P`` and its angular momentum ``L`` about its centre of mass
    (2D: ``L²/2I``), the part of ``½ Σ m |v|²`` that no deformation carries."""
    d = x.shape[1]
    out = np.zeros(n_bodies)
    for b in range(n_bodies):
        sel = vertex_body == b
        m = mass[sel]
        total = m.sum()
        if not total > 0.0:
            continue
        c = m @ x[sel] / total
        p = m @ v[sel]
        r = x[sel] - c
        u = v[sel] - p / total
        out[b] = 0.5 * (p @ p) / total
        if d == 2:
            inertia = float(m @ np.einsum("ij,ij->i", r, r))
            spin = float(m @ (r[:, 0] * u[:, 1] - r[:, 1] * u[:, 0]))
            if inertia > 0.0:
                out[b] += 0.5 * spin * spin / inertia
        else:
            inertia = (np.eye(3) * float(m @ np.einsum("ij,ij->i", r, r))
                       - (r * m[:, None]).T @ r)
            spin = m @ np.cross(r, u)
            if np.linalg.det(inertia) > 0.0:
                out[b] += 0.5 * spin @ np.linalg.solve(inertia, spin)
    return out


def untangled_bodies(elastic: np.ndarray, kinetic: np.ndarray, internal: np.ndarray,
                     collapse: np.ndarray, x, offsets, verts, q, rot, element_body,
                     body_tangled, tol: float, check_fans: bool, pair_offsets,
                     pair_entries) -> np.ndarray:
    """After a step: the tangled bodies (a mask) that may relax on their own from
    now on: come to rest (their kinetic energy ``kinetic[b]`` below
    ``TANGLED_SETTLED`` times their elastic ``elastic[b]``), or calm (their elastic
    energy and the kinetic energy of their deformation, ``internal[b]``: the kinetic
    less its rigid part, below ``TANGLED_CALM`` of their collapse energy
    ``collapse[b]``) with no element below the floor and every element's own rotation
    within ``TANGLED_ANGLE`` of the shared one. (Without calm, a body let go of
    while it still swings fast swings on, with its own rotations, into the fold it
    came from.)"""
    gaps = np.zeros(len(body_tangled))
    body_rotation_gaps(x, offsets, verts, q, rot, element_body, SHARED_ROTATION_ITERATIONS,
                        tol, gaps)
    still = np.zeros(len(body_tangled), dtype=np.int64)
    tangled_bodies(x, offsets, verts, q, element_body, check_fans, pair_offsets, pair_entries,
                   still)
    settled = kinetic <= TANGLED_SETTLED * elastic
    aligned = (gaps <= TANGLED_ANGLE) & (still == 0) & calm_bodies(elastic, internal, collapse)
    return (body_tangled != 0) & (settled | aligned)


def calm_bodies(elastic: np.ndarray, internal: np.ndarray, collapse: np.ndarray) -> np.ndarray:
    """The bodies whose elastic energy and kinetic energy of deformation are below
    ``TANGLED_CALM`` of their collapse energy (a mask)."""
    return elastic + internal <= TANGLED_CALM * collapse


def quiet_bodies(elastic: np.ndarray, kinetic: np.ndarray, internal: np.ndarray,
                 collapse: np.ndarray) -> np.ndarray:
    """The bodies that are calm (:func:`calm_bodies`) or at rest (kinetic energy
    below ``TANGLED_SETTLED`` of the elastic): nothing is left to swing them into a
    fold (a mask)."""
    return calm_bodies(elastic, internal, collapse) | (kinetic <= TANGLED_SETTLED * elastic)


def manipulator_within_reach(x: np.ndarray, center: np.ndarray, radius: float,
                             max_speed: float, T: float, voxel_size: float) -> bool:
    """Whether the manipulator can touch the body within the next ``T`` seconds (its
    reach, radius + max_speed T + a voxel, meets the body's bounding box)."""
    lo = x.min(axis=0)
    hi = x.max(axis=0)
    gap = np.clip(center, lo, hi) - center
    reach = float(radius) + max_speed * T + voxel_size
    return float(gap @ gap) <= reach * reach


for _kernel in (body_volume_ratios, tangled_bodies, body_rotation_gaps, shared_rotations):
    tie_cache_to_callees(_kernel, _elastic_module, _self_contact_module,
                         _self_contact_3d_module)
