"""Elastic-element kernels (DESIGN.md §2, the paper's §2.6): goals, forces, damping,
the volume energy, plasticity, and the symplectic-Euler vertex update.

Every function here is a free ``@njit(cache=True)`` kernel over flat arrays with the
layout below; none allocates per call in its hot loop (the caller owns the
workspaces) and none imports gymnasium. The element and vertex loops are written out
per dimension in the range kernels (``element_range_2d/3d``, ``vertex_range_2d/3d``),
which every pass calls once per chunk: no hot loop calls a helper that takes arrays.
The hot kernels allow only FMA contraction (``fastmath={"contract"}``: rounding
changes, NaN and inf propagate as without it); no ``nnan``/``ninf``/``reassoc``, so
the divergence checks downstream see NaN as NaN. The 3D rotation solve
(:func:`quat_to_matrix`, :func:`extract_rotation_3d_converged` and its block form) is
compiled with ``fastmath=False`` said explicitly: numba gives a kernel without its
own ``fastmath`` its caller's when it is compiled from that caller.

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
  ``cap_hits (E,)`` int — per element, the 3D rotation solves that hit the iteration
  cap without converging (accumulated; the world zeroes it each control step);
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

import llvmlite.binding as _llvm
import numpy as np
from numba import njit

# The 3D block kernels' loops over elements read and write each element's 24 entry
# numbers at a stride of 24, one access per number; LLVM vectorises such a loop only
# with a runtime check per access, more than its default allowance of 16. Raising the
# allowance (a process-wide LLVM option: it lets the vectoriser add runtime checks,
# which guard every vectorised loop, so no result changes) lets them vectorise. It
# must be set before the kernels are compiled, so it is set on import.
_llvm.set_option("", "-vectorize-scev-check-threshold=256")

__all__ = [
    "rotation_2d",
    "extract_rotation_3d",
    "extract_rotation_3d_converged",
    "quat_to_matrix",
    "element_range_2d",
    "element_range_3d",
    "vertex_range_2d",
    "vertex_range_3d",
    "element_energy",
    "element_energy_range",
    "volume_fit_2d",
    "volume_fit_3d",
    "rest_determinants",
    "state_summary",
    "n_chunks",
    "sum_energy",
]

# Below this fraction of the element's scale the 2D angle is undefined (a perfectly
# mirrored symmetric element): keep the previous angle instead of atan2(0, 0) = 0.
_ANGLE_EPS = 1e-12

# Only FMA contraction: NaN and inf propagate exactly as without it.
_CONTRACT = {"contract"}

# 1/n constants of the small-angle series of cos(h) and sin(h)/h (3D rotation step)
_C6, _C12, _C20, _C30, _C42 = 1.0 / 6.0, 1.0 / 12.0, 1.0 / 20.0, 1.0 / 30.0, 1.0 / 42.0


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


@njit(cache=True, fastmath=False)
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


@njit(cache=True, fastmath=False)
def extract_rotation_3d(a00, a01, a02, a10, a11, a12, a20, a21, a22, qw, qx, qy, qz,
                        max_iter, tol):
    """Rotational part of a 3x3 ``A`` (Müller et al. 2016), warm-started from ``q``.

    Iterates ``R ← exp(ω) R`` on the unit quaternion ``(qw, qx, qy, qz)`` for at most
    ``max_iter`` steps, stopping once ``|ω| < tol`` (radians): Newton steps on
    ``tr(Rᵀ A)``, or Müller's ``ω = Σ_j (R e_j × A e_j) / (|Σ_j R e_j · A e_j| + ε)``
    where Newton's matrix is not positive definite (see
    :func:`extract_rotation_3d_converged`). The fixed point is
    ``Σ_j R e_j × A e_j = 0`` — the paper's condition (2) — and the result is always a
    proper rotation, also for ``det A <= 0``. Returns the new quaternion (see
    :func:`extract_rotation_3d_converged` for whether it met ``tol``).
    """
    qw, qx, qy, qz, _ = extract_rotation_3d_converged(a00, a01, a02, a10, a11, a12, a20,
                                                      a21, a22, qw, qx, qy, qz, max_iter, tol)
    return qw, qx, qy, qz


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _turn_rate(a00, a01, a02, a10, a11, a12, a20, a21, a22, eps, qw, qx, qy, qz):
    """``(ωx, ωy, ωz, |ω|²)``: one update of the rotation iteration at ``q`` (of
    :func:`extract_rotation_3d_converged` and of the 3D block kernel, inlined into
    both; scalars only and branch-free but for selects, so a vectorised loop may take
    it). Without FMA contraction, like the whole solve: every operation rounds
    alone, so the scalar and the vectorised solve agree to the bit."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = quat_to_matrix(qw, qx, qy, qz)
    # g = Σ_j column_j(R) × column_j(A): the gradient of tr(Rᵀ A) over a turn ω of
    # R ← exp(ω) R. Müller's step is ω = g / |tr(Rᵀ A)|; its fixed point is the
    # paper's condition Σ_j R q_j × p_j = 0. It converges linearly (about a third
    # per iteration), so a cold or strained element needs tens of iterations.
    gx = (r10 * a20 - r20 * a10) + (r11 * a21 - r21 * a11) + (r12 * a22 - r22 * a12)
    gy = (r20 * a00 - r00 * a20) + (r21 * a01 - r01 * a21) + (r22 * a02 - r02 * a22)
    gz = (r00 * a10 - r10 * a00) + (r01 * a11 - r11 * a01) + (r02 * a12 - r12 * a02)
    # Newton's step on the same objective: tr(exp(ω)ᵀ... ) to second order is
    # gᵀω - ½ ωᵀ H ω with H = tr(N) I - sym(N), N = A Rᵀ, so ω = H⁻¹ g (quadratic
    # convergence: a warm start converges in one or two). Müller's step replaces
    # H by tr(N) I; it is kept where H is not safely positive definite (an
    # inverted or flat element far from its optimum), and a Newton turn is capped
    # at one radian, so every step still increases tr(Rᵀ A).
    n00 = a00 * r00 + a01 * r01 + a02 * r02
    n11 = a10 * r10 + a11 * r11 + a12 * r12
    n22 = a20 * r20 + a21 * r21 + a22 * r22
    n01 = 0.5 * ((a00 * r10 + a01 * r11 + a02 * r12) + (a10 * r00 + a11 * r01 + a12 * r02))
    n02 = 0.5 * ((a00 * r20 + a01 * r21 + a02 * r22) + (a20 * r00 + a21 * r01 + a22 * r02))
    n12 = 0.5 * ((a10 * r20 + a11 * r21 + a12 * r22) + (a20 * r10 + a21 * r11 + a22 * r12))
    trace = n00 + n11 + n22
    h00 = trace - n00
    h11 = trace - n11
    h22 = trace - n22
    # 3x3 symmetric solve by cofactors; positive definite iff the leading minors are
    c00 = h11 * h22 - n12 * n12
    c01 = n01 * h22 + n12 * n02  # cofactors of H (off-diagonals of H are -n_ij)
    c02 = n01 * n12 + h11 * n02
    c11 = h00 * h22 - n02 * n02
    c12 = h00 * n12 + n01 * n02
    c22 = h00 * h11 - n01 * n01
    det = h00 * c00 - n01 * c01 - n02 * c02
    newton = h00 > 0.1 * eps and c22 > 0.01 * eps * eps and det > 1e-3 * eps * eps * eps
    if newton:
        inv = 1.0 / det
        wx = (c00 * gx + c01 * gy + c02 * gz) * inv
        wy = (c01 * gx + c11 * gy + c12 * gz) * inv
        wz = (c02 * gx + c12 * gy + c22 * gz) * inv
        step2 = wx * wx + wy * wy + wz * wz
        if step2 > 1.0:  # a trust region of one radian
            shrink = 1.0 / math.sqrt(step2)
            wx *= shrink
            wy *= shrink
            wz *= shrink
    else:
        inv = 1.0 / (abs(trace) + eps)
        wx = gx * inv
        wy = gy * inv
        wz = gz * inv
    return wx, wy, wz, wx * wx + wy * wy + wz * wz


@njit(cache=True, fastmath=False)
def extract_rotation_3d_converged(a00, a01, a02, a10, a11, a12, a20, a21, a22, qw, qx, qy,
                                  qz, max_iter, tol):
    """:func:`extract_rotation_3d`, also returning whether it converged: ``(qw, qx, qy,
    qz, converged)``, ``converged`` False when all ``max_iter`` steps ran without the
    update angle falling below ``tol`` (the cap was hit; also for ``max_iter = 0``)
    or the update was NaN."""
    converged = False
    # ε relative to A's size so the step is scale-free (voxel_size does not matter).
    eps = 1e-9 * (abs(a00) + abs(a01) + abs(a02) + abs(a10) + abs(a11) + abs(a12)
                  + abs(a20) + abs(a21) + abs(a22)) + 1e-300
    for _ in range(max_iter):
        wx, wy, wz, angle2 = _turn_rate(a00, a01, a02, a10, a11, a12, a20, a21, a22, eps, qw,
                                        qx, qy, qz)
        if not angle2 >= tol * tol:  # also stops on NaN, which the caller then reports
            converged = angle2 < tol * tol
            break
        # dq = exp(ω/2) = (cos h, sin(h)/|ω| ω) with h = |ω|/2. A warm-started step is
        # tiny: for h < 0.01 the series in h² through h⁶ (truncation < 1e-20) is exact
        # to round-off and needs neither sqrt nor sin/cos.
        h2 = 0.25 * angle2
        if h2 < 1e-4:
            dw = 1.0 - h2 * 0.5 * (1.0 - h2 * _C12 * (1.0 - h2 * _C30))
            s = 0.5 * (1.0 - h2 * _C6 * (1.0 - h2 * _C20 * (1.0 - h2 * _C42)))
        else:
            angle = math.sqrt(angle2)
            h = 0.5 * angle
            dw = math.cos(h)
            s = math.sin(h) / angle
        dx, dy, dz = wx * s, wy * s, wz * s
        # q ← dq ⊗ q (rotation applied on the left, as R ← exp(ω) R)
        nw = dw * qw - dx * qx - dy * qy - dz * qz
        nx = dw * qx + dx * qw + dy * qz - dz * qy
        ny = dw * qy - dx * qz + dy * qw + dz * qx
        nz = dw * qz + dx * qy - dy * qx + dz * qw
        qw, qx, qy, qz = nw, nx, ny, nz
    # dq is a unit quaternion, so q only drifts from unit length by round-off: one
    # normalisation per call (not per iteration) keeps it a proper rotation.
    inv_norm = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    qw *= inv_norm
    qx *= inv_norm
    qy *= inv_norm
    qz *= inv_norm
    return qw, qx, qy, qz, converged


