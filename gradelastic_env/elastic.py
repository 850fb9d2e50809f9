"""Elastic-element kernels (DESIGN.md §2, the paper's §2.6): goals, forces, damping,
β-blending, plasticity, and the symplectic-Euler vertex update.

Every function here is a free ``@njit(cache=True)`` kernel over flat arrays with the
layout below; none allocates per call in its hot loop (the caller owns the
workspaces), none imports gymnasium, and none uses ``fastmath`` (the divergence
checks downstream need NaN to stay NaN).

Array layout (``E`` elements, ``V`` vertices, ``nnz`` element entries, ``d`` dims):

* ``x, v (V, d)`` — vertex positions and velocities (mutated in place);
* ``inv_mass (V,)`` — ``1 / m_i`` (``0`` pins a vertex: no force, no gravity);
* ``offsets (E+1,)``, ``verts (nnz,)`` — CSR element → vertex lists
  (``Mesh.element_offsets`` / ``Mesh.element_vertices``);
* ``q (nnz, d)`` — current rest offsets ``q_i = X_i - C_e`` (a copy of
  ``Mesh.element_rest_offsets``; plasticity edits it in place), ``q0 (nnz, d)`` the
  original ones (plasticity's cap and volume are measured against them);
* ``k (E,)`` — element stiffness; ``mass_share (E,)`` — the mass each vertex of the
  element receives from it (``ρ V_e / n_e``), the weight of the damping;
* ``rest_det (E,)`` — ``det Σ_i q0_i q0_iᵀ`` (plasticity keeps it, i.e. keeps the rest
  area/volume for an affine creep);
* ``rot (E, r)`` — per-element rotation state: ``r = 1`` holds the 2D angle θ,
  ``r = 4`` the 3D unit quaternion ``(w, x, y, z)``; warm start for the next call;
* ``entry_force (nnz, d)`` — workspace: force on each entry's vertex from its
  element (elastic + damping); ``elem_energy (E,)`` — workspace: elastic energy;
* ``vinc_offsets (V+1,)``, ``vinc (nnz,)`` — CSR vertex → entries
  (``Mesh.vertex_incidence_offsets`` / ``Mesh.vertex_incidence``): the per-vertex
  gather reads only, so the per-vertex loop is race-free in parallel;
* ``plane_normal (P, d)`` (unit, pointing into the allowed side), ``plane_offset (P,)``,
  ``plane_friction (P,)`` — half-planes ``n·x >= offset`` (floor, walls).

Model. With uniform weights, ``c = mean x_i``, ``p_i = x_i - c``,
``A = Σ p_i q_iᵀ``; ``R`` is the proper rotation maximising ``tr(Rᵀ A)`` (i.e.
minimising ``Σ |p_i - R q_i|²``, the root of the paper's ``Σ p_i × R q_i = 0`` that is
an energy minimum); goals ``g_i = c + R q_i``; ``f_i = k_e (g_i - x_i)``;
``E = Σ_e k_e / 2 Σ_i |x_i - g_i|²`` and ``f = -∇E``. Because ``R`` is never a
reflection, an inverted element is pulled back to its non-inverted shape.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

__all__ = [
    "rotation_2d",
    "extract_rotation_3d",
    "quat_to_matrix",
    "element_forces",
    "element_pass",
    "element_pass_parallel",
    "vertex_update",
    "vertex_pass",
    "vertex_pass_parallel",
    "element_energy",
    "rest_determinants",
]

# Below this fraction of the element's scale the 2D angle is undefined (a perfectly
# mirrored symmetric element): keep the previous angle instead of atan2(0, 0) = 0.
_ANGLE_EPS = 1e-12


# ----------------------------------------------------------------------------------
# Rotations
# ----------------------------------------------------------------------------------


@njit(cache=True)
def rotation_2d(a00, a01, a10, a11, theta_prev, scale):
    """Angle of the proper rotation closest to ``A`` (2x2): ``atan2(A10-A01, A00+A11)``.

    ``scale`` is the element's size² (e.g. ``Σ|p||q|``); when both arguments are
    below ``1e-12 * scale`` the angle is undefined and ``theta_prev`` is returned.
    """
    s = a10 - a01
    c = a00 + a11
    if math.sqrt(s * s + c * c) <= _ANGLE_EPS * scale:
        return theta_prev
    return math.atan2(s, c)


@njit(cache=True)
def quat_to_matrix(w, x, y, z):
    """Rotation matrix of a unit quaternion, as 9 scalars ``r00, r01, ..., r22``."""
    return (
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * y - w * z),
        2.0 * (x * z + w * y),
        2.0 * (x * y + w * z),
        1.0 - 2.0 * (x * x + z * z),
        2.0 * (y * z - w * x),
        2.0 * (x * z - w * y),
        2.0 * (y * z + w * x),
        1.0 - 2.0 * (x * x + y * y),
    )


@njit(cache=True)
def extract_rotation_3d(a00, a01, a02, a10, a11, a12, a20, a21, a22, qw, qx, qy, qz,
                        max_iter, tol):
    """Rotational part of a 3x3 ``A`` (Müller et al. 2016), warm-started from ``q``.

    Iterates ``ω = Σ_j (R e_j × A e_j) / (|Σ_j R e_j · A e_j| + ε)``,
    ``R ← exp(ω) R`` on the unit quaternion ``(qw, qx, qy, qz)`` for at most
    ``max_iter`` steps, stopping once ``|ω| < tol`` (radians). The fixed point is
    ``Σ_j R e_j × A e_j = 0`` — the paper's condition (2) — and the result is always a
    proper rotation, also for ``det A <= 0``. Returns the new quaternion.
    """
    # ε relative to A's size so the step is scale-free (voxel_size does not matter).
    eps = 1e-9 * (abs(a00) + abs(a01) + abs(a02) + abs(a10) + abs(a11) + abs(a12)
                  + abs(a20) + abs(a21) + abs(a22)) + 1e-300
    for _ in range(max_iter):
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = quat_to_matrix(qw, qx, qy, qz)
        # Σ_j column_j(R) × column_j(A)
        wx = (r10 * a20 - r20 * a10) + (r11 * a21 - r21 * a11) + (r12 * a22 - r22 * a12)
        wy = (r20 * a00 - r00 * a20) + (r21 * a01 - r01 * a21) + (r22 * a02 - r02 * a22)
        wz = (r00 * a10 - r10 * a00) + (r01 * a11 - r11 * a01) + (r02 * a12 - r12 * a02)
        den = abs(r00 * a00 + r10 * a10 + r20 * a20 + r01 * a01 + r11 * a11 + r21 * a21
                  + r02 * a02 + r12 * a12 + r22 * a22) + eps
        wx /= den
        wy /= den
        wz /= den
        angle = math.sqrt(wx * wx + wy * wy + wz * wz)
        if not angle >= tol:  # also stops on NaN, which the caller then reports
            break
        h = 0.5 * angle
        s = math.sin(h) / angle
        dw, dx, dy, dz = math.cos(h), wx * s, wy * s, wz * s
        # q ← dq ⊗ q (rotation applied on the left, as R ← exp(ω) R)
        nw = dw * qw - dx * qx - dy * qy - dz * qz
        nx = dw * qx + dx * qw + dy * qz - dz * qy
        ny = dw * qy - dx * qz + dy * qw + dz * qx
        nz = dw * qz + dx * qy - dy * qx + dz * qw
        norm = math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
        qw, qx, qy, qz = nw / norm, nx / norm, ny / norm, nz / norm
    return qw, qx, qy, qz


# ----------------------------------------------------------------------------------
# Per-element goals and forces
# ----------------------------------------------------------------------------------


@njit(cache=True)
def _element_2d(e, x, v, offsets, verts, q, q0, k, mass_share, rest_det, rot, entry_force,
                damping, beta, plastic, yield_strain, creep_dt, cap):
    """Forces of element ``e`` (2D) into ``entry_force``; returns its elastic energy."""
    o0 = offsets[e]
    o1 = offsets[e + 1]
    inv_n = 1.0 / (o1 - o0)
    cx = 0.0
    cy = 0.0
    for j in range(o0, o1):
        cx += x[verts[j], 0]
        cy += x[verts[j], 1]
    cx *= inv_n
    cy *= inv_n
    a00 = a01 = a10 = a11 = 0.0
    scale = 0.0
    for j in range(o0, o1):
        px = x[verts[j], 0] - cx
        py = x[verts[j], 1] - cy
        a00 += px * q[j, 0]
        a01 += px * q[j, 1]
        a10 += py * q[j, 0]
        a11 += py * q[j, 1]
        scale += q[j, 0] * q[j, 0] + q[j, 1] * q[j, 1] + px * px + py * py
    theta = rotation_2d(a00, a01, a10, a11, rot[e, 0], scale)
    rot[e, 0] = theta
    cs = math.cos(theta)
    sn = math.sin(theta)
    # Goal map M (g_i = c + M q_i): the rotation, optionally blended with the
    # area-preserving linear fit (Müller et al. 2005), which stiffens volume change.
    m00 = cs
    m01 = -sn
    m10 = sn
    m11 = cs
    if beta > 0.0:
        s00 = s01 = s11 = 0.0
        for j in range(o0, o1):
            s00 += q[j, 0] * q[j, 0]
            s01 += q[j, 0] * q[j, 1]
            s11 += q[j, 1] * q[j, 1]
        sdet = s00 * s11 - s01 * s01
        if sdet > 0.0:
            # A_lin = A_pq A_qq⁻¹
            l00 = (a00 * s11 - a01 * s01) / sdet
            l01 = (a01 * s00 - a00 * s01) / sdet
            l10 = (a10 * s11 - a11 * s01) / sdet
            l11 = (a11 * s00 - a10 * s01) / sdet
            ldet = l00 * l11 - l01 * l10
            # An inverted fit (det <= 0) would hold the inversion: use R alone then.
            if ldet > 0.0:
                f = 1.0 / math.sqrt(ldet)
                m00 = beta * l00 * f + (1.0 - beta) * cs
                m01 = beta * l01 * f - (1.0 - beta) * sn
                m10 = beta * l10 * f + (1.0 - beta) * sn
                m11 = beta * l11 * f + (1.0 - beta) * cs
    ke = k[e]
    energy = 0.0
    for j in range(o0, o1):
        px = x[verts[j], 0] - cx
        py = x[verts[j], 1] - cy
        dx = m00 * q[j, 0] + m01 * q[j, 1] - px
        dy = m10 * q[j, 0] + m11 * q[j, 1] - py
        entry_force[j, 0] = ke * dx
        entry_force[j, 1] = ke * dy
        energy += dx * dx + dy * dy
    energy *= 0.5 * ke
    if damping > 0.0:
        # Project the velocities on the element's rigid motion v_cm + ω × p and damp
        # only the rest, so translation and spin are not slowed down.
        vx = 0.0
        vy = 0.0
        for j in range(o0, o1):
            vx += v[verts[j], 0]
            vy += v[verts[j], 1]
        vx *= inv_n
        vy *= inv_n
        ang = 0.0
        inertia = 0.0
        for j in range(o0, o1):
            px = x[verts[j], 0] - cx
            py = x[verts[j], 1] - cy
            ang += px * (v[verts[j], 1] - vy) - py * (v[verts[j], 0] - vx)
            inertia += px * px + py * py
        om = ang / inertia if inertia > 0.0 else 0.0
        c = damping * mass_share[e]
        for j in range(o0, o1):
            px = x[verts[j], 0] - cx
            py = x[verts[j], 1] - cy
            entry_force[j, 0] -= c * (v[verts[j], 0] - vx + om * py)
            entry_force[j, 1] -= c * (v[verts[j], 1] - vy - om * px)
    if plastic:
        # Strain = RMS deviation of the unrotated shape from the rest shape.
        dev = 0.0
        qq = 0.0
        for j in range(o0, o1):
            px = x[verts[j], 0] - cx
            py = x[verts[j], 1] - cy
            ux = cs * px + sn * py - q[j, 0]  # (Rᵀ p - q)
            uy = -sn * px + cs * py - q[j, 1]
            dev += ux * ux + uy * uy
            qq += q[j, 0] * q[j, 0] + q[j, 1] * q[j, 1]
        strain = math.sqrt(dev / qq)
        if strain > yield_strain:
            alpha = creep_dt * (1.0 - yield_strain / strain)
            if alpha > 1.0:
                alpha = 1.0
            for j in range(o0, o1):
                px = x[verts[j], 0] - cx
                py = x[verts[j], 1] - cy
                q[j, 0] += alpha * (cs * px + sn * py - q[j, 0])
                q[j, 1] += alpha * (-sn * px + cs * py - q[j, 1])
            _plastic_cap_and_volume(o0, o1, q, q0, rest_det[e], cap)
    return energy


@njit(cache=True)
def _element_3d(e, x, v, offsets, verts, q, q0, k, mass_share, rest_det, rot, entry_force,
                damping, beta, plastic, yield_strain, creep_dt, cap, max_iter, tol):
    """Forces of element ``e`` (3D) into ``entry_force``; returns its elastic energy."""
    o0 = offsets[e]
    o1 = offsets[e + 1]
    inv_n = 1.0 / (o1 - o0)
    cx = cy = cz = 0.0
    for j in range(o0, o1):
        i = verts[j]
        cx += x[i, 0]
        cy += x[i, 1]
        cz += x[i, 2]
    cx *= inv_n
    cy *= inv_n
    cz *= inv_n
    a00 = a01 = a02 = a10 = a11 = a12 = a20 = a21 = a22 = 0.0
    for j in range(o0, o1):
        i = verts[j]
        px = x[i, 0] - cx
        py = x[i, 1] - cy
        pz = x[i, 2] - cz
        a00 += px * q[j, 0]
        a01 += px * q[j, 1]
        a02 += px * q[j, 2]
        a10 += py * q[j, 0]
        a11 += py * q[j, 1]
        a12 += py * q[j, 2]
        a20 += pz * q[j, 0]
        a21 += pz * q[j, 1]
        a22 += pz * q[j, 2]
    qw, qx, qy, qz = extract_rotation_3d(a00, a01, a02, a10, a11, a12, a20, a21, a22,
                                         rot[e, 0], rot[e, 1], rot[e, 2], rot[e, 3],
                                         max_iter, tol)
    rot[e, 0] = qw
    rot[e, 1] = qx
    rot[e, 2] = qy
    rot[e, 3] = qz
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = quat_to_matrix(qw, qx, qy, qz)
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = r00, r01, r02, r10, r11, r12, r20, r21, r22
    if beta > 0.0:
        s00 = s01 = s02 = s11 = s12 = s22 = 0.0
        for j in range(o0, o1):
            s00 += q[j, 0] * q[j, 0]
            s01 += q[j, 0] * q[j, 1]
            s02 += q[j, 0] * q[j, 2]
            s11 += q[j, 1] * q[j, 1]
            s12 += q[j, 1] * q[j, 2]
            s22 += q[j, 2] * q[j, 2]
        # inverse of the symmetric A_qq by cofactors
        c00 = s11 * s22 - s12 * s12
        c01 = s02 * s12 - s01 * s22
        c02 = s01 * s12 - s02 * s11
        c11 = s00 * s22 - s02 * s02
        c12 = s01 * s02 - s00 * s12
        c22 = s00 * s11 - s01 * s01
        sdet = s00 * c00 + s01 * c01 + s02 * c02
        if sdet > 0.0:
            l00 = (a00 * c00 + a01 * c01 + a02 * c02) / sdet
            l01 = (a00 * c01 + a01 * c11 + a02 * c12) / sdet
            l02 = (a00 * c02 + a01 * c12 + a02 * c22) / sdet
            l10 = (a10 * c00 + a11 * c01 + a12 * c02) / sdet
            l11 = (a10 * c01 + a11 * c11 + a12 * c12) / sdet
            l12 = (a10 * c02 + a11 * c12 + a12 * c22) / sdet
            l20 = (a20 * c00 + a21 * c01 + a22 * c02) / sdet
            l21 = (a20 * c01 + a21 * c11 + a22 * c12) / sdet
            l22 = (a20 * c02 + a21 * c12 + a22 * c22) / sdet
            ldet = (l00 * (l11 * l22 - l12 * l21) - l01 * (l10 * l22 - l12 * l20)
                    + l02 * (l10 * l21 - l11 * l20))
            if ldet > 0.0:  # an inverted fit would hold the inversion: R alone then
                f = beta / ldet ** (1.0 / 3.0)
                b = 1.0 - beta
                m00 = f * l00 + b * r00
                m01 = f * l01 + b * r01
                m02 = f * l02 + b * r02
                m10 = f * l10 + b * r10
                m11 = f * l11 + b * r11
                m12 = f * l12 + b * r12
                m20 = f * l20 + b * r20
                m21 = f * l21 + b * r21
                m22 = f * l22 + b * r22
    ke = k[e]
    energy = 0.0
    for j in range(o0, o1):
        i = verts[j]
        px = x[i, 0] - cx
        py = x[i, 1] - cy
        pz = x[i, 2] - cz
        dx = m00 * q[j, 0] + m01 * q[j, 1] + m02 * q[j, 2] - px
        dy = m10 * q[j, 0] + m11 * q[j, 1] + m12 * q[j, 2] - py
        dz = m20 * q[j, 0] + m21 * q[j, 1] + m22 * q[j, 2] - pz
        entry_force[j, 0] = ke * dx
        entry_force[j, 1] = ke * dy
        entry_force[j, 2] = ke * dz
        energy += dx * dx + dy * dy + dz * dz
    energy *= 0.5 * ke
    if damping > 0.0:
        vx = vy = vz = 0.0
        for j in range(o0, o1):
            i = verts[j]
            vx += v[i, 0]
            vy += v[i, 1]
            vz += v[i, 2]
        vx *= inv_n
        vy *= inv_n
        vz *= inv_n
        # angular momentum L = Σ p × (v - v_cm) and inertia I = Σ (|p|² 1 - p pᵀ)
        lx = ly = lz = 0.0
        i00 = i01 = i02 = i11 = i12 = i22 = 0.0
        for j in range(o0, o1):
            i = verts[j]
            px = x[i, 0] - cx
            py = x[i, 1] - cy
            pz = x[i, 2] - cz
            ux = v[i, 0] - vx
            uy = v[i, 1] - vy
            uz = v[i, 2] - vz
            lx += py * uz - pz * uy
            ly += pz * ux - px * uz
            lz += px * uy - py * ux
            i00 += py * py + pz * pz
            i11 += px * px + pz * pz
            i22 += px * px + py * py
            i01 -= px * py
            i02 -= px * pz
            i12 -= py * pz
        # A collinear (collapsed) element has a singular I; the tiny ridge keeps ω
        # finite and only changes it along the degenerate axis.
        ridge = 1e-12 * (i00 + i11 + i22) + 1e-300
        i00 += ridge
        i11 += ridge
        i22 += ridge
        c00 = i11 * i22 - i12 * i12
        c01 = i02 * i12 - i01 * i22
        c02 = i01 * i12 - i02 * i11
        c11 = i00 * i22 - i02 * i02
        c12 = i01 * i02 - i00 * i12
        c22 = i00 * i11 - i01 * i01
        idet = i00 * c00 + i01 * c01 + i02 * c02
        wx = (c00 * lx + c01 * ly + c02 * lz) / idet
        wy = (c01 * lx + c11 * ly + c12 * lz) / idet
        wz = (c02 * lx + c12 * ly + c22 * lz) / idet
        c = damping * mass_share[e]
        for j in range(o0, o1):
            i = verts[j]
            px = x[i, 0] - cx
            py = x[i, 1] - cy
            pz = x[i, 2] - cz
            entry_force[j, 0] -= c * (v[i, 0] - vx - (wy * pz - wz * py))
            entry_force[j, 1] -= c * (v[i, 1] - vy - (wz * px - wx * pz))
            entry_force[j, 2] -= c * (v[i, 2] - vz - (wx * py - wy * px))
    if plastic:
        dev = 0.0
        qq = 0.0
        for j in range(o0, o1):
            i = verts[j]
            px = x[i, 0] - cx
            py = x[i, 1] - cy
            pz = x[i, 2] - cz
            ux = r00 * px + r10 * py + r20 * pz - q[j, 0]  # (Rᵀ p - q)
            uy = r01 * px + r11 * py + r21 * pz - q[j, 1]
            uz = r02 * px + r12 * py + r22 * pz - q[j, 2]
            dev += ux * ux + uy * uy + uz * uz
            qq += q[j, 0] * q[j, 0] + q[j, 1] * q[j, 1] + q[j, 2] * q[j, 2]
        strain = math.sqrt(dev / qq)
        if strain > yield_strain:
            alpha = creep_dt * (1.0 - yield_strain / strain)
            if alpha > 1.0:
                alpha = 1.0
            for j in range(o0, o1):
                i = verts[j]
                px = x[i, 0] - cx
                py = x[i, 1] - cy
                pz = x[i, 2] - cz
                q[j, 0] += alpha * (r00 * px + r10 * py + r20 * pz - q[j, 0])
                q[j, 1] += alpha * (r01 * px + r11 * py + r21 * pz - q[j, 1])
                q[j, 2] += alpha * (r02 * px + r12 * py + r22 * pz - q[j, 2])
            _plastic_cap_and_volume(o0, o1, q, q0, rest_det[e], cap)
    return energy


@njit(cache=True)
def _covariance_det(o0, o1, q):
    """``det Σ_j q_j q_jᵀ`` over entries ``o0:o1`` (2D or 3D)."""
    d = q.shape[1]
    if d == 2:
        s00 = s01 = s11 = 0.0
        for j in range(o0, o1):
            s00 += q[j, 0] * q[j, 0]
            s01 += q[j, 0] * q[j, 1]
            s11 += q[j, 1] * q[j, 1]
        return s00 * s11 - s01 * s01
    s00 = s01 = s02 = s11 = s12 = s22 = 0.0
    for j in range(o0, o1):
        s00 += q[j, 0] * q[j, 0]
        s01 += q[j, 0] * q[j, 1]
        s02 += q[j, 0] * q[j, 2]
        s11 += q[j, 1] * q[j, 1]
        s12 += q[j, 1] * q[j, 2]
        s22 += q[j, 2] * q[j, 2]
    return (s00 * (s11 * s22 - s12 * s12) - s01 * (s01 * s22 - s12 * s02)
            + s02 * (s01 * s12 - s11 * s02))


@njit(cache=True)
def _plastic_cap_and_volume(o0, o1, q, q0, rest_det, cap):
    """Limit the plastic change of one element's rest offsets and keep its volume.

    Cap: ``sqrt(Σ|q - q0|² / Σ|q0|²) <= cap`` (the change is scaled back onto the cap).
    Volume: ``q`` is scaled so ``det Σ q qᵀ`` equals the rest value, which keeps the
    rest area (volume) exactly for an affine creep. ``Σ q`` stays zero throughout.
    """
    d = q.shape[1]
    dev = 0.0
    ref = 0.0
    for j in range(o0, o1):
        for a in range(d):
            u = q[j, a] - q0[j, a]
            dev += u * u
            ref += q0[j, a] * q0[j, a]
    if dev > cap * cap * ref:
        s = cap * math.sqrt(ref / dev)
        for j in range(o0, o1):
            for a in range(d):
                q[j, a] = q0[j, a] + s * (q[j, a] - q0[j, a])
    det = _covariance_det(o0, o1, q)
    if det > 0.0 and rest_det > 0.0:
        s = (rest_det / det) ** (1.0 / (2.0 * d))
        for j in range(o0, o1):
            for a in range(d):
                q[j, a] *= s


@njit(cache=True)
def element_forces(e, x, v, offsets, verts, q, q0, k, mass_share, rest_det, rot, entry_force,
             damping, beta, plastic, yield_strain, creep_dt, cap, max_iter, tol):
    """Goals and forces of element ``e`` into its entries of ``entry_force`` (2D or 3D
    by ``x``'s second axis); returns its elastic energy. See :func:`element_pass`."""
    if x.shape[1] == 2:
        return _element_2d(e, x, v, offsets, verts, q, q0, k, mass_share, rest_det, rot,
                           entry_force, damping, beta, plastic, yield_strain, creep_dt, cap)
    return _element_3d(e, x, v, offsets, verts, q, q0, k, mass_share, rest_det, rot,
                       entry_force, damping, beta, plastic, yield_strain, creep_dt, cap,
                       max_iter, tol)


@njit(cache=True)
def element_pass(x, v, offsets, verts, q, q0, k, mass_share, rest_det, rot, entry_force,
                 elem_energy, damping, beta, plastic, yield_strain, creep_dt, cap,
                 max_iter, tol):
    """Per-element goals and forces, serial. Returns the total elastic energy.

    Writes ``entry_force (nnz, d)`` (elastic ``k_e (g_i - x_i)`` minus the damping of
    non-rigid motion ``damping * mass_share_e * (v_i - v_cm - ω × p_i)``) and
    ``elem_energy (E,)``; updates ``rot (E, r)`` (the warm start) and, when
    ``plastic``, creeps ``q`` toward ``Rᵀ p`` by ``creep_dt * (1 - yield/strain)``
    for elements whose strain exceeds ``yield_strain``. ``beta`` in ``[0, 1]`` blends
    the volume-preserving linear fit into the goals (0: off). ``max_iter``/``tol``:
    3D rotation iterations per call and their stopping angle. ``x``'s second axis
    picks 2D or 3D.
    """
    for e in range(offsets.shape[0] - 1):
        elem_energy[e] = element_forces(e, x, v, offsets, verts, q, q0, k, mass_share, rest_det,
                                  rot, entry_force, damping, beta, plastic, yield_strain,
                                  creep_dt, cap, max_iter, tol)
    total = 0.0
    for e in range(elem_energy.shape[0]):
        total += elem_energy[e]
    return total


@njit(cache=True, parallel=True)
def element_pass_parallel(x, v, offsets, verts, q, q0, k, mass_share, rest_det, rot,
                          entry_force, elem_energy, damping, beta, plastic, yield_strain,
                          creep_dt, cap, max_iter, tol):
    """:func:`element_pass` with the element loop in ``prange``.

    Race-free: element ``e`` writes only its own entries of ``entry_force``/``q`` and
    its row of ``rot``. The energy is summed serially afterwards, so the result is
    bit-identical to the serial path.
    """
    for e in prange(offsets.shape[0] - 1):
        elem_energy[e] = element_forces(e, x, v, offsets, verts, q, q0, k, mass_share, rest_det,
                                  rot, entry_force, damping, beta, plastic, yield_strain,
                                  creep_dt, cap, max_iter, tol)
    total = 0.0
    for e in range(elem_energy.shape[0]):
        total += elem_energy[e]
    return total


@njit(cache=True)
def element_energy(x, offsets, verts, q, k, rot, rot_scratch, max_iter, tol):
    """Elastic energy ``Σ_e k_e/2 Σ_i |x_i - g_i|²`` without touching any state.

    ``rot`` is only read (copied into the workspace ``rot_scratch (E, r)``, where the
    3D iteration is warm-started and converged), so calling it for a report does not
    change the trajectory.
    """
    d = x.shape[1]
    total = 0.0
    for e in range(offsets.shape[0] - 1):
        o0 = offsets[e]
        o1 = offsets[e + 1]
        inv_n = 1.0 / (o1 - o0)
        c0 = c1 = c2 = 0.0
        for j in range(o0, o1):
            c0 += x[verts[j], 0]
            c1 += x[verts[j], 1]
            if d == 3:
                c2 += x[verts[j], 2]
        c0 *= inv_n
        c1 *= inv_n
        c2 *= inv_n
        if d == 2:
            a00 = a01 = a10 = a11 = 0.0
            scale = 0.0
            for j in range(o0, o1):
                px = x[verts[j], 0] - c0
                py = x[verts[j], 1] - c1
                a00 += px * q[j, 0]
                a01 += px * q[j, 1]
                a10 += py * q[j, 0]
                a11 += py * q[j, 1]
                scale += q[j, 0] * q[j, 0] + q[j, 1] * q[j, 1] + px * px + py * py
            theta = rotation_2d(a00, a01, a10, a11, rot[e, 0], scale)
            rot_scratch[e, 0] = theta
            cs = math.cos(theta)
            sn = math.sin(theta)
            s = 0.0
            for j in range(o0, o1):
                dx = cs * q[j, 0] - sn * q[j, 1] - (x[verts[j], 0] - c0)
                dy = sn * q[j, 0] + cs * q[j, 1] - (x[verts[j], 1] - c1)
                s += dx * dx + dy * dy
        else:
            a00 = a01 = a02 = a10 = a11 = a12 = a20 = a21 = a22 = 0.0
            for j in range(o0, o1):
                px = x[verts[j], 0] - c0
                py = x[verts[j], 1] - c1
                pz = x[verts[j], 2] - c2
                a00 += px * q[j, 0]
                a01 += px * q[j, 1]
                a02 += px * q[j, 2]
                a10 += py * q[j, 0]
                a11 += py * q[j, 1]
                a12 += py * q[j, 2]
                a20 += pz * q[j, 0]
                a21 += pz * q[j, 1]
                a22 += pz * q[j, 2]
            qw, qx, qy, qz = extract_rotation_3d(a00, a01, a02, a10, a11, a12, a20, a21,
                                                 a22, rot[e, 0], rot[e, 1], rot[e, 2],
                                                 rot[e, 3], max_iter, tol)
            rot_scratch[e, 0] = qw
            rot_scratch[e, 1] = qx
            rot_scratch[e, 2] = qy
            rot_scratch[e, 3] = qz
            r00, r01, r02, r10, r11, r12, r20, r21, r22 = quat_to_matrix(qw, qx, qy, qz)
            s = 0.0
            for j in range(o0, o1):
                dx = r00 * q[j, 0] + r01 * q[j, 1] + r02 * q[j, 2] - (x[verts[j], 0] - c0)
                dy = r10 * q[j, 0] + r11 * q[j, 1] + r12 * q[j, 2] - (x[verts[j], 1] - c1)
                dz = r20 * q[j, 0] + r21 * q[j, 1] + r22 * q[j, 2] - (x[verts[j], 2] - c2)
                s += dx * dx + dy * dy + dz * dz
        total += 0.5 * k[e] * s
    return total


@njit(cache=True)
def rest_determinants(offsets, q):
    """``det Σ_i q_i q_iᵀ`` of every element, ``(E,)`` (plasticity's volume target)."""
    n = offsets.shape[0] - 1
    out = np.empty(n)
    for e in range(n):
        out[e] = _covariance_det(offsets[e], offsets[e + 1], q)
    return out


# ----------------------------------------------------------------------------------
# Per-vertex gather + symplectic Euler + half-plane contact
# ----------------------------------------------------------------------------------


@njit(cache=True)
def vertex_update(i, x, v, inv_mass, vinc_offsets, vinc, entry_force, gravity, has_gravity, dt,
            table_drag, table_friction, plane_normal, plane_offset, plane_friction):
    """Gather, integrate and collide vertex ``i``; see :func:`vertex_pass`."""
    d = x.shape[1]
    im = inv_mass[i]
    if im > 0.0:
        for a in range(d):
            f = 0.0
            for j in range(vinc_offsets[i], vinc_offsets[i + 1]):
                f += entry_force[vinc[j], a]
            acc = f * im
            if has_gravity:
                acc += gravity[a]
            v[i, a] += dt * acc
        if table_friction > 0.0 or table_drag > 0.0:
            # Table under a top-down scene: linear drag and Coulomb friction, both
            # applied implicitly (they can stop a vertex but never reverse it).
            speed2 = 0.0
            for a in range(d):
                speed2 += v[i, a] * v[i, a]
            speed = math.sqrt(speed2)
            factor = 1.0 / (1.0 + dt * table_drag)
            if table_friction > 0.0 and speed > 0.0:
                factor *= max(0.0, speed - dt * table_friction) / speed
            for a in range(d):
                v[i, a] *= factor
    for a in range(d):
        x[i, a] += dt * v[i, a]
    for p in range(plane_offset.shape[0]):
        dist = -plane_offset[p]
        for a in range(d):
            dist += plane_normal[p, a] * x[i, a]
        if dist < 0.0:
            # Project out of the half-plane, remove the approaching normal velocity
            # and let Coulomb friction take up to μ·|Δv_n| of the tangential speed.
            vn = 0.0
            for a in range(d):
                x[i, a] -= dist * plane_normal[p, a]
                vn += plane_normal[p, a] * v[i, a]
            if vn < 0.0:
                vt2 = 0.0
                for a in range(d):
                    v[i, a] -= vn * plane_normal[p, a]
                    vt2 += v[i, a] * v[i, a]
                vt = math.sqrt(vt2)
                if vt > 0.0:
                    keep = max(0.0, vt + plane_friction[p] * vn) / vt
                    for a in range(d):
                        v[i, a] *= keep


@njit(cache=True)
def vertex_pass(x, v, inv_mass, vinc_offsets, vinc, entry_force, gravity, has_gravity, dt,
                table_drag, table_friction, plane_normal, plane_offset, plane_friction):
    """Gather forces per vertex and advance one symplectic-Euler step, serial.

    ``f_i = Σ entry_force[vinc[j]]`` over the vertex's entries; ``v += dt (f/m + g)``,
    then table drag/friction, ``x += dt v``, then the half-plane contacts (``P`` may
    be 0: no loop). ``gravity (d,)`` is used only when ``has_gravity``; vertices with
    ``inv_mass == 0`` are kinematic (no force, no gravity).
    """
    for i in range(x.shape[0]):
        vertex_update(i, x, v, inv_mass, vinc_offsets, vinc, entry_force, gravity, has_gravity,
                dt, table_drag, table_friction, plane_normal, plane_offset, plane_friction)


@njit(cache=True, parallel=True)
def vertex_pass_parallel(x, v, inv_mass, vinc_offsets, vinc, entry_force, gravity,
                         has_gravity, dt, table_drag, table_friction, plane_normal,
                         plane_offset, plane_friction):
    """:func:`vertex_pass` with the vertex loop in ``prange`` (each vertex only reads
    the entry forces and writes its own row, so it is race-free and identical)."""
    for i in prange(x.shape[0]):
        vertex_update(i, x, v, inv_mass, vinc_offsets, vinc, entry_force, gravity, has_gravity,
                dt, table_drag, table_friction, plane_normal, plane_offset, plane_friction)
