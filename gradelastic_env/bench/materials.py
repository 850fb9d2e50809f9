"""SI materials in the scenes (``gradelastic bench materials``): for common materials,
the sub-steps per env step and the env steps per second of the default Push-v0 and
Push3D-v0 scenes with that material, and how the sub-step count grows with Young's
modulus. It measures; it asserts nothing.

The sub-step is set by the stiffest element for its mass (DESIGN.md §3): ``dt ~ h /
c`` with the wave speed ``c ~ sqrt(E / ρ)``, so the count grows like ``sqrt(E / ρ)``,
and with the Poisson ratio through the volume term's share of the bound (``~ (1 - 2ν)^-½``
near 0.5). The values are typical ones (orders of magnitude, not data sheets)."""

from __future__ import annotations

import math
import time

import gymnasium as gym
import numpy as np

from ..sim.stepping import DEFAULT_MAX_SUBSTEPS

__all__ = ["MATERIALS", "run_materials", "substeps_of"]

# (name, young_modulus [Pa], poisson_ratio, density [kg/m^3])
MATERIALS = (
    ("soft gel (Push-v0, Push3D-v0: 2.1 / 3.5 kPa)", None, 0.0, 1050.0),
    ("the same gel, nearly incompressible", None, 0.45, 1050.0),
    ("soft clay paste (Shape-v0: 15 kPa)", 1.5e4, 0.0, 1500.0),
    ("soft hydrogel, tissue-like", 1.0e4, 0.45, 1050.0),
    ("soft silicone rubber (Ecoflex-like)", 7.0e4, 0.49, 1070.0),
    ("soft polyurethane foam", 3.0e4, 0.25, 40.0),
    ("natural rubber", 1.5e6, 0.49, 930.0),
    ("cork", 2.0e7, 0.0, 200.0),
    ("polyethylene (LDPE)", 2.0e8, 0.4, 920.0),
    ("steel", 2.0e11, 0.3, 7850.0),
)
SCENES = ("GradElastic/Push-v0", "GradElastic/Push3D-v0")
# The modulus sweep: the default Push-v0 material times these factors.
SWEEP_FACTORS = (1.0, 10.0, 100.0, 1e3, 1e4, 1e5, 1e6)


_COUNTERS: dict[str, object] = {}


def substeps_of(env_id: str, young_modulus: float, poisson_ratio: float, density: float) -> int:
    """The stability bound's sub-steps per env step of ``env_id``'s default scene with
    that material, also past ``max_substeps``: what ``World.substeps_with`` gives for
    it on the scene's world (made once, without a cap, so it counts any number)."""
    if env_id not in _COUNTERS:
        _COUNTERS[env_id] = gym.make(env_id, max_substeps=10**9).unwrapped
    env = _COUNTERS[env_id]
    m = env.material.drawn(env.dim, young_modulus, poisson_ratio, density)
    return env.world.substeps_with(density=m.density, stiffness=m.stiffness,
                                   volume_stiffness=m.volume_stiffness)


def _rate(env_id: str, seconds: float, **material) -> tuple[float, float]:
    """``(env steps per second, mean info["substeps"])`` over random-action steps."""
    env = gym.make(env_id, **material)
    env.reset(seed=0)
    env.action_space.seed(0)
    for _ in range(10):  # warm up
        env.step(env.action_space.sample())
    counts, start = [], time.perf_counter()
    while True:
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
        counts.append(info["substeps"])
        if terminated or truncated:
            env.reset()
        elapsed = time.perf_counter() - start
        if elapsed >= seconds and len(counts) >= 10:
            break
    env.close()
    return len(counts) / elapsed, float(np.mean(counts))


def run_materials(quick: bool = False, log=print) -> dict:
    seconds = 0.3 if quick else 1.5
    defaults = {env_id: gym.make(env_id).unwrapped.material for env_id in SCENES}
    rows = []
    log(f"{'material':<46} {'E [Pa]':>9} {'nu':>5} {'rho':>6} "
        + " ".join(f"{s.split('/')[1]:>22}" for s in SCENES))
    for name, E, nu, rho in MATERIALS:
        row = {"material": name, "poisson_ratio": nu, "density": rho, "scenes": {}}
        cells = []
        for env_id in SCENES:
            young = defaults[env_id].young_modulus if E is None else E
            material = {"young_modulus": young, "poisson_ratio": nu, "density": rho}
            n = substeps_of(env_id, **material)
            cell = {"young_modulus": young, "substeps": n}
            if n <= DEFAULT_MAX_SUBSTEPS:
                cell["steps_per_second"], cell["mean_substeps"] = _rate(env_id, seconds,
                                                                        **material)
                cells.append(f"{n:>6} sub {cell['steps_per_second']:>7.0f}/s")
            else:
                cells.append(f"{n:>6} sub  refused")
            row["scenes"][env_id] = cell
        rows.append(row)
        shown = "default" if E is None else f"{E:.3g}"
        log(f"{name:<46} {shown:>9} {nu:>5.2f} {rho:>6.0f} " + " ".join(f"{c:>22}" for c in cells))
    sweep = []
    for env_id in SCENES:
        base = defaults[env_id]
        for nu in (0.0, 0.45):
            counts = [substeps_of(env_id, young_modulus=base.young_modulus * f,
                                  poisson_ratio=nu, density=base.density)
                      for f in SWEEP_FACTORS]
            # the growth exponent over the decades where the material sets the count
            # (at the soft end the manipulator's no-tunnelling bound may set it)
            slope = (math.log(counts[-1]) - math.log(counts[2])) / math.log(
                SWEEP_FACTORS[-1] / SWEEP_FACTORS[2])
            sweep.append({"scene": env_id, "poisson_ratio": nu,
                          "young_modulus": [base.young_modulus * f for f in SWEEP_FACTORS],
                          "substeps": counts, "exponent": slope})
            log(f"{env_id} nu={nu}: E x {list(SWEEP_FACTORS)} -> sub-steps {counts} "
                f"(~E^{slope:.3f} past 100x)")
    return {"materials": rows, "sweep": sweep, "max_substeps": DEFAULT_MAX_SUBSTEPS}