@njit(cache=True, fastmath=_CONTRACT)
def angular_velocity_3d(i00, i01, i02, i11, i12, i22, lx, ly, lz):
    """``ω = I⁻¹ L`` for a symmetric 3x3 inertia ``I`` (scalars in, scalars out, so a
    hot loop may call it). A collinear (collapsed) element has a singular ``I``; the
    tiny ridge keeps ω finite and only changes it along the degenerate axis."""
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
    return ((c00 * lx + c01 * ly + c02 * lz) / idet,
            (c01 * lx + c11 * ly + c12 * lz) / idet,
            (c02 * lx + c12 * ly + c22 * lz) / idet)


# ----------------------------------------------------------------------------------
# Volume term (DESIGN.md §2: an energy, not a goal blend)
#
# E_v = ½ κ_e (J_e - 1)² with J_e = det F_e, F_e = A S⁻¹ the element's linear fit
# (A = Σ_i p_i q_iᵀ, S = Σ_i q_i q_iᵀ), κ_e = volume_stiffness · k_e Σ_i |q_i|² (in the
# mesh's material stiffness mode volume_stiffness · E · V_e). F is linear in x, and
# ∂J/∂F = cof(F), so ∂E_v/∂x_i = κ (J - 1) cof(F) S⁻¹ q_i; the centre's share,
# -1/n Σ_j cof(F) S⁻¹ q_j, vanishes since Σ_j q_j = 0. cof(F) is a polynomial in F,
# finite for flat and inverted elements. Σ_i f_i = 0 (Σ q = 0) and E_v is invariant
# under x → Q x (J unchanged), so the element's net force and torque are zero.
# The helpers take and return scalars only, so the hot loops may call them.
# ----------------------------------------------------------------------------------


@njit(cache=True, fastmath=_CONTRACT)
def volume_fit_2d(a00, a01, a10, a11, s00, s01, s11):
    """``(ok, J, g00, g01, g10, g11)`` of a 2D element: ``J = det(A S⁻¹)`` and
    ``G = cof(A S⁻¹) S⁻¹`` (so ``∂J/∂x_i = G q_i``); ``ok`` False for a degenerate
    rest shape (``det S <= 0``: no volume term)."""
    sdet = s00 * s11 - s01 * s01
    if not sdet > 0.0:
        return False, 1.0, 0.0, 0.0, 0.0, 0.0
    inv = 1.0 / sdet
    i00 = s11 * inv  # S⁻¹
    i01 = -s01 * inv
    i11 = s00 * inv
    f00 = a00 * i00 + a01 * i01  # F = A S⁻¹
    f01 = a00 * i01 + a01 * i11
    f10 = a10 * i00 + a11 * i01
    f11 = a10 * i01 + a11 * i11
    jac = f00 * f11 - f01 * f10
    # cof(F) = [[f11, -f10], [-f01, f00]]; G = cof(F) S⁻¹
    g00 = f11 * i00 - f10 * i01
    g01 = f11 * i01 - f10 * i11
    g10 = -f01 * i00 + f00 * i01
    g11 = -f01 * i01 + f00 * i11
    return True, jac, g00, g01, g10, g11


@njit(cache=True, fastmath=_CONTRACT)
def _inverse_sym3(s00, s01, s02, s11, s12, s22):
    """``(ok, i00, i01, i02, i11, i12, i22)``: the inverse of a symmetric 3x3 matrix by
    its cofactors; ``ok`` False (and the identity) unless its determinant is > 0."""
    c00 = s11 * s22 - s12 * s12
    c01 = s02 * s12 - s01 * s22
    c02 = s01 * s12 - s02 * s11
    c11 = s00 * s22 - s02 * s02
    c12 = s01 * s02 - s00 * s12
    c22 = s00 * s11 - s01 * s01
    sdet = s00 * c00 + s01 * c01 + s02 * c02
    if not sdet > 0.0:
        return False, 1.0, 0.0, 0.0, 1.0, 0.0, 1.0
    inv = 1.0 / sdet
    return True, c00 * inv, c01 * inv, c02 * inv, c11 * inv, c12 * inv, c22 * inv


@njit(cache=True, fastmath=_CONTRACT)
def _times_sym3(a00, a01, a02, a10, a11, a12, a20, a21, a22, i00, i01, i02, i11, i12, i22):
    """The 3x3 product ``A I`` with ``I`` symmetric (scalars in and out)."""
    return (a00 * i00 + a01 * i01 + a02 * i02, a00 * i01 + a01 * i11 + a02 * i12,
            a00 * i02 + a01 * i12 + a02 * i22,
            a10 * i00 + a11 * i01 + a12 * i02, a10 * i01 + a11 * i11 + a12 * i12,
            a10 * i02 + a11 * i12 + a12 * i22,
            a20 * i00 + a21 * i01 + a22 * i02, a20 * i01 + a21 * i11 + a22 * i12,
            a20 * i02 + a21 * i12 + a22 * i22)


@njit(cache=True, fastmath=_CONTRACT)
def volume_fit_3d(a00, a01, a02, a10, a11, a12, a20, a21, a22, s00, s01, s02, s11, s12,
                  s22):
    """``(ok, J, g00, g01, ..., g22)`` of a 3D element (as :func:`volume_fit_2d`)."""
    ok, i00, i01, i02, i11, i12, i22 = _inverse_sym3(s00, s01, s02, s11, s12, s22)
    if not ok:
        return False, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    f00, f01, f02, f10, f11, f12, f20, f21, f22 = _times_sym3(  # F = A S⁻¹
        a00, a01, a02, a10, a11, a12, a20, a21, a22, i00, i01, i02, i11, i12, i22)
    k00 = f11 * f22 - f12 * f21  # cof(F) = ∂ det F / ∂F
    k01 = f12 * f20 - f10 * f22
    k02 = f10 * f21 - f11 * f20
    k10 = f02 * f21 - f01 * f22
    k11 = f00 * f22 - f02 * f20
    k12 = f01 * f20 - f00 * f21
    k20 = f01 * f12 - f02 * f11
    k21 = f02 * f10 - f00 * f12
    k22 = f00 * f11 - f01 * f10
    jac = f00 * k00 + f01 * k01 + f02 * k02
    return (True, jac,
            k00 * i00 + k01 * i01 + k02 * i02, k00 * i01 + k01 * i11 + k02 * i12,
            k00 * i02 + k01 * i12 + k02 * i22,
            k10 * i00 + k11 * i01 + k12 * i02, k10 * i01 + k11 * i11 + k12 * i12,
            k10 * i02 + k11 * i12 + k12 * i22,
            k20 * i00 + k21 * i01 + k22 * i02, k20 * i01 + k21 * i11 + k22 * i12,
            k20 * i02 + k21 * i12 + k22 * i22)


# ----------------------------------------------------------------------------------
# Per-element goals and forces
#
# The element loops are written out per dimension inside ``element_range_2d`` /
# ``element_range_3d`` (scalar 2-/3-vectors, no per-element call that takes arrays:
# such a call costs ~100-250 ns in argument marshalling and NRT reference counting,
# more than the element's arithmetic, and ``inline="always"`` does not remove it).
# Every pass — the serial and the ``prange`` fused sub-step loops of ``advance.py`` —
# calls a range function once per chunk of elements, so the serial and parallel
# paths run the very same code and agree bit for bit.
# ----------------------------------------------------------------------------------


# ----------------------------------------------------------------------------------
# Plastic creep (DESIGN.md §2: the rest shape creeps, keeping its area/volume)
#
# The rest offsets creep toward the *affine part* of the unrotated shape Rᵀ p: its
# least-squares linear fit in q, G = Rᵀ A S⁻¹ (min_G Σ |Rᵀ p_i - G q_i|²), symmetrised
# (its antisymmetric part is a rotation of the rest shape, which changes no energy
# but would count against the cap). The creep q ← ((1 - α) I + α H) q, H = sym G, is a
# linear map, and so are the cap (q0 + s (q - q0)) and the rescale after it: q stays
# B q0 for one matrix B per element, so its area/volume is det B · V_e, the same as
# det(Σ q qᵀ / Σ q0 q0ᵀ)^½, the polygon's and the linear fit's, and holding
# det Σ q qᵀ at its rest value keeps the rest area/volume exactly at any strain.
# Creeping the full Rᵀ p (non-affine) instead made det Σ q qᵀ stop measuring the
# area: a disk squeezed flat lost a fifth of it; keeping the polygon area of such
# non-affine shapes instead left them unfit for their neighbours (the body settled
# 13% larger than its rest area). The helpers take and return scalars only.
# ----------------------------------------------------------------------------------


@njit(cache=True, fastmath=_CONTRACT)
def affine_creep_2d(a00, a01, a10, a11, s00, s01, s11, cs, sn, alpha):
    """``(ok, m00, m01, m11)``: the symmetric creep map ``M = (1 - α) I + α H`` of a 2D
    element, ``H = sym(Rᵀ A S⁻¹)`` with ``R = [[cs, -sn], [sn, cs]]``; ``ok`` False
    (no creep) for a degenerate rest shape (``det S <= 0``) or a map that would flatten
    or invert it (``M`` not positive definite)."""
    sdet = s00 * s11 - s01 * s01
    if not sdet > 0.0:
        return False, 1.0, 0.0, 1.0
    inv = 1.0 / sdet
    i00 = s11 * inv  # S⁻¹
    i01 = -s01 * inv
    i11 = s00 * inv
    b00 = cs * a00 + sn * a10  # Rᵀ A
    b01 = cs * a01 + sn * a11
    b10 = cs * a10 - sn * a00
    b11 = cs * a11 - sn * a01
    h00 = b00 * i00 + b01 * i01  # sym(Rᵀ A S⁻¹)
    h11 = b10 * i01 + b11 * i11
    h01 = 0.5 * (b00 * i01 + b01 * i11 + b10 * i00 + b11 * i01)
    beta = 1.0 - alpha
    m00 = beta + alpha * h00
    m11 = beta + alpha * h11
    m01 = alpha * h01
    if not (m00 > 0.0 and m00 * m11 - m01 * m01 > 0.0):  # M positive definite
        return False, 1.0, 0.0, 1.0
    return True, m00, m01, m11


