"""The stable sub-step and the energy guard (DESIGN.md §3).

Sub-step (``dt``) of one control step of ``T`` seconds::

    ω² = max_i Σ_{e∋i} (k_e + v_ei) / m_i   (upper bound of the stiffness spectrum;
                                             v_ei the volume energy's share,
                                             :func:`volume_entry_stiffness`)
    γ  = damping · max_i Σ_{e∋i} s_e / m_i + table_drag
                                            (upper bound of the damping rates; s_e is
                                             the element's damping weight mass_share,
                                             so the first term is just ``damping``
                                             when the masses are lumped from the
                                             density, but not when the mesh's masses
                                             were replaced, e.g. the paper's unit ones)
    dt_el = (-γ + sqrt(γ² + 4ω²)) / ω²      (symplectic Euler stable: (ωdt)² + 2γdt < 4;
                                             = 2/ω without damping)
    dt_max = min(safety_factor · dt_el,
                 step_fraction · min(radius, voxel_size) / max_speed)   (no tunnelling)
    substeps = ceil(T / dt_max), dt = T / substeps

Energy guard: a control step whose elastic energy passes
``energy_blowup × scale`` diverged, with ``scale`` the energy at the start of the
step plus the collapse energy plus what gravity and the manipulator can add
(:func:`energy_input`), and never more than the same scale accumulated additively
since the state was last set from outside (so a blow-up cannot raise its own limit).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .contact import manipulator_substep_bound

__all__ = ["max_frequency", "volume_entry_stiffness", "max_damping_rate", "stable_dt",
           "substeps_for", "substep_count", "energy_input", "guard_limit", "substeps_to_travel",
           "cap_speeds", "travel_bound", "DEFAULT_MAX_SUBSTEPS",
           "TRAVEL_FRACTION", "VOLUME_STRAIN_ALLOWANCE"]

# The most sub-steps one control step may take unless the world is told otherwise: a
# default-sized body (a few hundred vertices) runs 10,000 of them in well under a
# second, and the stability sweep's stiffest cases need ~2,500.
DEFAULT_MAX_SUBSTEPS = 10_000

# The farthest a body vertex may move in one sub-step, as a fraction of
# min(manipulator radius, voxel size). With the manipulator's own quarter, the two
# approach by at most three quarters of it per sub-step, so a vertex is caught
# before it reaches the circle's (sphere's) centre and is pushed back out on the
# side it came from; half-plane walls cannot be jumped at any speed.
TRAVEL_FRACTION = 0.5

# The volume energy's Hessian grows with the strain (unlike the rotation term's, which
# is bounded by k_e at any strain): ∇J = cof(F) S⁻¹ q grows with F, and its (J - 1) ∇²J
# part is 0 only at J = 1. In 2D, |uᵀ H u| <= κ (σ_max(F)² + |J - 1|) times the
# rest-state bound (δ²J = 2 det δF): a factor 4 covers a squash to J = 0 or a
# stretch to σ_max = 1.7 at J = 2; in 3D, with |cof F| <= σ₁σ₂ and δ²J linear in F,
# about (σ₁σ₂)² + 3 σ₁ |J - 1|: 16 covers the same strains. Per dimension (index d).
VOLUME_STRAIN_ALLOWANCE = (0.0, 0.0, 4.0, 16.0)


def max_frequency(element_vertices: np.ndarray, entry_stiffness: np.ndarray,
                  inv_mass: np.ndarray, entry_volume_stiffness: np.ndarray | None = None
                  ) -> float:
    """``ω = sqrt(max_i Σ_{e∋i} (k_e + v_ei) / m_i)`` over free vertices (Rayleigh bound:
    the element stiffness ``k_e P_e`` has eigenvalues at most ``k_e``; the volume
    energy's Hessian at rest is bounded per vertex by ``v_ei``, see
    :func:`volume_entry_stiffness`, and the bound of a sum of quadratic forms is the
    sum of the per-vertex bounds); ``entry_stiffness`` is ``k_e`` per entry of
    ``element_vertices``, ``entry_volume_stiffness`` ``v_ei`` (``None``: no volume
    term)."""
    if entry_volume_stiffness is not None:
        entry_stiffness = entry_stiffness + entry_volume_stiffness
    ksum = np.bincount(element_vertices, weights=entry_stiffness, minlength=len(inv_mass))
    free = inv_mass > 0
    if not free.any():
        return 0.0
    return float(np.sqrt(np.max(ksum[free] * inv_mass[free])))


def volume_entry_stiffness(element_offsets: np.ndarray, rest_offsets: np.ndarray,
                           element_stiffness: np.ndarray, volume_stiffness: float) -> np.ndarray:
    """Per entry ``v_ei = κ_e |S⁻¹ q_i| Σ_j |S⁻¹ q_j|`` (``(nnz,)``, with ``S = Σ_j q_j q_jᵀ``
    and ``κ_e = volume_stiffness · k_e tr S``): the volume energy's share of the
    sub-step bound.

    At rest (``F = R``, ``J = 1``) the Hessian of ``½ κ (J - 1)²`` is ``κ g gᵀ`` with
    ``g_i = R S⁻¹ q_i`` (its ``(J - 1) ∇²J`` part vanishes), so for any displacement
    ``u``, ``uᵀ H u = κ (Σ_i g_i·u_i)² <= κ (Σ_j |g_j|) Σ_i |g_i| |u_i|²`` (Cauchy–Schwarz
    with the weights ``|g_i|``). Summed over the elements, ``uᵀ H u <= Σ_i w_i |u_i|²``
    with ``w_i = Σ_{e∋i} v_ei``, so the Rayleigh quotient of ``M⁻¹ H`` is at most
    ``max_i w_i / m_i``, like ``k_e`` for the rotation term. It is tight for a square
    (cube): every ``|g_i|`` equal. Times :data:`VOLUME_STRAIN_ALLOWANCE` (the Hessian
    grows with the strain). Zeros for ``volume_stiffness = 0``."""
    q = np.asarray(rest_offsets, dtype=np.float64)
    out = np.zeros(len(q))
    if volume_stiffness == 0.0:
        return out
    offsets = np.asarray(element_offsets)
    counts = np.diff(offsets)
    entry_element = np.repeat(np.arange(len(counts)), counts)
    S = np.add.reduceat(q[:, :, None] * q[:, None, :], offsets[:-1], axis=0)
    ok = np.linalg.det(S) > 0.0
    Si = np.linalg.inv(np.where(ok[:, None, None], S, np.eye(q.shape[1])))
    g = np.linalg.norm(np.einsum("nab,nb->na", Si[entry_element], q), axis=1)
    total = np.add.reduceat(g, offsets[:-1])
    kappa = volume_stiffness * np.asarray(element_stiffness) * np.trace(S, axis1=1, axis2=2)
    out = np.where(ok[entry_element], (kappa * total)[entry_element] * g, 0.0)
    return VOLUME_STRAIN_ALLOWANCE[q.shape[1]] * out


def max_damping_rate(element_vertices: np.ndarray, entry_mass_share: np.ndarray,
                     inv_mass: np.ndarray) -> float:
    """``max_i Σ_{e∋i} mass_share_e / m_i`` over free vertices: the element damping's
    largest rate per unit ``damping`` (Rayleigh bound, as for ω: the rigid-motion
    projection has norm 1). Exactly 1 when the masses are lumped from the density;
    with other masses (e.g. unit masses on a gradational mesh, whose coarse elements
    have a large ``mass_share``) it can be far larger, and a bound that assumed 1 let
    the damping itself go unstable."""
    share = np.bincount(element_vertices, weights=entry_mass_share, minlength=len(inv_mass))
    free = inv_mass > 0
    if not free.any():
        return 0.0
    return float(np.max(share[free] * inv_mass[free]))


def stable_dt(omega: float, gamma: float, safety_factor: float, manipulator,
              voxel_size: float) -> float:
    """``dt_max`` from the stiffness bound ``omega``, the damping rate ``gamma``, the
    safety factor and the manipulator's no-tunnelling bound (see the module)."""
    if omega > 0.0:
        dt = (-gamma + math.sqrt(gamma * gamma + 4.0 * omega * omega)) / (omega * omega)
    elif gamma > 0.0:
        dt = 2.0 / gamma
    else:
        dt = math.inf
    dt *= safety_factor
    m = manipulator
    if m is not None and m.max_speed > 0.0:
        dt = min(dt, manipulator_substep_bound(m.max_speed, m.radius, voxel_size, m.step_fraction))
    return dt


