"""Stability sweep (``gradelastic bench stability [--json]``; DESIGN.md §3, §7, issue 6).

Every case runs the real :class:`~gradelastic_env.sim.world.World` (or a registered
environment) and records: ``finite`` (no non-finite value and no
:class:`~gradelastic_env.sim.world.SimulationDiverged` throughout), ``max_energy_rel``
(largest elastic + kinetic energy over the run divided by ``energy_ref``: the start's
elastic + kinetic energy for a deformed start; when a manipulator drives the body,
the larger of ``½ M v²`` of the body at the manipulator's top speed and the
world's ``collapse_energy``, every element collapsed to its centre, which is what
a kinematic circle can store in a stiff body it squeezes), ``substeps`` (per
control step), ``recovery_time`` (the time after which the shape stays within 1% of the
rest shape: RMS vertex distance to the best rigid fit of the rest shape, over the body
size; ``None`` where recovery does not apply) and ``passed``.

Groups (2D ball 16 voxels across unless stated, body size 1, density 1, the default
gradational mesh):

* ``stiffness`` — ``E`` from 1e-2 to 1e6 (8 decades), squashed to half height; damping
  scaled with the wave speed (``γ = 4 sqrt(E)`` 1/s), so the recovery time scales as
  ``1/sqrt(E)`` and only the sub-step count grows; also a 3D ball (8 across) at 1e6;
* ``control_dt`` — 1/240 … 1/10 s at ``E = 4`` (the environments' material);
* ``manipulator`` — a circle of radius 0.15 sweeps along +x through the body's place
  at 1 … 50 body lengths per second on a table (friction 1, drag 1/s), or pins it
  against a wall at 50 (the soft body also on balls 12 and 24 across); then the
  circle is lifted off and the table's Coulomb friction released (its drag stays:
  it stops the body but, unlike static friction, holds no strain; static friction
  holds 1-10% of the body size of a soft body's residual strain after the fast
  sweeps of the ``E = 4`` body, a real effect that is not the simulator's to
  undo), and the body must recover. Run on a
  body whose shear-wave speed is 50 body lengths/s (``E = 1e4``) and on the
  environments' soft material (``E = 4``: 1 body length/s). A case also fails when
  the circle's centre is ever inside the body's outline (``penetrated_steps``). In
  3D the same with a sphere and with a vertical cylinder through a ball 8 across
  (``E = 4`` and ``1e4``; 1 and 50 body lengths/s, and pinning at 50);
* ``start`` — mirrored (inside out), squashed flat (zero height) and randomly
  scrambled starts, 2D and 3D (ball 8 across; the scrambled 3D start also at full
  resolution and on a ball 16 across). These starts are *tangled*
  (:attr:`~gradelastic_env.sim.world.World.tangled`): they relax with one shared
  rotation, and their energy is measured with it, until untangled;
* ``extreme`` — ``E = 1e6`` with ``control_dt = 1/10`` and a 50 body lengths/s
  manipulator together (free and pinned);
* ``env`` — random-action rollouts of every registered id (10⁵ steps, ``quick``: 2000;
  energy and penetration checked every 10 steps), and of ``Push-v0`` with the
  manipulator at 50 body lengths per second (10⁴ steps).

``recovery_time`` is counted from the start of the case (for the manipulator cases
only states after the lift-off count). Pass criteria: finite throughout;
``max_energy_rel <= 1.05`` for passive relaxation (no energy input: symplectic Euler
may overshoot slightly, damping only removes energy), ``<= 10`` when a kinematic
manipulator injects energy; recovery (where it applies) before the case's time limit;
no penetration of the manipulator.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable

import numpy as np

from ..envs import ENV_IDS
from ..sim.contact import surface_triangles
from ..sim.mesh import build_mesh
from ..sim.voxels import make_shape
from ..sim.world import HalfPlane, Manipulator, SimulationDiverged, World
from .accuracy import rigid_residual

__all__ = ["run_stability", "shape_deviation", "relax_case", "sweep_case", "env_case", "main"]

RECOVERY_TOL = 0.01
PASSIVE_ENERGY_BOUND = 1.05
ACTIVE_ENERGY_BOUND = 10.0


def shape_deviation(x: np.ndarray, X: np.ndarray, body: float) -> float:
    """RMS distance of ``x`` to the best proper rigid fit of ``X``, over ``body``."""
    r = rigid_residual(np.asarray(x), np.asarray(X))
    return float(np.sqrt(np.mean(np.sum(r * r, axis=1)))) / body


def centre_inside(x: np.ndarray, surface_edges: np.ndarray, point) -> bool:
    """2D: whether ``point`` lies inside the body outlined by the directed surface
    edges (crossing number, so self-intersecting outlines count by parity)."""
    a = x[surface_edges[:, 0]]
    b = x[surface_edges[:, 1]]
    px, py = float(point[0]), float(point[1])
    cross = (a[:, 1] > py) != (b[:, 1] > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        xs = a[:, 0] + (py - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
    return bool(np.count_nonzero(cross & (xs > px)) % 2)


def _ball(dim: int, size: int, stiffness: float):
    return build_mesh(make_shape("ball", dim, size), voxel_size=1.0 / size, stiffness=stiffness)


def _start(kind: str, X: np.ndarray, seed: int = 0) -> np.ndarray:
    """A deformed start of the rest positions ``X``."""
    c = X.mean(axis=0)
    x = X.copy()
    if kind == "squashed":  # half height
        x[:, -1] = c[-1] + 0.5 * (X[:, -1] - c[-1])
    elif kind == "flat":  # zero height: every element collapsed onto a line / plane
        x[:, -1] = c[-1]
    elif kind == "mirrored":  # inside out: every element inverted
        x[:, 0] = c[0] - (X[:, 0] - c[0])
    elif kind == "scrambled":  # every vertex anywhere in the bounding box
        rng = np.random.default_rng(seed)
        lo, hi = X.min(axis=0), X.max(axis=0)
        x = rng.uniform(lo, hi, size=X.shape)
    else:
        raise ValueError(kind)
    return x


def _result(name, group, finite, energy_rel, bound, substeps, recovery, applies, dev, sim_time,
            wall, steps, note="", **extra) -> dict:
    recovered = (recovery is not None) if applies else None
    passed = bool(finite and energy_rel <= bound and (recovered or not applies))
    return {
        "name": name,
        "group": group,
        "passed": passed,
        "finite": bool(finite),
        "max_energy_rel": float(energy_rel),
        "energy_bound": float(bound),
        "substeps": int(substeps),
        "recovery_time": None if recovery is None else float(recovery),
        "recovered": recovered,
        "final_deviation": None if dev is None else float(dev),
        "steps": int(steps),
        "simulated_seconds": float(sim_time),
        "wall_seconds": float(wall),
        "note": note,
        **extra,
    }


def _manipulator_enclosed(mesh) -> Callable:
    """``enclosed(x, point)``: whether ``point`` (the circle's or sphere's centre, a point
    of the cylinder's axis) is inside the outline (2D) or closed surface (3D) of the
    body at positions ``x``."""
    if mesh.dim == 2:
        edges = np.asarray(mesh.surface_edges)
        return lambda x, point: centre_inside(x, edges, point)
    triangles = surface_triangles(mesh.surface_faces)
    return lambda x, point: centre_inside_3d(x, triangles, point)


def _run_world(world: World, X, body, max_time, control_dt, energy_ref, drive=None,
               confirm=0.5, settle_from=0.0):
    """Step ``world`` up to ``max_time``; stop once the shape has stayed within 1% for
    ``confirm`` of the elapsed time (at least 10 steps) after ``settle_from``.
    Returns ``(finite, max_energy_rel, substeps, recovery_time, final_dev, t, steps, note)``."""
    t = 0.0
    steps = 0
    e_max = world.elastic_energy() + world.kinetic_energy()
    recovery = None
    substeps = 0
    dev = shape_deviation(world.positions, X, body)
    finite, note = True, ""
    enclosed = _manipulator_enclosed(world.mesh)
    inside = []
    while t < max_time - 1e-12:
        if drive is not None:
            drive(world, t)
        try:
            r = world.step(control_dt)
        except SimulationDiverged as exc:
            finite, note = False, f"SimulationDiverged at t={t:.4g}: {exc}"
            break
        steps += 1
        t = r.time
        substeps = max(substeps, r.substeps)
        e = r.energy + r.kinetic_energy
        if not (math.isfinite(e) and np.all(np.isfinite(world.positions))):
            finite, note = False, f"non-finite state at t={t:.4g}"
            break
        e_max = max(e_max, e)
        if world.manipulator is not None and enclosed(world.positions,
                                                      world.manipulator_position):
            inside.append(t)
        dev = shape_deviation(world.positions, X, body)
        if dev <= RECOVERY_TOL and t >= settle_from:
            if recovery is None:
                recovery = t
            if t - recovery >= max(confirm * recovery, 10 * control_dt):
                break
        else:
            recovery = None
    if inside:
        note = (note + "; " if note else "") + (
            f"manipulator centre inside the body's outline at {len(inside)} control steps "
            f"(first t={inside[0]:.3g}, last t={inside[-1]:.3g})")
    return finite, e_max / energy_ref, substeps, recovery, dev, t, steps, note, len(inside)


def relax_case(name: str, group: str, *, dim: int = 2, size: int = 16, stiffness: float = 4.0,
               start: str = "squashed", control_dt: float = 1.0 / 30.0, damping: float | None = None,
               max_time: float | None = None, seed: int = 0, max_level: int | None = None) -> dict:
    """A free body (no gravity) released from a deformed start: it must stay finite,
    never gain energy and recover its rest shape."""
    mesh = build_mesh(make_shape("ball", dim, size), voxel_size=1.0 / size, stiffness=stiffness,
                      max_level=max_level)
    X = np.asarray(mesh.rest_positions)
    body = float(np.max(np.ptp(X, axis=0)))
    c = math.sqrt(stiffness / (2 * dim))  # shear-wave speed sqrt(μ/ρ)
    gamma = 4.0 * math.sqrt(stiffness) if damping is None else damping
    max_time = (150.0 / c if max_time is None else max_time)
    world = World(mesh, damping=gamma, control_dt=control_dt)
    world.set_positions(_start(start, X, seed))
    e0 = world.elastic_energy() + world.kinetic_energy()
    wall = time.perf_counter()
    out = _run_world(world, X, body, max_time, control_dt, e0)
    wall = time.perf_counter() - wall
    finite, erel, sub, rec, dev, t, steps, note, _ = out
    return _result(name, group, finite, erel, PASSIVE_ENERGY_BOUND, sub, rec, True, dev, t, wall,
                   steps, note, dim=dim, stiffness=stiffness, control_dt=control_dt,
                   damping=gamma, start=start, seed=seed, max_level=max_level,
                   elements=mesh.n_elements,
                   vertices=mesh.n_vertices)


def sweep_case(name: str, group: str, *, speed: float, stiffness: float = 4.0,
               control_dt: float = 1.0 / 30.0, wall: bool = False, size: int = 16,
               max_time: float | None = None, table_friction: float = 1.0,
               table_drag: float = 1.0, dim: int = 2, shape: str = "ball") -> dict:
    """A circle of radius 0.15 moves at ``speed`` body lengths/s along +x through the
    body's place (table friction and drag, no gravity). ``wall``: a wall just behind
    the body, and the circle stops touching it, pinning the body as the environments'
    arena can. The circle stops after its travel; the body must recover its shape.
    ``dim=3``: the same with a sphere (``shape="ball"``) or a vertical cylinder
    (``shape="cylinder"``) through the body's centre height."""
    mesh = _ball(dim, size, stiffness)
    X = np.asarray(mesh.rest_positions)
    body = float(np.max(np.ptp(X, axis=0)))
    c = X.mean(axis=0)
    radius = 0.15
    x_start = c[0] - 0.5 - radius - 0.05
    walls = ()
    across = np.zeros(dim)  # the wall's normal, facing the body
    across[0] = -1.0
    if wall:
        x_wall = c[0] + 0.5 + 0.05
        walls = (HalfPlane(tuple(across), -x_wall, 0.3),)
        x_stop = x_wall - radius
    else:
        x_stop = c[0] + 1.0
    start = c.copy()
    start[0] = x_start
    manip = Manipulator(radius=radius, position=tuple(start), max_speed=speed, friction=0.3,
                        shape=shape)
    gamma = 4.0 * math.sqrt(stiffness)
    world = World(mesh, damping=gamma, table_friction=table_friction, table_drag=table_drag,
                  walls=walls, manipulator=manip, control_dt=control_dt)
    travel = (x_stop - x_start) / speed
    retreat_at = travel + 0.2

    def drive(w, t):
        if t < retreat_at:
            p = w.manipulator_position
            step = min(speed * control_dt, max(x_stop - p[0], 0.0))
            velocity = np.zeros(dim)
            velocity[0] = step / control_dt
            w.manipulator_velocity = velocity
        else:  # the circle is lifted off; the table's Coulomb friction is released
            # (its linear drag stays, which stops the body without holding it)
            away = c.copy()
            away[0] -= 100.0
            w.manipulator_velocity = np.zeros(dim)
            w.manipulator_position = away
            w.table_friction = 0.0

    cw = math.sqrt(stiffness / 4.0)
    max_time = (retreat_at + max(120.0 / cw, 2.0)) if max_time is None else max_time
    mass = float(np.sum(mesh.vertex_mass))
    e_ref = max(0.5 * mass * speed**2, world.collapse_energy)
    wall_t = time.perf_counter()
    out = _run_world(world, X, body, max_time, control_dt, e_ref, drive=drive,
                     settle_from=retreat_at)
    wall_t = time.perf_counter() - wall_t
    finite, erel, sub, rec, dev, t, steps, note, inside = out
    res = _result(name, group, finite, erel, ACTIVE_ENERGY_BOUND, sub, rec, True, dev, t,
                  wall_t, steps, note, penetrated_steps=inside, dim=dim, shape=shape,
                  stiffness=stiffness,
                  control_dt=control_dt, manipulator_speed=speed, pinned=wall,
                  table_friction=table_friction, elements=mesh.n_elements,
                  vertices=mesh.n_vertices)
    res["energy_ref"] = e_ref
    res["passed"] = bool(res["passed"] and inside == 0)
    return res


def centre_inside_3d(x: np.ndarray, triangles: np.ndarray, point) -> bool:
    """Whether ``point`` is inside the closed surface of ``triangles`` (a ray along
    +x crosses it an odd number of times; Möller–Trumbore)."""
    p = np.asarray(point, dtype=np.float64)
    a, b, c = x[triangles[:, 0]], x[triangles[:, 1]], x[triangles[:, 2]]
    e1, e2 = b - a, c - a
    d = np.array([1.0, 1e-7, 2e-7])  # off the axes: no ray through a vertex or an edge
    h = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, h)
    ok = np.abs(det) > 1e-15
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = p - a
    u = inv * np.einsum("ij,ij->i", s, h)
    q = np.cross(s, e1)
    w = inv * (q @ d)
    t = inv * np.einsum("ij,ij->i", e2, q)
    hit = ok & (u >= 0) & (w >= 0) & (u + w <= 1) & (t > 0)
    return bool(np.count_nonzero(hit) % 2)