@njit(cache=True, fastmath=_CONTRACT)
def affine_creep_3d(a00, a01, a02, a10, a11, a12, a20, a21, a22, s00, s01, s02, s11, s12,
                    s22, r00, r01, r02, r10, r11, r12, r20, r21, r22, alpha):
    """``(ok, m00, m01, m02, m11, m12, m22)``: the symmetric creep map of a 3D element
    (as :func:`affine_creep_2d`, ``R = [[r00, r01, r02], ...]``; ``ok`` False also
    for ``det S <= 0`` or ``M`` not positive definite)."""
    ok, i00, i01, i02, i11, i12, i22 = _inverse_sym3(s00, s01, s02, s11, s12, s22)
    if not ok:
        return False, 1.0, 0.0, 0.0, 1.0, 0.0, 1.0
    b00 = r00 * a00 + r10 * a10 + r20 * a20  # Rᵀ A
    b01 = r00 * a01 + r10 * a11 + r20 * a21
    b02 = r00 * a02 + r10 * a12 + r20 * a22
    b10 = r01 * a00 + r11 * a10 + r21 * a20
    b11 = r01 * a01 + r11 * a11 + r21 * a21
    b12 = r01 * a02 + r11 * a12 + r21 * a22
    b20 = r02 * a00 + r12 * a10 + r22 * a20
    b21 = r02 * a01 + r12 * a11 + r22 * a21
    b22 = r02 * a02 + r12 * a12 + r22 * a22
    g00, g01, g02, g10, g11, g12, g20, g21, g22 = _times_sym3(  # G = Rᵀ A S⁻¹
        b00, b01, b02, b10, b11, b12, b20, b21, b22, i00, i01, i02, i11, i12, i22)
    beta = 1.0 - alpha
    m00 = beta + alpha * g00
    m11 = beta + alpha * g11
    m22 = beta + alpha * g22
    m01 = 0.5 * alpha * (g01 + g10)
    m02 = 0.5 * alpha * (g02 + g20)
    m12 = 0.5 * alpha * (g12 + g21)
    det = (m00 * (m11 * m22 - m12 * m12) - m01 * (m01 * m22 - m12 * m02)
           + m02 * (m01 * m12 - m11 * m02))
    if not (m00 > 0.0 and m00 * m11 - m01 * m01 > 0.0 and det > 0.0):  # M pos. definite
        return False, 1.0, 0.0, 0.0, 1.0, 0.0, 1.0
    return True, m00, m01, m02, m11, m12, m22


# ----------------------------------------------------------------------------------
# Fixed-width blocks (the full-resolution elements: 4-vertex squares in 2D, 8-vertex
# cubes in 3D), vectorised across elements
#
# A run of consecutive elements with the same vertex count ``n`` has its entries at
# ``base + n m + s`` (element ``m`` of the run, slot ``s``): with the slots written
# out, the loop over the run's elements is straight-line code over strided rows that
# LLVM vectorises across elements (SIMD lanes = elements). No array is loaded
# through an index inside it (a gather through ``verts`` would make every store a
# possible alias): the positions are first copied row by row into the run's
# ``entry_force`` rows (:func:`_gather_rows`), which the block kernel then reads
# and overwrites with the forces. Each lane does exactly the scalar kernel's
# operations in the scalar kernel's order (the sums start from 0.0 and run over the
# slots in storage order), so the results are the same to the bit; what a lane
# cannot do without a branch per element (a degenerate 2D element's kept angle, a 3D
# solve that needs more evaluations than a block takes) it leaves to the scalar
# kernel, marking the element with the energy -1 (an energy is never negative) and
# its rotation untouched. The shape checks on the arrays' rows make the row width a
# constant for the vectoriser. The 3D rotation solve runs without FMA contraction in
# both kernels (see :func:`_turn_rate`): contraction is LLVM's choice per basic
# block, and the scalar solve's branches are the vector solve's selects, so with it
# the two rounded differently (by an ulp, in a few lanes in a hundred).
# ----------------------------------------------------------------------------------

# Shortest run of equal-width elements the block kernels take (below it the scalar
# loop is as fast and the calls cost more).
_MIN_RUN = 8


@njit(cache=True, fastmath=_CONTRACT, error_model="numpy")
def _gather_rows(j0, j1, x, verts, out):
    """``out[j] = x[verts[j]]`` for the entries ``j0 <= j < j1`` (2D or 3D rows)."""
    d = x.shape[1]
    if out.shape[1] != d:
        return
    if d == 2:
        for j in range(j0, j1):
            i = verts[j]
            out[j, 0] = x[i, 0]
            out[j, 1] = x[i, 1]
    elif d == 3:
        for j in range(j0, j1):
            i = verts[j]
            out[j, 0] = x[i, 0]
            out[j, 1] = x[i, 1]
            out[j, 2] = x[i, 2]


@njit(cache=True, error_model="numpy")
def _run_end(e, e1, offsets, width, whole):
    """The end of the run of elements of ``width`` vertices from ``e`` (at most
    ``e1``). ``whole``: first count (vectorised) whether all of ``e:e1`` are, the
    case of a full-resolution mesh."""
    if whole:
        other = 0
        for m in range(e, e1):
            other += offsets[m + 1] - offsets[m] != width
        if other == 0:
            return e1
    eb = e
    while eb < e1 and offsets[eb + 1] - offsets[eb] == width:
        eb += 1
    return eb


@njit(cache=True, fastmath=_CONTRACT, error_model="numpy")
def _squares_2d(ea, eb, base, entry_force, q, k, elem_energy):
    """Forces and energies of the 4-vertex 2D elements ``ea <= e < eb`` (entries from
    ``base``) whose positions :func:`_gather_rows` put into ``entry_force``, as
    :func:`element_range_2d` without damping, volume, plasticity or a fixed rotation.
    Returns the number of degenerate elements (undefined angle), each marked with
    ``elem_energy = -1``."""
    if entry_force.shape[1] != 2 or q.shape[1] != 2:
        return -1
    f = entry_force[base:]
    qq = q[base:]
    kk = k[ea:]
    en = elem_energy[ea:]
    bad = 0
    for m in range(eb - ea):
        j = 4 * m
        x0 = f[j, 0]
        y0 = f[j, 1]
        x1 = f[j + 1, 0]
        y1 = f[j + 1, 1]
        x2 = f[j + 2, 0]
        y2 = f[j + 2, 1]
        x3 = f[j + 3, 0]
        y3 = f[j + 3, 1]
        cx = 0.0
        cx += x0
        cx += x1
        cx += x2
        cx += x3
        cy = 0.0
        cy += y0
        cy += y1
        cy += y2
        cy += y3
        cx *= 0.25
        cy *= 0.25
        p0x = x0 - cx
        p0y = y0 - cy
        p1x = x1 - cx
        p1y = y1 - cy
        p2x = x2 - cx
        p2y = y2 - cy
        p3x = x3 - cx
        p3y = y3 - cy
        q00 = qq[j, 0]
        q01 = qq[j, 1]
        q10 = qq[j + 1, 0]
        q11 = qq[j + 1, 1]
        q20 = qq[j + 2, 0]
        q21 = qq[j + 2, 1]
        q30 = qq[j + 3, 0]
        q31 = qq[j + 3, 1]
        a00 = 0.0
        a01 = 0.0
        a10 = 0.0
        a11 = 0.0
        scale = 0.0
        a00 += p0x * q00
        a01 += p0x * q01
        a10 += p0y * q00
        a11 += p0y * q01
        scale += q00 * q00 + q01 * q01 + p0x * p0x + p0y * p0y
        a00 += p1x * q10
        a01 += p1x * q11
        a10 += p1y * q10
        a11 += p1y * q11
        scale += q10 * q10 + q11 * q11 + p1x * p1x + p1y * p1y
        a00 += p2x * q20
        a01 += p2x * q21
        a10 += p2y * q20
        a11 += p2y * q21
        scale += q20 * q20 + q21 * q21 + p2x * p2x + p2y * p2y
        a00 += p3x * q30
        a01 += p3x * q31
        a10 += p3y * q30
        a11 += p3y * q31
        scale += q30 * q30 + q31 * q31 + p3x * p3x + p3y * p3y
        s_ = a10 - a01
        c_ = a00 + a11
        r_ = math.sqrt(s_ * s_ + c_ * c_)
        degenerate = r_ <= _ANGLE_EPS * scale
        bad += degenerate
        cs = c_ / r_
        sn = s_ / r_
        m01 = -sn
        ke = kk[m]
        energy = 0.0
        dx = cs * q00 + m01 * q01 - p0x
        dy = sn * q00 + cs * q01 - p0y
        f[j, 0] = ke * dx
        f[j, 1] = ke * dy
        energy += dx * dx + dy * dy
        dx = cs * q10 + m01 * q11 - p1x
        dy = sn * q10 + cs * q11 - p1y
        f[j + 1, 0] = ke * dx
        f[j + 1, 1] = ke * dy
        energy += dx * dx + dy * dy
        dx = cs * q20 + m01 * q21 - p2x
        dy = sn * q20 + cs * q21 - p2y
        f[j + 2, 0] = ke * dx
        f[j + 2, 1] = ke * dy
        energy += dx * dx + dy * dy
        dx = cs * q30 + m01 * q31 - p3x
        dy = sn * q30 + cs * q31 - p3y
        f[j + 3, 0] = ke * dx
        f[j + 3, 1] = ke * dy
        energy += dx * dx + dy * dy
        en[m] = -1.0 if degenerate else energy * (0.5 * ke)
    return bad


