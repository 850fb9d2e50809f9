"""The model against elasticity (``gradelastic bench fidelity --out DIR``; issue 15,
DESIGN.md §7).

:mod:`~gradelastic_env.bench.accuracy` measures every model against the project's
own full-resolution model; this measures the full-resolution model and the
gradational ones against an independent converged linear-elastic finite-element
solution (:mod:`~gradelastic_env.bench.fem`, scikit-fem) of the same shapes, loads
and boundary conditions at small strain, with the SI material of
:mod:`~gradelastic_env.sim.materials` (the FEM at the requested ``E, nu``; the model
at :func:`~gradelastic_env.sim.materials.model_parameters` of them).

Material and bodies: ``E = 1 MPa``, ``nu = 0.3``, ``ρ = 1000 kg/m^3`` (a soft
elastomer), the longest side of every body 0.1 m and ``voxels`` voxels across it
(2D: 16, 32, 64; 3D: 12, 24), plane strain in 2D (per metre of thickness). The last
axis is up. Three scenes:

1. ``cantilever`` — a beam ``L x L/2`` (``x L/2``) clamped at ``x = 0`` (the face's
   vertices pinned, :class:`~gradelastic_env.sim.world.World`'s ``pinned``; the FEM's
   displacement zero there), sagging under gravity 9.81 m/s²; the answer is the mean
   vertical displacement of the free end face (the model: its vertices with the
   trapezoid rule's weights);
2. ``compression`` — a cube bonded to a fixed bottom platen and a top platen moved
   down by 1% of its height (both faces pinned, the top one at the squeezed height);
   the answer is the bulge: the outward displacement of the centres of the two side
   faces ``x = 0, L``, which the Poisson ratio sets;
3. ``indentation`` — a block ``L x L/2`` (3D ``L x L x L/2``) on a fixed bottom; a rigid
   frictionless circle (sphere) of radius ``L`` pressed 1.5% of ``L`` (1.5 mm) into the
   middle of the top face; the answer is the force on it, in the FEM the small-strain
   Signorini contact. The Hertz law of a half-space is given beside (3D: the force
   ``4/3 E* sqrt(R) d^{3/2}``; 2D has no force-depth law without a reference length,
   so the FEM's contact half-width is checked against Hertz's ``sqrt(4FR/(πE*))`` for
   its own force instead).

Models, on the same voxels and material: ``reference`` — one element per voxel
(``max_level = 0``); ``gradational-g{N}`` — ``build_mesh(..., grade=N)`` (N = 0, 1, 2),
no level cap. Every world has the defaults of :class:`~gradelastic_env.sim.world.World`
(self-contact on, safety factor 0.5, single-threaded).

Static equilibrium: the simulator's own dynamics with a uniform drag ``γ = 2 ω₁``
(``table_drag``: it damps the lowest mode critically; ``ω₁`` is Rayleigh's estimate
from the FEM of the scene, :func:`~gradelastic_env.bench.fem.lowest_frequency`),
from rest (the compression from the uniform squeeze; the indenter ramped down over
``2/ω₁`` and held), in control steps of ``1/(4 ω₁)``, until the answer moves by
less than :data:`SETTLE_TOL` of itself in each of :data:`SETTLE_STEPS` steps in a
row (the remaining drift is then ~1e-4 of it; the indentation's force is averaged
over :data:`FORCE_WINDOW` steps, see :meth:`_Case.settle`).

Reported per case: ``error_vs_fem = |model - FEM| / |FEM|`` and
``seconds_per_sim_second``, the wall seconds of the ``step`` calls per simulated
second of that run (the minimum over repeats while the runs take under 1 s, at most
3; one thread; the process's CPU seconds beside it, as the machine may be shared).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..extras import require
from ..sim.materials import calibration_table, model_parameters
from ..sim.mesh import build_mesh
from ..sim.world import Manipulator, World
from . import fem

__all__ = [
    "SCENES",
    "MODELS",
    "Scene",
    "resolutions",
    "fem_reference",
    "run_case",
    "run_fidelity",
    "summary",
]

BODY_SIZE = 0.1  # m, the longest side
YOUNG_MODULUS = 1.0e6  # Pa
POISSON_RATIO = 0.3
DENSITY = 1000.0  # kg/m^3
GRAVITY = 9.81  # m/s^2
COMPRESSION_STRAIN = 0.01
INDENTER_RADIUS = BODY_SIZE
INDENTATION_DEPTH = 0.015 * BODY_SIZE

SCENES = ("cantilever", "compression", "indentation")
MODELS = {
    "reference": {"max_level": 0},
    "gradational-g0": {"grade": 0},
    "gradational-g1": {"grade": 1},
    "gradational-g2": {"grade": 2},
}

# Settled: the answer moved by less than SETTLE_TOL of itself in SETTLE_STEPS control
# steps in a row. At a critically damped ω₁ a step of 1/(4ω₁) takes ~22% of what is
# left, so the drift left is ~5x the last move: ~1e-4 of the answer.
SETTLE_TOL = 2e-5
SETTLE_STEPS = 3
MAX_STEPS = 600
FORCE_WINDOW = 20  # control steps (5 / ω₁) over which the indentation's force is averaged
FORCE_SETTLE_TOL = 1e-3
CONTROL_STEPS_PER_RADIAN = 4  # control_dt = 1 / (4 ω₁)
RAMP_RADIANS = 2.0  # the indenter moves in over 2 / ω₁
MIN_TIMING = 1.0  # s: runs shorter than this are repeated (at most TIMING_REPEATS)
TIMING_REPEATS = 3


@dataclass(frozen=True)
class Scene:
    """One scene in one dimension (module docstring)."""

    name: str
    dim: int

    @property
    def proportions(self) -> tuple:
        """The body's sides relative to the longest (the last axis up)."""
        if self.name == "cantilever":
            return (1.0,) + (0.5,) * (self.dim - 1)
        if self.name == "compression":
            return (1.0,) * self.dim
        return (1.0,) * (self.dim - 1) + (0.5,)

    @property
    def size(self) -> tuple:
        """The body's sides [m]."""
        return tuple(BODY_SIZE * p for p in self.proportions)

    def voxel_grid(self, voxels: int) -> np.ndarray:
        return np.ones(tuple(round(voxels * p) for p in self.proportions), dtype=bool)

    @property
    def clamped(self) -> tuple:
        """The faces ``(axis, value)`` held fixed (in the FEM's frequency estimate)."""
        up, H = self.dim - 1, self.size[-1]
        if self.name == "cantilever":
            return ((0, 0.0),)
        if self.name == "compression":
            return ((up, 0.0), (up, H))
        return ((up, 0.0),)


