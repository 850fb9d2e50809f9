"""The yardstick of ``gradelastic bench perf``: a naive fixed-grid numba kernel.

The elastic-element step (DESIGN.md §2, §3) for a full box of single-voxel elements
(2D: 4-vertex squares, 3D: 8-vertex cubes), written the way one would write it in
numba for that one case: the vertex indices come from the grid coordinates (no
incidence lists), the rest offsets are the cube's corners ``±h/2``, each element's
forces are scattered into a per-vertex force array, and a second loop integrates.
Per sub-step, the physics is the project's kernel with damping 0 and no gravity or
contact: centre ``c``, ``A = Σ p qᵀ``, the rotation (2D: ``(cos θ, sin θ)`` straight
from ``A`` as in :func:`gradelastic_env.sim.elastic.element_range_2d`, the previous
one where ``A`` leaves it undefined; 3D: the same warm-started
:func:`~gradelastic_env.sim.elastic.extract_rotation_3d_converged` with the same
iteration cap and tolerance), goals ``g = c + R q``, ``f = k (g - x)``, symplectic
Euler ``v += dt f / m; x += dt v``. A test checks that it follows the
:class:`~gradelastic_env.sim.world.World` on the same box to round-off.

Layout: ``n = (n_0, …, n_{d-1})`` voxels a side; vertex ``(i_0, …, i_{d-1})`` of the
``(n_0 + 1) × …`` lattice has index ``Σ i_a Π_{b>a} (n_b + 1)`` (C order, the order of
:func:`gradelastic_env.sim.mesh.build_mesh`'s full-resolution box), element
``(e_0, …)`` likewise on the ``n`` grid; ``x, v, force (V, d)``, ``inv_mass (V,)``,
``rot (E, 2)`` (2D: ``cos θ, sin θ``) or ``(E, 4)`` (3D: the unit quaternion).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..sim import elastic as _elastic_module
from ..sim.elastic import extract_rotation_3d_converged
from ..sim.numba_cache import tie_cache_to_callees

__all__ = ["naive_steps_2d", "naive_steps_3d", "NaiveBox"]

_CONTRACT = {"contract"}
_ANGLE_EPS = 1e-12  # as sim/elastic.py: below it, keep the previous rotation


@njit(cache=True, fastmath=_CONTRACT)
def _integrate(dt, inv_mass, x, v, force):
    """Symplectic Euler: ``v += dt f / m``, then ``x += dt v``."""
    for i in range(x.shape[0]):
        im = inv_mass[i]
        for a in range(x.shape[1]):
            v[i, a] += dt * force[i, a] * im
            x[i, a] += dt * v[i, a]


@njit(cache=True, fastmath=_CONTRACT)
def naive_steps_2d(n_sub, dt, n0, n1, h, k, inv_mass, x, v, rot, force):
    """``n_sub`` sub-steps of the 2D box of ``n0 × n1`` voxels of size ``h`` with the
    element stiffness ``k`` (see the module docstring for the layout)."""
    s1 = n1 + 1
    hh = 0.5 * h
    # corners counter-clockwise: (0, 0), (1, 0), (1, 1), (0, 1)
    qx = (-hh, hh, hh, -hh)
    qy = (-hh, -hh, hh, hh)
    scale_q = 4.0 * 2.0 * hh * hh
    for _ in range(n_sub):
        force[:] = 0.0
        for e0 in range(n0):
            for e1 in range(n1):
                e = e0 * n1 + e1
                base = e0 * s1 + e1
                idx = (base, base + s1, base + s1 + 1, base + 1)
                cx = 0.0
                cy = 0.0
                for a in range(4):
                    cx += x[idx[a], 0]
                    cy += x[idx[a], 1]
                cx *= 0.25
                cy *= 0.25
                a00 = a01 = a10 = a11 = 0.0
                scale = scale_q
                for a in range(4):
                    px = x[idx[a], 0] - cx
                    py = x[idx[a], 1] - cy
                    a00 += px * qx[a]
                    a01 += px * qy[a]
                    a10 += py * qx[a]
                    a11 += py * qy[a]
                    scale += px * px + py * py
                s_ = a10 - a01
                c_ = a00 + a11
                r_ = math.sqrt(s_ * s_ + c_ * c_)
                if r_ > _ANGLE_EPS * scale:
                    rot[e, 0] = c_ / r_
                    rot[e, 1] = s_ / r_
                cs = rot[e, 0]
                sn = rot[e, 1]
                for a in range(4):
                    i = idx[a]
                    gx = cx + cs * qx[a] - sn * qy[a]
                    gy = cy + sn * qx[a] + cs * qy[a]
                    force[i, 0] += k * (gx - x[i, 0])
                    force[i, 1] += k * (gy - x[i, 1])
        _integrate(dt, inv_mass, x, v, force)


@njit(cache=True, fastmath=_CONTRACT)
def naive_steps_3d(n_sub, dt, n0, n1, n2, h, k, inv_mass, x, v, rot, force, max_iter, tol):
    """``n_sub`` sub-steps of the 3D box of ``n0 × n1 × n2`` voxels of size ``h`` with
    the element stiffness ``k``; rotations as the project's, ``max_iter``, ``tol``."""
    s2 = n2 + 1
    s1 = (n1 + 1) * s2
    hh = 0.5 * h
    # corner slot c: offset bit 2 along axis 0, bit 1 along axis 1, bit 0 along axis 2
    qx = (-hh, -hh, -hh, -hh, hh, hh, hh, hh)
    qy = (-hh, -hh, hh, hh, -hh, -hh, hh, hh)
    qz = (-hh, hh, -hh, hh, -hh, hh, -hh, hh)
    for _ in range(n_sub):
        force[:] = 0.0
        for e0 in range(n0):
            for e1 in range(n1):
                for e2 in range(n2):
                    e = (e0 * n1 + e1) * n2 + e2
                    b = e0 * s1 + e1 * s2 + e2
                    idx = (b, b + 1, b + s2, b + s2 + 1,
                           b + s1, b + s1 + 1, b + s1 + s2, b + s1 + s2 + 1)
                    cx = cy = cz = 0.0
                    for a in range(8):
                        cx += x[idx[a], 0]
                        cy += x[idx[a], 1]
                        cz += x[idx[a], 2]
                    cx *= 0.125
                    cy *= 0.125
                    cz *= 0.125
                    a00 = a01 = a02 = a10 = a11 = a12 = a20 = a21 = a22 = 0.0
                    for a in range(8):
                        px = x[idx[a], 0] - cx
                        py = x[idx[a], 1] - cy
                        pz = x[idx[a], 2] - cz
                        a00 += px * qx[a]
                        a01 += px * qy[a]
                        a02 += px * qz[a]
                        a10 += py * qx[a]
                        a11 += py * qy[a]
                        a12 += py * qz[a]
                        a20 += pz * qx[a]
                        a21 += pz * qy[a]
                        a22 += pz * qz[a]
                    qw, q1, q2, q3, _ = extract_rotation_3d_converged(
                        a00, a01, a02, a10, a11, a12, a20, a21, a22,
                        rot[e, 0], rot[e, 1], rot[e, 2], rot[e, 3], max_iter, tol)
                    rot[e, 0] = qw
                    rot[e, 1] = q1
                    rot[e, 2] = q2
                    rot[e, 3] = q3
                    r00 = 1.0 - 2.0 * (q2 * q2 + q3 * q3)
                    r01 = 2.0 * (q1 * q2 - qw * q3)
                    r02 = 2.0 * (q1 * q3 + qw * q2)
                    r10 = 2.0 * (q1 * q2 + qw * q3)
                    r11 = 1.0 - 2.0 * (q1 * q1 + q3 * q3)
                    r12 = 2.0 * (q2 * q3 - qw * q1)
                    r20 = 2.0 * (q1 * q3 - qw * q2)
                    r21 = 2.0 * (q2 * q3 + qw * q1)
                    r22 = 1.0 - 2.0 * (q1 * q1 + q2 * q2)
                    for a in range(8):
                        i = idx[a]
                        gx = cx + r00 * qx[a] + r01 * qy[a] + r02 * qz[a]
                        gy = cy + r10 * qx[a] + r11 * qy[a] + r12 * qz[a]
                        gz = cz + r20 * qx[a] + r21 * qy[a] + r22 * qz[a]
                        force[i, 0] += k * (gx - x[i, 0])
                        force[i, 1] += k * (gy - x[i, 1])
                        force[i, 2] += k * (gz - x[i, 2])
        _integrate(dt, inv_mass, x, v, force)