def thrown_case(name: str, group: str, *, dim: int = 2, voxels_per_second: float,
                stiffness: float = 4.0, size: int | None = None,
                control_dt: float = 1.0 / 300.0) -> dict:
    """The body (1 across) thrown at ``voxels_per_second`` at a still circle (sphere)
    of radius 0.15 in its path, no table, no gravity. Passes if the circle never gets
    into the body (its centre never inside the body's outline, no surface vertex
    inside the circle after a step: a soft body may wrap round it and slide off to a
    side, but not pass through it), the energy never grows and the shape recovers.
    The checks come every ``control_dt`` = 1/300 s, often enough that a body even at
    1,000 voxels/s cannot pass the circle between two of them (it moves a fifth of
    its size), while the sub-steps are the world's own."""
    size = size or (16 if dim == 2 else 8)
    mesh = _ball(dim, size, stiffness)
    X = np.asarray(mesh.rest_positions)
    body = float(np.max(np.ptp(X, axis=0)))
    c = X.mean(axis=0)
    radius = 0.15
    centre = c.copy()
    centre[0] += 0.5 + radius + 0.1
    manip = Manipulator(radius=radius, position=centre, max_speed=0.0, friction=0.3)
    world = World(mesh, damping=4.0 * math.sqrt(stiffness), manipulator=manip,
                  control_dt=control_dt)
    speed = voxels_per_second * mesh.voxel_size
    v = np.zeros_like(X)
    v[:, 0] = speed
    world.set_positions(X, v)
    surface = np.asarray(mesh.surface_vertices)
    enclosed = _manipulator_enclosed(mesh)
    inside = [0, 0]  # steps with a surface vertex inside the circle, with it enclosed

    def drive(w, t):  # called before each step: look at the state the last one left
        x = np.asarray(w.positions)
        gap = np.linalg.norm(x[surface] - centre, axis=1)
        inside[0] += int(np.any(gap < radius * (1.0 - 1e-6)))
        inside[1] += int(enclosed(x, centre))

    e0 = world.kinetic_energy()
    wall_t = time.perf_counter()
    out = _run_world(world, X, body, 20.0, control_dt, e0, drive=drive, settle_from=1.0)
    wall_t = time.perf_counter() - wall_t
    finite, erel, sub, rec, dev, t, steps, note, _ = out
    res = _result(name, group, finite, erel, PASSIVE_ENERGY_BOUND, sub, rec, True, dev, t,
                  wall_t, steps, note, dim=dim, stiffness=stiffness, control_dt=control_dt,
                  voxels_per_second=voxels_per_second, elements=mesh.n_elements,
                  vertices=mesh.n_vertices)
    res.update(steps_with_vertex_inside=inside[0], steps_enclosed=inside[1])
    res["passed"] = bool(res["passed"] and inside == [0, 0])
    return res


