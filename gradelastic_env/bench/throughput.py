"""Environment throughput (``gradelastic bench env``): env steps per second per id,
unwrapped, wrapped and rendered, and through Gymnasium's Sync/Async vector envs.
It measures speed; it asserts nothing."""

from __future__ import annotations

import time

import gymnasium as gym

from ..envs import ENV_IDS


def time_env_steps(env, steps: int = 0, seconds: float = 0.0, render: bool = False) -> dict:
    """Random-action steps of ``env`` (at least ``steps`` and ``seconds``), resetting
    at episode ends: steps per second and the share spent in ``World.step``."""
    base = env.unwrapped
    env.reset(seed=0)
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(256)]
    for i in range(20):  # warm up (kernels loaded, caches hot)
        env.step(actions[i])
        if render:
            env.render()
    world_time = 0.0
    original = base.world.step

    def timed(control_dt=None):
        nonlocal world_time
        t = time.perf_counter()
        r = original(control_dt)
        world_time += time.perf_counter() - t
        return r

    base.world.step = timed
    done, start = 0, time.perf_counter()
    try:
        while True:
            _, _, terminated, truncated, _ = env.step(actions[done % 256])
            if render:
                env.render()
            done += 1
            if terminated or truncated:
                env.reset()
            elapsed = time.perf_counter() - start
            if done >= max(steps, 1) and elapsed >= seconds:
                break
    finally:
        base.world.step = original
    return {"steps_per_second": done / elapsed, "physics_fraction": world_time / elapsed,
            "step_ms": 1e3 * elapsed / done, "physics_ms": 1e3 * world_time / done,
            "substeps": base.substeps, "elements": base.mesh.n_elements}


def _time_env(make, steps: int, render: bool) -> dict:
    env = make()
    try:
        return time_env_steps(env, steps=steps, render=render)
    finally:
        env.close()


def _time_vec(env_id: str, mode: str, steps: int) -> float:
    envs = gym.make_vec(env_id, num_envs=2, vectorization_mode=mode)
    envs.reset(seed=0)
    envs.action_space.seed(0)
    for _ in range(10):
        envs.step(envs.action_space.sample())
    start = time.perf_counter()
    for _ in range(steps):
        envs.step(envs.action_space.sample())
    elapsed = time.perf_counter() - start
    envs.close()
    return 2 * steps / elapsed


def run_env(quick: bool = False, log=print) -> dict:
    n = 300 if quick else 3000
    out = {}
    for env_id in ENV_IDS:
        raw = _time_env(lambda env_id=env_id: gym.make(env_id).unwrapped, n, False)
        wrapped = _time_env(lambda env_id=env_id: gym.make(env_id), n, False)
        rendered = _time_env(
            lambda env_id=env_id: gym.make(env_id, render_mode="rgb_array"), n // 3, True
        )
        row = {
            "steps_per_second": wrapped["steps_per_second"],
            "steps_per_second_unwrapped": raw["steps_per_second"],
            "physics_fraction": wrapped["physics_fraction"],
            "rendered_steps_per_second": rendered["steps_per_second"],
            "vec_sync_2_steps_per_second": _time_vec(env_id, "sync", n // 4),
            "vec_async_2_steps_per_second": _time_vec(env_id, "async", n // 4),
            "substeps": wrapped["substeps"],
            "elements": wrapped["elements"],
        }
        out[env_id] = row
        log(f"{env_id}: {row['steps_per_second']:.0f} steps/s "
            f"(unwrapped {row['steps_per_second_unwrapped']:.0f}; "
            f"physics {100 * row['physics_fraction']:.0f}% of the time), "
            f"{row['rendered_steps_per_second']:.0f} rendered steps/s, make_vec x2: "
            f"sync {row['vec_sync_2_steps_per_second']:.0f}, async {row['vec_async_2_steps_per_second']:.0f} "
            f"steps/s; {row['elements']} elements, {row['substeps']} sub-steps per step")
    return out

