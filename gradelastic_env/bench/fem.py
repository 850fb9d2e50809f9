"""Converged linear-elastic finite-element reference solutions (scikit-fem; issue 15).

The independent side of ``gradelastic bench fidelity``: small-strain linear
elasticity on a box (the outline of a voxel box), with quadratic Lagrange elements
(P2 triangles in 2D, P2 tetrahedra in 3D, on a tensor grid of boxes split into
simplices), refined until the answer moves by less than :data:`CONVERGED` (0.5%)
from one refinement to the next (:func:`converge`): the cells per axis doubled, or
the elements halved where the stress is singular (the clamped edges, the contact).
2D is plane strain (per metre of thickness): the 3D Lamé parameters of ``(E, nu)``
in the 2D energy. Units are SI (m, Pa, kg/m^3, N).

Three problems, the same loads and boundary conditions as the simulator's cases of
:mod:`gradelastic_env.bench.fidelity` (the last axis is up):

* :func:`cantilever_tip` — a beam clamped at ``x = 0`` (every displacement zero)
  sagging under its own weight; the answer is the mean vertical displacement of the
  free end face ``x = L``;
* :func:`compression_bulge` — a block bonded to a fixed bottom platen and a top
  platen moved down by ``strain · height`` (the top face's displacement prescribed,
  no sliding); the answer is the outward displacement of the centre of a side face
  (the bulge, which the Poisson ratio sets: zero at ``nu = 0``);
* :func:`indentation_force` — a block on a fixed bottom, a rigid frictionless
  circle (2D: a cylinder, force per metre) or sphere of radius ``R`` pressed to
  ``depth`` into the middle of its top face; the answer is the force. The contact is
  the small-strain Signorini problem (the top face's vertical displacement at each
  node at most the indenter's surface, ``u_z <= -depth + R - sqrt(R² - r²)``, no
  friction, no adhesion), solved by a primal-dual active set: nodes in contact are
  prescribed, those pulled (tensile reaction) leave, those that penetrate join,
  until the set stops changing.

The symmetric problems are solved on a half (2D) or quarter (3D) with the normal
displacement zero on the symmetry planes; the indentation's mesh is refined where
the contact is, one level at a time. :func:`hertz_force` and :func:`hertz_contact_radius`
give the Hertz laws of a half-space for comparison.
"""

from __future__ import annotations

import contextlib
import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ..extras import require

__all__ = [
    "CONVERGED",
    "ElasticBox",
    "box_mesh",
    "Converged",
    "converge",
    "cantilever_tip",
    "compression_bulge",
    "indentation_force",
    "lowest_frequency",
    "hertz_force",
    "hertz_contact_radius",
    "plane_strain_modulus",
]

#: refine until two successive answers differ by less than this (relative)
CONVERGED = 0.005
#: the indentation's active set: at most this many solves
ACTIVE_SET_ITERATIONS = 60


def _skfem():
    return require("skfem", "the finite-element reference of bench fidelity")


def plane_strain_modulus(young_modulus: float, poisson_ratio: float) -> float:
    """``E* = E / (1 - nu²)``: the contact modulus of a rigid indenter (Hertz), and the
    bending modulus of a plane-strain beam."""
    return young_modulus / (1.0 - poisson_ratio**2)


def box_mesh(axes: Sequence[np.ndarray]):
    """The tensor grid of node coordinates ``axes`` (2 or 3 axes), each box split into
    triangles (tetrahedra)."""
    fe = _skfem()
    axes = [np.asarray(a, dtype=np.float64) for a in axes]
    if len(axes) == 2:
        return fe.MeshTri.init_tensor(*axes)
    if len(axes) == 3:
        return fe.MeshTet.init_tensor(*axes)
    raise ValueError(f"box_mesh needs 2 or 3 axes, got {len(axes)}")