def squash_volume_case(name: str, group: str, *, dim: int, size: int,
                       volume_stiffness: float, stiffness: float = 4.0,
                       control_dt: float = 1.0 / 30.0, max_time: float = 3.0) -> dict:
    """A free undamped body squashed to 20% of its height and released with the volume
    energy on: passes if it stays finite and never gains energy (no recovery: undamped)."""
    mesh = _ball(dim, size, stiffness)
    X = np.asarray(mesh.rest_positions)
    body = float(np.max(np.ptp(X, axis=0)))
    world = World(mesh, volume_stiffness=volume_stiffness, control_dt=control_dt)
    c = X.mean(axis=0)
    x = X.copy()
    x[:, -1] = c[-1] + 0.2 * (X[:, -1] - c[-1])
    world.set_positions(x)
    e0 = world.elastic_energy()
    wall = time.perf_counter()
    out = _run_world(world, X, body, max_time, control_dt, e0, settle_from=max_time)
    wall = time.perf_counter() - wall
    finite, erel, sub, rec, dev, t, steps, note, _ = out
    return _result(name, group, finite, erel, PASSIVE_ENERGY_BOUND, sub, rec, False, dev, t,
                   wall, steps, note, dim=dim, stiffness=stiffness,
                   volume_stiffness=volume_stiffness, elements=mesh.n_elements,
                   vertices=mesh.n_vertices)


