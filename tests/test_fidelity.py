"""The model against elasticity: the finite-element reference against closed forms
(an exact quadratic field, Timoshenko's cantilever, Hertz), and ``gradelastic bench
fidelity --quick`` end to end (its JSON object, its files, its answers)."""

from __future__ import annotations

import contextlib
import io
import json
import math

import numpy as np
import pytest

pytest.importorskip("skfem")

from gradelastic_env.bench import fem  # noqa: E402
from gradelastic_env.bench.fidelity import CASE_KEYS, MODELS, SCENES, resolutions  # noqa: E402
from gradelastic_env.cli import main  # noqa: E402

E, NU, RHO, G = 2.0e6, 0.3, 1000.0, 9.81


@pytest.mark.parametrize("dim", [2, 3])
def test_fem_reproduces_an_exact_quadratic_field(dim):
    # A column under its own weight standing on a face whose displacement is the
    # exact solution's: σ_zz = ρ g (z - H), every other stress 0 (2D plane strain:
    # σ_yy = ν σ_zz out of the plane). Its displacement is quadratic, so P2 holds it
    # exactly: reached 1e-13 of its largest value.
    H = 0.2
    axes = [np.linspace(0.0, 0.1, 3)] * (dim - 1) + [np.linspace(0.0, H, 5)]
    box = fem.ElasticBox(fem.box_mesh(axes), E, NU)
    x = box.basis.doflocs
    z, s = x[-1], RHO * G / E

    def exact(points):
        zz = points[-1]
        lateral = NU * (1 + NU) if dim == 2 else NU
        vertical = (1 - NU**2) if dim == 2 else 1.0
        u = [-lateral * s * (zz - H) * points[a] for a in range(dim - 1)]
        r2 = sum(points[a] ** 2 for a in range(dim - 1))
        u.append(lateral * s * r2 / 2 + vertical * s * (zz**2 / 2 - H * zz))
        return u

    want = np.zeros(box.n_dofs)
    u = exact(x)
    for c in range(dim):
        want[box.components[c]] = u[c][box.components[c]]
    bottom = box.face_dofs(dim - 1, 0.0)
    assert np.all(z[bottom] == 0.0)
    g = np.zeros(dim)
    g[-1] = -RHO * G
    got = box.solve(box.body_force(g), bottom, want[bottom])
    np.testing.assert_allclose(got, want, atol=1e-10 * np.abs(want).max())


@pytest.mark.parametrize("dim", [2, 3])
def test_fem_cantilever_matches_timoshenko(dim):
    # A slender (L/H = 10) cantilever under its own weight: Timoshenko's tip
    # deflection q L^4 / (8 E' I) + q L^2 / (2 κ G A) (2D plane strain: E' = E/(1-ν²);
    # κ = 5/6, a square section's 10(1+ν)/(12+11ν)). The fully clamped root is a little
    # stiffer than the beam's: reached -0.51% (2D), -0.92% (3D).
    L, H = 1.0, 0.1
    size = (L, H) if dim == 2 else (L, H, H)
    e_bend = E / (1 - NU**2) if dim == 2 else E
    shear = E / (2 * (1 + NU))
    area, inertia = (H, H**3 / 12) if dim == 2 else (H * H, H**4 / 12)
    kappa = 5 / 6 if dim == 2 else 10 * (1 + NU) / (12 + 11 * NU)
    q = RHO * G * area
    timoshenko = q * L**4 / (8 * e_bend * inertia) + q * L**2 / (2 * kappa * shear * area)
    tip, _, _ = fem.cantilever_tip(size, E, NU, RHO, G, 2, base_cells=2)
    assert tip < 0
    assert -tip / timoshenko == pytest.approx(1.0, abs=0.015 if dim == 2 else 0.025)


def test_fem_sphere_indentation_matches_hertz():
    # A sphere of radius 5 cm pressed 0.25 mm into a 10 cm cube (contact radius 3.5 mm,
    # nearly a half-space): Hertz's F = 4/3 E* sqrt(R) d^{3/2}; reached +1.1% (the
    # finite block is a little stiffer).
    force, _, extra = fem.indentation_force((0.1, 0.1, 0.1), E, NU, 0.05, 2.5e-4, 3)
    hertz = fem.hertz_force(3, E, NU, 0.05, 2.5e-4)
    assert force / hertz == pytest.approx(1.0, abs=0.04)
    assert extra["contact_radius"] == pytest.approx(math.sqrt(0.05 * 2.5e-4), rel=0.1)
    assert fem.hertz_force(2, E, NU, 0.05, 2.5e-4) is None  # no 2D force-depth law