class ElasticBox:
    """Linear elasticity with P2 elements on ``mesh`` (a triangle or tetrahedron mesh
    of a box, :func:`box_mesh`, possibly refined): the stiffness matrix is assembled
    once; loads, prescribed displacements and answers are per call.

    The energy is ``μ ε:ε + λ/2 (tr ε)²`` with the Lamé parameters of
    ``(young_modulus, poisson_ratio)``, in 2D too (plane strain)."""

    def __init__(self, mesh, young_modulus: float, poisson_ratio: float):
        fe = _skfem()
        from skfem.models.elasticity import lame_parameters, linear_elasticity

        self.mesh = mesh
        self.dim = int(mesh.p.shape[0])
        scalar = fe.ElementTriP2() if self.dim == 2 else fe.ElementTetP2()
        self.young_modulus = float(young_modulus)
        self.poisson_ratio = float(poisson_ratio)
        self.element = fe.ElementVector(scalar)
        # P2: strains are linear, so order 2 integrates the stiffness exactly
        self.basis = fe.Basis(mesh, self.element, intorder=2)
        lam, mu = lame_parameters(self.young_modulus, self.poisson_ratio)
        self.stiffness = fe.asm(linear_elasticity(lam, mu), self.basis).tocsr()
        self.components = [np.asarray(c) for c in self.basis.split_indices()]
        self.n_dofs = self.basis.N
        self._scale = float(np.abs(mesh.p).max())

    def _on(self, loc: np.ndarray, value: float) -> np.ndarray:
        return np.isclose(loc, value, rtol=0.0, atol=1e-9 * self._scale)

    def dofs_on(self, axis: int, value: float, component: int) -> np.ndarray:
        """The ``component`` DOFs of the nodes on the plane ``x[axis] = value``."""
        c = self.components[component]
        return c[self._on(self.basis.doflocs[axis, c], value)]

    def face_dofs(self, axis: int, value: float) -> np.ndarray:
        """Every DOF of the nodes on the plane ``x[axis] = value``."""
        return np.concatenate([self.dofs_on(axis, value, c) for c in range(self.dim)])

    def _facet_basis(self, axis: int, value: float, intorder: int = 2):
        fe = _skfem()
        facets = self.mesh.facets_satisfying(lambda x: self._on(x[axis], value))
        return fe.FacetBasis(self.mesh, self.element, facets=facets, intorder=intorder)

    def body_force(self, force_density: Sequence[float]) -> np.ndarray:
        """The load vector of a uniform body force [N/m^3] (e.g. ``ρ g``)."""
        fe = _skfem()
        fvec = np.asarray(force_density, dtype=np.float64)

        @fe.LinearForm
        def load(v, w):
            return sum(fvec[k] * v[k] for k in range(self.dim))

        return fe.asm(load, self.basis)

    def traction(self, axis: int, value: float, traction: Sequence[float]) -> np.ndarray:
        """The load vector of a uniform traction [Pa] on the face ``x[axis] = value``."""
        fe = _skfem()
        tvec = np.asarray(traction, dtype=np.float64)

        @fe.LinearForm
        def load(v, w):
            return sum(tvec[k] * v[k] for k in range(self.dim))

        return fe.asm(load, self._facet_basis(axis, value))

    def solve(self, load: np.ndarray, dofs: np.ndarray, values: np.ndarray | float = 0.0
              ) -> np.ndarray:
        """Displacements with ``u[dofs] = values`` (every other DOF free)."""
        fe = _skfem()
        x = np.zeros(self.n_dofs)
        dofs = np.asarray(dofs, dtype=np.int64)
        x[dofs] = values
        return fe.solve(*fe.condense(self.stiffness, load, x=x, D=dofs))

    def reaction(self, u: np.ndarray, load: np.ndarray) -> np.ndarray:
        """``K u - f``: the forces [N] (2D: N/m) that the prescribed DOFs take."""
        return self.stiffness @ u - load

    def face_mean(self, u: np.ndarray, axis: int, value: float, component: int) -> float:
        """The mean of displacement ``component`` over the face ``x[axis] = value``."""
        fe = _skfem()
        fb = self._facet_basis(axis, value)

        @fe.Functional
        def part(w):
            return w["u"][component]

        @fe.Functional
        def area(w):
            return 1.0 + 0.0 * w.x[0]

        return float(part.assemble(fb, u=fb.interpolate(u)) / area.assemble(fb))

    def node_value(self, u: np.ndarray, point: Sequence[float], component: int) -> float:
        """The displacement ``component`` at the node at ``point`` (a mesh node)."""
        c = self.components[component]
        loc = self.basis.doflocs[:, c]
        dist = np.linalg.norm(loc - np.asarray(point, dtype=np.float64)[:, None], axis=0)
        i = int(np.argmin(dist))
        if dist[i] > 1e-9 * self._scale:
            raise ValueError(f"no node at {tuple(point)} (nearest {dist[i]:.3g} away)")
        return float(u[c[i]])

    def mass_matrix(self, density: float):
        fe = _skfem()
        basis = fe.Basis(self.mesh, self.element, intorder=4)

        @fe.BilinearForm
        def mass(u, v, w):
            return density * sum(u[k] * v[k] for k in range(self.dim))

        return fe.asm(mass, basis).tocsr()


