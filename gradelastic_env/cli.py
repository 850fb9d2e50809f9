"""The ``gradelastic`` command line.

``gradelastic mesh`` builds a gradational mesh from a primitive or a voxel file and
prints its summary. Bad input exits with status 2 and a one-line message.
"""

from __future__ import annotations

import argparse
import json
import sys

from .extras import MissingExtra
from .sim.voxels import SHAPES


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error message (and exit status 2)."""

    def error(self, message: str):  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {message}\n")


def _non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}")
    return value


def _build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="gradelastic", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    mesh = sub.add_parser("mesh", help="build a gradational mesh and print its summary")
    source = mesh.add_mutually_exclusive_group(required=True)
    source.add_argument("--shape", choices=sorted(SHAPES), help="a voxel primitive")
    source.add_argument("--voxels", metavar="FILE", help="a .png mask or a .npy array")
    mesh.add_argument("--dim", type=int, choices=(2, 3), default=None,
                      help="dimensions of the primitive (default 2)")
    mesh.add_argument("--size", type=int, default=None,
                      help="size of the primitive in voxels (default 16)")
    mesh.add_argument("--threshold", type=float, default=None,
                      help="for a scalar .npy volume: material where value >= T")
    mesh.add_argument("--grade", type=_non_negative_int, default=0,
                      help="width of the fine band beside the surface, in units (default 0)")
    mesh.add_argument("--max-level", type=_non_negative_int, default=None,
                      help="levels of units allowed; 0 = one element per voxel (default: no cap)")
    mesh.add_argument("--json", action="store_true", help="print one JSON object")
    mesh.add_argument("--png", metavar="OUT", help="write a picture of a 2D mesh")
    play = sub.add_parser("play", help="drive the manipulator of an environment with the "
                          "mouse (the wheel sets the sphere's height in Shape3D)")
    play.add_argument("env_id", nargs="?", default="GradElastic/Push-v0",
                      help="a registered id (default GradElastic/Push-v0)")
    play.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                      help="a scene keyword, e.g. --set young_modulus=8000 (repeatable)")
    play.add_argument("--seed", type=int, default=0)
    play.add_argument("--steps", type=_non_negative_int, default=None,
                      help="stop after this many steps (default: until the window closes)")
    bench = sub.add_parser(
        "bench",
        help="measure (perf: simulator speed; env: env steps/s; accuracy: error against run "
        "time; stability: the stress sweep; materials: sub-steps of SI materials; fidelity: "
        "the model against a finite-element solution and Hertz, with its run time)",
    )
    bench.add_argument("what", choices=("perf", "env", "accuracy", "stability", "materials",
                                        "fidelity"))
    bench.add_argument("--json", action="store_true", help="end with one JSON object on the last line")
    bench.add_argument("--quick", action="store_true", help="smaller sizes and shorter runs")
    bench.add_argument("--out", metavar="DIR", default=None,
                       help="accuracy: folder for accuracy.json, accuracy.md, accuracy.png; "
                       "fidelity: for fidelity.json, fidelity.md, fidelity.png")
    return parser


def _run_bench(args: argparse.Namespace) -> int:
    log = (lambda *a, **k: print(*a, file=sys.stderr, **k)) if args.json else print
    if args.what in ("accuracy", "fidelity"):
        if args.out is None:
            raise ValueError(f"bench {args.what} needs --out DIR")
        if args.what == "accuracy":
            from .bench.accuracy import run_accuracy

            result = run_accuracy(args.out, quick=args.quick, log=log)
        else:
            from .extras import require

            # before any work, each with its install line
            require("skfem", "bench fidelity")
            require("matplotlib", "the fidelity plot")
            from .bench.fidelity import run_fidelity

            result = run_fidelity(args.out, quick=args.quick, log=log)
    elif args.out is not None:
        raise ValueError(f"--out applies to 'bench accuracy' and 'bench fidelity', not to "
                         f"'bench {args.what}'")
    elif args.what == "stability":
        from .bench.stability import run_stability

        result = run_stability(quick=args.quick, log=log)
    elif args.what == "materials":
        from .bench.materials import run_materials

        result = run_materials(args.quick, log)
    elif args.what == "perf":
        from .bench.perf import run_perf

        result = run_perf(args.quick, log)
    else:
        from .bench.throughput import run_env

        result = run_env(args.quick, log)
    if args.json:
        print(json.dumps(result))
    if args.what == "stability" and not all(c.get("passed") for c in result["cases"]):
        return 1
    return 0


def parse_assignments(items: list[str]) -> dict:
    """``KEY=VALUE`` strings to keywords; values are read as YAML scalars (plain
    data, never evaluated)."""
    import yaml

    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"expected KEY=VALUE, got {item!r}")
        out[key.strip()] = yaml.safe_load(value)
    return out


def _run_play(args: argparse.Namespace) -> int:
    import gymnasium as gym

    from .envs import ENV_IDS

    if args.env_id not in ENV_IDS:
        raise ValueError(f"unknown env id {args.env_id!r}; allowed: {', '.join(ENV_IDS)}")
    try:
        env = gym.make(args.env_id, render_mode="human", **parse_assignments(args.set))
    except TypeError as exc:  # an unknown scene keyword
        raise ValueError(f"--set: {exc}") from None
    base = env.unwrapped
    env.reset(seed=args.seed)
    viewer = base._viewer
    steps = 0
    print(f"{args.env_id}: {base.mesh.n_elements} elements, {base.mesh.n_vertices} vertices, "
          f"{base.substeps} sub-steps per step; move the mouse, close the window to stop")
    while not viewer.closed and (args.steps is None or steps < args.steps):
        # Head for the mouse at up to full speed: the paper's Figure 7.
        _, _, terminated, truncated, _ = env.step(base.mouse_action(viewer))
        steps += 1
        if terminated or truncated:
            env.reset()
    env.close()
    print(f"played {steps} steps")
    return 0


def _run_mesh(args: argparse.Namespace) -> int:
    from .sim.mesh import build_mesh
    from .sim.voxels import load_voxels, make_shape

    if args.shape is not None:
        if args.threshold is not None:
            raise ValueError("--threshold applies to --voxels FILE, not to --shape")
        grid = make_shape(args.shape, args.dim or 2, 16 if args.size is None else args.size)
    else:
        if args.dim is not None or args.size is not None:
            raise ValueError("--dim and --size apply to --shape, not to --voxels FILE")
        grid = load_voxels(args.voxels, threshold=args.threshold)
    if args.png and grid.ndim != 2:
        raise ValueError(f"--png draws 2D meshes only, the voxels are {grid.ndim}D")
    mesh = build_mesh(grid, grade=args.grade, max_level=args.max_level)
    summary = mesh.summary()
    if mesh.bodies > 1:
        print(f"note: the voxels form {mesh.bodies} separate bodies (face-connected pieces)",
              file=sys.stderr)
    if args.png:
        from .bench.figures import save_mesh_png

        save_mesh_png(mesh, args.png)
    if args.json:
        print(json.dumps(summary))
    else:
        width = max(len(k) for k in summary)
        for key, value in summary.items():
            print(f"{key:<{width}}  {value}")
        if args.png:
            print(f"{'picture':<{width}}  {args.png}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = _build_parser()
    args = parser.parse_args(argv)
    try:
        if args.command == "mesh":
            return _run_mesh(args)
        if args.command == "play":
            return _run_play(args)
        if args.command == "bench":
            return _run_bench(args)
    except (ValueError, OSError, MissingExtra) as exc:
        print(f"gradelastic {args.command}: error: {exc}", file=sys.stderr)
        return 2
    parser.error(f"unknown command {args.command!r}")
    return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
