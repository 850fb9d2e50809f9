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
    contact round-off: the declared bounds hold exactly). Returns the body centres."""
    n = x.shape[0]
    s = 1.0 / half
    k = 2 * len(surface)
    centres = weighted_means(mass_fraction, x)
    out[:, :k] = (x[:, surface] * s).reshape(n, k)
    out[:, k : k + 2] = centers * s
    out[:, k + 2 : k + 4] = velocities / speed
    out[:, k + 4 : k + 6] = centres * s
    out[:, k + 6 : k + 8] = weighted_means(mass_fraction, v) / speed
    out[:, k + 8 :] = goal_observations
    np.clip(out, -1.0, 1.0, out=out)
    return centres


def drive(centers, actions, speed: float, control_dt: float, limit: float) -> np.ndarray:
    """The circle's velocity for each copy's action (``(N, 2)``, already in
    ``[-1, 1]``): toward ``center + action · speed · control_dt``, clamped to
    ``[-limit, limit]`` so the circle stays inside the arena and reaches the clamped
    point exactly."""
    target = np.clip(centers + actions * speed * control_dt, -limit, limit)
    return (target - centers) / control_dt