@dataclass(frozen=True)
class Converged:
    """An answer refined until it moved by less than ``tol``: ``value`` (the finest),
    ``history`` of ``(refinement, dofs, value)``, ``change`` between the last two
    (relative), ``converged = change < tol``."""

    value: float
    history: tuple
    change: float
    tol: float
    extra: dict

    @property
    def converged(self) -> bool:
        return self.change < self.tol

    def as_dict(self) -> dict:
        return {"value": self.value, "change": self.change, "tol": self.tol,
                "converged": self.converged,
                "history": [{"refinement": r, "dofs": n, "value": v} for r, n, v in self.history],
                **self.extra}


def converge(solve: Callable[[int], tuple[float, int, dict]], refinements: Sequence[int],
             tol: float = CONVERGED) -> Converged:
    """Call ``solve(r)`` -> ``(value, dofs, extra)`` for each refinement in turn until
    two successive values differ by less than ``tol`` (relative to the latter)."""
    history = []
    change = math.inf
    extra: dict = {}
    for r in refinements:
        value, dofs, extra = solve(r)
        if history:
            change = abs(value - history[-1][2]) / max(abs(value), 1e-300)
        history.append((int(r), int(dofs), float(value)))
        if change < tol:
            break
    return Converged(history[-1][2], tuple(history), float(change), tol, extra)


# ----------------------------------------------------------------------------------
# The three problems
# ----------------------------------------------------------------------------------


def cantilever_tip(size: Sequence[float], young_modulus: float, poisson_ratio: float,
                   density: float, gravity: float, refinement: int,
                   base_cells: int = 4) -> tuple[float, int, dict]:
    """Mean vertical displacement [m] of the free end face of a beam of ``size``
    (``L, H`` or ``L, W, H``; the last axis up) clamped at ``x = 0`` under gravity
    ``g`` [m/s², along -z]. A grid of ``base_cells`` across the height whose elements
    within a quarter of the height of the clamp (where the stress is singular at the
    clamped edges) are halved ``refinement`` times; 3D is solved on the half
    ``y <= W/2`` with ``u_y = 0`` on the mid-plane. Returns ``(tip, dofs, {})``
    (``tip`` < 0: downward)."""
    dim = len(size)
    L, H = size[0], size[-1]
    lengths = [L] + ([size[1] / 2] if dim == 3 else []) + [H]
    n = int(base_cells)
    axes = [np.linspace(0.0, a, max(1, round(n * a / H)) + 1) for a in lengths]
    mesh = _refine_near(box_mesh(axes), lambda x: x[0], H / 4, int(refinement))
    box = ElasticBox(mesh, young_modulus, poisson_ratio)
    g = np.zeros(dim)
    g[-1] = -density * gravity
    fixed = [box.face_dofs(0, 0.0)]
    if dim == 3:
        fixed.append(box.dofs_on(1, size[1] / 2, 1))  # the mid-plane
    u = box.solve(box.body_force(g), np.unique(np.concatenate(fixed)))
    return box.face_mean(u, 0, L, dim - 1), box.n_dofs, {}