def test_fem_cylinder_contact_width_matches_hertz():
    # 2D: the contact half-width for the FEM's own force against Hertz's
    # sqrt(4 F R / (π E*)); reached -1.2% (the active set's last node).
    force, _, extra = fem.indentation_force((0.2, 0.1), E, NU, 0.05, 2.5e-4, 5)
    a = fem.hertz_contact_radius(2, E, NU, 0.05, force)
    assert extra["contact_radius"] == pytest.approx(a, rel=0.05)


def test_converge_stops_below_the_tolerance_and_keeps_the_history():
    values = {1: 1.0, 2: 1.1, 3: 1.104, 4: 1.1041}
    result = fem.converge(lambda r: (values[r], 10 * r, {"r": r}), (1, 2, 3, 4), tol=0.005)
    assert result.value == 1.104 and result.converged
    assert [h[0] for h in result.history] == [1, 2, 3]
    assert result.change == pytest.approx(0.004 / 1.104)
    assert result.extra == {"r": 3}
    never = fem.converge(lambda r: (float(r), r, {}), (1, 2, 3))
    assert not never.converged and never.value == 3.0


# --- gradelastic bench fidelity --quick, end to end ------------------------------------


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("fidelity")
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        code = main(["bench", "fidelity", "--quick", "--json", "--out", str(out)])
    return code, stdout.getvalue(), stderr.getvalue(), out


def test_quick_run_ends_with_the_issues_object(quick_run):
    code, stdout, stderr, _ = quick_run
    assert code == 0, stderr
    result = json.loads(stdout.strip().splitlines()[-1])
    assert set(result) == {"calibration", "cases"}
    for row in result["calibration"]:
        assert set(row) == {"dim", "poisson_ratio", "young_modulus", "measured_young_modulus",
                            "measured_poisson_ratio"}
        # the calibration's target (issue 15: 3%)
        assert row["measured_young_modulus"] == pytest.approx(row["young_modulus"], rel=0.03)
        assert row["measured_poisson_ratio"] == pytest.approx(row["poisson_ratio"], abs=0.03 * 0.5)
    cases = result["cases"]
    assert all(tuple(c) == CASE_KEYS for c in cases)
    want = {(s, d, m, v) for d in (2, 3) for s in SCENES for m in MODELS for v in resolutions(d, True)}
    assert {(c["scene"], c["dim"], c["model"], c["voxels"]) for c in cases} == want
    assert len(cases) == len(want)
    for c in cases:
        assert math.isfinite(c["error_vs_fem"]) and c["error_vs_fem"] >= 0.0
        assert c["seconds_per_sim_second"] > 0.0


def test_quick_run_writes_its_files_and_its_answers_are_elasticity(quick_run):
    _, stdout, _, out = quick_run
    doc = json.loads((out / "fidelity.json").read_text())
    assert doc["cases"] == json.loads(stdout.strip().splitlines()[-1])["cases"]
    assert (out / "fidelity.png").read_bytes()[:4] == b"\x89PNG"
    md = (out / "fidelity.md").read_text()
    for scene in SCENES:
        assert f"2D {scene}" in md and f"3D {scene}" in md
    for f in doc["fem"]:
        assert f["history"] and f["omega_1"] > 0.0
    for r in doc["runs"]:
        assert r["settled"], r
        assert np.sign(r["value"]) == np.sign(r["fem_value"])
    ref = {(r["scene"], r["dim"], r["voxels"]): r["error_vs_fem"] for r in doc["runs"]
           if r["model"] == "reference"}
    # the full-resolution model at 16 voxels (reached 2.2%, 0.15%, 3.9%), its error
    # shrinking from 8 voxels (7.3%, 0.35%)
    assert ref[("cantilever", 2, 16)] < 0.05
    assert ref[("compression", 2, 16)] < 0.01
    assert ref[("indentation", 2, 16)] < 0.10
    for scene in ("cantilever", "compression"):
        assert ref[(scene, 2, 16)] < ref[(scene, 2, 8)]
    targets = {(t["scene"], t["dim"]) for t in doc["targets"]}
    assert targets == {(s, d) for s in SCENES for d in (2, 3)}


def test_bench_fidelity_needs_an_out_folder(capsys):
    assert main(["bench", "fidelity", "--quick"]) == 2
    assert "bench fidelity needs --out DIR" in capsys.readouterr().err
    assert main(["bench", "perf", "--out", "x"]) == 2
    assert "--out applies to 'bench accuracy' and 'bench fidelity'" in capsys.readouterr().err