def env_case(env_id: str, steps: int, seed: int = 0, energy_every: int = 10, **kwargs) -> dict:
    """Random actions for ``steps`` env steps (reset on episode end)."""
    import gymnasium as gym

    env = gym.make(env_id, **kwargs)
    base = env.unwrapped
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    space = env.observation_space
    mass = float(np.sum(base.mesh.vertex_mass))
    speed = float(base.config["manipulator_speed"])
    body = float(base.config["body_diameter"])
    e_ref = max(0.5 * mass * speed**2, base.world.collapse_energy)
    e_max = 0.0
    finite, note = True, ""
    substeps = int(info["substeps"])
    diverged = 0
    episodes = 1
    enclosed = _manipulator_enclosed(base.mesh)
    inside = 0
    first_inside = None
    start = time.perf_counter()
    for k in range(steps):
        action = rng.uniform(-1.0, 1.0, env.action_space.shape).astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
        if info["diverged"]:
            diverged += 1
            finite = False
            note = note or f"diverged at step {k} (episode {episodes})"
        if not (np.all(np.isfinite(obs)) and space.contains(obs) and math.isfinite(reward)):
            finite = False
            note = note or f"bad observation or reward at step {k}"
        if k % energy_every == 0:
            w = base.world
            e = w.elastic_energy() + w.kinetic_energy()
            if not math.isfinite(e):
                finite = False
            e_max = max(e_max, e)
            if enclosed(w.positions, w.manipulator_position):
                inside += 1
                first_inside = k if first_inside is None else first_inside
        if terminated or truncated:
            obs, info = env.reset()
            episodes += 1
    wall = time.perf_counter() - start
    env.close()
    name = f"{env_id} random actions" + (f" {kwargs}" if kwargs else "")
    if inside:
        note = (note + "; " if note else "") + (
            f"manipulator centre inside the body's outline at {inside} of "
            f"{(steps + energy_every - 1) // energy_every} checks (first at step {first_inside})")
    out = _result(name, "env", finite, e_max / e_ref, ACTIVE_ENERGY_BOUND, substeps, None,
                  False, None, steps * float(base.config["control_dt"]), wall, steps,
                  note, episodes=episodes, diverged_steps=diverged, inside_checks=inside,
                  manipulator_speed_body_lengths=speed / body,
                  steps_per_second=steps / wall)
    out["energy_ref"] = e_ref
    out["passed"] = bool(out["passed"] and inside == 0)
    return out