def compression_bulge(size: Sequence[float], young_modulus: float, poisson_ratio: float,
                      strain: float, refinement: int) -> tuple[float, int, dict]:
    """Outward displacement [m] of the centre of a side face ``x = W`` of a block of
    ``size`` bonded to a fixed bottom and to a top platen moved down by ``strain · H``.
    Solved on the quarter (2D: half) ``x, y >= centre`` with ``refinement`` cells
    across the half width. Returns ``(bulge, dofs, {"top_force": N (2D: N/m)})``."""
    dim = len(size)
    H = size[-1]
    halves = [a / 2 for a in size[:-1]]
    n = int(refinement)
    axes = [np.linspace(0.0, a, max(1, round(n * a / halves[0])) + 1) for a in halves]
    axes.append(np.linspace(0.0, H, 2 * max(1, round(n * H / (2 * halves[0]))) + 1))
    box = ElasticBox(box_mesh(axes), young_modulus, poisson_ratio)
    top_z = box.dofs_on(dim - 1, H, dim - 1)
    sym = [box.dofs_on(k, 0.0, k) for k in range(dim - 1)]
    dofs = np.unique(np.concatenate([box.face_dofs(dim - 1, 0.0), box.face_dofs(dim - 1, H)]
                                    + sym))
    values = np.zeros(box.n_dofs)
    values[top_z] = -strain * H
    load = np.zeros(box.n_dofs)
    u = box.solve(load, dofs, values[dofs])
    centre = halves[:1] + [0.0] * (dim - 2) + [H / 2]
    bulge = box.node_value(u, centre, 0)
    force = -float(box.reaction(u, load)[top_z].sum()) * 2 ** (dim - 1)
    return bulge, box.n_dofs, {"top_force": force}


@contextlib.contextmanager
def _quiet_skfem():
    """Silence scikit-fem's notice that a refined mesh's arrays were made contiguous."""
    logger = logging.getLogger("skfem")
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        yield
    finally:
        logger.setLevel(level)


def _refine_near(mesh, distance: Callable[[np.ndarray], np.ndarray], radius: float,
                 halvings: int):
    """``mesh`` with the elements that reach within ``radius`` of a set (``distance(x)``
    of points ``x (dim, n)`` to it) made ``halvings`` times smaller. A round of
    refinement splits a marked triangle into four (half the size) and bisects a
    marked tetrahedron, so 3D takes three rounds per halving."""
    fe = _skfem()
    rounds = halvings * (1 if mesh.p.shape[0] == 2 else 3)
    with _quiet_skfem():
        for _ in range(rounds):
            corners = mesh.p[:, mesh.t]  # (dim, corners, elements)
            mid = corners.mean(axis=1)
            size = np.max(np.linalg.norm(corners - mid[:, None, :], axis=0), axis=0)
            mesh = mesh.refined(np.flatnonzero(distance(mid) - size < radius))
            # contiguous arrays, as the assembly wants them
            cls = fe.MeshTri if mesh.p.shape[0] == 2 else fe.MeshTet
            mesh = cls(np.ascontiguousarray(mesh.p), np.ascontiguousarray(mesh.t))
    return mesh


