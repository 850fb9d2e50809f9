"""SI materials: Young's modulus, Poisson ratio and density mapped onto the model
(issue 15), by a calibration that the model's own small-strain tests measure.

The model (DESIGN.md §2) has two material values: ``stiffness`` ``s`` (the mesh's
``material`` mode: ``k_e = s V_e / Σ_i |q_i|²``) and the world's ``volume_stiffness``
``v`` (the volume energy ``½ κ_e (det F_e - 1)²`` with ``κ_e = v · s V_e``). Under a
uniform strain ``ε`` an element of the full-resolution mesh (a voxel: its rest
offsets have ``Σ q qᵀ = Σ|q|²/d · I``) stores ``s V/(2d) |ε|² + v s V/2 (tr ε)²``:
linear elasticity with the Lamé constants ``μ = s/(2d)`` and ``λ = v s``. So linear
theory gives the first map

    s = 2d μ,   v = λ / (2d μ)   (2D: ν/(2(1-2ν)); 3D: ν/(3(1-2ν)))

with ``μ = E/(2(1+ν))``, ``λ = Eν/((1+ν)(1-2ν))``. In 2D the body is a slab in plane
strain, per metre of thickness: the 2D model's energy per unit area is the energy per
unit volume of a 3D material of the same ``μ, λ`` held at ``ε_zz = 0``, its density
the mass per unit area of a metre-thick slab (kg/m³ times 1 m).

That map is not assumed: :func:`measure_moduli` measures the model's effective
``E, ν`` by a small-strain uniaxial test and a shear test of a block on the
full-resolution mesh, each a static equilibrium found with the simulator's own force
kernels, and :func:`model_parameters` inverts a table of those measurements
(measured by :func:`measure_calibration` and stored as package data,
:data:`CALIBRATION_FILE`; a test measures points of it again;
``python -m gradelastic_env.sim.materials --write`` measures it anew). Both tests are
homogeneous (the boundary conditions admit a uniform strain), so they measure the
material, not the specimen's shape. Measured: linear theory holds to 1.5e-8 over
``ν`` in ``[0, 0.49]``, 2D and 3D (at the test strain of 1e-4, stretch and squeeze
averaged), and the corrected map to 2e-11 on ``E`` and 1.2e-9 on ``ν`` (the shear
test's cubic term): far inside the issue's 3%.

Units: world lengths in metres, times in seconds, so ``E`` in Pa, densities in
kg/m³ (2D: per metre of thickness) and forces in N (2D: N per metre of thickness).
The Poisson ratio is in ``[0, POISSON_RATIO_MAX]``: the volume energy is a
``λ``-like term, ``λ >= 0``, so ``ν < 0`` has no model; and ``v`` grows like
``1/(1 - 2ν)``, with the sub-step (see the README's material table).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cache
from importlib import resources
from pathlib import Path

import numpy as np

from . import checks
from .elastic import element_range_2d, element_range_3d, rest_determinants
from .mesh import build_mesh

__all__ = [
    "POISSON_RATIO_MAX",
    "MaterialTest",
    "lame_parameters",
    "linear_model_parameters",
    "model_parameters",
    "material_moduli",
    "measure_moduli",
    "material_tests",
    "calibration_table",
    "measure_calibration",
    "stored_calibration",
    "write_calibration",
    "CALIBRATION_FILE",
    "CALIBRATION_POISSON_RATIOS",
]

# The largest Poisson ratio a material may have (see the module docstring).
POISSON_RATIO_MAX = 0.49

# The tests' strain: small enough that the model's nonlinearity (the rotation fit,
# det F) moves the moduli by ~1e-4 of themselves, large enough that round-off does not.
TEST_STRAIN = 1e-4
# Blocks of the tests, voxels a side (the strain is uniform: any size gives the same
# moduli; a test checks two).
TEST_VOXELS = {2: 8, 3: 6}
# The static solve stops when no free vertex has a net force above this fraction of
# the force the strain puts on one voxel face (round-off sits near 1e-11 of it).
RESIDUAL_TOL = 1e-10
_ROTATION_TOL = 1e-13
_ROTATION_ITERATIONS = 64


def _check_material(young_modulus, poisson_ratio, dim) -> tuple[float, float, int]:
    young_modulus = checks.positive("young_modulus", young_modulus)
    poisson_ratio = checks.in_range("poisson_ratio", poisson_ratio, 0.0, POISSON_RATIO_MAX)
    if isinstance(dim, bool) or dim not in (2, 3):
        raise checks.ParameterError("dim", "2 or 3", dim)
    return young_modulus, poisson_ratio, int(dim)


def lame_parameters(young_modulus: float, poisson_ratio: float) -> tuple[float, float]:
    """``(μ, λ)`` [Pa] of an isotropic material."""
    E, nu = young_modulus, poisson_ratio
    return E / (2.0 * (1.0 + nu)), E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))


def linear_model_parameters(young_modulus: float, poisson_ratio: float,
                            dim: int) -> tuple[float, float]:
    """``(stiffness, volume_stiffness)`` by linear theory alone (see the module): the
    first map, which the stored measurements (:func:`stored_calibration`) correct."""
    E, nu, dim = _check_material(young_modulus, poisson_ratio, dim)
    mu, lam = lame_parameters(E, nu)
    stiffness = 2.0 * dim * mu
    return stiffness, lam / stiffness


# --- the small-strain tests ----------------------------------------------------------


class _Block:
    """A block of ``n**d`` voxels, 1 m a side, on the full-resolution mesh, with the
    simulator's element kernels as a force function ``f(x) = -∇E(x)``."""

    def __init__(self, dim: int, n: int, stiffness: float, volume_stiffness: float):
        self.dim, self.n = dim, n
        self.h = 1.0 / n
        mesh = build_mesh(np.ones((n,) * dim, dtype=bool), max_level=0, voxel_size=self.h,
                          stiffness=stiffness)
        self.mesh = mesh
        self.stiffness = stiffness
        self.volume_stiffness = volume_stiffness
        self.rest = np.array(mesh.rest_positions, dtype=np.float64)
        self.lattice = np.asarray(mesh.lattice_points)
        self._offsets = np.ascontiguousarray(mesh.element_offsets, dtype=np.int64)
        self._verts = np.ascontiguousarray(mesh.element_vertices, dtype=np.int64)
        self._q = np.array(mesh.element_rest_offsets, dtype=np.float64)
        self._k = np.ascontiguousarray(mesh.element_stiffness, dtype=np.float64)
        E, nnz = mesh.n_elements, len(self._verts)
        self._share = np.zeros(E)
        self._rest_det = rest_determinants(self._offsets, self._q)
        self._rot = np.zeros((E, 1 if dim == 2 else 4))
        if dim == 3:
            self._rot[:, 0] = 1.0
        self._entry_force = np.zeros((nnz, dim))
        self._energy = np.zeros(E)
        self._hits = np.zeros(E, dtype=np.int64)
        self._v = np.zeros_like(self.rest)
        self._K: dict[bytes, np.ndarray] = {}  # the stiffness at rest per set of fixed dofs

    def forces(self, x: np.ndarray) -> np.ndarray:
        """Net elastic force on every vertex at positions ``x`` (the world's kernels,
        no damping): ``-∇E``."""
        n_el = self.mesh.n_elements
        if self.dim == 2:
            element_range_2d(0, n_el, x, self._v, self._offsets, self._verts, self._q, self._q,
                             self._k, self._share, self._rest_det, self._rot,
                             self._entry_force, self._energy, 0.0, self.volume_stiffness,
                             False, 0.0, 0.0, 1.0, True, False)
        else:
            element_range_3d(0, n_el, x, self._v, self._offsets, self._verts, self._q, self._q,
                             self._k, self._share, self._rest_det, self._rot,
                             self._entry_force, self._energy, self._hits, 0.0,
                             self.volume_stiffness, False, 0.0, 0.0, 1.0,
                             _ROTATION_ITERATIONS, _ROTATION_TOL, False)
        f = np.zeros_like(x)
        np.add.at(f, self._verts, self._entry_force)
        return f

    def face(self, axis: int, side: int) -> np.ndarray:
        """The vertices on the block's face ``x[axis] = side`` (0 or 1 m)."""
        return np.flatnonzero(self.lattice[:, axis] == side * self.n)

    def solve(self, fixed: np.ndarray, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Static equilibrium with the dofs ``fixed (V, d)`` (bool) held where ``x0``
        puts them and every other dof free of net force; returns ``(x, f)`` with ``f``
        the net elastic force (at the fixed dofs: minus the reaction).

        Newton's method on the free dofs with the stiffness at rest (the chord method:
        at a small strain each iteration gains ~``TEST_STRAIN``), the stiffness by
        central differences of the force kernel."""
        free = np.flatnonzero(~fixed.ravel())
        x = x0.copy()
        scale = self.stiffness * TEST_STRAIN * self.h ** (self.dim - 1)
        if free.size:
            key = fixed.tobytes()
            if key not in self._K:
                self._K[key] = self._stiffness(free)
            K = self._K[key]
            for _ in range(50):
                f = self.forces(x)
                residual = f.ravel()[free]
                if np.max(np.abs(residual)) <= RESIDUAL_TOL * scale:
                    break
                x.ravel()[free] += np.linalg.solve(K, residual)
            else:
                raise RuntimeError(
                    f"the {self.dim}D static test did not converge: largest net force "
                    f"{np.max(np.abs(residual)):.3g} N, tolerance {RESIDUAL_TOL * scale:.3g} N")
        return x, self.forces(x)

    def _stiffness(self, free: np.ndarray) -> np.ndarray:
        """``K = -∂f/∂x`` at rest over the free dofs, by central differences."""
        step = 1e-4 * self.h
        K = np.empty((free.size, free.size))
        x = self.rest.copy()
        flat = x.ravel()
        for col, dof in enumerate(free):
            flat[dof] += step
            fp = self.forces(x).ravel()[free]
            flat[dof] -= 2.0 * step
            fm = self.forces(x).ravel()[free]
            flat[dof] += step
            K[:, col] = (fm - fp) / (2.0 * step)
        return 0.5 * (K + K.T)


@dataclass(frozen=True)
class MaterialTest:
    """What the two small-strain tests of one model measured (SI; 2D interpreted as
    plane strain). ``young_modulus`` from the uniaxial test's stress over strain,
    ``shear_modulus`` from the shear test, ``poisson_ratio`` from the two
    (``E/(2G) - 1``), ``lateral_poisson_ratio`` from the uniaxial test's lateral
    contraction (the same number for an isotropic model: a test checks it)."""

    dim: int
    young_modulus: float
    poisson_ratio: float
    shear_modulus: float
    lateral_poisson_ratio: float
    # as measured on the 2D model, before the plane-strain reading (3D: the same)
    in_plane_young_modulus: float
    in_plane_poisson_ratio: float


def _uniaxial(block: _Block, strain: float) -> tuple[float, float]:
    """``(E_d, ν_d)`` of the model as it is (2D: in plane): the block stretched by
    ``strain`` along its last axis between two frictionless grips (the end faces held
    at their stretched height, free to slide), its sides free. A uniform strain
    satisfies these conditions (the pins against rigid motion are placed where it
    leaves them), so the whole block is a uniaxial-stress specimen."""
    d, n = block.dim, block.n
    axis = d - 1
    x0 = block.rest.copy()
    bottom, top = block.face(axis, 0), block.face(axis, 1)
    x0[top, axis] *= 1.0 + strain
    fixed = np.zeros(x0.shape, dtype=bool)
    fixed[bottom, axis] = fixed[top, axis] = True
    # the rigid motions in the grips' plane: the bottom face's centre pinned, and
    # (3D) its point on the x axis held in y; a uniform strain leaves both where they are
    lat = block.lattice
    centre = np.flatnonzero((lat[:, axis] == 0) & np.all(lat[:, :axis] == n // 2, axis=1))
    fixed[centre, :axis] = True
    if d == 3:
        on_x = np.flatnonzero((lat[:, 2] == 0) & (lat[:, 0] == n) & (lat[:, 1] == n // 2))
        fixed[on_x, 1] = True
    x, f = block.solve(fixed, x0)
    stress = -f[top, axis].sum() / 1.0  # the grip's force over the face's 1 m^(d-1)
    # lateral strain: the mean width between the two side faces normal to axis 0
    left, right = block.face(0, 0), block.face(0, 1)
    lateral = x[right, 0].mean() - x[left, 0].mean() - 1.0
    return stress / strain, -lateral / strain


def _shear(block: _Block, strain: float) -> float:
    """``G`` of the model: every boundary vertex moved by the simple shear ``u_0 =
    strain · x_last`` (the interior free); the force the top face needs along axis 0
    over its area, over the strain. (A uniform shear stress puts no force along axis 0
    on the other faces' vertices of the top face.)"""
    d = block.dim
    axis = d - 1
    x0 = block.rest.copy()
    boundary = np.unique(np.concatenate([block.face(a, s) for a in range(d) for s in (0, 1)]))
    x0[boundary, 0] += strain * block.rest[boundary, axis]
    fixed = np.zeros(x0.shape, dtype=bool)
    fixed[boundary] = True
    x, f = block.solve(fixed, x0)
    top = block.face(axis, 1)
    return -f[top, 0].sum() / strain


def material_tests(stiffness: float, volume_stiffness: float, dim: int, *,
                   voxels: int | None = None, strain: float = TEST_STRAIN) -> MaterialTest:
    """The uniaxial and the shear test of the model with ``stiffness`` (the mesh's
    material mode) and ``volume_stiffness`` (the world's) on a block of ``voxels`` a
    side (default :data:`TEST_VOXELS`), each at ``+strain`` and ``-strain`` (a stretch
    and a squeeze; their mean is the modulus at rest, the nonlinearity's first-order
    share cancelled)."""
    stiffness = checks.positive("stiffness", stiffness)
    volume_stiffness = checks.non_negative("volume_stiffness", volume_stiffness)
    if isinstance(dim, bool) or dim not in (2, 3):
        raise checks.ParameterError("dim", "2 or 3", dim)
    voxels = TEST_VOXELS[dim] if voxels is None else checks.integer("voxels", voxels, 2)
    if voxels % 2:
        raise checks.ParameterError("voxels", "an even integer >= 2", voxels)
    strain = checks.in_range("strain", strain, 0.0, 0.01, low_open=True)
    block = _Block(dim, voxels, stiffness, volume_stiffness)
    stretch, squeeze = _uniaxial(block, strain), _uniaxial(block, -strain)
    E_d = 0.5 * (stretch[0] + squeeze[0])
    nu_lateral_d = 0.5 * (stretch[1] + squeeze[1])
    G = 0.5 * (_shear(block, strain) + _shear(block, -strain))
    nu_d = E_d / (2.0 * G) - 1.0
    if dim == 2:  # plane strain: E_2D = E/(1-ν²), ν_2D = ν/(1-ν)
        nu = nu_d / (1.0 + nu_d)
        E = E_d * (1.0 - nu * nu)
        nu_lateral = nu_lateral_d / (1.0 + nu_lateral_d)
    else:
        nu, E, nu_lateral = nu_d, E_d, nu_lateral_d
    return MaterialTest(dim=dim, young_modulus=float(E), poisson_ratio=float(nu),
                        shear_modulus=float(G), lateral_poisson_ratio=float(nu_lateral),
                        in_plane_young_modulus=float(E_d), in_plane_poisson_ratio=float(nu_d))


def measure_moduli(stiffness: float, volume_stiffness: float, dim: int, *,
                   voxels: int | None = None, strain: float = TEST_STRAIN) -> tuple[float, float]:
    """The model's effective ``(E [Pa], ν)`` measured on the full-resolution mesh by a
    small-strain uniaxial test and a shear test (:func:`material_tests`; 2D read as
    plane strain)."""
    t = material_tests(stiffness, volume_stiffness, dim, voxels=voxels, strain=strain)
    return t.young_modulus, t.poisson_ratio


# --- the calibration -----------------------------------------------------------------

# The Poisson ratios the calibration measures (the map interpolates between them).
CALIBRATION_POISSON_RATIOS = (0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.425, 0.45,
                              0.46, 0.47, 0.48, 0.49)
# The stored calibration (package data beside this module), as measure_calibration()
# writes it.
CALIBRATION_FILE = "materials_calibration.json"


def measure_calibration(poisson_ratios=CALIBRATION_POISSON_RATIOS, dims=(2, 3),
                        voxels: int | None = None) -> list[dict]:
    """Measure the linear-theory map (:func:`linear_model_parameters`) at each Poisson
    ratio and dimension: rows ``{"dim", "poisson_ratio", "stiffness",
    "volume_stiffness", "young_modulus_ratio", "measured_poisson_ratio"}``, with
    ``young_modulus_ratio`` the measured ``E`` over the requested one (``E = 1 Pa``:
    the model is linear in the stiffness, so the ratio holds for any ``E``)."""
    rows = []
    for dim in dims:
        for nu in poisson_ratios:
            s, v = linear_model_parameters(1.0, nu, dim)
            E, nu_m = measure_moduli(s, v, dim, voxels=voxels)
            rows.append({"dim": int(dim), "poisson_ratio": float(nu), "stiffness": s,
                         "volume_stiffness": v, "young_modulus_ratio": E,
                         "measured_poisson_ratio": nu_m})
    return rows


@cache
def _stored_calibration() -> dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per dimension ``(ν, E ratio, ν ratio)`` of the stored calibration: the measured
    ``E`` and the requested ``ν`` over the measured one (at ``ν = 0``, where the model
    has no volume term and ``ν = 0`` exactly, the next point's, so that the correction
    keeps ``ν = 0`` at ``volume_stiffness = 0``)."""
    rows = stored_calibration()
    out = {}
    for dim in (2, 3):
        mine = sorted((r for r in rows if r["dim"] == dim), key=lambda r: r["poisson_ratio"])
        nu = np.array([r["poisson_ratio"] for r in mine])
        nu_measured = np.array([r["measured_poisson_ratio"] for r in mine])
        nu_ratio = np.divide(nu, nu_measured, out=np.ones_like(nu), where=nu > 0)
        nu_ratio[nu == 0] = nu_ratio[np.flatnonzero(nu > 0)[0]]
        out[dim] = (nu, np.array([r["young_modulus_ratio"] for r in mine]), nu_ratio)
        for a in out[dim]:
            a.flags.writeable = False
    return out


def model_parameters(young_modulus: float, poisson_ratio: float, dim: int) -> tuple[float, float]:
    """``(stiffness, volume_stiffness)``: the mesh's material-mode ``stiffness``
    (:func:`~gradelastic_env.sim.mesh.build_mesh`) and the world's ``volume_stiffness``
    whose full-resolution model has Young's modulus ``young_modulus`` [Pa] and Poisson
    ratio ``poisson_ratio`` (in ``[0, POISSON_RATIO_MAX]``; 2D: plane strain, per metre
    of thickness).

    Linear theory (:func:`linear_model_parameters`) corrected by the stored
    measurements (:data:`CALIBRATION_FILE`): the requested ratio times the measured
    ratio of requested to effective ``ν`` at it, then the stiffness over the measured
    ``E`` ratio (both interpolated between the measured ratios; the measured errors
    are ~1e-8, the corrected map's 2e-11 on ``E``; ``ν = 0`` stays exactly 0, no
    volume term)."""
    E, nu, dim = _check_material(young_modulus, poisson_ratio, dim)
    ratios, e_ratio, nu_ratio = _stored_calibration()[dim]
    nu_model = min(nu * float(np.interp(nu, ratios, nu_ratio)), POISSON_RATIO_MAX)
    s, v = linear_model_parameters(E, nu_model, dim)
    return s / float(np.interp(nu_model, ratios, e_ratio)), v


def material_moduli(stiffness: float, volume_stiffness: float, dim: int) -> tuple[float, float]:
    """The inverse of :func:`model_parameters`: the ``(E [Pa], ν)`` of the
    full-resolution model with ``stiffness`` and ``volume_stiffness`` (linear theory,
    ``ν = d v / (1 + 2 d v)``, ``E = s (1 + ν) / d``, with the stored measured
    correction; a ``volume_stiffness`` past ``POISSON_RATIO_MAX`` has ``ν`` up to 0.5
    by linear theory, its correction taken at the last measured ratio)."""
    stiffness = checks.positive("stiffness", stiffness)
    v = checks.non_negative("volume_stiffness", volume_stiffness)
    if isinstance(dim, bool) or dim not in (2, 3):
        raise checks.ParameterError("dim", "2 or 3", dim)
    nu_model = dim * v / (1.0 + 2.0 * dim * v)
    ratios, e_ratio, nu_ratio = _stored_calibration()[int(dim)]
    E = stiffness * (1.0 + nu_model) / dim * float(np.interp(nu_model, ratios, e_ratio))
    return E, nu_model / float(np.interp(nu_model, ratios, nu_ratio))


def calibration_table(poisson_ratios=CALIBRATION_POISSON_RATIOS, dims=(2, 3),
                      young_modulus: float = 1.0e4, *, voxels: int | None = None) -> list[dict]:
    """The calibration as it holds now: for each dimension and Poisson ratio, the
    requested ``young_modulus`` [Pa] and ``poisson_ratio`` and what the model given
    :func:`model_parameters` of them measures (:func:`measure_moduli`, run now:
    ~1 s per 3D row). Rows ``{"dim", "poisson_ratio", "young_modulus",
    "measured_young_modulus", "measured_poisson_ratio"}``."""
    young_modulus = checks.positive("young_modulus", young_modulus)
    rows = []
    for dim in dims:
        for nu in poisson_ratios:
            s, v = model_parameters(young_modulus, nu, dim)
            E_m, nu_m = measure_moduli(s, v, dim, voxels=voxels)
            rows.append({"dim": int(dim), "poisson_ratio": float(nu),
                         "young_modulus": young_modulus, "measured_young_modulus": float(E_m),
                         "measured_poisson_ratio": float(nu_m)})
    return rows


def stored_calibration() -> list[dict]:
    """The stored rows of :func:`measure_calibration` (:data:`CALIBRATION_FILE`), which
    :func:`model_parameters` inverts."""
    text = resources.files(__package__).joinpath(CALIBRATION_FILE).read_text(encoding="utf-8")
    return json.loads(text)["rows"]


def write_calibration(path=None, voxels: int | None = None) -> list[dict]:
    """Measure the calibration (:func:`measure_calibration`) and store it as
    :data:`CALIBRATION_FILE` beside this module (or at ``path``)."""
    rows = measure_calibration(voxels=voxels)
    target = Path(__file__).with_name(CALIBRATION_FILE) if path is None else Path(path)
    doc = {"about": "Measured by gradelastic_env.sim.materials.measure_calibration(): the "
                    "small-strain uniaxial and shear tests of the linear-theory map on the "
                    "full-resolution mesh (python -m gradelastic_env.sim.materials --write).",
           "test_strain": TEST_STRAIN, "test_voxels": {str(k): v for k, v in TEST_VOXELS.items()},
           "rows": rows}
    target.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    _stored_calibration.cache_clear()
    return rows


def _main(argv=None) -> None:
    import argparse

    parser = argparse.ArgumentParser(
        prog="python -m gradelastic_env.sim.materials",
        description="Measure the SI-material calibration and print it (--write: store it).")
    parser.add_argument("--write", action="store_true",
                        help=f"store the measured calibration as {CALIBRATION_FILE}")
    args = parser.parse_args(argv)
    if args.write:
        write_calibration()
    print(f"{'dim':>3} {'nu':>6} {'E':>10} {'E measured':>12} {'nu measured':>12}")
    for r in calibration_table():
        print(f"{r['dim']:>3} {r['poisson_ratio']:>6.3f} {r['young_modulus']:>10.4g} "
              f"{r['measured_young_modulus']:>12.6g} {r['measured_poisson_ratio']:>12.6f}")


if __name__ == "__main__":
    _main()