def _cases(quick: bool):
    """``(label, callable)`` for every case of the sweep."""
    cases = []
    for E in (1e-2, 1e-1, 1.0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6):
        cases.append((f"stiffness E={E:g} squashed", lambda E=E: relax_case(
            f"stiffness E={E:g} squashed", "stiffness", stiffness=E)))
    cases.append(("stiffness 3D E=1e6 squashed", lambda: relax_case(
        "stiffness 3D E=1e6 squashed", "stiffness", dim=3, size=8, stiffness=1e6)))
    for n in (240, 120, 60, 30, 20, 10):
        cases.append((f"control_dt=1/{n}", lambda n=n: relax_case(
            f"control_dt=1/{n} squashed", "control_dt", control_dt=1.0 / n)))
    # Stiff enough that the shear-wave speed is 50 body lengths/s (E = 1e4): the circle
    # knocks the body away; and the environments' soft material (E = 4, wave speed 1
    # body length/s) at the slowest and fastest speeds.
    for E in (1e4, 4.0):
        speeds = (1.0, 5.0, 20.0, 50.0) if E > 4.0 else (1.0, 50.0)
        for v in speeds:
            cases.append((f"manipulator {v:g} E={E:g}", lambda v=v, E=E: sweep_case(
                f"manipulator {v:g} body lengths/s, E={E:g}", "manipulator", speed=v,
                stiffness=E)))
        cases.append((f"manipulator pin 50 E={E:g}", lambda E=E: sweep_case(
            f"manipulator 50 body lengths/s pinning against a wall, E={E:g}", "manipulator",
            speed=50.0, wall=True, stiffness=E)))
    # 3D: a sphere and a vertical cylinder (Push3D's) through a ball 8 across, soft
    # (E = 4, a shear-wave speed of 0.8 body lengths/s) and stiff (E = 1e4: 41), at
    # the slowest and fastest speeds, and pinning it against a wall
    for shape in ("ball", "cylinder"):
        for E in (1e4, 4.0):
            for v, pinned in ((1.0, False), (50.0, False), (50.0, True)):
                label = (f"3D {'sphere' if shape == 'ball' else 'cylinder'} "
                         f"{'pin ' if pinned else ''}{v:g} E={E:g}")
                cases.append((label, lambda v=v, E=E, shape=shape, pinned=pinned, label=label:
                              sweep_case(f"{label} body lengths/s, ball 8 across", "manipulator",
                                         speed=v, stiffness=E, wall=pinned, size=8, dim=3,
                                         shape=shape)))
    # The pinning squeeze of the soft body on coarser and finer meshes too (it leaves
    # the body tangled: World.tangled)
    for size in (12, 24):
        cases.append((f"manipulator pin 50 E=4 size {size}", lambda size=size: sweep_case(
            f"manipulator 50 body lengths/s pinning against a wall, E=4, ball {size} across",
            "manipulator", speed=50.0, wall=True, stiffness=4.0, size=size)))
    for dim, size in ((2, 16), (3, 8)):
        for start in ("mirrored", "flat", "scrambled"):
            cases.append((f"{dim}D {start}", lambda dim=dim, size=size, start=start: relax_case(
                f"{dim}D {start} start", "start", dim=dim, size=size, start=start)))
    cases.append(("3D scrambled full-res", lambda: relax_case(
        "3D scrambled start, full resolution (max_level=0)", "start", dim=3, size=8,
        start="scrambled", max_level=0)))
    cases.append(("3D scrambled 16", lambda: relax_case(
        "3D scrambled start, ball 16 across", "start", dim=3, size=16, start="scrambled")))
    cases.append(("extreme", lambda: sweep_case(
        "E=1e6, control_dt=1/10, manipulator 50 body lengths/s", "extreme", speed=50.0,
        stiffness=1e6, control_dt=0.1)))
    cases.append(("extreme pinned", lambda: sweep_case(
        "E=1e6, control_dt=1/10, manipulator 50 body lengths/s, pinned", "extreme", speed=50.0,
        stiffness=1e6, control_dt=0.1, wall=True)))
    # A body thrown at a still circle (sphere): the sub-steps follow its speed, so it
    # never passes through
    for dim, speeds in ((2, (10.0, 100.0, 1000.0)), (3, (10.0, 100.0, 1000.0))):
        for vps in speeds:
            cases.append((f"{dim}D thrown {vps:g}", lambda dim=dim, vps=vps: thrown_case(
                f"{dim}D body thrown at {vps:g} voxels/s at a still circle", "thrown", dim=dim,
                voxels_per_second=vps)))
    # Squashed to 20% of its height and released, undamped, with the volume energy
    for dim, size, vols in ((2, 16, (0.0, 1.0, 10.0, 100.0)), (3, 8, (0.0, 1.0, 10.0))):
        for vol in vols:
            cases.append((f"{dim}D squash volume {vol:g}", lambda dim=dim, size=size, vol=vol:
                          squash_volume_case(f"{dim}D squashed to 20%, volume_stiffness={vol:g}",
                                             "volume", dim=dim, size=size, volume_stiffness=vol)))
    n_steps = 2000 if quick else 100_000
    for env_id in ENV_IDS:
        cases.append((env_id, lambda env_id=env_id: env_case(env_id, n_steps)))
    cases.append(("push fast", lambda: env_case(
        "GradElastic/Push-v0", n_steps // 10, manipulator_speed=20.0)))
    return cases


def run_stability(quick: bool = False, log: Callable = print) -> dict:
    """Run the sweep; returns ``{"cases": [...]}`` (see the module docstring)."""
    results = []
    start = time.perf_counter()
    for _label, fn in _cases(quick):
        r = fn()
        results.append(r)
        rec = "-" if r["recovery_time"] is None else f"{r['recovery_time']:.3g}s"
        log(f"{'PASS' if r['passed'] else 'FAIL'}  {r['name']:60s} finite={r['finite']} "
            f"E/E0={r['max_energy_rel']:.3g} substeps={r['substeps']} recovery={rec} "
            f"({r['wall_seconds']:.1f}s){'  ' + r['note'] if r['note'] else ''}")
    log(f"{sum(r['passed'] for r in results)}/{len(results)} passed "
        f"in {time.perf_counter() - start:.0f} s")
    return {"cases": results}


def markdown(result: dict) -> str:
    cols = ("name", "passed", "finite", "max_energy_rel", "substeps", "recovery_time",
            "final_deviation", "simulated_seconds")
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in result["cases"]:
        cells = []
        for c in cols:
            v = r[c]
            if isinstance(v, bool):
                v = "yes" if v else "**no**"
            elif isinstance(v, float):
                v = f"{v:.3g}"
            elif v is None:
                v = "-"
            cells.append(str(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:  # pragma: no cover - convenience entry point
    import argparse
    import sys

    p = argparse.ArgumentParser(description="stability sweep")
    p.add_argument("--json", action="store_true")
    p.add_argument("--quick", action="store_true")
    p.add_argument("--md", default=None, help="also write a markdown table here")
    a = p.parse_args(argv)
    log = (lambda *x, **k: print(*x, file=sys.stderr, **k)) if a.json else print
    result = run_stability(a.quick, log)
    if a.md:
        with open(a.md, "w") as f:
            f.write(markdown(result) + "\n")
    if a.json:
        print(json.dumps(result))
    return 0 if all(r["passed"] for r in result["cases"]) else 1


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