def resolutions(dim: int, quick: bool = False) -> tuple:
    """Voxels across the longest side (issue 15: 16, 32, 64 in 2D; 12, 24 in 3D)."""
    if quick:
        return (8, 16) if dim == 2 else (6,)
    return (16, 32, 64) if dim == 2 else (12, 24)


# ----------------------------------------------------------------------------------
# The FEM side
# ----------------------------------------------------------------------------------


def fem_reference(scene: Scene, quick: bool = False) -> dict:
    """The converged FEM answer of ``scene`` (:mod:`~gradelastic_env.bench.fem`) with
    its refinement history, Hertz's figures for the indentation, and ``ω₁``."""
    E, nu, size = YOUNG_MODULUS, POISSON_RATIO, scene.size
    start = time.perf_counter()
    if scene.name == "cantilever":
        levels = (0, 1) if quick else (0, 1, 2, 3, 4)
        result = fem.converge(lambda r: fem.cantilever_tip(size, E, nu, DENSITY, GRAVITY, r),
                              levels)
        quantity = "mean vertical displacement of the free end face [m]"
    elif scene.name == "compression":
        # (3D at 16 cells would be 212k DOFs: minutes of a direct solve; 4 -> 8 moves 0.1%)
        levels = (2, 4) if quick else ((4, 8, 16, 32) if scene.dim == 2 else (4, 8))
        result = fem.converge(lambda r: fem.compression_bulge(size, E, nu, COMPRESSION_STRAIN, r),
                              levels)
        quantity = "outward displacement of a side face's centre [m]"
    else:
        levels = (0, 1) if quick else (0, 1, 2, 3, 4, 5)
        result = fem.converge(lambda r: fem.indentation_force(size, E, nu, INDENTER_RADIUS,
                                                              INDENTATION_DEPTH, r), levels)
        quantity = "force on the indenter [N" + ("/m]" if scene.dim == 2 else "]")
    out = {"scene": scene.name, "dim": scene.dim, "size_m": list(size), "quantity": quantity,
           **result.as_dict()}
    if scene.name == "indentation":
        hertz = fem.hertz_force(scene.dim, E, nu, INDENTER_RADIUS, INDENTATION_DEPTH)
        out["hertz_force"] = hertz
        out["hertz_contact_radius"] = fem.hertz_contact_radius(scene.dim, E, nu, INDENTER_RADIUS,
                                                               result.value)
    out["omega_1"] = fem.lowest_frequency(size, E, nu, DENSITY, scene.clamped)
    out["seconds"] = time.perf_counter() - start
    return out


