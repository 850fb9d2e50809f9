"""SI materials (issue 15): the calibration measured again, the map's checks."""

import numpy as np
import pytest

from gradelastic_env.sim import materials
from gradelastic_env.sim.checks import ParameterError
from gradelastic_env.sim.materials import (
    POISSON_RATIO_MAX,
    calibration_table,
    lame_parameters,
    linear_model_parameters,
    material_tests,
    measure_calibration,
    measure_moduli,
    model_parameters,
    stored_calibration,
)


@pytest.mark.parametrize("dim,nu", [(2, 0.0), (2, 0.45), (3, 0.25), (3, 0.49)])
def test_calibration_measured_again_matches_the_request(dim, nu):
    # the target is 3%; the map reaches 1.7e-11 on E and 1.2e-9 on nu (at
    # nu = 0: the shear test's cubic term at the test strain)
    (row,) = calibration_table(poisson_ratios=(nu,), dims=(dim,), young_modulus=3.0e3)
    assert set(row) == {"dim", "poisson_ratio", "young_modulus", "measured_young_modulus",
                        "measured_poisson_ratio"}
    assert row["measured_young_modulus"] == pytest.approx(3.0e3, rel=1e-10)
    assert row["measured_poisson_ratio"] == pytest.approx(nu, abs=5e-9)


@pytest.mark.parametrize("dim,nu", [(2, 0.3), (3, 0.45)])
def test_stored_calibration_is_what_the_tests_measure(dim, nu):
    stored = [r for r in stored_calibration() if r["dim"] == dim and r["poisson_ratio"] == nu]
    assert len(stored) == 1
    (fresh,) = measure_calibration(poisson_ratios=(nu,), dims=(dim,))
    # the same measurement again: equal to round-off (reached: ~1e-15 on the CPU that
    # stored it; on another, an AMD EPYC, 4.4e-12 and 6.4e-12 at 3D nu 0.45: numba
    # compiles for the host and NumPy's SIMD and BLAS kernels round by it)
    assert fresh["young_modulus_ratio"] == pytest.approx(stored[0]["young_modulus_ratio"], rel=1e-11)
    assert fresh["measured_poisson_ratio"] == pytest.approx(stored[0]["measured_poisson_ratio"],
                                                            abs=1e-11)


def test_stored_calibration_covers_the_range():
    rows = stored_calibration()
    for dim in (2, 3):
        nus = sorted(r["poisson_ratio"] for r in rows if r["dim"] == dim)
        assert nus[0] == 0.0 and nus[-1] == POISSON_RATIO_MAX
        assert max(np.diff(nus)) <= 0.05 + 1e-12


@pytest.mark.parametrize("dim", [2, 3])
def test_the_tests_measure_the_elasticity_of_linear_theory(dim):
    # mu = s/(2d), lambda = v s: a model given by hand, its moduli measured (2D read as
    # plane strain); reached ~1e-8 (the strain's second-order share)
    s, v = 12.0, 0.7
    mu, lam = s / (2 * dim), v * s
    nu = lam / (2 * (lam + mu))
    E = mu * (3 * lam + 2 * mu) / (lam + mu)
    t = material_tests(s, v, dim)
    assert t.young_modulus == pytest.approx(E, rel=1e-7)
    assert t.poisson_ratio == pytest.approx(nu, rel=1e-7)
    assert t.shear_modulus == pytest.approx(mu, rel=1e-7)
    # isotropy: the uniaxial test's lateral contraction gives the same ratio
    assert t.lateral_poisson_ratio == pytest.approx(t.poisson_ratio, abs=1e-7)
    if dim == 2:  # in plane: nu_2D = nu / (1 - nu), E_2D = E / (1 - nu^2)
        assert t.in_plane_poisson_ratio == pytest.approx(nu / (1 - nu), rel=1e-7)
        assert t.in_plane_young_modulus == pytest.approx(E / (1 - nu**2), rel=1e-7)


def test_without_the_volume_term_the_ratio_is_zero():
    for dim in (2, 3):
        E, nu = measure_moduli(6.0, 0.0, dim)
        assert abs(nu) < 1e-7  # reached ~1e-9
        assert E == pytest.approx(6.0 / dim, rel=1e-7)  # E = 2 mu = s/d


