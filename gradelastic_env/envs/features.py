"""What the tabletop tasks read off the world, batch-first: one function serves a
single env (a batch of one) and the native vector env (all copies at once), so the
two give the same bits. Arrays carry a leading copy axis: positions ``(N, V, d)``,
manipulator ``(N, d)``, in 2D (``d = 2``) and 3D (``d = 3``).

Elementwise NumPy gives the same bits whatever the batch size; the two reductions
(the body's mean, the nearest surface vertex) are loops here for the same reason
(a BLAS product may sum in another order for another shape). No gymnasium here.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["weighted_means", "nearest_gaps", "fill_observations", "drive", "farthest_points"]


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
def nearest_gaps(x, surface, centers, radius, axes):
    """Distance from the manipulator's rim (its ``radius (N,)`` per copy) to the nearest
    of the ``surface`` vertices per copy (0 in contact): ``(N,)``, measured over the
    first ``axes`` coordinates (a circle's plane, or a vertical cylinder's horizontal
    plane: 2; a sphere: 3)."""
    n = x.shape[0]
    out = np.empty(n)
    for c in range(n):
        best = math.inf
        for i in surface:
            r2 = 0.0
            for a in range(axes):
                delta = x[c, i, a] - centers[c, a]
                r2 += delta * delta
            if r2 < best:
                best = r2
        out[c] = max(math.sqrt(best) - radius[c], 0.0)
    return out


def fill_observations(out, x, v, centers, velocities, surface, mass_fraction, half, speed,
                      goal_observations) -> np.ndarray:
    """The tabletop observation of every copy into ``out (N, d S + 4 d + g)`` (float32):
    surface vertices, manipulator centre and velocity, body centre and velocity, then the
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
    d = x.shape[2]
    k = d * surface.shape[0]
    mean_v = np.empty(d)
    for c in range(x.shape[0]):
        for j in range(surface.shape[0]):
            i = surface[j]
            for a in range(d):
                out[c, d * j + a] = _clip1(x[c, i, a] * s)
        for a in range(d):  # summed in weighted_means' order: the same bits
            centres[c, a] = 0.0
            mean_v[a] = 0.0
        for i in range(x.shape[1]):
            w = mass_fraction[i]
            for a in range(d):
                centres[c, a] += w * x[c, i, a]
                mean_v[a] += w * v[c, i, a]
        for a in range(d):
            out[c, k + a] = _clip1(centers[c, a] * s)
            out[c, k + d + a] = _clip1(velocities[c, a] / speed)
            out[c, k + 2 * d + a] = _clip1(centres[c, a] * s)
            out[c, k + 3 * d + a] = _clip1(mean_v[a] / speed)
        for j in range(goal_observations.shape[1]):
            out[c, k + 4 * d + j] = _clip1(goal_observations[c, j])


def drive(centers, actions, speed: float, control_dt: float, low, high) -> np.ndarray:
    """The manipulator's velocity ``(N, d)`` for each copy's action ``(N, k)`` (already
    in ``[-1, 1]``, ``k <= d``: the first ``k`` coordinates are driven, the others keep
    still, e.g. a cylinder's height): toward ``center + action · speed · control_dt``,
    clamped to the box ``[low, high]`` (``(k,)`` each, or ``(N, k)``: per copy) so the
    manipulator stays inside the arena and reaches the clamped point exactly."""
    k = actions.shape[1]
    target = centers.copy()
    target[:, :k] = np.clip(centers[:, :k] + actions * speed * control_dt, low, high)
    return (target - centers) / control_dt


def farthest_points(points: np.ndarray, n: int) -> np.ndarray:
    """Indices of ``n`` of ``points (P, d)`` spread over them by farthest-point sampling:
    the first is the point farthest from their mean, each next the point farthest from
    those chosen (ties to the lowest index, so the choice is the same on every run).
    ``n >= P`` gives ``arange(P)``."""
    points = np.asarray(points, dtype=np.float64)
    if n >= len(points):
        return np.arange(len(points), dtype=np.int64)
    chosen = np.empty(n, dtype=np.int64)
    chosen[0] = int(np.argmax(np.sum((points - points.mean(axis=0)) ** 2, axis=1)))
    gap = np.sum((points - points[chosen[0]]) ** 2, axis=1)
    for j in range(1, n):
        chosen[j] = int(np.argmax(gap))
        gap = np.minimum(gap, np.sum((points - points[chosen[j]]) ** 2, axis=1))
    return chosen