# ----------------------------------------------------------------------------------
# The model side
# ----------------------------------------------------------------------------------


def _trapezoid_weights(lattice: np.ndarray, extent: np.ndarray, axes) -> np.ndarray:
    """Trapezoid-rule weights of lattice points on a face (half on its rim, a quarter
    at its corners)."""
    w = np.ones(len(lattice))
    for a in axes:
        w *= np.where((lattice[:, a] == 0) | (lattice[:, a] == extent[a]), 0.5, 1.0)
    return w


class _Case:
    """A scene's world on one mesh, its boundary conditions and its answer."""

    def __init__(self, scene: Scene, model: str, voxels: int):
        self.scene, self.model, self.voxels = scene, model, voxels
        d = self.dim = scene.dim
        grid = scene.voxel_grid(voxels)
        self.extent = np.array(grid.shape)
        h = self.h = BODY_SIZE / voxels
        stiffness, volume_stiffness = model_parameters(YOUNG_MODULUS, POISSON_RATIO, d)
        self.mesh = build_mesh(grid, voxel_size=h, density=DENSITY, stiffness=stiffness,
                               **MODELS[model])
        lat = self.lattice = np.asarray(self.mesh.lattice_points)
        up = d - 1
        self.rest = np.array(self.mesh.rest_positions, dtype=np.float64)
        self.start = self.rest.copy()
        if scene.name == "cantilever":
            pinned = lat[:, 0] == 0
            self.tip = np.flatnonzero(lat[:, 0] == self.extent[0])
            self.tip_weights = _trapezoid_weights(lat[self.tip], self.extent, range(1, d))
        elif scene.name == "compression":
            top = lat[:, up] == self.extent[up]
            pinned = (lat[:, up] == 0) | top
            self.start[:, up] *= 1.0 - COMPRESSION_STRAIN  # the uniform squeeze
            centre = self.extent // 2
            self.sides = []
            for side in (0, self.extent[0]):
                key = np.array([side] + list(centre[1:]))
                hits = np.flatnonzero(np.all(lat == key, axis=1))
                if len(hits) != 1:
                    raise AssertionError(f"no unique vertex at lattice point {key}")
                self.sides.append(int(hits[0]))
        else:
            pinned = lat[:, up] == 0
        self.pinned = np.flatnonzero(pinned)

    def world(self, omega: float) -> World:
        scene, d = self.scene, self.dim
        control_dt = 1.0 / (CONTROL_STEPS_PER_RADIAN * omega)
        manipulator = None
        self.ramp_steps = 0
        if scene.name == "indentation":
            self.ramp_steps = math.ceil(RAMP_RADIANS * CONTROL_STEPS_PER_RADIAN)
            speed = INDENTATION_DEPTH / (self.ramp_steps * control_dt)
            self.indenter_start = np.array([0.5 * s for s in scene.size[:-1]]
                                           + [scene.size[-1] + INDENTER_RADIUS])
            manipulator = Manipulator(radius=INDENTER_RADIUS, position=self.indenter_start,
                                      max_speed=1.01 * speed, friction=0.0)
            self.indenter_speed = speed
        gravity = [0.0] * (d - 1) + [-GRAVITY] if scene.name == "cantilever" else None
        _, volume_stiffness = model_parameters(YOUNG_MODULUS, POISSON_RATIO, d)
        return World(self.mesh, gravity=gravity, volume_stiffness=volume_stiffness,
                     table_drag=2.0 * omega, control_dt=control_dt, manipulator=manipulator,
                     pinned=self.pinned)

    def probe(self, world: World) -> float:
        """The cantilever's and the compression's answer now."""
        x = world.positions
        up = self.dim - 1
        if self.scene.name == "cantilever":
            u = x[self.tip, up] - self.rest[self.tip, up]
            return float(np.sum(self.tip_weights * u) / np.sum(self.tip_weights))
        left, right = self.sides
        return float(0.5 * ((x[right, 0] - self.rest[right, 0])
                            - (x[left, 0] - self.rest[left, 0])))

    def settle(self, world: World) -> dict:
        """Run from the start to rest (module docstring); the answer and the timing.

        The indentation's answer is the force on the indenter averaged over the last
        :data:`FORCE_WINDOW` control steps, settled once it is within
        :data:`FORCE_SETTLE_TOL` of the mean over the window before: at rest the
        vertices at the rim of the contact go on entering and leaving it, so the
        force of one step cycles by up to ~1% (the gradational meshes; the reference
        ~0.1%) about a steady mean."""
        world.reset()
        world.set_positions(self.start)
        indent = self.scene.name == "indentation"
        wall = cpu = 0.0
        values = []
        calm = 0
        steps = 0
        substeps = 0
        settled = False
        for steps in range(1, MAX_STEPS + 1):
            if indent:
                v = np.zeros(self.dim)
                if steps <= self.ramp_steps:
                    v[-1] = -self.indenter_speed
                world.manipulator_velocity = v
            t0, c0 = time.perf_counter(), time.process_time()
            result = world.step()
            wall += time.perf_counter() - t0
            cpu += time.process_time() - c0
            substeps = max(substeps, result.substeps)
            if indent:
                values.append(float(abs(result.contact_force[-1])))
                W = FORCE_WINDOW
                if steps >= self.ramp_steps + 2 * W:
                    now, before = np.mean(values[-W:]), np.mean(values[-2 * W:-W])
                    settled = abs(now - before) <= FORCE_SETTLE_TOL * now
            else:
                values.append(self.probe(world))
                if len(values) > 1 and abs(values[-1] - values[-2]) <= SETTLE_TOL * abs(values[-1]):
                    calm += 1
                else:
                    calm = 0
                settled = calm >= SETTLE_STEPS
            if settled:
                break
        value = float(np.mean(values[-FORCE_WINDOW:])) if indent else values[-1]
        return {"value": value, "wall": wall, "cpu": cpu, "simulated_seconds": float(world.time),
                "steps": steps, "substeps": substeps, "settled": settled}