@njit(cache=True, fastmath=_CONTRACT, error_model="numpy")
def element_range_2d(e0, e1, x, v, offsets, verts, q, q0, k, mass_share, rest_det, rot,
                     entry_force, elem_energy, damping, volume_stiffness, plastic,
                     yield_strain, creep_dt, cap, store_angle, fixed_rotation,
                     element_body=None, body_tangled=None):
    """Goals and forces of the 2D elements ``e0 <= e < e1``.

    Writes ``entry_force (nnz, d)`` (elastic ``k_e (g_i - x_i)`` minus the damping of
    non-rigid motion ``damping * mass_share_e * (v_i - v_cm - ω × p_i)``) and
    ``elem_energy (E,)``; updates ``rot (E, r)`` (the warm start) and, when
    ``plastic``, creeps ``q`` toward ``Rᵀ p`` by ``creep_dt * (1 - yield/strain)``
    for elements whose strain exceeds ``yield_strain``, within ``cap``.
    ``volume_stiffness`` (>= 0; 0: off; the world's ``volume_stiffness``) adds the
    volume energy ``½ κ_e (det F_e - 1)²`` with ``κ_e = volume_stiffness · k_e Σ|q|²``
    and its force ``-κ_e (J - 1) cof(F) S⁻¹ q_i`` (see :func:`volume_fit_2d`) to
    ``elem_energy`` and ``entry_force``.

    ``store_angle``: write the angle θ = atan2(...) into ``rot``. The force itself
    uses ``(cos θ, sin θ)`` straight from ``A`` (one sqrt instead of atan2, cos and
    sin); θ is only needed as the state (and as the fallback of a degenerate element,
    where every angle is equally optimal), so a sub-step loop may store it on its
    last sub-step only. ``fixed_rotation``: use the stored ``rot[e]`` as the element's
    rotation instead of fitting it (the world's *tangled* state, in which every
    element has the one rotation of
    :func:`gradelastic_env.sim.tangled.shared_rotations`); there, an element of a
    tangled body (``body_tangled[element_body[e]]``, when given) does not creep.
    """
    has_damp = damping > 0.0
    # Runs of 4-vertex elements go to the block kernel when it does the same work
    # (it does not store the angle: the last sub-step of a control step is scalar).
    blocks = not (has_damp or volume_stiffness > 0.0 or plastic or fixed_rotation
                  or store_angle)
    run_end = e0  # elements below it were done by the block kernel...
    redo = False  # ... and some of them are marked for the scalar kernel
    scan_from = e0  # where the next run of 4-vertex elements is looked for
    e = e0 - 1
    while e + 1 < e1:
        e += 1
        if blocks and e >= scan_from and offsets[e + 1] - offsets[e] == 4:
            eb = _run_end(e, e1, offsets, 4, e == e0)
            scan_from = max(eb, e + 1)
            if eb - e >= _MIN_RUN:
                _gather_rows(offsets[e], offsets[eb], x, verts, entry_force)
                bad = _squares_2d(e, eb, offsets[e], entry_force, q, k, elem_energy)
                if bad >= 0:
                    run_end = eb
                    redo = bad > 0
        if e < run_end:
            if not redo:
                e = run_end - 1
                continue
            if elem_energy[e] >= 0.0:
                continue
        o0 = offsets[e]
        o1 = offsets[e + 1]
        inv_n = 1.0 / (o1 - o0)
        cx = 0.0
        cy = 0.0
        vx = 0.0
        vy = 0.0
        for j in range(o0, o1):
            i = verts[j]
            cx += x[i, 0]
            cy += x[i, 1]
            if has_damp:
                vx += v[i, 0]
                vy += v[i, 1]
        cx *= inv_n
        cy *= inv_n
        vx *= inv_n
        vy *= inv_n
        a00 = a01 = a10 = a11 = 0.0
        scale = 0.0
        ang = 0.0
        inertia = 0.0
        for j in range(o0, o1):
            i = verts[j]
            px = x[i, 0] - cx
            py = x[i, 1] - cy
            q0j = q[j, 0]
            q1j = q[j, 1]
            a00 += px * q0j
            a01 += px * q1j
            a10 += py * q0j
            a11 += py * q1j
            scale += q0j * q0j + q1j * q1j + px * px + py * py
            if has_damp:
                ang += px * (v[i, 1] - vy) - py * (v[i, 0] - vx)
                inertia += px * px + py * py
            # p_j kept in the entry's force slot until the force overwrites it
            entry_force[j, 0] = px
            entry_force[j, 1] = py
        # rotation_2d, with cos/sin of atan2(s, c) as c/r, s/r
        s_ = a10 - a01
        c_ = a00 + a11
        r_ = math.sqrt(s_ * s_ + c_ * c_)
        if fixed_rotation or r_ <= _ANGLE_EPS * scale:
            theta = rot[e, 0]
            cs = math.cos(theta)
            sn = math.sin(theta)
        else:
            cs = c_ / r_
            sn = s_ / r_
            if store_angle:
                rot[e, 0] = math.atan2(s_, c_)
        # Goal map M (g_i = c + M q_i): the rotation.
        m00 = cs
        m01 = -sn
        m10 = sn
        m11 = cs
        ke = k[e]
        energy = 0.0
        if has_damp:
            # Project the velocities on the element's rigid motion v_cm + ω × p and
            # damp only the rest, so translation and spin are not slowed down.
            om = ang / inertia if inertia > 0.0 else 0.0
            c = damping * mass_share[e]
            for j in range(o0, o1):
                i = verts[j]
                px = entry_force[j, 0]
                py = entry_force[j, 1]
                dx = m00 * q[j, 0] + m01 * q[j, 1] - px
                dy = m10 * q[j, 0] + m11 * q[j, 1] - py
                entry_force[j, 0] = ke * dx - c * (v[i, 0] - vx + om * py)
                entry_force[j, 1] = ke * dy - c * (v[i, 1] - vy - om * px)
                energy += dx * dx + dy * dy
        else:
            for j in range(o0, o1):
                px = entry_force[j, 0]
                py = entry_force[j, 1]
                dx = m00 * q[j, 0] + m01 * q[j, 1] - px
                dy = m10 * q[j, 0] + m11 * q[j, 1] - py
                entry_force[j, 0] = ke * dx
                entry_force[j, 1] = ke * dy
                energy += dx * dx + dy * dy
        elem_energy[e] = energy * (0.5 * ke)
        if volume_stiffness > 0.0:
            # The volume energy ½ κ (J - 1)² (an energy of x: f = -∇E_v, so it cannot
            # inject energy the way a goal blend does); added after the rotation's
            # forces, so that with it off every bit is as without it.
            s00 = s01 = s11 = 0.0
            for j in range(o0, o1):
                s00 += q[j, 0] * q[j, 0]
                s01 += q[j, 0] * q[j, 1]
                s11 += q[j, 1] * q[j, 1]
            ok, jac, g00, g01, g10, g11 = volume_fit_2d(a00, a01, a10, a11, s00, s01, s11)
            if ok:
                kappa = volume_stiffness * ke * (s00 + s11)
                dj = jac - 1.0
                w = -kappa * dj
                for j in range(o0, o1):
                    entry_force[j, 0] += w * (g00 * q[j, 0] + g01 * q[j, 1])
                    entry_force[j, 1] += w * (g10 * q[j, 0] + g11 * q[j, 1])
                elem_energy[e] += 0.5 * kappa * dj * dj
        if plastic and not (fixed_rotation and element_body is not None
                            and body_tangled[element_body[e]] != 0):
            # Strain = RMS deviation of the unrotated shape from the rest shape.
            dev = 0.0
            qq = 0.0
            for j in range(o0, o1):
                i = verts[j]
                px = x[i, 0] - cx
                py = x[i, 1] - cy
                ux = cs * px + sn * py - q[j, 0]  # (Rᵀ p - q)
                uy = -sn * px + cs * py - q[j, 1]
                dev += ux * ux + uy * uy
                qq += q[j, 0] * q[j, 0] + q[j, 1] * q[j, 1]
            strain = math.sqrt(dev / qq)
            if strain > yield_strain:
                alpha = creep_dt * (1.0 - yield_strain / strain)
                if alpha > 1.0:
                    alpha = 1.0
                # Creep toward the affine part of Rᵀ p (see affine_creep_2d: q stays a
                # linear image of q0, whose area det Σ q qᵀ measures exactly). A is of
                # the q the creep starts from (nothing has changed q since).
                s00 = s01 = s11 = 0.0
                for j in range(o0, o1):
                    s00 += q[j, 0] * q[j, 0]
                    s01 += q[j, 0] * q[j, 1]
                    s11 += q[j, 1] * q[j, 1]
                ok, m00, m01, m11 = affine_creep_2d(a00, a01, a10, a11, s00, s01, s11, cs,
                                                    sn, alpha)
                if ok:
                    for j in range(o0, o1):
                        q0j = q[j, 0]
                        q1j = q[j, 1]
                        q[j, 0] = m00 * q0j + m01 * q1j
                        q[j, 1] = m01 * q0j + m11 * q1j
                # Cap: sqrt(Σ|q - q0|² / Σ|q0|²) <= cap (the change is scaled back onto
                # the cap). Volume: q scaled so det Σ q qᵀ equals the rest value, which
                # keeps the rest area exactly for an affine creep. Σ q stays zero.
                dev = 0.0
                ref = 0.0
                for j in range(o0, o1):
                    u0 = q[j, 0] - q0[j, 0]
                    u1 = q[j, 1] - q0[j, 1]
                    dev += u0 * u0
                    ref += q0[j, 0] * q0[j, 0]
                    dev += u1 * u1
                    ref += q0[j, 1] * q0[j, 1]
                if dev > cap * cap * ref:
                    s = cap * math.sqrt(ref / dev)
                    for j in range(o0, o1):
                        q[j, 0] = q0[j, 0] + s * (q[j, 0] - q0[j, 0])
                        q[j, 1] = q0[j, 1] + s * (q[j, 1] - q0[j, 1])
                s00 = s01 = s11 = 0.0
                for j in range(o0, o1):
                    s00 += q[j, 0] * q[j, 0]
                    s01 += q[j, 0] * q[j, 1]
                    s11 += q[j, 1] * q[j, 1]
                det = s00 * s11 - s01 * s01
                rd = rest_det[e]
                if det > 0.0 and rd > 0.0:
                    s = (rd / det) ** 0.25
                    for j in range(o0, o1):
                        q[j, 0] *= s
                        q[j, 1] *= s



@njit(cache=True, fastmath=_CONTRACT, error_model="numpy", inline="always")
def _slot_sum(ff, t, cx, cy, cz):
    """``c += x`` for the slot whose position is at ``ff[t:t+3]`` (inlined, so that
    the block kernel's slots are written out)."""
    return cx + ff[t], cy + ff[t + 1], cz + ff[t + 2]


@njit(cache=True, fastmath=_CONTRACT, error_model="numpy", inline="always")
def _slot_fit(ff, qf, t, cx, cy, cz, a00, a01, a02, a10, a11, a12, a20, a21, a22):
    """``A += p qᵀ`` for the slot at ``t`` (``p = x - c``; ``q`` at ``qf[t:t+3]``)."""
    px = ff[t] - cx
    py = ff[t + 1] - cy
    pz = ff[t + 2] - cz
    q0j = qf[t]
    q1j = qf[t + 1]
    q2j = qf[t + 2]
    return (a00 + px * q0j, a01 + px * q1j, a02 + px * q2j,
            a10 + py * q0j, a11 + py * q1j, a12 + py * q2j,
            a20 + pz * q0j, a21 + pz * q1j, a22 + pz * q2j)


