"""Stability (issue 6): small versions of the sweep's cases."""

from __future__ import annotations

import numpy as np
import pytest

from gradelastic_env.bench import stability as S


def test_shape_deviation_and_starts():
    mesh = S._ball(2, 8, 1.0)
    X = np.asarray(mesh.rest_positions)
    assert S.shape_deviation(X + 3.0, X, 1.0) == pytest.approx(0.0, abs=1e-12)
    for kind in ("squashed", "flat", "mirrored", "scrambled"):
        assert S.shape_deviation(S._start(kind, X), X, 1.0) > 0.05


def test_centre_inside():
    mesh = S._ball(2, 8, 1.0)
    x = np.asarray(mesh.rest_positions)
    edges = np.asarray(mesh.surface_edges)
    assert S.centre_inside(x, edges, x.mean(axis=0))
    assert not S.centre_inside(x, edges, x.mean(axis=0) + 10.0)


@pytest.mark.parametrize("dim,size,start", [(2, 12, "mirrored"), (3, 6, "mirrored"),
                                            (2, 12, "flat"), (2, 12, "scrambled")])
def test_recovers_from_inverted_and_collapsed_starts(dim, size, start):
    r = S.relax_case("t", "start", dim=dim, size=size, start=start, stiffness=400.0)
    assert r["finite"]
    assert r["max_energy_rel"] <= S.PASSIVE_ENERGY_BOUND
    assert r["recovered"], r
    assert r["passed"]


@pytest.mark.parametrize("dim,size", [(2, 8), (3, 4)])
def test_stiffest_setting_stays_finite(dim, size):
    # E = 1e6 at the slowest control step: hundreds of sub-steps, never a NaN
    r = S.relax_case("t", "stiffness", dim=dim, size=size, stiffness=1e6, control_dt=0.1,
                     max_time=0.1)
    assert r["finite"]
    assert r["max_energy_rel"] <= S.PASSIVE_ENERGY_BOUND
    assert r["substeps"] > 100
    assert r["recovered"]


def test_fast_manipulator_on_stiff_body():
    r = S.sweep_case("t", "manipulator", speed=50.0, stiffness=1e4, size=8, max_time=0.4)
    assert r["finite"]
    assert r["max_energy_rel"] <= S.ACTIVE_ENERGY_BOUND
    assert r["penetrated_steps"] == 0
    assert r["recovered"]


@pytest.mark.parametrize("speed,wall", [(1.0, False), (50.0, False), (50.0, True)])
def test_fast_manipulator_on_soft_body(speed, wall):
    # at and far above the body's shear-wave speed (1 body length/s): the circle
    # must not get inside the body, which must not fold into a tangle it keeps
    r = S.sweep_case("t", "manipulator", speed=speed, stiffness=4.0, size=8, wall=wall,
                     max_time=20.0)
    assert r["finite"]
    assert r["penetrated_steps"] == 0
    assert r["recovered"], r
    assert r["passed"]


def test_env_random_rollout_short():
    r = S.env_case("GradElastic/Push-v0", 200)
    assert r["finite"]
    assert r["max_energy_rel"] <= S.ACTIVE_ENERGY_BOUND


@pytest.mark.parametrize("shape", ["ball", "cylinder"])
@pytest.mark.parametrize("speed,wall", [(1.0, False), (50.0, True)])
def test_3d_manipulator_on_soft_body(shape, speed, wall):
    # a sphere or Push3D's vertical cylinder through (or pinning) a soft 3D ball: it
    # must not end inside the body, and the body must recover its rest shape
    r = S.sweep_case("t", "manipulator", speed=speed, stiffness=4.0, size=8, wall=wall,
                     dim=3, shape=shape, max_time=20.0)
    assert r["finite"]
    assert r["penetrated_steps"] == 0
    assert r["recovered"], r
    assert r["passed"]
