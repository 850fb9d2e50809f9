"""agents.plot on small synthetic run folders: which data lands on which axis, the
wall-time sources of the evaluations, and the CLI's errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from agents import plot  # noqa: E402

T_START = 1_700_000_000.0
# episodes of 2 copies: (t since the Monitor's start, return, length, success)
EPISODES = [(1.0, -1.0, 10, False), (2.0, -0.5, 10, False), (4.0, 0.5, 5, True),
            (6.0, 1.0, 5, True), (9.0, 1.5, 5, True)]
EVAL_STEPS = [10, 30]


def _write_monitor(path, t_start, episodes, header=True):
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = [f'#{{"t_start": {t_start}, "env_id": "GradElastic/Push-v0"}}'] if header else []
    lines.append("r,l,t,is_success")
    lines += [f"{r},{length},{t},{s}" for t, r, length, s in episodes]
    path.write_text("\n".join(lines) + "\n")


def _write_evals(run, wall_clock=True):
    (run / "eval").mkdir(parents=True, exist_ok=True)
    arrays = {"timesteps": np.array(EVAL_STEPS),
              "results": np.array([[-1.0, -0.6], [1.0, 2.0]]),
              "ep_lengths": np.array([[20, 20], [8, 6]]),
              "successes": np.array([[False, False], [True, True]])}
    if wall_clock:
        arrays["wall_clock"] = T_START + np.array([2.5, 7.0])
    np.savez(run / "eval" / "evaluations.npz", **arrays)


@pytest.fixture
def run(tmp_path):
    run = tmp_path / "run"
    _write_monitor(run / "monitor" / "train.monitor.csv", T_START, EPISODES)
    _write_evals(run)
    (run / "train_summary.json").write_text(json.dumps(
        {"env": "GradElastic/Push-v0", "total_timesteps": 100, "timesteps_done": 40,
         "train_seconds": 9.5, "interrupted": True}))
    return run


def _line(ax, label):
    lines = [ln for ln in ax.get_lines() if ln.get_label() == label]
    assert len(lines) == 1, [ln.get_label() for ln in ax.get_lines()]
    return lines[0]


TRAIN = "training episodes (mean of 2)"
EVAL = "evaluation (deterministic)"


def test_return_and_success_against_steps_and_wall_time(run):
    import matplotlib.pyplot as plt

    fig = plot.make_figure(run, window=2)
    try:
        axes = np.array(fig.axes).reshape(2, 2)
        assert [ax.get_xlabel() for ax in axes[1]] == ["env steps", "wall time (s)"]
        assert [ax.get_ylabel() for ax in axes[:, 0]] == ["episode return", "success rate"]
        steps = np.cumsum([e[2] for e in EPISODES])  # 10, 20, 25, 30, 35
        times = [e[0] for e in EPISODES]
        mean_r = [-1.0, -0.75, 0.0, 0.75, 1.25]  # rolling mean of 2
        mean_s = [0.0, 0.0, 0.5, 1.0, 1.0]
        for col, x in enumerate((steps, times)):
            ret, suc = _line(axes[0, col], TRAIN), _line(axes[1, col], TRAIN)
            np.testing.assert_allclose(ret.get_xdata(), x)
            np.testing.assert_allclose(ret.get_ydata(), mean_r)
            np.testing.assert_allclose(suc.get_xdata(), x)
            np.testing.assert_allclose(suc.get_ydata(), mean_s)
        for col, x in enumerate((EVAL_STEPS, [2.5, 7.0])):  # recorded start of each evaluation
            np.testing.assert_allclose(_line(axes[0, col], EVAL).get_xdata(), x)
            np.testing.assert_allclose(_line(axes[0, col], EVAL).get_ydata(), [-0.8, 1.5])
            np.testing.assert_allclose(_line(axes[1, col], EVAL).get_ydata(), [0.0, 1.0])
        assert "partial" in fig._suptitle.get_text() and "40 env steps" in fig._suptitle.get_text()
    finally:
        plt.close(fig)


def test_monitor_files_share_the_earliest_start(tmp_path):
    run = tmp_path / "run"
    _write_monitor(run / "monitor" / "0.monitor.csv", T_START, [(3.0, 1.0, 4, True)])
    _write_monitor(run / "monitor" / "1.monitor.csv", T_START + 2.0, [(0.5, 0.0, 6, False)])
    mon = plot.load_monitor(run)
    assert mon["t_start"] == T_START
    np.testing.assert_allclose(mon["time"], [2.5, 3.0])  # the second file's clock shifted by 2 s
    np.testing.assert_allclose(mon["steps"], [6, 10])
    np.testing.assert_allclose(mon["success"], [0.0, 1.0])


def test_evaluation_times_without_a_record(run):
    _write_evals(run, wall_clock=False)
    ev = plot.load_evaluations(run)
    # SB3 run: the Monitor's cumulative steps (10, 20, 25, 30, 35) against t
    assert ev["time_source"] == "interpolated"
    np.testing.assert_allclose(ev["time"], [1.0, 6.0])
    # RLlib run: the iteration that reached the evaluation's steps
    (run / "progress.csv").write_text("iteration,timesteps,time_s\n1,10,1.25\n2,20,2.5\n3,30,3.75\n")
    ev = plot.load_evaluations(run)
    assert ev["time_source"] == "progress.csv"
    np.testing.assert_allclose(ev["time"], [1.25, 3.75])


def test_long_runs_are_drawn_in_minutes(tmp_path):
    run = tmp_path / "run"
    _write_monitor(run / "monitor" / "train.monitor.csv", T_START,
                   [(60.0, 0.0, 10, False), (600.0, 1.0, 10, True)])
    import matplotlib.pyplot as plt

    fig = plot.make_figure(run, window=1)
    try:
        ax = np.array(fig.axes).reshape(2, 2)[0, 1]
        assert ax.get_xlabel() == "" and fig.axes[3].get_xlabel() == "wall time (min)"
        np.testing.assert_allclose(_line(ax, "training episodes (mean of 1)").get_xdata(), [1, 10])
    finally:
        plt.close(fig)


def test_cli_writes_the_figure_where_asked(run, tmp_path, capsys):
    assert plot.main([str(run)]) == 0
    assert (run / "learning_curve.png").stat().st_size > 1000
    out = tmp_path / "docs_curve.png"
    assert plot.main([str(run), "--out", str(out), "--window", "3"]) == 0
    assert capsys.readouterr().out.split()[-1] == str(out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_errors(run, tmp_path, capsys):
    def error(argv):
        assert plot.main(argv) == 2
        return capsys.readouterr().err

    assert error([str(tmp_path / "missing")]) == f"error: {tmp_path / 'missing'} is not a run folder\n"
    (tmp_path / "empty").mkdir()
    msg = error([str(tmp_path / "empty")])
    assert "is not a run folder" in msg and "monitor/*.monitor.csv" in msg
    assert "--window must be >= 1, got 0" in error([str(run), "--window", "0"])
    msg = error([str(run), "--out", str(tmp_path / "nowhere" / "c.png")])
    assert "--out" in msg and "does not exist" in msg
    msg = error([str(run), "--out", str(tmp_path / "curve.txt")])
    assert "--out" in msg and ".png" in msg and ".pdf" in msg
    assert not (tmp_path / "curve.txt").exists()
    (run / "monitor" / "bad.monitor.csv").write_text("a,b\n1,2\n")
    msg = error([str(run)])
    assert "bad.monitor.csv" in msg and "r, l, t" in msg
