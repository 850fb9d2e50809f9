"""What a pixel observation costs on this machine (the README's "Pixels" figures).

    python -m agents.bench_pixels [--size 64] [--stack 4] [--seconds 2]

Prints, one line each: the frames/s of the pixel wrapper's drawing
(:class:`agents.wrappers.PixelTransform`, gray and rgb, goal frame) on Push-v0's
observations, the frames/s of the env's own ``render()`` at the same size (for
comparison: the picture the wrapper does not use), and the cost of one PPO-style
update (forward, backward and an Adam step over a minibatch of 256) per sample, on
one torch thread, of ``small_cnn`` and SB3's ``NatureCNN`` over the stacked frames
(gray and rgb). The machine's other load changes these numbers: run it on a quiet
machine to compare configurations.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

__all__ = ["main"]


def _rate(fn, seconds: float, unit: int = 1) -> float:
    """Calls of ``fn`` per second (``unit`` items per call) over about ``seconds``."""
    fn()  # warm up
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        fn()
        n += 1
    return n * unit / (time.perf_counter() - start)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m agents.bench_pixels",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--size", type=int, default=64)
    p.add_argument("--stack", type=int, default=4)
    p.add_argument("--seconds", type=float, default=2.0)
    args = p.parse_args(argv)

    import gymnasium as gym
    import torch
    from gymnasium import spaces
    from stable_baselines3.common.torch_layers import NatureCNN

    import gradelastic_env  # noqa: F401

    from .cnn import features_extractor
    from .wrappers import Pixels

    torch.set_num_threads(1)
    env = gym.make("GradElastic/Push-v0", element_budget=24, render_mode="rgb_array",
                   render_width=args.size, render_height=args.size)
    env.reset(seed=0)
    for _ in range(20):
        env.step(env.action_space.sample())
    raw = np.stack([env.unwrapped._observe()] * 32)
    for color in ("gray", "rgb"):
        transform = Pixels(env, size=args.size, stack=args.stack, color=color)._frame
        fps = _rate(lambda t=transform: t.draw(raw), args.seconds, len(raw))
        print(f"pixel wrapper, {color}, {args.size}x{args.size}: {fps:.0f} frames/s "
              f"({1e3 / fps:.3f} ms a frame)")
    fps = _rate(env.render, args.seconds)
    print(f"env.render(), {args.size}x{args.size}: {fps:.0f} frames/s ({1e3 / fps:.3f} ms a frame)")
    for color, channels in (("gray", 1), ("rgb", 3)):
        space = spaces.Box(0, 255, (channels * args.stack, args.size, args.size), np.uint8)
        for name, cls in (("small_cnn", features_extractor("small_cnn")), ("nature_cnn", NatureCNN)):
            net = cls(space)
            head = torch.nn.Linear(net.features_dim, 3)
            opt = torch.optim.Adam([*net.parameters(), *head.parameters()])
            batch = torch.randint(0, 256, (256, *space.shape), dtype=torch.uint8)

            def update(net=net, head=head, opt=opt, batch=batch):
                loss = head(net(batch.float() / 255.0)).pow(2).mean()
                opt.zero_grad()
                loss.backward()
                opt.step()

            per_second = _rate(update, args.seconds, len(batch))
            params = sum(q.numel() for q in net.parameters())
            print(f"{name}, {color} x {args.stack} ({space.shape}): {1e3 / per_second:.3f} ms "
                  f"a sample per update, {params} parameters")
    env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