@njit(cache=True, fastmath=_CONTRACT, error_model="numpy", inline="always")
def _slot_force(ff, qf, t, cx, cy, cz, m00, m01, m02, m10, m11, m12, m20, m21, m22, ke,
                energy):
    """The slot's force ``k (R q - p)`` over its position at ``ff[t:t+3]``; returns
    ``energy`` plus its ``|R q - p|²``."""
    px = ff[t] - cx
    py = ff[t + 1] - cy
    pz = ff[t + 2] - cz
    q0j = qf[t]
    q1j = qf[t + 1]
    q2j = qf[t + 2]
    dx = m00 * q0j + m01 * q1j + m02 * q2j - px
    dy = m10 * q0j + m11 * q1j + m12 * q2j - py
    dz = m20 * q0j + m21 * q1j + m22 * q2j - pz
    ff[t] = ke * dx
    ff[t + 1] = ke * dy
    ff[t + 2] = ke * dz
    return energy + (dx * dx + dy * dy + dz * dz)


@njit(cache=True, fastmath=_CONTRACT, error_model="numpy", inline="always")
def _centre_8(ff, b):
    """The mean of the 8 positions at ``ff[b:b+24]``, summed in slot order."""
    cx = 0.0
    cy = 0.0
    cz = 0.0
    cx, cy, cz = _slot_sum(ff, b + 0, cx, cy, cz)
    cx, cy, cz = _slot_sum(ff, b + 3, cx, cy, cz)
    cx, cy, cz = _slot_sum(ff, b + 6, cx, cy, cz)
    cx, cy, cz = _slot_sum(ff, b + 9, cx, cy, cz)
    cx, cy, cz = _slot_sum(ff, b + 12, cx, cy, cz)
    cx, cy, cz = _slot_sum(ff, b + 15, cx, cy, cz)
    cx, cy, cz = _slot_sum(ff, b + 18, cx, cy, cz)
    cx, cy, cz = _slot_sum(ff, b + 21, cx, cy, cz)
    return cx * 0.125, cy * 0.125, cz * 0.125


# Scratch layout of a 3D block element's 24 entry numbers ff[b:b+24] while its rotation
# is solved: A (0-8), ε (9), q (10-13), ω (14-16), |ω|² (17), the half turn
# (cos h, sin(h)/|ω|) (18-19) and the state (20).
_S_EPS, _S_Q, _S_W, _S_A2, _S_DW, _S_STATE = 9, 10, 14, 17, 18, 20
# States: turning, converged, stopped unconverged (NaN), waiting for cos/sin
_TURNING, _CONVERGED, _FAILED, _WAITING = 0.0, 1.0, 2.0, 3.0

# Rotation evaluations a 3D block lane takes (a warm-started solve needs three: two
# Newton turns and the check that the next one is below tol).
_BLOCK_ITERATIONS = 3


@njit(cache=True, fastmath=_CONTRACT, error_model="numpy")
def _cubes_fit(n, ff, qf, rf):
    """Block phase 1: centre and ``A`` of each element from its positions, then ``A``,
    the warm start and the state into its rows (flat views from the run's start)."""
    for m in range(n):
        b = 24 * m
        cx, cy, cz = _centre_8(ff, b)
        a00 = a01 = a02 = a10 = a11 = a12 = a20 = a21 = a22 = 0.0
        (a00, a01, a02, a10, a11, a12, a20, a21, a22) = _slot_fit(
            ff, qf, b + 0, cx, cy, cz, a00, a01, a02, a10, a11, a12, a20, a21, a22)
        (a00, a01, a02, a10, a11, a12, a20, a21, a22) = _slot_fit(
            ff, qf, b + 3, cx, cy, cz, a00, a01, a02, a10, a11, a12, a20, a21, a22)
        (a00, a01, a02, a10, a11, a12, a20, a21, a22) = _slot_fit(
            ff, qf, b + 6, cx, cy, cz, a00, a01, a02, a10, a11, a12, a20, a21, a22)
        (a00, a01, a02, a10, a11, a12, a20, a21, a22) = _slot_fit(
            ff, qf, b + 9, cx, cy, cz, a00, a01, a02, a10, a11, a12, a20, a21, a22)
        (a00, a01, a02, a10, a11, a12, a20, a21, a22) = _slot_fit(
            ff, qf, b + 12, cx, cy, cz, a00, a01, a02, a10, a11, a12, a20, a21, a22)
        (a00, a01, a02, a10, a11, a12, a20, a21, a22) = _slot_fit(
            ff, qf, b + 15, cx, cy, cz, a00, a01, a02, a10, a11, a12, a20, a21, a22)
        (a00, a01, a02, a10, a11, a12, a20, a21, a22) = _slot_fit(
            ff, qf, b + 18, cx, cy, cz, a00, a01, a02, a10, a11, a12, a20, a21, a22)
        (a00, a01, a02, a10, a11, a12, a20, a21, a22) = _slot_fit(
            ff, qf, b + 21, cx, cy, cz, a00, a01, a02, a10, a11, a12, a20, a21, a22)
        ff[b] = a00
        ff[b + 1] = a01
        ff[b + 2] = a02
        ff[b + 3] = a10
        ff[b + 4] = a11
        ff[b + 5] = a12
        ff[b + 6] = a20
        ff[b + 7] = a21
        ff[b + 8] = a22
        r = 4 * m
        ff[b + _S_Q] = rf[r]
        ff[b + _S_Q + 1] = rf[r + 1]
        ff[b + _S_Q + 2] = rf[r + 2]
        ff[b + _S_Q + 3] = rf[r + 3]
        ff[b + _S_STATE] = _TURNING


@njit(cache=True, fastmath=False, error_model="numpy")
def _cubes_solve(n, ff, rf, en, tol):
    """Block phase 2: the rotations (without FMA contraction, as
    :func:`extract_rotation_3d_converged`: every operation rounds alone, so the
    vectorised lanes and the scalar solve agree to the bit whatever LLVM fuses or
    shares). Writes the converged rotations into ``rf``, ``en`` 0 for them and -1 for
    the others; returns the number of the others."""
    tol2 = tol * tol
    for m in range(n):
        b = 24 * m
        ff[b + _S_EPS] = 1e-9 * (abs(ff[b]) + abs(ff[b + 1]) + abs(ff[b + 2]) + abs(ff[b + 3])
                                 + abs(ff[b + 4]) + abs(ff[b + 5]) + abs(ff[b + 6])
                                 + abs(ff[b + 7]) + abs(ff[b + 8])) + 1e-300
    for it in range(_BLOCK_ITERATIONS):
        waiting = 0
        for m in range(n):
            b = 24 * m
            state = ff[b + _S_STATE]
            qw = ff[b + _S_Q]
            qx = ff[b + _S_Q + 1]
            qy = ff[b + _S_Q + 2]
            qz = ff[b + _S_Q + 3]
            if it > 0 and state == _TURNING:  # the last evaluation's turn
                dw = ff[b + _S_DW]
                sh = ff[b + _S_DW + 1]
                dx = ff[b + _S_W] * sh
                dy = ff[b + _S_W + 1] * sh
                dz = ff[b + _S_W + 2] * sh
                nw = dw * qw - dx * qx - dy * qy - dz * qz
                nx = dw * qx + dx * qw + dy * qz - dz * qy
                ny = dw * qy - dx * qz + dy * qw + dz * qx
                nz = dw * qz + dx * qy - dy * qx + dz * qw
                qw, qx, qy, qz = nw, nx, ny, nz
                ff[b + _S_Q] = qw
                ff[b + _S_Q + 1] = qx
                ff[b + _S_Q + 2] = qy
                ff[b + _S_Q + 3] = qz
            wx, wy, wz, angle2 = _turn_rate(ff[b], ff[b + 1], ff[b + 2], ff[b + 3], ff[b + 4],
                                            ff[b + 5], ff[b + 6], ff[b + 7], ff[b + 8],
                                            ff[b + _S_EPS], qw, qx, qy, qz)
            h2 = 0.25 * angle2
            stop = not angle2 >= tol2
            trig = not stop and not h2 < 1e-4
            if state == _TURNING:
                ff[b + _S_W] = wx
                ff[b + _S_W + 1] = wy
                ff[b + _S_W + 2] = wz
                ff[b + _S_A2] = angle2
                ff[b + _S_DW] = 1.0 - h2 * 0.5 * (1.0 - h2 * _C12 * (1.0 - h2 * _C30))
                ff[b + _S_DW + 1] = 0.5 * (1.0 - h2 * _C6 * (1.0 - h2 * _C20 * (1.0 - h2 * _C42)))
                ff[b + _S_STATE] = ((_CONVERGED if angle2 < tol2 else _FAILED) if stop
                                    else (_WAITING if trig else _TURNING))
                waiting += trig
        if waiting > 0:  # the large turns take cos/sin, as the scalar solve does
            for m in range(n):
                b = 24 * m
                if ff[b + _S_STATE] == _WAITING:
                    angle = math.sqrt(ff[b + _S_A2])
                    h = 0.5 * angle
                    ff[b + _S_DW] = math.cos(h)
                    ff[b + _S_DW + 1] = math.sin(h) / angle
                    ff[b + _S_STATE] = _TURNING
    bad = 0
    for m in range(n):
        b = 24 * m
        done = ff[b + _S_STATE] == _CONVERGED
        bad += not done
        qw = ff[b + _S_Q]
        qx = ff[b + _S_Q + 1]
        qy = ff[b + _S_Q + 2]
        qz = ff[b + _S_Q + 3]
        inv_norm = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        r = 4 * m
        if done:
            rf[r] = qw * inv_norm
            rf[r + 1] = qx * inv_norm
            rf[r + 2] = qy * inv_norm
            rf[r + 3] = qz * inv_norm
        en[m] = 0.0 if done else -1.0
    return bad