tie_cache_to_callees(naive_steps_3d, _elastic_module)


class NaiveBox:
    """State and workspace of the naive kernel for a box of ``shape`` voxels of size
    ``h`` with element stiffness ``k`` and vertex masses ``mass (V,)`` (C order)."""

    def __init__(self, shape, h: float, k: float, mass, max_iter: int = 128,
                 tol: float = 1e-10):
        self.shape = tuple(int(n) for n in shape)
        self.dim = len(self.shape)
        if self.dim not in (2, 3):
            raise ValueError(f"a 2D or 3D box, got shape {shape}")
        n_vertices = int(np.prod([n + 1 for n in self.shape]))
        n_elements = int(np.prod(self.shape))
        self.h, self.k = float(h), float(k)
        mass = np.asarray(mass, dtype=np.float64)
        if mass.shape != (n_vertices,):
            raise ValueError(f"mass must have shape ({n_vertices},), got {mass.shape}")
        self.inv_mass = np.where(mass > 0, 1.0 / np.where(mass > 0, mass, 1.0), 0.0)
        grid = np.meshgrid(*[np.arange(n + 1) for n in self.shape], indexing="ij")
        self.x = np.stack([g.ravel() for g in grid], axis=1).astype(np.float64) * self.h
        self.v = np.zeros_like(self.x)
        self.force = np.zeros_like(self.x)
        self.rot = np.zeros((n_elements, 2 if self.dim == 2 else 4))
        self.rot[:, 0] = 1.0
        self.max_iter, self.tol = int(max_iter), float(tol)

    @property
    def n_vertices(self) -> int:
        return self.x.shape[0]

    def steps(self, n_sub: int, dt: float) -> None:
        if self.dim == 2:
            naive_steps_2d(n_sub, dt, *self.shape, self.h, self.k, self.inv_mass, self.x,
                           self.v, self.rot, self.force)
        else:
            naive_steps_3d(n_sub, dt, *self.shape, self.h, self.k, self.inv_mass, self.x,
                           self.v, self.rot, self.force, self.max_iter, self.tol)
