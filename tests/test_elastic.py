"""Elastic-element kernels against a plain NumPy reference and physics invariants."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from gradelastic_env.sim import elastic as el
from gradelastic_env.sim.contact import surface_triangles
from gradelastic_env.sim.mesh import build_mesh, loop_signed_area
from gradelastic_env.sim.voxels import make_shape

# ----------------------------------------------------------------------------------
# NumPy reference (independent of the kernels: SVD with the sign fix for R)
# ----------------------------------------------------------------------------------


def ref_rotation(A: np.ndarray) -> np.ndarray:
    """Proper rotation maximising tr(Rᵀ A): SVD with the reflection sign fix."""
    U, _, Vt = np.linalg.svd(A)
    D = np.eye(len(A))
    D[-1, -1] = np.sign(np.linalg.det(U @ Vt))
    return U @ D @ Vt


def ref_element_forces(mesh, x, v, q, damping=0.0, volume_stiffness=0.0):
    """Per-entry forces (nnz, d) and total energy, element by element in NumPy."""
    d = mesh.dim
    off = mesh.element_offsets
    k = mesh.element_stiffness
    share = mesh.density * mesh.element_volume / np.diff(off)
    force = np.zeros((len(mesh.element_vertices), d))
    energy = 0.0
    for e in range(mesh.n_elements):
        sl = slice(off[e], off[e + 1])
        ids = mesh.element_vertices[sl]
        qe = q[sl]
        xe = x[ids]
        p = xe - xe.mean(axis=0)
        A = p.T @ qe
        R = ref_rotation(A)
        diff = qe @ R.T - p
        force[sl] = k[e] * diff
        energy += 0.5 * k[e] * np.sum(diff**2)
        if volume_stiffness > 0:
            # ½ κ (det F - 1)², F = A S⁻¹: -∂/∂x_i = -κ (J - 1) J F⁻ᵀ S⁻¹ q_i
            Si = np.linalg.inv(qe.T @ qe)
            F = A @ Si
            J = np.linalg.det(F)
            kappa = volume_stiffness * k[e] * np.sum(qe**2)
            force[sl] -= kappa * (J - 1) * qe @ (J * np.linalg.inv(F).T @ Si).T
            energy += 0.5 * kappa * (J - 1) ** 2
        if damping > 0:
            ve = v[ids]
            vcm = ve.mean(axis=0)
            u = ve - vcm
            if d == 2:
                om = np.sum(p[:, 0] * u[:, 1] - p[:, 1] * u[:, 0]) / np.sum(p**2)
                rigid = vcm + om * np.stack([-p[:, 1], p[:, 0]], axis=1)
            else:
                L = np.cross(p, u).sum(axis=0)
                inertia = np.sum(p**2) * np.eye(3) - p.T @ p
                om = np.linalg.solve(inertia, L)
                rigid = vcm + np.cross(om, p)
            force[sl] -= damping * share[e] * (ve - rigid)
    return force, energy


def gather(mesh, entry_force):
    f = np.zeros((mesh.n_vertices, mesh.dim))
    np.add.at(f, mesh.element_vertices, entry_force)
    return f


# ----------------------------------------------------------------------------------
# Helpers
# ----------------------------------------------------------------------------------


class Kern:
    """The kernels' arrays for one mesh (what World allocates)."""

    def __init__(self, mesh):
        self.mesh = mesh
        d = mesh.dim
        self.q = np.array(mesh.element_rest_offsets)
        self.q0 = self.q.copy()
        E = mesh.n_elements
        self.rot = np.zeros((E, 1)) if d == 2 else np.tile([1.0, 0.0, 0.0, 0.0], (E, 1))
        self.ef = np.zeros((len(mesh.element_vertices), d))
        self.ee = np.zeros(E)
        self.share = mesh.density * mesh.element_volume / np.diff(mesh.element_offsets)
        self.rest_det = el.rest_determinants(mesh.element_offsets, self.q0)
        self.inv_mass = 1.0 / np.asarray(mesh.vertex_mass)

    def forces(self, x, v=None, damping=0.0, volume_stiffness=0.0, plastic=False, yield_strain=0.0,
               creep_dt=0.0, cap=1.0, max_iter=100, tol=1e-14, parallel=False):
        """The element pass of the world's kernels; ``parallel``: in the chunks the
        ``prange`` loop splits it into (two threads)."""
        v = np.zeros_like(x) if v is None else v
        m = self.mesh
        for lo, hi in chunks(m.n_elements, parallel):
            element_range(lo, hi, x, v, m.element_offsets, m.element_vertices, self.q, self.q0,
                          m.element_stiffness, self.share, self.rest_det, self.rot, self.ef,
                          self.ee, damping, volume_stiffness, plastic, yield_strain, creep_dt, cap,
                          max_iter, tol)
        return self.ef.copy(), el.sum_energy(self.ee)

    def step(self, x, v, dt, damping=0.0, parallel=False, **kw):
        self.forces(x, v, damping=damping, parallel=parallel, **kw)
        m = self.mesh
        d = m.dim
        for lo, hi in chunks(m.n_vertices, parallel):
            vertex_range(lo, hi, x, v, self.inv_mass, m.vertex_incidence_offsets,
                         m.vertex_incidence, self.ef, np.zeros(d), False, dt, 0.0, 0.0,
                         np.zeros((0, d)), np.zeros(0), np.zeros(0))