@njit(cache=True, fastmath=_CONTRACT, error_model="numpy")
def _cubes_forces(n, ff, qf, rf, kk, en):
    """Block phase 3: forces and energies from the positions (copied again into the
    rows) and the rotations."""
    for m in range(n):
        b = 24 * m
        r = 4 * m
        cx, cy, cz = _centre_8(ff, b)
        m00, m01, m02, m10, m11, m12, m20, m21, m22 = quat_to_matrix(rf[r], rf[r + 1],
                                                                     rf[r + 2], rf[r + 3])
        ke = kk[m]
        energy = 0.0
        energy = _slot_force(ff, qf, b + 0, cx, cy, cz, m00, m01, m02, m10, m11, m12, m20,
                             m21, m22, ke, energy)
        energy = _slot_force(ff, qf, b + 3, cx, cy, cz, m00, m01, m02, m10, m11, m12, m20,
                             m21, m22, ke, energy)
        energy = _slot_force(ff, qf, b + 6, cx, cy, cz, m00, m01, m02, m10, m11, m12, m20,
                             m21, m22, ke, energy)
        energy = _slot_force(ff, qf, b + 9, cx, cy, cz, m00, m01, m02, m10, m11, m12, m20,
                             m21, m22, ke, energy)
        energy = _slot_force(ff, qf, b + 12, cx, cy, cz, m00, m01, m02, m10, m11, m12, m20,
                             m21, m22, ke, energy)
        energy = _slot_force(ff, qf, b + 15, cx, cy, cz, m00, m01, m02, m10, m11, m12, m20,
                             m21, m22, ke, energy)
        energy = _slot_force(ff, qf, b + 18, cx, cy, cz, m00, m01, m02, m10, m11, m12, m20,
                             m21, m22, ke, energy)
        energy = _slot_force(ff, qf, b + 21, cx, cy, cz, m00, m01, m02, m10, m11, m12, m20,
                             m21, m22, ke, energy)
        if en[m] == 0.0:
            en[m] = energy * (0.5 * ke)


@njit(cache=True, error_model="numpy")
def _cubes_3d(ea, eb, base, x, verts, entry_force, q, k, rot, elem_energy, tol):
    """Forces, energies and rotations of the 8-vertex 3D elements ``ea <= e < eb``
    (entries from ``base``), as :func:`element_range_3d` without damping, volume,
    plasticity or a fixed rotation, for an iteration cap of at least
    ``_BLOCK_ITERATIONS``.

    Phases, each one loop over the run's elements: the positions are copied into the
    run's ``entry_force`` rows; centre, ``A`` and ε (vectorised), which with the warm
    start and the solve's state then take the element's rows (``_S_*``);
    ``_BLOCK_ITERATIONS`` times the turn of :func:`extract_rotation_3d_converged`
    (vectorised, a lane's update masked once it has stopped; a turn too large for the
    series gets its cos/sin in a scalar loop over those lanes only); the normalised
    rotation; the positions copied again and the forces (vectorised). An element
    whose solve needs more evaluations or stops unconverged (NaN) is left to the
    scalar kernel: energy -1, rotation untouched. Returns their number."""
    if (x.shape[1] != 3 or entry_force.shape[1] != 3 or q.shape[1] != 3
            or rot.shape[1] != 4):
        return -1
    n = eb - ea
    ff = entry_force.reshape(-1)[3 * base:]
    qf = q.reshape(-1)[3 * base:]
    rf = rot.reshape(-1)[4 * ea:]
    en = elem_energy[ea:]
    _gather_rows(base, base + 8 * n, x, verts, entry_force)
    _cubes_fit(n, ff, qf, rf)
    bad = _cubes_solve(n, ff, rf, en, tol)
    _gather_rows(base, base + 8 * n, x, verts, entry_force)
    _cubes_forces(n, ff, qf, rf, k[ea:], en)
    return bad


@njit(cache=True, fastmath=_CONTRACT, error_model="numpy")
def element_range_3d(e0, e1, x, v, offsets, verts, q, q0, k, mass_share, rest_det, rot,
                     entry_force, elem_energy, cap_hits, damping, volume_stiffness,
                     plastic, yield_strain, creep_dt, cap, max_iter, tol, fixed_rotation,
                     element_body=None, body_tangled=None):
    """Goals and forces of the 3D elements ``e0 <= e < e1`` (as :func:`element_range_2d`;
    ``fixed_rotation``, ``element_body`` and ``body_tangled`` as in
    :func:`element_range_2d`).

    Each element's rotation is iterated from its warm start until the update angle
    is below ``tol`` or ``max_iter`` iterations ran; ``cap_hits (E,)`` (int) counts,
    per element, the calls that hit ``max_iter`` without converging (not counted with
    ``fixed_rotation``, which does not iterate). Each element writes only its own
    entry, so the count is race-free in the ``prange`` passes."""
    has_damp = damping > 0.0
    # Runs of 8-vertex elements go to the block kernel when it does the same work.
    blocks = not (has_damp or volume_stiffness > 0.0 or plastic or fixed_rotation
                  or max_iter < _BLOCK_ITERATIONS)
    run_end = e0  # elements below it were done by the block kernel...
    redo = False  # ... and some of them are marked for the scalar kernel
    scan_from = e0  # where the next run of 8-vertex elements is looked for
    e = e0 - 1
    while e + 1 < e1:
        e += 1
        if blocks and e >= scan_from and offsets[e + 1] - offsets[e] == 8:
            eb = _run_end(e, e1, offsets, 8, e == e0)
            scan_from = max(eb, e + 1)
            if eb - e >= _MIN_RUN:
                bad = _cubes_3d(e, eb, offsets[e], x, verts, entry_force, q, k, rot,
                                elem_energy, tol)
                if bad >= 0:
                    run_end = eb
                    redo = bad > 0
        if e < run_end:
            if not redo:
                e = run_end - 1
                continue
            if elem_energy[e] >= 0.0:
                continue
        o0 = offsets[e]
        o1 = offsets[e + 1]
        inv_n = 1.0 / (o1 - o0)
        cx = cy = cz = 0.0
        vx = vy = vz = 0.0
        for j in range(o0, o1):
            i = verts[j]
            cx += x[i, 0]
            cy += x[i, 1]
            cz += x[i, 2]
            if has_damp:
                vx += v[i, 0]
                vy += v[i, 1]
                vz += v[i, 2]
        cx *= inv_n
        cy *= inv_n
        cz *= inv_n
        vx *= inv_n
        vy *= inv_n
        vz *= inv_n
        a00 = a01 = a02 = a10 = a11 = a12 = a20 = a21 = a22 = 0.0
        # angular momentum L = Σ p × (v - v_cm) and inertia I = Σ (|p|² 1 - p pᵀ)
        lx = ly = lz = 0.0
        i00 = i01 = i02 = i11 = i12 = i22 = 0.0
        for j in range(o0, o1):
            i = verts[j]
            px = x[i, 0] - cx
            py = x[i, 1] - cy
            pz = x[i, 2] - cz
            q0j = q[j, 0]
            q1j = q[j, 1]
            q2j = q[j, 2]
            a00 += px * q0j
            a01 += px * q1j
            a02 += px * q2j
            a10 += py * q0j
            a11 += py * q1j
            a12 += py * q2j
            a20 += pz * q0j
            a21 += pz * q1j
            a22 += pz * q2j
            if has_damp:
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
            # p_j kept in the entry's force slot until the force overwrites it
            entry_force[j, 0] = px
            entry_force[j, 1] = py
            entry_force[j, 2] = pz
        qw, qx, qy, qz, converged = extract_rotation_3d_converged(
            a00, a01, a02, a10, a11, a12, a20, a21, a22, rot[e, 0], rot[e, 1], rot[e, 2],
            rot[e, 3], 0 if fixed_rotation else max_iter, tol)
        if not (converged or fixed_rotation):
            cap_hits[e] += 1
        rot[e, 0] = qw
        rot[e, 1] = qx
        rot[e, 2] = qy
        rot[e, 3] = qz
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = quat_to_matrix(qw, qx, qy, qz)
        m00, m01, m02, m10, m11, m12, m20, m21, m22 = (r00, r01, r02, r10, r11, r12,
                                                       r20, r21, r22)
        ke = k[e]
        energy = 0.0
        if has_damp:
            wx, wy, wz = angular_velocity_3d(i00, i01, i02, i11, i12, i22, lx, ly, lz)
            c = damping * mass_share[e]
            for j in range(o0, o1):
                i = verts[j]
                px = entry_force[j, 0]
                py = entry_force[j, 1]
                pz = entry_force[j, 2]
                q0j = q[j, 0]
                q1j = q[j, 1]
                q2j = q[j, 2]
                dx = m00 * q0j + m01 * q1j + m02 * q2j - px
                dy = m10 * q0j + m11 * q1j + m12 * q2j - py
                dz = m20 * q0j + m21 * q1j + m22 * q2j - pz
                entry_force[j, 0] = ke * dx - c * (v[i, 0] - vx - (wy * pz - wz * py))
                entry_force[j, 1] = ke * dy - c * (v[i, 1] - vy - (wz * px - wx * pz))
                entry_force[j, 2] = ke * dz - c * (v[i, 2] - vz - (wx * py - wy * px))
                energy += dx * dx + dy * dy + dz * dz
        else:
            for j in range(o0, o1):
                px = entry_force[j, 0]
                py = entry_force[j, 1]
                pz = entry_force[j, 2]
                q0j = q[j, 0]
                q1j = q[j, 1]
                q2j = q[j, 2]
                dx = m00 * q0j + m01 * q1j + m02 * q2j - px
                dy = m10 * q0j + m11 * q1j + m12 * q2j - py
                dz = m20 * q0j + m21 * q1j + m22 * q2j - pz
                entry_force[j, 0] = ke * dx
                entry_force[j, 1] = ke * dy
                entry_force[j, 2] = ke * dz
                energy += dx * dx + dy * dy + dz * dz
        elem_energy[e] = energy * (0.5 * ke)
        if volume_stiffness > 0.0:  # the volume energy, as in 2D
            s00 = s01 = s02 = s11 = s12 = s22 = 0.0
            for j in range(o0, o1):
                s00 += q[j, 0] * q[j, 0]
                s01 += q[j, 0] * q[j, 1]
                s02 += q[j, 0] * q[j, 2]
                s11 += q[j, 1] * q[j, 1]
                s12 += q[j, 1] * q[j, 2]
                s22 += q[j, 2] * q[j, 2]
            (ok, jac, g00, g01, g02, g10, g11, g12, g20, g21,
             g22) = volume_fit_3d(a00, a01, a02, a10, a11, a12, a20, a21, a22, s00, s01, s02,
                                  s11, s12, s22)
            if ok:
                kappa = volume_stiffness * ke * (s00 + s11 + s22)
                dj = jac - 1.0
                w = -kappa * dj
                for j in range(o0, o1):
                    q0j = q[j, 0]
                    q1j = q[j, 1]
                    q2j = q[j, 2]
                    entry_force[j, 0] += w * (g00 * q0j + g01 * q1j + g02 * q2j)
                    entry_force[j, 1] += w * (g10 * q0j + g11 * q1j + g12 * q2j)
                    entry_force[j, 2] += w * (g20 * q0j + g21 * q1j + g22 * q2j)
                elem_energy[e] += 0.5 * kappa * dj * dj
        if plastic and not (fixed_rotation and element_body is not None
                            and body_tangled[element_body[e]] != 0):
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
                # affine creep (affine_creep_3d), then cap and rest volume, as in 2D
                s00 = s01 = s02 = s11 = s12 = s22 = 0.0
                for j in range(o0, o1):
                    s00 += q[j, 0] * q[j, 0]
                    s01 += q[j, 0] * q[j, 1]
                    s02 += q[j, 0] * q[j, 2]
                    s11 += q[j, 1] * q[j, 1]
                    s12 += q[j, 1] * q[j, 2]
                    s22 += q[j, 2] * q[j, 2]
                ok, h00, h01, h02, h11, h12, h22 = affine_creep_3d(
                    a00, a01, a02, a10, a11, a12, a20, a21, a22, s00, s01, s02, s11, s12,
                    s22, r00, r01, r02, r10, r11, r12, r20, r21, r22, alpha)
                if ok:
                    for j in range(o0, o1):
                        q0j = q[j, 0]
                        q1j = q[j, 1]
                        q2j = q[j, 2]
                        q[j, 0] = h00 * q0j + h01 * q1j + h02 * q2j
                        q[j, 1] = h01 * q0j + h11 * q1j + h12 * q2j
                        q[j, 2] = h02 * q0j + h12 * q1j + h22 * q2j
                dev = 0.0
                ref = 0.0
                for j in range(o0, o1):
                    u0 = q[j, 0] - q0[j, 0]
                    u1 = q[j, 1] - q0[j, 1]
                    u2 = q[j, 2] - q0[j, 2]
                    dev += u0 * u0
                    ref += q0[j, 0] * q0[j, 0]
                    dev += u1 * u1
                    ref += q0[j, 1] * q0[j, 1]
                    dev += u2 * u2
                    ref += q0[j, 2] * q0[j, 2]
                if dev > cap * cap * ref:
                    s = cap * math.sqrt(ref / dev)
                    for j in range(o0, o1):
                        q[j, 0] = q0[j, 0] + s * (q[j, 0] - q0[j, 0])
                        q[j, 1] = q0[j, 1] + s * (q[j, 1] - q0[j, 1])
                        q[j, 2] = q0[j, 2] + s * (q[j, 2] - q0[j, 2])
                s00 = s01 = s02 = s11 = s12 = s22 = 0.0
                for j in range(o0, o1):
                    s00 += q[j, 0] * q[j, 0]
                    s01 += q[j, 0] * q[j, 1]
                    s02 += q[j, 0] * q[j, 2]
                    s11 += q[j, 1] * q[j, 1]
                    s12 += q[j, 1] * q[j, 2]
                    s22 += q[j, 2] * q[j, 2]
                det = (s00 * (s11 * s22 - s12 * s12) - s01 * (s01 * s22 - s12 * s02)
                       + s02 * (s01 * s12 - s11 * s02))
                rd = rest_det[e]
                if det > 0.0 and rd > 0.0:
                    s = (rd / det) ** (1.0 / 6.0)
                    for j in range(o0, o1):
                        q[j, 0] *= s
                        q[j, 1] *= s
                        q[j, 2] *= s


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
def n_chunks(n, threads):
    """Chunks a ``prange`` pass splits ``n`` items into: one per thread (numba
    schedules a ``prange`` statically, so more chunks would not balance better).
    ``threads`` comes from the caller (``numba.get_num_threads()`` in Python: called
    inside a kernel it would make the kernel uncacheable)."""
    return max(1, min(n, threads))