def run_case(scene: Scene, model: str, voxels: int, fem_value: float, omega: float,
             quick: bool = False) -> dict:
    """One model at one resolution: its answer against ``fem_value`` and its run time."""
    case = _Case(scene, model, voxels)
    world = case.world(omega)
    runs = [case.settle(world)]
    while (not quick and sum(r["wall"] for r in runs) < MIN_TIMING
           and len(runs) < TIMING_REPEATS):
        runs.append(case.settle(world))
    first = runs[0]
    sps = min(r["wall"] / r["simulated_seconds"] for r in runs)
    cps = min(r["cpu"] / r["simulated_seconds"] for r in runs)
    return {
        "scene": scene.name,
        "dim": scene.dim,
        "model": model,
        "voxels": int(voxels),
        "error_vs_fem": abs(first["value"] - fem_value) / abs(fem_value),
        "seconds_per_sim_second": float(sps),
        "cpu_seconds_per_sim_second": float(cps),
        "value": first["value"],
        "fem_value": float(fem_value),
        "ratio_to_fem": first["value"] / fem_value,
        "elements": int(case.mesh.n_elements),
        "vertices": int(case.mesh.n_vertices),
        "pinned": int(len(case.pinned)),
        "substeps": int(first["substeps"]),
        "control_steps": int(first["steps"]),
        "simulated_seconds": first["simulated_seconds"],
        "wall_seconds": first["wall"],
        "settled": bool(first["settled"]),
    }


# ----------------------------------------------------------------------------------
# Output
# ----------------------------------------------------------------------------------

CASE_KEYS = ("scene", "dim", "model", "voxels", "error_vs_fem", "seconds_per_sim_second")


