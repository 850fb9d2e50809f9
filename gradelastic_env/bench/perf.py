"""Simulator speed (``gradelastic bench perf``).

It measures speed; it asserts nothing. It gives the paper's Table 1
figures — microseconds per vertex per sub-step and the largest ball that runs in
real time with the plain per-element ``k = 10000`` and unit vertex masses — for
the gradational mesh and the full-resolution reference, on one thread and on all.
``NUMBA_NUM_THREADS`` caps the threads. Environment throughput is
:mod:`gradelastic_env.bench.throughput`.

Against a yardstick (``naive``): the project's kernel and the naive fixed-grid numba
kernel of :mod:`gradelastic_env.bench.naive` on the same full-resolution boxes (2D
box 64, 3D box 16), from the same deformed, moving start with the same sub-step,
single-threaded and in turn (``NAIVE_ROUNDS`` rounds, the medians and the median of
the per-round ratios). The kernel is timed as the naive one works (no self-contact,
no damping, gravity or contact) and, in 2D, also as ``bench perf`` times it above
(self-contact on); the gradational meshes' figures are set against the naive kernel of
their dimension. ``realtime_3d_one_thread``: the largest 3D gradational ball whose
simulated second costs at most a wall second at ``k = 10000`` on one thread, its size
refined by bisection, measured ``REALTIME_RUNS`` times (every run and the smallest).
"""

from __future__ import annotations

import dataclasses
import platform
import time

import numpy as np

from ..sim.mesh import Mesh, build_mesh
from ..sim.voxels import make_shape
from .naive import NaiveBox


def cpu_name() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _threads():
    import numba

    return numba.config.NUMBA_NUM_THREADS


def paper_mesh(mesh: Mesh, k: float = 10000.0) -> Mesh:
    """The paper's Table 1 setting: plain ``k`` per element, unit mass per vertex."""
    plain = mesh.with_material(stiffness=k, stiffness_mode="per_element")
    ones = np.ones(mesh.n_vertices)
    ones.flags.writeable = False
    return dataclasses.replace(plain, vertex_mass=ones)


def _deformed_world(mesh: Mesh, parallel: bool, seed: int = 0, self_contact=None):
    """A world whose body starts slightly deformed and moving, so every element
    has work to do (rotations are extracted from non-trivial shapes)."""
    from ..sim.world import World

    # No damping: the paper's model has none, and it would tie the sub-step to the
    # density-lumped damping weights rather than to the unit masses of the setting.
    world = World(mesh, parallel=parallel, control_dt=1.0 / 30.0, self_contact=self_contact)
    rng = np.random.default_rng(seed)
    x = np.asarray(mesh.rest_positions) * (1.0 + 0.02 * rng.standard_normal(mesh.dim))
    x = x + 0.05 * mesh.voxel_size * rng.standard_normal(x.shape)
    world.set_positions(x, 0.1 * rng.standard_normal(x.shape))
    return world


def time_substeps(mesh: Mesh, parallel: bool, min_seconds: float = 0.3,
                  substeps_per_call: int = 100, self_contact=None) -> dict:
    """Wall time per sub-step and per vertex-step of ``mesh``'s world
    (``self_contact``: the :class:`World`'s setting, ``None`` its default)."""
    world = _deformed_world(mesh, parallel, self_contact=self_contact)
    dt = world.dt_max * 0.999
    control = substeps_per_call * dt
    world.step(control)  # compile / load the cache, warm the caches
    calls, substeps, elapsed = 0, 0, 0.0
    start = time.perf_counter()
    while elapsed < min_seconds or calls < 3:
        result = world.step(control)
        substeps += result.substeps
        calls += 1
        elapsed = time.perf_counter() - start
    per_substep = elapsed / substeps
    return {
        "elements": mesh.n_elements,
        "vertices": mesh.n_vertices,
        "us_per_substep": per_substep * 1e6,
        "us_per_vertex_step": per_substep * 1e6 / mesh.n_vertices,
        "dt_max": world.dt_max,
    }


def seconds_per_sim_second(mesh: Mesh, parallel: bool) -> tuple[float, int]:
    """Wall seconds per simulated second with the sub-step from the stability bound."""
    world = _deformed_world(mesh, parallel)
    n_sub, _ = world.substeps_for(1.0 / 30.0)
    world.step()
    steps, start = 0, time.perf_counter()
    while True:
        world.step()
        steps += 1
        elapsed = time.perf_counter() - start
        if elapsed > 0.25 or steps >= 60:
            break
    return elapsed / (steps / 30.0), n_sub