def test_the_moduli_do_not_depend_on_the_block_size():
    a = measure_moduli(5.0, 0.4, 2, voxels=4)
    b = measure_moduli(5.0, 0.4, 2, voxels=10)
    assert a == pytest.approx(b, rel=1e-8)


def test_the_stiffness_scales_the_modulus_only():
    E1, nu1 = measure_moduli(1.0, 0.3, 3)
    E2, nu2 = measure_moduli(1000.0, 0.3, 3)
    assert E2 == pytest.approx(1000.0 * E1, rel=1e-9)
    assert nu2 == pytest.approx(nu1, abs=1e-9)


def test_model_parameters_follow_linear_theory_within_the_measured_correction():
    # the measured correction is ~1e-8 in nu; v = nu / (d (1 - 2 nu)) magnifies it
    # near 0.49 (reached: 1.3e-6 relative there, 1.6e-8 on the stiffness)
    for dim in (2, 3):
        for nu in (0.0, 0.1, 0.33, 0.45, 0.49):
            s, v = model_parameters(2.0e3, nu, dim)
            s_lin, v_lin = linear_model_parameters(2.0e3, nu, dim)
            assert s == pytest.approx(s_lin, rel=1e-7)
            assert v == pytest.approx(v_lin, rel=1e-5, abs=1e-9)
            mu, lam = lame_parameters(2.0e3, nu)
            assert s_lin == pytest.approx(2 * dim * mu)
            assert v_lin == pytest.approx(lam / (2 * dim * mu))


@pytest.mark.parametrize("kwargs,name", [
    ({"young_modulus": -1.0}, "young_modulus"),
    ({"young_modulus": 0.0}, "young_modulus"),
    ({"young_modulus": float("nan")}, "young_modulus"),
    ({"young_modulus": "5 kPa"}, "young_modulus"),
    ({"poisson_ratio": 0.5}, "poisson_ratio"),
    ({"poisson_ratio": -0.1}, "poisson_ratio"),
    ({"poisson_ratio": True}, "poisson_ratio"),
    ({"dim": 1}, "dim"),
    ({"dim": True}, "dim"),
])
def test_model_parameters_name_the_bad_value(kwargs, name):
    args = {"young_modulus": 1e4, "poisson_ratio": 0.3, "dim": 2, **kwargs}
    with pytest.raises(ParameterError) as err:
        model_parameters(**args)
    assert err.value.name == name
    assert str(err.value).startswith(f"{name} must be")
    if name == "poisson_ratio":
        assert f"[0, {POISSON_RATIO_MAX:g}]" in str(err.value)


def test_measure_moduli_names_the_bad_value():
    with pytest.raises(ParameterError, match="stiffness must be"):
        measure_moduli(0.0, 0.1, 2)
    with pytest.raises(ParameterError, match="volume_stiffness must be"):
        measure_moduli(1.0, -0.1, 2)
    with pytest.raises(ParameterError, match="voxels must be an even"):
        measure_moduli(1.0, 0.1, 2, voxels=5)
    with pytest.raises(ParameterError, match="strain must be"):
        measure_moduli(1.0, 0.1, 2, strain=0.5)


def test_the_static_solve_refuses_to_report_an_unconverged_test(monkeypatch):
    # a solver that cannot converge must say so, not return a modulus
    monkeypatch.setattr(materials, "RESIDUAL_TOL", 0.0)
    with pytest.raises(RuntimeError, match="did not converge"):
        measure_moduli(1.0, 0.1, 2, voxels=2)


def test_material_moduli_invert_model_parameters():
    for dim in (2, 3):
        for nu in (0.0, 0.2, 0.45, 0.49):
            E, nu_back = materials.material_moduli(*model_parameters(5.0e3, nu, dim), dim)
            assert E == pytest.approx(5.0e3, rel=1e-12)  # reached ~1e-16
            assert nu_back == pytest.approx(nu, abs=1e-12)
    E, nu = materials.material_moduli(4.0, 0.0, 2)  # the old Push-v0 model: E = s/d
    assert E == pytest.approx(2.0, rel=1e-9) and nu == 0.0
    assert model_parameters(2.0, 0.0, 2)[1] == 0.0  # nu = 0: no volume term at all
    assert materials.material_moduli(1.0, 1e6, 3)[1] < 0.5
