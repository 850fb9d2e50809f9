"""What the tabletop tasks read off the world, batch-first: one function serves a
single env (a batch of one) and the native vector env (all copies at once), so the
two give the same bits. Arrays carry a leading copy axis: positions ``(N, V, 2)``,
manipulator ``(N, 2)``.

Elementwise NumPy gives the same bits whatever the batch size; the two reductions
(the body's mean, the nearest surface vertex) are loops here for the same reason
(a BLAS product may sum in another order for another shape). No gymnasium here.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["weighted_means", "nearest_gaps", "fill_observations", "drive"]


@njit(cache=True)
def weighted_means(weights, x):
    """``Σ_i weights_i x[c, i]`` per copy: ``(N, d)`` (the centre of mass with the
    mass fractions)."""
    n, m, d = x.shape
    out = np.zeros((n, d))
    for c in range(n):
        for i in range(m):
            w = weights[i]
            for a in range(d):
                out[c, a] += w * x[c, i, a]
    return out


@njit(cache=True)
def nearest_gaps(x, surface, centers, radius):
    """Distance from the circle's rim to the nearest surface vertex per copy (0 in
    contact): ``(N,)``."""
    n = x.shape[0]
    out = np.empty(n)
    for c in range(n):
        best = math.inf
        for i in surface:
            dx = x[c, i, 0] - centers[c, 0]
            dy = x[c, i, 1] - centers[c, 1]
            r2 = dx * dx + dy * dy
            if r2 < best:
                best = r2
        out[c] = max(math.sqrt(best) - radius, 0.0)
    return out


def fill_observations(out, x, v, centers, velocities, surface, mass_fraction, half, speed,
                      goal_observations) -> np.ndarray:
    """The tabletop observation of every copy into ``out (N, 2 S + 8 + g)`` (float32):
    surface vertices, circle centre and velocity, body centre and velocity, then the
    task's ``goal_observations (N, g)``; positions over ``half``, velocities over
    ``speed``, clipped to ``[-1, 1]`` (walls keep every point inside the arena up to
    contact round-off: the declared bounds hold exactly). Returns the body centres
    (as :func:`weighted_means`)."""
    centres = np.empty((x.shape[0], x.shape[2]))
    _observe(out, x, v, centers, velocities, surface, mass_fraction, 1.0 / half, speed,
             goal_observations, centres)
    return centres


@njit(cache=True)
def _clip1(value):
    return min(max(value, -1.0), 1.0)


@njit(cache=True)
def _observe(out, x, v, centers, velocities, surface, mass_fraction, s, speed,
             goal_observations, centres):
    k = 2 * surface.shape[0]
    for c in range(x.shape[0]):
        for j in range(surface.shape[0]):
            i = surface[j]
            out[c, 2 * j] = _clip1(x[c, i, 0] * s)
            out[c, 2 * j + 1] = _clip1(x[c, i, 1] * s)
        cx = cy = vx = vy = 0.0  # summed in weighted_means' order: the same bits
        for i in range(x.shape[1]):
            w = mass_fraction[i]
            cx += w * x[c, i, 0]
            cy += w * x[c, i, 1]
            vx += w * v[c, i, 0]
            vy += w * v[c, i, 1]
        centres[c, 0] = cx
        centres[c, 1] = cy
        out[c, k] = _clip1(centers[c, 0] * s)
        out[c, k + 1] = _clip1(centers[c, 1] * s)
        out[c, k + 2] = _clip1(velocities[c, 0] / speed)
        out[c, k + 3] = _clip1(velocities[c, 1] / speed)
        out[c, k + 4] = _clip1(cx * s)
        out[c, k + 5] = _clip1(cy * s)
        out[c, k + 6] = _clip1(vx / speed)
        out[c, k + 7] = _clip1(vy / speed)
        for j in range(goal_observations.shape[1]):
            out[c, k + 8 + j] = _clip1(goal_observations[c, j])


def drive(centers, actions, speed: float, control_dt: float, limit: float) -> np.ndarray:
    """The circle's velocity for each copy's action (``(N, 2)``, already in
    ``[-1, 1]``): toward ``center + action · speed · control_dt``, clamped to
    ``[-limit, limit]`` so the circle stays inside the arena and reaches the clamped
    point exactly."""
    target = np.clip(centers + actions * speed * control_dt, -limit, limit)
    return (target - centers) / control_dt