def summary(runs: list[dict]) -> list[dict]:
    """Issue 15's targets per scene and dimension, measured: the reference's error at
    the finest resolution (<= 5% on the cantilever and the compression) and whether it
    shrinks with resolution; grade 1's error beside the reference's (within 2 points)
    and its speed-up (>= 4x) at each resolution."""
    out = []
    for dim in sorted({r["dim"] for r in runs}):
        for scene in SCENES:
            mine = [r for r in runs if r["dim"] == dim and r["scene"] == scene]
            if not mine:
                continue
            ref = sorted((r for r in mine if r["model"] == "reference"), key=lambda r: r["voxels"])
            errors = [r["error_vs_fem"] for r in ref]
            row = {"scene": scene, "dim": dim,
                   "reference_error_by_voxels": {str(r["voxels"]): r["error_vs_fem"] for r in ref},
                   "reference_error_finest": errors[-1],
                   "reference_error_shrinks": bool(all(b < a for a, b in zip(errors, errors[1:]))),
                   "grade1": []}
            if scene != "indentation":
                row["reference_within_5_percent"] = bool(errors[-1] <= 0.05)
            for r in ref:
                g1 = next((g for g in mine if g["model"] == "gradational-g1"
                           and g["voxels"] == r["voxels"]), None)
                if g1 is None:
                    continue
                gap = 100.0 * (g1["error_vs_fem"] - r["error_vs_fem"])
                speedup = r["seconds_per_sim_second"] / g1["seconds_per_sim_second"]
                cpu = r["cpu_seconds_per_sim_second"] / g1["cpu_seconds_per_sim_second"]
                row["grade1"].append({"voxels": r["voxels"], "error_points_above_reference": gap,
                                      "speedup": speedup, "cpu_speedup": cpu,
                                      "within_2_points": bool(gap <= 2.0),
                                      "at_least_4x": bool(speedup >= 4.0)})
            out.append(row)
    return out


def _fmt(v) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if v == 0.0:
            return "0"
        if abs(v) >= 1000 or abs(v) < 1e-3:
            return f"{v:.3g}"
        return f"{v:.4f}" if abs(v) < 1 else f"{v:.4g}"
    return str(v)


TABLE_COLUMNS = ("model", "voxels", "elements", "vertices", "substeps", "value", "error_vs_fem",
                 "seconds_per_sim_second", "cpu_seconds_per_sim_second", "speedup")