def largest_realtime_ball(dim: int, reference: bool, threads: int, sizes) -> dict:
    """Grow the ball until a simulated second costs more than a wall second, on the
    faster of the serial and (with several threads) the parallel path."""
    best = None
    for size in sizes:
        grid = make_shape("ball", dim, size)
        mesh = paper_mesh(build_mesh(grid, max_level=0 if reference else None))
        ratio, n_sub = seconds_per_sim_second(mesh, False)
        path = "serial"
        if threads > 1:
            ratio_par, _ = seconds_per_sim_second(mesh, True)
            if ratio_par < ratio:
                ratio, path = ratio_par, "parallel"
        row = {"size": size, "voxels": mesh.n_voxels, "elements": mesh.n_elements,
               "vertices": mesh.n_vertices, "seconds_per_sim_second": ratio,
               "substeps_per_second": n_sub * 30, "path": path}
        if ratio > 1.0:
            return {"realtime": best, "first_too_slow": row}
        best = row
    return {"realtime": best, "first_too_slow": None}


def _time_naive(mesh: Mesh, min_seconds: float, substeps_per_call: int = 100) -> float:
    """Microseconds per vertex per sub-step of the naive kernel on ``mesh``'s box, from
    the start and with the sub-step of :func:`time_substeps`."""
    world = _deformed_world(mesh, False)
    dt = world.dt_max * 0.999
    shape = np.asarray(mesh.voxels).shape
    naive = NaiveBox(shape, mesh.voxel_size, float(mesh.element_stiffness[0]),
                     mesh.vertex_mass)
    if not np.array_equal(naive.x, np.asarray(mesh.rest_positions)):
        raise ValueError("the naive kernel takes a full box numbered in C order")
    naive.x[:] = world.positions
    naive.v[:] = world.velocities
    naive.steps(substeps_per_call, dt)  # compile / load the cache, warm the caches
    calls, elapsed = 0, 0.0
    start = time.perf_counter()
    while elapsed < min_seconds or calls < 3:
        naive.steps(substeps_per_call, dt)
        calls += 1
        elapsed = time.perf_counter() - start
    return elapsed / (calls * substeps_per_call) * 1e6 / mesh.n_vertices


NAIVE_BOXES = {"2d": ("reference_box64", 64), "3d": ("reference_box16", 16)}
NAIVE_ROUNDS = 5


def kernel_vs_naive(quick: bool = False, log=print) -> dict:
    """The project's kernel against the naive fixed-grid kernel, single-threaded (see
    the module docstring); restores the thread count it found."""
    import numba

    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    seconds = 0.05 if quick else 0.15
    rounds = 2 if quick else NAIVE_ROUNDS
    out = {}
    try:
        for dim_key, (name, size) in NAIVE_BOXES.items():
            dim = 2 if dim_key == "2d" else 3
            box = paper_mesh(build_mesh(make_shape("box", dim, size), max_level=0))
            grad_name, (shape, gsize, _) = [
                item for item in PERF_MESHES[dim_key].items() if item[1][2] is None][0]
            grad = paper_mesh(build_mesh(make_shape(shape, dim, gsize)))
            series = {"naive": [], "kernel": [], "kernel_default": [], "gradational": [],
                      "gradational_default": []}
            for _ in range(rounds):
                series["naive"].append(_time_naive(box, seconds))
                series["kernel"].append(time_substeps(box, False, seconds,
                                                      self_contact=False)["us_per_vertex_step"])
                series["gradational"].append(time_substeps(grad, False, seconds,
                                                           self_contact=False)["us_per_vertex_step"])
                if dim == 2:  # also as timed above: the body's contact with itself on
                    series["kernel_default"].append(
                        time_substeps(box, False, seconds)["us_per_vertex_step"])
                    series["gradational_default"].append(
                        time_substeps(grad, False, seconds)["us_per_vertex_step"])
            naive = np.asarray(series["naive"])
            row = {"elements": box.n_elements, "vertices": box.n_vertices,
                   "naive_us_per_vertex_step": float(np.median(naive))}
            grow = {"elements": grad.n_elements, "vertices": grad.n_vertices}
            for key, target, label in (("kernel", row, ""), ("kernel_default", row, "_self_contact"),
                                       ("gradational", grow, ""),
                                       ("gradational_default", grow, "_self_contact")):
                if not series[key]:
                    continue
                values = np.asarray(series[key])
                target[f"us_per_vertex_step{label}"] = float(np.median(values))
                target[f"ratio_to_naive{label}"] = float(np.median(values / naive))
                target[f"ratio_to_naive{label}_range"] = [float(np.min(values / naive)),
                                                          float(np.max(values / naive))]
            out[dim_key] = {name: row, grad_name: grow}
            for label, r in ((name, row), (grad_name, grow)):
                more = ""
                if "ratio_to_naive_self_contact" in r:
                    more = (f"; with self-contact {r['us_per_vertex_step_self_contact']:.4f} "
                            f"(x{r['ratio_to_naive_self_contact']:.2f})")
                log(f"{dim_key} {label:<20} kernel {r['us_per_vertex_step']:.4f} us/vertex-step "
                    f"on 1 thread, naive box {row['naive_us_per_vertex_step']:.4f}: "
                    f"x{r['ratio_to_naive']:.2f} (rounds x{r['ratio_to_naive_range'][0]:.2f}-"
                    f"{r['ratio_to_naive_range'][1]:.2f}){more}")
    finally:
        numba.set_num_threads(threads)
    return out