def indentation_force(size: Sequence[float], young_modulus: float, poisson_ratio: float,
                      radius: float, depth: float, refinement: int,
                      base_cells: int = 4, zone: float = 1.5) -> tuple[float, int, dict]:
    """Force [N] (2D: N/m) of a rigid frictionless circle (sphere) of ``radius`` pressed
    ``depth`` into the centre of the top face of a block of ``size`` on a fixed bottom
    (the small-strain Signorini problem; module docstring). Solved on the quarter
    (2D: half): a grid of ``base_cells`` across the half width whose elements within
    ``zone`` contact radii (``sqrt(R d)``, Hertz's for a sphere) of the contact's
    centre are halved ``refinement`` times. Returns ``(force, dofs, {"contact_radius": m,
    "active_set_iterations": k})``."""
    dim = len(size)
    H = size[-1]
    halves = [a / 2 for a in size[:-1]]
    n = int(base_cells)
    axes = [np.linspace(0.0, a, max(1, round(n * a / halves[0])) + 1) for a in halves]
    axes.append(np.linspace(0.0, H, max(1, round(n * H / halves[0])) + 1))
    centre = np.zeros((dim, 1))
    centre[-1] = H
    contact = math.sqrt(radius * depth)
    mesh = _refine_near(box_mesh(axes), lambda x: np.linalg.norm(x - centre, axis=0),
                        zone * contact, int(refinement))
    box = ElasticBox(mesh, young_modulus, poisson_ratio)
    sym = [box.dofs_on(k, 0.0, k) for k in range(dim - 1)]
    fixed = np.unique(np.concatenate([box.face_dofs(dim - 1, 0.0)] + sym))
    top = np.setdiff1d(box.dofs_on(dim - 1, H, dim - 1), fixed)
    r = np.linalg.norm(box.basis.doflocs[: dim - 1, top], axis=0)
    inside = r < radius
    surface = np.full(len(top), np.inf)
    surface[inside] = radius - np.sqrt(radius**2 - r[inside] ** 2)
    bound = -depth + surface  # u_z <= bound
    load = np.zeros(box.n_dofs)
    active = r < contact  # a start near the answer saves solves
    iterations = 0
    while True:
        iterations += 1
        dofs = np.concatenate([fixed, top[active]])
        values = np.concatenate([np.zeros(len(fixed)), bound[active]])
        u = box.solve(load, dofs, values)
        pressure = -box.reaction(u, load)[top]  # > 0: the indenter pushes down
        new = np.where(active, pressure > 0.0, u[top] > bound + 1e-12 * depth)
        if np.array_equal(new, active):
            break
        if iterations == ACTIVE_SET_ITERATIONS:
            raise RuntimeError(f"the indentation's active set did not settle in "
                               f"{ACTIVE_SET_ITERATIONS} solves")
        active = new
    force = float(pressure[active].sum()) * 2 ** (dim - 1)
    contact_radius = float(r[active].max()) if active.any() else 0.0
    return force, box.n_dofs, {"contact_radius": contact_radius,
                               "active_set_iterations": iterations}


def lowest_frequency(size: Sequence[float], young_modulus: float, poisson_ratio: float,
                     density: float, clamped: Sequence[tuple[int, float]],
                     cells: int = 4) -> float:
    """An estimate [rad/s] of the lowest vibration frequency of a box of ``size``
    with the faces ``(axis, value)`` of ``clamped`` fixed: Rayleigh's quotient
    ``sqrt(uᵀKu / uᵀMu)`` of the static sag ``u`` under a uniform downward body force
    (an upper bound, close for the first mode). It sets the simulator's drag in
    :mod:`~gradelastic_env.bench.fidelity`, so a coarse grid is enough."""
    H = size[-1]
    n = [max(1, round(cells * a / H)) for a in size]
    box = ElasticBox(box_mesh([np.linspace(0.0, a, c + 1) for a, c in zip(size, n)]),
                     young_modulus, poisson_ratio)
    g = np.zeros(len(size))
    g[-1] = -density
    dofs = np.unique(np.concatenate([box.face_dofs(a, v) for a, v in clamped]))
    u = box.solve(box.body_force(g), dofs)
    K, M = box.stiffness, box.mass_matrix(density)
    return float(np.sqrt((u @ (K @ u)) / (u @ (M @ u))))


# ----------------------------------------------------------------------------------
# Hertz
# ----------------------------------------------------------------------------------


def hertz_force(dim: int, young_modulus: float, poisson_ratio: float, radius: float,
                depth: float) -> float | None:
    """Hertz's force of a rigid sphere (3D) pressed ``depth`` into an elastic
    half-space: ``F = 4/3 E* sqrt(R) d^{3/2}``. In 2D (a cylinder, per metre) the
    half-space's force-depth law has no closed form without a reference length (its
    depth grows like ``F log(1/F)``): ``None``."""
    if dim == 2:
        return None
    return 4.0 / 3.0 * plane_strain_modulus(young_modulus, poisson_ratio) * math.sqrt(
        radius) * depth**1.5


def hertz_contact_radius(dim: int, young_modulus: float, poisson_ratio: float,
                         radius: float, force: float) -> float:
    """Hertz's contact radius (2D: half-width) for a force ``F`` [N] (2D: N/m):
    ``a = (3 F R / (4 E*))^{1/3}`` (sphere), ``a = sqrt(4 F R / (π E*))`` (cylinder)."""
    e_star = plane_strain_modulus(young_modulus, poisson_ratio)
    if dim == 2:
        return math.sqrt(4.0 * force * radius / (math.pi * e_star))
    return (3.0 * force * radius / (4.0 * e_star)) ** (1.0 / 3.0)
