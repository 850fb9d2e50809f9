"""Learning curves of a run: episode return and success rate against env steps.

    python -m agents.plot RUN_DIR [--window 100]

Reads the training envs' Monitor files (``monitor/*.monitor.csv``) and the
evaluation callback's ``eval/evaluations.npz``; writes ``learning_curve.png``
into the run folder.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np

from gradelastic_env.extras import require

__all__ = ["load_monitor", "plot_run"]


def load_monitor(run_dir: Path) -> dict[str, np.ndarray]:
    """All training episodes, ordered by wall time, with the env steps done when
    each ended (summed over the parallel envs)."""
    rows = []
    for path in sorted((Path(run_dir) / "monitor").glob("*.monitor.csv")):
        with open(path) as f:
            first = f.readline()
            if not first.startswith("#"):
                f.seek(0)
            for row in csv.DictReader(f):
                success = row.get("is_success", "")
                rows.append((float(row["t"]), float(row["r"]), int(row["l"]),
                             float(success in ("True", "1", "1.0"))))
    rows.sort()
    if not rows:
        return {"steps": np.zeros(0), "reward": np.zeros(0), "success": np.zeros(0)}
    t, r, length, s = map(np.asarray, zip(*rows, strict=True))
    return {"steps": np.cumsum(length), "reward": r, "success": s, "length": length, "time": t}


def _rolling(x: np.ndarray, window: int) -> np.ndarray:
    if len(x) == 0:
        return x
    c = np.cumsum(np.insert(x.astype(float), 0, 0.0))
    idx = np.arange(1, len(x) + 1)
    lo = np.maximum(idx - window, 0)
    return (c[idx] - c[lo]) / (idx - lo)


def plot_run(run_dir, window: int = 100) -> Path:
    matplotlib = require("matplotlib", "agents.plot")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dir = Path(run_dir)
    mon = load_monitor(run_dir)
    title = run_dir.name
    try:
        title = json.loads((run_dir / "train_summary.json").read_text())["env"] + "  " + title
    except (OSError, KeyError, ValueError):
        pass
    fig, (ax_r, ax_s) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    if len(mon["steps"]):
        ax_r.plot(mon["steps"], mon["reward"], ".", ms=2, alpha=0.25, color="tab:blue")
        ax_r.plot(mon["steps"], _rolling(mon["reward"], window), color="tab:blue",
                  label=f"training episodes (mean of {window})")
        ax_s.plot(mon["steps"], _rolling(mon["success"], window), color="tab:blue",
                  label=f"training episodes (mean of {window})")
    ev = run_dir / "eval" / "evaluations.npz"
    if ev.exists():
        data = np.load(ev)
        steps = data["timesteps"]
        if len(steps):
            res = data["results"]
            ax_r.errorbar(steps, res.mean(axis=1), yerr=res.std(axis=1), color="tab:orange",
                          marker="o", ms=3, capsize=2, label="evaluation (deterministic)")
            if "successes" in data.files and data["successes"].size:
                ax_s.plot(steps, data["successes"].mean(axis=1), "o-", ms=3, color="tab:orange",
                          label="evaluation (deterministic)")
    ax_r.set_ylabel("episode return")
    ax_s.set_ylabel("success rate")
    ax_s.set_ylim(-0.03, 1.03)
    ax_s.set_xlabel("env steps")
    for ax in (ax_r, ax_s):
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="lower right", fontsize=8)
    ax_r.set_title(title, fontsize=9)
    fig.tight_layout()
    out = run_dir / "learning_curve.png"
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m agents.plot", description=__doc__.split("\n\n")[0])
    p.add_argument("run_dir")
    p.add_argument("--window", type=int, default=100)
    args = p.parse_args(argv)
    if not Path(args.run_dir).is_dir():
        print(f"error: {args.run_dir} is not a run folder", file=sys.stderr)
        return 2
    print(plot_run(args.run_dir, args.window))
    return 0


if __name__ == "__main__":
    sys.exit(main())