REALTIME_RUNS = 3
REALTIME_ONE_THREAD_SIZES = (48, 64, 80, 96, 112, 128, 144, 160, 176, 192)


def largest_realtime_3d_one_thread(sizes=REALTIME_ONE_THREAD_SIZES, runs: int = REALTIME_RUNS,
                                   log=print) -> dict:
    """The largest 3D gradational ball (``k = 10000``, unit masses) simulated in real
    time on one thread (serial path): the first size of ``sizes`` that is too slow,
    then bisection between it and the last in real time; ``runs`` times."""
    import numba

    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    meshes: dict[int, Mesh] = {}

    def measure(size: int) -> dict:
        if size not in meshes:
            meshes[size] = paper_mesh(build_mesh(make_shape("ball", 3, size)))
        mesh = meshes[size]
        ratio, n_sub = seconds_per_sim_second(mesh, False)
        return {"size": size, "elements": mesh.n_elements, "vertices": mesh.n_vertices,
                "seconds_per_sim_second": ratio, "substeps_per_second": n_sub * 30}

    results = []
    try:
        for _ in range(runs):
            good, bad = None, None
            for size in sizes:
                row = measure(size)
                if row["seconds_per_sim_second"] > 1.0:
                    bad = row
                    break
                good = row
            lo = good["size"] if good else 1
            hi = bad["size"] if bad else None
            while hi is not None and hi - lo > 1:
                mid = (lo + hi) // 2
                row = measure(mid)
                if row["seconds_per_sim_second"] > 1.0:
                    hi, bad = mid, row
                else:
                    lo, good = mid, row
            results.append({"realtime": good, "first_too_slow": bad})
            if good:
                log(f"3d real time on 1 thread: ball {good['size']} = {good['elements']} elements, "
                    f"{good['vertices']} vertices, {good['seconds_per_sim_second']:.2f} s per "
                    f"simulated s" + ("" if bad else " (largest size tried)"))
    finally:
        numba.set_num_threads(threads)
    counts = [r["realtime"]["elements"] if r["realtime"] else 0 for r in results]
    return {"elements": counts, "smallest": min(counts), "runs": results}


PERF_MESHES = {
    "2d": {"reference_box64": ("box", 64, 0), "gradational_ball64": ("ball", 64, None)},
    "3d": {"reference_box16": ("box", 16, 0), "gradational_ball32": ("ball", 32, None)},
}
REALTIME_SIZES = {
    2: (32, 64, 128, 256, 512, 768, 1024, 1536, 2048),
    3: (10, 16, 24, 32, 40, 48, 56, 64, 72, 80, 84, 88, 92, 96, 104, 112, 128),
}
REALTIME_REFERENCE_SIZES = {
    2: (16, 32, 48, 64, 96, 128, 192, 256, 384, 512),
    3: (6, 8, 10, 12, 16, 20, 24, 28, 32, 40, 48),
}