def chunks(n, parallel, threads=2):
    """The ranges a pass runs over: all at once, or the ``prange`` chunks."""
    if not parallel:
        return [(0, n)]
    nc = el.n_chunks(n, threads)
    return [(n * c // nc, n * (c + 1) // nc) for c in range(nc)]


def element_range(lo, hi, x, v, offsets, verts, q, q0, k, share, rest_det, rot, ef, ee,
                  damping, volume_stiffness, plastic, yield_strain, creep_dt, cap, max_iter, tol):
    if x.shape[1] == 2:
        el.element_range_2d(lo, hi, x, v, offsets, verts, q, q0, k, share, rest_det, rot, ef, ee,
                            damping, volume_stiffness, plastic, yield_strain, creep_dt, cap, True,
                            False)
    else:
        el.element_range_3d(lo, hi, x, v, offsets, verts, q, q0, k, share, rest_det, rot, ef, ee,
                            np.zeros(len(rot), dtype=np.int64), damping, volume_stiffness, plastic,
                            yield_strain, creep_dt, cap, max_iter, tol, False)


def vertex_range(lo, hi, x, v, *args):
    (el.vertex_range_2d if x.shape[1] == 2 else el.vertex_range_3d)(lo, hi, x, v, *args)


def vertex_pass(x, v, *args, parallel=False):
    for lo, hi in chunks(x.shape[0], parallel):
        vertex_range(lo, hi, x, v, *args)


def random_rotation(d, rng):
    A = rng.normal(size=(d, d))
    Q, _ = np.linalg.qr(A)
    if np.linalg.det(Q) < 0:
        Q[:, 0] *= -1
    return Q


MESHES = {
    # gradational meshes: level-1/2 elements carry hanging vertices
    2: lambda: build_mesh(make_shape("ball", 2, 16), grade=0),
    3: lambda: build_mesh(make_shape("ball", 3, 8), grade=0),
}


@pytest.fixture(scope="module", params=[2, 3], ids=["2d", "3d"])
def mesh(request):
    m = MESHES[request.param]()
    assert m.element_level.max() >= 1  # mixed sizes, hanging vertices
    return m


def deformed(mesh, rng, amount=0.3):
    x = np.array(mesh.rest_positions)
    return x + amount * rng.normal(size=x.shape)


# ----------------------------------------------------------------------------------
# Tests
# ----------------------------------------------------------------------------------


@pytest.mark.parametrize("damping,vol", [(0.0, 0.0), (2.0, 0.0), (0.0, 0.6), (1.5, 3.0)])
def test_kernel_matches_numpy_reference(mesh, damping, vol):
    rng = np.random.default_rng(1)
    kern = Kern(mesh)
    x = deformed(mesh, rng) @ random_rotation(mesh.dim, rng).T
    v = rng.normal(size=x.shape)
    ef, energy = kern.forces(x, v, damping=damping, volume_stiffness=vol)
    ref, ref_energy = ref_element_forces(mesh, x, v, kern.q, damping=damping,
                                         volume_stiffness=vol)
    np.testing.assert_allclose(ef, ref, atol=1e-9 * np.abs(ref).max())
    assert energy == pytest.approx(ref_energy, rel=1e-10)


def test_zero_force_at_rest_and_under_rigid_motion(mesh):
    rng = np.random.default_rng(2)
    kern = Kern(mesh)
    x0 = np.array(mesh.rest_positions)
    ef, energy = kern.forces(x0)
    assert np.abs(ef).max() < 1e-12 and energy < 1e-20
    for _ in range(5):
        R = random_rotation(mesh.dim, rng)
        x = x0 @ R.T + rng.normal(size=mesh.dim) * 10
        ef, energy = kern.forces(x)
        scale = mesh.element_stiffness.max() * mesh.voxel_size
        assert np.abs(ef).max() < 1e-9 * scale
        assert energy < 1e-16 * scale


def test_net_force_and_torque_zero_per_element(mesh):
    rng = np.random.default_rng(3)
    kern = Kern(mesh)
    x = deformed(mesh, rng, 0.4)
    v = rng.normal(size=x.shape)
    for damping, vol in ((0.0, 0.0), (3.0, 0.5), (0.0, 10.0)):
        ef, _ = kern.forces(x, v, damping=damping, volume_stiffness=vol)
        off = mesh.element_offsets
        for e in range(mesh.n_elements):
            sl = slice(off[e], off[e + 1])
            f = ef[sl]
            p = x[mesh.element_vertices[sl]]
            p = p - p.mean(axis=0)
            scale = np.abs(f).max() * np.abs(p).max() + 1e-30
            assert np.abs(f.sum(axis=0)).max() < 1e-12 * scale / np.abs(p).max()
            torque = np.cross(p, f) if mesh.dim == 3 else p[:, 0] * f[:, 1] - p[:, 1] * f[:, 0]
            assert np.abs(torque.sum(axis=0)).max() < 1e-10 * scale


@pytest.mark.parametrize("vol", [0.0, 1.0, 30.0])
def test_force_is_minus_energy_gradient(mesh, vol):
    """f = -∇E by central differences, also with the volume energy on (whose force
    -κ (J - 1) cof(F) S⁻¹ q_i is derived by hand) and on inverted elements."""
    rng = np.random.default_rng(4)
    kern = Kern(mesh)
    x = deformed(mesh, rng, 0.2 if vol == 0.0 else 0.35)
    ef, _ = kern.forces(x, volume_stiffness=vol)
    f = gather(mesh, ef)
    h = 1e-6
    for i in rng.choice(mesh.n_vertices, 5, replace=False):
        for a in range(mesh.dim):
            xp = x.copy()
            xm = x.copy()
            xp[i, a] += h
            xm[i, a] -= h
            grad = (kern.forces(xp, volume_stiffness=vol)[1]
                    - kern.forces(xm, volume_stiffness=vol)[1]) / (2 * h)
            # reached: 2e-9 of the largest force (truncation and round-off at h)
            assert -grad == pytest.approx(f[i, a], abs=1e-8 * np.abs(f).max())


def test_2d_closed_form_matches_svd_reference_and_is_proper():
    rng = np.random.default_rng(5)
    for _ in range(500):
        A = rng.normal(size=(2, 2))
        theta = el.rotation_2d(A[0, 0], A[0, 1], A[1, 0], A[1, 1], 0.0, 1.0)
        R = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
        np.testing.assert_allclose(R, ref_rotation(A), atol=1e-9)
        assert np.linalg.det(R) == pytest.approx(1.0)
    # a perfectly mirrored square: both atan2 arguments vanish, the angle is kept
    assert el.rotation_2d(-1.0, 0.0, 0.0, 1.0, 0.3, 2.0) == 0.3


def test_3d_iteration_matches_svd_reference_and_is_proper():
    rng = np.random.default_rng(6)
    for trial in range(300):
        A = rng.normal(size=(3, 3))
        if trial % 3 == 0:  # near-rotations, far from the start, and inverted ones
            A = random_rotation(3, rng) @ np.diag(rng.uniform(0.5, 1.5, 3))
        if trial % 2:
            A[:, 0] *= -1  # det < 0: an inverted element
        q0 = rng.normal(size=4)
        q0 /= np.linalg.norm(q0)
        # Linear convergence: inverted A with close smaller singular values needs
        # thousands of iterations from a random start (in a simulation the warm
        # start spreads them over the sub-steps).
        q = el.extract_rotation_3d(*A.ravel(), *q0, 20000, 1e-15)
        R = np.array(el.quat_to_matrix(*q)).reshape(3, 3)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        ref = ref_rotation(A)
        # Both must reach the same optimum of tr(Rᵀ A) (R itself is unique unless
        # the two smallest singular values tie, which random matrices avoid).
        assert np.trace(R.T @ A) == pytest.approx(np.trace(ref.T @ A), rel=1e-9, abs=1e-9)
        np.testing.assert_allclose(R, ref, atol=1e-6)


def test_3d_warm_start_converges_geometrically():
    rng = np.random.default_rng(7)
    R0 = random_rotation(3, rng)
    A = R0 @ np.diag([1.1, 0.9, 1.0])
    q = el.extract_rotation_3d(*A.ravel(), 1.0, 0.0, 0.0, 0.0, 500, 1e-15)
    # the element turns a little further (one sub-step's worth), warm start from q
    w = 0.01 * rng.normal(size=3)
    K = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    U, _, Vt = np.linalg.svd(np.eye(3) + K + 0.5 * K @ K)
    A2 = (U @ Vt) @ A
    ref = ref_rotation(A2)
    errors = []
    for iters in (0, 4, 40):
        q2 = el.extract_rotation_3d(*A2.ravel(), *q, iters, 0.0)
        errors.append(np.abs(np.array(el.quat_to_matrix(*q2)).reshape(3, 3) - ref).max())
    assert errors[1] < errors[0] / 20  # linear rate ~ σ_max / tr S ≈ 1/3 per iteration
    assert errors[2] < 1e-12


def test_3d_iteration_reports_convergence_and_counts_cap_hits():
    rng = np.random.default_rng(13)
    A = random_rotation(3, rng) @ np.diag([1.3, 0.8, 1.0])
    *_, ok = el.extract_rotation_3d_converged(*A.ravel(), 1.0, 0.0, 0.0, 0.0, 3, 1e-12)
    assert not ok  # 3 iterations from the identity do not reach 1e-12
    *q, ok = el.extract_rotation_3d_converged(*A.ravel(), 1.0, 0.0, 0.0, 0.0, 500, 1e-12)
    assert ok
    np.testing.assert_allclose(np.array(el.quat_to_matrix(*q)).reshape(3, 3), ref_rotation(A),
                               atol=1e-13)  # reached: 1.4e-14
    assert el.extract_rotation_3d(*A.ravel(), 1.0, 0.0, 0.0, 0.0, 500, 1e-12) == tuple(q)
    # the element pass counts, per element, the solves that hit the cap
    mesh = MESHES[3]()
    kern = Kern(mesh)
    x = deformed(mesh, rng, 0.3) @ random_rotation(3, rng).T
    m = mesh
    hits = np.zeros(m.n_elements, dtype=np.int64)
    for max_iter, fixed in ((2, False), (2, False), (2, True)):
        el.element_range_3d(0, m.n_elements, x, np.zeros_like(x), m.element_offsets,
                            m.element_vertices, kern.q, kern.q0, m.element_stiffness,
                            kern.share, kern.rest_det, kern.rot, kern.ef, kern.ee, hits,
                            0.0, 0.0, False, 0.0, 0.0, 1.0, max_iter, 1e-12, fixed)
    np.testing.assert_array_equal(hits, 2)  # the fixed-rotation call is not counted
    el.element_range_3d(0, m.n_elements, x, np.zeros_like(x), m.element_offsets,
                        m.element_vertices, kern.q, kern.q0, m.element_stiffness, kern.share,
                        kern.rest_det, kern.rot, kern.ef, kern.ee, hits, 0.0, 0.0, False, 0.0,
                        0.0, 1.0, 5000, 1e-12, False)
    np.testing.assert_array_equal(hits, 2)  # converged: no further count


def test_serial_and_parallel_paths_agree(mesh):
    rng = np.random.default_rng(8)
    ks, kp = Kern(mesh), Kern(mesh)
    x0 = deformed(mesh, rng, 0.3)
    v0 = rng.normal(size=x0.shape)
    xs, vs, xp, vp = x0.copy(), v0.copy(), x0.copy(), v0.copy()
    dt = 0.2 / np.sqrt(mesh.element_stiffness.max() / mesh.vertex_mass.min())
    for _ in range(50):
        ks.step(xs, vs, dt, damping=0.5, max_iter=3, tol=1e-10)
        kp.step(xp, vp, dt, damping=0.5, max_iter=3, tol=1e-10, parallel=True)
    scale = np.abs(xs).max()
    np.testing.assert_allclose(xp, xs, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(vp, vs, rtol=0, atol=1e-9 * np.abs(vs).max())
    np.testing.assert_allclose(kp.rot, ks.rot, atol=1e-12)


def test_damping_spares_rigid_motion(mesh):
    rng = np.random.default_rng(9)
    kern = Kern(mesh)
    x = np.array(mesh.rest_positions) + 1.0
    c = x.mean(axis=0)
    p = x - c
    vcm = rng.normal(size=mesh.dim)
    if mesh.dim == 2:
        v = vcm + 0.7 * np.stack([-p[:, 1], p[:, 0]], axis=1)
    else:
        v = vcm + np.cross(rng.normal(size=3), p)
    ef, _ = kern.forces(x, v, damping=5.0)
    assert np.abs(ef).max() < 1e-10 * np.abs(v).max()
    # non-rigid motion is damped: the damping force does negative work
    vn = rng.normal(size=x.shape)
    ef, _ = kern.forces(x, vn, damping=5.0)
    power = np.sum(gather(mesh, ef) * vn)
    assert power < 0


def test_inverted_element_recovers():
    """A single square / cube mirrored inside-out returns to its non-inverted shape."""
    for d in (2, 3):
        mesh = build_mesh(np.ones((2,) * d, dtype=bool), max_level=1)  # one 2x2(x2) element
        assert mesh.n_elements == 1
        kern = Kern(mesh)
        x = np.array(mesh.rest_positions)
        x[:, 0] = 2.0 - x[:, 0]  # mirror: every offset reflected
        x[:, 1] += 0.05 * np.arange(len(x)) / len(x)  # break the perfect symmetry a bit
        v = np.zeros_like(x)
        dt = 0.3 / np.sqrt(mesh.element_stiffness.max() / mesh.vertex_mass.min())
        for _ in range(3000):
            kern.step(x, v, dt, damping=2.0, max_iter=4, tol=1e-12)
        _, energy = kern.forces(x)
        assert energy < 1e-8
        p = x[mesh.element_vertices] - x.mean(axis=0)
        A = p.T @ kern.q
        assert np.linalg.det(A) > 0  # oriented like the rest shape, not mirrored


def test_squashed_element_recovers():
    mesh = build_mesh(np.ones((2, 2), dtype=bool), max_level=1)
    for vol in (0.0, 1.0):
        kern = Kern(mesh)
        x = np.array(mesh.rest_positions)
        x[:, 1] = 1.0  # flat
        v = np.zeros_like(x)
        dt = 0.3 / np.sqrt(mesh.element_stiffness.max() / mesh.vertex_mass.min())
        for _ in range(3000):
            kern.step(x, v, dt, damping=2.0, volume_stiffness=vol)
        assert kern.forces(x, volume_stiffness=vol)[1] < 1e-8


@pytest.mark.parametrize("dim", [2, 3])
def test_volume_energy_spares_volume_preserving_strain_and_charges_volume_change(dim):
    mesh = build_mesh(np.ones((2,) * dim, dtype=bool), max_level=1)  # one square / cube
    kern = Kern(mesh)
    x0 = np.array(mesh.rest_positions)
    kappa = 5.0 * mesh.element_stiffness[0] * np.sum(kern.q**2)
    stretch = np.ones(dim)
    stretch[0], stretch[1] = 1.25, 1 / 1.25  # area/volume-preserving: J = 1
    f0, e0 = kern.forces(x0 * stretch)
    f5, e5 = kern.forces(x0 * stretch, volume_stiffness=5.0)
    np.testing.assert_allclose(f5, f0, rtol=0, atol=1e-13 * np.abs(f0).max())  # 2e-14
    assert e5 == e0  # J = 1: the volume energy adds nothing (measured: equal, 2D and 3D)
    squash = np.ones(dim)
    squash[1] = 0.7  # J = 0.7: ½ κ (J - 1)² more, and a force that opens it
    f0, e0 = kern.forces(x0 * squash)
    f5, e5 = kern.forces(x0 * squash, volume_stiffness=5.0)
    assert e5 - e0 == pytest.approx(0.5 * kappa * 0.3**2, rel=1e-13)  # reached: 2e-15
    p = (x0 * squash)[mesh.element_vertices] - (x0 * squash).mean(axis=0)
    assert np.sum((f5 - f0)[:, 1] * p[:, 1]) > 0  # pushes the squashed axis outward
    # a flat element (J = 0) and an inverted one are pushed back with a finite force
    for s1 in (0.0, -0.5):
        squash[1] = s1
        f, e = kern.forces(x0 * squash, volume_stiffness=5.0)
        assert np.all(np.isfinite(f)) and np.isfinite(e)


def test_plasticity_creeps_caps_and_keeps_area(mesh):
    rng = np.random.default_rng(10)
    kern = Kern(mesh)
    scale = np.ones(mesh.dim)
    scale[0] = 1.3
    x = (np.array(mesh.rest_positions) - 4) * scale / np.prod(scale) ** (1 / mesh.dim)
    x += 0.01 * rng.normal(size=x.shape)
    _, e_before = kern.forces(x)
    # off: the rest shape never changes
    kern.forces(x, plastic=False, yield_strain=0.0, creep_dt=1.0)
    np.testing.assert_array_equal(kern.q, kern.q0)
    for _ in range(200):
        kern.forces(x, plastic=True, yield_strain=0.02, creep_dt=0.05, cap=0.15)
    _, e_after = kern.forces(x)
    assert e_after < 0.5 * e_before  # the rest shape moved toward the held shape
    off = mesh.element_offsets
    det_now = el.rest_determinants(off, kern.q)
    np.testing.assert_allclose(det_now, kern.rest_det, rtol=1e-9)  # area/volume kept
    for e in range(mesh.n_elements):
        sl = slice(off[e], off[e + 1])
        dev = np.sqrt(np.sum((kern.q[sl] - kern.q0[sl]) ** 2) / np.sum(kern.q0[sl] ** 2))
        assert dev <= 0.15 * 1.05  # cap (then rescaled for the area)
        assert np.abs(kern.q[sl].sum(axis=0)).max() < 1e-12  # still centred


def test_vertex_pass_half_plane_and_table_friction():
    x = np.array([[0.0, -0.1], [0.0, 1.0]])
    v = np.array([[1.0, -2.0], [3.0, 0.0]])
    inv_mass = np.ones(2)
    vinc_off = np.array([0, 0, 0])
    vinc = np.zeros(0, dtype=np.int64)
    ef = np.zeros((0, 2))
    normal = np.array([[0.0, 1.0]])
    dt = 0.01
    vertex_pass(x, v, inv_mass, vinc_off, vinc, ef, np.zeros(2), False, dt, 0.0, 0.0,
                   normal, np.array([0.0]), np.array([0.25]))
    assert x[0, 1] == 0.0  # projected onto the floor
    assert v[0, 1] == 0.0  # approaching velocity removed
    assert v[0, 0] == pytest.approx(1.0 - 0.25 * 2.0)  # Coulomb: μ |Δv_n|
    assert v[1, 0] == 3.0 and x[1, 1] == 1.0  # above the floor: untouched
    # table friction decelerates by μg·dt and never reverses the motion
    v = np.array([[0.05, 0.0], [3.0, 4.0]])
    vertex_pass(x, v, inv_mass, vinc_off, vinc, ef, np.zeros(2), False, dt, 0.0, 10.0,
                   np.zeros((0, 2)), np.zeros(0), np.zeros(0))
    assert v[0, 0] == 0.0
    np.testing.assert_allclose(v[1], np.array([3.0, 4.0]) * (5.0 - 0.1) / 5.0)


def ref_vertex_step(x, v, inv_mass, vinc_off, vinc, ef, gravity, dt, drag, mu_table,
                    normals, offsets, mus):
    """Per-vertex gather + symplectic Euler + table + half-planes, in NumPy."""
    x, v = x.copy(), v.copy()
    for i in range(len(x)):
        if inv_mass[i] > 0:
            f = ef[vinc[vinc_off[i]:vinc_off[i + 1]]].sum(axis=0)
            v[i] += dt * (f * inv_mass[i] + gravity)
            speed = np.linalg.norm(v[i])
            factor = 1.0 / (1.0 + dt * drag)
            if mu_table > 0 and speed > 0:
                factor *= max(0.0, speed - dt * mu_table) / speed
            v[i] *= factor
        x[i] += dt * v[i]
        for n, off, mu in zip(normals, offsets, mus):
            dist = n @ x[i] - off
            if dist < 0:
                x[i] -= dist * n
                vn = n @ v[i]
                if vn < 0:
                    v[i] -= vn * n
                    vt = np.linalg.norm(v[i])
                    if vt > 0:
                        v[i] *= max(0.0, vt + mu * vn) / vt
    return x, v


@pytest.mark.parametrize("parallel", [False, True], ids=["serial", "parallel"])
def test_vertex_pass_matches_numpy_reference(mesh, parallel):
    rng = np.random.default_rng(11)
    d = mesh.dim
    x = deformed(mesh, rng, 0.3)
    v = rng.normal(size=x.shape)
    inv_mass = 1.0 / np.asarray(mesh.vertex_mass)
    inv_mass[::7] = 0.0  # some pinned (kinematic) vertices
    ef = rng.normal(size=(len(mesh.element_vertices), d))
    gravity = rng.normal(size=d)
    centre = x.mean(axis=0)
    normals = rng.normal(size=(3, d))
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    offsets = normals @ centre - 2.0  # planes cutting through the body
    mus = np.array([0.0, 0.3, 2.0])
    dt = 0.05
    fn = functools.partial(vertex_pass, parallel=parallel)
    for drag, mu_table in ((0.0, 0.0), (0.7, 3.0)):
        xr, vr = ref_vertex_step(x, v, inv_mass, mesh.vertex_incidence_offsets,
                                 mesh.vertex_incidence, ef, gravity, dt, drag, mu_table,
                                 normals, offsets, mus)
        xk, vk = x.copy(), v.copy()
        fn(xk, vk, inv_mass, mesh.vertex_incidence_offsets, mesh.vertex_incidence, ef,
           gravity, True, dt, drag, mu_table, normals, offsets, mus)
        np.testing.assert_allclose(xk, xr, rtol=0, atol=1e-12 * np.abs(xr).max())
        np.testing.assert_allclose(vk, vr, rtol=0, atol=1e-12 * np.abs(vr).max())
        assert not np.allclose(vk, v)  # something happened


def test_element_range_writes_only_its_elements_and_store_angle(mesh):
    rng = np.random.default_rng(12)
    x = deformed(mesh, rng, 0.3)
    v = rng.normal(size=x.shape)
    full, part = Kern(mesh), Kern(mesh)
    ef_full, _ = full.forces(x, v, damping=1.0, volume_stiffness=0.4)
    E = mesh.n_elements
    lo, hi = E // 3, 2 * E // 3
    sentinel = 12345.0
    part.ef[:] = sentinel
    part.ee[:] = sentinel
    rot_before = part.rot.copy()
    args = (x, v, mesh.element_offsets, mesh.element_vertices, part.q, part.q0,
            mesh.element_stiffness, part.share, part.rest_det, part.rot, part.ef, part.ee,
            1.0, 0.4, False, 0.0, 0.0, 1.0)
    if mesh.dim == 2:
        # without store_angle the forces are the same and θ is left as it was
        el.element_range_2d(lo, hi, *args, False, False)
        np.testing.assert_array_equal(part.rot, rot_before)
    else:
        el.element_range_3d(lo, hi, *args[:12], np.zeros(E, dtype=np.int64), *args[12:], 100,
                            1e-14, False)
    o = mesh.element_offsets
    inside = slice(o[lo], o[hi])
    np.testing.assert_allclose(part.ef[inside], ef_full[inside], rtol=0,
                               atol=1e-12 * np.abs(ef_full).max())
    np.testing.assert_allclose(part.ee[lo:hi], full.ee[lo:hi], rtol=1e-12)
    assert np.all(part.ef[:o[lo]] == sentinel) and np.all(part.ef[o[hi]:] == sentinel)
    assert np.all(part.ee[:lo] == sentinel) and np.all(part.ee[hi:] == sentinel)
    if mesh.dim == 3:
        assert np.all(part.rot[:lo] == rot_before[:lo])
        assert np.all(part.rot[hi:] == rot_before[hi:])


def test_degenerate_2d_element_keeps_the_stored_angle():
    mesh = build_mesh(np.ones((2, 2), dtype=bool), max_level=1)
    kern = Kern(mesh)
    kern.rot[0, 0] = 0.3
    x = np.array(mesh.rest_positions)
    c = x.mean(axis=0)
    x[:, 0] = 2 * c[0] - x[:, 0]  # a perfect mirror: A = diag(-a, a), atan2(0, 0)
    ef, energy = kern.forces(x)
    assert kern.rot[0, 0] == 0.3
    # the goals use the kept angle
    cs, sn = np.cos(0.3), np.sin(0.3)
    p = x[mesh.element_vertices] - c
    goal = kern.q @ np.array([[cs, -sn], [sn, cs]]).T
    np.testing.assert_allclose(ef, mesh.element_stiffness[0] * (goal - p), atol=1e-12)


# ----------------------------------------------------------------------------------
# The volume energy in the world: squash and release
# ----------------------------------------------------------------------------------

# Symplectic Euler's energy, sampled at the control steps, oscillates about its
# start: at volume_stiffness 0 (measured: 2D ball 16 squashed to 20%, never above
# 1.0 + 1e-12; 3D ball 8, 1.011). A body that gains energy from its volume term (the
# old goal blend: 3.9x at 0.5, 207x at 0.9 in 2D) fails far above these bounds.
SQUASH_ENERGY_BOUND = {2: 1.0 + 1e-9, 3: 1.05}


def _squash_and_release(dim, vol, squash=0.2, T=2.0):
    from gradelastic_env.sim.world import World

    size = 16 if dim == 2 else 8
    mesh = build_mesh(make_shape("ball", dim, size), voxel_size=1.0 / size, stiffness=4.0)
    w = World(mesh, volume_stiffness=vol, control_dt=1.0 / 30.0)
    X = np.asarray(mesh.rest_positions)
    c = X.mean(axis=0)
    x = X.copy()
    x[:, -1] = c[-1] + squash * (X[:, -1] - c[-1])
    w.set_positions(x)
    m = np.asarray(mesh.vertex_mass)
    e0 = w.elastic_energy()
    top = e0
    drift = [0.0, 0.0]
    hits = 0
    while w.time < T - 1e-9:
        r = w.step()
        top = max(top, r.energy + r.kinetic_energy)
        hits += r.rotation_cap_hits
        xs, vs = np.asarray(w.positions), np.asarray(w.velocities)
        momentum = m @ vs
        lever = xs - m @ xs / m.sum()
        spin = (np.cross(lever, vs) if dim == 3 else lever[:, 0] * vs[:, 1] - lever[:, 1] * vs[:, 0])
        spin = (m[:, None] * spin.reshape(len(m), -1)).sum(axis=0)
        scale = np.sqrt(2.0 * m.sum() * e0)  # momentum of the whole energy in one motion
        drift = [max(drift[0], np.abs(momentum).max() / scale),
                 max(drift[1], np.abs(spin).max() / scale)]
    return top / e0, drift, hits


# 3D at a volume stiffness of 10, squashed to a fifth of its height: the sub-step
# bound of the volume term (its Hessian at rest times an allowance for strain) does
# not cover the Hessian at that strain in every run; the step then diverges (and is
# caught, rolled back). Open (issue 12): a bound that follows the state.
VOLUME_3D_OPEN = pytest.mark.xfail(reason="3D volume term at 10 from a 20% squash can "
                                          "outrun the rest-state sub-step bound", strict=False)


@pytest.mark.parametrize("dim,vol", [(2, 0.0), (2, 1.0), (2, 10.0), (2, 100.0), (3, 0.0),
                                     (3, 1.0), pytest.param(3, 10.0, marks=VOLUME_3D_OPEN)])
def test_squash_and_release_never_gains_energy(dim, vol):
    """A free undamped ball squashed to 20% of its height and released: elastic +
    kinetic energy never above its start beyond symplectic Euler's oscillation, and
    momentum and angular momentum (zero) kept to round-off."""
    ratio, (momentum, spin), hits = _squash_and_release(dim, vol)
    assert ratio <= SQUASH_ENERGY_BOUND[dim]
    assert momentum < 1e-12
    # The volume term is torque-free; the rotation term is only where its 3D rotation
    # solve converged (a solve that hits the iteration cap leaves Σ p × R q ≠ 0).
    assert spin < (1e-12 if hits == 0 else 1e-6)


# --- plastic flow keeps the rest area / volume ---------------------------------------


def rest_measures(mesh, q):
    """Each element's rest area (2D: the polygon of its offsets, in the element's
    counter-clockwise vertex order) or volume (3D: ``V_e det F`` of the linear fit
    ``F = (Σ q q0ᵀ)(Σ q0 q0ᵀ)⁻¹``), and the largest residual of that fit, in NumPy."""
    off, q0 = mesh.element_offsets, mesh.element_rest_offsets
    out, resid = np.empty(mesh.n_elements), 0.0
    for e in range(mesh.n_elements):
        qe, q0e = q[off[e]:off[e + 1]], q0[off[e]:off[e + 1]]
        F = (qe.T @ q0e) @ np.linalg.inv(q0e.T @ q0e)
        resid = max(resid, np.abs(qe - q0e @ F.T).max())
        if mesh.dim == 2:
            nxt = np.roll(qe, -1, axis=0)
            out[e] = 0.5 * np.sum(qe[:, 0] * nxt[:, 1] - nxt[:, 0] * qe[:, 1])
        else:
            out[e] = mesh.element_volume[e] * np.linalg.det(F)
    return out, resid


def body_measure(mesh, x):
    """The deformed body's area (its surface loops) or volume (its surface quads)."""
    if mesh.dim == 2:
        return sum(loop_signed_area(x, loop) for loop in mesh.surface_loops())
    t = surface_triangles(mesh.surface_faces)
    return np.einsum("ij,ij->i", x[t[:, 0]], np.cross(x[t[:, 1]], x[t[:, 2]])).sum() / 6.0


def test_plastic_flow_past_the_cap_keeps_the_rest_area_and_volume(mesh):
    # A heavy non-affine squeeze held while the body creeps: the top half flattened to
    # a fifth of its height and widened by 60%, far past the cap. Each element's rest
    # shape stays a linear image of the original (so its area/volume is one number,
    # whatever measure) and keeps that area/volume: the body's total is the voxels'.
    # (The old creep toward the full Rᵀ p, keeping det Σ q qᵀ, lost 0.12% of the area
    # in 2D and 1.3% of the volume in 3D here.)
    kern = Kern(mesh)
    x = np.array(mesh.rest_positions)
    c = np.median(x[:, 1])
    x[:, 1] = np.where(x[:, 1] > c, c + 0.2 * (x[:, 1] - c), x[:, 1])
    x[:, 0] *= 1.0 + 0.6 * (x[:, 1] > c)
    for _ in range(100):
        kern.forces(x, plastic=True, yield_strain=0.02, creep_dt=0.5, cap=0.5)
    assert np.abs(kern.q - kern.q0).max() > 0.5 * mesh.voxel_size  # it did flow
    measure, resid = rest_measures(mesh, kern.q)
    assert resid < 1e-12 * mesh.voxel_size  # affine rest shapes
    np.testing.assert_allclose(measure, mesh.element_volume, rtol=1e-10)
    voxels = mesh.voxels.sum() * mesh.voxel_size**mesh.dim
    assert measure.sum() == pytest.approx(voxels, rel=1e-12)
    # released (plastic off) and settled under a plain drag of our own: the body's
    # own area/volume is that of its rest shapes, to the strain they leave it in
    v = np.zeros_like(x)
    m, k = np.asarray(mesh.vertex_mass), np.asarray(mesh.element_stiffness)
    rate = np.sqrt(k.max() / m.min())
    dt = 0.05 / rate
    for _ in range(6000):
        kern.step(x, v, dt)
        v *= 1.0 - 0.5 * rate * dt
    assert np.abs(v).max() < 1e-2 * rate * mesh.voxel_size  # at rest
    assert body_measure(mesh, x) == pytest.approx(voxels, rel=0.05)


@pytest.mark.parametrize("dim, shape, size, max_level", [(2, "box", 12, 0), (2, "ball", 24, None),
                                                      (3, "box", 6, 0), (3, "ball", 12, None)])
def test_block_kernels_are_bit_identical_to_the_scalar_kernel(dim, shape, size, max_level):
    """Runs of full-resolution elements (4-vertex 2D, 8-vertex 3D) go to the vectorised
    block kernels; one element at a time (a range shorter than a run) takes the scalar
    loop: the same bits. Also for what a block hands back to the scalar kernel: a
    degenerate 2D element (collapsed to a point, its angle kept) and 3D solves that
    need more evaluations than a block takes (a warm start far off) or cos/sin turns
    (a warm start a few degrees off)."""
    mesh = build_mesh(make_shape(shape, dim, size), max_level=max_level)
    rng = np.random.default_rng(5)
    n = mesh.n_elements
    x = np.asarray(mesh.rest_positions) + 0.2 * rng.standard_normal((mesh.n_vertices, dim))
    collapsed = mesh.element_vertices[mesh.element_offsets[3]:mesh.element_offsets[4]]
    x[collapsed] = x[collapsed[0]]
    start = Kern(mesh).rot
    if dim == 2:
        start[:, 0] = rng.uniform(-1, 1, n)
    else:
        start += rng.standard_normal(start.shape) * rng.choice([0.0, 0.003, 0.05, 1.0], (n, 1))
        start /= np.linalg.norm(start, axis=1)[:, None]
    results = []
    for ranges in ([(0, n)], [(e, e + 1) for e in range(n)]):
        kern = Kern(mesh)
        kern.rot[:] = start
        hits = np.zeros(n, dtype=np.int64)
        args = (x, np.zeros_like(x), mesh.element_offsets, mesh.element_vertices, kern.q, kern.q0,
                mesh.element_stiffness, kern.share, kern.rest_det, kern.rot, kern.ef, kern.ee)
        for lo, hi in ranges:
            if dim == 2:
                el.element_range_2d(lo, hi, *args, 0.0, 0.0, False, 0.0, 0.0, 1.0, False, False)
            else:
                el.element_range_3d(lo, hi, *args, hits, 0.0, 0.0, False, 0.0, 0.0, 1.0, 128,
                                    1e-10, False)
        results.append((kern.ef.copy(), kern.ee.copy(), kern.rot.copy(), hits))
    for first, second in zip(*results):
        assert np.array_equal(first, second)
    assert np.all(results[0][1] >= 0)  # no element left marked for the scalar kernel
    assert np.any(results[0][0] != 0)


@pytest.mark.parametrize("dim, shape, max_level", [(2, "box", 0), (2, "ball", None),
                                                   (3, "box", 0), (3, "ball", None)])
def test_vertex_pass_without_surroundings_is_bit_identical(dim, shape, max_level):
    """Without gravity, table or half-planes the vertex pass takes a loop without their
    tests (inner vertices of a full-resolution mesh written out): the same bits as the
    general loop, here made to run by a half-plane that is never reached."""
    mesh = build_mesh(make_shape(shape, dim, 8), max_level=max_level)
    rng = np.random.default_rng(2)
    ef = rng.standard_normal((len(mesh.element_vertices), dim))
    inv_mass = 1.0 / np.asarray(mesh.vertex_mass)
    inv_mass[0] = 0.0  # a pinned vertex
    out = []
    for planes in (0, 1):
        x = np.array(mesh.rest_positions, dtype=float)
        v = np.ones_like(x) * 0.3
        normal = np.zeros((planes, dim))
        normal[:, -1] = 1.0
        vertex_range(0, mesh.n_vertices, x, v, inv_mass, mesh.vertex_incidence_offsets,
                     mesh.vertex_incidence, ef, np.zeros(dim), False, 0.01, 0.0, 0.0, normal,
                     np.full(planes, -1e300), np.zeros(planes))
        out.append((x, v))
    assert np.array_equal(out[0][0], out[1][0]) and np.array_equal(out[0][1], out[1][1])
    assert not np.array_equal(out[0][0], mesh.rest_positions)