def markdown(doc: dict) -> str:
    s = doc["settings"]
    lines = ["# The model against elasticity", "",
             f"Material E = {s['young_modulus']:.3g} Pa, nu = {s['poisson_ratio']}, density "
             f"{s['density']:g} kg/m^3 (2D: plane strain, per metre of thickness); the longest "
             f"side of every body {s['body_size_m']} m. FEM: P2 elements refined until the "
             f"answer moves by < {100 * fem.CONVERGED:g}%. Error = |model - FEM| / |FEM|; run "
             f"time in wall seconds per simulated second (one thread, shared machine); "
             f"speedup against the reference at the same voxels. Total {s['total_seconds']:.0f} s "
             f"(FEM {s['fem_seconds']:.0f} s, calibration {s['calibration_seconds']:.0f} s).", ""]
    lines += ["## Targets (issue 15)", "",
              "| scene | dim | reference error at the finest | shrinks with resolution | "
              "grade 1: voxels: points above the reference (speed-up wall / CPU) |",
              "|---|---|---|---|---|"]
    for t in doc["targets"]:
        g1 = ", ".join(f"{g['voxels']}: {g['error_points_above_reference']:+.2f} "
                       f"({g['speedup']:.1f}x / {g['cpu_speedup']:.1f}x)" for g in t["grade1"])
        lines.append(f"| {t['scene']} | {t['dim']}D | {100 * t['reference_error_finest']:.2f}% | "
                     f"{_fmt(t['reference_error_shrinks'])} | {g1} |")
    lines.append("")
    for f in doc["fem"]:
        runs = [r for r in doc["runs"] if r["scene"] == f["scene"] and r["dim"] == f["dim"]]
        lines += [f"## {f['dim']}D {f['scene']} ({' x '.join(f'{a:g}' for a in f['size_m'])} m)",
                  "", f"Answer: {f['quantity']}. FEM: {f['value']:.6g} "
                  f"({'converged' if f['converged'] else 'NOT converged'}: last change "
                  f"{100 * f['change']:.2f}%; refinement -> DOFs -> value: "
                  + ", ".join(f"{h['refinement']} -> {h['dofs']} -> {h['value']:.6g}"
                              for h in f["history"]) + ")."]
        if f["scene"] == "indentation":
            if f.get("hertz_force") is not None:
                lines[-1] += (f" Hertz (half-space): {f['hertz_force']:.4g} N, so the block is "
                              f"{f['value'] / f['hertz_force']:.3f}x as stiff as a half-space.")
            lines[-1] += (f" Contact radius: FEM {1000 * f['contact_radius']:.2f} mm (its last "
                          f"node in contact), Hertz for the FEM's force "
                          f"{1000 * f['hertz_contact_radius']:.2f} mm.")
        lines += ["", "| " + " | ".join(TABLE_COLUMNS) + " |", "|" + "---|" * len(TABLE_COLUMNS)]
        for r in runs:
            ref = next(x for x in runs if x["model"] == "reference" and x["voxels"] == r["voxels"])
            cells = dict(r, speedup=ref["seconds_per_sim_second"] / r["seconds_per_sim_second"])
            row = [_fmt(cells[c]) for c in TABLE_COLUMNS]
            row[TABLE_COLUMNS.index("value")] = f"{r['value']:.6g}"
            row[TABLE_COLUMNS.index("error_vs_fem")] = f"{100 * r['error_vs_fem']:.2f}%"
            if not r["settled"]:
                row[0] += " (not settled)"
            lines.append("| " + " | ".join(row) + " |")
        lines.append("")
    lines += ["## Calibration", "",
              "| dim | poisson_ratio | young_modulus | measured_young_modulus | "
              "measured_poisson_ratio |", "|---|---|---|---|---|"]
    for c in doc["calibration"]:
        lines.append(f"| {c['dim']} | {c['poisson_ratio']:g} | {c['young_modulus']:.4g} | "
                     f"{c['measured_young_modulus']:.6g} | {c['measured_poisson_ratio']:.6f} |")
    lines.append("")
    return "\n".join(lines)


def plot(doc: dict, path: Path) -> None:
    """Error against run time per scene, log-log, a line per model through its
    resolutions (labelled with the voxels across)."""
    matplotlib = require("matplotlib", "the fidelity plot")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter, NullFormatter

    percent = FuncFormatter(lambda v, _: f"{100 * v:.2g}%")
    # minor ticks labelled at 2, 3 and 5 times a power of ten only
    some = FuncFormatter(lambda v, _: f"{100 * v:.2g}%" if v > 0 and round(
        v / 10 ** math.floor(math.log10(v) + 1e-9)) in (2, 3, 5) else "")
    panels = [(f["scene"], f["dim"]) for f in doc["fem"]]
    cols = min(3, len(panels))
    nrows = math.ceil(len(panels) / cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(4.4 * cols, 3.7 * nrows), squeeze=False)
    markers = dict(zip(MODELS, "*osD"))
    cmap = plt.get_cmap("tab10")
    colors = {m: cmap(i) for i, m in enumerate(MODELS)}
    for ax, (scene, dim) in zip(axes.ravel(), panels):
        for model in MODELS:
            rs = sorted((r for r in doc["runs"] if r["scene"] == scene and r["dim"] == dim
                         and r["model"] == model), key=lambda r: r["voxels"])
            if not rs:
                continue
            x = [r["seconds_per_sim_second"] for r in rs]
            y = [max(r["error_vs_fem"], 1e-5) for r in rs]  # an exact match is drawn at 1e-5
            ax.loglog(x, y, "-" + markers[model], color=colors[model], ms=8 if model == "reference"
                      else 6, lw=1.0, label=model)
            if model == "reference":
                for r, xi, yi in zip(rs, x, y):
                    ax.annotate(str(r["voxels"]), (xi, yi), textcoords="offset points",
                                xytext=(4, 4), fontsize=7)
        # errors in percent, with some minor ticks labelled (a panel may span less
        # than a decade)
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.yaxis.set_major_formatter(percent)
        ax.yaxis.set_minor_formatter(some)
        ax.tick_params(axis="y", which="minor", labelsize=6)
        ax.set_title(f"{dim}D {scene}")
        ax.set_xlabel("wall seconds per simulated second")
        ax.set_ylabel("|model - FEM| / FEM")
        ax.grid(True, which="both", alpha=0.3)
    for ax in axes.ravel()[len(panels):]:
        ax.axis("off")
    handles = {}
    for ax in axes.ravel()[:len(panels)]:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(lab, h)
    fig.legend(list(handles.values()), list(handles.keys()), loc="lower center",
               ncol=len(handles), fontsize=8)
    fig.suptitle("error against run time (numbers: voxels across)", fontsize=9)
    fig.tight_layout(rect=(0, 0.06, 1, 0.97))
    fig.savefig(path, dpi=120)
    plt.close(fig)


