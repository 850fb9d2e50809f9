"""Fixed-seed trajectories of Push-v0, Shape-v0 and a 3D world, asserted bit-identical
to a recording: a refactor that changes a single bit of an observation, a reward, an
info number or a vertex position fails here. Recorded before the package was re-laid
out (issue 11), which kept them bit for bit; re-recorded once after the physics
changes of issue 12 (self-contact that keeps angular momentum, converged 3D
rotations, sub-steps that follow the body's speed); the 3D world's part twice more
in issue 14: when the sphere began to meet every element face, not only the surface
(the first 16 control steps kept their bits, the press then reaches interior faces),
and when 3D self-contact became the default (the ball's elements keep their volume
floors and its surface clear of itself). The env parts once more in issue 15, when the
scenes' materials became SI (density 1050 and 1500 kg/m^3 with the stiffness scaled
alike: the same dynamics to rounding, observations within 3e-8 of the former
recording over its 140 steps, contact forces in N per metre, 1050 and 1500 times the
former numbers; the 3D world's part unchanged). Shape-v0's part once more in issue 16,
when its default target family took the two-sided kinds back (8 kinds instead of 4:
the drawn targets, so the observations and rewards, differ; the physics is
untouched: Push-v0's and the 3D world's parts kept every bit). The 3D world's part
once more when a 3D self-contact pair with a vertex resting on a wall began to open
along the wall instead of into it (in both recordings: the 3D world keeps every bit
across CPUs; its first 5 steps kept theirs, the ball then rests on the floor).

The bits depend on the processor as well as on the code: numba compiles for the host
CPU and NumPy and its BLAS pick their SIMD kernels by it, so on another CPU the same
code rounds differently (measured: on an AMD EPYC, ``znver3``, Shape-v0's
observations differ from the first recording by up to 7e-5 over its 142 steps, its
IoU by 1.3e-3, a voxel's worth, while Push-v0's and the 3D world's keep every bit).
A CPU that has a recording of its own, ``data/trajectories-<cpu>.npz`` (``<cpu>`` as
LLVM names the host, e.g. ``znver3``), is held to it bit for bit; any other to
``data/trajectories.npz``, the first one.

Re-record (only for an intended change of behaviour, saying so in the commit; then
also on every CPU that has a recording of its own, or delete those)::

    .venv/bin/python tests/test_trajectories.py --record          # the first one
    .venv/bin/python tests/test_trajectories.py --record-this-cpu # this CPU's own
"""

from __future__ import annotations

import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from llvmlite import binding as llvm

import gradelastic_env  # noqa: F401  (registers the ids)
from gradelastic_env.sim.mesh import build_mesh
from gradelastic_env.sim.voxels import make_shape
from gradelastic_env.sim.world import HalfPlane, Manipulator, World

FIRST_RECORDING = Path(__file__).parent / "data" / "trajectories.npz"
THIS_CPU_RECORDING = FIRST_RECORDING.with_name(f"trajectories-{llvm.get_host_cpu_name()}.npz")
DATA = THIS_CPU_RECORDING if THIS_CPU_RECORDING.exists() else FIRST_RECORDING
ENV_CASES = {"push": "GradElastic/Push-v0", "shape": "GradElastic/Shape-v0"}


def _toward_body(obs: np.ndarray, n_surface: int, rng) -> np.ndarray:
    """Head for the body's centre with some noise: the circle meets the body."""
    n = 2 * n_surface
    direction = obs[n + 4 : n + 6] - obs[n : n + 2]
    direction = direction / (np.linalg.norm(direction) + 1e-9)
    return np.clip(direction + rng.normal(0.0, 0.3, 2), -1, 1).astype(np.float32)


