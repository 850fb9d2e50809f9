"""Environment throughput (``gradelastic bench env``): env steps per second per id,
unwrapped, wrapped and rendered, and as vector envs: the native batch (per number of
copies and threads) next to Gymnasium's Sync/Async vector envs of the same env.
It measures speed; it asserts nothing."""

from __future__ import annotations

import time

import gymnasium as gym

from ..envs import ENV_IDS
from ..sim.threads import threads_set_to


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


# The vector settings measured (num_envs; native also per thread count). Async runs
# one process per copy: beyond a few copies per core it only thrashes, so it stops
# at 16.
NATIVE_NUM_ENVS = (1, 16, 64, 256)
NATIVE_THREADS = (1, 2)
SYNC_NUM_ENVS = (16, 64)
ASYNC_NUM_ENVS = (2, 4, 16)


def time_vector_env(envs, seconds: float) -> float:
    """Random-action steps per second (copies x steps) of a Gymnasium vector env over
    at least ``seconds`` (after a warm-up), autoresetting as it does."""
    envs.reset(seed=0)
    envs.action_space.seed(0)
    actions = [envs.action_space.sample() for _ in range(32)]
    # warm up until the rare paths (a copy stepped alone, a reset) have loaded their
    # kernels too: a training run amortises that once, a short timing would not
    warm = time.perf_counter()
    i = 0
    while i < 5 or time.perf_counter() - warm < min(seconds, 0.5):
        envs.step(actions[i % 32])
        i += 1
    done, start = 0, time.perf_counter()
    while True:
        envs.step(actions[done % 32])
        done += 1
        elapsed = time.perf_counter() - start
        if done >= 3 and elapsed >= seconds:
            return envs.num_envs * done / elapsed


def _time_vec(env_id: str, mode: str, num_envs: int, seconds: float, threads=None) -> float:
    envs = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode=mode)
    try:
        with threads_set_to(threads):
            return time_vector_env(envs, seconds)
    finally:
        envs.close()


def run_vector(env_id: str, seconds: float) -> dict:
    """Steps/s of the native batch (``gym.make_vec``'s vector entry point) per
    num_envs and thread count, of SyncVectorEnv and AsyncVectorEnv of the same env,
    all in this run, and the ratios the issue asks for (native 64 copies on 2 threads
    against sync 64 and the best async; 2 threads against 1)."""
    native = {str(n): {str(t): _time_vec(env_id, "vector_entry_point", n, seconds, t)
                       for t in NATIVE_THREADS} for n in NATIVE_NUM_ENVS}
    sync = {str(n): _time_vec(env_id, "sync", n, seconds) for n in SYNC_NUM_ENVS}
    asynchronous = {str(n): _time_vec(env_id, "async", n, seconds) for n in ASYNC_NUM_ENVS}
    best = max(native["64"].values())
    return {
        "native": native,
        "sync": sync,
        "async": asynchronous,
        "native_64_over_sync_64": native["64"]["2"] / sync["64"],
        "native_64_over_best_async": native["64"]["2"] / max(asynchronous.values()),
        "native_64_threads_2_over_1": native["64"]["2"] / native["64"]["1"],
        "native_64_best": best,
    }


def _frames_per_second(env_id: str, seconds: float) -> float:
    """``render()`` calls per second alone (``rgb_array`` at the default 256 x 256), on
    the state after a few random steps (the first frame, which builds the renderer,
    not counted)."""
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    env.action_space.seed(0)
    for _ in range(5):
        env.step(env.action_space.sample())
    env.render()
    done, start = 0, time.perf_counter()
    while True:
        env.render()
        done += 1
        elapsed = time.perf_counter() - start
        if elapsed >= seconds and done >= 10:
            env.close()
            return done / elapsed


def run_env(quick: bool = False, log=print) -> dict:
    n = 300 if quick else 3000
    seconds = 0.3 if quick else 1.5
    out = {}
    for env_id in ENV_IDS:
        raw = _time_env(lambda env_id=env_id: gym.make(env_id).unwrapped, n, False)
        wrapped = _time_env(lambda env_id=env_id: gym.make(env_id), n, False)
        rendered = _time_env(
            lambda env_id=env_id: gym.make(env_id, render_mode="rgb_array"), n // 3, True
        )
        row = {
            "frames_per_second": _frames_per_second(env_id, seconds),
            "steps_per_second": wrapped["steps_per_second"],
            "steps_per_second_unwrapped": raw["steps_per_second"],
            "physics_fraction": wrapped["physics_fraction"],
            "rendered_steps_per_second": rendered["steps_per_second"],
            "vector": run_vector(env_id, seconds),
            "substeps": wrapped["substeps"],
            "elements": wrapped["elements"],
        }
        out[env_id] = row
        vec = row["vector"]
        log(f"{env_id}: {row['steps_per_second']:.0f} steps/s "
            f"(unwrapped {row['steps_per_second_unwrapped']:.0f}; "
            f"physics {100 * row['physics_fraction']:.0f}% of the time), "
            f"{row['rendered_steps_per_second']:.0f} rendered steps/s, "
            f"{row['frames_per_second']:.0f} frames/s (render alone, 256x256); "
            f"{row['elements']} elements, {row['substeps']} sub-steps per step")
        for num, by_threads in vec["native"].items():
            log(f"  native x{num}: " + ", ".join(f"{sps:,.0f} steps/s on {t} thread(s)"
                                                 for t, sps in by_threads.items()))
        log("  sync " + ", ".join(f"x{k}: {v:,.0f}" for k, v in vec["sync"].items())
            + "; async " + ", ".join(f"x{k}: {v:,.0f}" for k, v in vec["async"].items())
            + " steps/s")
        log(f"  native x64 on 2 threads: {vec['native_64_over_sync_64']:.1f}x sync x64, "
            f"{vec['native_64_over_best_async']:.1f}x the best async, "
            f"{vec['native_64_threads_2_over_1']:.2f}x itself on 1 thread")
    return out