def run_perf(quick: bool = False, log=print) -> dict:
    import numba

    threads = _threads()
    out = {"threads": threads, "cpu": cpu_name(), "us_per_vertex_step": {},
           "us_per_vertex_step_parallel": {}, "parallel_speedup": {},
           "us_per_vertex_step_no_self_contact": {}}
    for dim_key, meshes in PERF_MESHES.items():
        dim = 2 if dim_key == "2d" else 3
        out["us_per_vertex_step"][dim_key] = {}
        out["us_per_vertex_step_parallel"][dim_key] = {}
        out["parallel_speedup"][dim_key] = {}
        for name, (shape, size, max_level) in meshes.items():
            mesh = paper_mesh(build_mesh(make_shape(shape, dim, size), max_level=max_level))
            numba.set_num_threads(1)
            serial = time_substeps(mesh, parallel=False, min_seconds=0.1 if quick else 0.4)
            numba.set_num_threads(threads)
            par = time_substeps(mesh, parallel=True, min_seconds=0.1 if quick else 0.4)
            out["us_per_vertex_step"][dim_key][name] = serial["us_per_vertex_step"]
            out["us_per_vertex_step_parallel"][dim_key][name] = par["us_per_vertex_step"]
            out["parallel_speedup"][dim_key][name] = serial["us_per_substep"] / par["us_per_substep"]
            extra = ""
            if dim == 2:  # what the body's contact with itself (on by default) costs
                numba.set_num_threads(1)
                bare = time_substeps(mesh, parallel=False, min_seconds=0.1 if quick else 0.4,
                                     self_contact=False)
                out["us_per_vertex_step_no_self_contact"].setdefault(dim_key, {})[name] = (
                    bare["us_per_vertex_step"])
                extra = f", {bare['us_per_vertex_step']:.4f} on 1 thread without self-contact"
            log(f"{dim_key} {name:<20} {mesh.n_elements:>7} elements {mesh.n_vertices:>7} vertices  "
                f"{serial['us_per_vertex_step']:.4f} us/vertex-step on 1 thread, "
                f"{par['us_per_vertex_step']:.4f} on {threads} "
                f"(x{out['parallel_speedup'][dim_key][name]:.2f}){extra}")
    # A large mesh, where threads pay off.
    big = paper_mesh(build_mesh(make_shape("ball", 3, 96 if not quick else 48)))
    numba.set_num_threads(1)
    s = time_substeps(big, parallel=False, min_seconds=0.2)
    numba.set_num_threads(threads)
    p = time_substeps(big, parallel=True, min_seconds=0.2)
    out["large_mesh"] = {"elements": big.n_elements, "vertices": big.n_vertices,
                         "us_per_vertex_step": s["us_per_vertex_step"],
                         "us_per_vertex_step_parallel": p["us_per_vertex_step"],
                         "parallel_speedup": s["us_per_substep"] / p["us_per_substep"]}
    log(f"3d large ball           {big.n_elements:>7} elements {big.n_vertices:>7} vertices  "
        f"{s['us_per_vertex_step']:.4f} us/vertex-step on 1 thread, "
        f"{p['us_per_vertex_step']:.4f} on {threads} (x{out['large_mesh']['parallel_speedup']:.2f})")

    out["naive"] = kernel_vs_naive(quick, log)
    out["realtime_3d_one_thread"] = largest_realtime_3d_one_thread(
        REALTIME_ONE_THREAD_SIZES[:3] if quick else REALTIME_ONE_THREAD_SIZES,
        1 if quick else REALTIME_RUNS, log)
    log(f"3d real time on 1 thread, {len(out['realtime_3d_one_thread']['elements'])} runs: "
        f"{out['realtime_3d_one_thread']['elements']} elements, smallest "
        f"{out['realtime_3d_one_thread']['smallest']}")

    out["realtime_elements"], out["realtime_elements_reference"] = {}, {}
    out["realtime_detail"] = {}
    for dim in (2, 3):
        key = f"{dim}d"
        sizes = REALTIME_SIZES[dim][: 4 if quick else None]
        ref_sizes = REALTIME_REFERENCE_SIZES[dim][: 4 if quick else None]
        grad = largest_realtime_ball(dim, False, threads, sizes)
        ref = largest_realtime_ball(dim, True, threads, ref_sizes)
        out["realtime_elements"][key] = grad["realtime"]["elements"] if grad["realtime"] else 0
        out["realtime_elements_reference"][key] = ref["realtime"]["elements"] if ref["realtime"] else 0
        out["realtime_detail"][key] = {"gradational": grad, "reference": ref}
        for label, res in (("gradational", grad), ("reference", ref)):
            rt = res["realtime"]
            more = "" if res["first_too_slow"] else " (largest size tried)"
            if rt:
                log(f"{key} real time, {label:<11}: ball {rt['size']:>4} ({rt['voxels']} voxels) = "
                    f"{rt['elements']:>7} "
                    f"elements, {rt['vertices']:>7} vertices, {rt['substeps_per_second']} sub-steps/s, "
                    f"{rt['seconds_per_sim_second']:.2f} s per simulated s ({rt['path']}){more}")
    return out