@njit(cache=True)
def sum_energy(elem_energy):
    """Serial sum of the per-element energies (same order on every path)."""
    total = 0.0
    for e in range(elem_energy.shape[0]):
        total += elem_energy[e]
    return total


@njit(cache=True)
def element_energy_range(e0, e1, x, offsets, verts, q, k, rot, rot_scratch, max_iter, tol,
                         elem_energy, fixed_rotation, volume_stiffness=0.0):
    """Elastic energy of the elements ``e0 <= e < e1`` into ``elem_energy`` (see
    :func:`element_energy`; only ``rot_scratch`` and ``elem_energy`` are written).
    ``fixed_rotation``: with the stored rotations ``rot`` as they are (not fitted);
    ``volume_stiffness``: with the volume energy ``½ κ_e (J_e - 1)²`` (as the element
    kernels)."""
    d = x.shape[1]
    for e in range(e0, e1):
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
            theta = rot[e, 0] if fixed_rotation else rotation_2d(a00, a01, a10, a11,
                                                                 rot[e, 0], scale)
            rot_scratch[e, 0] = theta
            cs = math.cos(theta)
            sn = math.sin(theta)
            s = 0.0
            for j in range(o0, o1):
                dx = cs * q[j, 0] - sn * q[j, 1] - (x[verts[j], 0] - c0)
                dy = sn * q[j, 0] + cs * q[j, 1] - (x[verts[j], 1] - c1)
                s += dx * dx + dy * dy
            ev = 0.0
            if volume_stiffness > 0.0:
                s00 = s01 = s11 = 0.0
                for j in range(o0, o1):
                    s00 += q[j, 0] * q[j, 0]
                    s01 += q[j, 0] * q[j, 1]
                    s11 += q[j, 1] * q[j, 1]
                ok, jac, _, _, _, _ = volume_fit_2d(a00, a01, a10, a11, s00, s01, s11)
                if ok:
                    ev = 0.5 * volume_stiffness * k[e] * (s00 + s11) * (jac - 1.0) ** 2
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
                                                 rot[e, 3],
                                                 0 if fixed_rotation else max_iter, tol)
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
            ev = 0.0
            if volume_stiffness > 0.0:
                s00 = s01 = s02 = s11 = s12 = s22 = 0.0
                for j in range(o0, o1):
                    s00 += q[j, 0] * q[j, 0]
                    s01 += q[j, 0] * q[j, 1]
                    s02 += q[j, 0] * q[j, 2]
                    s11 += q[j, 1] * q[j, 1]
                    s12 += q[j, 1] * q[j, 2]
                    s22 += q[j, 2] * q[j, 2]
                fit = volume_fit_3d(a00, a01, a02, a10, a11, a12, a20, a21, a22, s00, s01,
                                    s02, s11, s12, s22)
                if fit[0]:
                    ev = 0.5 * volume_stiffness * k[e] * (s00 + s11 + s22) * (fit[1] - 1.0) ** 2
        elem_energy[e] = 0.5 * k[e] * s
        if volume_stiffness > 0.0:
            elem_energy[e] += ev




@njit(cache=True)
def element_energy(x, offsets, verts, q, k, rot, rot_scratch, max_iter, tol,
                   fixed_rotation=False, volume_stiffness=0.0):
    """Elastic energy ``Σ_e k_e/2 Σ_i |x_i - g_i|²`` (plus, with ``volume_stiffness >
    0``, the volume energy ``Σ_e ½ κ_e (J_e - 1)²``) without touching any state
    (``fixed_rotation``: with the rotations ``rot`` as they are, not fitted).

    ``rot`` is only read (copied into the workspace ``rot_scratch (E, r)``, where the
    3D iteration is warm-started and converged), so calling it for a report does not
    change the trajectory. Summed in element order, like every pass. (Allocates its
    ``(E,)`` per-element energies: it is a report, not a sub-step kernel; the world's
    sub-step loops call :func:`element_energy_range` with their workspace.)
    """
    n = offsets.shape[0] - 1
    out = np.empty(n)
    element_energy_range(0, n, x, offsets, verts, q, k, rot, rot_scratch, max_iter, tol, out,
                         fixed_rotation, volume_stiffness)
    return sum_energy(out)


@njit(cache=True)
def rest_determinants(offsets, q):
    """``det Σ_i q_i q_iᵀ`` of every element, ``(E,)`` (plasticity's volume target)."""
    n = offsets.shape[0] - 1
    out = np.empty(n)
    for e in range(n):
        out[e] = _covariance_det(offsets[e], offsets[e + 1], q)
    return out


# ----------------------------------------------------------------------------------
# Tangled starts: one rotation shared by every element
# ----------------------------------------------------------------------------------
# A state placed from outside with elements inside out or collapsed (a mirrored,
# flat or scrambled start) can relax, when every element fits its own rotation, into
# a state that is a local minimum of the model's energy without being the rest
# shape: a coarse 3D ball (8 voxels across) settles twisted by ~150° from one side
# to the other, a 2D disk (16 across) half its size away from it. With one rotation
# R shared by all elements, the energy E(x) = min_R Σ_e k_e/2 Σ_j |p_j - R q_j|² has
# no such minimum: for the R of a local minimum x*, Σ_e k_e/2 Σ_j |p_j - R q_j|² is
# a convex quadratic in x with a local, hence global, minimum at x*, and its global
# minimum is 0 (the rest shape turned by R). The world runs a tangled start with the
# shared rotation until every element's own rotation agrees with it (World.tangled).


@njit(cache=True)
def _fit(x, verts, o0, o1, q):
    """``A = Σ_j p_j q_jᵀ`` of entries ``o0:o1`` (``p`` about their mean), as a 3x3
    tuple (the third row and column are 0 in 2D)."""
    d = x.shape[1]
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
    a00 = a01 = a02 = a10 = a11 = a12 = a20 = a21 = a22 = 0.0
    for j in range(o0, o1):
        p0 = x[verts[j], 0] - c0
        p1 = x[verts[j], 1] - c1
        a00 += p0 * q[j, 0]
        a01 += p0 * q[j, 1]
        a10 += p1 * q[j, 0]
        a11 += p1 * q[j, 1]
        if d == 3:
            p2 = x[verts[j], 2] - c2
            a02 += p0 * q[j, 2]
            a12 += p1 * q[j, 2]
            a20 += p2 * q[j, 0]
            a21 += p2 * q[j, 1]
            a22 += p2 * q[j, 2]
    return a00, a01, a02, a10, a11, a12, a20, a21, a22


# ----------------------------------------------------------------------------------
# Per-vertex gather + symplectic Euler + half-plane contact (written out per
# dimension, like the element loops)
# ----------------------------------------------------------------------------------


