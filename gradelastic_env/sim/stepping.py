"""The stable sub-step and the energy guard (DESIGN.md §3).

Sub-step (``dt``) of one control step of ``T`` seconds::

    ω² = max_i Σ_{e∋i} k_e / m_i            (upper bound of the stiffness spectrum)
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

from .contact import manipulator_substep_bound

__all__ = ["max_frequency", "max_damping_rate", "stable_dt", "substeps_for", "energy_input"]


def max_frequency(element_vertices: np.ndarray, entry_stiffness: np.ndarray,
                  inv_mass: np.ndarray) -> float:
    """``ω = sqrt(max_i Σ_{e∋i} k_e / m_i)`` over free vertices (Rayleigh bound: the
    element stiffness ``k_e P_e`` has eigenvalues at most ``k_e``); ``entry_stiffness``
    is ``k_e`` per entry of ``element_vertices``."""
    ksum = np.bincount(element_vertices, weights=entry_stiffness, minlength=len(inv_mass))
    free = inv_mass > 0
    if not free.any():
        return 0.0
    return float(np.sqrt(np.max(ksum[free] * inv_mass[free])))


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


def substeps_for(T: float, dt_max: float) -> tuple[int, float]:
    """``(substeps, dt)`` for a control step of ``T`` seconds."""
    n = max(1, math.ceil(T / dt_max - 1e-9)) if math.isfinite(dt_max) else 1
    return n, T / n


def energy_input(mass_total: float, gravity_norm: float, extent: float,
                 manipulator_speed: float, T: float, vmax: float,
                 body_kinetic: bool = True) -> float:
    """What gravity and the manipulator can add in ``T`` seconds:
    ``M (½ v_max² + |g| (L + v T + |g| T²/2))``, with ``v`` (and ``v_max``) the larger
    of the fastest vertex ``vmax`` and the manipulator's max speed, ``L`` the body's
    ``extent``. ``body_kinetic=False``: ``v_max`` is the manipulator's speed only (for
    the accumulated budget, which must not grow with the body's own speed: that would
    let a blow-up raise its own limit)."""
    v = max(vmax, manipulator_speed)
    vk = v if body_kinetic else manipulator_speed
    g = gravity_norm
    return mass_total * (0.5 * vk**2 + g * (extent + v * T + 0.5 * g * T * T))