@njit(cache=True)
def substep_count(T: float, dt_max: float) -> int:
    """The sub-steps of a control step of ``T`` seconds at ``dt_max`` (a kernel, so
    that a world and a batch's per-copy loop share one compiled arithmetic)."""
    if not math.isfinite(dt_max):
        return 1
    return max(1, math.ceil(T / dt_max - 1e-9))


def substeps_for(T: float, dt_max: float) -> tuple[int, float]:
    """``(substeps, dt)`` for a control step of ``T`` seconds."""
    n = int(substep_count(float(T), float(dt_max)))
    return n, T / n


def travel_bound(voxel_size: float, manipulator) -> float:
    """The farthest a body vertex may move in one sub-step: ``TRAVEL_FRACTION`` of
    ``min(radius, voxel_size)`` (of ``voxel_size`` without a manipulator)."""
    if manipulator is None:
        return TRAVEL_FRACTION * voxel_size
    return TRAVEL_FRACTION * min(manipulator.radius, voxel_size)


@njit(cache=True)
def energy_input(mass_total: float, gravity_norm: float, extent: float,
                 manipulator_speed: float, T: float, vmax: float,
                 body_kinetic: bool = True) -> float:
    """What gravity and the manipulator can add in ``T`` seconds:
    ``M (½ v_max² + |g| (L + v T + |g| T²/2))``, with ``v`` (and ``v_max``) the larger
    of the fastest vertex ``vmax`` and the manipulator's max speed, ``L`` the body's
    ``extent``. ``body_kinetic=False``: ``v_max`` is the manipulator's speed only (for
    the accumulated budget, which must not grow with the body's own speed: that would
    let a blow-up raise its own limit). (This and the next two are kernels so that a
    world and a batch's per-copy loop share one compiled arithmetic.)"""
    v = max(vmax, manipulator_speed)
    vk = v if body_kinetic else manipulator_speed
    g = gravity_norm
    return mass_total * (0.5 * vk * vk + g * (extent + v * T + 0.5 * g * T * T))


