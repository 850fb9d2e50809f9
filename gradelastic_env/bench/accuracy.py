"""Error against run time (``gradelastic bench accuracy --out DIR``; DESIGN.md §7, issue 6).

Four standard scenes, in 2D on a disk 64 voxels across and in 3D on a ball 24
voxels across, body size (diameter) 1, density 1, material ``E = 1`` (``material``
stiffness mode: shear modulus ``μ = E/(2d)``, shear-wave speed ``sqrt(μ/ρ)``):

1. ``drop`` — dropped from 0.05 onto a floor under gravity, it sags and settles
   (per-vertex air drag, the same for every model);
2. ``indent`` — resting on the floor, a circle of radius 0.1 presses 0.15 into its top,
   holds, then lifts off;
3. ``spin`` — a free body (no gravity, no floor) starting in a fast rigid spin: the
   centrifugal stretch oscillates while it turns once;
4. ``compress`` — a circle of radius 1 (almost a platen) squeezes it against the floor
   to 40% of its height, holds, then lifts off.

Models, all on the same voxels, material and lumped masses:

* ``reference`` — one elastic element per voxel (``max_level = 0``) at a conservative
  sub-step (``safety_factor = 0.25`` and the manipulator's ``step_fraction`` halved to
  0.125, half of both stability bounds the other models use);
* ``full-resolution`` — the same mesh at the default sub-step (``safety_factor = 0.5``):
  separates the sub-step's share of the error from the mesh's;
* ``gradational-g{g}`` — the gradational mesh with grade ``g`` (0, 1, 2), no level cap;
  ``gradational-g{g}-m{M}`` with ``max_level = M``;
* ``mass-spring``, ``linear-fem`` — :mod:`gradelastic_env.bench.baselines`.

Error (DESIGN.md §7): at every recorded time (every control step of 1/30 s), the RMS
distance between the model's surface vertices and the reference's vertices at the
same rest position (matched by lattice point), relative to the body size;
``error_mean`` / ``error_max`` are its mean / max over the trajectory.
``error_rel_deformation = error_mean / deformation_mean`` where ``deformation_mean``
is the mean over time of the reference's RMS surface displacement from its rest shape
after removing the best rigid motion (also relative to the body size).
Run time: ``seconds_per_sim_second`` = wall seconds of the ``step`` calls per simulated
second (minimum over repeats until 3 s of runs, at most 8; the machine is shared, so the
process's CPU time is also given: on an idle machine the two agree, the kernels being
single-threaded). Peak deformation of a scene: the largest non-rigid displacement of a
surface vertex (``peak_deformation_max``) and the largest RMS one
(``peak_deformation_rms``), both relative to the body size; the issue's >= 10% is
checked on the former.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..extras import require
from ..sim.mesh import build_mesh
from ..sim.voxels import make_shape
from ..sim.world import Manipulator, SimulationDiverged, World
from .baselines import LinearFEMWorld, MassSpringWorld

__all__ = [
    "Scene",
    "standard_scenes",
    "model_specs",
    "rigid_residual",
    "run_scene",
    "run_accuracy",
]

CONTROL_DT = 1.0 / 30.0
STIFFNESS = 1.0
DENSITY = 1.0
REFERENCE_SAFETY = 0.25


@dataclass(frozen=True)
class Scene:
    """One standard scene. Lengths in body sizes (the voxel grid is 1 across), times
    in seconds. ``keyframes``: the manipulator's centre at given times (linear in
    between, held after the last)."""

    name: str
    dim: int
    size: int
    duration: float
    gravity: float = 0.0
    floor: bool = True
    lift: float = 0.0  # initial height of the body's bottom above the floor
    table_drag: float = 0.0
    damping: float = 0.0
    spin: float = 0.0  # initial rigid angular velocity [rad/s] (about z)
    radius: float = 0.0
    friction: float = 0.5
    keyframes: tuple = ()
    description: str = ""

    @property
    def has_manipulator(self) -> bool:
        return len(self.keyframes) > 0

    def manipulator_at(self, t: float) -> np.ndarray:
        times = np.array([k[0] for k in self.keyframes])
        pos = np.array([k[1] for k in self.keyframes], dtype=np.float64)
        return np.array([np.interp(t, times, pos[:, a]) for a in range(pos.shape[1])])

    def max_speed(self) -> float:
        v = 0.0
        for (t0, p0), (t1, p1) in zip(self.keyframes[:-1], self.keyframes[1:]):
            v = max(v, float(np.linalg.norm(np.subtract(p1, p0))) / (t1 - t0))
        return v


def _centre(dim: int, height: float) -> tuple:
    return tuple([0.5] * (dim - 1) + [height])


def standard_scenes(dims=(2, 3), quick: bool = False) -> list[Scene]:
    """The four scenes of issue 6 in each of ``dims`` (``quick``: smaller bodies and
    shorter runs, for tests and smoke runs)."""
    out = []
    for dim in dims:
        size = (64 if dim == 2 else 24) if not quick else (24 if dim == 2 else 10)
        s = 1.0 if not quick else 0.5  # time scale of the quick runs
        out += [
            Scene("drop", dim, size, 4.0 * s, gravity=0.12, lift=0.05, table_drag=1.5,
                  description="dropped from 0.05 onto the floor under gravity 0.12, sags and settles"),
            Scene("indent", dim, size, 3.5 * s, gravity=0.02, table_drag=1.5, radius=0.1,
                  keyframes=((0.0, _centre(dim, 1.12)), (0.4 * s, _centre(dim, 1.12)),
                             (1.4 * s, _centre(dim, 0.95)), (1.9 * s, _centre(dim, 0.95)),
                             (2.3 * s, _centre(dim, 1.12))),
                  description="a circle of radius 0.1 presses 0.15 into the top, holds, lifts off"),
            Scene("spin", dim, size, 4.2 * s, floor=False, spin=1.5,
                  description="free body starting in a rigid spin of 1.5 rad/s (one turn)"),
            Scene("compress", dim, size, 4.5 * s, gravity=0.02, table_drag=1.5, radius=1.0,
                  keyframes=((0.0, _centre(dim, 2.02)), (0.3 * s, _centre(dim, 2.02)),
                             (1.8 * s, _centre(dim, 1.40)), (2.3 * s, _centre(dim, 1.40)),
                             (3.3 * s, _centre(dim, 2.02))),
                  description="a circle of radius 1 squeezes the body to 40% of its height, "
                              "holds, lifts off"),
        ]
    return out


@dataclass(frozen=True)
class ModelSpec:
    name: str
    kind: str  # "world", "mass-spring", "linear-fem"
    grade: int = 0
    max_level: int | None = None
    safety_factor: float = 0.5


def model_specs(quick: bool = False) -> list[ModelSpec]:
    specs = [
        ModelSpec("reference", "world", 0, 0, REFERENCE_SAFETY),
        ModelSpec("full-resolution", "world", 0, 0, 0.5),
        ModelSpec("gradational-g0", "world", 0, None),
        ModelSpec("gradational-g1", "world", 1, None),
        ModelSpec("gradational-g2", "world", 2, None),
        ModelSpec("gradational-g0-m1", "world", 0, 1),
        ModelSpec("gradational-g0-m2", "world", 0, 2),
        ModelSpec("gradational-g0-m3", "world", 0, 3),
        ModelSpec("gradational-g1-m2", "world", 1, 2),
        ModelSpec("mass-spring", "mass-spring"),
        ModelSpec("linear-fem", "linear-fem"),
    ]
    if quick:
        keep = {"reference", "gradational-g0", "gradational-g1", "mass-spring", "linear-fem"}
        specs = [s for s in specs if s.name in keep]
    return specs


# ----------------------------------------------------------------------------------
# Geometry helpers
# ----------------------------------------------------------------------------------


def rigid_residual(x: np.ndarray, X: np.ndarray) -> np.ndarray:
    """``x - (R X + t)`` for the best proper rigid motion (Kabsch, det fixed to +1)."""
    xc = x - x.mean(axis=0)
    Xc = X - X.mean(axis=0)
    u, _, vt = np.linalg.svd(Xc.T @ xc)
    sign = np.ones(x.shape[1])
    sign[-1] = np.sign(np.linalg.det(u @ vt)) or 1.0
    R = (u * sign) @ vt  # maps Xc rows: Xc @ R ≈ xc
    return xc - Xc @ R


def body_volume(mesh, x: np.ndarray) -> float:
    """Area (2D, shoelace over the surface loops) or volume (3D, divergence theorem
    over the surface quads split into triangles) of the body at positions ``x``."""
    if mesh.dim == 2:
        e = np.asarray(mesh.surface_edges)
        a, b = x[e[:, 0]], x[e[:, 1]]
        return 0.5 * float(np.sum(a[:, 0] * b[:, 1] - b[:, 0] * a[:, 1]))
    f = np.asarray(mesh.surface_faces)
    p0, p1, p2, p3 = (x[f[:, k]] for k in range(4))
    v = np.einsum("ij,ij->i", p0, np.cross(p1, p2)) + np.einsum("ij,ij->i", p0, np.cross(p2, p3))
    return float(v.sum() / 6.0)


def _surface_match(ref_mesh, mesh) -> np.ndarray:
    """For each of the reference's surface vertices, the vertex of ``mesh`` at the
    same lattice point (rest position)."""
    lut: dict[tuple, int] = {}
    dup = set()
    for i in np.asarray(mesh.surface_vertices):
        key = tuple(int(c) for c in mesh.lattice_points[i])
        if key in lut:
            dup.add(key)
        lut[key] = int(i)
    out = []
    for i in np.asarray(ref_mesh.surface_vertices):
        key = tuple(int(c) for c in ref_mesh.lattice_points[i])
        if key in dup or key not in lut:
            raise AssertionError(f"surface lattice point {key} not matched uniquely")
        out.append(lut[key])
    return np.array(out, dtype=np.int64)


# ----------------------------------------------------------------------------------
# Running
# ----------------------------------------------------------------------------------


@dataclass
class Trajectory:
    surface: np.ndarray  # (T, n, d) positions of the reference's surface points
    times: np.ndarray
    substeps: int
    wall: float
    cpu: float
    volume: np.ndarray  # (T,)
    contact_force: np.ndarray  # (T,) |force on the manipulator|
    diverged_at: float | None = None
    extra: dict = field(default_factory=dict)


def _make_model(spec: ModelSpec, voxels: np.ndarray, scene: Scene):
    h = 1.0 / scene.size
    d = scene.dim
    g = None if scene.gravity == 0.0 else [0.0] * (d - 1) + [-scene.gravity]
    manip = None
    if scene.has_manipulator:
        # The reference's manipulator bound is as conservative as its elastic one.
        fraction = 0.25 * min(1.0, spec.safety_factor / 0.5)
        manip = Manipulator(radius=scene.radius, position=scene.manipulator_at(0.0),
                            max_speed=1.01 * scene.max_speed(), friction=scene.friction,
                            step_fraction=fraction)
    common = dict(gravity=g, floor=0.0 if scene.floor else None, floor_friction=0.5,
                  table_drag=scene.table_drag, damping=scene.damping, control_dt=CONTROL_DT,
                  manipulator=manip)
    if spec.kind == "world":
        mesh = build_mesh(voxels, grade=spec.grade, max_level=spec.max_level, voxel_size=h,
                          density=DENSITY, stiffness=STIFFNESS)
        model = World(mesh, safety_factor=spec.safety_factor, **common)
        elements = mesh.n_elements
    else:
        mesh = build_mesh(voxels, max_level=0, voxel_size=h, density=DENSITY, stiffness=STIFFNESS)
        cls = MassSpringWorld if spec.kind == "mass-spring" else LinearFEMWorld
        model = cls(mesh, safety_factor=spec.safety_factor, **common)
        elements = model.n_elements
    return model, mesh, elements


def _initial_state(mesh, scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    x = np.array(mesh.rest_positions, dtype=np.float64)
    x[:, -1] += scene.lift
    v = np.zeros_like(x)
    if scene.spin:
        c = np.asarray(mesh.vertex_mass) @ x / np.sum(mesh.vertex_mass)
        r = x - c
        v[:, 0] = -scene.spin * r[:, 1]
        v[:, 1] = scene.spin * r[:, 0]
    return x, v


def _simulate(model, mesh, scene: Scene, match: np.ndarray) -> Trajectory:
    n_steps = int(round(scene.duration / CONTROL_DT))
    x0, v0 = _initial_state(mesh, scene)
    model.reset()
    model.set_positions(x0, v0)
    if scene.has_manipulator:
        model.manipulator_position = scene.manipulator_at(0.0)
    surf = np.empty((n_steps + 1, len(match), mesh.dim))
    vol = np.empty(n_steps + 1)
    force = np.zeros(n_steps + 1)
    surf[0] = model.positions[match]
    vol[0] = body_volume(mesh, model.positions)
    wall = cpu = 0.0
    substeps = 0
    diverged_at = None
    done = n_steps
    for k in range(n_steps):
        t = k * CONTROL_DT
        if scene.has_manipulator:
            target = scene.manipulator_at(t + CONTROL_DT)
            model.manipulator_velocity = (target - model.manipulator_position) / CONTROL_DT
        w0, c0 = time.perf_counter(), time.process_time()
        try:
            r = model.step(CONTROL_DT)
        except SimulationDiverged:
            wall += time.perf_counter() - w0
            cpu += time.process_time() - c0
            diverged_at = t
            done = k
            break
        wall += time.perf_counter() - w0
        cpu += time.process_time() - c0
        substeps = r.substeps
        x = model.positions
        surf[k + 1] = x[match]
        vol[k + 1] = body_volume(mesh, x)
        force[k + 1] = float(np.linalg.norm(r.contact_force))
    T = done + 1
    return Trajectory(surf[:T], np.arange(T) * CONTROL_DT, substeps, wall, cpu, vol[:T],
                      force[:T], diverged_at)


def run_scene(scene: Scene, specs: list[ModelSpec], log: Callable = print,
              min_timing: float = 1.0, max_repeats: int = 4) -> tuple[list[dict], dict]:
    """Run every model on ``scene``; returns ``(rows, peaks)``."""
    voxels = make_shape("ball", scene.dim, scene.size)
    ref_mesh = build_mesh(voxels, max_level=0, voxel_size=1.0 / scene.size, density=DENSITY,
                          stiffness=STIFFNESS)
    rest_surface = np.asarray(ref_mesh.rest_positions)[np.asarray(ref_mesh.surface_vertices)]
    body = float(np.max(np.ptp(np.asarray(ref_mesh.rest_positions), axis=0)))
    results = {}
    for spec in specs:
        model, mesh, elements = _make_model(spec, voxels, scene)
        match = _surface_match(ref_mesh, mesh)
        traj = _simulate(model, mesh, scene, match)  # also compiles / loads the cache
        walls, cpus = [traj.wall], [traj.cpu]
        while sum(walls) < min_timing and len(walls) < max_repeats and traj.diverged_at is None:
            again = _simulate(model, mesh, scene, match)
            walls.append(again.wall)
            cpus.append(again.cpu)
        sim = max(traj.times[-1], CONTROL_DT)
        results[spec.name] = (spec, mesh, elements, traj, min(walls) / sim, min(cpus) / sim)
        log(f"  {scene.dim}D {scene.name:9s} {spec.name:20s} elements={elements:6d} "
            f"vertices={mesh.n_vertices:6d} substeps={traj.substeps:3d} "
            f"s/sim-s={min(walls) / sim:.3g}"
            + (f"  DIVERGED at t={traj.diverged_at:.2f}" if traj.diverged_at is not None else ""))

    ref = results["reference"][3]
    ref_dev = np.array([np.sqrt(np.mean(np.sum(rigid_residual(s, rest_surface) ** 2, axis=1)))
                        for s in ref.surface]) / body
    ref_devmax = np.array([np.max(np.linalg.norm(rigid_residual(s, rest_surface), axis=1))
                           for s in ref.surface]) / body
    deformation_mean = float(np.mean(ref_dev))
    peaks = {
        "scene": scene.name,
        "dim": scene.dim,
        "size": scene.size,
        "description": scene.description,
        "peak_deformation_max": float(ref_devmax.max()),
        "peak_deformation_rms": float(ref_dev.max()),
        "peak_time": float(ref.times[int(np.argmax(ref_devmax))]),
        "deformation_mean": deformation_mean,
        "meets_10_percent": bool(ref_devmax.max() >= 0.10),
    }
    rows = []
    rest_volume = body_volume(ref_mesh, np.asarray(ref_mesh.rest_positions))
    for name, (_spec, mesh, elements, traj, sps, cps) in results.items():
        T = len(traj.times)
        diff = traj.surface - ref.surface[:T]
        err = np.sqrt(np.mean(np.sum(diff**2, axis=2), axis=1)) / body
        final = rigid_residual(traj.surface[-1], rest_surface)
        vr = traj.volume / rest_volume
        rows.append({
            "scene": scene.name,
            "dim": scene.dim,
            "model": name,
            "elements": int(elements),
            "vertices": int(mesh.n_vertices),
            "substeps": int(traj.substeps),
            "seconds_per_sim_second": float(sps),
            "cpu_seconds_per_sim_second": float(cps),
            "error_mean": float(err.mean()),
            "error_max": float(err.max()),
            "error_rel_deformation": float(err.mean() / deformation_mean),
            "final_residual": float(np.sqrt(np.mean(np.sum(final**2, axis=1))) / body),
            "volume_ratio_max": float(vr.max()),
            "volume_ratio_min": float(vr.min()),
            "peak_contact_force": float(traj.contact_force.max()),
            "diverged_at": traj.diverged_at,
            "simulated_seconds": float(traj.times[-1]),
        })
    ref_row = next(r for r in rows if r["model"] == "reference")
    for r in rows:
        r["speedup_vs_reference"] = ref_row["seconds_per_sim_second"] / r["seconds_per_sim_second"]
    return rows, peaks


# ----------------------------------------------------------------------------------
# Output
# ----------------------------------------------------------------------------------


COLUMNS = ("model", "elements", "vertices", "substeps", "seconds_per_sim_second",
           "cpu_seconds_per_sim_second", "speedup_vs_reference", "error_mean", "error_max",
           "error_rel_deformation", "final_residual", "volume_ratio_max", "volume_ratio_min",
           "peak_contact_force")


def _fmt(v) -> str:
    if isinstance(v, float):
        if v == 0.0:
            return "0"
        if abs(v) >= 100 or abs(v) < 1e-3:
            return f"{v:.3g}"
        return f"{v:.4f}" if abs(v) < 1 else f"{v:.3g}"
    return str(v)


def markdown(rows: list[dict], peaks: list[dict], header: str = "") -> str:
    lines = ["# Error against run time", ""]
    if header:
        lines += [header, ""]
    for p in peaks:
        lines.append(f"## {p['dim']}D {p['scene']} ({p['size']} voxels across)")
        lines.append("")
        lines.append(f"{p['description']}. Peak deformation of the reference: "
                     f"{100 * p['peak_deformation_max']:.1f}% of the body size (largest surface "
                     f"vertex, rigid motion removed; RMS {100 * p['peak_deformation_rms']:.1f}%) "
                     f"at t = {p['peak_time']:.2f} s; mean RMS deformation "
                     f"{100 * p['deformation_mean']:.2f}%.")
        lines.append("")
        lines.append("| " + " | ".join(COLUMNS) + " |")
        lines.append("|" + "---|" * len(COLUMNS))
        for r in rows:
            if r["scene"] != p["scene"] or r["dim"] != p["dim"]:
                continue
            cells = [_fmt(r[c]) for c in COLUMNS]
            if r["diverged_at"] is not None:
                cells[0] += f" (diverged at t={r['diverged_at']:.2f} s)"
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def plot(rows: list[dict], peaks: list[dict], path: Path) -> None:
    matplotlib = require("matplotlib", "the accuracy plot")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullFormatter

    n = len(peaks)
    cols = min(4, n)
    nrows = math.ceil(n / cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(4.2 * cols, 3.6 * nrows), squeeze=False)
    models = list(dict.fromkeys(r["model"] for r in rows))
    markers = dict(zip(models, "*osD^v<>phX+"))
    cmap = plt.get_cmap("tab10")
    colors = {m: cmap(i % 10) for i, m in enumerate(models)}
    for ax, p in zip(axes.ravel(), peaks):
        for r in rows:
            if r["scene"] != p["scene"] or r["dim"] != p["dim"]:
                continue
            if r["model"] == "reference":
                ax.axvline(r["seconds_per_sim_second"], color="k", ls="--", lw=0.8,
                           label="reference (run time)")
                continue
            y = max(r["error_mean"], 1e-6)  # an exact match (0) is drawn at 1e-6
            ax.loglog(r["seconds_per_sim_second"], y, markers[r["model"]], color=colors[r["model"]],
                      ms=8, mfc="none" if r["diverged_at"] is not None else colors[r["model"]],
                      label=r["model"] + (" (diverged)" if r["diverged_at"] is not None else ""))
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.yaxis.set_minor_formatter(NullFormatter())
        ax.set_title(f"{p['dim']}D {p['scene']}")
        ax.set_xlabel("wall seconds per simulated second")
        ax.set_ylabel("mean error / body size")
        ax.grid(True, which="both", alpha=0.3)
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    handles = {}
    for ax in axes.ravel()[:n]:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(lab.replace(" (diverged)", ""), h)
    fig.legend(list(handles.values()), list(handles.keys()), loc="lower center",
               ncol=min(6, len(handles)), fontsize=8)
    fig.tight_layout(rect=(0, 0.08 if nrows == 1 else 0.06, 1, 1))
    fig.savefig(path, dpi=120)
    plt.close(fig)


def run_accuracy(out_dir, quick: bool = False, log: Callable = print, dims=(2, 3)) -> list[dict]:
    """Run the scenes, write ``accuracy.json``, ``accuracy.md``, ``accuracy.png`` into
    ``out_dir`` and return the rows (one per scene, dimension and model)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    specs = model_specs(quick)
    rows, peaks = [], []
    start = time.perf_counter()
    for scene in standard_scenes(dims, quick):
        log(f"{scene.dim}D {scene.name}: {scene.description}")
        r, p = run_scene(scene, specs, log, min_timing=0.2 if quick else 3.0,
                         max_repeats=1 if quick else 8)
        rows += r
        peaks.append(p)
        log(f"  peak deformation {100 * p['peak_deformation_max']:.1f}% of the body size "
            f"(RMS {100 * p['peak_deformation_rms']:.1f}%)")
    header = (f"Material E = {STIFFNESS}, density {DENSITY}, body size 1, control step "
              f"{CONTROL_DT:.4g} s; reference safety factor {REFERENCE_SAFETY}, others 0.5. "
              f"Errors relative to the body size; run time in wall seconds per simulated "
              f"second (single thread, shared machine). Total {time.perf_counter() - start:.0f} s.")
    (out / "accuracy.json").write_text(json.dumps(rows, indent=1))
    (out / "accuracy.md").write_text(markdown(rows, peaks, header))
    (out / "peaks.json").write_text(json.dumps(peaks, indent=1))
    plot(rows, peaks, out / "accuracy.png")
    log(f"wrote {out / 'accuracy.json'}, {out / 'accuracy.md'}, {out / 'accuracy.png'}")
    return rows