def env_trajectory(env_id: str) -> dict[str, np.ndarray]:
    """Two episodes (seeds 3 and 11) of 70 steps, reset on an episode's end."""
    env = gym.make(env_id)
    n_surface = len(env.unwrapped.surface_positions())
    rng = np.random.default_rng(0)
    rows: dict[str, list] = {"obs": [], "reward": [], "terminated": [], "truncated": []}
    infos: dict[str, list] = {}
    for seed in (3, 11):
        obs, _ = env.reset(seed=seed)
        rows["obs"].append(obs)
        for _ in range(70):
            obs, reward, terminated, truncated, info = env.step(_toward_body(obs, n_surface, rng))
            rows["obs"].append(obs)
            rows["reward"].append(reward)
            rows["terminated"].append(terminated)
            rows["truncated"].append(truncated)
            for key, value in info.items():
                if isinstance(value, str):
                    continue  # names are not numbers: compared through the env's attributes
                infos.setdefault(key, []).append(np.asarray(value, dtype=np.float64))
            if terminated or truncated:
                obs, _ = env.reset()
                rows["obs"].append(obs)
    out = {key: np.asarray(value) for key, value in rows.items()}
    out.update({f"info/{key}": np.asarray(value) for key, value in infos.items()})
    return out


def world_3d_trajectory(parallel: bool = False) -> dict[str, np.ndarray]:
    """A soft 3D ball dropped on a floor against a wall and pressed by the sphere."""
    mesh = build_mesh(make_shape("ball", 3, 8), grade=0, voxel_size=0.05, stiffness=20.0)
    world = World(
        mesh,
        gravity=(0.0, 0.0, -9.81),
        floor=-0.01,
        walls=[HalfPlane((1.0, 0.0, 0.0), -0.05, 0.3)],
        damping=1.0,
        manipulator=Manipulator(radius=0.08, position=(0.2, 0.2, 0.5), max_speed=1.0),
        control_dt=0.02,
        parallel=parallel,
    )
    positions, forces, energies = [], [], []
    for step in range(40):
        world.manipulator_velocity = (0.0, 0.0, -1.0) if step < 20 else (-0.5, -0.5, 0.2)
        result = world.step()
        positions.append(world.positions.copy())
        forces.append(result.contact_force)
        energies.append((result.energy, result.kinetic_energy, result.potential_energy,
                         result.substeps))
    return {"positions": np.asarray(positions), "contact_force": np.asarray(forces),
            "energies": np.asarray(energies)}


def record() -> dict[str, np.ndarray]:
    data = {}
    for name, env_id in ENV_CASES.items():
        data.update({f"{name}/{k}": v for k, v in env_trajectory(env_id).items()})
    data.update({f"world3d/{k}": v for k, v in world_3d_trajectory().items()})
    return data


def _stored(prefix: str) -> dict[str, np.ndarray]:
    with np.load(DATA) as stored:
        return {k[len(prefix) + 1 :]: stored[k] for k in stored.files if k.startswith(prefix + "/")}


def _assert_identical(expected: dict, got: dict) -> None:
    assert set(got) == set(expected)
    for key, value in expected.items():
        assert got[key].shape == value.shape, key
        assert np.array_equal(got[key], value), f"{key} differs from the recorded trajectory {DATA.name}"


@pytest.mark.parametrize("name", sorted(ENV_CASES))
def test_env_trajectory_is_bit_identical_to_the_recording(name):
    _assert_identical(_stored(name), env_trajectory(ENV_CASES[name]))


@pytest.mark.parametrize("parallel", [False, True])
def test_3d_world_trajectory_is_bit_identical_to_the_recording(parallel):
    _assert_identical(_stored("world3d"), world_3d_trajectory(parallel))


if __name__ == "__main__":
    targets = {"--record": FIRST_RECORDING, "--record-this-cpu": THIS_CPU_RECORDING}
    chosen = [targets[a] for a in sys.argv[1:] if a in targets]
    if len(chosen) != 1:
        sys.exit("usage: python tests/test_trajectories.py --record | --record-this-cpu")
    np.savez_compressed(chosen[0], **record())
    print(f"wrote {chosen[0]}")
