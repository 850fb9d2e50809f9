"""Learning curves of a run: episode return and success rate against env steps and wall time.

    python -m agents.plot RUN_DIR [--window 100] [--out PATH]

Reads a run folder of ``python -m agents.train``, either backend (SB3 or RLlib:
the same layout): the training episodes of ``monitor/*.monitor.csv`` and the
evaluations of ``eval/evaluations.npz``. Draws a 2x2 figure, episode return (top)
and success rate (bottom) against env steps (left) and against wall-clock time
(right), into ``RUN_DIR/learning_curve.png`` or ``--out`` (the format from its
suffix: ``.png``, ``.pdf``, ``.svg``, ...).

Env steps of a training episode: the episode lengths summed, over all parallel
copies, up to the episode's end (they lag the run's own step count by the steps of
the episodes still under way). Wall time: seconds since the run's Monitor started
(the Monitor header's ``t_start``; the earliest when there are several files), the
clock of the Monitor's ``t`` column, so it counts everything the run did after
building its envs (rollouts, updates, evaluations, checkpoints). A training episode
sits at the time it ended; an evaluation at the time it started, as the run
recorded it (``wall_clock`` in ``evaluations.npz``, Unix seconds:
:class:`agents.callbacks.TimedEvalCallback` and the RLlib loop write it). For runs
made before that was recorded, an RLlib run's evaluation takes the time of the
iteration that reached its steps (``progress.csv``'s ``time_s``), and an SB3 run's
is interpolated from the Monitor's cumulative env steps against ``t`` (so about
half an episode of every copy late); the legend says which.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np

from gradelastic_env.extras import require

__all__ = ["OutPathError", "RunFolderError", "load_monitor", "load_evaluations", "make_figure", "plot_run"]

MONITOR_COLUMNS = ("r", "l", "t")


class RunFolderError(ValueError):
    """The folder is not (yet) a run folder, or one of its files cannot be read."""


class OutPathError(ValueError):
    """The figure cannot be written where ``out`` says."""


def _read_monitor_file(path: Path):
    """``(t_start or None, rows of (t, r, l, success))`` of one Monitor file."""
    with open(path) as f:
        first = f.readline()
        t_start = None
        if first.startswith("#"):
            try:
                t_start = float(json.loads(first[1:])["t_start"])
            except (ValueError, KeyError, TypeError):
                t_start = None
        else:
            f.seek(0)
        reader = csv.DictReader(f)
        missing = [c for c in MONITOR_COLUMNS if c not in (reader.fieldnames or ())]
        if missing:
            raise RunFolderError(f"{path}: not a Monitor file, it has no column(s) "
                                 f"{', '.join(missing)} (allowed: the r, l, t[, is_success] "
                                 "columns SB3's Monitor writes)")
        rows = []
        for i, row in enumerate(reader, start=2):
            try:
                success = row.get("is_success", "") or ""
                rows.append((float(row["t"]), float(row["r"]), int(float(row["l"])),
                             float(success in ("True", "1", "1.0"))))
            except (TypeError, ValueError):
                raise RunFolderError(f"{path}, row {i}: r, l and t must be numbers, got "
                                     f"r={row['r']!r}, l={row['l']!r}, t={row['t']!r}") from None
    return t_start, rows


def load_monitor(run_dir: Path) -> dict[str, np.ndarray]:
    """All training episodes, ordered by wall time, with the env steps done when
    each ended (summed over the parallel envs): arrays ``steps``, ``reward``,
    ``success``, ``length``, ``time`` (seconds since the earliest Monitor start),
    and ``t_start`` (that start in Unix seconds; NaN when no file has a header)."""
    files = [_read_monitor_file(p) for p in sorted((Path(run_dir) / "monitor").glob("*.monitor.csv"))]
    starts = [t0 for t0, _ in files if t0 is not None]
    origin = min(starts) if starts else None
    rows = []
    for t0, file_rows in files:
        offset = 0.0 if (t0 is None or origin is None) else t0 - origin
        rows.extend((t + offset, r, length, s) for t, r, length, s in file_rows)
    rows.sort()
    t_start = np.float64(np.nan if origin is None else origin)
    if not rows:
        empty = np.zeros(0)
        return {"steps": np.zeros(0, dtype=np.int64), "reward": empty, "success": empty,
                "length": np.zeros(0, dtype=np.int64), "time": empty, "t_start": t_start}
    t, r, length, s = map(np.asarray, zip(*rows, strict=True))
    return {"steps": np.cumsum(length), "reward": r, "success": s, "length": length, "time": t,
            "t_start": t_start}


def _progress_times(run_dir: Path, steps: np.ndarray):
    """An RLlib run's ``progress.csv``: the time of the iteration that reached each
    of ``steps`` (None when there is no such file or a step is not there)."""
    path = run_dir / "progress.csv"
    if not path.exists():
        return None
    with open(path) as f:
        at = {}
        for row in csv.DictReader(f):
            try:
                at[int(row["timesteps"])] = float(row["time_s"])
            except (KeyError, TypeError, ValueError):
                return None
    if not all(int(s) in at for s in steps):
        return None
    return np.array([at[int(s)] for s in steps])


def load_evaluations(run_dir: Path, monitor: dict[str, np.ndarray] | None = None):
    """The evaluations of ``eval/evaluations.npz`` (None when there is none):
    ``steps``, ``returns`` (evaluations x episodes), ``successes`` (or None),
    ``time`` (seconds on :func:`load_monitor`'s clock, or None when it cannot be
    had) and ``time_source`` (``"recorded"``, ``"progress.csv"``, ``"interpolated"``
    or None)."""
    run_dir = Path(run_dir)
    path = run_dir / "eval" / "evaluations.npz"
    if not path.exists():
        return None
    mon = load_monitor(run_dir) if monitor is None else monitor
    try:
        with np.load(path) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError) as exc:
        raise RunFolderError(f"{path}: not an evaluations file ({exc})") from None
    for key in ("timesteps", "results"):
        if key not in arrays:
            raise RunFolderError(f"{path}: no '{key}' array (it holds {sorted(arrays)}; "
                                 "allowed: the arrays of SB3's EvalCallback)")
    steps = np.asarray(arrays["timesteps"]).reshape(-1)
    returns = np.asarray(arrays["results"], dtype=float).reshape(len(steps), -1)
    successes = arrays.get("successes")
    if successes is not None and successes.size:
        successes = np.asarray(successes, dtype=float).reshape(len(steps), -1)
    else:
        successes = None
    time, source = None, None
    clock = arrays.get("wall_clock")
    if clock is not None and len(clock) == len(steps) and np.isfinite(mon["t_start"]):
        time, source = np.asarray(clock, dtype=float) - float(mon["t_start"]), "recorded"
    elif (from_progress := _progress_times(run_dir, steps)) is not None:
        time, source = from_progress, "progress.csv"
    elif len(mon["steps"]) and len(steps):
        time, source = np.interp(steps, mon["steps"], mon["time"]), "interpolated"
    return {"steps": steps, "returns": returns, "successes": successes, "time": time,
            "time_source": source}


def _rolling(x: np.ndarray, window: int) -> np.ndarray:
    if len(x) == 0:
        return x
    c = np.cumsum(np.insert(x.astype(float), 0, 0.0))
    idx = np.arange(1, len(x) + 1)
    lo = np.maximum(idx - window, 0)
    return (c[idx] - c[lo]) / (idx - lo)


def _summary(run_dir: Path) -> dict:
    try:
        return json.loads((run_dir / "train_summary.json").read_text())
    except (OSError, ValueError):
        return {}


def _title(run_dir: Path, summary: dict) -> str:
    title = run_dir.name
    if "env" in summary:
        title = f"{summary['env']}  {title}"
    done, total = summary.get("timesteps_done"), summary.get("total_timesteps")
    if done is not None:
        title += f"\n{done:,} env steps"
        if summary.get("train_seconds") is not None:
            title += f" in {summary['train_seconds']:.0f} s"
        if summary.get("interrupted") and total is not None:
            title += f" (stopped early: partial, of {total:,})"
    return title


def _check_run_dir(run_dir: Path) -> None:
    if not run_dir.is_dir():
        raise RunFolderError(f"{run_dir} is not a run folder (no such folder)")
    if not list((run_dir / "monitor").glob("*.monitor.csv")) and not (
            run_dir / "eval" / "evaluations.npz").exists():
        raise RunFolderError(f"{run_dir} is not a run folder: it has neither monitor/*.monitor.csv "
                             "nor eval/evaluations.npz (python -m agents.train writes both)")


def make_figure(run_dir, window: int = 100):
    """The 2x2 figure of :func:`plot_run` (matplotlib ``Figure``; rows return,
    success; columns env steps, wall time)."""
    matplotlib = require("matplotlib", "agents.plot")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not isinstance(window, int) or window < 1:
        raise ValueError(f"window must be an integer >= 1, got {window!r}")
    run_dir = Path(run_dir)
    _check_run_dir(run_dir)
    mon = load_monitor(run_dir)
    ev = load_evaluations(run_dir, mon)
    times = [mon["time"]] + ([ev["time"]] if ev is not None and ev["time"] is not None else [])
    longest = max((float(np.max(t)) for t in times if len(t)), default=0.0)
    minutes = longest > 300.0
    scale = 60.0 if minutes else 1.0

    fig, axes = plt.subplots(2, 2, figsize=(11, 6.5), sharex="col", sharey="row")
    train_label = f"training episodes (mean of {window})"
    for col, x_mon in enumerate((mon["steps"], mon["time"] / scale)):
        ax_r, ax_s = axes[0, col], axes[1, col]
        if len(mon["steps"]):
            ax_r.plot(x_mon, mon["reward"], ".", ms=2, alpha=0.25, color="tab:blue",
                      label="_training episodes")
            ax_r.plot(x_mon, _rolling(mon["reward"], window), color="tab:blue", label=train_label)
            ax_s.plot(x_mon, _rolling(mon["success"], window), color="tab:blue", label=train_label)
        if ev is None or not len(ev["steps"]):
            continue
        if col == 0:
            x_ev = ev["steps"]
            eval_label = "evaluation (deterministic)"
        elif ev["time"] is not None:
            x_ev = ev["time"] / scale
            eval_label = "evaluation (deterministic)" + (
                "" if ev["time_source"] == "recorded"
                else f", time from {ev['time_source']}" if ev["time_source"] == "progress.csv"
                else ", time interpolated from the monitor")
        else:
            continue
        mean, std = ev["returns"].mean(axis=1), ev["returns"].std(axis=1)
        ax_r.fill_between(x_ev, mean - std, mean + std, color="tab:orange", alpha=0.2, lw=0)
        ax_r.plot(x_ev, mean, "o-", ms=3, color="tab:orange", label=eval_label)
        if ev["successes"] is not None:
            ax_s.plot(x_ev, ev["successes"].mean(axis=1), "o-", ms=3, color="tab:orange",
                      label=eval_label)
    axes[0, 0].set_ylabel("episode return")
    axes[1, 0].set_ylabel("success rate")
    axes[1, 0].set_ylim(-0.03, 1.03)
    axes[1, 0].set_xlabel("env steps")
    axes[1, 1].set_xlabel("wall time (min)" if minutes else "wall time (s)")
    for ax in axes[1]:
        ax.set_xlim(left=0)
    for ax in axes.flat:
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="lower right", fontsize=8)
    fig.suptitle(_title(run_dir, _summary(run_dir)), fontsize=9)
    fig.tight_layout()
    return fig


def _check_out(out: Path) -> None:
    import matplotlib.pyplot as plt

    if not out.parent.is_dir():
        raise OutPathError(f"out: the folder {out.parent} does not exist")
    fig = plt.figure()
    try:
        formats = fig.canvas.get_supported_filetypes()
    finally:
        plt.close(fig)
    if out.suffix.lstrip(".").lower() not in formats:
        raise OutPathError(f"out: {out.name} has no image suffix matplotlib writes; allowed: "
                         + ", ".join("." + f for f in sorted(formats)))


def plot_run(run_dir, window: int = 100, out=None) -> Path:
    """Write the learning-curve figure of ``run_dir`` to ``out`` (default
    ``run_dir/learning_curve.png``) and return its path."""
    matplotlib = require("matplotlib", "agents.plot")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(run_dir) / "learning_curve.png" if out is None else Path(out)
    _check_out(out)
    fig = make_figure(run_dir, window)
    try:
        fig.savefig(out, dpi=110)
    finally:
        plt.close(fig)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m agents.plot", description=__doc__.split("\n\n")[0])
    p.add_argument("run_dir")
    p.add_argument("--window", type=int, default=100,
                   help="training episodes in the rolling mean (>= 1)")
    p.add_argument("--out", default=None,
                   help="where to write the figure (default: RUN_DIR/learning_curve.png)")
    args = p.parse_args(argv)
    if not Path(args.run_dir).is_dir():
        print(f"error: {args.run_dir} is not a run folder", file=sys.stderr)
        return 2
    if args.window < 1:
        print(f"error: --window must be >= 1, got {args.window}", file=sys.stderr)
        return 2
    try:
        print(plot_run(args.run_dir, args.window, args.out))
    except RunFolderError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OutPathError as exc:
        print(f"error: --{exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
