"""The two baselines the paper argues against, on the same voxels, material and masses
as the full-resolution elastic-element model (DESIGN.md §7, issue 6).

* :class:`MassSpringWorld` — a mass–spring lattice: one vertex per voxel corner,
  *structural* springs along the voxel edges and *diagonal* springs across the voxel
  faces (3D: also across the body diagonals). Its stiffnesses are matched to the
  elastic-element material so that a small uniform strain stores the same energy:
  the elastic-element model with ``k_e = E V_e / Σ|q|²`` has the small-strain energy
  density ``ψ = μ |ε|²`` with ``μ = E / (2d)`` and ``λ = 0`` (Poisson's ratio 0).
  A central-force lattice obeys the Cauchy relation ``λ = μ``, so the shear modulus
  and the uniaxial modulus ``C11 = 2μ`` are matched and the lattice has an extra
  ``λ_eff = μ`` (it cannot represent ν = 0). Per voxel:

  - 2D: each of the 4 edges ``K1 / 2``, each of the 2 diagonals ``K2``, with
    ``K1 = K2 = μ`` (edges shared by two voxels sum to ``K1``);
  - 3D: each of the 12 edges ``K1 / 4``, each of the 12 face diagonals ``K2 / 2``,
    each of the 4 body diagonals ``K3``, with ``K1 = μh/2, K2 = μh/2, K3 = 3μh/8``
    (``h`` the voxel size).

  Spring force ``K (|d| - L0) d / |d|``: the lattice has no notion of area or
  orientation, so heavy compression can fold a voxel flat or through itself (an
  inverted voxel has the same spring lengths as the upright one: zero restoring
  force), the "depletion" the paper shows.

* :class:`LinearFEMWorld` — linear finite elements: bilinear quads (2D) / trilinear
  hexes (3D), one per voxel, 2×2(×2) Gauss points, isotropic ``σ = 2μ ε + λ tr(ε) I``
  with the same ``μ`` and ``λ = 0``. Forces ``f_e = -K_e (x_e - X_e)`` with one
  constant element matrix: no rotation handling, so a rigid rotation by ``θ`` reads
  as the strain ``(cos θ - 1) I`` and the body swells (the paper's Figure 2).

Both use the reference mesh's lumped masses (``Mesh.vertex_mass`` of the
``max_level = 0`` mesh), the same rigid-motion-sparing damping per voxel, table drag /
friction, half-plane floor and walls and the manipulator contact
(:func:`gradelastic_env.sim.contact.circle_contact` / ``sphere_contact``) as the
:class:`~gradelastic_env.sim.world.World`, and symplectic Euler at their own stable
sub-step ``dt = safety_factor · dt_el`` with ``dt_el`` from the Gershgorin bound of
``M⁻¹K`` (``ω² ≤ max_i Σ_j |K_ij| / m_i``; for springs ``2 Σ_s K_s / m_i``),
damping included as in the World, and the manipulator's no-tunnelling bound.

Array layout (``V`` vertices, ``d`` dims, ``C`` voxels/cells, ``S`` springs):

* ``x, v (V, d)`` positions / velocities (mutated in place), ``rest (V, d)``;
* ``cells (C, 2**d) int64`` — the corner vertices of every voxel, slot ``s`` at the
  corner offset whose bit ``k`` is the offset along axis ``k``;
* ``springs (S, 2) int64``, ``rest_length (S,)``, ``spring_k (S,)``;
* ``ke (d·2**d, d·2**d)`` — the element stiffness matrix, rows ``slot·d + axis``;
* ``force (V, d)`` — workspace, the total force on each vertex;
* ``plane_normal (P, d)``, ``plane_offset (P,)``, ``plane_friction (P,)`` as in
  :mod:`gradelastic_env.sim.elastic`.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import numpy as np
from numba import njit

from ..sim import contact as _contact_module
from ..sim import elastic as _elastic_module
from ..sim.base import WorldBase
from ..sim.checks import ParameterError
from ..sim.contact import circle_contact, sphere_contact, surface_triangles
from ..sim.elastic import angular_velocity_3d
from ..sim.mesh import Mesh, build_mesh
from ..sim.numba_cache import tie_cache_to_callees
from ..sim.settings import HalfPlane, Manipulator
from ..sim.state import SimulationDiverged, StepResult
from ..sim.stepping import stable_dt

__all__ = [
    "BASELINES",
    "LatticeWorld",
    "MassSpringWorld",
    "LinearFEMWorld",
    "voxel_cells",
    "shear_modulus",
    "lattice_springs",
    "hex_stiffness",
    "spring_forces",
    "fem_forces",
    "cell_damping",
    "lattice_vertex_update",
]


# ----------------------------------------------------------------------------------
# Geometry and material
# ----------------------------------------------------------------------------------


def reference_mesh(mesh: Mesh) -> Mesh:
    """``mesh`` itself when it has one element per voxel, else that mesh of its voxels."""
    if mesh.max_level == 0:
        return mesh
    return build_mesh(mesh.voxels, max_level=0, voxel_size=mesh.voxel_size,
                      density=mesh.density, stiffness=mesh.stiffness,
                      stiffness_mode=mesh.stiffness_mode)


def voxel_cells(mesh: Mesh) -> np.ndarray:
    """``(C, 2**d)`` corner vertices of every voxel of a ``max_level = 0`` mesh."""
    if mesh.max_level != 0:
        raise ValueError("voxel_cells needs the full-resolution mesh (max_level=0)")
    d = mesh.dim
    n = 1 << d
    counts = np.diff(mesh.element_offsets)
    if not np.all(counts == n):
        raise AssertionError("a full-resolution element without exactly 2**d vertices")
    verts = np.asarray(mesh.element_vertices).reshape(-1, n)
    lat = np.asarray(mesh.lattice_points)[verts]  # (C, n, d)
    off = lat - lat.min(axis=1, keepdims=True)
    slot = (off << np.arange(d)).sum(axis=2)
    cells = np.take_along_axis(verts, np.argsort(slot, axis=1), axis=1)
    return np.ascontiguousarray(cells, dtype=np.int64)


def shear_modulus(mesh: Mesh) -> float:
    """``μ`` of the elastic-element material: ``ψ = μ|ε|²`` with
    ``μ = k_e (Σ|q|² / d) / (2 V_e)`` (``E / (2d)`` in ``material`` mode)."""
    e = 0
    o0, o1 = mesh.element_offsets[e], mesh.element_offsets[e + 1]
    q2 = float(np.sum(np.asarray(mesh.element_rest_offsets[o0:o1]) ** 2))
    return float(mesh.element_stiffness[e]) * q2 / mesh.dim / (2.0 * float(mesh.element_volume[e]))


def _slot_offsets(d: int) -> np.ndarray:
    return np.array([[(s >> k) & 1 for k in range(d)] for s in range(1 << d)], dtype=np.int64)


def lattice_springs(cells: np.ndarray, rest: np.ndarray, mu: float, h: float, d: int):
    """Unique springs ``(S, 2)``, rest lengths and stiffnesses of the lattice (see the
    module docstring for the per-voxel shares)."""
    offs = _slot_offsets(d)
    pairs, shares = [], []
    if d == 2:
        k1, k2 = mu, mu
        share = {1: k1 / 2.0, 2: k2}
    else:
        k1, k2, k3 = mu * h / 2.0, mu * h / 2.0, 3.0 * mu * h / 8.0
        share = {1: k1 / 4.0, 2: k2 / 2.0, 3: k3}
    for a, b in itertools.combinations(range(1 << d), 2):
        pairs.append((a, b))
        shares.append(share[int(np.abs(offs[a] - offs[b]).sum())])
    pairs = np.array(pairs)
    shares = np.array(shares)
    i = cells[:, pairs[:, 0]].ravel()
    j = cells[:, pairs[:, 1]].ravel()
    w = np.tile(shares, len(cells))
    lo, hi = np.minimum(i, j), np.maximum(i, j)
    n_v = len(rest)
    key = lo * n_v + hi
    uniq, inv = np.unique(key, return_inverse=True)
    ks = np.bincount(inv, weights=w)
    springs = np.stack([uniq // n_v, uniq % n_v], axis=1).astype(np.int64)
    length = np.linalg.norm(rest[springs[:, 1]] - rest[springs[:, 0]], axis=1)
    return np.ascontiguousarray(springs), length, ks


def hex_stiffness(d: int, h: float, mu: float, lam: float = 0.0) -> np.ndarray:
    """Element stiffness ``(d 2**d, d 2**d)`` of a bilinear quad / trilinear hex of
    side ``h`` with Lamé ``μ, λ`` (2×2(×2) Gauss points; rows ``slot·d + axis``)."""
    offs = _slot_offsets(d)
    n = 1 << d
    g = 0.5 / math.sqrt(3.0)
    ke = np.zeros((d * n, d * n))
    for gp in itertools.product((0.5 - g, 0.5 + g), repeat=d):
        gp = np.array(gp)
        # shape function N_s = Π_k (o_k ξ_k + (1-o_k)(1-ξ_k)); dN/dx = dN/dξ / h
        grad = np.zeros((n, d))
        for s in range(n):
            for k in range(d):
                val = 1.0
                for m in range(d):
                    if m == k:
                        val *= 1.0 if offs[s, m] else -1.0
                    else:
                        val *= gp[m] if offs[s, m] else 1.0 - gp[m]
                grad[s, k] = val / h
        # strain-displacement in Voigt-free form: energy density μ|ε|² + λ/2 tr(ε)²
        w = h**d / (1 << d)
        for s in range(n):
            for t in range(n):
                for a in range(d):
                    for b in range(d):
                        # ∂²ψ/∂u_sa∂u_tb for ε = sym(∇u)
                        val = mu * (grad[s] @ grad[t] * (a == b) + grad[s, b] * grad[t, a])
                        val += lam * grad[s, a] * grad[t, b]
                        ke[s * d + a, t * d + b] += w * val
    return ke


# ----------------------------------------------------------------------------------
# Kernels
# ----------------------------------------------------------------------------------


@njit(cache=True)
def spring_forces(x, springs, rest_length, spring_k, force):
    """Add the spring forces to ``force (V, d)``; returns the spring energy.
    A spring of zero length has no direction and adds nothing."""
    d = x.shape[1]
    energy = 0.0
    for s in range(springs.shape[0]):
        i = springs[s, 0]
        j = springs[s, 1]
        l2 = 0.0
        for a in range(d):
            t = x[j, a] - x[i, a]
            l2 += t * t
        length = math.sqrt(l2)
        stretch = length - rest_length[s]
        energy += 0.5 * spring_k[s] * stretch * stretch
        if length > 0.0:
            c = spring_k[s] * stretch / length
            for a in range(d):
                f = c * (x[j, a] - x[i, a])
                force[i, a] += f
                force[j, a] -= f
    return energy


@njit(cache=True)
def fem_forces(x, rest, cells, ke, force):
    """Add the linear-FEM forces ``-K_e u_e`` to ``force``; returns ``½ Σ u_eᵀ K_e u_e``."""
    d = x.shape[1]
    n = cells.shape[1]
    m = n * d
    u = np.empty(m)
    energy = 0.0
    for c in range(cells.shape[0]):
        for s in range(n):
            i = cells[c, s]
            for a in range(d):
                u[s * d + a] = x[i, a] - rest[i, a]
        for r in range(m):
            f = 0.0
            for col in range(m):
                f += ke[r, col] * u[col]
            energy += 0.5 * f * u[r]
            force[cells[c, r // d], r % d] -= f
    return energy


@njit(cache=True)
def cell_damping(x, v, cells, mass_share, damping, force):
    """Add the World's rigid-motion-sparing damping, per voxel: the vertex velocities'
    deviation from the voxel's rigid motion ``v_cm + ω × p`` is damped at ``damping``
    [1/s] with the weight ``mass_share (C,)`` (the mass each corner gets from it)."""
    d = x.shape[1]
    n = cells.shape[1]
    inv_n = 1.0 / n
    for c in range(cells.shape[0]):
        cx = cy = cz = 0.0
        vx = vy = vz = 0.0
        for s in range(n):
            i = cells[c, s]
            cx += x[i, 0]
            cy += x[i, 1]
            vx += v[i, 0]
            vy += v[i, 1]
            if d == 3:
                cz += x[i, 2]
                vz += v[i, 2]
        cx *= inv_n
        cy *= inv_n
        cz *= inv_n
        vx *= inv_n
        vy *= inv_n
        vz *= inv_n
        k = damping * mass_share[c]
        if d == 2:
            ang = 0.0
            inertia = 0.0
            for s in range(n):
                i = cells[c, s]
                px = x[i, 0] - cx
                py = x[i, 1] - cy
                ang += px * (v[i, 1] - vy) - py * (v[i, 0] - vx)
                inertia += px * px + py * py
            om = ang / inertia if inertia > 0.0 else 0.0
            for s in range(n):
                i = cells[c, s]
                px = x[i, 0] - cx
                py = x[i, 1] - cy
                force[i, 0] -= k * (v[i, 0] - vx + om * py)
                force[i, 1] -= k * (v[i, 1] - vy - om * px)
        else:
            lx = ly = lz = 0.0
            i00 = i01 = i02 = i11 = i12 = i22 = 0.0
            for s in range(n):
                i = cells[c, s]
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
            wx, wy, wz = angular_velocity_3d(i00, i01, i02, i11, i12, i22, lx, ly, lz)
            for s in range(n):
                i = cells[c, s]
                px = x[i, 0] - cx
                py = x[i, 1] - cy
                pz = x[i, 2] - cz
                force[i, 0] -= k * (v[i, 0] - vx - (wy * pz - wz * py))
                force[i, 1] -= k * (v[i, 1] - vy - (wz * px - wx * pz))
                force[i, 2] -= k * (v[i, 2] - vz - (wx * py - wy * px))


@njit(cache=True)
def lattice_vertex_update(x, v, force, inv_mass, gravity, has_gravity, dt, table_drag,
                          table_friction, plane_normal, plane_offset, plane_friction):
    """Symplectic Euler ``v += dt (f/m + g); x += dt v`` with the World's table drag /
    friction (implicit) and half-plane projection + Coulomb friction."""
    d = x.shape[1]
    for i in range(x.shape[0]):
        im = inv_mass[i]
        if im > 0.0:
            for a in range(d):
                acc = force[i, a] * im
                if has_gravity:
                    acc += gravity[a]
                v[i, a] += dt * acc
            if table_friction > 0.0 or table_drag > 0.0:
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
def _advance(model, n_sub, dt, x, v, inv_mass, rest, springs, rest_length, spring_k, cells, ke,
             mass_share, damping, gravity, has_gravity, table_drag, table_friction,
             plane_normal, plane_offset, plane_friction, has_manip, center, mvel, radius,
             mfriction, surface, force, force_step, force_sum, energy_limit):
    """``n_sub`` sub-steps; ``model`` 0 = mass–spring, 1 = linear FEM. Returns
    ``(done, energy, contacts)`` with ``done < n_sub`` on a non-finite or too large
    energy at the start of sub-step ``done``."""
    d = x.shape[1]
    energy = 0.0
    contacts = 0
    for s in range(n_sub):
        force[:] = 0.0
        if model == 0:
            energy = spring_forces(x, springs, rest_length, spring_k, force)
        else:
            energy = fem_forces(x, rest, cells, ke, force)
        if not energy <= energy_limit:
            return s, energy, contacts
        if damping > 0.0:
            cell_damping(x, v, cells, mass_share, damping, force)
        lattice_vertex_update(x, v, force, inv_mass, gravity, has_gravity, dt, table_drag,
                              table_friction, plane_normal, plane_offset, plane_friction)
        if has_manip:
            for a in range(d):
                center[a] += dt * mvel[a]
            if d == 2:
                c = circle_contact(x, v, inv_mass, surface, center, mvel, radius, mfriction,
                                   dt, force_step)
            else:
                c = sphere_contact(x, v, inv_mass, surface, center, mvel, radius, mfriction,
                                   dt, force_step)
            contacts = max(contacts, c)
            for a in range(d):
                force_sum[a] += force_step[a]
    return n_sub, energy, contacts


@njit(cache=True)
def _energy_only(model, x, rest, springs, rest_length, spring_k, cells, ke, force):
    force[:] = 0.0
    if model == 0:
        return spring_forces(x, springs, rest_length, spring_k, force)
    return fem_forces(x, rest, cells, ke, force)


tie_cache_to_callees(_advance, _contact_module, _elastic_module)


# ----------------------------------------------------------------------------------
# Worlds
# ----------------------------------------------------------------------------------


class LatticeWorld(WorldBase):
    """Common driver of the two baselines. The surroundings (gravity, floor, walls,
    table, manipulator), their checks, the state accessors, the energies and the
    sub-step arithmetic are :class:`~gradelastic_env.sim.base.WorldBase`'s, as for
    :class:`gradelastic_env.sim.world.World`: the same settings and stepping API
    where they apply (``step``, ``positions``, ``velocities``, ``set_positions``,
    ``manipulator_position/velocity``, ``substeps_for``, ``dt_max``, ``reset``,
    energies; divergence raises :class:`~gradelastic_env.sim.state.SimulationDiverged`
    after rolling back)."""

    model_id = -1
    name = ""

    def __init__(
        self,
        mesh: Mesh,
        *,
        gravity: Sequence[float] | None = None,
        floor: float | None = None,
        floor_friction: float = 0.5,
        walls: Sequence[HalfPlane] = (),
        table_friction: float = 0.0,
        table_drag: float = 0.0,
        damping: float = 0.0,
        control_dt: float = 1.0 / 30.0,
        safety_factor: float = 0.5,
        manipulator: Manipulator | None = None,
        energy_blowup: float = 1e3,
    ):
        if not isinstance(mesh, Mesh):
            raise ParameterError("mesh", "a gradelastic_env.sim.mesh.Mesh", type(mesh))
        mesh = reference_mesh(mesh)
        self._init_surroundings(
            mesh, gravity=gravity, floor=floor, floor_friction=floor_friction, walls=walls,
            table_friction=table_friction, table_drag=table_drag, damping=damping,
            control_dt=control_dt, safety_factor=safety_factor, manipulator=manipulator,
            energy_blowup=energy_blowup)
        d = self.dim
        if manipulator is not None and manipulator.shape != "ball":
            raise ParameterError("manipulator.shape", "'ball' for the baseline models",
                                 manipulator.shape)
        if manipulator is not None:
            self._surface = (np.ascontiguousarray(mesh.surface_edges, dtype=np.int64) if d == 2
                             else surface_triangles(mesh.surface_faces))
        else:
            self._surface = np.zeros((0, d), dtype=np.int64)

        self._rest = np.ascontiguousarray(mesh.rest_positions, dtype=np.float64)
        self._cells = voxel_cells(mesh)
        self._init_mass(mesh.vertex_mass)
        self._mass_share = np.full(len(self._cells), mesh.density * mesh.voxel_size**d / (1 << d))
        self.mu = shear_modulus(mesh)
        h = mesh.voxel_size
        if self.model_id == 0:
            self._springs, self._rest_length, self._spring_k = lattice_springs(
                self._cells, self._rest, self.mu, h, d)
            self._ke = np.zeros((1, 1))
            ksum = np.bincount(self._springs.ravel(), weights=np.repeat(self._spring_k, 2),
                               minlength=mesh.n_vertices)
            omega2 = np.max(2.0 * ksum * self._inv_mass)
        else:
            self._springs = np.zeros((0, 2), dtype=np.int64)
            self._rest_length = np.zeros(0)
            self._spring_k = np.zeros(0)
            self._ke = hex_stiffness(d, h, self.mu, 0.0)
            rowabs = np.abs(self._ke).sum(axis=1).reshape(1 << d, d).max(axis=1)
            bound = np.bincount(self._cells.ravel(), weights=np.tile(rowabs, len(self._cells)),
                                minlength=mesh.n_vertices)
            omega2 = np.max(bound * self._inv_mass)
        self._omega = float(math.sqrt(omega2))
        self._force = np.zeros((mesh.n_vertices, d))
        self._force_step = np.zeros(d)
        self._force_sum = np.zeros(d)
        self._collapse_energy = float(0.5 * self.mu * mesh.n_voxels * h**d * d)
        self._extent = float(np.linalg.norm(np.ptp(self._rest, axis=0))) + h
        self._x = self._rest.copy()
        self._v = np.zeros_like(self._x)
        self.time = 0.0
        self.dt_max = stable_dt(self._omega, self.damping + self.table_drag, self.safety_factor,
                                manipulator, h)

    def reset(self) -> None:
        np.copyto(self._x, self._rest)
        self._v.fill(0.0)
        self._mvel.fill(0.0)
        if self.manipulator is not None:
            self._center[:] = np.asarray(self.manipulator.position, dtype=np.float64)
        self.time = 0.0

    def elastic_energy(self) -> float:
        return float(_energy_only(self.model_id, self._x, self._rest, self._springs,
                                  self._rest_length, self._spring_k, self._cells, self._ke,
                                  self._force))

    def step(self, control_dt: float | None = None) -> StepResult:
        n_sub, dt = self.substeps_for(control_dt)
        T = n_sub * dt
        backup = (self._x.copy(), self._v.copy(), self._center.copy())
        limit = self.energy_limit(T, self.elastic_energy(), self.kinetic_energy())
        self._force_sum.fill(0.0)
        done, energy, contacts = _advance(
            self.model_id, n_sub, dt, self._x, self._v, self._inv_mass, self._rest,
            self._springs, self._rest_length, self._spring_k, self._cells, self._ke,
            self._mass_share, self.damping, self._gravity_arr, self.gravity is not None,
            self.table_drag, self.table_friction, self._plane_normal, self._plane_offset,
            self._plane_friction, self.manipulator is not None, self._center, self._mvel,
            0.0 if self.manipulator is None else float(self.manipulator.radius),
            0.0 if self.manipulator is None else float(self.manipulator.friction),
            self._surface, self._force, self._force_step, self._force_sum, limit,
        )
        ok = done == n_sub and np.all(np.isfinite(self._x)) and np.all(np.isfinite(self._v))
        if not ok:
            self._x[:], self._v[:], self._center[:] = backup
            raise SimulationDiverged(
                f"{self.name} diverged at sub-step {done} of {n_sub} (dt={dt:.3g} s)",
                substep=int(done), reason="energy blow-up or non-finite state")
        self.time += T
        return StepResult(
            substeps=n_sub, dt=dt, time=self.time, contact_force=self._force_sum / n_sub,
            contacts=int(contacts), energy=self.elastic_energy(),
            kinetic_energy=self.kinetic_energy(), potential_energy=self.potential_energy(),
        )

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(dim={self.dim}, cells={len(self._cells)}, "
                f"vertices={self.mesh.n_vertices}, dt_max={self.dt_max:.3g})")


class MassSpringWorld(LatticeWorld):
    """Mass–spring lattice baseline (structural + diagonal springs); see the module
    docstring. ``n_elements`` reports the springs."""

    model_id = 0
    name = "mass-spring"

    @property
    def n_elements(self) -> int:
        return len(self._springs)


class LinearFEMWorld(LatticeWorld):
    """Linear FEM baseline (bilinear quads / trilinear hexes, no rotation handling);
    see the module docstring. ``n_elements`` reports the voxels."""

    model_id = 1
    name = "linear-fem"

    @property
    def n_elements(self) -> int:
        return len(self._cells)


BASELINES = {"mass-spring": MassSpringWorld, "linear-fem": LinearFEMWorld}