@njit(cache=True, fastmath=_CONTRACT, error_model="numpy")
def _free_vertices_2d(i0, i1, x, v, inv_mass, vinc_offsets, vinc, entry_force, dt):
    """:func:`vertex_range_2d` without gravity, table or half-planes (the same
    operations, without their tests per vertex)."""
    if x.shape[1] != 2 or v.shape[1] != 2 or entry_force.shape[1] != 2:
        return
    for i in range(i0, i1):
        im = inv_mass[i]
        vx = v[i, 0]
        vy = v[i, 1]
        if im > 0.0:
            fx = 0.0
            fy = 0.0
            j0 = vinc_offsets[i]
            j1 = vinc_offsets[i + 1]
            if j1 - j0 == 4:  # an inner vertex of a full-resolution mesh, written out
                a = vinc[j0]
                b = vinc[j0 + 1]
                c = vinc[j0 + 2]
                d = vinc[j0 + 3]
                fx += entry_force[a, 0]
                fy += entry_force[a, 1]
                fx += entry_force[b, 0]
                fy += entry_force[b, 1]
                fx += entry_force[c, 0]
                fy += entry_force[c, 1]
                fx += entry_force[d, 0]
                fy += entry_force[d, 1]
            else:
                for j in range(j0, j1):
                    jj = vinc[j]
                    fx += entry_force[jj, 0]
                    fy += entry_force[jj, 1]
            ax = fx * im
            ay = fy * im
            vx += dt * ax
            vy += dt * ay
        x[i, 0] = x[i, 0] + dt * vx
        x[i, 1] = x[i, 1] + dt * vy
        v[i, 0] = vx
        v[i, 1] = vy


@njit(cache=True, fastmath=_CONTRACT, error_model="numpy", inline="always")
def _add_row(a, j, fx, fy, fz):
    """``f + a[j]`` for a 3-vector ``f`` (inlined)."""
    return fx + a[j, 0], fy + a[j, 1], fz + a[j, 2]


@njit(cache=True, fastmath=_CONTRACT, error_model="numpy")
def _free_vertices_3d(i0, i1, x, v, inv_mass, vinc_offsets, vinc, entry_force, dt):
    """:func:`vertex_range_3d` without gravity, table or half-planes."""
    if x.shape[1] != 3 or v.shape[1] != 3 or entry_force.shape[1] != 3:
        return
    for i in range(i0, i1):
        im = inv_mass[i]
        vx = v[i, 0]
        vy = v[i, 1]
        vz = v[i, 2]
        if im > 0.0:
            fx = 0.0
            fy = 0.0
            fz = 0.0
            j0 = vinc_offsets[i]
            j1 = vinc_offsets[i + 1]
            if j1 - j0 == 8:  # an inner vertex of a full-resolution mesh, written out
                fx, fy, fz = _add_row(entry_force, vinc[j0], fx, fy, fz)
                fx, fy, fz = _add_row(entry_force, vinc[j0 + 1], fx, fy, fz)
                fx, fy, fz = _add_row(entry_force, vinc[j0 + 2], fx, fy, fz)
                fx, fy, fz = _add_row(entry_force, vinc[j0 + 3], fx, fy, fz)
                fx, fy, fz = _add_row(entry_force, vinc[j0 + 4], fx, fy, fz)
                fx, fy, fz = _add_row(entry_force, vinc[j0 + 5], fx, fy, fz)
                fx, fy, fz = _add_row(entry_force, vinc[j0 + 6], fx, fy, fz)
                fx, fy, fz = _add_row(entry_force, vinc[j0 + 7], fx, fy, fz)
            else:
                for j in range(j0, j1):
                    fx, fy, fz = _add_row(entry_force, vinc[j], fx, fy, fz)
            ax = fx * im
            ay = fy * im
            az = fz * im
            vx += dt * ax
            vy += dt * ay
            vz += dt * az
        x[i, 0] = x[i, 0] + dt * vx
        x[i, 1] = x[i, 1] + dt * vy
        x[i, 2] = x[i, 2] + dt * vz
        v[i, 0] = vx
        v[i, 1] = vy
        v[i, 2] = vz


@njit(cache=True, fastmath=_CONTRACT, error_model="numpy")
def vertex_range_2d(i0, i1, x, v, inv_mass, vinc_offsets, vinc, entry_force, gravity,
                    has_gravity, dt, table_drag, table_friction, plane_normal, plane_offset,
                    plane_friction):
    """Gather, integrate and collide the 2D vertices ``i0 <= i < i1``.

    ``f_i = Σ entry_force[vinc[j]]`` over the vertex's entries; ``v += dt (f/m + g)``,
    then table drag/friction, ``x += dt v``, then the half-plane contacts (``P`` may
    be 0: no loop). ``gravity (d,)`` is used only when ``has_gravity``; vertices with
    ``inv_mass == 0`` are kinematic (no force, no gravity)."""
    gx = gravity[0] if has_gravity else 0.0
    gy = gravity[1] if has_gravity else 0.0
    table = table_friction > 0.0 or table_drag > 0.0
    drag_factor = 1.0 / (1.0 + dt * table_drag)
    n_planes = plane_offset.shape[0]
    if not (has_gravity or table or n_planes > 0):
        _free_vertices_2d(i0, i1, x, v, inv_mass, vinc_offsets, vinc, entry_force, dt)
        return
    for i in range(i0, i1):
        im = inv_mass[i]
        vx = v[i, 0]
        vy = v[i, 1]
        if im > 0.0:
            fx = 0.0
            fy = 0.0
            for j in range(vinc_offsets[i], vinc_offsets[i + 1]):
                jj = vinc[j]
                fx += entry_force[jj, 0]
                fy += entry_force[jj, 1]
            ax = fx * im
            ay = fy * im
            if has_gravity:
                ax += gx
                ay += gy
            vx += dt * ax
            vy += dt * ay
            if table:
                # Table under a top-down scene: linear drag and Coulomb friction, both
                # applied implicitly (they can stop a vertex but never reverse it).
                speed = math.sqrt(vx * vx + vy * vy)
                factor = drag_factor
                if table_friction > 0.0 and speed > 0.0:
                    factor *= max(0.0, speed - dt * table_friction) / speed
                vx *= factor
                vy *= factor
        xx = x[i, 0] + dt * vx
        xy = x[i, 1] + dt * vy
        for p in range(n_planes):
            nx = plane_normal[p, 0]
            ny = plane_normal[p, 1]
            dist = -plane_offset[p] + nx * xx + ny * xy
            if dist < 0.0:
                # Project out of the half-plane, remove the approaching normal velocity
                # and let Coulomb friction take up to μ·|Δv_n| of the tangential speed.
                xx -= dist * nx
                xy -= dist * ny
                vn = nx * vx + ny * vy
                if vn < 0.0:
                    vx -= vn * nx
                    vy -= vn * ny
                    vt = math.sqrt(vx * vx + vy * vy)
                    if vt > 0.0:
                        keep = max(0.0, vt + plane_friction[p] * vn) / vt
                        vx *= keep
                        vy *= keep
        x[i, 0] = xx
        x[i, 1] = xy
        v[i, 0] = vx
        v[i, 1] = vy


@njit(cache=True, fastmath=_CONTRACT, error_model="numpy")
def vertex_range_3d(i0, i1, x, v, inv_mass, vinc_offsets, vinc, entry_force, gravity,
                    has_gravity, dt, table_drag, table_friction, plane_normal, plane_offset,
                    plane_friction):
    """Gather, integrate and collide the 3D vertices ``i0 <= i < i1`` (as
    :func:`vertex_range_2d`)."""
    gx = gravity[0] if has_gravity else 0.0
    gy = gravity[1] if has_gravity else 0.0
    gz = gravity[2] if has_gravity else 0.0
    table = table_friction > 0.0 or table_drag > 0.0
    drag_factor = 1.0 / (1.0 + dt * table_drag)
    n_planes = plane_offset.shape[0]
    if not (has_gravity or table or n_planes > 0):
        _free_vertices_3d(i0, i1, x, v, inv_mass, vinc_offsets, vinc, entry_force, dt)
        return
    for i in range(i0, i1):
        im = inv_mass[i]
        vx = v[i, 0]
        vy = v[i, 1]
        vz = v[i, 2]
        if im > 0.0:
            fx = 0.0
            fy = 0.0
            fz = 0.0
            for j in range(vinc_offsets[i], vinc_offsets[i + 1]):
                jj = vinc[j]
                fx += entry_force[jj, 0]
                fy += entry_force[jj, 1]
                fz += entry_force[jj, 2]
            ax = fx * im
            ay = fy * im
            az = fz * im
            if has_gravity:
                ax += gx
                ay += gy
                az += gz
            vx += dt * ax
            vy += dt * ay
            vz += dt * az
            if table:
                speed = math.sqrt(vx * vx + vy * vy + vz * vz)
                factor = drag_factor
                if table_friction > 0.0 and speed > 0.0:
                    factor *= max(0.0, speed - dt * table_friction) / speed
                vx *= factor
                vy *= factor
                vz *= factor
        xx = x[i, 0] + dt * vx
        xy = x[i, 1] + dt * vy
        xz = x[i, 2] + dt * vz
        for p in range(n_planes):
            nx = plane_normal[p, 0]
            ny = plane_normal[p, 1]
            nz = plane_normal[p, 2]
            dist = -plane_offset[p] + nx * xx + ny * xy + nz * xz
            if dist < 0.0:
                xx -= dist * nx
                xy -= dist * ny
                xz -= dist * nz
                vn = nx * vx + ny * vy + nz * vz
                if vn < 0.0:
                    vx -= vn * nx
                    vy -= vn * ny
                    vz -= vn * nz
                    vt = math.sqrt(vx * vx + vy * vy + vz * vz)
                    if vt > 0.0:
                        keep = max(0.0, vt + plane_friction[p] * vn) / vt
                        vx *= keep
                        vy *= keep
                        vz *= keep
        x[i, 0] = xx
        x[i, 1] = xy
        x[i, 2] = xz
        v[i, 0] = vx
        v[i, 1] = vy
        v[i, 2] = vz


@njit(cache=True)
def state_summary(x, v, mass, gravity, has_gravity):
    """``(finite, kinetic, potential, vmax)`` of a state in one pass: whether every
    position and velocity is finite, ``½ Σ m |v|²``, ``-Σ m g·x`` (0 without
    gravity) and ``max |v_i|``."""
    d = x.shape[1]
    finite = True
    kin = 0.0
    pot = 0.0
    v2max = 0.0
    for i in range(x.shape[0]):
        s = 0.0
        gx = 0.0
        for a in range(d):
            xa = x[i, a]
            va = v[i, a]
            if not (math.isfinite(xa) and math.isfinite(va)):
                finite = False
            s += va * va
            if has_gravity:
                gx += xa * gravity[a]
        kin += mass[i] * s
        pot += mass[i] * gx
        if s > v2max:
            v2max = s
    return finite, 0.5 * kin, -pot, math.sqrt(v2max)