@njit(cache=True)
def guard_limit(energy_blowup: float, collapse_energy: float, e0: float, k0: float,
                input_now: float, input_budget: float, budget: float, fresh: bool):
    """``(limit, budget)`` of the energy guard for one control step (see the module),
    from the elastic and kinetic energy at its start ``e0, k0``, what gravity and the
    manipulator can add (:func:`energy_input`: ``input_now`` with the body's own
    speed, ``input_budget`` without it), the budget so far and ``fresh`` (the state was
    set from outside: the budget starts anew). A non-finite start gives the limit -1
    (the kernel stops at once)."""
    scale = e0 + k0 + collapse_energy + input_now
    budget = scale if fresh else min(budget + input_budget, scale)
    limit = energy_blowup * budget if math.isfinite(e0 + k0) else -1.0
    return limit, budget


@njit(cache=True)
def substeps_to_travel(T: float, speed: float, travel: float) -> int:
    """Sub-steps that keep a vertex at ``speed`` within ``travel`` per sub-step over
    ``T`` seconds (1 when it already is, or when the speed is not finite: that is
    the divergence checks' to report); 5% more for the speed-up ahead."""
    if not (speed * T > travel and math.isfinite(speed)):
        return 1
    return int(math.ceil(1.05 * speed * T / travel))


@njit(cache=True)
def cap_speeds(velocities, max_speed):
    """Scale each row of ``velocities (n, d)`` whose length exceeds ``max_speed`` down
    to it, in place (the manipulator's commanded velocity: the sub-step was derived
    from that speed). A loop, so a batch of copies and a single world get the same
    bits."""
    for i in range(velocities.shape[0]):
        s = 0.0
        for a in range(velocities.shape[1]):
            s += velocities[i, a] * velocities[i, a]
        speed = math.sqrt(s)
        if speed > max_speed:
            f = max_speed / speed
            for a in range(velocities.shape[1]):
                velocities[i, a] *= f