def run_fidelity(out_dir, quick: bool = False, log: Callable = print,
                 dims=(2, 3), scenes=SCENES) -> dict:
    """Run the FEM references, the calibration and every case; write
    ``fidelity.json``, ``fidelity.md`` and ``fidelity.png`` into ``out_dir``; return
    ``{"calibration": [...], "cases": [...]}`` (issue 15's object)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    t0 = time.perf_counter()
    ratios = (0.0, POISSON_RATIO, 0.45) if quick else None
    calibration = (calibration_table(ratios, dims=dims, young_modulus=YOUNG_MODULUS)
                   if ratios is not None else calibration_table(dims=dims,
                                                                young_modulus=YOUNG_MODULUS))
    calibration_seconds = time.perf_counter() - t0
    log(f"calibration: {len(calibration)} rows, worst E error "
        f"{max(abs(c['measured_young_modulus'] / c['young_modulus'] - 1) for c in calibration):.2g}"
        f" ({calibration_seconds:.0f} s)")
    fem_rows, runs = [], []
    fem_seconds = 0.0
    for dim in dims:
        for name in scenes:
            scene = Scene(name, dim)
            ref = fem_reference(scene, quick)
            fem_seconds += ref["seconds"]
            fem_rows.append(ref)
            state = "converged" if ref["converged"] else "NOT converged"
            log(f"{dim}D {name}: FEM {ref['value']:.6g} ({state}, last change "
                f"{100 * ref['change']:.2f}%, {ref['history'][-1]['dofs']} DOFs, "
                f"{ref['seconds']:.0f} s), omega_1 {ref['omega_1']:.4g} rad/s")
            for voxels in resolutions(dim, quick):
                for model in MODELS:
                    r = run_case(scene, model, voxels, ref["value"], ref["omega_1"], quick)
                    runs.append(r)
                    log(f"  {model:15s} {voxels:3d} voxels: {r['elements']:6d} elements "
                        f"{r['vertices']:6d} vertices {r['substeps']:4d} substeps  value "
                        f"{r['value']:.6g}  error {100 * r['error_vs_fem']:6.2f}%  "
                        f"s/sim-s {r['seconds_per_sim_second']:.3g}"
                        + ("" if r["settled"] else "  NOT SETTLED"))
    cases = [{k: r[k] for k in CASE_KEYS} for r in runs]
    result = {"calibration": calibration, "cases": cases}
    doc = {
        **result,
        "targets": summary(runs),
        "fem": fem_rows,
        "runs": runs,
        "settings": {"young_modulus": YOUNG_MODULUS, "poisson_ratio": POISSON_RATIO,
                     "density": DENSITY, "gravity": GRAVITY, "body_size_m": BODY_SIZE,
                     "compression_strain": COMPRESSION_STRAIN,
                     "indenter_radius_m": INDENTER_RADIUS,
                     "indentation_depth_m": INDENTATION_DEPTH, "quick": bool(quick),
                     "fem_seconds": fem_seconds, "calibration_seconds": calibration_seconds,
                     "total_seconds": time.perf_counter() - start},
    }
    (out / "fidelity.json").write_text(json.dumps(doc, indent=1))
    (out / "fidelity.md").write_text(markdown(doc))
    plot(doc, out / "fidelity.png")
    log(f"wrote {out / 'fidelity.json'}, {out / 'fidelity.md'}, {out / 'fidelity.png'} "
        f"({time.perf_counter() - start:.0f} s)")
    return result
